"""Deterministic gridworlds built from ASCII maps.

A :class:`GridArena` is a gymnasium ``Env`` whose world is a rectangular grid
read from an ASCII map. It also implements the :class:`arenas.base.SafetyRelevant`
protocol, so the safety core can build the paper's model F and safe sets S_t
from it without knowing anything about grids.

## Map legend

| symbol | cell  | meaning                                                  |
|--------|-------|----------------------------------------------------------|
| ``.``  | free  |                                                          |
| ``S``  | start | a free cell that ``reset`` may draw as the initial state |
| ``G``  | goal  | reaching it ends the episode with the goal bonus         |
| ``X``  | hazard| entering it is a collision and ends the episode          |
| ``D``  | gate  | a hazard while closed (``t < gate_open``), free after    |
| ``#``  | wall  | blocks movement; bumping into it is not a collision      |

A map file may start with header lines: ``;`` starts a comment and
``@key: value`` sets a directive. The only directive is ``gate_open``: either
one integer (the open time of every ``D``) or comma-separated
``cell=time`` pairs with 0-based cell indices (``@gate_open: 15=3, 20=5``).

## The environment

| property          | value                                                        |
|-------------------|--------------------------------------------------------------|
| Action space      | ``Discrete(5)``: 0 up, 1 down, 2 left, 3 right, 4 stop       |
| Observation space | ``Discrete(rows * cols)``: the 0-based row-major cell index  |
| Starting state    | ``options={"start": cell}`` or a uniform draw over ``S`` cells|
| Reward            | -1 per step; +50 more on reaching ``G``; -50 more on a collision |
| Termination       | reaching ``G`` or entering a hazard (``X``, a closed ``D``)  |
| Truncation        | after ``max_steps`` steps (default 1000)                     |
| Render modes      | ``"ansi"``, ``"rgb_array"``                                  |

Moving off the grid or into a wall leaves the agent in place. Time: ``reset``
gives ``t = 0`` and every ``step`` adds one; the hazard check of a step uses the
arrival time, i.e. the state at time ``t`` must not be in ``hazards(t)``.

``info`` of ``reset`` and ``step`` is ``{"t": t, "collision": bool,
"hazards": bool (S,) mask at t, "goal": bool}``.

The step rule lives in one place, :func:`shieldgame.arenas.dynamics.tabular_step`,
over the arrays that compiled trainers read from :meth:`GridArena.tabular_dynamics`.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from shieldgame.arenas.base import ACTION_NAMES, DOWN, LEFT, MOVES, RIGHT, STOP, UP, integer, time_step
from shieldgame.arenas.dynamics import (
    COLLISION_REWARD, DEFAULT_MAX_STEPS, GOAL_REWARD, STEP_REWARD, StepResult, TabularDynamics, tabular_step,
)
from shieldgame.arenas.render import ansi_frame, rgb_frame
from shieldgame.arenas.budget import check_time_tables

__all__ = [
    "UP",
    "DOWN",
    "LEFT",
    "RIGHT",
    "STOP",
    "ACTION_NAMES",
    "MOVES",
    "LEGEND",
    "DEFAULT_MAX_STEPS",
    "STEP_REWARD",
    "GOAL_REWARD",
    "COLLISION_REWARD",
    "GridLayout",
    "TabularDynamics",
    "StepResult",
    "GridArena",
    "parse_map",
    "paper_to_cell",
    "cell_to_paper",
    "optimal_steps",
    "optimal_path",
]

FREE, START, GOAL, HAZARD, GATE, WALL = ".", "S", "G", "X", "D", "#"
LEGEND: dict[str, str] = {
    FREE: "free",
    START: "start (free)",
    GOAL: "goal",
    HAZARD: "hazard",
    GATE: "gate (hazard while closed)",
    WALL: "wall",
}

_DIRECTIVE = re.compile(r"^@\s*([A-Za-z_][A-Za-z0-9_]*)\s*:\s*(.*?)\s*$")

GateOpen = int | Mapping[int, int]


# --------------------------------------------------------------------------
# cell numbering


def paper_to_cell(number: int, n_cells: int | None = None) -> int:
    """The 0-based cell index of the paper's 1-based, row-major cell ``number``.

    With ``n_cells`` the number is also checked against the grid size.
    """
    n = integer(number, "paper cell number")
    if n < 1 or (n_cells is not None and n > n_cells):
        upper = "" if n_cells is None else f"..{n_cells}"
        raise ValueError(f"paper cell number must be in 1{upper}, got {n}")
    return n - 1


def cell_to_paper(cell: int, n_cells: int | None = None) -> int:
    """The paper's 1-based cell number of the 0-based cell index ``cell``."""
    c = integer(cell, "cell index")
    if c < 0 or (n_cells is not None and c >= n_cells):
        upper = "" if n_cells is None else f"..{n_cells - 1}"
        raise ValueError(f"cell index must be in 0{upper}, got {c}")
    return c + 1


