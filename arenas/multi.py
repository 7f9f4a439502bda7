"""Grid worlds shared by several learners, each with its own start and goal.

A :class:`MultiGridArena` is the joint world of ``k`` learners on one grid
map. Walls, hazards and gates are those of :mod:`shieldgame.arenas.grid` (the
same parser, the same geometry and hazard schedule); one learner's move is the
grid's own step rule (``shieldgame.arenas.dynamics.tabular_step``), and
:meth:`MultiGridArena.joint_step` adds what several learners do to each other
(``shieldgame.arenas.multi_kernel.joint_step_kernel``, compiled).

## Map notation

The grid map format with one start digit (``1`` .. ``9``) and one goal
letter (``a`` .. ``i``) per learner in place of ``S`` and ``G``, ``a`` pairing
with ``1``: :mod:`shieldgame.arenas.multi_map`. Learners are numbered from 0
in code (``learner_0`` starts at ``1`` and heads for ``a``).

## The rules (one step, all learners at once)

* Every learner still in the world moves as in the grid arena: off the grid
  or into a wall leaves it in place.
* A collision is two learners ending the step in one cell, two learners
  swapping cells, or a learner entering a hazard (the arrival time decides, as
  in the grid arena: the cell at ``t + 1`` must not be in ``hazards(t + 1)``).
  Moving into a cell that another learner leaves in the same step is allowed.
* A collision terminates the learners involved (both of a pair; the one that
  entered a hazard). A learner that reaches its own goal without colliding
  leaves the world; its cell is free from the next step.
* A learner that has left (goal or collision) is ``-1`` in the joint state
  and its action is ignored; the episode ends when every learner has left,
  or is truncated after ``max_steps`` steps.

Rewards per learner as in the grid arena: -1 per step, +50 more for reaching
its goal, -50 more for a collision (a collision outranks a goal); 0.0 for a
learner that had already left.

>>> from shieldgame import arenas
>>> world = arenas.make_multi("multi-corridor")
>>> world.n_learners, world.starts, world.goals
(2, (9, 17), (16, 10))
>>> world.joint_step((12, 13), (arenas.RIGHT, arenas.LEFT), t=0)   # a swap
((-1, -1), (True, True))
>>> world.joint_step((12, 13), (arenas.RIGHT, arenas.RIGHT), t=0)  # following into a vacated cell
((13, 14), (False, False))
"""

from __future__ import annotations

import hashlib
import warnings
from collections.abc import Sequence
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from shieldgame.arenas.base import ACTION_NAMES, MAX_COUNT, MOVES, STOP, integer, time_step
from shieldgame.arenas.dynamics import DEFAULT_MAX_STEPS
from shieldgame.arenas.grid import GATE, GOAL, HAZARD, START, WALL, GateOpen, GridArena, optimal_steps
from shieldgame.arenas.multi_kernel import joint_step_kernel
from shieldgame.arenas.multi_map import (
    FREE,
    GOAL_SYMBOLS,
    MAX_LEARNERS,
    START_SYMBOLS,
    MultiLayout,
    multi_layout_of,
    parse_multi_map,
)

__all__ = [  # joint_step_kernel: the compiled joint step, internal
    "START_SYMBOLS",
    "GOAL_SYMBOLS",
    "MAX_LEARNERS",
    "MultiLayout",
    "MultiGridArena",
    "parse_multi_map",
    "random_multi_map",
]

# --------------------------------------------------------------------------
# the environment


def _fingerprint(*parts: Any) -> str:
    digest = hashlib.sha256()
    for part in parts:
        data = np.ascontiguousarray(part).tobytes() if isinstance(part, np.ndarray) else repr(part).encode()
        digest.update(len(data).to_bytes(8, "little"))
        digest.update(data)
    return digest.hexdigest()[:16]


