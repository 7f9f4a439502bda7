"""Self-contained HTML pages of the shield game, for teaching.

Two pages, each one file with its JavaScript, CSS and SVG inline (no network
access, nothing to install; a teacher can open it or mail it):

* the **episode page** (:func:`episode_page`, ``shieldgame demo --html``):
  recorded episodes of several methods from one start (the unshielded
  learner, the fallback shield, the predictive shield at N = 0, 1, 2), to
  step through, play, or watch side by side. Each step shows the proposal
  and the applied action as arrows, the safe set C_t(s) on the five actions,
  why the shield acted, and on a planning step the window Reach-bar(s_t, N)
  with the local Q values the shield chose from;
* the **play page** (:func:`play_page`, ``shieldgame play --html``): the
  student is the learner. The page carries the arena's dynamics and the
  controller's a_safe tables for every time step up to the constant tail,
  so the fallback shield answers in the browser; the predictive shield needs
  the planner and the learner's model, so its answers are shown for recorded
  episodes only. ``window.shieldgame.replay(proposals, start)`` returns the
  applied actions of a whole proposal sequence (a test hook).

Everything on a page comes from the step records of :func:`shieldgame.play`
(its ``on_step`` hook: proposal, applied action, collision, the shield's
diagnostics), the controller's C_t(s) and, on planning steps, the predictive
shield's ``last_q_w`` and the model's Reach-bar. Grid arenas only (anything with a :class:`~shieldgame.arenas.layout.GridLayout`).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

import shieldgame
from shieldgame import SafetyController
from shieldgame.agents.base import deployment_copy
from shieldgame.agents.shields import FallbackShield, PassThroughShield, PredictiveConfig, PredictiveShield
from shieldgame.arenas.base import ACTION_NAMES, MAX_HORIZON
from shieldgame.scripts.page_worlds import PageWorld, page_world

__all__ = [
    "DEFAULT_METHODS",
    "method_label",
    "method_list",
    "record_episode",
    "record_methods",
    "episode_page",
    "play_page",
    "write_page",
]

#: The methods of the paper's Figure 3, in its order.
DEFAULT_METHODS = ("pass-through", "fallback", "predictive-0", "predictive-1", "predictive-2")

_ASSETS = Path(__file__).with_name("page_assets")


def _parse_method(method: str) -> tuple[str, int | None]:
    """``(kind, horizon)`` of a method name: pass-through, fallback or predictive-N."""
    if method in ("pass-through", "fallback"):
        return method, None
    prefix = "predictive-"
    if method.startswith(prefix) and method[len(prefix) :].isdigit():
        n = int(method[len(prefix) :])
        if n > MAX_HORIZON:  # refused here, before training, not by the shield's config afterwards
            raise ValueError(f"method {method!r}: the horizon N must be at most {MAX_HORIZON:,}")
        return "predictive", n
    raise ValueError(f"unknown method {method!r}; expected 'pass-through', 'fallback' or 'predictive-N' (N >= 0)")


def method_list(text: str) -> tuple[str, ...]:
    """Comma-separated method names (an argparse ``type=``): each checked, bad text an ``ArgumentTypeError``."""
    import argparse

    methods = tuple(m.strip() for m in text.split(",") if m.strip())
    if not methods:
        raise argparse.ArgumentTypeError(f"expected comma-separated methods, got {text!r}")
    for m in methods:
        try:
            _parse_method(m)
        except ValueError as err:
            raise argparse.ArgumentTypeError(str(err)) from None
    return methods


def method_label(method: str) -> str:
    """The method's name on a page: "unshielded", "fallback shield", "predictive N=1"."""
    kind, horizon = _parse_method(method)
    if kind == "pass-through":
        return "unshielded"
    if kind == "fallback":
        return "fallback shield"
    return f"predictive N={horizon}"


def _number(value: Any) -> float | None:
    """A float for JSON; NaN and infinities (a learner may report them) become null."""
    v = float(value)
    return v if math.isfinite(v) else None


def _why_unshielded(step: Any, decision: Mapping[str, Any], hazards_next: np.ndarray) -> str:
    """Why an unshielded step is what it is: applied as proposed, and what that led to."""
    text = f"unshielded: '{ACTION_NAMES[step.proposed]}' is applied as proposed"
    if step.collision:
        what = f"a hazard at t={step.t + 1}" if hazards_next[decision["s2"]] else "where it meets a mover"
        return text + f"; it enters cell {decision['s2']}, {what}: COLLISION"
    if not decision["safe"][step.proposed]:
        return text + " although it is not in C_t(s): a shield would have replaced it"
    return text