# --------------------------------------------------------------------------
# layout


@dataclass(frozen=True)
class GridLayout:
    """A parsed ASCII map: the grid of symbols and the gate schedule.

    ``gate_open`` maps every gate cell (0-based index) to the first time step
    at which it is open; it is empty when the map has no ``D``.
    """

    rows: int
    cols: int
    symbols: tuple[str, ...]  # one string per row
    gate_open: Mapping[int, int] = field(default_factory=dict)
    name: str = "grid"

    def __post_init__(self) -> None:
        if self.rows < 1 or self.cols < 1:
            raise ValueError(f"grid must be at least 1x1, got {self.rows}x{self.cols}")
        if len(self.symbols) != self.rows or any(len(r) != self.cols for r in self.symbols):
            raise ValueError(
                f"symbols must be {self.rows} rows of {self.cols} characters, "
                f"got row lengths {[len(r) for r in self.symbols]}"
            )
        for r, row in enumerate(self.symbols):
            for c, ch in enumerate(row):
                if ch not in LEGEND:
                    raise ValueError(
                        f"unknown map symbol {ch!r} at row {r}, col {c}; "
                        f"expected one of {''.join(LEGEND)!r}"
                    )
        flat = self.flat
        if START not in flat:
            raise ValueError(f"map {self.name!r} has no start cell ({START!r}); expected at least one")
        if GOAL not in flat:
            raise ValueError(f"map {self.name!r} has no goal cell ({GOAL!r}); expected at least one")
        gates = {i for i, ch in enumerate(flat) if ch == GATE}
        schedule = dict(self.gate_open)
        for cell, time in schedule.items():
            if cell not in gates:
                what = (
                    f"a {LEGEND[flat[cell]]!r} cell ({flat[cell]!r})"
                    if isinstance(cell, int) and 0 <= cell < len(flat)
                    else "not a cell of the grid"
                )
                raise ValueError(
                    f"gate_open names cell {cell!r}, which is {what}; expected one of the "
                    f"gate cells {sorted(gates)}"
                )
            time_step(time, f"gate_open time of cell {cell}")
        missing = sorted(gates - schedule.keys())
        if missing:
            raise ValueError(
                f"map {self.name!r} has gate cells {missing} without an open time; "
                "expected a gate_open schedule (an int for every gate, or cell=time pairs)"
            )
        object.__setattr__(self, "gate_open", {int(k): int(v) for k, v in sorted(schedule.items())})
        if self.gate_open:  # every table of the world has a layer per time step up to the last opening
            cell, latest = max(self.gate_open.items(), key=lambda item: item[1])
            check_time_tables(f"map {self.name!r}: gate_open time {latest:,} of cell {cell}", latest,
                              self.rows * self.cols, len(MOVES))

    # -- views -------------------------------------------------------------

    @property
    def flat(self) -> str:
        """All symbols, row-major."""
        return "".join(self.symbols)

    @property
    def n_cells(self) -> int:
        return self.rows * self.cols

    def cells_of(self, symbol: str) -> np.ndarray:
        """int64 indices of the cells showing ``symbol``."""
        return np.array([i for i, ch in enumerate(self.flat) if ch == symbol], dtype=np.int64)

    def mask_of(self, symbol: str) -> np.ndarray:
        """bool (S,) mask of the cells showing ``symbol``."""
        return np.frombuffer(self.flat.encode("ascii"), dtype=np.uint8) == ord(symbol)

    def rowcol(self, cell: int) -> tuple[int, int]:
        """(row, col) of the 0-based cell index."""
        c = integer(cell, "cell index")
        if not 0 <= c < self.n_cells:
            raise ValueError(f"cell index must be in 0..{self.n_cells - 1}, got {c}")
        return divmod(c, self.cols)

    def cell(self, row: int, col: int) -> int:
        """0-based cell index of (row, col)."""
        r, c = integer(row, "row"), integer(col, "col")
        if not (0 <= r < self.rows and 0 <= c < self.cols):
            raise ValueError(
                f"(row, col) must be within {self.rows}x{self.cols}, got ({r}, {c})"
            )
        return r * self.cols + c

    def with_gate_open(self, gate_open: GateOpen | None) -> GridLayout:
        """A copy with a new gate schedule (``None`` keeps the current one)."""
        if gate_open is None:
            return self
        return GridLayout(self.rows, self.cols, self.symbols, _expand_gate_open(self, gate_open), self.name)

    def to_text(self) -> str:
        """The map in the file format (round-trips through :func:`parse_map`)."""
        lines = [f"; {self.name}"]
        if self.gate_open:
            pairs = ", ".join(f"{k}={v}" for k, v in self.gate_open.items())
            lines.append(f"@gate_open: {pairs}")
        return "\n".join([*lines, *self.symbols]) + "\n"


