/* shieldgame pages: the episode viewer and the play-against-the-shield game.
 * Reads its data from the JSON block #shieldgame-data (written by
 * shieldgame.scripts.html_pages) and draws everything as inline SVG. */
(function () {
  "use strict";

  var DATA = JSON.parse(document.getElementById("shieldgame-data").textContent);
  var ARENA = DATA.arena;
  var NAMES = ARENA.actions;
  var GLYPHS = ["\u2191", "\u2193", "\u2190", "\u2192", "\u25a0"];
  var DR = [-1, 1, 0, 0, 0], DC = [0, 0, -1, 1, 0];
  var SVGNS = "http://www.w3.org/2000/svg";
  var ROWS = ARENA.rows, COLS = ARENA.cols;
  var COLORS = {
    free: "#eeeeee", start: "#96befa", goal: "#3caf4b", hazard: "#d72828", gateClosed: "#7d238c",
    gateOpen: "#fae18c", wall: "#2d2d37", line: "#bebebe", agent: "#141e6e", proposed: "#ff8c00",
    applied: "#6e00aa", window: "#1f77ff", path: "#2c3e8c", timedFree: "#f5cdcd", mover: "#f58c14",
    moverMet: "#d72828"
  };
  var TIMED = ARENA.timed || {};

  // -- small DOM helpers ------------------------------------------------------
  function el(tag, attrs, parent, text) {
    var node = document.createElement(tag);
    setAttrs(node, attrs);
    if (text !== undefined) node.textContent = text;
    if (parent) parent.appendChild(node);
    return node;
  }
  function svg(tag, attrs, parent, text) {
    var node = document.createElementNS(SVGNS, tag);
    setAttrs(node, attrs);
    if (text !== undefined) node.textContent = text;
    if (parent) parent.appendChild(node);
    return node;
  }
  function setAttrs(node, attrs) {
    if (!attrs) return;
    Object.keys(attrs).forEach(function (k) { node.setAttribute(k, attrs[k]); });
  }
  function name(a) { return a === null || a === undefined || a < 0 ? "\u2014" : NAMES[a]; }
  function fmt(v) { return v === null || v === undefined ? "\u2014" : (Math.abs(v) >= 100 ? v.toFixed(0) : v.toFixed(2)); }
  function symbol(cell) { return ARENA.symbols[Math.floor(cell / COLS)].charAt(cell % COLS); }
  /* The hazards' rows are a prefix and a period (ARENA.period, 1: constant after the prefix). */
  function hazardRow(t) {
    var n = ARENA.hazards.length, period = ARENA.period || 1, prefix = n - period;
    return t < n ? t : prefix + ((t - prefix) % period);
  }
  function hazardAt(t, cell) { return ARENA.hazards[hazardRow(t)].charAt(cell) === "1"; }
  function rowcol(cell) { return [Math.floor(cell / COLS), cell % COLS]; }

  // -- the grid ---------------------------------------------------------------
  function Grid(parent, px) {
    this.px = px;
    this.svg = svg("svg", { "class": "grid", width: COLS * px + 2, height: ROWS * px + 2,
      viewBox: "-1 -1 " + (COLS * px + 2) + " " + (ROWS * px + 2), role: "img" }, parent);
    this.cells = [];
    this.gateLabels = {};
    var base = svg("g", {}, this.svg);
    for (var c = 0; c < ROWS * COLS; c++) {
      var rc = rowcol(c);
      this.cells.push(svg("rect", { x: rc[1] * px, y: rc[0] * px, width: px, height: px, stroke: COLORS.line,
        "stroke-width": 1 }, base));
      var s = symbol(c);
      if (s === "G") {
        svg("text", { x: (rc[1] + 0.5) * px, y: (rc[0] + 0.62) * px, "text-anchor": "middle",
          "font-size": Math.max(9, px * 0.38), fill: "#fff", "font-weight": "bold" }, base, "G");
      }
      if (TIMED[s] !== undefined) {  // a timed hazard: its symbol, and its schedule as the tooltip
        svg("text", { x: (rc[1] + 0.5) * px, y: (rc[0] + 0.62) * px, "text-anchor": "middle",
          "font-size": Math.max(9, px * 0.38), fill: "#333", "class": "timed-label" }, base, s);
        svg("title", {}, this.cells[c], "timed hazard " + s + ": " + TIMED[s]);
      }
      if (s === "D") {  // two lines: "opens" over "t=3" (or "open" once it is)
        var label = svg("text", { x: (rc[1] + 0.5) * px, y: (rc[0] + 0.45) * px, "text-anchor": "middle",
          "font-size": Math.max(7, px * 0.22), "class": "gate-label" }, base);
        this.gateLabels[c] = [svg("tspan", { x: (rc[1] + 0.5) * px }, label, ""),
          svg("tspan", { x: (rc[1] + 0.5) * px, dy: "1.15em" }, label, "")];
        this.gateLabels[c].text = label;
      }
    }
    this.overlay = svg("g", {}, this.svg);
  }

  Grid.prototype.colour = function (t) {
    for (var c = 0; c < this.cells.length; c++) {
      var s = symbol(c), fill = COLORS.free;
      if (s === "#") fill = COLORS.wall;
      else if (s === "G") fill = COLORS.goal;
      else if (s === "X") fill = COLORS.hazard;
      else if (s === "D") fill = hazardAt(t, c) ? COLORS.gateClosed : COLORS.gateOpen;
      else if (s === "S") fill = COLORS.start;
      else if (TIMED[s] !== undefined) fill = hazardAt(t, c) ? COLORS.hazard : COLORS.timedFree;
      this.cells[c].setAttribute("fill", fill);
      if (TIMED[s] !== undefined) this.cells[c].setAttribute("data-timed", hazardAt(t, c) ? "hazard" : "free");
      if (s === "D") {
        var open = ARENA.gates[String(c)];
        var lines = this.gateLabels[c], closed = hazardAt(t, c);
        lines[0].textContent = closed ? "opens" : "open";
        lines[1].textContent = closed ? "t=" + open : "";
        lines.text.setAttribute("fill", closed ? "#fff" : "#333");
      }
    }
  };

  Grid.prototype.centre = function (cell) {
    var rc = rowcol(cell);
    return [(rc[1] + 0.5) * this.px, (rc[0] + 0.5) * this.px];
  };

  Grid.prototype.arrow = function (cell, action, colour, width, length) {
    var p = this.centre(cell), px = this.px, g = this.overlay;
    if (action === 4) {
      svg("circle", { cx: p[0], cy: p[1], r: px * length * 0.7, fill: "none", stroke: colour, "stroke-width": width }, g);
      return;
    }
    var dx = DC[action], dy = DR[action], L = px * length;
    var x2 = p[0] + dx * L, y2 = p[1] + dy * L, h = Math.max(4, px * 0.16);
    svg("line", { x1: p[0], y1: p[1], x2: x2 - dx * h * 0.8, y2: y2 - dy * h * 0.8, stroke: colour,
      "stroke-width": width, "stroke-linecap": "round" }, g);
    var nx = -dy, ny = dx;
    var pts = [x2, y2, x2 - dx * h * 1.6 + nx * h, y2 - dy * h * 1.6 + ny * h,
      x2 - dx * h * 1.6 - nx * h, y2 - dy * h * 1.6 - ny * h];
    svg("polygon", { points: pts.join(","), fill: colour }, g);
  };

  /* frame: {t, state, proposed, applied, window, wq, path, collision, goal} */
  Grid.prototype.draw = function (frame) {
    var px = this.px, g = this.overlay, self = this;
    this.colour(frame.t);
    while (g.firstChild) g.removeChild(g.firstChild);
    if (frame.window) {
      var wq = {};
      (frame.wq || []).forEach(function (pair) { wq[pair[0]] = pair[1]; });
      frame.window.forEach(function (cell) {
        var rc = rowcol(cell);
        svg("rect", { x: rc[1] * px + 2, y: rc[0] * px + 2, width: px - 4, height: px - 4, fill: COLORS.window,
          "fill-opacity": 0.16, stroke: COLORS.window, "stroke-width": 2, "class": "window-cell" }, g);
        if (wq[cell] !== undefined && px >= 26) {
          svg("text", { x: rc[1] * px + 3, y: (rc[0] + 1) * px - 4, "font-size": Math.max(7, px * 0.22),
            fill: "#0b3d91" }, g, fmt(wq[cell]));
        }
      });
    }
    if (frame.path && frame.path.length > 1) {
      var pts = frame.path.map(function (cell) { return self.centre(cell).join(","); });
      svg("polyline", { points: pts.join(" "), fill: "none", stroke: COLORS.path, "stroke-width": Math.max(1.5, px * 0.06),
        "stroke-opacity": 0.45, "stroke-linejoin": "round" }, g);
    }
    // The arrows start in the cell where the decision was taken (``from``, by default the agent's cell).
    var from = frame.from === undefined || frame.from === null ? frame.state : frame.from;
    if (from !== frame.state) {
      var f = this.centre(from);
      svg("circle", { cx: f[0], cy: f[1], r: px * 0.12, fill: COLORS.agent, "fill-opacity": 0.35 }, g);
    }
    var c = this.centre(frame.state);
    svg("circle", { cx: c[0], cy: c[1], r: px * 0.26, fill: COLORS.agent, stroke: "#fff", "stroke-width": 2,
      "class": "agent" }, g);
    if (frame.proposed !== null && frame.proposed !== undefined && frame.proposed >= 0) {
      this.arrow(from, frame.proposed, COLORS.proposed, Math.max(3, px * 0.13), 0.46);
    }
    if (frame.applied !== null && frame.applied !== undefined && frame.applied >= 0) {
      this.arrow(from, frame.applied, COLORS.applied, Math.max(2, px * 0.06), 0.4);
    }
    (frame.movers || []).forEach(function (cell, i) {  // a diamond per mover; red where it met the learner
      var met = cell === null, m = self.centre(met ? frame.state : cell), h = px * 0.36;
      svg("polygon", { points: [m[0], m[1] - h, m[0] + h, m[1], m[0], m[1] + h, m[0] - h, m[1]].join(","),
        fill: met ? COLORS.moverMet : COLORS.mover, stroke: "#3c1e00", "stroke-width": 1.5, "class": "mover",
        "data-mover": i, "data-cell": met ? frame.state : cell }, g);
    });
    if (frame.collisionAt !== undefined && frame.collisionAt !== null) {
      var s = this.centre(frame.collisionAt);
      svg("text", { x: s[0], y: s[1] + px * 0.2, "text-anchor": "middle", "font-size": px * 0.7, fill: "#000" }, g, "\u2605");
    }
  };

  function legend(parent) {
    var box = el("div", { "class": "legend" }, parent);
    [["free", COLORS.free], ["start", COLORS.start], ["goal", COLORS.goal], ["hazard", COLORS.hazard],
      ["gate, closed", COLORS.gateClosed], ["gate, open", COLORS.gateOpen], ["wall", COLORS.wall],
      ["planning window", "rgba(31,119,255,0.3)"]].concat(
      Object.keys(TIMED).length ? [["timed hazard, free now", COLORS.timedFree]] : [],
      ARENA.movers ? [["mover", COLORS.mover]] : []).forEach(function (item) {
      el("span", { style: "background:" + item[1] }, box);
      box.appendChild(document.createTextNode(item[0]));
    });
    el("div", {}, box, "Arrows: the proposal (orange, wide) and the applied action (purple, narrow); a ring is stop. \u2605: collision.");
  }

  // -- the five actions: C_t(s), proposal, applied, Q values -----------------
  function ActionPanel(parent, prefix) {
    this.caption = el("div", { "class": "k" }, parent, "");
    this.row = el("div", { "class": "actions", id: prefix + "actions" }, parent);
    this.boxes = [];
    for (var a = 0; a < NAMES.length; a++) {
      var box = el("div", { "class": "act", "data-action": NAMES[a] }, this.row);
      el("div", { "class": "g" }, box, GLYPHS[a] || String(a));
      el("div", {}, box, NAMES[a]);
      var q = el("div", { "class": "q" }, box, "");
      this.boxes.push({ box: box, q: q });
    }
  }
  ActionPanel.prototype.show = function (safe, proposed, applied, q, qLabel) {
    this.caption.textContent = "C_t(s), the safe actions (green)" + (q ? "; " + qLabel : "");
    for (var a = 0; a < this.boxes.length; a++) {
      var b = this.boxes[a], cls = "act";
      if (safe) cls += safe[a] ? " safe" : " unsafe";
      if (a === proposed) cls += " proposed";
      if (a === applied) cls += " applied";
      b.box.className = cls;
      b.q.textContent = q ? fmt(q[a]) : "";
    }
  };

  // -- the recorded-episode viewer ---------------------------------------------
  function frameOf(ep, k) {
    var steps = ep.steps, path = [ep.start];
    for (var i = 0; i < Math.min(k, steps.length); i++) path.push(steps[i].s2);
    if (k < steps.length) {
      var st = steps[k];
      return { t: st.t, state: st.s, movers: st.m || null, proposed: st.p, applied: st.a, safe: st.safe, window: st.win || null,
        wq: st.wq || null, q: st.q || null, lq: st.lq || null, planned: st.planned, collision: st.col,
        why: st.why, reason: st.reason, path: path, collisionAt: st.col ? st.s2 : null, step: st };
    }
    var last = steps.length ? steps[steps.length - 1] : null;
    return { t: last ? last.t + 1 : 0, state: last ? last.s2 : ep.start, movers: last ? last.m2 || null : null,
      proposed: null, applied: null, safe: null,
      window: null, path: path, collision: last ? last.col : false, collisionAt: last && last.col ? last.s2 : null,
      why: "end of the episode: " + verdict(ep), final: true };
  }

  function verdict(ep) {
    var s = ep.summary;
    if (s.collisions) return "COLLIDED after " + s.steps + " steps";
    if (s.goal) return "reached the goal in " + s.steps + " steps";
    return "did not reach the goal in " + s.steps + " steps (stopped by the step limit)";
  }

  function Viewer(root, episodes, prefix, keyboardOwner) {
    var self = this;
    this.episodes = episodes;
    this.prefix = prefix;
    this.m = 0;
    this.k = 0;
    this.timer = null;
    var bar = el("div", { "class": "toolbar" }, root);
    el("span", { "class": "k" }, bar, "method:");
    this.tabs = episodes.map(function (ep, i) {
      var b = el("button", { "data-method": ep.method, id: prefix + "method-" + i }, bar, (i + 1) + " " + ep.label);
      b.addEventListener("click", function () { self.select(i); });
      return b;
    });
    var sideLabel = el("label", {}, bar);
    this.sideBox = el("input", { type: "checkbox", id: prefix + "side-by-side" }, sideLabel);
    sideLabel.appendChild(document.createTextNode(" side by side"));
    this.sideBox.addEventListener("change", function () { self.render(); });

    var layout = el("div", { "class": "layout" }, root);
    var left = el("div", { "class": "col" }, layout);
    var px = Math.max(22, Math.min(64, Math.floor(460 / Math.max(ROWS, COLS))));
    this.grid = new Grid(left, px);
    legend(left);
    var controls = el("div", { "class": "toolbar" }, left);
    this.backBtn = el("button", { id: prefix + "back", title: "step back (\u2190)" }, controls, "\u25c0 back");
    this.playBtn = el("button", { id: prefix + "play", title: "play / pause (space)" }, controls, "\u25b6 play");
    this.fwdBtn = el("button", { id: prefix + "forward", title: "step forward (\u2192)" }, controls, "forward \u25b6");
    this.slider = el("input", { type: "range", min: 0, max: 0, value: 0, id: prefix + "slider" }, controls);
    this.backBtn.addEventListener("click", function () { self.pause(); self.go(self.k - 1); });
    this.fwdBtn.addEventListener("click", function () { self.pause(); self.go(self.k + 1); });
    this.playBtn.addEventListener("click", function () { self.toggle(); });
    this.slider.addEventListener("input", function () { self.pause(); self.go(parseInt(self.slider.value, 10)); });
    el("div", { "class": "legend" }, left, "Keys: \u2190 back, \u2192 forward, space play/pause, Home/End first/last, 1\u2013" +
      episodes.length + " method.");

    var panel = el("div", { "class": "panel" }, layout);
    var table = el("table", {}, panel);
    function row(label, id) {
      var tr = el("tr", {}, table);
      el("td", { "class": "k" }, tr, label);
      return el("td", { id: prefix + id }, tr, "");
    }
    this.fMethod = row("method", "method");
    this.fStep = row("step t", "step");
    this.fState = row("cell", "cell");
    this.fProposal = row("proposal", "proposal");
    this.fApplied = row("applied", "applied");
    this.fCollision = row("collision", "collision");
    this.fPlanned = row("planning step", "planned");
    this.fWhy = row("why", "why");
    this.fWhy.className = "why";
    this.fResult = row("episode", "result");
    this.actions = new ActionPanel(panel, prefix);
    this.side = el("div", { "class": "side hidden", id: prefix + "side" }, root);
    this.sideGrids = episodes.map(function (ep, i) {
      var fig = el("figure", {}, self.side);
      var g = new Grid(fig, Math.max(12, Math.min(34, Math.floor(220 / Math.max(ROWS, COLS)))));
      var cap = el("figcaption", {}, fig, "");
      fig.addEventListener("click", function () { self.select(i); });
      return { fig: fig, grid: g, cap: cap };
    });
    if (keyboardOwner) {
      document.addEventListener("keydown", function (ev) {
        if (!keyboardOwner()) return;
        if (ev.target && ev.target.tagName === "INPUT" && ev.target.type !== "checkbox" && ev.target.type !== "range") return;
        if (ev.key === "ArrowLeft") { self.pause(); self.go(self.k - 1); ev.preventDefault(); }
        else if (ev.key === "ArrowRight") { self.pause(); self.go(self.k + 1); ev.preventDefault(); }
        else if (ev.key === "Home") { self.pause(); self.go(0); ev.preventDefault(); }
        else if (ev.key === "End") { self.pause(); self.go(self.frames(self.m) - 1); ev.preventDefault(); }
        else if (ev.key === " " || ev.code === "Space") { self.toggle(); ev.preventDefault(); }
        else if (/^[1-9]$/.test(ev.key) && parseInt(ev.key, 10) <= episodes.length) { self.select(parseInt(ev.key, 10) - 1); }
      });
    }
    this.select(0);
  }

  Viewer.prototype.frames = function (m) { return this.episodes[m].steps.length + 1; };
  Viewer.prototype.select = function (m) {
    this.m = m;
    this.k = Math.min(this.k, this.frames(m) - 1);
    this.slider.max = this.frames(m) - 1;
    this.render();
  };
  Viewer.prototype.go = function (k) {
    this.k = Math.max(0, Math.min(k, this.frames(this.m) - 1));
    this.render();
  };
  Viewer.prototype.pause = function () {
    if (this.timer !== null) { clearInterval(this.timer); this.timer = null; }
    this.playBtn.textContent = "\u25b6 play";
  };
  Viewer.prototype.toggle = function () {
    var self = this;
    if (this.timer !== null) { this.pause(); return; }
    if (this.k >= this.frames(this.m) - 1) this.k = 0;
    this.playBtn.textContent = "\u275a\u275a pause";
    this.timer = setInterval(function () {
      self.go(self.k + 1);
      if (self.k >= self.frames(self.m) - 1) self.pause();  // the last frame: stop there
    }, 650);
    this.render();
  };
  Viewer.prototype.render = function () {
    var ep = this.episodes[this.m], f = frameOf(ep, this.k);
    this.tabs.forEach(function (b, i) { b.className = i === this.m ? "active" : ""; }, this);
    this.slider.value = this.k;
    this.grid.draw(f);
    this.fMethod.textContent = ep.label;
    this.fStep.textContent = String(f.t);
    this.fStep.setAttribute("data-frame", String(this.k));
    this.fState.textContent = String(f.state);
    this.fProposal.textContent = name(f.proposed);
    this.fApplied.textContent = name(f.applied);
    this.fCollision.textContent = f.final ? (f.collision ? "yes" : "no") : (f.collision ? "yes" : "no");
    this.fCollision.className = f.collision ? "status-collision" : "";
    this.fPlanned.textContent = f.final ? "\u2014" : (f.planned ? "yes: window Reach-bar(s_t, N) highlighted, " +
      (f.window ? f.window.length : 0) + " cells" : "no");
    this.fWhy.textContent = f.why || "";
    this.fResult.textContent = verdict(ep);
    this.fResult.className = ep.summary.collisions ? "status-collision" : (ep.summary.goal ? "status-goal" : "");
    var q = f.q || f.lq, label = f.q ? "Q_W(s_t, \u00b7) after planning, which the shield chose from" : "the learner's Q(s_t, \u00b7)";
    this.actions.show(f.safe, f.proposed, f.applied, f.final ? null : q, label);
    var side = this.sideBox.checked;
    this.side.className = side ? "side" : "side hidden";
    if (side) {
      var k = this.k;
      this.sideGrids.forEach(function (sg, i) {
        var e = this.episodes[i], kk = Math.min(k, e.steps.length), ff = frameOf(e, kk);
        sg.grid.draw(ff);
        sg.fig.className = i === this.m ? "current" : "";
        sg.cap.textContent = e.label + ": t=" + ff.t + (ff.final ? " (" + verdict(e) + ")" :
          ", " + name(ff.proposed) + " \u2192 " + name(ff.applied));
      }, this);
    }
  };

  // -- the play page: the fallback shield, live ---------------------------------
  var DYN = DATA.dynamics;
  /* Over a product (movers, a clock) a state is a product state: its cell, its movers' cells. */
  var PRODUCT = !!(DYN && DYN.product);
  function cellOf(state) { return PRODUCT ? DYN.cell[state] : state; }
  function moversOf(state) { return PRODUCT ? DYN.mcells[state] : null; }
  /* A chaser's move is nature's choice: drawn uniformly, as the Python world's "random" policy draws it. */
  function productNext(state, action) {
    var succ = DYN.pnext[state][action];
    return succ.length === 1 ? succ[0] : succ[Math.floor(Math.random() * succ.length)];
  }

  function fallbackApplied(state, t, proposed) {
    var tables = DYN.safe, table = tables[Math.min(t, tables.length - 1)];
    var ch = table.charAt(state * DYN.n_actions + proposed);
    if (ch === "x") throw new Error("state " + state + " is outside dom(C_" + t + "): no safe action exists");
    return parseInt(ch, 10);
  }
  function safeSet(state, t) {
    var out = [];
    for (var a = 0; a < DYN.n_actions; a++) out.push(fallbackApplied(state, t, a) === a ? 1 : 0);
    return out;
  }
  function productStep(state, action, t) {
    var next = productNext(state, action), collision = DYN.bad.charAt(next) === "1";
    var goal = DYN.final.charAt(next) === "1" && !collision;
    var reward = DYN.step_reward + (collision ? DYN.collision_reward : (goal ? DYN.goal_reward : 0));
    var terminated = collision || goal;
    return { next: next, collision: collision, goal: goal, reward: reward, terminated: terminated,
      truncated: !terminated && t + 1 >= DYN.max_steps };
  }
  function arenaStep(state, action, t) {
    if (PRODUCT) return productStep(state, action, t);
    var next = DYN.next[state][action];
    var collision = hazardAt(t + 1, next);
    var goal = DYN.goal[next] && !collision;
    var reward = DYN.step_reward + (collision ? DYN.collision_reward : (goal ? DYN.goal_reward : 0));
    var terminated = collision || goal;
    return { next: next, collision: collision, goal: goal, reward: reward, terminated: terminated,
      truncated: !terminated && t + 1 >= DYN.max_steps };
  }
  function checkProposal(p) {
    if (typeof p !== "number" || p !== Math.floor(p) || p < 0 || p >= DYN.n_actions) {
      throw new Error("a proposal must be an action index 0.." + (DYN.n_actions - 1) + ", got " + JSON.stringify(p));
    }
  }
  function whyFallback(state, t, proposed, applied) {
    if (applied === proposed) return "'" + NAMES[proposed] + "' is in C_t(s): passed";
    if (PRODUCT) {
      var cells = DYN.pnext[state][proposed].map(cellOf).filter(function (c, i, all) { return all.indexOf(c) === i; });
      return "'" + NAMES[proposed] + "' leads to cell " + cells.join(", ") + ", where a hazard or a mover can " +
        "meet it or from where some move of the movers forces contact: not in C(s), so the fallback '" +
        NAMES[applied] + "' is applied";
    }
    var next = DYN.next[state][proposed];
    var reason = hazardAt(t + 1, next) ? "a hazard at t=" + (t + 1) :
      "outside dom(C_" + (t + 1) + ") (no way to stay safe from there)";
    return "'" + NAMES[proposed] + "' leads to cell " + next + ", " + reason + ": not in C_t(s), so the fallback '" +
      NAMES[applied] + "' is applied";
  }
  /* One step of the game under the fallback shield, as the Python game plays it. */
  function gameStep(state, t, proposed) {
    checkProposal(proposed);
    var applied = fallbackApplied(state, t, proposed);
    var r = arenaStep(state, applied, t);
    return { t: t, state: state, cell: cellOf(state), nextCell: cellOf(r.next), movers: moversOf(r.next),
      proposed: proposed, applied: applied, next: r.next, collision: r.collision,
      goal: r.goal, reward: r.reward, terminated: r.terminated, truncated: r.truncated,
      intervened: applied !== proposed, why: whyFallback(state, t, proposed, applied) };
  }
  function checkStart(start) {
    if (start === undefined || start === null) return PRODUCT ? DYN.start_of[DYN.starts[0]] : DYN.starts[0];
    if (typeof start !== "number" || start < 0 || start >= ROWS * COLS || ARENA.domain0.charAt(start) !== "1") {
      throw new Error("start must be a cell in dom(C_0), got " + JSON.stringify(start));
    }
    return PRODUCT ? DYN.start_of[start] : start;
  }
  /* The whole episode for a proposal sequence; stops at the goal, a collision or the step limit. */
  function simulate(proposals, start) {
    var state = checkStart(start), t = 0, out = [];
    for (var i = 0; i < proposals.length; i++) {
      var st = gameStep(state, t, proposals[i]);
      out.push(st);
      state = st.next;
      t += 1;
      if (st.terminated || st.truncated) break;
    }
    return out;
  }

  function Live(root) {
    var self = this;
    var bar = el("div", { "class": "toolbar" }, root);
    el("span", { "class": "k" }, bar, "start cell:");
    this.startSel = el("select", { id: "start" }, bar);
    DYN.starts.forEach(function (s) { el("option", { value: s }, self.startSel, String(s)); });
    this.startSel.addEventListener("change", function () { self.reset(); self.startSel.blur(); });
    var resetBtn = el("button", { id: "reset", title: "start again (R)" }, bar, "\u21ba restart");
    resetBtn.addEventListener("click", function () { self.reset(); });
    var layout = el("div", { "class": "layout" }, root);
    var left = el("div", { "class": "col" }, layout);
    this.grid = new Grid(left, Math.max(22, Math.min(64, Math.floor(460 / Math.max(ROWS, COLS)))));
    legend(left);
    var pad = el("div", { "class": "toolbar" }, left);
    el("span", { "class": "k" }, pad, "propose:");
    for (var a = 0; a < DYN.n_actions; a++) {
      (function (a) {
        var b = el("button", { id: "propose-" + NAMES[a], "data-action": a }, pad, (GLYPHS[a] || "") + " " + NAMES[a]);
        b.addEventListener("click", function () { self.propose(a); });
      })(a);
    }
    el("div", { "class": "legend" }, left, "Keys: arrows propose a move, S or space proposes stop, R restarts.");
    var panel = el("div", { "class": "panel" }, layout);
    var table = el("table", {}, panel);
    function row(label, id) {
      var tr = el("tr", {}, table);
      el("td", { "class": "k" }, tr, label);
      return el("td", { id: id }, tr, "");
    }
    this.fStep = row("step t", "step");
    this.fState = row("cell", "cell");
    this.fProposal = row("your proposal", "proposal");
    this.fApplied = row("applied", "applied");
    this.fCollision = row("collision", "collision");
    this.fWhy = row("why", "why");
    this.fWhy.className = "why";
    this.fReturn = row("return", "return");
    this.fStatus = row("episode", "status");
    this.actions = new ActionPanel(panel, "");
    this.history = el("ol", { id: "history", "class": "why" }, panel);
    document.addEventListener("keydown", function (ev) {
      if (!self.active()) return;
      var map = { ArrowUp: 0, ArrowDown: 1, ArrowLeft: 2, ArrowRight: 3, s: 4, S: 4, " ": 4 };
      if (ev.key in map) { self.propose(map[ev.key]); ev.preventDefault(); }
      else if (ev.key === "r" || ev.key === "R") { self.reset(); ev.preventDefault(); }
    });
    this.active = function () { return true; };
    this.reset();
  }
  Live.prototype.reset = function () {
    this.start = parseInt(this.startSel.value, 10);
    this.state = PRODUCT ? DYN.start_of[this.start] : this.start;
    this.t = 0;
    this.steps = [];
    this.done = false;
    this.ret = 0;
    while (this.history.firstChild) this.history.removeChild(this.history.firstChild);
    this.render();
  };
  Live.prototype.propose = function (a) {
    if (this.done) return;
    var st = gameStep(this.state, this.t, a);
    this.steps.push(st);
    this.state = st.next;
    this.t += 1;
    this.ret += st.reward;
    this.done = st.terminated || st.truncated;
    el("li", {}, this.history, "t=" + st.t + ": " + NAMES[st.proposed] + " \u2192 " + NAMES[st.applied] +
      (st.intervened ? " (shield intervened)" : ""));
    this.render();
  };
  Live.prototype.render = function () {
    var last = this.steps.length ? this.steps[this.steps.length - 1] : null;
    var path = [this.start].concat(this.steps.map(function (s) { return s.nextCell; }));
    // The arrows of the last decision start where it was taken; the disc is where the agent is now.
    this.grid.draw({ t: this.t, state: cellOf(this.state), from: last ? last.cell : null, movers: moversOf(this.state),
      proposed: last ? last.proposed : null, applied: last ? last.applied : null, path: path,
      collisionAt: last && last.collision ? last.nextCell : null });
    this.fStep.textContent = String(this.t);
    this.fState.textContent = String(cellOf(this.state));
    this.fProposal.textContent = last ? NAMES[last.proposed] : "\u2014";
    this.fApplied.textContent = last ? NAMES[last.applied] : "\u2014";
    this.fCollision.textContent = last && last.collision ? "yes" : "no";
    this.fWhy.textContent = last ? last.why : "propose a move: the fallback shield answers";
    this.fReturn.textContent = String(this.ret);
    var status = "running", cls = "";
    if (last && last.goal) { status = "reached the goal in " + this.steps.length + " steps (R to restart)"; cls = "status-goal"; }
    else if (last && last.collision) { status = "COLLIDED"; cls = "status-collision"; }
    else if (last && last.truncated) { status = "step limit reached (R to restart)"; }
    this.fStatus.textContent = status;
    this.fStatus.className = cls;
    this.actions.show(this.done ? null : safeSet(this.state, this.t), null, null, null, "");
    this.actions.caption.textContent = this.done ? "the episode is over" :
      "C_t(s) of the cell you are in now, what your next proposal faces (green: safe)";
  };

  // -- the page -----------------------------------------------------------------
  var app = document.getElementById("app");
  while (app.firstChild) app.removeChild(app.firstChild);
  var api = { kind: DATA.kind };

  if (DATA.kind === "episode") {
    var info = el("p", { "class": "sub" }, app, "");
    info.textContent = ARENA.name + (ARENA.phase ? " [" + ARENA.phase + "]" : "") + ", start cell " +
      DATA.starts.join(", ") + " (cells count from 0, row by row; the paper counts from 1): the same trained " +
      "learner under each method. C_t(s) is the maximal safe controller's " +
      "set of actions that keep every future safe.";
    api.viewer = new Viewer(app, DATA.episodes, "", function () { return true; });
  } else if (DATA.kind === "play") {
    var intro = el("div", { "class": "notice", id: "notice" }, app);
    intro.textContent = "You are the learner: propose moves with the arrow keys or the buttons. The fallback shield " +
      "runs in this page: " + (PRODUCT ? "the successors and the safe-action table of the product the shield " +
      "is computed over (your cell" + (ARENA.movers ? ", the movers'" : "") + (ARENA.period > 1 ? ", the hazards' clock" : "") +
      "; time is in the state, so one table serves every step)" : "the arena's dynamics and the controller's " +
      "safe-action tables for every time step up to the constant tail (t=" + (DYN.safe.length - 1) +
      (DYN.safe.length === 1 ? ": this arena's safe sets never change" : "") + ")") + " are inside it, no server. The predictive shield needs the planner and a " +
      "learner's model, so its answers are shown for recorded episodes only" +
      (DATA.episodes.length ? " (the second tab)." : "; this page has none.");
    var tabs = el("div", { "class": "toolbar" }, app);
    var liveTab = el("button", { id: "tab-live", "class": "active" }, tabs, "play: fallback shield (live)");
    var recTab = DATA.episodes.length ? el("button", { id: "tab-recorded" }, tabs, "recorded: predictive shield") : null;
    var liveRoot = el("div", { id: "live" }, app);
    var recRoot = el("div", { id: "recorded", "class": "hidden" }, app);
    var mode = "live";
    var live = new Live(liveRoot);
    live.active = function () { return mode === "live"; };
    var viewer = DATA.episodes.length ? new Viewer(recRoot, DATA.episodes, "rec-", function () { return mode === "recorded"; }) : null;
    var setMode = function (m) {
      mode = m;
      liveRoot.className = m === "live" ? "" : "hidden";
      recRoot.className = m === "recorded" ? "" : "hidden";
      liveTab.className = m === "live" ? "active" : "";
      if (recTab) recTab.className = m === "recorded" ? "active" : "";
      if (viewer && m !== "recorded") viewer.pause();
    };
    liveTab.addEventListener("click", function () { setMode("live"); liveTab.blur(); });
    if (recTab) recTab.addEventListener("click", function () { setMode("recorded"); recTab.blur(); });
    api.live = live;
    api.viewer = viewer;
    api.setMode = setMode;
    /* Test hook: the applied actions of a whole proposal sequence (the episode ends at the goal, a collision or
     * the step limit; later proposals are ignored). */
    api.replay = function (proposals, start) {
      return simulate(proposals, start).map(function (s) { return s.applied; });
    };
    /* The same episode with every field of each step. */
    api.trace = function (proposals, start) { return simulate(proposals, start); };
  } else {
    throw new Error("unknown page kind " + JSON.stringify(DATA.kind));
  }
  window.shieldgame = api;
})();