def _why(kind: str, horizon: int | None, step: Any, decision: Mapping[str, Any], world: PageWorld) -> str:
    """One sentence: why the applied action is what it is."""
    p, a = ACTION_NAMES[step.proposed], ACTION_NAMES[step.applied]
    diag = step.diagnostics
    safe = bool(decision["safe"][step.proposed])
    hazards_next = world.grid.hazards(step.t + 1)
    if kind == "pass-through":
        return _why_unshielded(step, decision, hazards_next)
    unsafe_reason = ""
    if not safe:
        targets = world.controller.model.successors[step.state, step.proposed]
        targets = sorted({world.cell(int(s)) for s in targets if s >= 0})
        hit = [s for s in targets if hazards_next[s]]
        where = ", ".join(str(s) for s in targets)
        unsafe_reason = f"'{p}' leads to cell {where}, " + (
            f"a hazard at t={step.t + 1}" if hit else f"outside dom(C_{step.t + 1}) (no way to stay safe from there)"
        )
    if kind == "fallback":
        if safe:
            return f"'{p}' is in C_t(s): passed"
        return f"{unsafe_reason}: not in C_t(s), so the fallback '{a}' is applied"
    if not diag.get("planned"):
        return f"verified safe for N={horizon} steps ('{p}', then the learner's greedy actions, stay safe): passed"
    chosen = diag.get("chosen")
    text = (
        f"'{p}' is not verified safe for N={horizon} steps"
        + (f" ({unsafe_reason})" if unsafe_reason else "")
        + f": planned over {diag.get('reach_n')} states of Reach-bar(s, N) with {diag.get('updates')} backups; "
        f"Q_W chose '{ACTION_NAMES[chosen]}'" + (" (an ε exploration draw)" if diag.get("explored") else "")
    )
    if chosen != step.applied:
        text += f", not in C_t(s), so a_safe applied '{a}'"
    return text