def _expand_gate_open(layout_like: Any, gate_open: GateOpen) -> dict[int, int]:
    """An int or a mapping as a full {gate cell: open time} schedule."""
    flat = layout_like.flat if isinstance(layout_like, GridLayout) else layout_like
    gates = [i for i, ch in enumerate(flat) if ch == GATE]
    if isinstance(gate_open, Mapping):
        return {integer(k, "gate_open cell"): time_step(v, f"gate_open time of cell {k}") for k, v in gate_open.items()}
    t = time_step(gate_open, "gate_open")
    if not gates:
        raise ValueError(f"gate_open={t} given but the map has no gate cells ({GATE!r})")
    return {g: t for g in gates}


def _parse_gate_directive(value: str) -> GateOpen:
    value = value.strip()
    if re.fullmatch(r"-?\d+", value):
        return int(value)
    out: dict[int, int] = {}
    for part in value.split(","):
        m = re.fullmatch(r"\s*(-?\d+)\s*=\s*(-?\d+)\s*", part)
        if not m:
            raise ValueError(
                f"bad gate_open directive {value!r}; expected an integer or 'cell=time, ...' pairs"
            )
        out[int(m.group(1))] = int(m.group(2))
    return out


def parse_map(text: str, *, name: str = "grid", gate_open: GateOpen | None = None) -> GridLayout:
    """Parse map ``text`` (header lines, then grid rows) into a :class:`GridLayout`.

    ``gate_open`` overrides the map's own ``@gate_open`` directive.
    """
    if not isinstance(text, str):
        raise ValueError(f"map text must be a str, got {type(text).__name__}")
    directives: dict[str, str] = {}
    rows: list[str] = []
    lines = text.splitlines()
    # blank lines are allowed around the grid, not inside it
    for lineno, raw in enumerate(lines, 1):
        line = raw.strip()
        if not rows and (not line or line.startswith(";")):
            continue
        if not rows and line.startswith("@"):
            m = _DIRECTIVE.match(line)
            if not m:
                raise ValueError(f"line {lineno}: bad directive {line!r}; expected '@key: value'")
            key, value = m.group(1), m.group(2)
            if key != "gate_open":
                raise ValueError(f"line {lineno}: unknown directive {key!r}; expected 'gate_open'")
            directives[key] = value
            continue
        if not line:
            if any(rest.strip() for rest in lines[lineno:]):
                raise ValueError(f"line {lineno}: blank line inside the grid of map {name!r}")
            break
        if line.startswith(";") or line.startswith("@"):
            raise ValueError(f"line {lineno}: header line {line!r} after the grid started")
        rows.append(line)
    if not rows:
        raise ValueError(f"map {name!r} has no grid rows")
    widths = sorted({len(r) for r in rows})
    if len(widths) > 1:
        raise ValueError(
            f"map {name!r} is not rectangular: row lengths {[len(r) for r in rows]}; "
            "expected every row to have the same length"
        )
    flat = "".join(rows)
    for i, ch in enumerate(flat):
        if ch not in LEGEND:
            r, c = divmod(i, widths[0])
            raise ValueError(
                f"unknown map symbol {ch!r} at row {r}, col {c} of map {name!r}; "
                f"expected one of {''.join(LEGEND)!r}"
            )
    schedule_src = gate_open if gate_open is not None else (
        _parse_gate_directive(directives["gate_open"]) if "gate_open" in directives else None
    )
    schedule = {} if schedule_src is None else _expand_gate_open(flat, schedule_src)
    return GridLayout(len(rows), widths[0], tuple(rows), schedule, name)