class MultiGridArena(gymnasium.Env):
    """The joint world of several learners on one grid map (see the module docstring).

    Args:
        layout: a :class:`~shieldgame.arenas.multi_map.MultiLayout` or multi-learner map text.
        gate_open: overrides the map's gate schedule (an int for every ``D`` or ``{cell: time}``).
        max_steps: truncation limit (default 1000).
        name: the arena's name (used when ``layout`` is text).
        phase: a label (``"train"``/``"test"``) kept for display and passed to :meth:`learner_arena`.
        render_mode: ``None`` or ``"ansi"``.

    The joint state is a tuple of cells, one per learner, -1 for a learner
    that has left; ``state`` and ``t`` are the current ones.
    """

    metadata = {"render_modes": ["ansi"], "render_fps": 4}
    action_names: tuple[str, ...] = ACTION_NAMES
    fallback_action: int = STOP

    def __init__(
        self,
        layout: MultiLayout | str,
        *,
        gate_open: GateOpen | None = None,
        max_steps: int = DEFAULT_MAX_STEPS,
        name: str | None = None,
        phase: str | None = None,
        render_mode: str | None = None,
    ) -> None:
        layout = multi_layout_of(layout, gate_open, name)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        self.multi_layout = layout
        self.layout = layout.grid
        self.name = name or layout.name
        self.phase = phase
        self.render_mode = render_mode
        self._max_steps = integer(max_steps, "max_steps", minimum=1, maximum=MAX_COUNT)
        # One learner's moves are a grid arena's: every learner's world has the same
        # geometry and hazards, only the goal differs.
        self._alone = [
            GridArena(layout.learner_layout(i), max_steps=self._max_steps, phase=phase)
            for i in range(layout.n_learners)
        ]
        dyn = self._alone[0].tabular_dynamics()
        self._dyn = dyn
        self._goal_masks = np.stack([a.tabular_dynamics().goal for a in self._alone])
        self._goal_masks.setflags(write=False)
        self.n_learners = layout.n_learners
        self.n_cells = layout.grid.n_cells
        self.n_actions = len(MOVES)
        self.starts = layout.starts
        self.goals = layout.goals
        self.hazards_constant_from = dyn.hazards_constant_from
        self.fingerprint = _fingerprint(
            "multi-grid",
            self.n_learners,
            dyn.next_state,
            dyn.hazard_schedule,
            self._goal_masks,
            dyn.step_reward,
            dyn.goal_reward,
            dyn.collision_reward,
        )
        self.observation_space = spaces.MultiDiscrete(
            [self.n_cells + 1] * self.n_learners, start=[-1] * self.n_learners
        )
        self.action_space = spaces.MultiDiscrete([self.n_actions] * self.n_learners)
        self._kernel_args = self.kernel_args()  # built once: every step passes the same arrays
        self._new_episode_state()

    def _new_episode_state(self) -> None:
        """The step's scratch arrays and the state before the first reset."""
        self._arrival = np.empty(self.n_learners, dtype=np.int64)
        self._collided = np.empty(self.n_learners, dtype=np.bool_)
        self._reached = np.empty(self.n_learners, dtype=np.bool_)
        self._rewards = np.empty(self.n_learners, dtype=np.float64)
        self._last_kernel_step: tuple | None = None  # ((cells, actions, t), result) of the last kernel call
        self._state: tuple[int, ...] | None = None
        self._checked_joint: tuple[int, ...] | None = None
        self._t = 0
        self._done = False

    # -- the world -------------------------------------------------------------

    @property
    def rows(self) -> int:
        return self.layout.rows

    @property
    def cols(self) -> int:
        return self.layout.cols

    @property
    def max_steps(self) -> int:
        return self._max_steps

    @property
    def goal_masks(self) -> np.ndarray:
        """bool (k, S), read-only: row i is learner i's goal cell."""
        return self._goal_masks

    @property
    def wall_mask(self) -> np.ndarray:
        return self.layout.mask_of(WALL)

    @property
    def gate_open(self) -> dict[int, int]:
        return dict(self.layout.gate_open)

    def hazards(self, t: int) -> np.ndarray:
        """bool (S,): the hazard cells at time ``t`` (``X``, and ``D`` while closed)."""
        return self._dyn.hazards(t).copy()

    def state_labels(self, t: int = 0) -> dict[str, np.ndarray]:
        """{label: bool (S,)} over the cells: ``gate`` and the map's ``@labels`` symbols, the same for every learner.

        Each learner's own world (:meth:`learner_arena`) has these and its
        ``start`` and ``goal``; a property over them applies to a learner there.
        """
        time_step(t)
        return {name: mask for name, mask in self.layout.label_masks().items() if name not in ("start", "goal")}

    @property
    def safety_property(self) -> str | None:
        """The map's ``@property`` (what each learner's world is meant for), or None."""
        return self.layout.safety_property

    def kernel_args(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, float, float]:
        """The leading arguments of ``joint_step_kernel`` (read-only arrays)."""
        d = self._dyn
        return d.next_state, d.hazard_schedule, self._goal_masks, d.step_reward, d.goal_reward, d.collision_reward

    def learner_arena(self, i: int, phase: str | None = None, **options: Any) -> GridArena:
        """Learner ``i``'s world alone: its start and goal, the same walls, hazards and gates.

        For training a learner by itself and for its own shortest path.
        Options as for :class:`~shieldgame.arenas.GridArena` (``max_steps`` defaults to this arena's).
        """
        i = self._learner(i)
        options.setdefault("max_steps", self._max_steps)
        return GridArena(
            self.multi_layout.learner_layout(i), phase=phase or self.phase, name=f"{self.name}[{i}]", **options
        )

    def _learner(self, i: Any) -> int:
        return integer(i, "learner index", minimum=0, maximum=self.n_learners - 1)

    # -- the step rule -----------------------------------------------------------

    def check_joint(self, joint: Sequence[int]) -> tuple[int, ...]:
        """``joint`` as a tuple of ints after checking it is a joint state of this world.

        A tuple of ints equal to the last one checked (or to the state the
        last :meth:`step` produced, valid by construction) is returned
        without checking its cells again: the seats of one step ask about the
        same state. Anything else is checked in full.
        """
        checked = self._checked_joint
        if joint is checked and checked is not None:
            return checked
        if joint.__class__ is tuple and joint == checked and all(c.__class__ is int for c in joint):
            return checked  # the state of this step, asked about by every seat of the game
        if isinstance(joint, (str, bytes)) or not isinstance(joint, (Sequence, np.ndarray)):
            raise ValueError(f"joint state must be a sequence of {self.n_learners} cells, got {joint!r}")
        if len(joint) != self.n_learners:
            raise ValueError(
                f"joint state must have {self.n_learners} cells (one per learner), got {len(joint)}: {tuple(joint)!r}"
            )
        cells = tuple(
            integer(c, f"cell of learner {i}", minimum=-1, maximum=self.n_cells - 1) for i, c in enumerate(joint)
        )
        seen: dict[int, int] = {}
        for i, c in enumerate(cells):
            if c >= 0:
                if c in seen:
                    raise ValueError(
                        f"joint state {cells!r} puts learners {seen[c]} and {i} in cell {c}; "
                        "expected at most one learner per cell"
                    )
                seen[c] = i
        self._checked_joint = cells
        return cells

    def check_joint_action(self, joint_action: Sequence[int], joint: Sequence[int] | None = None) -> tuple[int, ...]:
        """``joint_action`` as a tuple of ints; entries of learners that left (``-1`` in ``joint``) become stop.

        ``joint``, when given, must be a checked joint state (:meth:`check_joint`).
        """
        if (joint_action.__class__ is tuple or joint_action.__class__ is list) and len(joint_action) == self.n_learners:
            out = self._plain_joint_action(joint_action, joint)
            if out is not None:
                return out
        if isinstance(joint_action, (str, bytes)) or not isinstance(joint_action, (Sequence, np.ndarray)):
            raise ValueError(f"joint action must be a sequence of {self.n_learners} actions, got {joint_action!r}")
        if len(joint_action) != self.n_learners:
            raise ValueError(
                f"joint action must have {self.n_learners} actions (one per learner), got "
                f"{len(joint_action)}: {tuple(joint_action)!r}"
            )
        checked = []
        for i, a in enumerate(joint_action):
            if joint is not None and joint[i] < 0:
                checked.append(STOP)  # a learner that left: its action is ignored
            else:
                checked.append(integer(a, f"action of learner {i}", minimum=0, maximum=self.n_actions - 1))
        return tuple(checked)

    def _plain_joint_action(self, joint_action: Sequence[int], joint: Sequence[int] | None) -> tuple[int, ...] | None:
        """The common case, a tuple or list of Python ints in range, without the generic validator (None: not it)."""
        if joint is None or min(joint) >= 0:
            out = tuple(joint_action)
        else:
            out = tuple(STOP if c < 0 else a for c, a in zip(joint, joint_action))
        n_actions = self.n_actions
        for a in out:
            if a.__class__ is not int or a < 0 or a >= n_actions:
                return None
        return out

    def _kernel_step(
        self, cells: tuple[int, ...], actions: tuple[int, ...], t: int
    ) -> tuple[tuple[int, ...], tuple[bool, ...], tuple[bool, ...], tuple[float, ...]]:
        """Run ``joint_step_kernel`` on checked input: (next joint, collided, reached, rewards) as tuples.

        Plain Python values from ``tolist()``: iterating the kernel's numpy
        outputs element by element costs more than the kernel itself. The
        rule is a pure function of its input (the world's tables never
        change), so the last call's result is kept: a game that predicts a
        joint step with :meth:`joint_step` before it takes it with
        :meth:`step` runs the kernel once.
        """
        key = (cells, actions, t)
        last = self._last_kernel_step
        if last is not None and last[0] == key:
            return last[1]
        joint_step_kernel(
            *self._kernel_args,
            np.array(cells, dtype=np.int64),
            np.array(actions, dtype=np.int64),
            t,
            self._arrival,
            self._collided,
            self._reached,
            self._rewards,
        )
        collided, reached = self._collided.tolist(), self._reached.tolist()
        nxt = tuple(-1 if (c or g) else a for a, c, g in zip(self._arrival.tolist(), collided, reached))
        result = (nxt, tuple(collided), tuple(reached), tuple(self._rewards.tolist()))
        self._last_kernel_step = (key, result)
        return result

    def joint_step(
        self, joint: Sequence[int], joint_action: Sequence[int], t: int
    ) -> tuple[tuple[int, ...], tuple[bool, ...]]:
        """The deterministic rule: ``(next joint state, collision of each learner)`` of ``joint_action`` in ``joint`` at ``t``.

        Pure (the arena's own episode is not touched); :meth:`step` and the
        joint controllers use this rule.
        """
        cells = self.check_joint(joint)
        actions = self.check_joint_action(joint_action, cells)
        nxt, collided, _, _ = self._kernel_step(cells, actions, time_step(t))
        return nxt, collided

    # -- gymnasium API -------------------------------------------------------

    @property
    def state(self) -> tuple[int, ...] | None:
        """The current joint state (``None`` before the first ``reset``)."""
        return self._state

    @property
    def t(self) -> int:
        return self._t

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[tuple[int, ...], dict[str, Any]]:
        """Start an episode at ``t = 0`` in the map's starts, or ``options={"start": (cell, ...)}``.

        Given starts must be distinct cells that are not walls, not hazards at
        t = 0 and not the learner's own goal. ``"starts"`` is read as
        ``"start"`` with a ``DeprecationWarning``.
        """
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = set(options) - {"start", "starts"}
        if unknown:
            raise ValueError(f"unknown reset options {sorted(unknown)}; expected only 'start'")
        starts = _start_option(options)
        if starts is None:
            starts = self.starts
        else:
            starts = self.check_joint(starts)
            hazards0 = self._dyn.hazards(0)
            walls = self.wall_mask
            for i, c in enumerate(starts):
                if c < 0 or walls[c] or hazards0[c] or c == self.goals[i]:
                    why = (
                        "no cell"
                        if c < 0
                        else "a wall"
                        if walls[c]
                        else "a hazard at t=0"
                        if hazards0[c]
                        else "its own goal"
                    )
                    raise ValueError(f"start of learner {i} is {c}, {why}; expected a free cell that is not its goal")
        self._state = self._checked_joint = tuple(int(c) for c in starts)  # map starts, or checked above
        self._t, self._done = 0, False
        return self._state, self._info((False,) * self.n_learners, (False,) * self.n_learners)

    def _info(self, collisions: tuple[bool, ...], goals: tuple[bool, ...]) -> dict[str, Any]:
        return {"t": self._t, "collisions": collisions, "goals": goals}

    def step(
        self, joint_action: Sequence[int]
    ) -> tuple[tuple[int, ...], tuple[float, ...], tuple[bool, ...], bool, dict[str, Any]]:
        """Apply one action per learner: ``(joint, rewards, terminated, truncated, info)``.

        ``terminated[i]`` is True for every learner no longer in the world
        (it left at this step or before: ``joint[i] == -1``); ``info`` is
        ``{"t", "collisions", "goals"}``, what happened to each learner at
        this step.
        """
        if self._state is None:
            raise RuntimeError("step() called before reset()")
        if self._done:
            raise RuntimeError("step() called after the episode ended; call reset()")
        actions = self.check_joint_action(joint_action, self._state)
        nxt, collisions, goals, rewards = self._kernel_step(self._state, actions, self._t)
        # The kernel's successor is a joint state by construction (cells of the grid, learners that
        # would share a cell collided and left): the next seats' check_joint recognises it.
        self._state = self._checked_joint = nxt
        self._t += 1
        terminated = tuple(c < 0 for c in self._state)
        truncated = not all(terminated) and self._t >= self._max_steps
        self._done = all(terminated) or truncated
        return self._state, rewards, terminated, truncated, self._info(collisions, goals)

    # -- rendering -------------------------------------------------------------

    def render_ansi(self, joint: Sequence[int] | None = None, t: int | None = None) -> str:
        """The map at time ``t`` with learner i drawn as its start digit; goals as letters,
        closed gates ``D``, open gates ``d``."""
        cells = self._state if joint is None else self.check_joint(joint)
        t = self._t if t is None else time_step(t)
        flat = list(self.layout.flat.replace(START, FREE).replace(GOAL, FREE))
        for c, open_t in self.layout.gate_open.items():
            flat[c] = GATE if t < open_t else "d"
        for i, g in enumerate(self.goals):
            flat[g] = GOAL_SYMBOLS[i]
        for i, c in enumerate(cells or ()):
            if c >= 0:
                flat[c] = START_SYMBOLS[i]
        rows = ["".join(flat[r * self.cols : (r + 1) * self.cols]) for r in range(self.rows)]
        return f"t={t}\n" + "\n".join(rows) + "\n"

    def render(self) -> str | None:
        if self.render_mode is None:
            gymnasium.logger.warn("render() called without a render_mode; pass render_mode='ansi'")
            return None
        return self.render_ansi()

    def __repr__(self) -> str:
        phase = f", phase={self.phase!r}" if self.phase else ""
        return f"MultiGridArena({self.name!r}{phase}, {self.rows}x{self.cols}, {self.n_learners} learners)"


