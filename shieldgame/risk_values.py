"""The tables of the episode risk budget: safety values per (steps left, t, s, a), consistent by construction.

The risk-budget controller (:mod:`shieldgame.risk_budget`) keeps, along an
episode, the probability ``c`` of staying out of hazards that the rest of
the episode must still reach (the remaining risk budget is 1 - c). It reads
three tables, built here from a known P over the successor table of F:

* ``q[h, t, s, a]``: a lower bound of the largest probability of no hazard in
  the next h transitions (h = ∞: ever), the first being ``a`` from ``s`` at
  time ``t`` (layers t = 0..T, T the constant tail of the hazard schedule);
* ``w[h, t, s]``: the state's value, max_a q[h, t, s, a] (1 at a goal);
* ``mass[t, s, a]``: the probability of the successors of (s, a) that are not
  hazards at t + 1, rounded up.

**Consistency**, the one property the budget's guarantee needs: for every
entry, q[h, t, s, a] <= Σ_{s' not a hazard} P(s' | s, a) · w[h - 1, t + 1, s']
in exact (rational) arithmetic, P each float row divided by its exact sum
(a float row need not add up to 1: three thirds give 1 - 2^-54), and
``mass`` at least that row's non-hazard share (for H = ∞, w of the same
h). Each q is that sum computed in floating point and rounded down
(:func:`shieldgame.sound_values.outward`, the same backup as
:mod:`shieldgame.safety_values`), and w is the max of the q that were
stored, so it holds by construction for a finite H and for the layers
t < T of H = ∞. The tail of H = ∞ starts from the certified or uncertified
lower bound of :func:`shieldgame.sound_values.tail_bounds`, v with
v <= backup(v); q_T = backup(v) and w_T = max_a q_T >= v, so the sum over
w_T is at least the one over v. That last step is checked, not assumed: where
w_T < v, v is lowered to w_T and q_T recomputed (it never happens with the
sound iteration's v; the check costs one pass).

Since every consistent table is a post-fixed point of the exact safety
operator, its values are lower bounds of the true ones (Knaster-Tarski), so
the least achievable risks derived from them, :func:`ceil_complement` of w,
are never below the true ones. A finite H (h = 1..H) is exact up to the
outward rounding, as :mod:`shieldgame.safety_values` is; h = 0 (the horizon
is spent) is 1 everywhere.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

from shieldgame.arenas.budget import check_fits
from shieldgame.safety_values import BELOW_ONE
from shieldgame.sound_values import point_backup, tail_bounds

__all__ = ["RiskTables", "risk_tables", "ceil_complement", "SETTLE_PASSES"]

#: H = ∞: passes of the tail's consistency check before giving up (one is enough for the sound iteration's v)
SETTLE_PASSES = 1000

#: the unit roundoff of float64
_U = 2.0**-53


class RiskTables(NamedTuple):
    """The budget controller's tables (module docstring). ``h`` indexes steps left (one entry 0 for H = ∞)."""

    q: np.ndarray  # float64 (H + 1 or 1, T + 1, S, A)
    w: np.ndarray  # float64 (H + 1 or 1, T + 1, S)
    mass: np.ndarray  # float64 (T + 1, S, A)
    sweeps: int  # H = ∞: the interval iteration's sweeps; finite H: H
    gap: float  # H = ∞: the tail's gap between upper and lower bound (0 when certified to 0); finite H: 0
    certified: bool  # H = ∞: whether the gap reached the tolerance; finite H: True


def ceil_complement(x: np.ndarray | float) -> np.ndarray:
    """The smallest float64 >= the exact 1 - x, element-wise, for float64 x in [0, 1].

    Knuth's TwoSum gives the rounding error of 1 - x exactly; where the
    computed difference is below the exact one, it steps one float up. So a
    least risk ceil_complement(w) is never below 1 - w, and p >= it exactly
    when p >= 1 - w (p a float).
    """
    x = np.asarray(x, dtype=np.float64)
    total = 1.0 - x
    virtual = total - 1.0
    error = (1.0 - (total - virtual)) + (-x - virtual)
    return np.where(error > 0.0, np.nextafter(total, np.inf), total)


@numba.njit(cache=True)
def _layer(succ, probs, usable, hazard_next, w_next, goal, q_out, w_out, below_one):
    """q of one layer from the successors' values; the layer's state values (their max, 1 at a goal) into w_out."""
    n_states, n_actions = usable.shape
    for s in range(n_states):
        best = 0.0
        for a in range(n_actions):
            q = point_backup(succ, probs, s, a, hazard_next, w_next, below_one) if usable[s, a] else 0.0
            q_out[s, a] = q
            if q > best:
                best = q
        w_out[s] = 1.0 if goal[s] else best


@numba.njit(cache=True)
def _bounded(succ, probs, usable, hazards, goal, steps, below_one):
    """Finite H: q and w for h = 0..H (h = 0: 1 everywhere, nothing left to fail) and every layer."""
    n_layers = hazards.shape[0]
    last = n_layers - 1
    n_states, n_actions = usable.shape
    q = np.ones((steps + 1, n_layers, n_states, n_actions), dtype=np.float64)
    w = np.ones((steps + 1, n_layers, n_states), dtype=np.float64)
    for h in range(1, steps + 1):
        for t in range(n_layers):
            nxt = min(t + 1, last)
            _layer(succ, probs, usable, hazards[nxt], w[h - 1, nxt], goal, q[h, t], w[h, t], below_one)
    return q, w


