"""Safety values of a probabilistic (or interval) MDP: the most probable way to stay out of hazards.

value_H(t, s, a) is the largest probability, over strategies, that none of
the next H transitions is a hazard, the first one being action ``a`` from
state ``s`` at time ``t``. A transition is a hazard when its action is a
hazard transition or it enters a state that is a hazard at the arrival time.
States in ``goal`` end the episode: reaching one counts as safe forever.
H = ∞ is the limit, the maximal probability of never meeting a hazard.

Dynamics are given as an *interval* MDP over the successor table of F: the
probability of the k-th successor of (s, a) lies in ``[lower, upper]``, and
the value is the worst case over every distribution inside the intervals
(nature minimises, the controller maximises). A known P is the interval
``lower = upper = P``; an empty sample (``lower = 0``, ``upper = 1``) is the
adversarial reading of F, where only a surely safe action has value 1.

Exactness at 1: a value is exactly 1.0 if and only if every successor is
surely safe (value 1.0 itself, not a hazard), and otherwise at most the
largest float below 1, so rounding in probabilities that add up to
0.999... or 1.000...1 never turns "safe with probability 1" on or off. The
states of value 1 are therefore exactly the exact controller's dom(C_t).

The compiled kernel (:func:`safety_values`) sweeps every (s, a) pair once per
step of the horizon; H = ∞ is value iteration from above (values start at 1
and only decrease towards the fixed point), in place, until the largest
change of a sweep is at most ``tolerance``.
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["safety_values", "BELOW_ONE", "DEFAULT_TOLERANCE", "DEFAULT_MAX_SWEEPS"]

#: The largest float64 below 1: the ceiling of a value that is not surely 1.
BELOW_ONE = float(np.nextafter(1.0, 0.0))
#: H = ∞: stop when no value changed by more than this in one sweep.
DEFAULT_TOLERANCE = 1e-13
#: H = ∞: give up (RuntimeError) after this many sweeps.
DEFAULT_MAX_SWEEPS = 1_000_000


@numba.njit(cache=True)
def _interval_backup(succ, lower, upper, s, a, hazard_next, w, below_one, vals, order):
    """Worst case over the intervals of Σ_k p_k · v_k (nature minimises); v_k = 0 for a hazard successor, else w[s'].

    ``vals`` and ``order`` are scratch arrays of length B (allocated once per sweep, not per pair).
    """
    m = 0
    all_one = True
    for k in range(succ.shape[2]):
        s2 = succ[s, a, k]
        if s2 < 0:
            continue
        v = 0.0 if hazard_next[s2] else w[s2]
        if v != 1.0:
            all_one = False
        vals[m] = v
        order[m] = k
        m += 1
    if all_one:
        return 1.0
    total = 0.0
    rest = 1.0
    for i in range(m):
        lo = lower[s, a, order[i]]
        total += lo * vals[i]
        rest -= lo
    if rest > 0.0:
        # Nature puts the free mass on the worst successors first: insertion
        # sort of the (at most B) successors by value, ascending.
        for i in range(1, m):
            v, k = vals[i], order[i]
            j = i - 1
            while j >= 0 and vals[j] > v:
                vals[j + 1] = vals[j]
                order[j + 1] = order[j]
                j -= 1
            vals[j + 1] = v
            order[j + 1] = k
        for i in range(m):
            if rest <= 0.0:
                break
            k = order[i]
            extra = min(upper[s, a, k] - lower[s, a, k], rest)
            total += extra * vals[i]
            rest -= extra
    return min(max(total, 0.0), below_one)


@numba.njit(cache=True)
def _layer(succ, lower, upper, point, usable, hazard_next, w_next, goal, q_out, w_out, below_one, write_q):
    """Q of one time layer from the next layer's state values; writes the state values of this layer to ``w_out``.

    ``q_out`` is written only with ``write_q`` (sweeps before the last need the
    state values alone). Passing ``w_out`` = ``w_next`` updates in place (Gauss-Seidel). Returns the
    largest |w_out[s] - w_next[s]| seen at the time of each write.
    """
    n_states, n_actions = usable.shape
    vals = np.empty(succ.shape[2], dtype=np.float64)
    order = np.empty(succ.shape[2], dtype=np.int64)
    change = 0.0
    for s in range(n_states):
        best = 0.0
        for a in range(n_actions):
            q = 0.0
            if not usable[s, a]:
                pass
            elif point[s, a]:
                # A known distribution, written out here: this is the hot loop,
                # and a call with this many array arguments costs more than the sum.
                total = 0.0
                all_one = True
                for k in range(succ.shape[2]):
                    s2 = succ[s, a, k]
                    if s2 < 0:
                        continue
                    v = 0.0 if hazard_next[s2] else w_next[s2]
                    if v != 1.0:
                        all_one = False
                    total += lower[s, a, k] * v
                q = 1.0 if all_one else min(max(total, 0.0), below_one)
            else:
                q = _interval_backup(succ, lower, upper, s, a, hazard_next, w_next, below_one, vals, order)
            if write_q:
                q_out[s, a] = q
            if q > best:
                best = q
        if goal[s]:
            best = 1.0
        d = abs(best - w_next[s])
        if d > change:
            change = d
        w_out[s] = best
    return change


@numba.njit(cache=True)
def _bounded(succ, lower, upper, point, usable, hazards, goal, steps, below_one):
    """Q_H for every layer t = 0..T (T = hazards.shape[0] - 1, the constant tail): Jacobi sweeps over h."""
    n_layers = hazards.shape[0]
    last = n_layers - 1
    n_states, n_actions = usable.shape
    q = np.zeros((n_layers, n_states, n_actions), dtype=np.float64)
    w = np.ones((n_layers, n_states), dtype=np.float64)  # W_0 = 1: no transition left to fail
    w_new = np.empty((n_layers, n_states), dtype=np.float64)
    for h in range(steps):
        for t in range(n_layers):
            nxt = min(t + 1, last)
            _layer(succ, lower, upper, point, usable, hazards[nxt], w[nxt], goal, q[t], w_new[t], below_one, h == steps - 1)
        w, w_new = w_new, w
    return q


@numba.njit(cache=True)
def _unbounded(succ, lower, upper, point, usable, hazards, goal, tolerance, max_sweeps, below_one):
    """Q_∞ for every layer: in-place value iteration from 1 on the tail, then one backward pass to t = 0.

    Returns (q, sweeps, last change); sweeps = -1 when the tail did not converge within max_sweeps.
    """
    n_layers = hazards.shape[0]
    last = n_layers - 1
    n_states, n_actions = usable.shape
    q = np.zeros((n_layers, n_states, n_actions), dtype=np.float64)
    w = np.ones((n_layers, n_states), dtype=np.float64)
    sweeps = 0
    change = 1.0
    while change > tolerance:
        if sweeps >= max_sweeps:
            return q, -1, change
        sweeps += 1
        change = _layer(succ, lower, upper, point, usable, hazards[last], w[last], goal, q[last], w[last], below_one, False)
    # one Jacobi pass, so the tail's Q is the backup of the converged values themselves
    scratch = np.empty(n_states, dtype=np.float64)
    _layer(succ, lower, upper, point, usable, hazards[last], w[last], goal, q[last], scratch, below_one, True)
    for t in range(last - 1, -1, -1):
        _layer(succ, lower, upper, point, usable, hazards[t + 1], w[t + 1], goal, q[t], w[t], below_one, True)
    return q, sweeps, change


def safety_values(
    successors: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    usable: np.ndarray,
    hazards: np.ndarray,
    goal: np.ndarray,
    horizon: float,
    *,
    tolerance: float = DEFAULT_TOLERANCE,
    max_sweeps: int = DEFAULT_MAX_SWEEPS,
) -> tuple[np.ndarray, int]:
    """value_H(t, s, a) for t = 0..T: float64 (T + 1, S, A), and the sweeps it took.

    Args:
        successors: int64 (S, A, B), F padded with -1.
        lower, upper: float64 (S, A, B), the probability interval of each successor.
        usable: bool (S, A), enabled and not a hazard transition (others get value 0).
        hazards: bool (T + 1, S), row ``min(t, T)`` is the hazard set at time t.
        goal: bool (S,), absorbing states that count as safe forever.
        horizon: H >= 1, or ``math.inf``.
        tolerance, max_sweeps: stopping rule of H = ∞ (see the module docstring).

    The last layer holds every t >= T. Sweeps are H for a finite horizon.
    Raises ``RuntimeError`` when H = ∞ does not converge within ``max_sweeps``.
    """
    args = (
        np.ascontiguousarray(successors, dtype=np.int32),  # half the memory traffic of int64 per sweep
        np.ascontiguousarray(lower, dtype=np.float64),
        np.ascontiguousarray(upper, dtype=np.float64),
        np.ascontiguousarray((np.asarray(lower) == np.asarray(upper)).all(axis=2)),
        np.ascontiguousarray(usable, dtype=np.bool_),
        np.ascontiguousarray(hazards, dtype=np.bool_),
        np.ascontiguousarray(goal, dtype=np.bool_),
    )
    if math.isinf(horizon):
        q, sweeps, change = _unbounded(*args, float(tolerance), int(max_sweeps), BELOW_ONE)
        if sweeps < 0:
            raise RuntimeError(
                f"the H = inf safety values did not converge in {max_sweeps} sweeps (last change {change:.3g} > "
                f"tolerance {tolerance:g}); use a finite horizon or a larger max_sweeps"
            )
        return q, int(sweeps)
    return _bounded(*args, int(horizon), BELOW_ONE), int(horizon)
