"""The planners of Algorithm 1 (lines 9-13) and what one planning phase produced.

Each sampled window pair (s', a') is corrected by the tabular shield,
a_safe(s', a'), at the frozen current time t (the paper's "static"
assumption: planning does not know future changes); if
M(s', a_safe(s', a')) = (r, s'') is known the backup updates the *proposed* pair:

    Q_W(s', a') += alpha * (r + gamma * (1 - terminal) * max_b Q_W(s'', b) - Q_W(s', a'))

That is how the shield's correction enters the values: a proposal the shield
would replace is worth what its replacement earns.

* :func:`plan_compiled`: the paper's K backups on pairs drawn uniformly from
  the window's (the sampler);
* :func:`plan_converged`: the same backups swept over every window pair,
  full steps, until the largest change is below a tolerance.

Both are numba loops over the window's Q_W rows only, reading the
controller's ``safe_action_table(t)`` and the model's arrays in place; their
cost scales with |Reach-bar(s_t, N+1)| and K, never with the size of the
world. A planning phase's outcome is a :class:`PlanResult` (its Q_W a
:class:`LocalQ` here, a dict in the reference). Q_W rows of model
next-states outside Reach-bar(s_t, N+1) are never updated (only states in
Reach-bar(s_t, N) are), so they are the learner's own values.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping, NamedTuple

import numba
import numpy as np

from shieldgame.arenas.base import MAX_COUNT, integer
from shieldgame.kernel_args import ModelArrays, kernel_array, model_arrays
from shieldgame.window import Window, _claims, _controller_tables, _not_an_action

__all__ = ["plan_compiled", "plan_converged", "Convergence", "PlanResult", "LocalQ", "convergence_of"]


@numba.njit(cache=True, inline="always")
def _row_of(local_states: np.ndarray, s: int, last: int) -> int:
    """The Q_W row of state ``s``: ``last`` (the previous pair's row) when it is s's, else found by search.

    A window's pairs come state by state, so it is the last row, mostly.
    """
    n_local = local_states.shape[0]
    if last < n_local and local_states[last] == s:
        return last
    i = np.searchsorted(local_states, s)
    if i == n_local or local_states[i] != s:
        raise ValueError("window pair state " + str(s) + " has no Q_W row")
    return i


@numba.njit(cache=True)
def _model_changed(s: int, b: int, s2: int) -> str:
    return (
        "the learner's sample model changed during the planning phase: successor "
        + str(s2)
        + " of ("
        + str(s)
        + ", "
        + str(b)
        + ") has no Q_W row"
    )


@numba.njit(cache=True)
def _pair_outcomes(
    local_states: np.ndarray,
    pair_states: np.ndarray,
    pair_actions: np.ndarray,
    safe_table: np.ndarray,
    model_next: np.ndarray,
    model_reward: np.ndarray,
    model_terminal: np.ndarray,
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
        i = _row_of(local_states, s, i)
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
            raise ValueError(_model_changed(s, b, s2))
        next_row[p] = j
        reward[p] = model_reward[s, b]
        bootstrap[p] = not model_terminal[s, b]
    return row, next_row, reward, bootstrap


@numba.njit(cache=True)
def _plan_kernel(
    q_w: np.ndarray,
    local_states: np.ndarray,
    pair_states: np.ndarray,
    pair_actions: np.ndarray,
    draws: np.ndarray,
    safe_table: np.ndarray,
    model_next: np.ndarray,
    model_reward: np.ndarray,
    model_terminal: np.ndarray,
    alpha: float,
    gamma: float,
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
    q_w: np.ndarray,
    local_states: np.ndarray,
    pair_states: np.ndarray,
    pair_actions: np.ndarray,
    safe_table: np.ndarray,
    model_next: np.ndarray,
    model_reward: np.ndarray,
    model_terminal: np.ndarray,
    gamma: float,
    tolerance: float,
    max_sweeps: int,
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
    return int(
        _plan_kernel(
            q_w,
            local_states,
            pair_states,
            pair_actions,
            draws,
            safe_table,
            arrays.next_state,
            arrays.reward,
            arrays.terminal,
            alpha,
            gamma,
        )
    )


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
        q_w,
        local_states,
        pair_states,
        pair_actions,
        safe_table,
        arrays.next_state,
        arrays.reward,
        arrays.terminal,
        gamma,
        tolerance,
        max_sweeps,
    )
    return _convergence(sweeps, backups, change, tolerance, gamma)


def _convergence(sweeps: int, backups: int, change: float, tolerance: float, gamma: float) -> Convergence:
    change = float(change)
    converged = change < tolerance
    bound = gamma * change / (1.0 - gamma) if converged or np.isfinite(change) else float("inf")
    return Convergence(int(sweeps), int(backups), change, bool(converged), float(bound))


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
        window: the :class:`~shieldgame.window.Window` planned on (the compiled and the reference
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


def convergence_of(sweeps: int, backups: int, change: float, tolerance: float, gamma: float) -> Convergence:
    """The :class:`Convergence` record of a converged planning phase's counts."""
    return _convergence(sweeps, backups, change, tolerance, gamma)