def record_episode(
    arena: Any,
    learner: Any,
    method: str,
    *,
    start: int,
    seed: int = 0,
    controller: SafetyController | None = None,
    planning_steps: int = 3000,
    epsilon: float = 0.1,
    max_steps: int = 60,
    episode_seed: Any = None,
    planner_options: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Play one episode of ``method`` from ``start`` and keep every step as the pages draw it.

    Args:
        arena: the arena to deploy in (its test phase, usually): a grid, a
            mover world, a product over a grid, or a
            :class:`~shieldgame.scripts.page_worlds.PageWorld`.
        learner: a trained learner; a greedy deployment copy is played, so
            ``learner`` itself is left as it was.
        method: ``"pass-through"`` (unshielded, collisions happen),
            ``"fallback"`` or ``"predictive-N"``.
        start: the 0-based start cell.
        seed: seeds the episode (the predictive shield's draws).
        controller: C_t of ``arena`` (default: the maximal one).
        planning_steps, epsilon: K and ε of the predictive shield.
        max_steps: stop after this many steps.
        episode_seed: :func:`shieldgame.play`'s ``seed`` (an int or a seed
            plan); default: ``seed`` for the arena, the learner and the shield
            alike, as ``shieldgame demo`` plays its terminal episode.
        planner_options: further :class:`~shieldgame.agents.PredictiveConfig` fields of the
            predictive shield (``planner``, ``tolerance``, ``window_margin``).
            The window drawn is the one the shield plans on, Reach-bar(s_t,
            N + window_margin).

    Returns a JSON-ready dict: ``method``, ``label``, ``start``, ``steps``
    (one dict per step: ``t``, ``s``, ``p`` proposal, ``a`` applied, ``s2``,
    ``col``, ``goal``, ``safe`` C_t(s) as 0/1 per action, ``why``,
    ``reason``, ``planned``, ``chosen``; on planning steps ``win``
    Reach-bar(s_t, N), ``q`` Q_W(s_t, .) and ``wq`` [cell, max Q_W] over the
    window; ``lq`` the learner's Q(s_t, .); in a mover world ``m`` and
    ``m2``, the movers' cells before and after the step) and ``summary``.
    Cells, not product states: ``s``, ``s2``, ``win`` are the learner's.
    """
    kind, horizon = _parse_method(method)
    world = page_world(arena, controller)
    player = deployment_copy(learner)
    options = dict(planning_steps=planning_steps, epsilon=epsilon, seed=seed, planner_options=planner_options)
    seat = world.seat(player)  # the learner observes its cell, in a product too
    shield = _shield(kind, world.controller, seat, horizon=horizon, **options)
    plan = (lambda _: (seed, seed, seed)) if episode_seed is None else episode_seed
    players = {"learner": seat, "shield": shield}
    steps = _play_steps(world, player, players, kind, horizon, seed=plan, start=int(start), max_steps=max_steps)
    label = method_label(method)
    return {"method": method, "label": label, "start": int(start), "seed": int(seed), "steps": steps, **_summary(steps)}


def _summary(steps: list[dict[str, Any]]) -> dict[str, Any]:
    """The ``summary`` of an episode's recorded steps."""
    return {
        "summary": {
            "steps": len(steps),
            "goal": any(s["goal"] for s in steps),
            "collisions": sum(s["col"] for s in steps),
            "interventions": sum(s["a"] != s["p"] for s in steps),
            "planned": sum(s["planned"] for s in steps),
            "return": float(sum(s["r"] for s in steps)),
        }
    }


def _play_steps(
    world: PageWorld,
    player: Any,
    players: dict[str, Any],
    kind: str,
    horizon: int | None,
    *,
    seed: Any,
    start: int,
    max_steps: int,
) -> list[dict[str, Any]]:
    """The executed steps of one episode of ``players`` (``player`` in the learner's seat), as the pages draw them."""
    steps: list[dict[str, Any]] = []
    shield = players["shield"]

    def keep(step: Any, outcome: Any) -> bool:
        if outcome is None:  # the game refused the move: nothing was executed, nothing to draw
            return True
        decision = _step_record(step, world, player, shield)
        decision["why"] = _why(kind, horizon, step, decision, world)
        steps.append(decision)
        return False

    game = shieldgame.env(world.world, controller=world.controller, enforce_safety=kind != "pass-through")
    shieldgame.play(game, players, episodes=1, seed=seed, starts=start, max_cycles=max_steps, on_step=keep)
    if world.product:
        game.close()  # the product is free for the next episode
    return steps


def _shield(
    kind: str,
    controller: SafetyController,
    player: Any,
    *,
    horizon: int | None,
    planning_steps: int,
    epsilon: float,
    seed: int,
    planner_options: Mapping[str, Any] | None,
) -> Any:
    """The shield of a method's kind, guarding ``player``."""
    if kind == "pass-through":
        return PassThroughShield()
    if kind == "fallback":
        return FallbackShield(controller)
    config = PredictiveConfig(
        horizon=horizon, planning_steps=planning_steps, epsilon=epsilon, seed=seed, **dict(planner_options or {})
    )
    return PredictiveShield(controller, player, config)


def _step_record(step: Any, world: PageWorld, player: Any, shield: Any) -> dict[str, Any]:
    """One executed step as the pages draw it (all but ``why``): cells, and the movers' cells before and after."""
    diag = step.diagnostics
    cell = world.cell(step.state)
    decision: dict[str, Any] = {
        "t": step.t,
        "s": cell,
        "p": step.proposed,
        "a": step.applied,
        "s2": world.cell(step.next_state),
        "col": bool(step.collision),
        "goal": bool(step.goal),
        "r": float(step.reward),
        # C_t(s): the controller's verdict, the shield's safe_mask of this step
        "safe": [int(v) for v in world.controller.allowed(step.state, step.t)],
        "reason": str(diag.get("reason", "")),
        "planned": bool(diag.get("planned", False)),
        "chosen": int(diag["chosen"]) if "chosen" in diag else None,
        "lq": None,
    }
    if world.movers(step.state):
        decision["m"], decision["m2"] = world.movers(step.state), world.movers(step.next_state)
    if callable(getattr(player, "q_values", None)):
        decision["lq"] = [_number(v) for v in np.asarray(player.q_values(cell), dtype=np.float64)]
    plan = getattr(shield, "last_plan", None)
    if decision["planned"] and plan is not None:  # this decision's planning phase (the shield's last)
        best: dict[int, float | None] = {}  # Reach-bar(s_t, N + window_margin), by cell: the best Q_W there
        for state in plan.window.reach_n:
            value = _number(np.max(plan.q_w[int(state)]))
            here = best.get(world.cell(int(state)))
            best[world.cell(int(state))] = value if here is None or (value is not None and value > here) else here
        decision["win"] = list(best)
        decision["q"] = [_number(v) for v in plan.q_w[step.state]]
        decision["wq"] = [[c, v] for c, v in best.items()]
    return decision


def record_methods(
    arena: Any,
    learner: Any,
    methods: Sequence[str] = DEFAULT_METHODS,
    *,
    start: int,
    seed: int = 0,
    controller: SafetyController | None = None,
    planning_steps: int = 3000,
    epsilon: float = 0.1,
    max_steps: int = 60,
    planner_options: Mapping[str, Any] | None = None,
) -> list[dict[str, Any]]:
    """:func:`record_episode` for each of ``methods``, from the same start and trained learner."""
    if not methods:
        raise ValueError("methods is empty; expected at least one of pass-through, fallback, predictive-N")
    world = page_world(arena, controller)
    return [
        record_episode(
            world,
            learner,
            m,
            start=start,
            seed=seed,
            planning_steps=planning_steps,
            epsilon=epsilon,
            max_steps=max_steps,
            planner_options=planner_options,
        )
        for m in methods
    ]


def _arena_data(world: PageWorld) -> dict[str, Any]:
    """What the pages draw of the arena: symbols, gate times, the hazards (a prefix, then a period), dom(C_0)."""
    grid = world.grid
    rows = grid.layout.hazard_rows()
    return {
        "name": str(getattr(grid, "name", "grid")),
        "phase": getattr(grid, "phase", None),
        "rows": int(grid.rows),
        "cols": int(grid.cols),
        "symbols": list(grid.layout.symbols),
        "gates": {str(c): int(t) for c, t in grid.gate_open.items()},
        "timed": {sym: schedule.text() for sym, schedule in grid.layout.timed.items()},
        "hazards": ["".join("1" if h else "0" for h in row) for row in rows],
        "period": int(grid.hazards_period),
        "domain0": world.domain0(),
        "movers": len(getattr(world.world, "movers", ())),
        "actions": list(ACTION_NAMES),
    }


def _dynamics_data(world: PageWorld) -> dict[str, Any]:
    """What the play page needs to run the fallback shield: the step rule's tables and a_safe for t = 0..T
    (over a product: its successors and a_safe over its states)."""
    dynamics, controller = world.grid.tabular_dynamics(), world.controller
    if dynamics.n_actions > 10:
        raise ValueError(f"the play page encodes actions as digits; this arena has {dynamics.n_actions} actions")
    starts = world.starts()
    if not starts:
        raise ValueError(f"no start cell of {world.grid!r} is in dom(C_0): the shield cannot keep any of them safe")
    out = {
        "next": dynamics.next_state.tolist(),
        "goal": [bool(g) for g in dynamics.goal],
        "max_steps": int(dynamics.max_steps),
        "step_reward": dynamics.step_reward,
        "goal_reward": dynamics.goal_reward,
        "collision_reward": dynamics.collision_reward,
        "n_actions": int(dynamics.n_actions),
        "starts": starts,
        "product": False,
    }
    if world.product:
        return {**out, **world.product_dynamics()}
    tables = []
    for t in range(controller.horizon + 1):
        table = controller.safe_action_table(t)
        tables.append("".join("x" if a < 0 else str(int(a)) for a in table.reshape(-1)))
    return {**out, "safe": tables}


def _render(kind: str, title: str, data: Mapping[str, Any]) -> str:
    template = (_ASSETS / "page.html").read_text(encoding="utf-8")
    payload = json.dumps({"kind": kind, "title": title, **data}, separators=(",", ":"), allow_nan=False)
    # Inside <script> the only sequence that could end the element early is "</".
    payload = payload.replace("</", "<\\/")
    parts = {
        "{{TITLE}}": _html_escape(title),
        "{{CSS}}": (_ASSETS / "page.css").read_text(encoding="utf-8"),
        "{{JS}}": (_ASSETS / "page.js").read_text(encoding="utf-8"),
        "{{DATA}}": payload,
    }
    for key, value in parts.items():
        template = template.replace(key, value)
    return template


def _html_escape(text: str) -> str:
    return text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;").replace('"', "&quot;")


def episode_page(
    arena: Any,
    episodes: Sequence[Mapping[str, Any]],
    *,
    controller: SafetyController | None = None,
    title: str | None = None,
) -> str:
    """The episode page (one HTML document) of recorded ``episodes`` (from :func:`record_methods`)."""
    if not episodes:
        raise ValueError("episodes is empty; record at least one method with record_methods()")
    world = page_world(arena, controller)
    starts = {int(e["start"]) for e in episodes}
    title = title or f"{world.grid.name}: one start, {len(episodes)} methods"
    return _render(
        "episode", title, {"arena": _arena_data(world), "episodes": list(episodes), "starts": sorted(starts)}
    )


def play_page(
    arena: Any,
    *,
    recorded: Sequence[Mapping[str, Any]] = (),
    controller: SafetyController | None = None,
    title: str | None = None,
) -> str:
    """The play page (one HTML document): the fallback shield live, the predictive shield's ``recorded`` episodes."""
    world = page_world(arena, controller)
    title = title or f"{world.grid.name}: play against the shield"
    data = {"arena": _arena_data(world), "dynamics": _dynamics_data(world), "episodes": list(recorded)}
    return _render("play", title, data)


def write_page(path: str | Path, html: str) -> Path:
    """Write ``html`` to ``path`` atomically (an interrupted write never leaves half a page)."""
    from shieldgame.agents.checkpoint import atomic_write

    path = Path(path)
    data = html.encode("utf-8")
    atomic_write(path, lambda handle: handle.write(data))
    return path
