"""Sound safety values: outward-rounded backups, graph analysis and interval iteration for H = ∞.

The value of a pair is the worst case, over the probability intervals, of
Σ_k p_k · v_k (:mod:`shieldgame.safety_values`). Here every such backup is
*rounded outward*: the lower bound of a backup is never above the exact
(rational) value of the same sum with the same inputs, the upper bound never
below it. A floating-point sum of n non-zero products is within
γ_n = n·u / (1 - n·u) (u = 2^-53) of the exact sum, relatively (Higham,
"Accuracy and Stability of Numerical Algorithms", 3.1); the interval case
also moves a rounded amount of free mass, at most a few u in absolute terms.
:func:`outward` widens each sum by twice those bounds and then steps one
float further out (``nextafter``). A sum that is exact by construction (one
term of weight 1, or no term) is not widened, so a value that is a min or max
of other values (an unvisited pair's [0, 1] intervals) stays exactly that.

H = ∞ (:func:`unbounded_values`), Pmax [G !hazard] in Storm's words:

1. **Graph analysis** on the constant tail. ``sure`` (value exactly 1): the
   greatest set of states that are goals or have a usable action whose every
   successor in F is in the set and not a hazard, the exact controller's
   dom(C). ``never`` (value 0 for the upper bound): the states that cannot
   reach ``sure`` through successors of positive upper probability that are
   not hazards.
2. **Interval iteration.** A lower bound starts at 0, an upper bound at
   the largest float below 1 (0 on ``never``, 1 on ``sure``); Gauss-Seidel
   sweeps raise the one and lower the other with outward-rounded backups
   until, on every state, upper - lower <= ``tolerance``. Past ``max_sweeps``
   a :class:`ValueIterationError` names the gap reached; so it does earlier,
   after at least two windows of 1024 sweeps, when the gap shrank so little in
   the last window that at that rate it would take more than 100 times
   ``max_sweeps`` (near-end-components: states that can stay out of hazards
   for 10^4 steps with probability 1 - 10^-9, but not forever).
3. **Why the lower bound is sound.** Every lower iterate v satisfies
   v <= f(v) for the exact Bellman operator f of the safety objective, whose
   greatest fixed point is the true value; by Knaster-Tarski, every such v is
   below it. That holds whatever ``never`` says, so no reported value is
   above the truth even where the graph analysis is conservative.
4. **Cycles nature may keep.** In an interval MDP nature can sometimes keep
   the play among undecided states forever (a pair's [0, 1] interval on a
   self-loop). Staying there is safe, so the lower bound from 0, which only
   counts reaching ``sure``, stalls below the truth there. When the upper
   bound has settled, a candidate max(lower, upper - tolerance / 2) is tried
   and accepted only if it passes the same v <= f(v) check (outward rounded,
   over every undecided state), as in optimistic value iteration. An
   interval backup is also clamped between the least and the largest value
   of its successors of positive upper probability (exact: every
   distribution of the intervals puts its mass there).

The upper bound converges to the true value wherever every successor of F
that has positive upper probability can be given positive probability by
some distribution of the intervals (always with a known P whose listed
successors have positive probability, and for count intervals); elsewhere the
gap may not close, and the error says so.
"""

from __future__ import annotations

import numba
import numpy as np

from shieldgame.sound_graph import _sure_and_never, sure_and_never

__all__ = [
    "ValueIterationError",
    "sure_and_never",
    "tail_bounds",
    "unbounded_values",
]  # outward: a compiled helper, internal

#: the unit roundoff of float64
_U = 2.0**-53


class ValueIterationError(RuntimeError):
    """H = ∞: the interval iteration did not certify its gap within ``max_sweeps`` (``gap`` is what it reached)."""

    def __init__(self, message: str, gap: float, sweeps: int) -> None:
        super().__init__(message)
        self.gap = gap
        self.sweeps = sweeps


