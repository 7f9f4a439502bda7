"""The one joint step rule of the multi-learner grid, compiled: :func:`joint_step_kernel`.

:class:`shieldgame.arenas.multi.MultiGridArena` steps with it, and the joint
controllers' synthesis (:mod:`shieldgame.joint_synthesis`) calls the same
function, so the world and the controllers cannot disagree on the rule.
"""

from __future__ import annotations

import numba
import numpy as np

from shieldgame.arenas.dynamics import tabular_step

__all__ = ["joint_step_kernel"]


@numba.njit(cache=True)
def joint_step_kernel(
    next_state: np.ndarray,
    hazard_schedule: np.ndarray,
    goals: np.ndarray,
    step_reward: float,
    goal_reward: float,
    collision_reward: float,
    cells: np.ndarray,
    actions: np.ndarray,
    t: int,
    arrival: np.ndarray,
    collided: np.ndarray,
    reached: np.ndarray,
    rewards: np.ndarray,
) -> bool:
    """One simultaneous step of every learner in ``cells`` (-1: left) with ``actions``, from time ``t``.

    Writes, per learner, the cell it arrives in (``arrival``; -1 for a learner
    that had left), whether it collided, whether it reached its own goal
    (``goals[i]`` is learner i's goal mask) and its reward; returns whether
    anyone collided. Each learner's move is ``tabular_step``; on top of it
    two learners collide when they arrive in one cell or swap cells. The next
    joint state is ``arrival`` with -1 for every learner that collided or
    reached its goal. The controllers' synthesis calls this same function.
    """
    k = cells.shape[0]
    for i in range(k):
        if cells[i] < 0:
            arrival[i] = -1
            collided[i] = False
            reached[i] = False
            rewards[i] = 0.0
            continue
        s2, r, col, goal = tabular_step(
            next_state, hazard_schedule, goals[i], step_reward, goal_reward, collision_reward, cells[i], actions[i], t
        )
        arrival[i] = s2
        collided[i] = col
        reached[i] = goal
        rewards[i] = r
    anyone = False
    for i in range(k):
        if cells[i] < 0:
            continue
        for j in range(i + 1, k):
            if cells[j] < 0:
                continue
            if arrival[i] == arrival[j] or (arrival[i] == cells[j] and arrival[j] == cells[i]):
                collided[i] = True
                collided[j] = True
        if collided[i]:
            anyone = True
            reached[i] = False
            rewards[i] = step_reward + collision_reward
    return anyone
