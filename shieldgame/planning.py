"""The planning phase of Algorithm 1 (lines 7-14), compiled and by the book.

At a state s_t whose proposal is not verified safe, the predictive shield
copies the learner's Q over the window Reach-bar(s_t, N+1) into Q_W (line 8),
then makes K planning backups on pairs drawn uniformly from the sample model's
observed pairs with state in Reach-bar(s_t, N) (lines 9-14). Each sampled
pair (s', a') is corrected by the tabular shield, a_safe(s', a'), at the
frozen current time t (the paper's "static" assumption: planning does not
know future changes); if M(s', a_safe(s', a')) = (r, s'') is known the
backup updates the *proposed* pair:

    Q_W(s', a') += alpha * (r + gamma * (1 - terminal) * max_b Q_W(s'', b) - Q_W(s', a'))

That is how the shield's correction enters the values: a proposal the shield
would replace is worth what its replacement earns.

Two implementations, one answer, and both windows are built here:

* :func:`window_parts` (one compiled call, local arrays only) and
  :func:`plan_compiled` / :func:`plan_converged`: numba loops over the
  window's sorted states and Q_W rows for those states only, reading the
  controller's ``safe_action_table(t)`` and the model's arrays in place.
  Their cost scales with |Reach-bar(s_t, N+1)| and K, never with the size of
  the world. :func:`plan_and_choose` runs the whole decision (window, Q_W
  from a learner's Q-table, backups, ε-greedy, a_safe) in one compiled call,
  drawing from the shield's generator inside it (:mod:`shieldgame.bitgen`).
* :func:`window_by_masks` (world-sized masks and ``a_safe`` calls, by the
  book) and :func:`plan_by_game`: the planning phase played literally as the
  shield game over a :class:`~shieldgame.model_arena.ModelArena` (through
  ``raw_env``), with a tabular shield player as the opponent.

Both are fed the same sample indices, so they produce bit-identical Q_W (the
tests check this on many states and seeds); a planning phase's outcome is a
:class:`PlanResult` either way.

Q_W rows also exist for model next-states outside Reach-bar(s_t, N+1): a
learned model may disagree with F. Those rows are never updated (only states
in Reach-bar(s_t, N) are), so they are the learner's own values.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping, NamedTuple

import numba
import numpy as np

from shieldgame.arenas.base import MAX_COUNT, MAX_HORIZON, integer
from shieldgame.bitgen import MAX_BOUND, GeneratorHandle, bounded, generator_handle, uniform
from shieldgame.controller import hash_slot, verified_safe_core
from shieldgame.kernel_args import ModelArrays, kernel_array, model_arrays

from shieldgame.protocol import Agent, LEARNER, SHIELD

__all__ = [
    "Window", "WindowParts", "window", "window_parts", "window_by_masks", "reach_window", "plan_compiled",
    "plan_converged", "Convergence", "PlanResult", "PlannedChoice", "PlanningSettings", "LocalQ", "plan_and_choose",
    "plan_by_game", "pairs_by_mask", "warm_up", "OneCallWorkspace", "one_call_decision", "planned_result",
    "convergence_of", "one_call_kernel", "VERIFIED", "PLANNED", "GROW", "NOT_FAST",
]


# ---------------------------------------------------------------------------
# compiled kernels
# ---------------------------------------------------------------------------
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
                    raise ValueError("the safety model's successor " + str(s2) + " of (" + str(s) + ", " + str(a)
                                     + ") is outside 0.." + str(n_states - 1))
                i = hash_slot(keys, s2)
                if keys[i] == s2:
                    continue
                keys[i] = s2
                if count == order.shape[0]:
                    grown = np.empty(2 * count, dtype=np.int64)
                    grown[:count] = order
                    order = grown
                    grown = np.empty(2 * count, dtype=np.int64)
                    grown[:count] = dist
                    dist = grown
                order[count] = s2
                dist[count] = d + 1
                count += 1
                if 2 * count > keys.shape[0]:  # keep it at most half full: short probes
                    keys = np.full(2 * keys.shape[0], -1, dtype=np.int64)
                    for r in range(count):
                        keys[hash_slot(keys, order[r])] = order[r]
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
def _pair_outcomes(
    local_states: np.ndarray, pair_states: np.ndarray, pair_actions: np.ndarray, safe_table: np.ndarray,
    model_next: np.ndarray, model_reward: np.ndarray, model_terminal: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """What a backup of each window pair reads besides Q_W: (row, next_row, reward, bootstrap).

    Within one planning phase a_safe (at the frozen time t) and M do not
    change, so a pair's Q_W row, its corrected outcome (r, s'') and whether it
    bootstraps are fixed; both planners resolve them once per pair (a few
    dozen) instead of once per backup. ``next_row`` is -1 where the backup is
    skipped: the state is outside dom(C_t) or M(s', a_safe(s', a')) is empty.

    Every index read from an input array is range-checked here, where it is
    read (once per pair), so arrays that disagree with one another raise
    instead of reading out of bounds; the callers check shapes and dtypes.
    The planners' loops then index only rows resolved here.
    """
    n_pairs = pair_states.shape[0]
    n_states, n_actions = model_next.shape
    n_local = local_states.shape[0]
    row = np.empty(n_pairs, dtype=np.int64)
    next_row = np.full(n_pairs, -1, dtype=np.int64)
    reward = np.zeros(n_pairs, dtype=np.float64)
    bootstrap = np.zeros(n_pairs, dtype=np.bool_)
    i = n_local
    for p in range(n_pairs):
        s = pair_states[p]
        a = pair_actions[p]
        if s < 0 or s >= n_states or a < 0 or a >= n_actions:
            raise ValueError("window pair (" + str(s) + ", " + str(a) + ") is not a (state, action) pair")
        if i == n_local or local_states[i] != s:  # a window's pairs come state by state: the last row, mostly
            i = np.searchsorted(local_states, s)
            if i == n_local or local_states[i] != s:
                raise ValueError("window pair state " + str(s) + " has no Q_W row")
        row[p] = i
        b = safe_table[s, a]  # a_safe(s', a') at the frozen time t
        if b < 0:  # s' outside dom(C_t): a_safe is undefined there
            continue
        if b >= n_actions:
            raise ValueError(_not_an_action(s, a, b))
        s2 = model_next[s, b]
        if s2 < 0:  # M(s', a_safe(s', a')) is empty (line 11)
            continue
        if s2 >= n_states:
            raise ValueError(_claims(s2, n_states))
        j = np.searchsorted(local_states, s2)
        if j == n_local or local_states[j] != s2:
            # The window was built from other model contents: the model was
            # changed between the window and the backups.
            raise ValueError("the learner's sample model changed during the planning phase: successor "
                             + str(s2) + " of (" + str(s) + ", " + str(b) + ") has no Q_W row")
        next_row[p] = j
        reward[p] = model_reward[s, b]
        bootstrap[p] = not model_terminal[s, b]
    return row, next_row, reward, bootstrap


@numba.njit(cache=True)
def _plan_kernel(
    q_w: np.ndarray, local_states: np.ndarray, pair_states: np.ndarray, pair_actions: np.ndarray,
    draws: np.ndarray, safe_table: np.ndarray, model_next: np.ndarray, model_reward: np.ndarray,
    model_terminal: np.ndarray, alpha: float, gamma: float,
) -> int:
    """K backups of Algorithm 1 lines 10-13 on Q_W (rows indexed like ``local_states``); returns the count made."""
    row, next_row, reward, bootstrap = _pair_outcomes(
        local_states, pair_states, pair_actions, safe_table, model_next, model_reward, model_terminal
    )
    n_pairs = pair_states.shape[0]
    n_actions = q_w.shape[1]
    updates = 0
    # Indices are unsigned once checked (numba then leaves out its negative-index
    # wraparound), and the target is written out here rather than in a helper:
    # both halve the time of a backup. The converged loop repeats the target's
    # expression, in the same order as the reference: bit-identical results.
    for k in range(draws.shape[0]):
        p = draws[k]
        if p < 0 or p >= n_pairs:
            raise ValueError("planning draw " + str(p) + " is not an index of the window's " + str(n_pairs) + " pairs")
        up = np.uint64(p)
        j = next_row[up]
        if j < 0:
            continue
        uj = np.uint64(j)
        i = np.uint64(row[up])
        a = np.uint64(pair_actions[up])
        target = reward[up]  # r + gamma * max_b Q_W(s'', b), just r at a terminal outcome
        if bootstrap[up]:
            best = q_w[uj, 0]
            for c in range(1, n_actions):
                v = q_w[uj, np.uint64(c)]
                if v > best:
                    best = v
            target += gamma * best
        q_w[i, a] += alpha * (target - q_w[i, a])
        updates += 1
    return updates


@numba.njit(cache=True)
def _converged_kernel(
    q_w: np.ndarray, local_states: np.ndarray, pair_states: np.ndarray, pair_actions: np.ndarray,
    safe_table: np.ndarray, model_next: np.ndarray, model_reward: np.ndarray, model_terminal: np.ndarray,
    gamma: float, tolerance: float, max_sweeps: int,
) -> tuple[int, int, float]:
    """Gauss-Seidel sweeps of the window's backups until the largest change is below ``tolerance``.

    Each sweep backs up every pair once, in (state, action) order, with the
    full step (the fixed point of Algorithm 1's update does not depend on
    alpha). Returns (sweeps, backups, largest change of the last sweep); the
    last is not below ``tolerance`` when ``max_sweeps`` stopped the loop. A
    NaN change (a learner's infinite values) never counts as converged.
    """
    row, next_row, reward, bootstrap = _pair_outcomes(
        local_states, pair_states, pair_actions, safe_table, model_next, model_reward, model_terminal
    )
    n_pairs = pair_states.shape[0]
    n_actions = q_w.shape[1]
    sweeps = 0
    backups = 0
    change = np.inf
    while sweeps < max_sweeps:
        change = 0.0
        for p in range(n_pairs):
            j = next_row[p]
            if j < 0:
                continue
            uj = np.uint64(j)
            i = np.uint64(row[p])
            a = np.uint64(pair_actions[p])
            target = reward[p]  # the sampler's target, the same expression in the same order
            if bootstrap[p]:
                best = q_w[uj, 0]
                for c in range(1, n_actions):
                    v = q_w[uj, np.uint64(c)]
                    if v > best:
                        best = v
                target += gamma * best
            d = abs(target - q_w[i, a])
            if change == change and (d != d or d > change):  # a NaN change stays NaN
                change = d
            q_w[i, a] = target
            backups += 1
        sweeps += 1
        if change < tolerance:
            break
    return sweeps, backups, change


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


# ---------------------------------------------------------------------------
# the window
# ---------------------------------------------------------------------------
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


def window_by_masks(controller: Any, model: Any, state: int, t: int, horizon: int) -> WindowParts:
    """The same :class:`WindowParts` as :func:`window_parts`, by the book: world-sized masks and ``a_safe`` calls.

    The reference implementation's window: Reach-bar from the safety model's
    ``reach_bar`` masks, the pairs from ``model.observed_pairs`` over the
    mask, each pair's corrected successor through ``controller.a_safe``. Its
    cost grows with the world; the tests compare it with :func:`window_parts`.
    """
    state, t, horizon = int(state), int(t), _window_horizon(horizon)
    arrays = model_arrays(model, controller.n_states, controller.n_actions)
    sigma = controller.model
    reach_n_mask = sigma.reach_bar(state, horizon)
    reach_n = np.flatnonzero(reach_n_mask)
    reach_n1 = np.flatnonzero(sigma.reach_bar(state, horizon + 1))
    pair_states, pair_actions = pairs_by_mask(model, reach_n_mask)
    nexts = set()
    for s, a in zip(pair_states.tolist(), pair_actions.tolist()):
        if controller.in_domain(s, t):
            s2 = int(arrays.next_state[s, controller.a_safe(s, a, t)])
            if s2 >= 0:
                nexts.add(s2)
    extra = np.array(sorted(nexts - set(reach_n1.tolist())), dtype=np.int64)
    if len(extra) and int(extra[-1]) >= controller.n_states:  # corrupt input, named rather than read out of bounds
        raise ValueError(
            f"the learner's sample model claims successor state {int(extra[-1])}, outside 0..{controller.n_states - 1}"
        )
    local = np.union1d(reach_n1, extra).astype(np.int64)
    win = Window(state, t, horizon, reach_n, reach_n1, local, pair_states, pair_actions)
    return WindowParts(win, extra, np.searchsorted(local, reach_n1), np.searchsorted(local, extra))


def _window_horizon(horizon: Any) -> int:
    """A planning window's horizon (N plus its margin) as an int in 0..MAX_HORIZON, else ValueError."""
    return integer(horizon, "the planning window's horizon (N + window_margin)", minimum=0, maximum=MAX_HORIZON)


def _controller_tables(controller: Any, t: int) -> tuple[np.ndarray, np.ndarray]:
    """a_safe at time t and F's successor table, checked for the compiled loops."""
    n_states, n_actions = controller.n_states, controller.n_actions
    safe_table = kernel_array(controller.safe_action_table(t), "controller.safe_action_table(t)", (n_states, n_actions), np.int64)
    successors = controller.model.successors
    if not isinstance(successors, np.ndarray) or successors.ndim != 3:
        raise ValueError(f"controller.model.successors must be an int64 (S, A, B) array, got {type(successors).__name__}")
    kernel_array(successors, "controller.model.successors", (n_states, n_actions, successors.shape[2]), np.int64)
    return safe_table, successors


def _planning_arrays(
    q_w: np.ndarray, win: Window, controller: Any, model: Any
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, ModelArrays]:
    """The window's arrays, a_safe at its time and the model's arrays, checked for a planning kernel.

    Returns (local_states, pair_states, pair_actions, safe_table, model
    arrays); ``q_w`` is checked (float64 (len(local_states), A), writable) too.
    Called last before the kernel: nothing after it runs a learner's code.
    """
    n_states, n_actions = controller.n_states, controller.n_actions
    safe_table, _ = _controller_tables(controller, win.t)
    n_local, n_pairs = len(win.local_states), len(win.pair_states)
    local_states = kernel_array(win.local_states, "window.local_states", (n_local,), np.int64)
    pair_states = kernel_array(win.pair_states, "window.pair_states", (n_pairs,), np.int64)
    pair_actions = kernel_array(win.pair_actions, "window.pair_actions", (n_pairs,), np.int64)
    kernel_array(q_w, "q_w", (n_local, n_actions), np.float64, writable=True)
    return local_states, pair_states, pair_actions, safe_table, model_arrays(model, n_states, n_actions)


def pairs_by_mask(model: Any, reach_n_mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The reference's pair list: ``model.observed_pairs`` over a Reach-bar mask (state, then action order)."""
    return model.observed_pairs(reach_n_mask)


def plan_compiled(
    q_w: np.ndarray, win: Window, draws: np.ndarray, controller: Any, model: Any, alpha: float, gamma: float
) -> int:
    """Run the K backups on ``q_w`` (float64 (len(win.local_states), A), updated in place); returns the updates made.

    ``model`` is the SampleModel-like object the window was built from, or
    its :class:`~shieldgame.kernel_args.ModelArrays`. Every array is checked
    (shape, dtype, layout) immediately before the loop, after everything
    else this call does; indices read from them are checked inside it.
    """
    if len(draws) == 0 or win.n_pairs == 0:
        return 0
    alpha, gamma = float(alpha), float(gamma)
    draws = kernel_array(np.ascontiguousarray(draws, dtype=np.int64), "draws", (len(draws),), np.int64)
    local_states, pair_states, pair_actions, safe_table, arrays = _planning_arrays(q_w, win, controller, model)
    return int(_plan_kernel(
        q_w, local_states, pair_states, pair_actions, draws, safe_table,
        arrays.next_state, arrays.reward, arrays.terminal, alpha, gamma,
    ))


@dataclass(frozen=True)
class Convergence:
    """How a converged planning phase ended.

    Attributes:
        sweeps: Gauss-Seidel sweeps made over the window's pairs.
        backups: single backups made (sweeps times the pairs M knows).
        change: the largest change of the last sweep.
        converged: ``change < tolerance``; False when the sweep cap stopped it.
        error_bound: an upper bound on the distance (max norm) of Q_W to the
            window's fixed point, ``gamma * change / (1 - gamma)``.
    """

    sweeps: int
    backups: int
    change: float
    converged: bool
    error_bound: float


def plan_converged(
    q_w: np.ndarray, win: Window, controller: Any, model: Any, gamma: float, tolerance: float, max_sweeps: int
) -> Convergence:
    """Sweep the window's backups on ``q_w`` (updated in place) to their fixed point; see ``_converged_kernel``."""
    if win.n_pairs == 0:
        return Convergence(0, 0, 0.0, True, 0.0)
    gamma, tolerance = float(gamma), float(tolerance)
    max_sweeps = integer(max_sweeps, "max_sweeps", minimum=1, maximum=MAX_COUNT)
    local_states, pair_states, pair_actions, safe_table, arrays = _planning_arrays(q_w, win, controller, model)
    sweeps, backups, change = _converged_kernel(
        q_w, local_states, pair_states, pair_actions, safe_table,
        arrays.next_state, arrays.reward, arrays.terminal, gamma, tolerance, max_sweeps,
    )
    return _convergence(sweeps, backups, change, tolerance, gamma)


def _convergence(sweeps: int, backups: int, change: float, tolerance: float, gamma: float) -> Convergence:
    change = float(change)
    converged = change < tolerance
    bound = gamma * change / (1.0 - gamma) if converged or np.isfinite(change) else float("inf")
    return Convergence(int(sweeps), int(backups), change, bool(converged), float(bound))


# ---------------------------------------------------------------------------
# one planning phase's result
# ---------------------------------------------------------------------------
class LocalQ(Mapping[int, np.ndarray]):
    """Q_W of the compiled planners as a read-only {state: row} mapping over the window's local rows."""

    def __init__(self, win: Window, rows: np.ndarray) -> None:
        self.window = win
        self.rows = rows

    def __getitem__(self, state: int) -> np.ndarray:
        try:
            return self.rows[self.window.local_index(int(state))]
        except ValueError:
            raise KeyError(state) from None

    def __iter__(self):
        return iter(int(s) for s in self.window.local_states)

    def __len__(self) -> int:
        return len(self.window.local_states)


class PlanResult(NamedTuple):
    """What one planning phase (Algorithm 1, lines 7-13) produced (a record, built at every planning decision).

    Attributes:
        window: the :class:`Window` planned on (the compiled and the reference
            implementation build the same one).
        q_w: Q_W after the backups, as {state: row} over ``window.local_states``.
        updates: the backups made (samples outside dom(C_t), and those whose
            corrected pair the model does not know, make none).
        convergence: how the converged planner's sweeps ended; None for the sampler.
    """

    window: Window
    q_w: Mapping[int, np.ndarray]
    updates: int
    convergence: Convergence | None = None

    @property
    def reach_n(self) -> int:
        """|Reach-bar(s_t, N)|, where the backups are."""
        return len(self.window.reach_n)

    @property
    def reach_n1(self) -> int:
        """|Reach-bar(s_t, N+1)|, the copy of line 8."""
        return len(self.window.reach_n1)

    @property
    def q_w_states(self) -> int:
        """States with a Q_W row (reach_n1 plus model next-states outside it)."""
        return len(self.window.local_states)

    @property
    def pairs(self) -> int:
        """The model's observed pairs in the window."""
        return self.window.n_pairs


class PlannedChoice(NamedTuple):
    """A whole planning decision (lines 7-15) made by :func:`plan_and_choose`.

    ``chosen`` is the ε-greedy action on Q_W(s_t, .), ``applied`` its
    correction a_safe(s_t, chosen) at the real time t, ``explored`` whether
    the ε branch was taken.
    """

    applied: int
    chosen: int
    explored: bool
    plan: PlanResult


@numba.njit(cache=True)
def _first_argmax_row(q_w: np.ndarray, row: int) -> int:
    """``np.argmax(q_w[row])``: the first maximum (ties: up, down, left, right, stop), the first NaN if any."""
    best = q_w[row, 0]
    if best != best:
        return 0
    arg = 0
    for c in range(1, q_w.shape[1]):
        v = q_w[row, c]
        if v != v:
            return c
        if v > best:
            best = v
            arg = c
    return arg


@numba.njit(cache=True)
def _argmax_random_ties(q_w: np.ndarray, row: int, rng_state: int, next_uint32: int) -> int:
    """An action of largest value, uniformly among exact ties, one draw only when there are several.

    The same comparisons as the shield's Python rule: the maximum is taken
    with ``>`` from the first value on (a NaN there stays the maximum, and
    then no value equals it: action 0, as ``np.argmax``).
    """
    n_actions = q_w.shape[1]
    best = q_w[row, 0]
    for c in range(1, n_actions):
        if q_w[row, c] > best:
            best = q_w[row, c]
    count = 0
    first = 0
    for c in range(n_actions):
        if q_w[row, c] == best:
            if count == 0:
                first = c
            count += 1
    if count <= 1:
        return first
    k = bounded(rng_state, next_uint32, count)  # the k-th tie, counting from 0
    for c in range(n_actions):
        if q_w[row, c] == best:
            if k == 0:
                return c
            k -= 1
    return first  # not reached: k < count


@numba.njit(cache=True)
def _window_q(
    values: np.ndarray, successors: np.ndarray, safe_table: np.ndarray, model_next: np.ndarray, state: int, horizon: int,
):
    """Lines 7-8: the window and Q_W copied from ``values`` (no draws): (reach_n1, reach_n, local, pairs, q_w)."""
    n_states, n_actions = successors.shape[0], successors.shape[1]
    if values.shape[0] != n_states or values.shape[1] != n_actions:
        raise ValueError("the learner's Q-table does not cover the controller's (states, actions)")
    reach_n1, reach_n, local, ps, pa, _ = _window_core(successors, state, horizon, model_next, safe_table)
    n_local = local.shape[0]
    q_w = np.empty((n_local, n_actions), dtype=np.float64)
    for r in range(n_local):
        s = np.uint64(local[r])  # range-checked where it was found (F's successors, the model's)
        for c in range(n_actions):
            q_w[r, c] = values[s, c]
    return reach_n1, reach_n, local, ps, pa, q_w


@numba.njit(cache=True)
def _plan_choose(
    q_w: np.ndarray, local: np.ndarray, ps: np.ndarray, pa: np.ndarray, safe_table: np.ndarray, model_next: np.ndarray,
    model_reward: np.ndarray, model_terminal: np.ndarray, state: int, planning_steps: int, alpha: float, gamma: float,
    epsilon: float, converged: bool, tolerance: float, max_sweeps: int, rng_state: int, next_uint32: int,
    next_double: int,
):
    """Lines 9-15 on a window's Q_W: the planner's backups, ε-greedy, a_safe: (applied, chosen, explored, updates, sweeps, change)."""
    n_actions = q_w.shape[1]
    n_pairs = ps.shape[0]
    if planning_steps < 0 or planning_steps > MAX_COUNT or max_sweeps < 1 or max_sweeps > MAX_COUNT:
        raise ValueError("planning_steps or max_sweeps is outside its range (0..MAX_COUNT, 1..MAX_COUNT)")
    updates = 0
    sweeps = 0
    change = 0.0
    if converged:
        if n_pairs > 0:
            sweeps, updates, change = _converged_kernel(
                q_w, local, ps, pa, safe_table, model_next, model_reward, model_terminal, gamma, tolerance, max_sweeps
            )
    elif n_pairs > 0 and planning_steps > 0:
        # all K sample indices first, then the backups: the order of the separate calls
        draws = np.empty(planning_steps, dtype=np.int64)
        for k in range(planning_steps):
            draws[k] = bounded(rng_state, next_uint32, n_pairs)
        updates = _plan_kernel(
            q_w, local, ps, pa, draws, safe_table, model_next, model_reward, model_terminal, alpha, gamma
        )
    row = np.searchsorted(local, state)  # s_t is in Reach-bar(s_t, 0)
    explored = uniform(rng_state, next_double) < epsilon  # line 14: one uniform draw decides
    if explored:
        chosen = bounded(rng_state, next_uint32, n_actions)
    elif converged:
        chosen = _argmax_random_ties(q_w, row, rng_state, next_uint32)
    else:
        chosen = _first_argmax_row(q_w, row)
    applied = safe_table[state, chosen]  # line 15, at the real time t
    if applied < 0 or applied >= n_actions:
        raise ValueError(_not_an_action(state, chosen, applied))
    return applied, chosen, explored, updates, sweeps, change


@numba.njit(cache=True)
def _decision_kernel(
    values: np.ndarray, successors: np.ndarray, safe_table: np.ndarray, model_next: np.ndarray,
    model_reward: np.ndarray, model_terminal: np.ndarray, state: int, horizon: int, planning_steps: int,
    alpha: float, gamma: float, epsilon: float, converged: bool, tolerance: float, max_sweeps: int,
    rng_state: int, next_uint32: int, next_double: int,
):
    """Lines 7-15 in one compiled call: window, Q_W from ``values``, the planner's backups, ε-greedy, a_safe.

    The same steps, in the same order, with the same draws from the
    generator as the separate calls (window_parts, the learner's rows,
    ``_plan_kernel`` or ``_converged_kernel``, then the shield's
    ε-greedy in Python), so the decisions are bit-identical. Returns
    (applied, chosen, explored, updates, sweeps, change, q_w, parts, sizes):
    ``parts`` holds reach_n1, reach_n, local_states, pair_states and
    pair_actions one after the other, ``sizes`` their lengths.
    """
    reach_n1, reach_n, local, ps, pa, q_w = _window_q(values, successors, safe_table, model_next, state, horizon)
    applied, chosen, explored, updates, sweeps, change = _plan_choose(
        q_w, local, ps, pa, safe_table, model_next, model_reward, model_terminal, state, planning_steps, alpha, gamma,
        epsilon, converged, tolerance, max_sweeps, rng_state, next_uint32, next_double,
    )
    n_pairs = ps.shape[0]
    sizes = np.array([reach_n1.shape[0], reach_n.shape[0], local.shape[0], n_pairs, n_pairs], dtype=np.int64)
    parts = np.concatenate((reach_n1, reach_n, local, ps, pa))
    return applied, chosen, explored, updates, sweeps, change, q_w, parts, sizes


#: What :func:`one_call_kernel` answers first: the proposal passed the N-step check,
#: the shield planned, the workspace is too small for this window (nothing was drawn;
#: grow it and call again), or the inputs are not the fast path's (nothing was drawn;
#: the checked path names what is wrong).
VERIFIED, PLANNED, GROW, NOT_FAST = 0, 1, 2, 3

# The layout of a one-call workspace (OneCallWorkspace.array, int64): the settings' integers,
# then the float settings' bits, then the last planning phase's window and Q_W (float bits).
_N, _HORIZON, _STEPS, _CONVERGED, _MAX_SWEEPS, _RNG_STATE, _NEXT_UINT32, _NEXT_DOUBLE = range(8)
_ALPHA, _GAMMA, _EPSILON, _TOLERANCE = range(8, 12)
_WINDOW_AT = 12


@numba.njit(cache=True)
def one_call_kernel(
    values: np.ndarray, successors: np.ndarray, safe_actions: np.ndarray, layer_of: np.ndarray,
    model_next: np.ndarray, model_reward: np.ndarray, model_terminal: np.ndarray, work: np.ndarray,
    state: int, proposed: int, t: int,
):
    """A whole decision of Algorithm 1 (lines 4-15) in one compiled call, on a learner's Q-table.

    The verified-safe check (:func:`shieldgame.controller.verified_safe_core`
    on the controller's a_safe layers ``safe_actions``, (L, S, A), and
    ``layer_of``) and, when it fails, ``_decision_kernel``'s planning
    with a_safe of time t: the same steps and draws, so the same decisions,
    bit for bit. ``work`` (see :class:`OneCallWorkspace`) holds the packed
    settings and receives the planning phase's window (reach_n1, reach_n,
    local_states, pair_states, pair_actions one after the other) and Q_W's
    rows, so the call takes few arguments and hands Python no new arrays.

    Every shape is checked here, first (an array changed in place since the
    caller checked it is refused, not read out of bounds), then the indices
    read from the arrays as in the separate kernels. Returns (status,
    applied, chosen, explored, updates, sweeps, change, |reach_n1|,
    |reach_n|, |local_states|, |pairs|) with status one of
    :data:`VERIFIED`, :data:`PLANNED`, :data:`GROW` (the sizes say what the
    workspace needs; nothing was drawn) or :data:`NOT_FAST` (nothing was drawn).
    """
    n_states, n_actions = successors.shape[0], successors.shape[1]
    fits = (
        values.shape[0] == n_states and values.shape[1] == n_actions
        and safe_actions.shape[1] == n_states and safe_actions.shape[2] == n_actions and layer_of.shape[0] > 0
        and model_next.shape[0] == n_states and model_next.shape[1] == n_actions
        and model_reward.shape[0] == n_states and model_reward.shape[1] == n_actions
        and model_terminal.shape[0] == n_states and model_terminal.shape[1] == n_actions
        and work.shape[0] >= _WINDOW_AT and n_states * n_actions <= MAX_BOUND
        and 0 <= state < n_states and 0 <= proposed < n_actions and t >= 0
        and 0 <= work[_N] <= MAX_HORIZON and 0 <= work[_HORIZON] <= MAX_HORIZON
        and 0 <= work[_STEPS] <= MAX_COUNT and 1 <= work[_MAX_SWEEPS] <= MAX_COUNT
    )
    if not fits:  # (the controller's own tables, safe_actions and layer_of, are read as its method reads them)
        return NOT_FAST, 0, 0, False, 0, 0, 0.0, 0, 0, 0, 0
    verdict = verified_safe_core(successors, safe_actions, layer_of, t, work[_N], state, proposed, values)
    if verdict == 1:
        return VERIFIED, proposed, proposed, False, 0, 0, 0.0, 0, 0, 0, 0
    if verdict < 0:  # outside dom(C_t): the checked path raises the precondition's error
        return NOT_FAST, 0, 0, False, 0, 0, 0.0, 0, 0, 0, 0
    safe_table = safe_actions[layer_of[min(t, layer_of.shape[0] - 1)]]  # a_safe at the real (and frozen) time t
    reach_n1, reach_n, local, ps, pa, q_w = _window_q(values, successors, safe_table, model_next, state, work[_HORIZON])
    n1, n0, n_local, n_pairs = reach_n1.shape[0], reach_n.shape[0], local.shape[0], ps.shape[0]
    q_at = _WINDOW_AT + n1 + n0 + n_local + 2 * n_pairs
    if work.shape[0] < q_at + n_local * n_actions:
        return GROW, 0, 0, False, 0, 0, 0.0, n1, n0, n_local, n_pairs
    floats = work[_ALPHA:_WINDOW_AT].view(np.float64)
    applied, chosen, explored, updates, sweeps, change = _plan_choose(
        q_w, local, ps, pa, safe_table, model_next, model_reward, model_terminal, state, work[_STEPS],
        floats[0], floats[1], floats[2], work[_CONVERGED] != 0, floats[3], work[_MAX_SWEEPS],
        work[_RNG_STATE], work[_NEXT_UINT32], work[_NEXT_DOUBLE],
    )
    # written only now, after everything that can raise: until then the workspace still holds
    # the previous planning phase, which the shield copies out when asked for
    at = _WINDOW_AT
    for part in (reach_n1, reach_n, local, ps, pa):
        for k in range(part.shape[0]):
            work[at + k] = part[k]
        at += part.shape[0]
    rows = work[q_at:q_at + n_local * n_actions].view(np.float64)
    for r in range(n_local):
        for c in range(n_actions):
            rows[r * n_actions + c] = q_w[r, c]
    return PLANNED, applied, chosen, explored, updates, sweeps, change, n1, n0, n_local, n_pairs


class PlanningSettings(NamedTuple):
    """A shield's planning parameters, as :func:`plan_and_choose` takes them (built once per shield).

    ``horizon`` is the planning window's (N plus any window margin);
    ``planner`` is ``"sampler"`` (K = ``planning_steps`` drawn backups with
    step ``alpha``) or ``"converged"`` (sweeps until a change below
    ``tolerance``, at most ``max_sweeps``); ``epsilon`` the ε-greedy choice's.
    """

    horizon: int
    planner: str
    planning_steps: int
    alpha: float
    gamma: float
    epsilon: float
    tolerance: float
    max_sweeps: int


def plan_and_choose(
    values: np.ndarray, controller: Any, model: Any, state: int, t: int, settings: PlanningSettings,
    rng: np.random.Generator, handle: GeneratorHandle,
) -> PlannedChoice:
    """A planning decision at (s_t, t) on a learner's Q-table, in one compiled call.

    Args:
        values: the learner's float64 (S, A) Q-table, read in place (its rows
            over the window are Q_W's starting values).
        model: the learner's sample model, or its :class:`~shieldgame.kernel_args.ModelArrays`.
        settings: the :class:`PlanningSettings`.
        rng, handle: the shield's generator and its :func:`~shieldgame.bitgen.generator_handle`;
            the draws are exactly those numpy would make, in the same order.

    Every array is checked (shape, dtype, layout) here, after the last call
    into anyone's code and right before the loop; the loop range-checks the
    indices it reads from them. Raises ValueError for arrays or contents the
    loop cannot take, and for worlds with more than 2**32 (state, action)
    pairs (draws of that size are numpy's 64-bit path; plan in separate calls).
    """
    n_states, n_actions = controller.n_states, controller.n_actions
    if n_states * n_actions > MAX_BOUND:
        raise ValueError(f"plan_and_choose draws at most {MAX_BOUND} pairs; this world has {n_states * n_actions}")
    horizon, planner, planning_steps, alpha, gamma, epsilon, tolerance, max_sweeps = settings
    converged = planner == "converged"
    state, t = int(state), int(t)
    safe_table, successors = _controller_tables(controller, t)
    values = kernel_array(values, "the learner's q_table", (n_states, n_actions), np.float64)
    arrays = model_arrays(model, n_states, n_actions)
    with rng.bit_generator.lock:  # numpy's own methods hold it while they draw
        applied, chosen, explored, updates, sweeps, change, q_w, parts, sizes = _decision_kernel(
            values, successors, safe_table, arrays.next_state, arrays.reward, arrays.terminal, state, horizon,
            planning_steps, alpha, gamma, epsilon, converged, tolerance, max_sweeps,
            handle.state, handle.next_uint32, handle.next_double,
        )
    n1, n0, nl, npairs, _ = sizes.tolist()
    a, b, c, d = n1, n1 + n0, n1 + n0 + nl, n1 + n0 + nl + npairs
    win = Window(state, t, horizon, parts[a:b], parts[:a], parts[b:c], parts[c:d], parts[d:])
    convergence = _convergence(sweeps, updates, change, tolerance, gamma) if converged else None
    return PlannedChoice(applied, chosen, explored, PlanResult(win, LocalQ(win, q_w), updates, convergence))


class OneCallWorkspace:
    """The one int64 array a shield's :func:`one_call_kernel` reads its settings from and writes its window into.

    ``array`` holds (N, the planning window's horizon, K, converged,
    max_sweeps, the generator's three entry points), then the bits of
    (alpha, gamma, epsilon, tolerance), then room for a planning phase's
    window and Q_W: one argument across the compiled boundary instead of
    thirteen. :meth:`grow` enlarges it when a window does not fit.
    """

    def __init__(self, settings: PlanningSettings, verify_horizon: int) -> None:
        self.array = np.zeros(1024, dtype=np.int64)
        self.array[:_RNG_STATE] = (int(verify_horizon), settings.horizon, settings.planning_steps,
                                   settings.planner == "converged", settings.max_sweeps)
        self.array[_ALPHA:_WINDOW_AT].view(np.float64)[:] = (settings.alpha, settings.gamma, settings.epsilon,
                                                              settings.tolerance)
        self.generator: np.random.Generator | None = None  # whose entry points the array holds (kept alive here)
        self.lock: Any = None

    def __getstate__(self) -> dict[str, Any]:
        # A copy (deepcopy, pickle) must not draw through the original generator's
        # addresses, and a lock does not pickle: the copy takes its generator anew.
        state = dict(self.__dict__)
        state["generator"] = state["lock"] = None
        return state

    def use(self, rng: Any) -> bool:
        """Draw from ``rng`` from now on; False if it is not a numpy Generator (the caller decides step by step)."""
        handle = generator_handle(rng)
        if handle is None:
            return False
        self.array[_RNG_STATE:_ALPHA] = handle
        self.generator, self.lock = rng, rng.bit_generator.lock  # numpy's own methods hold the lock while they draw
        return True

    def grow(self, n1: int, n0: int, n_local: int, n_pairs: int, n_actions: int) -> None:
        """Room for a window of these sizes (at least doubling: a growing window costs few reallocations)."""
        need = _WINDOW_AT + n1 + n0 + n_local * (1 + n_actions) + 2 * n_pairs
        if need > len(self.array):
            grown = np.zeros(max(need, 2 * len(self.array)), dtype=np.int64)
            grown[:_WINDOW_AT] = self.array[:_WINDOW_AT]
            self.array = grown


def one_call_decision(
    values: np.ndarray, successors: np.ndarray, safe_actions: np.ndarray, layer_of: np.ndarray,
    arrays: tuple[np.ndarray, np.ndarray, np.ndarray], workspace: OneCallWorkspace, state: int, proposed: int, t: int,
) -> tuple:
    """:func:`one_call_kernel` with ``workspace``, holding its generator's lock, growing it when a window needs more.

    The caller has checked every array (shape, dtype, layout; the kernel
    checks the shapes again) and hands exactly those objects. Returns the
    kernel's tuple; on :data:`PLANNED` the window and Q_W are in
    ``workspace.array`` until its next planning call (:func:`planned_result`
    copies them out).
    """
    nxt, reward, terminal = arrays
    with workspace.lock:
        out = one_call_kernel(values, successors, safe_actions, layer_of, nxt, reward, terminal, workspace.array,
                              state, proposed, t)
        if out[0] == GROW:  # nothing was drawn: the same call again, with room for the window
            workspace.grow(*out[7:], successors.shape[1])
            out = one_call_kernel(values, successors, safe_actions, layer_of, nxt, reward, terminal, workspace.array,
                                  state, proposed, t)
    return out


def planned_result(
    work: np.ndarray, n_actions: int, state: int, t: int, horizon: int, sizes: tuple[int, int, int, int],
    updates: int, convergence: Convergence | None,
) -> PlanResult:
    """The :class:`PlanResult` of a one-call planning phase, copied out of its workspace array."""
    n1, n0, n_local, n_pairs = sizes
    a, b, c, d = n1, n1 + n0, n1 + n0 + n_local, n1 + n0 + n_local + n_pairs
    parts = work[_WINDOW_AT:_WINDOW_AT + d + n_pairs].copy()
    q_at = _WINDOW_AT + d + n_pairs
    q_w = work[q_at:q_at + n_local * n_actions].view(np.float64).reshape(n_local, n_actions).copy()
    win = Window(state, t, horizon, parts[a:b], parts[:a], parts[b:c], parts[c:d], parts[d:])
    return PlanResult(win, LocalQ(win, q_w), updates, convergence)


def convergence_of(sweeps: int, backups: int, change: float, tolerance: float, gamma: float) -> Convergence:
    """The :class:`Convergence` record of a converged planning phase's counts."""
    return _convergence(sweeps, backups, change, tolerance, gamma)


def warm_up(controller: Any, model: Any, horizon: int, planner: str = "sampler", two_calls: bool = True) -> None:
    """Compile the loops a planning decision runs, for these arrays' types, on scratch data.

    numba compiles a loop at its first call (about 15 s for all of them on a
    fresh install, a fraction of a second when its on-disk cache is warm); a
    shield calls this when it is built, so no decision it times pays for
    compilation. ``planner`` is the shield's (``"sampler"``: :func:`plan_compiled`,
    ``"converged"``: :func:`plan_converged`); ``two_calls`` compiles the
    verified-safe check followed by :func:`plan_and_choose` too (a shield
    that decides in :func:`one_call_kernel` compiles that itself). Nothing of
    ``controller`` or ``model`` is changed.
    """
    domain = np.flatnonzero(controller.allowed_table(0).any(axis=1))
    if len(domain) == 0:  # nothing is safe: the shield will refuse every start, and never plan
        return
    state = int(domain[0])
    values = np.zeros((controller.n_states, controller.n_actions), dtype=np.float64)
    controller.is_verified_safe_greedy(values, state, 0, 0, int(horizon))
    win = window(controller, model, state, 0, int(horizon))
    # One pair, one draw: enough for the kernel to be compiled (an unobserved pair is skipped).
    scratch = Window(state, 0, int(horizon), win.reach_n, win.reach_n1, win.local_states,
                     win.local_states[:1].copy(), np.zeros(1, dtype=np.int64))
    q_w = np.zeros((len(win.local_states), controller.n_actions), dtype=np.float64)
    if planner == "converged":
        plan_converged(q_w, scratch, controller, model, 0.99, 1.0, 1)
    else:
        plan_compiled(q_w, scratch, np.zeros(1, dtype=np.int64), controller, model, 0.1, 0.99)
    if two_calls and controller.n_states * controller.n_actions <= MAX_BOUND:  # check, then plan_and_choose
        scratch_rng = np.random.default_rng(0)  # its own generator: the shield's draws are not touched
        settings = PlanningSettings(int(horizon), planner, 1, 0.1, 0.99, 0.0, 1.0, 1)
        plan_and_choose(values, controller, model, state, 0, settings, scratch_rng, generator_handle(scratch_rng))


# ---------------------------------------------------------------------------
# the reference: the planning phase as the game over the model
# ---------------------------------------------------------------------------
def plan_by_game(
    game: Any, opponent: Agent, q_w: dict[int, np.ndarray], pair_states: np.ndarray, pair_actions: np.ndarray,
    draws: np.ndarray, alpha: float | None, gamma: float,
) -> int:
    """The K backups, each one cycle of the shield game over the model arena.

    Args:
        game: a :class:`shieldgame.game.raw_env` over a ModelArena whose frozen
            time is the decision's t, with the shield's controller.
        opponent: the tabular shield player (a_safe); it answers the proposal.
        q_w: Q_W as {state: row}; it must hold every model next-state reached.
        pair_states, pair_actions, draws: the sampled pairs, as in :func:`plan_compiled`.
        alpha: the step size; ``None`` is the full step Q_W(s', a') <- target
            (the converged planner's backup).

    Returns the number of backups made (samples outside dom(C_t) and those
    whose corrected pair M does not know are skipped, as in the compiled loop).
    """
    controller = game.controller
    t = game.arena.t
    updates = 0
    for p in draws:
        s, a = int(pair_states[p]), int(pair_actions[p])
        if not controller.in_domain(s, t):
            continue  # a_safe is undefined outside dom(C_t); the game would refuse this start
        game.reset(options={"start": s})
        game.step(a)  # the learner's move: the sampled proposal a'
        applied = opponent.act(game.observe(SHIELD))  # a_safe(s', a')
        game.step(applied)
        step = game.last_step
        if not step["modelled"]:
            continue  # M(s', a_safe(s', a')) is empty
        reward = game.rewards[LEARNER]
        s2 = step["next_state"]
        target = reward
        if not game.terminations[LEARNER]:
            row = q_w[s2]
            best = row[0]
            for c in range(1, len(row)):
                if row[c] > best:
                    best = row[c]
            target += gamma * best
        row = q_w[s]
        if alpha is None:
            row[a] = target
        else:
            row[a] += alpha * (target - row[a])
        updates += 1
    return updates
