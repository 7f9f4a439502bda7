"""The compiled decision: Algorithm 1's lines 4-15 on a learner's Q-table in one compiled call.

:func:`one_call_decision`: the verified-safe check and, when it fails, the
whole planning phase (window, Q_W copied from the Q-table, the planner's
backups, ε-greedy, a_safe) in one numba call, drawing from the shield's
generator inside it (:mod:`shieldgame.bitgen`); its settings and the last
window live in a :class:`OneCallWorkspace`, its answer is a
:class:`DecisionOutcome`. It takes the exact controller's a_safe layers.
The planning decision alone, after a controller's own check, is
:func:`shieldgame.compiled_planning.plan_and_choose`, whose compiled steps
the one call shares.

It makes the steps of the separate calls (:func:`shieldgame.window.window_parts`,
:func:`shieldgame.planners.plan_compiled` or
:func:`~shieldgame.planners.plan_converged`, then ε-greedy) in the same
order with the same draws, so its decisions are bit-identical to those of
the step-by-step path and of the reference (:mod:`shieldgame.reference_planning`).
:mod:`shieldgame.warm_up` compiles it when a shield is built.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numba
import numpy as np

from shieldgame.arenas.base import MAX_COUNT, MAX_HORIZON
from shieldgame.bitgen import MAX_BOUND, generator_handle
from shieldgame.compiled_planning import PlanningSettings, _plan_choose, _window_q
from shieldgame.planners import Convergence, LocalQ, PlanResult
from shieldgame.verified_safe import verified_safe_core
from shieldgame.window import Window

__all__ = ["OneCallWorkspace", "DecisionOutcome", "one_call_decision", "planned_result"]

_outcome = tuple.__new__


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
    ``layer_of``) and, when it fails, :func:`_plan_into`'s planning with a_safe
    of time t. ``work`` (see :class:`OneCallWorkspace`) holds the packed settings
    and receives the planning phase's window and Q_W's rows, so the call takes
    few arguments and hands Python no new arrays. Every shape is checked here,
    first (an array changed in place since the caller checked it is refused,
    not read out of bounds). Returns the fields of :class:`DecisionOutcome`, in its order.
    """
    # Every shape, the workspace's settings, the ranges (the controller's own tables, safe_actions and
    # layer_of, are read as its method reads them). One expression in the kernel: the same checks in
    # a helper function, even inlined, cost the verified-safe decision a measurable 5 % (docs/performance.md).
    n_states, n_actions = successors.shape[0], successors.shape[1]
    fits = (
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
        and n_states * n_actions <= MAX_BOUND
        and 0 <= state < n_states
        and 0 <= proposed < n_actions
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

    ``compiled_planning._decision_kernel``'s planning with a_safe of time t: the same steps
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
