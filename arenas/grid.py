"""Deterministic gridworlds built from ASCII maps.

A :class:`GridArena` is a gymnasium ``Env`` whose world is a rectangular grid
read from an ASCII map. It also implements the :class:`~shieldgame.arenas.SafetyRelevant`
protocol, so the safety core can build the paper's model F and safe sets S_t
from it without knowing anything about grids.

Map files: the legend and the header directives are in
:mod:`shieldgame.arenas.map_format`, which parses them into a
:class:`~shieldgame.arenas.layout.GridLayout` (the symbols, the gate schedule and
the cell numbering). Shortest paths: :mod:`shieldgame.arenas.paths`. The names
of those modules listed in this one's ``__all__`` are importable from here too.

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

from collections.abc import Mapping
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from shieldgame.arenas.base import ACTION_NAMES, DOWN, LEFT, MAX_COUNT, MOVES, RIGHT, STOP, UP, integer, time_step
from shieldgame.arenas.budget import check_time_tables
from shieldgame.arenas.dynamics import (
    COLLISION_REWARD,
    DEFAULT_MAX_STEPS,
    GOAL_REWARD,
    STEP_REWARD,
    StepResult,
    TabularDynamics,
    tabular_step,
)

# The map's names are importable from here as well: those in __all__, the symbols and GateOpen.
from shieldgame.arenas.layout import (
    FREE,
    GATE,
    GOAL,
    HAZARD,
    LEGEND,
    START,
    WALL,
    GateOpen,
    GridLayout,
    cell_to_paper,
    paper_to_cell,
)
from shieldgame.arenas.map_format import parse_map
from shieldgame.arenas.paths import optimal_path, optimal_steps
from shieldgame.arenas.render import ansi_frame, rgb_frame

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


def _hazard_schedule(layout: GridLayout, max_steps: int) -> np.ndarray:
    """bool (rows, S): the step rule's schedule, row ``min(t, rows - 1)`` the hazards at ``t``.

    Hazards constant from T are T + 1 rows. Repeating ones are written out up
    to ``max_steps`` (no step of an episode arrives later), so the one step rule
    reads them as it reads a gate; the controllers fold time into the clock.
    """
    rows = layout.hazard_rows()
    prefix, period = layout.hazard_clock()
    if period == 1:
        return rows
    max_steps = integer(max_steps, "max_steps", minimum=1, maximum=MAX_COUNT)
    check_time_tables(f"map {layout.name!r}: repeating hazards over max_steps", max_steps, layout.n_cells, 1)
    t = np.arange(max(max_steps, prefix + period - 1) + 1)
    return rows[np.where(t < prefix, t, prefix + (t - prefix) % period)]


# --------------------------------------------------------------------------
# the environment


class GridArena(gymnasium.Env):
    """A deterministic gridworld from an ASCII map (see the module docstring).

    Args:
        layout: a :class:`~shieldgame.arenas.layout.GridLayout` or map text.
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
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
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
            hazard_schedule=_hazard_schedule(layout, max_steps),
            goal=layout.mask_of(GOAL),
            start_cells=layout.cells_of(START),
            max_steps=max_steps,
        )
        self.n_states = layout.n_cells
        self.n_actions = len(MOVES)
        self._hazard_rows = layout.hazard_rows()
        self._hazard_rows.setflags(write=False)
        # the hazards repeat with hazards_period from hazards_constant_from (period 1: constant from then on)
        # (kept privately too: hazards(t) reads the map's own rows whatever a subclass reports as its tail)
        self._hazard_clock = layout.hazard_clock()
        self.hazards_constant_from, self.hazards_period = self._hazard_clock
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
    def safety_property(self) -> str | None:
        """The map's ``@property`` formula (text; applied only where passed as ``ltl=``), or None."""
        return self.layout.safety_property

    @property
    def gate_open(self) -> Mapping[int, int]:
        """{gate cell: first open time step}."""
        return dict(self.layout.gate_open)

    # -- SafetyRelevant ------------------------------------------------------

    def successors(self) -> np.ndarray:
        """int64 (S, 5, 1): the next state of each (state, action); pure geometry."""
        return self._dyn.next_state[:, :, None].copy()

    def hazards(self, t: int) -> np.ndarray:
        """bool (S,): ``X`` cells, ``D`` cells while ``t`` < their open time, timed cells while their schedule says."""
        t = time_step(t)
        prefix, period = self._hazard_clock
        return self._hazard_rows[t if t < prefix else prefix + (t - prefix) % period].copy()

    def hazard_transitions(self) -> None:
        """No action is unsafe in itself in a gridworld."""
        return None

    def state_labels(self, t: int = 0) -> dict[str, np.ndarray]:
        """{label: bool (S,)}: ``start``, ``goal``, ``gate`` and the map's ``@labels`` symbols (the same at every t).

        ``hazard`` is not among them: it is ``hazards(t)`` (see
        :func:`shieldgame.arenas.labels.labelling_of`).
        """
        time_step(t)
        return self.layout.label_masks()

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

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[int, dict[str, Any]]:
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
        return (
            next_state,
            reward,
            terminated,
            truncated,
            {"t": t, "collision": collision, "hazards": hazards, "goal": goal},
        )

    # -- rendering -----------------------------------------------------------

    def render_ansi(
        self, state: int | None = None, t: int | None = None, proposed: int | None = None, applied: int | None = None
    ) -> str:
        """Text grid at time ``t`` with the agent in ``state`` (defaults: current)."""
        return ansi_frame(self, *self._render_args(state, t), proposed=proposed, applied=applied)

    def render_rgb(
        self, state: int | None = None, t: int | None = None, proposed: int | None = None, applied: int | None = None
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
            gymnasium.logger.warn("render() called without a render_mode; pass render_mode='ansi' or 'rgb_array'")
            return None
        if self.render_mode == "ansi":
            return self.render_ansi()
        return self.render_rgb()

    def __repr__(self) -> str:
        phase = f", phase={self.phase!r}" if self.phase else ""
        return f"GridArena({self.name!r}{phase}, {self.rows}x{self.cols})"