@numba.njit(cache=True)
def _unbounded(succ, probs, usable, hazards, goal, tail, below_one, max_passes):
    """H = ∞: the tail settled to consistency (module docstring), then one backward pass; (q, w, passes or -1)."""
    n_layers = hazards.shape[0]
    last = n_layers - 1
    n_states, n_actions = usable.shape
    q = np.zeros((1, n_layers, n_states, n_actions), dtype=np.float64)
    w = np.empty((1, n_layers, n_states), dtype=np.float64)
    v = tail.copy()
    passes = 0
    while True:
        _layer(succ, probs, usable, hazards[last], v, goal, q[0, last], w[0, last], below_one)
        settled = True
        for s in range(n_states):
            if w[0, last, s] < v[s]:
                v[s] = w[0, last, s]
                settled = False
        if settled:
            break
        passes += 1
        if passes >= max_passes:
            return q, w, -1
    for t in range(last - 1, -1, -1):
        _layer(succ, probs, usable, hazards[t + 1], w[0, t + 1], goal, q[0, t], w[0, t], below_one)
    return q, w, passes


def _as_distributions(probs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each row of P as a distribution: (P', low), P' <= P / Σ P element-wise and low <= Σ P, both exactly.

    A float row need not add up to exactly 1 (three thirds add up to
    1 - 2^-54); the guarantee is for the row divided by its sum. Where the
    row's sum may exceed 1, P' is P divided by an upper bound of the sum,
    rounded down; elsewhere P itself (already below P / Σ P). A sum of B
    terms is within γ_B of its float (sound_values.outward); twice that bounds it.
    """
    width = probs.shape[2]
    total = probs.sum(axis=2)
    high = np.nextafter(total * (1.0 + 2.0 * (width + 1) * _U), np.inf)
    low = np.nextafter(total * (1.0 - 2.0 * (width + 1) * _U), 0.0)
    scaled = np.nextafter(probs / np.where(high > 0.0, high, 1.0)[..., None], 0.0)
    out = np.where((high > 1.0)[..., None] & (probs > 0.0), scaled, probs)
    return np.maximum(out, 0.0), low


def _mass(successors: np.ndarray, probs: np.ndarray, low: np.ndarray, hazards: np.ndarray) -> np.ndarray:
    """float64 (T + 1, S, A): an upper bound of the probability of the non-hazard successors at t + 1 (0 stays 0).

    Of the row taken as a distribution: the non-hazard sum, rounded up,
    over a lower bound ``low`` of the row's sum, rounded up.
    """
    last = hazards.shape[0] - 1
    width = successors.shape[2]
    out = np.empty((hazards.shape[0],) + successors.shape[:2], dtype=np.float64)
    index = np.where(successors < 0, 0, successors)
    for t in range(hazards.shape[0]):
        keep = (successors >= 0) & ~hazards[min(t + 1, last)][index]
        total = np.where(keep, probs, 0.0).sum(axis=2)
        # B terms: within γ_B of the exact sum (as sound_values.outward); widened twice that, then a float up
        up = np.nextafter(total * (1.0 + 2.0 * (width + 1) * _U), np.inf)
        share = np.nextafter(up / np.where(low > 0.0, low, 1.0), np.inf)
        out[t] = np.where(total > 0.0, share, 0.0)
    return out


def risk_tables(
    successors: np.ndarray,
    probs: np.ndarray,
    usable: np.ndarray,
    hazards: np.ndarray,
    goal: np.ndarray,
    horizon: float | int,
    tolerance: float,
    max_sweeps: int,
) -> RiskTables:
    """The tables for H = ``horizon`` (an int >= 1 or ``math.inf``; already checked by the caller).

    ``successors`` (S, A, B) int, ``probs`` (S, A, B) float64 aligned with it,
    ``usable`` (S, A) (enabled and no hazard transition), ``hazards``
    (T + 1, S) and ``goal`` (S,). H = ∞ takes the interval iteration's lower
    bound whether or not it certified ``tolerance`` within ``max_sweeps``:
    every lower iterate gives consistent tables (sound, merely more cautious
    where the gap is open), and the gap is reported.
    """
    n_layers = hazards.shape[0]
    n_states, n_actions = usable.shape
    steps = 1 if math.isinf(horizon) else int(horizon) + 1
    check_fits(
        f"the risk budget's tables ({steps} x {n_layers} layers of {n_states} x {n_actions})",
        8.0 * steps * n_layers * n_states * (n_actions + 1),
    )
    succ = np.ascontiguousarray(successors, dtype=np.int32)
    probs = np.ascontiguousarray(probs, dtype=np.float64)
    usable = np.ascontiguousarray(usable, dtype=np.bool_)
    hazards = np.ascontiguousarray(hazards, dtype=np.bool_)
    goal = np.ascontiguousarray(goal, dtype=np.bool_)
    distribution, low = _as_distributions(probs)
    mass = _mass(succ, probs, low, hazards)
    probs = distribution
    if not math.isinf(horizon):
        q, w = _bounded(succ, probs, usable, hazards, goal, int(horizon), BELOW_ONE)
        return RiskTables(q, w, mass, int(horizon), 0.0, True)
    point = np.ones(usable.shape, dtype=np.bool_)
    lo, _, sweeps, gap, status = tail_bounds(
        (succ, probs, probs, point, usable, hazards, goal), tolerance, max_sweeps, BELOW_ONE
    )
    q, w, passes = _unbounded(succ, probs, usable, hazards, goal, lo, BELOW_ONE, SETTLE_PASSES)
    if passes < 0:
        raise RuntimeError(
            f"the H = inf risk tables did not settle to consistency within {SETTLE_PASSES} passes; use a finite horizon"
        )
    return RiskTables(q, w, mass, sweeps, gap, status == 0)
