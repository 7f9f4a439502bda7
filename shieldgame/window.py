"""The planning window of Algorithm 1 (lines 7-9): Reach-bar(s_t, N+1), Reach-bar(s_t, N) and their pairs.

At a state s_t whose proposal is not verified safe, the predictive shield
copies the learner's Q over Reach-bar(s_t, N+1) into Q_W (line 8) and backs
up pairs observed by the sample model with state in Reach-bar(s_t, N). This
module builds that window locally, in one compiled call
(:func:`window_parts`): a breadth-first search over the safety model's
successor table with a small hash set (:func:`reach_window`), so the cost
follows the window, never the world. Q_W rows also exist for model
next-states outside Reach-bar(s_t, N+1) (a learned model may disagree with
F); :class:`WindowParts` says where they go.

The reference builds the same window by the book, from world-sized masks
(:func:`shieldgame.reference_planning.window_by_masks`).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numba
import numpy as np

from shieldgame.arenas.base import MAX_HORIZON, integer
from shieldgame.kernel_args import kernel_array, model_arrays
from shieldgame.kernels import doubled, hash_slot, rehashed

__all__ = ["Window", "WindowParts", "window", "window_parts"]  # reach_window: the compiled search, internal


@numba.njit(cache=True)
def reach_window(successors: np.ndarray, state: int, horizon: int) -> tuple[np.ndarray, np.ndarray]:
    """Reach-bar_F(state, horizon) by breadth-first search: (sorted states, their distances).

    A hash set of the states found (open addressing in a small array that
    grows when half full), not a mask over all states, so the cost is that
    of the window (times actions and branching), not of the world. The
    buffers start at the size of a typical planning window, and a window of
    up to 64 states is sorted by insertion (fewer steps than a general sort).
    """
    n_states, n_actions, branching = successors.shape[0], successors.shape[1], successors.shape[2]
    if state < 0 or state >= n_states:
        raise ValueError("state " + str(state) + " is outside 0.." + str(n_states - 1))
    if horizon < 0 or horizon > MAX_HORIZON + 1:  # a window reaches one step past its horizon
        raise ValueError("the planning window's horizon is outside 0..MAX_HORIZON (shieldgame.arenas.base)")
    keys = np.full(128, -1, dtype=np.int64)
    order = np.empty(64, dtype=np.int64)
    dist = np.empty(64, dtype=np.int64)
    keys[hash_slot(keys, state)] = state
    order[0] = state
    dist[0] = 0
    count = 1
    head = 0
    while head < count:
        s = order[head]
        d = dist[head]
        head += 1
        if d >= horizon:
            continue
        for a in range(n_actions):
            for k in range(branching):
                s2 = successors[s, a, k]
                if s2 < 0:
                    continue
                if s2 >= n_states:
                    raise ValueError(
                        "the safety model's successor "
                        + str(s2)
                        + " of ("
                        + str(s)
                        + ", "
                        + str(a)
                        + ") is outside 0.."
                        + str(n_states - 1)
                    )
                i = hash_slot(keys, s2)
                if keys[i] == s2:
                    continue
                keys[i] = s2
                if count == order.shape[0]:
                    order, dist = doubled(order, count), doubled(dist, count)
                order[count] = s2
                dist[count] = d + 1
                count += 1
                if 2 * count > keys.shape[0]:  # keep it at most half full: short probes
                    keys = rehashed(order, count, 2 * keys.shape[0])
    return _sorted_by_state(order, dist, count)


@numba.njit(cache=True, inline="always")
def _sorted_by_state(order: np.ndarray, dist: np.ndarray, count: int) -> tuple[np.ndarray, np.ndarray]:
    """The first ``count`` (state, distance) pairs in state order: by insertion up to 64 states, else argsort."""
    if count > 64:
        by_state = np.argsort(order[:count])
        return order[by_state], dist[by_state]
    for i in range(1, count):  # the states are distinct: any sort gives the same order
        s, d = order[i], dist[i]
        j = i - 1
        while j >= 0 and order[j] > s:
            order[j + 1] = order[j]
            dist[j + 1] = dist[j]
            j -= 1
        order[j + 1] = s
        dist[j + 1] = d
    return order[:count], dist[:count]


@numba.njit(cache=True)
def _claims(s2: int, n_states: int) -> str:
    return "the learner's sample model claims successor state " + str(s2) + ", outside 0.." + str(n_states - 1)


@numba.njit(cache=True)
def _not_an_action(s: int, a: int, b: int) -> str:
    return "the controller's a_safe(" + str(s) + ", " + str(a) + ") = " + str(b) + " is not an action"


@numba.njit(cache=True)
def _window_pairs(
    states: np.ndarray, model_next: np.ndarray, safe_table: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Observed pairs with state in ``states`` (state, then action order) and their corrected next states.

    A successor the model claims is range-checked here, where it is read.
    """
    n_states, n_actions = model_next.shape
    ps = np.empty(states.shape[0] * n_actions, dtype=np.int64)
    pa = np.empty(states.shape[0] * n_actions, dtype=np.int64)
    nxt = np.empty(states.shape[0] * n_actions, dtype=np.int64)
    n = 0
    m = 0
    for i in range(states.shape[0]):
        s = states[i]
        for a in range(n_actions):
            if model_next[s, a] >= 0:
                ps[n] = s
                pa[n] = a
                n += 1
                b = safe_table[s, a]
                if b >= n_actions:
                    raise ValueError(_not_an_action(s, a, b))
                if b >= 0:
                    s2 = model_next[s, b]
                    if s2 >= n_states:
                        raise ValueError(_claims(s2, n_states))
                    if s2 >= 0:
                        nxt[m] = s2
                        m += 1
    return ps[:n], pa[:n], nxt[:m]


