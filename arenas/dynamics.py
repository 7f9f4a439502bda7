"""Deterministic tabular dynamics and the one step rule every tabular loop uses.

:class:`TabularDynamics` is a deterministic arena as plain arrays (successor
table, hazard schedule, goal mask, start cells, rewards). :func:`tabular_step`
is its step rule, compiled: the grid arena's own ``step``, the compiled
Dyna-Q training loop, the Q-network's tabular training and
:func:`greedy_rollout` all call this one function, so they cannot disagree
on what a step does (the arrival time decides a collision; a collision
outranks a goal; rewards are ``step_reward`` plus the collision or goal
bonus).

:func:`tabular_dynamics_of` finds an arena's dynamics, or ``None`` for an
arena that has none (stochastic toy_text worlds, MiniGrid): trainers step
such an arena itself.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple

import numba
import numpy as np

from shieldgame.arenas.base import MAX_COUNT, integer, time_step

__all__ = [  # tabular_step: the compiled step rule, internal
    "STEP_REWARD",
    "GOAL_REWARD",
    "COLLISION_REWARD",
    "DEFAULT_MAX_STEPS",
    "StepResult",
    "TabularDynamics",
    "tabular_dynamics_of",
    "greedy_rollout",
]

DEFAULT_MAX_STEPS = 1000
STEP_REWARD = -1.0
GOAL_REWARD = 50.0
COLLISION_REWARD = -50.0


@numba.njit(cache=True)
def tabular_step(
    next_state: np.ndarray,
    hazard_schedule: np.ndarray,
    goal: np.ndarray,
    step_reward: float,
    goal_reward: float,
    collision_reward: float,
    s: int,
    a: int,
    t: int,
) -> tuple[int, float, bool, bool]:
    """One step from ``s`` with ``a`` at time ``t``: (s', reward, collision, goal).

    The agent is at s' at time t + 1, so s' is a collision if it is a hazard
    at that time (row min(t + 1, T) of the schedule); a goal reached by a
    collision does not count. The episode ends on either.

    ``s``, ``a`` and ``t`` come from callers' code (a learner's action, a
    caller's state) and are range-checked here, where they index; the arrays
    themselves are a validated :class:`TabularDynamics`'s.
    """
    n_states, n_actions = next_state.shape
    if s < 0 or s >= n_states or a < 0 or a >= n_actions or t < 0:
        raise ValueError(
            "tabular step from state "
            + str(s)
            + " with action "
            + str(a)
            + " at t="
            + str(t)
            + ": expected a state in 0.."
            + str(n_states - 1)
            + ", an action in 0.."
            + str(n_actions - 1)
            + " and t >= 0"
        )
    s2 = next_state[s, a]
    if s2 < 0 or s2 >= hazard_schedule.shape[1] or s2 >= goal.shape[0]:
        raise ValueError("the dynamics' successor " + str(s2) + " of (" + str(s) + ", " + str(a) + ") is not a state")
    r = step_reward
    if hazard_schedule[min(t + 1, hazard_schedule.shape[0] - 1), s2]:
        return s2, r + collision_reward, True, False
    if goal[s2]:
        return s2, r + goal_reward, False, True
    return s2, r, False, False


class StepResult(NamedTuple):
    """What one step of :meth:`TabularDynamics.step` produced."""

    next_state: int
    reward: float
    terminated: bool
    collision: bool
    goal: bool


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a)
    a.setflags(write=False)
    return a


def _start_cells(cells: Any, hazards_at_0: np.ndarray) -> np.ndarray:
    """``cells`` as an int64 vector of states, refused when empty, out of range or on a hazard at t = 0."""
    n_states = hazards_at_0.shape[0]
    starts = np.asarray(cells, dtype=np.int64).reshape(-1)
    if starts.size == 0:
        raise ValueError("start_cells is empty; expected at least one start cell")
    if starts.min() < 0 or starts.max() >= n_states:
        raise ValueError(f"start_cells must be in 0..{n_states - 1}, got {starts.tolist()}")
    on_hazard = starts[hazards_at_0[starts]]
    if on_hazard.size:
        raise ValueError(f"start cells {on_hazard.tolist()} are hazards at t=0; expected safe start cells")
    return starts


@dataclass(frozen=True, eq=False)
class TabularDynamics:
    """A deterministic arena as plain arrays, for compiled trainers and for :class:`~shieldgame.arenas.grid.GridArena`.

    * ``next_state``: int64 (S, A), the deterministic successor.
    * ``hazard_schedule``: bool (T+1, S); row ``min(t, T)`` is ``hazards(t)``.
    * ``goal``: bool (S,); ``start_cells``: int64 (k,).
    * rewards: ``step_reward`` every step, plus ``goal_reward`` on reaching a
      goal, plus ``collision_reward`` on entering a hazard; ``max_steps`` truncates.

    Arrays are read-only.
    """

    next_state: np.ndarray
    hazard_schedule: np.ndarray
    goal: np.ndarray
    start_cells: np.ndarray
    step_reward: float = STEP_REWARD
    goal_reward: float = GOAL_REWARD
    collision_reward: float = COLLISION_REWARD
    max_steps: int = DEFAULT_MAX_STEPS

    def __post_init__(self) -> None:
        ns = np.asarray(self.next_state)
        if ns.ndim != 2 or not np.issubdtype(ns.dtype, np.integer):
            raise ValueError(f"next_state must be an integer (S, A) array, got {ns.dtype} {ns.shape}")
        n_states = ns.shape[0]
        if ns.size and (ns.min() < 0 or ns.max() >= n_states):
            raise ValueError(f"next_state entries must be in 0..{n_states - 1}")
        hz = np.asarray(self.hazard_schedule, dtype=bool)
        if hz.ndim != 2 or hz.shape[1] != n_states or hz.shape[0] < 1:
            raise ValueError(f"hazard_schedule must be bool (T+1, {n_states}), got {hz.shape}")
        goal = np.asarray(self.goal, dtype=bool)
        if goal.shape != (n_states,):
            raise ValueError(f"goal must be bool ({n_states},), got {goal.shape}")
        starts = _start_cells(self.start_cells, hz[0])
        steps = integer(self.max_steps, "max_steps", maximum=MAX_COUNT)
        if steps < 1:
            raise ValueError(f"max_steps must be >= 1, got {steps}")
        object.__setattr__(self, "next_state", _readonly(ns.astype(np.int64)))
        object.__setattr__(self, "hazard_schedule", _readonly(hz))
        object.__setattr__(self, "goal", _readonly(goal))
        object.__setattr__(self, "start_cells", _readonly(starts))
        object.__setattr__(self, "max_steps", steps)
        for f in ("step_reward", "goal_reward", "collision_reward"):
            object.__setattr__(self, f, float(getattr(self, f)))

    @property
    def n_states(self) -> int:
        return int(self.next_state.shape[0])

    @property
    def n_actions(self) -> int:
        return int(self.next_state.shape[1])

    @property
    def hazards_constant_from(self) -> int:
        """T: ``hazards(t)`` is the same for every ``t >= T``."""
        return int(self.hazard_schedule.shape[0] - 1)

    def hazards(self, t: int) -> np.ndarray:
        """bool (S,) read-only mask of the hazard cells at time ``t``."""
        t = time_step(t)
        return self.hazard_schedule[min(t, self.hazards_constant_from)]

    def step(self, state: int, action: int, t: int) -> StepResult:
        """Apply ``action`` in ``state`` at time ``t`` (:func:`tabular_step`); the arrival time is ``t + 1``."""
        nxt, reward, collision, goal = tabular_step(
            self.next_state,
            self.hazard_schedule,
            self.goal,
            self.step_reward,
            self.goal_reward,
            self.collision_reward,
            state,
            action,
            t,
        )
        return StepResult(int(nxt), float(reward), bool(collision or goal), bool(collision), bool(goal))

    def kernel_args(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, float, float]:
        """The leading arguments of :func:`tabular_step`, for compiled loops that call it."""
        return (
            self.next_state,
            self.hazard_schedule,
            self.goal,
            self.step_reward,
            self.goal_reward,
            self.collision_reward,
        )


def tabular_dynamics_of(arena: Any) -> TabularDynamics | None:
    """The arena's :class:`TabularDynamics` (the dynamics object itself, or a wrapped env's), or ``None``."""
    if isinstance(arena, TabularDynamics):
        return arena
    base = getattr(arena, "unwrapped", arena)
    method = getattr(base, "tabular_dynamics", None)
    if method is None:
        return None
    dynamics = method() if callable(method) else method
    if not isinstance(dynamics, TabularDynamics):
        raise TypeError(f"{base!r}.tabular_dynamics() must return a TabularDynamics, got {type(dynamics).__name__}")
    return dynamics


@numba.njit(cache=True)
def _rollout(
    policy: np.ndarray,
    next_state: np.ndarray,
    hazard_schedule: np.ndarray,
    goal: np.ndarray,
    step_reward: float,
    goal_reward: float,
    collision_reward: float,
    start: int,
    max_steps: int,
) -> tuple[int, bool, bool]:
    s = start
    for t in range(max_steps):
        s, _, collision, reached = tabular_step(
            next_state, hazard_schedule, goal, step_reward, goal_reward, collision_reward, s, policy[s], t
        )
        if collision:
            return t + 1, False, True
        if reached:
            return t + 1, True, False
    return max_steps, False, False


def greedy_rollout(policy: np.ndarray, arena: Any, start: int, max_steps: int = 1000) -> tuple[int, bool, bool]:
    """Follow a fixed policy (an (S,) action array) in a tabular arena from ``start`` at t = 0.

    Returns ``(steps, reached_goal, collided)``. Time-varying hazards count
    (a gate closed at the time the agent enters it is a collision).
    """
    dyn = tabular_dynamics_of(arena)
    if dyn is None:
        raise TypeError(f"expected an arena with tabular_dynamics or a TabularDynamics, got {type(arena).__name__}")
    policy = np.asarray(policy, dtype=np.int64)
    if policy.shape != (dyn.n_states,):
        raise ValueError(f"policy must have shape ({dyn.n_states},), got {policy.shape}")
    if policy.size and (policy.min() < 0 or policy.max() >= dyn.n_actions):
        raise ValueError(f"policy actions must be in 0..{dyn.n_actions - 1}, got {sorted(set(policy.tolist()))}")
    s0 = integer(start, "start cell", minimum=0, maximum=dyn.n_states - 1)
    steps, reached, collided = _rollout(
        np.ascontiguousarray(policy),
        *dyn.kernel_args(),
        s0,
        integer(max_steps, "max_steps", minimum=0, maximum=MAX_COUNT),
    )
    return int(steps), bool(reached), bool(collided)