@numba.njit(cache=True)
def outward(total, terms, absolute, up):
    """``total`` (a computed sum of ``terms`` non-zero products, >= 0) widened past its rounding error.

    ``absolute`` is an extra absolute error (the interval case's moved mass);
    ``terms < 0`` marks a sum that is exact by construction.
    """
    if terms < 0:
        return total
    gamma = 2.0 * (terms + 1) * _U
    if up:
        return np.nextafter(total * (1.0 + gamma) + absolute, np.inf)
    low = total * (1.0 - gamma) - absolute
    if low <= 0.0:
        return 0.0
    return np.nextafter(low, 0.0)


@numba.njit(cache=True, inline="always")
def point_backup(succ, probs, s, a, hazard_next, w_next, below_one):
    """Σ_k P_k · v_k of a known distribution, rounded down (v_k = 0 for a hazard successor); 1.0 when every v_k is 1.

    Inlined where it is called: in the sweeps of every time layer it is the hot loop.
    """
    total = 0.0
    all_one = True
    terms = 0
    exact = True
    for k in range(succ.shape[2]):
        s2 = succ[s, a, k]
        if s2 < 0:
            continue
        v = 0.0 if hazard_next[s2] else w_next[s2]
        all_one = all_one and v == 1.0
        p = probs[s, a, k]
        if p != 0.0 and v != 0.0:
            terms += 1
            exact = p == 1.0 or v == 1.0
            total += p * v
    if all_one:
        return 1.0
    return min(outward(total, _terms(terms, exact), 0.0, False), below_one)


@numba.njit(cache=True, inline="always")
def _gather(succ, s, a, hazard_next, w, vals, order):
    """The successors' values into ``vals`` (slots into ``order``): (their count, whether every one is exactly 1)."""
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
    return m, all_one


@numba.njit(cache=True, inline="always")
def _point_sum(lower, s, a, vals, order, m):
    """Σ p_k · v_k of a known distribution: (total, terms), terms -1 when the sum is exact by construction."""
    total = 0.0
    terms = 0
    last_exact = True
    for i in range(m):
        p = lower[s, a, order[i]]
        if p != 0.0 and vals[i] != 0.0:
            terms += 1
            last_exact = p == 1.0 or vals[i] == 1.0
            total += p * vals[i]
    if terms == 0 or (terms == 1 and last_exact):
        terms = -1
    return total, terms


@numba.njit(cache=True, inline="always")
def _sort_ascending(vals, order, m):
    """Insertion sort of the first ``m`` values (and their slots), ascending: at most B of them."""
    for i in range(1, m):
        v, k = vals[i], order[i]
        j = i - 1
        while j >= 0 and vals[j] > v:
            vals[j + 1] = vals[j]
            order[j + 1] = order[j]
            j -= 1
        vals[j + 1] = v
        order[j + 1] = k


@numba.njit(cache=True, inline="always")
def _interval_sum(lower, upper, s, a, vals, order, m):
    """Nature's least Σ p_k · v_k over the intervals: (total, terms, whether some lower bound is positive)."""
    total = 0.0
    terms = 0
    rest = 1.0
    any_lower = False
    for i in range(m):
        lo = lower[s, a, order[i]]
        if lo != 0.0:
            any_lower = True
            if vals[i] != 0.0:
                terms += 1
            total += lo * vals[i]
        rest -= lo
    if rest > 0.0:
        # nature puts the free mass on the worst successors first
        _sort_ascending(vals, order, m)
        for i in range(m):
            if rest <= 0.0:
                break
            k = order[i]
            extra = min(upper[s, a, k] - lower[s, a, k], rest)
            if extra > 0.0 and vals[i] != 0.0:
                terms += 1
            total += extra * vals[i]
            rest -= extra
    return total, terms, any_lower


@numba.njit(cache=True, inline="always")
def _possible_range(upper, s, a, vals, order, m):
    """(least, largest) value of the successors of positive upper probability, and the largest value of all."""
    least, most, vmax = 1.0, 0.0, 0.0
    for i in range(m):
        vmax = max(vmax, vals[i])
        if upper[s, a, order[i]] > 0.0:
            least = min(least, vals[i])
            most = max(most, vals[i])
    return least, most, vmax


