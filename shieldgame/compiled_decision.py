"""The compiled decision: Algorithm 1's lines 4-15 on a learner's Q-table in one compiled call.

* :func:`one_call_decision`: the verified-safe check and, when it fails, the
  whole planning phase (window, Q_W copied from the Q-table, the planner's
  backups, ε-greedy, a_safe) in one numba call, drawing from the shield's
  generator inside it (:mod:`shieldgame.bitgen`); its settings and the last
  window live in a :class:`OneCallWorkspace`, its answer is a
  :class:`DecisionOutcome`. It takes the exact controller's a_safe layers.
* :func:`plan_and_choose`: the planning decision alone (lines 7-15) in one
  call, after a controller's own verified-safe check: for controllers whose
  a_safe is not a fixed table per layer.

Both make the steps of the separate calls (:func:`shieldgame.window.window_parts`,
:func:`shieldgame.planners.plan_compiled` or
:func:`~shieldgame.planners.plan_converged`, then ε-greedy) in the same
order with the same draws, so their decisions are bit-identical to those of
the step-by-step path and of the reference (:mod:`shieldgame.reference_planning`).
:mod:`shieldgame.warm_up` compiles them when a shield is built.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numba
import numpy as np

from shieldgame.arenas.base import MAX_COUNT, MAX_HORIZON
from shieldgame.bitgen import MAX_BOUND, GeneratorHandle, bounded, generator_handle, uniform
from shieldgame.kernel_args import kernel_array, model_arrays
from shieldgame.kernels import first_argmax
from shieldgame.planners import Convergence, LocalQ, PlanResult, _converged_kernel, _convergence, _plan_kernel
from shieldgame.verified_safe import verified_safe_core
from shieldgame.window import Window, _controller_tables, _not_an_action, _window_core

__all__ = [
    "PlanningSettings",
    "PlannedChoice",
    "plan_and_choose",
    "OneCallWorkspace",
    "DecisionOutcome",
    "one_call_decision",
    "planned_result",
]

_outcome = tuple.__new__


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
    values: np.ndarray, successors: np.ndarray, safe_table: np.ndarray, model_next: np.ndarray, state: int, horizon: int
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
    q_w: np.ndarray,
    local: np.ndarray,
    ps: np.ndarray,
    pa: np.ndarray,
    safe_table: np.ndarray,
    model_next: np.ndarray,
    model_reward: np.ndarray,
    model_terminal: np.ndarray,
    state: int,
    planning_steps: int,
    alpha: float,
    gamma: float,
    epsilon: float,
    converged: bool,
    tolerance: float,
    max_sweeps: int,
    rng_state: int,
    next_uint32: int,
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
        chosen = first_argmax(q_w, row)
    applied = safe_table[state, chosen]  # line 15, at the real time t
    if applied < 0 or applied >= n_actions:
        raise ValueError(_not_an_action(state, chosen, applied))
    return applied, chosen, explored, updates, sweeps, change


@numba.njit(cache=True)
def _decision_kernel(
    values: np.ndarray,
    successors: np.ndarray,
    safe_table: np.ndarray,
    model_next: np.ndarray,
    model_reward: np.ndarray,
    model_terminal: np.ndarray,
    state: int,
    horizon: int,
    planning_steps: int,
    alpha: float,
    gamma: float,
    epsilon: float,
    converged: bool,
    tolerance: float,
    max_sweeps: int,
    rng_state: int,
    next_uint32: int,
    next_double: int,
):
    """Lines 7-15 in one compiled call: window, Q_W from ``values``, the planner's backups, ε-greedy, a_safe.

    The same steps, in the same order, with the same draws from the
    generator as the separate calls (window_parts, the learner's rows,
    :func:`_plan_kernel` or :func:`_converged_kernel`, then the shield's
    ε-greedy in Python), so the decisions are bit-identical. Returns
    (applied, chosen, explored, updates, sweeps, change, q_w, parts, sizes):
    ``parts`` holds reach_n1, reach_n, local_states, pair_states and
    pair_actions one after the other, ``sizes`` their lengths.
    """
    reach_n1, reach_n, local, ps, pa, q_w = _window_q(values, successors, safe_table, model_next, state, horizon)
    applied, chosen, explored, updates, sweeps, change = _plan_choose(
        q_w,
        local,
        ps,
        pa,
        safe_table,
        model_next,
        model_reward,
        model_terminal,
        state,
        planning_steps,
        alpha,
        gamma,
        epsilon,
        converged,
        tolerance,
        max_sweeps,
        rng_state,
        next_uint32,
        next_double,
    )
    n_pairs = ps.shape[0]
    sizes = np.array([reach_n1.shape[0], reach_n.shape[0], local.shape[0], n_pairs, n_pairs], dtype=np.int64)
    parts = np.concatenate((reach_n1, reach_n, local, ps, pa))
    return applied, chosen, explored, updates, sweeps, change, q_w, parts, sizes


#: What ``_one_call_kernel`` answers first: the proposal passed the N-step check,
#: the shield planned, the workspace is too small for this window (nothing was drawn;
#: grow it and call again), or the inputs are not the fast path's (nothing was drawn;
#: the checked path names what is wrong).
VERIFIED, PLANNED, GROW, NOT_FAST = 0, 1, 2, 3

# The layout of a one-call workspace (OneCallWorkspace.array, int64): the settings' integers,
# then the float settings' bits, then the last planning phase's window and Q_W (float bits).
_N, _HORIZON, _STEPS, _CONVERGED, _MAX_SWEEPS, _RNG_STATE, _NEXT_UINT32, _NEXT_DOUBLE = range(8)
_ALPHA, _GAMMA, _EPSILON, _TOLERANCE = range(8, 12)
_STATE, _TIME = 12, 13  # where the last planning phase was: s_t and t
_WINDOW_AT = 14


@numba.njit(cache=True)
def _store_window(
    work: np.ndarray,
    reach_n1: np.ndarray,
    reach_n: np.ndarray,
    local: np.ndarray,
    ps: np.ndarray,
    pa: np.ndarray,
    q_w: np.ndarray,
) -> None:
    """The planning phase's window (its five arrays one after the other) and Q_W's rows (float bits) into ``work``."""
    at = _WINDOW_AT
    for part in (reach_n1, reach_n, local, ps, pa):
        for k in range(part.shape[0]):
            work[at + k] = part[k]
        at += part.shape[0]
    n_local, n_actions = q_w.shape
    rows = work[at : at + n_local * n_actions].view(np.float64)
    for r in range(n_local):
        for c in range(n_actions):
            rows[r * n_actions + c] = q_w[r, c]


@numba.njit(cache=True, inline="always")
def _arrays_fit(
    values: np.ndarray,
    successors: np.ndarray,
    safe_actions: np.ndarray,
    layer_of: np.ndarray,
    model_next: np.ndarray,
    model_reward: np.ndarray,
    model_terminal: np.ndarray,
    work: np.ndarray,
) -> bool:
    """Whether the one call's arrays have the controller's (states, actions) and the workspace its settings."""
    n_states, n_actions = successors.shape[0], successors.shape[1]
    return (
        values.shape[0] == n_states
        and values.shape[1] == n_actions
        and safe_actions.shape[1] == n_states
        and safe_actions.shape[2] == n_actions
        and layer_of.shape[0] > 0
        and model_next.shape[0] == n_states
        and model_next.shape[1] == n_actions
        and model_reward.shape[0] == n_states
        and model_reward.shape[1] == n_actions
        and model_terminal.shape[0] == n_states
        and model_terminal.shape[1] == n_actions
        and work.shape[0] >= _WINDOW_AT
    )


@numba.njit(cache=True)
def _one_call_kernel(
    values: np.ndarray,
    successors: np.ndarray,
    safe_actions: np.ndarray,
    layer_of: np.ndarray,
    model_next: np.ndarray,
    model_reward: np.ndarray,
    model_terminal: np.ndarray,
    work: np.ndarray,
    state: int,
    proposed: int,
    t: int,
):
    """A whole decision of Algorithm 1 (lines 4-15) in one compiled call, on a learner's Q-table.

    The verified-safe check (:func:`shieldgame.verified_safe.verified_safe_core`
    on the controller's a_safe layers ``safe_actions``, (L, S, A), and
    ``layer_of``) and, when it fails, :func:`_plan_into`'s planning with
    a_safe of time t. ``work`` (see :class:`OneCallWorkspace`) holds the packed
    settings and receives the planning phase's window and Q_W's rows, so the
    call takes few arguments and hands Python no new arrays.

    Every shape is checked here, first (an array changed in place since
    the caller checked it is refused, not read out of bounds),
    then the indices read from the arrays as in the separate kernels.
    Returns the fields of :class:`DecisionOutcome`, in its order.
    """
    # Every shape, the workspace's settings, the ranges (the controller's own tables, safe_actions and
    # layer_of, are read as its method reads them), in one expression: the shapes' check is inlined
    # (inline="always"), as a call into a separate compiled check costs the verified-safe decision a
    # measurable 5 % (docs/performance.md).
    fits = (
        _arrays_fit(values, successors, safe_actions, layer_of, model_next, model_reward, model_terminal, work)
        and successors.shape[0] * successors.shape[1] <= MAX_BOUND
        and 0 <= state < successors.shape[0]
        and 0 <= proposed < successors.shape[1]
        and t >= 0
        and 0 <= work[_N] <= MAX_HORIZON
        and 0 <= work[_HORIZON] <= MAX_HORIZON
        and 0 <= work[_STEPS] <= MAX_COUNT
        and 1 <= work[_MAX_SWEEPS] <= MAX_COUNT
    )
    if not fits:
        return NOT_FAST, 0, 0, False, 0, 0, 0.0, 0, 0, 0, 0
    verdict = verified_safe_core(successors, safe_actions, layer_of, t, work[_N], state, proposed, values)
    if verdict == 1:
        return VERIFIED, proposed, proposed, False, 0, 0, 0.0, 0, 0, 0, 0
    if verdict < 0:  # outside dom(C_t): the checked path raises the precondition's error
        return NOT_FAST, 0, 0, False, 0, 0, 0.0, 0, 0, 0, 0
    return _plan_into(
        values, successors, safe_actions, layer_of, model_next, model_reward, model_terminal, work, state, t
    )


@numba.njit(cache=True)
def _plan_into(
    values: np.ndarray,
    successors: np.ndarray,
    safe_actions: np.ndarray,
    layer_of: np.ndarray,
    model_next: np.ndarray,
    model_reward: np.ndarray,
    model_terminal: np.ndarray,
    work: np.ndarray,
    state: int,
    t: int,
):
    """Lines 7-15 of :func:`_one_call_kernel` (the proposal failed the check), with ``work``'s settings.

    the same planning as :func:`_decision_kernel` with a_safe of time t: the same steps
    and draws, so the same decisions, bit for bit. The window and Q_W's rows
    go into ``work`` (:func:`_store_window`). Returns the fields of
    :class:`DecisionOutcome`: :data:`PLANNED`, or :data:`GROW` with the
    window's sizes when ``work`` has no room for it (nothing was drawn).
    """
    safe_table = safe_actions[layer_of[min(t, layer_of.shape[0] - 1)]]  # a_safe at the real (and frozen) time t
    reach_n1, reach_n, local, ps, pa, q_w = _window_q(values, successors, safe_table, model_next, state, work[_HORIZON])
    n1, n0, n_local, n_pairs = reach_n1.shape[0], reach_n.shape[0], local.shape[0], ps.shape[0]
    if work.shape[0] < _WINDOW_AT + n1 + n0 + n_local * (1 + q_w.shape[1]) + 2 * n_pairs:
        return GROW, 0, 0, False, 0, 0, 0.0, n1, n0, n_local, n_pairs
    floats = work[_ALPHA:_STATE].view(np.float64)
    applied, chosen, explored, updates, sweeps, change = _plan_choose(
        q_w,
        local,
        ps,
        pa,
        safe_table,
        model_next,
        model_reward,
        model_terminal,
        state,
        work[_STEPS],
        floats[0],
        floats[1],
        floats[2],
        work[_CONVERGED] != 0,
        floats[3],
        work[_MAX_SWEEPS],
        work[_RNG_STATE],
        work[_NEXT_UINT32],
        work[_NEXT_DOUBLE],
    )
    # written only now, after everything that can raise: until then the workspace still holds
    # the previous planning phase, which the shield copies out when asked for
    _store_window(work, reach_n1, reach_n, local, ps, pa, q_w)
    work[_STATE], work[_TIME] = state, t
    return PLANNED, applied, chosen, explored, updates, sweeps, change, n1, n0, n_local, n_pairs


class DecisionOutcome(NamedTuple):
    """What one decision in :func:`one_call_decision` answered.

    Attributes:
        status: :data:`VERIFIED` (the proposal passed the N-step check),
            :data:`PLANNED` (the shield planned; the window and Q_W are in the
            workspace) or :data:`NOT_FAST` (nothing was drawn: the inputs are
            not the one call's, and the checked path decides or names what
            is wrong).
        applied: the action to apply (the proposal when verified safe, else
            a_safe(s_t, chosen) at the real time t).
        chosen: the ε-greedy action on Q_W(s_t, .) (the proposal when verified safe).
        explored: whether the ε branch was taken.
        updates, sweeps, change: the backups made; the converged planner's
            sweeps and largest change of its last sweep (0 for the sampler).
        reach_n1, reach_n, q_w_states, pairs: the window's sizes
            (|Reach-bar(s_t, N+1)|, |Reach-bar(s_t, N)|, Q_W's rows, observed
            pairs); 0 when nothing was planned.
    """

    status: int
    applied: int
    chosen: int
    explored: bool
    updates: int
    sweeps: int
    change: float
    reach_n1: int
    reach_n: int
    q_w_states: int
    pairs: int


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
    values: np.ndarray,
    controller: Any,
    model: Any,
    state: int,
    t: int,
    settings: PlanningSettings,
    rng: np.random.Generator,
    handle: GeneratorHandle,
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
            values,
            successors,
            safe_table,
            arrays.next_state,
            arrays.reward,
            arrays.terminal,
            state,
            horizon,
            planning_steps,
            alpha,
            gamma,
            epsilon,
            converged,
            tolerance,
            max_sweeps,
            handle.state,
            handle.next_uint32,
            handle.next_double,
        )
    n1, n0, nl, npairs, _ = sizes.tolist()
    a, b, c, d = n1, n1 + n0, n1 + n0 + nl, n1 + n0 + nl + npairs
    win = Window(state, t, horizon, parts[a:b], parts[:a], parts[b:c], parts[c:d], parts[d:])
    convergence = _convergence(sweeps, updates, change, tolerance, gamma) if converged else None
    return PlannedChoice(applied, chosen, explored, PlanResult(win, LocalQ(win, q_w), updates, convergence))


class OneCallWorkspace:
    """The one int64 array a shield's :func:`one_call_decision` reads its settings from and writes its window into.

    ``array`` holds (N, the planning window's horizon, K, converged,
    max_sweeps, the generator's three entry points), then the bits of
    (alpha, gamma, epsilon, tolerance), then the last planning phase's
    state and time, and room for its window and Q_W: one argument across the
    compiled boundary instead of thirteen. :meth:`grow` enlarges it when a window does not fit.
    """

    def __init__(self, settings: PlanningSettings, verify_horizon: int) -> None:
        self.array = np.zeros(1024, dtype=np.int64)
        self.array[:_RNG_STATE] = (
            int(verify_horizon),
            settings.horizon,
            settings.planning_steps,
            settings.planner == "converged",
            settings.max_sweeps,
        )
        self.array[_ALPHA:_STATE].view(np.float64)[:] = (
            settings.alpha,
            settings.gamma,
            settings.epsilon,
            settings.tolerance,
        )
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
    values: np.ndarray,
    successors: np.ndarray,
    safe_actions: np.ndarray,
    layer_of: np.ndarray,
    arrays: tuple[np.ndarray, np.ndarray, np.ndarray],
    workspace: OneCallWorkspace,
    state: int,
    proposed: int,
    t: int,
) -> DecisionOutcome:
    """One decision of Algorithm 1 (lines 4-15) in one compiled call, with ``workspace``'s settings and generator.

    ``arrays`` are the learner's model arrays (next_state, reward, terminal).
    Holds the generator's lock while the loop draws, and grows the workspace
    when a window needs more room (nothing was drawn: the same call again).
    The caller has checked every array (shape, dtype, layout; the loop
    checks the shapes again) and hands exactly those objects. On
    :data:`PLANNED` the window and Q_W are in ``workspace.array`` until its
    next planning call (:func:`planned_result` copies them out).
    """
    nxt, reward, terminal = arrays
    with workspace.lock:
        out = _one_call_kernel(
            values, successors, safe_actions, layer_of, nxt, reward, terminal, workspace.array, state, proposed, t
        )  # DecisionOutcome's fields, in order
        status = out[0]
        if status == GROW:  # nothing was drawn: the same call again, with room for the window
            sizes = _outcome(DecisionOutcome, out)
            workspace.grow(sizes.reach_n1, sizes.reach_n, sizes.q_w_states, sizes.pairs, successors.shape[1])
            out = _one_call_kernel(
                values, successors, safe_actions, layer_of, nxt, reward, terminal, workspace.array, state, proposed, t
            )
            status = out[0]
    if status == VERIFIED:  # the common case: one record per proposal, built once
        return _VERIFIED_OUTCOMES.get(proposed) or _verified_outcome(proposed)
    return _outcome(DecisionOutcome, out)  # tuple.__new__: the record without the field-by-field constructor's cost


#: the outcome of a verified-safe proposal (immutable), by proposal
_VERIFIED_OUTCOMES: dict[int, DecisionOutcome] = {}


def _verified_outcome(proposed: int) -> DecisionOutcome:
    """The record of a verified-safe ``proposed``, kept for the next time for the first 256 actions."""
    outcome = DecisionOutcome(VERIFIED, proposed, proposed, False, 0, 0, 0.0, 0, 0, 0, 0)
    if proposed < 256:
        _VERIFIED_OUTCOMES[proposed] = outcome
    return outcome


def planned_result(
    work: np.ndarray, n_actions: int, horizon: int, outcome: DecisionOutcome, convergence: Convergence | None
) -> PlanResult:
    """The :class:`~shieldgame.planners.PlanResult` of a :data:`PLANNED` one-call decision, read from ``work``."""
    n1, n0, n_local, n_pairs = outcome.reach_n1, outcome.reach_n, outcome.q_w_states, outcome.pairs
    a, b, c, d = n1, n1 + n0, n1 + n0 + n_local, n1 + n0 + n_local + n_pairs
    parts = work[_WINDOW_AT : _WINDOW_AT + d + n_pairs].copy()
    q_at = _WINDOW_AT + d + n_pairs
    q_w = work[q_at : q_at + n_local * n_actions].view(np.float64).reshape(n_local, n_actions).copy()
    win = Window(int(work[_STATE]), int(work[_TIME]), horizon, parts[a:b], parts[:a], parts[b:c], parts[c:d], parts[d:])
    return PlanResult(win, LocalQ(win, q_w), outcome.updates, convergence)