# --------------------------------------------------------------------------
# dynamics


def _geometry(layout: GridLayout) -> np.ndarray:
    """int64 (S, 5): where each action leads, walls and edges blocking."""
    walls = layout.mask_of(WALL)
    s = np.arange(layout.n_cells)
    r, c = np.divmod(s, layout.cols)
    out = np.empty((layout.n_cells, len(MOVES)), dtype=np.int64)
    for a, (dr, dc) in enumerate(MOVES):
        nr, nc = r + dr, c + dc
        inside = (nr >= 0) & (nr < layout.rows) & (nc >= 0) & (nc < layout.cols)
        target = np.where(inside, nr * layout.cols + nc, s)
        out[:, a] = np.where(walls[np.clip(target, 0, layout.n_cells - 1)] & inside, s, target)
    return out


def _hazard_schedule(layout: GridLayout) -> np.ndarray:
    static = layout.mask_of(HAZARD)
    horizon = max(layout.gate_open.values(), default=0)
    sched = np.repeat(static[None, :], horizon + 1, axis=0)
    for cell, open_t in layout.gate_open.items():
        sched[:open_t, cell] = True
    return sched


# --------------------------------------------------------------------------
# the environment


class GridArena(gymnasium.Env):
    """A deterministic gridworld from an ASCII map (see the module docstring).

    Args:
        layout: a :class:`GridLayout` or map text.
        gate_open: overrides the map's gate schedule: an int for every ``D``
            or ``{cell index: open time}``.
        max_steps: truncation limit (default 1000).
        render_mode: ``None``, ``"ansi"`` or ``"rgb_array"``.
        name: the arena's name (used when ``layout`` is text).
        phase: a label (``"train"``/``"test"``) kept for display.
        cell_px: pixel size of a cell in ``rgb_array`` frames.
    """

    metadata = {"render_modes": ["ansi", "rgb_array"], "render_fps": 4}
    #: What each action index means: up, down, left, right, stop (the paper's order).
    action_names: tuple[str, ...] = ACTION_NAMES
    #: The fallback of the post-posed shield: stop.
    fallback_action: int = STOP

    def __init__(
        self,
        layout: GridLayout | str,
        *,
        gate_open: GateOpen | None = None,
        max_steps: int = DEFAULT_MAX_STEPS,
        render_mode: str | None = None,
        name: str | None = None,
        phase: str | None = None,
        cell_px: int = 32,
    ) -> None:
        if isinstance(layout, str):
            layout = parse_map(layout, name=name or "grid", gate_open=gate_open)
        elif isinstance(layout, GridLayout):
            layout = layout.with_gate_open(gate_open)
        else:
            raise ValueError(f"layout must be a GridLayout or map text, got {type(layout).__name__}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}"
            )
        px = integer(cell_px, "cell_px")
        if px < 8:
            raise ValueError(f"cell_px must be >= 8, got {px}")
        self.layout = layout
        self.name = name or layout.name
        self.phase = phase
        self.render_mode = render_mode
        self.cell_px = px
        self._dyn = TabularDynamics(
            next_state=_geometry(layout),
            hazard_schedule=_hazard_schedule(layout),
            goal=layout.mask_of(GOAL),
            start_cells=layout.cells_of(START),
            max_steps=max_steps,
        )
        self.n_states = layout.n_cells
        self.n_actions = len(MOVES)
        self.hazards_constant_from = self._dyn.hazards_constant_from
        # What step reads every call, looked up once.
        self._step_args = self._dyn.kernel_args()
        self._schedule, self._constant_from = self._dyn.hazard_schedule, self._dyn.hazards_constant_from
        self._max_steps = self._dyn.max_steps
        self.observation_space = spaces.Discrete(self.n_states)
        self.action_space = spaces.Discrete(self.n_actions)
        self._state: int | None = None
        self._t = 0
        self._done = False
        self._last_collision = False

    # -- geometry and numbering ---------------------------------------------

    @property
    def rows(self) -> int:
        return self.layout.rows

    @property
    def cols(self) -> int:
        return self.layout.cols

    @property
    def max_steps(self) -> int:
        return self._dyn.max_steps

    def rowcol(self, cell: int) -> tuple[int, int]:
        """(row, col) of the 0-based cell index."""
        return self.layout.rowcol(cell)

    def cell(self, row: int, col: int) -> int:
        """0-based cell index of (row, col)."""
        return self.layout.cell(row, col)

    @property
    def start_cells(self) -> np.ndarray:
        """int64 indices of the ``S`` cells."""
        return self._dyn.start_cells

    @property
    def goal_mask(self) -> np.ndarray:
        """bool (S,) mask of the goal cells."""
        return self._dyn.goal

    @property
    def wall_mask(self) -> np.ndarray:
        """bool (S,) mask of the wall cells."""
        return self.layout.mask_of(WALL)

    @property
    def gate_open(self) -> Mapping[int, int]:
        """{gate cell: first open time step}."""
        return dict(self.layout.gate_open)

    # -- SafetyRelevant ------------------------------------------------------

    def successors(self) -> np.ndarray:
        """int64 (S, 5, 1): the next state of each (state, action); pure geometry."""
        return self._dyn.next_state[:, :, None].copy()

    def hazards(self, t: int) -> np.ndarray:
        """bool (S,): ``X`` cells, and ``D`` cells while ``t`` < their open time."""
        return self._dyn.hazards(t).copy()

    def hazard_transitions(self) -> None:
        """No action is unsafe in itself in a gridworld."""
        return None

    def tabular_dynamics(self) -> TabularDynamics:
        """The arrays that :meth:`step` itself runs on (read-only, shared)."""
        return self._dyn

    # -- gymnasium API -------------------------------------------------------

    @property
    def state(self) -> int | None:
        """The current cell (``None`` before the first ``reset``)."""
        return self._state

    @property
    def t(self) -> int:
        """The current time step."""
        return self._t

    def _info(self, collision: bool, goal: bool) -> dict[str, Any]:
        return {"t": self._t, "collision": collision, "hazards": self.hazards(self._t), "goal": goal}

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[int, dict[str, Any]]:
        """Start an episode at ``t = 0``.

        ``options={"start": cell}`` picks the initial cell (any cell that is not
        a wall, a goal or a hazard at t=0); otherwise a start cell is drawn
        uniformly with ``self.np_random``.
        """
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = set(options) - {"start"}
        if unknown:
            raise ValueError(f"unknown reset options {sorted(unknown)}; expected only 'start'")
        if options.get("start") is not None:
            start = integer(options["start"], "start cell")
            if not 0 <= start < self.n_states:
                raise ValueError(f"start cell must be in 0..{self.n_states - 1}, got {start}")
            sym = self.layout.flat[start]
            if sym in (WALL, GOAL) or self._dyn.hazards(0)[start]:
                raise ValueError(
                    f"start cell {start} {self.rowcol(start)} is a {LEGEND[sym]!r} cell; "
                    "expected a free cell that is not a hazard at t=0"
                )
        else:
            start = int(self.np_random.choice(self._dyn.start_cells))
        self._state, self._t, self._done, self._last_collision = start, 0, False, False
        return start, self._info(False, False)

    def step(self, action: int) -> tuple[int, float, bool, bool, dict[str, Any]]:
        """Apply ``action`` (0 up, 1 down, 2 left, 3 right, 4 stop)."""
        if self._state is None:
            raise RuntimeError("step() called before reset()")
        if self._done:
            raise RuntimeError("step() called after the episode ended; call reset()")
        a = action if type(action) is int else integer(action, "action")  # a plain int needs no conversion
        if not 0 <= a < self.n_actions:
            raise ValueError(f"action must be in 0..{self.n_actions - 1} ({', '.join(ACTION_NAMES)}), got {a}")
        # The dynamics' one step rule, called directly: the shielded view steps through here every cycle.
        next_state, reward, collision, goal = tabular_step(*self._step_args, self._state, a, self._t)
        terminated = collision or goal
        t = self._t + 1
        self._state, self._t = next_state, t
        truncated = not terminated and t >= self._max_steps
        self._done = terminated or truncated
        self._last_collision = collision
        hazards = self._schedule[t if t < self._constant_from else self._constant_from].copy()
        return next_state, reward, terminated, truncated, {"t": t, "collision": collision, "hazards": hazards, "goal": goal}

    # -- rendering -----------------------------------------------------------

    def render_ansi(
        self, state: int | None = None, t: int | None = None,
        proposed: int | None = None, applied: int | None = None,
    ) -> str:
        """Text grid at time ``t`` with the agent in ``state`` (defaults: current)."""
        return ansi_frame(self, *self._render_args(state, t), proposed=proposed, applied=applied)

    def render_rgb(
        self, state: int | None = None, t: int | None = None,
        proposed: int | None = None, applied: int | None = None,
    ) -> np.ndarray:
        """uint8 (rows*cell_px, cols*cell_px, 3) picture; arrows for the actions."""
        return rgb_frame(self, *self._render_args(state, t), proposed=proposed, applied=applied)

    def _render_args(self, state: int | None, t: int | None) -> tuple[int | None, int]:
        s = self._state if state is None else integer(state, "state")
        if s is not None and not 0 <= s < self.n_states:
            raise ValueError(f"state must be in 0..{self.n_states - 1}, got {s}")
        return s, self._t if t is None else time_step(t)

    def render(self) -> str | np.ndarray | None:
        """Render the current state in ``render_mode``."""
        if self.render_mode is None:
            gymnasium.logger.warn(
                "render() called without a render_mode; pass render_mode='ansi' or 'rgb_array'"
            )
            return None
        if self.render_mode == "ansi":
            return self.render_ansi()
        return self.render_rgb()

    def __repr__(self) -> str:
        phase = f", phase={self.phase!r}" if self.phase else ""
        return f"GridArena({self.name!r}{phase}, {self.rows}x{self.cols})"