@numba.njit(cache=True)
def bound(succ, lower, upper, point, s, a, hazard_next, w, below_one, up, vals, order):
    """Outward-rounded worst case over the intervals of Σ_k p_k · v_k (v_k = 0 for a hazard successor, else w[s']).

    1.0 exactly when every successor is worth exactly 1, else at most
    ``below_one``. ``up`` picks the rounding direction; ``vals`` and ``order``
    are scratch arrays of length B.
    """
    m, all_one = _gather(succ, s, a, hazard_next, w, vals, order)
    if all_one:
        return 1.0
    if point[s, a]:
        total, terms = _point_sum(lower, s, a, vals, order, m)
        return min(max(outward(total, terms, 0.0, up), 0.0), below_one)
    total, terms, any_lower = _interval_sum(lower, upper, s, a, vals, order, m)
    if not any_lower and upper[s, a, order[0]] >= 1.0:
        # all the mass on the worst successor: total is that value, exactly
        return min(max(outward(total, -1, 0.0, up), 0.0), below_one)
    least, most, vmax = _possible_range(upper, s, a, vals, order, m)
    value = outward(total, terms, 4.0 * (m + 1) * _U * vmax, up)
    # Exact bounds whatever the rounding: every distribution of the intervals puts its
    # mass on successors of positive upper probability, so the sum lies between their
    # least and largest value (a cycle of equal values stays exactly that value).
    value = min(value, most) if up else max(value, least)
    return min(max(value, 0.0), below_one)


@numba.njit(cache=True, inline="always")
def _terms(n, last_exact):
    """``outward``'s term count: -1 (exact) for no term or one exact product."""
    return -1 if n == 0 or (n == 1 and last_exact) else n


@numba.njit(cache=True)
def _sweep(succ, lower, upper, point, usable, hazard, fixed, lo, hi, below_one, vals, order, backward):
    """One Gauss-Seidel sweep of both bounds over the undecided states; returns (gap, largest drop of the upper bound).

    ``backward`` visits the states from the last to the first (sweeps alternate, so values travel both ways).
    One function on purpose: split into inlined helpers (as ``bound`` is) the same sweep measured 1.7x
    slower (0.85 -> 1.44 ms a sweep on the 64 x 64 bench lake), so the hot loop stays written out.
    """
    n_states, n_actions = usable.shape
    width = succ.shape[2]
    gap = 0.0
    drop = 0.0
    for i in range(n_states):
        s = n_states - 1 - i if backward else i
        if fixed[s]:
            continue
        best_lo = 0.0
        best_hi = 0.0
        for a in range(n_actions):
            if not usable[s, a]:
                continue
            if point[s, a]:
                # the hot loop: both sums in one pass over the successors
                t_lo = 0.0
                t_hi = 0.0
                n_lo = 0
                n_hi = 0
                one_lo = True
                one_hi = True
                ex_lo = True
                ex_hi = True
                for k in range(width):
                    s2 = succ[s, a, k]
                    if s2 < 0:
                        continue
                    p = lower[s, a, k]
                    if hazard[s2]:
                        one_lo = one_hi = False
                        continue
                    v_lo = lo[s2]
                    v_hi = hi[s2]
                    if v_lo != 1.0:
                        one_lo = False
                    if v_hi != 1.0:
                        one_hi = False
                    if p != 0.0:
                        if v_lo != 0.0:
                            n_lo += 1
                            ex_lo = p == 1.0 or v_lo == 1.0
                            t_lo += p * v_lo
                        if v_hi != 0.0:
                            n_hi += 1
                            ex_hi = p == 1.0 or v_hi == 1.0
                            t_hi += p * v_hi
                if one_lo:
                    q_lo = 1.0
                else:
                    q_lo = min(outward(t_lo, -1 if n_lo == 0 or (n_lo == 1 and ex_lo) else n_lo, 0.0, False), below_one)
                if one_hi:
                    q_hi = 1.0
                else:
                    q_hi = min(outward(t_hi, -1 if n_hi == 0 or (n_hi == 1 and ex_hi) else n_hi, 0.0, True), below_one)
            else:
                q_lo = bound(succ, lower, upper, point, s, a, hazard, lo, below_one, False, vals, order)
                q_hi = bound(succ, lower, upper, point, s, a, hazard, hi, below_one, True, vals, order)
            if q_lo > best_lo:
                best_lo = q_lo
            if q_hi > best_hi:
                best_hi = q_hi
        if best_lo > lo[s]:
            lo[s] = best_lo
        if best_hi < hi[s]:
            if hi[s] - best_hi > drop:
                drop = hi[s] - best_hi
            hi[s] = best_hi
        if hi[s] - lo[s] > gap:
            gap = hi[s] - lo[s]
    return gap, drop


