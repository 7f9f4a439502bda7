"""The compiled synthesis of the centralized joint controller (numba kernels over the product world).

Joint states are numbered in mixed radix, ``sum_i (cell_i + 1) * base ** i``
with ``base = S + 1`` (digit 0 for a learner that has left). Every kernel takes
the world's arrays first, as :meth:`shieldgame.arenas.MultiGridArena.kernel_args`
gives them, and steps the joint world through
:func:`shieldgame.arenas.multi_kernel.joint_step_kernel`, the world's own rule.

* :func:`synthesize_joint`: the domains, the joint states from which some
  joint strategy never collides, at every time ``0 .. T``.
* :func:`centralized_mask`: one learner's mask given the answers before it.
* :func:`centralized_table`: every joint action at once.
"""

from __future__ import annotations

import numba
import numpy as np

from shieldgame.arenas.multi import joint_step_kernel

__all__ = ["synthesize_joint", "centralized_mask", "centralized_table"]


@numba.njit(cache=True)
def _decode(code: int, base: int, cells: np.ndarray) -> None:
    for i in range(cells.shape[0]):
        cells[i] = code % base - 1
        code //= base


@numba.njit(cache=True)
def _encode_next(arrival: np.ndarray, collided: np.ndarray, reached: np.ndarray, base: int) -> int:
    code = 0
    scale = 1
    for i in range(arrival.shape[0]):
        if arrival[i] >= 0 and not collided[i] and not reached[i]:
            code += (arrival[i] + 1) * scale
        scale *= base
    return code


@numba.njit(cache=True)
def _valid_at(cells: np.ndarray, hazards: np.ndarray) -> bool:
    """A joint state that may exist at a time with these hazards: no learner on a hazard, none sharing a cell."""
    k = cells.shape[0]
    for i in range(k):
        if cells[i] < 0:
            continue
        if hazards[cells[i]]:
            return False
        for j in range(i + 1, k):
            if cells[j] == cells[i]:
                return False
    return True


@numba.njit(cache=True)
def _actions_of(index: int, cells: np.ndarray, first: int, actions: np.ndarray, n_actions: int, stop: int) -> bool:
    """Digits of ``index`` as the actions of learners ``first..k-1`` (digit 0 is stop, then up, down, ...).

    False when a learner that has left would get anything but stop (its
    action is ignored, so only one of its choices is enumerated).
    """
    for i in range(first, cells.shape[0]):
        d = index % n_actions
        index //= n_actions
        if cells[i] < 0 and d != 0:
            return False
        actions[i] = (d + stop) % n_actions
    return True


