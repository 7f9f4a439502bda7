"""Algorithm 1's lines 7-15 in one compiled call, after a controller's own verified-safe check.

* :func:`plan_and_choose`: the planning decision (the window and Q_W copied
  from a learner's Q-table, the planner's backups, ε-greedy, a_safe) for
  controllers whose a_safe is not a fixed table per layer; its settings are a
  :class:`PlanningSettings`, its answer a :class:`PlannedChoice`.
* The compiled steps it shares with the one-call decision
  (:mod:`shieldgame.compiled_decision`): ``_window_q`` (lines 7-8) and
  ``_plan_choose`` (lines 9-15).

They make the steps of the separate calls (:func:`shieldgame.window.window_parts`,
:func:`shieldgame.planners.plan_compiled` or
:func:`~shieldgame.planners.plan_converged`, then ε-greedy) in the same
order with the same draws, so their decisions are bit-identical to those of
the step-by-step path and of the reference (:mod:`shieldgame.reference_planning`).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numba
import numpy as np

from shieldgame.arenas.base import MAX_COUNT
from shieldgame.bitgen import MAX_BOUND, GeneratorHandle, bounded, uniform
from shieldgame.kernel_args import kernel_array, model_arrays
from shieldgame.kernels import first_argmax
from shieldgame.planners import LocalQ, PlanResult, _converged_kernel, _convergence, _plan_kernel
from shieldgame.window import Window, _controller_tables, _not_an_action, _window_core

__all__ = ["PlanningSettings", "PlannedChoice", "plan_and_choose"]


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
            *arrays,  # next_state, reward, terminal
            state,
            horizon,
            planning_steps,
            alpha,
            gamma,
            epsilon,
            converged,
            tolerance,
            max_sweeps,
            *handle,  # the generator's state, next_uint32, next_double
        )
    n1, n0, nl, npairs, _ = sizes.tolist()
    a, b, c, d = n1, n1 + n0, n1 + n0 + nl, n1 + n0 + nl + npairs
    win = Window(state, t, horizon, parts[a:b], parts[:a], parts[b:c], parts[c:d], parts[d:])
    convergence = _convergence(sweeps, updates, change, tolerance, gamma) if converged else None
    return PlannedChoice(applied, chosen, explored, PlanResult(win, LocalQ(win, q_w), updates, convergence))