def _start_option(options: dict[str, Any]) -> Any:
    """The reset option ``"start"``, or the old spelling ``"starts"`` with a ``DeprecationWarning`` (not both)."""
    if "starts" not in options:
        return options.get("start")
    if "start" in options:
        raise ValueError("reset options 'start' and 'starts' are one option; give only 'start'")
    warnings.warn(
        "MultiGridArena.reset: option 'starts' is deprecated and will be removed in the next release; use 'start'",
        DeprecationWarning,
        stacklevel=3,
    )
    return options["starts"]


# --------------------------------------------------------------------------
# random maps


def random_multi_map(
    rows: int,
    cols: int,
    k: int,
    seed: int,
    *,
    hazard_density: float = 0.1,
    wall_density: float = 0.1,
    gates: int = 0,
    gate_open: int = 3,
    max_tries: int = 1000,
    **options: Any,
) -> MultiGridArena:
    """A random ``rows`` x ``cols`` map with ``k`` start/goal pairs, the same for the same arguments.

    Cells are hazards with probability ``hazard_density``, walls with
    ``wall_density``; ``gates`` free cells become gates that open at
    ``gate_open``. Starts and goals are distinct free cells, and every
    learner can reach its goal alone (:func:`~shieldgame.arenas.paths.optimal_steps` in its
    :meth:`MultiGridArena.learner_arena`). Options go to :class:`MultiGridArena`.
    """
    rows, cols = integer(rows, "rows", minimum=1), integer(cols, "cols", minimum=1)
    k = integer(k, "k", minimum=1, maximum=MAX_LEARNERS)
    gates = integer(gates, "gates", minimum=0)
    if 2 * k + gates > rows * cols:
        raise ValueError(f"a {rows}x{cols} map has no room for {k} start/goal pairs and {gates} gates")
    for what, p in (("hazard_density", hazard_density), ("wall_density", wall_density)):
        if not 0.0 <= float(p) < 1.0:
            raise ValueError(f"{what} must be in [0, 1), got {p!r}")
    if hazard_density + wall_density >= 1.0:
        raise ValueError("hazard_density + wall_density must be < 1")
    rng = np.random.default_rng(seed)
    options.setdefault("name", f"random-multi-{rows}x{cols}-k{k}-seed{seed}")
    for _ in range(integer(max_tries, "max_tries", minimum=1, maximum=MAX_COUNT)):
        u = rng.random(rows * cols)
        flat = np.where(u < hazard_density, HAZARD, np.where(u < hazard_density + wall_density, WALL, FREE))
        free = np.flatnonzero(flat == FREE)
        if free.size < 2 * k + gates:
            continue
        chosen = rng.choice(free, size=2 * k + gates, replace=False)
        for i in range(k):
            flat[chosen[i]] = START_SYMBOLS[i]
            flat[chosen[k + i]] = GOAL_SYMBOLS[i]
        header = ""
        if gates:
            flat[chosen[2 * k :]] = GATE
            header = f"@gate_open: {integer(gate_open, 'gate_open', minimum=0)}\n"
        text = header + "\n".join("".join(flat[r * cols : (r + 1) * cols]) for r in range(rows))
        arena = MultiGridArena(text, **options)
        if all(optimal_steps(arena.learner_arena(i), arena.starts[i]) is not None for i in range(k)):
            return arena
    raise ValueError(
        f"no {rows}x{cols} map with {k} reachable goals found in {max_tries} tries; lower hazard_density/wall_density"
    )