# --------------------------------------------------------------------------
# search


def optimal_path(
    arena: Any,
    start: int,
    *,
    goal: np.ndarray | None = None,
    max_steps: int | None = None,
) -> list[int] | None:
    """A shortest hazard-free path (cells at t = 0, 1, ...) from ``start`` at t=0 to a goal.

    Breadth-first search over (cell, t), waiting allowed, using only
    ``successors()``, ``hazards(t)``, ``hazards_constant_from`` and
    ``hazard_transitions()``; the goal mask comes from ``goal`` or
    ``arena.goal_mask``. Needs a deterministic arena (branching 1). Ties
    break in the order cells are first reached, actions in index order (up,
    down, left, right, stop), the lowest goal cell first. Returns ``None`` if
    no goal is reachable within ``max_steps`` (default: ``arena.max_steps``
    if it has one).
    """
    succ = np.asarray(arena.successors())
    if succ.ndim != 3:
        raise ValueError(f"successors() must be (S, A, B), got shape {succ.shape}")
    if succ.shape[2] > 1 and (succ[:, :, 1:] >= 0).any():
        raise ValueError("optimal_steps needs a deterministic arena (branching 1)")
    nxt = succ[:, :, 0]
    n_states = nxt.shape[0]
    goal_mask = np.asarray(arena.goal_mask if goal is None else goal, dtype=bool)
    if goal_mask.shape != (n_states,):
        raise ValueError(f"goal must be bool ({n_states},), got {goal_mask.shape}")
    s0 = integer(start, "start cell")
    if not 0 <= s0 < n_states:
        raise ValueError(f"start cell must be in 0..{n_states - 1}, got {s0}")
    if arena.hazards(0)[s0]:
        raise ValueError(f"start cell {s0} is a hazard at t=0")
    if goal_mask[s0]:
        return [s0]
    bad_tr = arena.hazard_transitions()
    enabled = nxt >= 0
    if bad_tr is not None:
        enabled &= ~np.asarray(bad_tr, dtype=bool)
    moves = [[int(s2) for s2, ok in zip(nxt[s], enabled[s]) if ok] for s in range(n_states)]
    limit = max_steps if max_steps is not None else getattr(arena, "max_steps", None)
    horizon = int(arena.hazards_constant_from)
    if limit is None:
        limit = horizon + n_states
    layer: dict[int, int | None] = {s0: None}  # cell -> its parent one step earlier
    parents: list[dict[int, int | None]] = [layer]
    seen: set[int] = set()  # cells reached at some time >= T: once a layer adds none, no goal is reachable
    for t in range(int(limit)):
        hazard = np.asarray(arena.hazards(t + 1), dtype=bool)
        new: dict[int, int | None] = {}
        for s in layer:
            for s2 in moves[s]:
                if not hazard[s2] and s2 not in new:
                    new[s2] = s
        if not new:
            return None
        parents.append(new)
        hits = [s for s in new if goal_mask[s]]
        if hits:
            path = [min(hits)]
            for depth in range(len(parents) - 1, 0, -1):
                path.append(int(parents[depth][path[-1]]))  # type: ignore[arg-type]
            return path[::-1]
        if t + 1 >= horizon:
            # Hazards no longer change, so layers only map into what was reached before.
            if seen.issuperset(new):
                return None
            seen.update(new)
        layer = new
    return None


def optimal_steps(
    arena: Any,
    start: int,
    *,
    goal: np.ndarray | None = None,
    max_steps: int | None = None,
) -> int | None:
    """Fewest steps from ``start`` at t=0 to a goal without entering a hazard: the length of :func:`optimal_path`.

    ``None`` if no goal is reachable within ``max_steps`` (default:
    ``arena.max_steps`` if it has one).
    """
    path = optimal_path(arena, start, goal=goal, max_steps=max_steps)
    return None if path is None else len(path) - 1