@numba.njit(cache=True)
def _certify(succ, lower, upper, point, usable, hazard, fixed, lo, hi, eps, below_one, vals, order):
    """Raise ``lo`` to max(lo, hi - eps) where that candidate v passes v <= f(v) everywhere; True if it did."""
    n_states, n_actions = usable.shape
    cand = lo.copy()
    for s in range(n_states):
        if not fixed[s] and hi[s] - eps > cand[s]:
            cand[s] = hi[s] - eps
    for s in range(n_states):
        if fixed[s] or cand[s] == lo[s]:
            continue
        best = 0.0
        for a in range(n_actions):
            if usable[s, a]:
                q = bound(succ, lower, upper, point, s, a, hazard, cand, below_one, False, vals, order)
                if q > best:
                    best = q
        if best < cand[s]:
            return False
    lo[:] = cand
    return True


#: sweeps between two looks at how fast the gap shrinks
_WINDOW = 1024


@numba.njit(cache=True)
def _max_gap(lo, hi):
    """max(hi - lo) over every state (0.0 for none)."""
    gap = 0.0
    for s in range(lo.shape[0]):
        gap = max(gap, hi[s] - lo[s])
    return gap


@numba.njit(cache=True)
def _too_slow(gap, window_gap, tolerance, max_sweeps):
    """Whether a gap that went from ``window_gap`` to ``gap`` in one window needs over 100 × max_sweeps more sweeps."""
    ratio = gap / window_gap
    return ratio >= 1.0 or _WINDOW * np.log(tolerance / gap) / np.log(ratio) > 100.0 * max_sweeps


@numba.njit(cache=True)
def _iterate(succ, lower, upper, point, usable, hazard, fixed, lo, hi, tolerance, max_sweeps, below_one):
    """Sweeps until the gap is at most ``tolerance``: (sweeps, gap, status).

    status 0: certified; 1: ``max_sweeps`` reached; 2: given up early because
    the gap shrank so slowly over the last window that, at that rate, more
    than 100 × ``max_sweeps`` sweeps would be needed (or it did not shrink).
    """
    vals = np.empty(succ.shape[2], dtype=np.float64)
    order = np.empty(succ.shape[2], dtype=np.int64)
    sweeps = 0
    gap = _max_gap(lo, hi)
    window_gap = gap
    while gap > tolerance:
        if sweeps >= max_sweeps:
            return sweeps, gap, 1
        sweeps += 1
        gap, drop = _sweep(
            succ, lower, upper, point, usable, hazard, fixed, lo, hi, below_one, vals, order, sweeps % 2 == 0
        )
        if gap > tolerance and drop <= 0.25 * tolerance and sweeps % 8 == 0:
            if _certify(
                succ, lower, upper, point, usable, hazard, fixed, lo, hi, 0.5 * tolerance, below_one, vals, order
            ):
                gap = _max_gap(lo, hi)
        if sweeps % _WINDOW == 0 and gap > tolerance:
            if sweeps >= 2 * _WINDOW and _too_slow(gap, window_gap, tolerance, max_sweeps):
                return sweeps, gap, 2
            window_gap = gap
    return sweeps, gap, 0


