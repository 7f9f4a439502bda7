"""The graph analysis before interval iteration (Storm's Prob1E / Prob0A for Pmax [G !hazard]).

Over the support of F alone, no probability read but whether an upper bound is positive:

* ``sure``: the greatest set of states that are goals or keep a usable action whose every
  successor is in the set and not a hazard (value exactly 1, the exact controller's dom(C));
* ``never``: the states with no path to ``sure`` through successors of positive upper
  probability that are not hazards (value 0 for the upper bound).

:mod:`shieldgame.sound_values` fixes both sets before it iterates the other states.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["sure_and_never"]


@numba.njit(cache=True)
def _reverse(succ, usable):
    """CSR of the predecessors: for each state s', the (pair index s * A + a, slot k) with succ[s, a, k] = s'."""
    n_states, n_actions, width = succ.shape
    start = np.zeros(n_states + 1, dtype=np.int64)
    for s in range(n_states):
        for a in range(n_actions):
            if usable[s, a]:
                for k in range(width):
                    if succ[s, a, k] >= 0:
                        start[succ[s, a, k] + 1] += 1
    for s in range(n_states):
        start[s + 1] += start[s]
    fill = start[:-1].copy()
    pair = np.empty(start[-1], dtype=np.int64)
    slot = np.empty(start[-1], dtype=np.int64)
    for s in range(n_states):
        for a in range(n_actions):
            if usable[s, a]:
                for k in range(width):
                    s2 = succ[s, a, k]
                    if s2 >= 0:
                        pair[fill[s2]] = s * n_actions + a
                        slot[fill[s2]] = k
                        fill[s2] += 1
    return start, pair, slot


@numba.njit(cache=True)
def _live_pairs(succ, usable, hazard):
    """The usable pairs with no hazard successor, and how many each state has."""
    n_states, n_actions, width = succ.shape
    alive = usable.copy()
    live_pairs = np.zeros(n_states, dtype=np.int64)
    for s in range(n_states):
        for a in range(n_actions):
            for k in range(width):
                if alive[s, a] and succ[s, a, k] >= 0 and hazard[succ[s, a, k]]:
                    alive[s, a] = False
            live_pairs[s] += alive[s, a]
    return alive, live_pairs


@numba.njit(cache=True)
def _sure(succ, usable, hazard, goal, start, pair):
    """The greatest set of goals and states keeping a pair whose successors are all in the set and not hazards."""
    n_states, n_actions = usable.shape
    alive, live_pairs = _live_pairs(succ, usable, hazard)
    sure = np.ones(n_states, dtype=np.bool_)
    stack = np.empty(n_states, dtype=np.int64)
    top = 0
    for s in range(n_states):
        if live_pairs[s] == 0 and not goal[s]:
            sure[s] = False
            stack[top] = s
            top += 1
    # remove states until every kept one is a goal or keeps a live pair
    while top > 0:
        top -= 1
        s2 = stack[top]
        for i in range(start[s2], start[s2 + 1]):
            s, a = pair[i] // n_actions, pair[i] % n_actions
            if not alive[s, a]:
                continue
            alive[s, a] = False
            live_pairs[s] -= 1
            if live_pairs[s] == 0 and sure[s] and not goal[s]:
                sure[s] = False
                stack[top] = s
                top += 1
    return sure


@numba.njit(cache=True)
def _reach(upper, hazard, sure, start, pair, slot, n_actions):
    """The states with a path to ``sure`` through successors of positive upper probability that are not hazards."""
    n_states = sure.shape[0]
    reach = sure.copy()
    stack = np.empty(n_states, dtype=np.int64)
    top = 0
    for s in range(n_states):
        if sure[s] and not hazard[s]:
            stack[top] = s
            top += 1
    while top > 0:
        top -= 1
        s2 = stack[top]
        for i in range(start[s2], start[s2 + 1]):
            s, a = pair[i] // n_actions, pair[i] % n_actions
            if not reach[s] and upper[s, a, slot[i]] > 0.0:
                reach[s] = True
                stack[top] = s
                top += 1
    return reach


@numba.njit(cache=True)
def _sure_and_never(succ, upper, usable, hazard, goal):
    start, pair, slot = _reverse(succ, usable)
    sure = _sure(succ, usable, hazard, goal, start, pair)
    return sure, ~_reach(upper, hazard, sure, start, pair, slot, succ.shape[1])


def sure_and_never(successors, upper, usable, hazard, goal) -> tuple[np.ndarray, np.ndarray]:
    """bool (S,) twice: the states of value exactly 1, and those that cannot reach them (module docstring, step 1).

    Args: the int (S, A, B) successor table, the float64 (S, A, B) upper
    probabilities, the usable pairs (S, A), the hazard states (S,) and the goal
    states (S,), all of the constant tail.
    """
    return _sure_and_never(
        np.ascontiguousarray(successors, dtype=np.int32),
        np.ascontiguousarray(upper, dtype=np.float64),
        np.ascontiguousarray(usable, dtype=np.bool_),
        np.ascontiguousarray(hazard, dtype=np.bool_),
        np.ascontiguousarray(goal, dtype=np.bool_),
    )
