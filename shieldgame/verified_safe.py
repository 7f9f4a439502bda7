"""The N-step verified-safe check in one compiled loop: isVerifiedSafe of "the proposal at s_t, greedy elsewhere".

The paper's isVerifiedSafe(π, N) pushes the set of states π can be in
forward N + 1 times and asks, at each step i, that every input π takes is
in C_i. Here π is "``proposed`` at ``state``, the first argmax of a Q-table
elsewhere" (the predictive shield's question at every step), and C_i is
read from the controller's distinct layers: a boolean ``allowed`` stack or
a_safe's int64 stack (``_permits`` reads either). The
:class:`~shieldgame.controller.SafetyController` calls
:func:`verified_safe_greedy_kernel`; the one-call decision
(:mod:`shieldgame.compiled_decision`) inlines :func:`verified_safe_core`.
"""

from __future__ import annotations

import numba
import numpy as np
from numba import types
from numba.core.extending import overload

from shieldgame.arenas.base import MAX_HORIZON
from shieldgame.kernels import doubled, first_argmax, hash_slot, rehashed

__all__: list[str] = []  # internal: the controller's check and the one-call decision import these by name


def _permits(table: np.ndarray, layer: int, s: int, a: int) -> bool:
    """Whether ``a`` is in C_t(s) by one of the controller's tables: ``allowed`` (bool) or a_safe (int)."""
    raise NotImplementedError("compiled only (numba overload)")


@overload(_permits)
def _permits_compiled(table, layer, s, a):
    if isinstance(table.dtype, types.Boolean):
        return lambda table, layer, s, a: table[layer, s, a]
    return lambda table, layer, s, a: table[layer, s, a] == a  # a_safe(s, a) == a exactly on C_t(s)


@numba.njit(cache=True)
def verified_safe_core(
    successors: np.ndarray,
    allowed: np.ndarray,
    layer_of: np.ndarray,
    t: int,
    horizon: int,
    state: int,
    proposed: int,
    values: np.ndarray,
) -> int:
    """isVerifiedSafe of "``proposed`` at ``state``, argmax of ``values`` elsewhere": 1 safe, 0 not, -1 outside dom(C_t).

    ``allowed`` holds the distinct layers of C_t, as booleans or as a_safe's
    tables (an action is allowed where a_safe keeps it), and
    ``layer_of[min(i, T)]`` the layer of time i; the caller checks the arguments' ranges and that
    ``values`` covers the (states, actions) of ``successors``. dom(C_t) is
    the set of states with some allowed action. Each step's frontier is kept
    as a list of distinct states, deduplicated by one small hash set that is
    emptied again after the step, so a check holds two steps' states whatever
    N is (the verdict does not depend on the frontier's order). A horizon
    outside 0..MAX_HORIZON raises ``ValueError`` (the step count and the time
    arithmetic stay in range); the steps are counted from 0, so a late ``t``
    cannot overflow either.
    """
    if horizon < 0 or horizon > MAX_HORIZON:
        raise ValueError("the verified-safe horizon is outside 0..MAX_HORIZON (shieldgame.arenas.base)")
    if t < 0:
        raise ValueError("the verified-safe check's time step is negative")
    branching = successors.shape[2]
    last = layer_of.shape[0] - 1
    first = min(t, last)  # time t + j reads layer_of[min(first + j, last)]: no t + N to overflow
    if not _in_domain(allowed, layer_of[first], state, successors.shape[1]):
        return -1
    frontier = np.empty(16, dtype=np.int64)  # this step's distinct states
    following = np.empty(16, dtype=np.int64)  # the next step's
    keys = np.full(32, -1, dtype=np.int64)  # the next step's states, as a set
    frontier[0] = state
    count = 1
    for j in range(horizon + 1):
        layer = layer_of[min(first + j, last)]
        found = 0
        for r in range(count):
            s = frontier[r]
            a = proposed if s == state else first_argmax(values, s)
            if not _permits(allowed, layer, s, a):
                return 0
            if j == horizon:
                continue  # the last step's successors are not checked
            for k in range(branching):
                s2 = successors[s, a, k]
                if s2 >= 0:
                    keys, following, found = _pushed(keys, following, found, s2)
        _emptied(keys, following, found)
        frontier, following = following, frontier
        count = found
    return 1


@numba.njit(cache=True, inline="always")
def _in_domain(allowed: np.ndarray, layer: int, state: int, n_actions: int) -> bool:
    """Whether ``state`` is in dom(C_t) of ``layer``: some action is allowed there."""
    for c in range(n_actions):
        if _permits(allowed, layer, state, c):
            return True
    return False


@numba.njit(cache=True, inline="always")
def _pushed(keys: np.ndarray, following: np.ndarray, found: int, s2: int) -> tuple[np.ndarray, np.ndarray, int]:
    """Add ``s2`` to the next step's states unless the set ``keys`` has it: the set, the list (either
    grown when full) and the new count."""
    slot = hash_slot(keys, s2)
    if keys[slot] != -1:
        return keys, following, found
    keys[slot] = s2
    if found == following.shape[0]:
        following = doubled(following, found)
    following[found] = s2
    found += 1
    if 2 * found > keys.shape[0]:  # at most half full: short probes
        keys = rehashed(following, found, 4 * keys.shape[0])
    return keys, following, found


@numba.njit(cache=True, inline="always")
def _emptied(keys: np.ndarray, inserted: np.ndarray, count: int) -> None:
    """Empty the hash set ``keys`` of the first ``count`` states of ``inserted``, for the next step.

    Removing the keys in the reverse order of their insertion undoes each
    insertion exactly (no probe chain is cut before it is walked).
    """
    for q in range(count - 1, -1, -1):
        keys[hash_slot(keys, inserted[q])] = -1


@numba.njit(cache=True)
def verified_safe_greedy_kernel(
    successors: np.ndarray,
    allowed: np.ndarray,
    layer_of: np.ndarray,
    t: int,
    horizon: int,
    state: int,
    proposed: int,
    values: np.ndarray,
) -> int:
    """:func:`verified_safe_core` as its own compiled entry (the controller's method calls this)."""
    return verified_safe_core(successors, allowed, layer_of, t, horizon, state, proposed, values)