@numba.njit(cache=True)
def _step_buffers(k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The arrays one joint step of ``k`` learners reads and writes: actions, arrival cells, collided, reached, rewards."""
    return (
        np.empty(k, dtype=np.int64),
        np.empty(k, dtype=np.int64),
        np.empty(k, dtype=np.bool_),
        np.empty(k, dtype=np.bool_),
        np.empty(k, dtype=np.float64),
    )


@numba.njit(cache=True)
def _has_safe_completion(
    next_state: np.ndarray,
    hazard_schedule: np.ndarray,
    goals: np.ndarray,
    step_reward: float,
    goal_reward: float,
    collision_reward: float,
    cells: np.ndarray,
    actions: np.ndarray,
    first: int,
    t: int,
    base: int,
    target: np.ndarray,
    arrival: np.ndarray,
    collided: np.ndarray,
    reached: np.ndarray,
    rewards: np.ndarray,
) -> bool:
    """Whether some choice of the actions of learners ``first..k-1`` (the earlier ones fixed in
    ``actions``) collides with nothing and leads into ``target``."""
    n_actions = next_state.shape[1]
    count = 1
    for _ in range(first, cells.shape[0]):
        count *= n_actions
    for index in range(count):
        if not _actions_of(index, cells, first, actions, n_actions, 4):
            continue
        if joint_step_kernel(
            next_state,
            hazard_schedule,
            goals,
            step_reward,
            goal_reward,
            collision_reward,
            cells,
            actions,
            t,
            arrival,
            collided,
            reached,
            rewards,
        ):
            continue
        if target[_encode_next(arrival, collided, reached, base)]:
            return True
    return False


@numba.njit(cache=True)
def synthesize_joint(
    next_state: np.ndarray,
    hazard_schedule: np.ndarray,
    goals: np.ndarray,
    step_reward: float,
    goal_reward: float,
    collision_reward: float,
    base: int,
    domains: np.ndarray,
) -> int:
    """Fill ``domains`` (T+1, base**k): the joint states from which some joint strategy never collides.

    Row T is the greatest fixed point on the constant tail (updated in place:
    a state only ever leaves, and only when no joint action leads into a
    superset of the final domain); rows T-1 .. 0 are one backward step each.
    Returns the number of passes over the tail.
    """
    k, horizon, n_joint = goals.shape[0], domains.shape[0] - 1, domains.shape[1]
    cells = np.empty(k, dtype=np.int64)
    actions, arrival, collided, reached, rewards = _step_buffers(k)
    last, tail_passes = hazard_schedule.shape[0] - 1, 0
    for t in range(horizon, -1, -1):
        hazards = hazard_schedule[min(t, last)]
        row = domains[t]
        for code in range(n_joint):
            _decode(code, base, cells)
            row[code] = _valid_at(cells, hazards)
        target = row if t == horizon else domains[t + 1]
        passes = 0
        while True:
            passes += 1
            changed = False
            for code in range(n_joint):
                if not row[code]:
                    continue
                _decode(code, base, cells)
                if not _has_safe_completion(
                    next_state,
                    hazard_schedule,
                    goals,
                    step_reward,
                    goal_reward,
                    collision_reward,
                    cells,
                    actions,
                    0,
                    t,
                    base,
                    target,
                    arrival,
                    collided,
                    reached,
                    rewards,
                ):
                    row[code], changed = False, True
            if t < horizon or not changed:
                break
        if t == horizon:
            tail_passes = passes
    return tail_passes


@numba.njit(cache=True)
def centralized_mask(
    next_state: np.ndarray,
    hazard_schedule: np.ndarray,
    goals: np.ndarray,
    step_reward: float,
    goal_reward: float,
    collision_reward: float,
    cells: np.ndarray,
    prefix: np.ndarray,
    t: int,
    base: int,
    target: np.ndarray,
    out: np.ndarray,
) -> None:
    k = cells.shape[0]
    i = prefix.shape[0]
    actions, arrival, collided, reached, rewards = _step_buffers(k)
    for m in range(i):
        actions[m] = prefix[m]
    # A learner that has left: its answer is ignored, so every answer is alike; one check decides them all.
    left = cells[i] < 0
    for a in range(1 if left else next_state.shape[1]):
        actions[i] = 4 if left else a
        out[a] = _has_safe_completion(
            next_state,
            hazard_schedule,
            goals,
            step_reward,
            goal_reward,
            collision_reward,
            cells,
            actions,
            i + 1,
            t,
            base,
            target,
            arrival,
            collided,
            reached,
            rewards,
        )
    if left:
        out[:] = out[0]


@numba.njit(cache=True)
def centralized_table(
    next_state: np.ndarray,
    hazard_schedule: np.ndarray,
    goals: np.ndarray,
    step_reward: float,
    goal_reward: float,
    collision_reward: float,
    cells: np.ndarray,
    t: int,
    base: int,
    target: np.ndarray,
    out: np.ndarray,
) -> None:
    """``out`` (n_actions ** k,), C order: whether each joint action collides with nothing and leads into ``target``."""
    k = cells.shape[0]
    n_actions = next_state.shape[1]
    actions, arrival, collided, reached, rewards = _step_buffers(k)
    for index in range(out.shape[0]):
        rest = index
        for i in range(k - 1, -1, -1):  # learner k-1 is the last (fastest) digit
            actions[i] = rest % n_actions if cells[i] >= 0 else 4
            rest //= n_actions
        out[index] = False
        if not joint_step_kernel(
            next_state,
            hazard_schedule,
            goals,
            step_reward,
            goal_reward,
            collision_reward,
            cells,
            actions,
            t,
            arrival,
            collided,
            reached,
            rewards,
        ):
            out[index] = target[_encode_next(arrival, collided, reached, base)]