@numba.njit(cache=True)
def _window_core(
    successors: np.ndarray, state: int, horizon: int, model_next: np.ndarray, safe_table: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(reach_n1, reach_n, local_states, pair_states, pair_actions, extra): see :func:`_window_arrays`."""
    states, dist = reach_window(successors, state, horizon + 1)
    count = 0
    for i in range(states.shape[0]):
        if dist[i] <= horizon:
            count += 1
    reach_n = np.empty(count, dtype=np.int64)
    count = 0
    for i in range(states.shape[0]):
        if dist[i] <= horizon:
            reach_n[count] = states[i]
            count += 1
    ps, pa, nxt = _window_pairs(reach_n, model_next, safe_table)
    outside = np.empty(nxt.shape[0], dtype=np.int64)
    m = 0
    for v in nxt:
        i = np.searchsorted(states, v)
        if i == states.shape[0] or states[i] != v:
            outside[m] = v
            m += 1
    if m == 0:  # the model agrees with F on the window (the common case): no extra rows
        return states, reach_n, states, ps, pa, outside[:0]
    extra = np.unique(outside[:m])
    return states, reach_n, np.sort(np.concatenate((states, extra))), ps, pa, extra


@numba.njit(cache=True)
def _window_arrays(
    successors: np.ndarray, state: int, horizon: int, model_next: np.ndarray, safe_table: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Everything :class:`Window` holds, in one compiled call.

    Returns (reach_n1, reach_n, local_states, pair_states, pair_actions,
    extra, rows_n1, rows_extra): ``extra`` are the model next-states of the
    corrected window pairs outside reach_n1 (sorted, unique), and rows_* the
    Q_W rows of reach_n1 and of extra within local_states = reach_n1 ∪ extra.
    """
    states, reach_n, local, ps, pa, extra = _window_core(successors, state, horizon, model_next, safe_table)
    rows_n1 = np.searchsorted(local, states)
    rows_extra = np.searchsorted(local, extra)
    return states, reach_n, local, ps, pa, extra, rows_n1, rows_extra


class Window(NamedTuple):
    """What one planning phase works on (a record: built once per planning decision, so a cheap one).

    Attributes:
        state, t, horizon: s_t, the frozen time and N.
        reach_n: sorted Reach-bar(s_t, N) (where samples are drawn).
        reach_n1: sorted Reach-bar(s_t, N+1) (the Q_W copy of line 8).
        local_states: sorted states with a Q_W row: reach_n1 plus any model
            next-state of a window pair outside it.
        pair_states, pair_actions: the model's observed pairs with state in
            reach_n, in (state, action) order; samples index into these.
    """

    state: int
    t: int
    horizon: int
    reach_n: np.ndarray
    reach_n1: np.ndarray
    local_states: np.ndarray
    pair_states: np.ndarray
    pair_actions: np.ndarray

    @property
    def n_pairs(self) -> int:
        return int(len(self.pair_states))

    def local_index(self, state: int) -> int:
        """Row of ``state`` in Q_W (ValueError if it has none)."""
        i = int(np.searchsorted(self.local_states, state))
        if i >= len(self.local_states) or self.local_states[i] != state:
            raise ValueError(f"state {state} has no row in this window's Q_W")
        return i


class WindowParts(NamedTuple):
    """A window and what filling its Q_W needs.

    Attributes:
        window: the :class:`Window`.
        extra: the model next-states of the corrected window pairs outside
            Reach-bar(s_t, N+1) (sorted; a learned model may disagree with F).
        rows_n1, rows_extra: the Q_W rows (indices into
            ``window.local_states``) of ``window.reach_n1`` and of ``extra``.
    """

    window: Window
    extra: np.ndarray
    rows_n1: np.ndarray
    rows_extra: np.ndarray


def window(controller: Any, model: Any, state: int, t: int, horizon: int) -> Window:
    """The planning window of s_t at time t for horizon N, computed locally (no world-sized arrays)."""
    return window_parts(controller, model, state, t, horizon).window


def window_parts(controller: Any, model: Any, state: int, t: int, horizon: int) -> WindowParts:
    """:func:`window`, plus what filling Q_W needs (:class:`WindowParts`), in one compiled call.

    ``model`` is a SampleModel-like object or the :class:`~shieldgame.kernel_args.ModelArrays`
    already taken from one. Raises ValueError for model arrays the compiled
    loop cannot read, and for a model successor outside the states.
    """
    state, t, horizon = int(state), int(t), _window_horizon(horizon)
    safe_table, successors = _controller_tables(controller, t)
    arrays = model_arrays(model, controller.n_states, controller.n_actions)  # last, right before the loop
    reach_n1, reach_n, local, ps, pa, extra, rows_n1, rows_extra = _window_arrays(
        successors, state, horizon, arrays.next_state, safe_table
    )
    return WindowParts(Window(state, t, horizon, reach_n, reach_n1, local, ps, pa), extra, rows_n1, rows_extra)


def _window_horizon(horizon: Any) -> int:
    """A planning window's horizon (N plus its margin) as an int in 0..MAX_HORIZON, else ValueError."""
    return integer(horizon, "the planning window's horizon (N + window_margin)", minimum=0, maximum=MAX_HORIZON)


def _controller_tables(controller: Any, t: int) -> tuple[np.ndarray, np.ndarray]:
    """a_safe at time t and F's successor table, checked for the compiled loops."""
    n_states, n_actions = controller.n_states, controller.n_actions
    safe_table = kernel_array(
        controller.safe_action_table(t), "controller.safe_action_table(t)", (n_states, n_actions), np.int64
    )
    successors = controller.model.successors
    if not isinstance(successors, np.ndarray) or successors.ndim != 3:
        raise ValueError(
            f"controller.model.successors must be an int64 (S, A, B) array, got {type(successors).__name__}"
        )
    kernel_array(successors, "controller.model.successors", (n_states, n_actions, successors.shape[2]), np.int64)
    return safe_table, successors