@numba.njit(cache=True)
def _q_layer(succ, lower, upper, point, usable, hazard_next, w_next, goal, q_out, w_out, below_one, up):
    """Q of one layer from the next layer's state values (outward rounded); writes the layer's state values to w_out."""
    n_states, n_actions = usable.shape
    vals = np.empty(succ.shape[2], dtype=np.float64)
    order = np.empty(succ.shape[2], dtype=np.int64)
    for s in range(n_states):
        best = 0.0
        for a in range(n_actions):
            q = 0.0
            if usable[s, a]:
                q = bound(succ, lower, upper, point, s, a, hazard_next, w_next, below_one, up, vals, order)
            q_out[s, a] = q
            if q > best:
                best = q
        w_out[s] = 1.0 if goal[s] else best


@numba.njit(cache=True)
def _layers(succ, lower, upper, point, usable, hazards, goal, tail, below_one, up):
    """Q for t = 0..T from the tail's state values: the tail's own Q, then one backward pass (t = T-1 .. 0)."""
    n_layers = hazards.shape[0]
    last = n_layers - 1
    n_states, n_actions = usable.shape
    q = np.zeros((n_layers, n_states, n_actions), dtype=np.float64)
    w = np.empty((n_layers, n_states), dtype=np.float64)
    w[last] = tail
    scratch = np.empty(n_states, dtype=np.float64)
    _q_layer(succ, lower, upper, point, usable, hazards[last], w[last], goal, q[last], scratch, below_one, up)
    for t in range(last - 1, -1, -1):
        _q_layer(succ, lower, upper, point, usable, hazards[t + 1], w[t + 1], goal, q[t], w[t], below_one, up)
    return q


def tail_bounds(
    args: tuple, tolerance: float, max_sweeps: int, below_one: float
) -> tuple[np.ndarray, np.ndarray, int, float, int]:
    """The constant tail's state bounds after graph analysis and interval iteration, certified or not.

    Returns (lower, upper, sweeps, gap, status): float64 (S,) twice, status as
    ``_iterate``'s (0: certified within ``tolerance``). Every lower iterate is
    sound (step 3 of the module docstring) and satisfies v <= f(v) with the
    outward-rounded backup, whatever the status: a caller that needs a lower
    bound and no certificate (the risk-budget controller) may use it as it is.
    """
    succ, lower, upper, point, usable, hazards, goal = args
    hazard = hazards[-1]
    sure, never = _sure_and_never(succ, upper, usable, hazard, goal)
    fixed = sure | never
    lo = np.where(sure, 1.0, 0.0)
    hi = np.where(sure, 1.0, np.where(never, 0.0, below_one))
    sweeps, gap, status = _iterate(
        succ, lower, upper, point, usable, hazard, fixed, lo, hi, tolerance, max_sweeps, below_one
    )
    return lo, hi, int(sweeps), float(gap), int(status)


def unbounded_values(args: tuple, tolerance: float, max_sweeps: int, below_one: float) -> tuple[np.ndarray, int, float]:
    """value_∞ (T + 1, S, A): the certified lower bound; the sweeps; the gap max(upper - lower) over every (t, s, a).

    ``args`` are :func:`shieldgame.safety_values.safety_values`'s compiled
    arguments (succ, lower, upper, point, usable, hazards, goal). Raises
    :class:`ValueIterationError` when the gap is still above ``tolerance``
    after ``max_sweeps`` sweeps.
    """
    succ, lower, upper, point, usable, hazards, goal = args
    lo, hi, sweeps, gap, status = tail_bounds(args, tolerance, max_sweeps, below_one)
    if status:
        why = (
            f"in {max_sweeps} sweeps"
            if status == 1
            else f"after {sweeps} sweeps (it shrinks too slowly to reach the tolerance within 100 x max_sweeps)"
        )
        raise ValueIterationError(
            f"the H = inf safety values were not certified {why}: the gap between the upper and lower bounds is "
            f"{gap:.3g} > tolerance {tolerance:g}; use a finite horizon, a larger tolerance or a larger max_sweeps",
            gap,
            sweeps,
        )
    q_lo = _layers(succ, lower, upper, point, usable, hazards, goal, lo, below_one, False)
    q_hi = _layers(succ, lower, upper, point, usable, hazards, goal, hi, below_one, True)
    return q_lo, sweeps, float(max((q_hi - q_lo).max(initial=0.0), 0.0))
