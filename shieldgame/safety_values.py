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

Soundness: no value is above the truth. Every backup is rounded outward
(:mod:`shieldgame.sound_values`), so a finite H gives, per (t, s, a), a
value never above the exact rational value of the same recursion over the
same float inputs (and within a few ulps per step below it). H = ∞ is
interval iteration after a graph analysis (:func:`shieldgame.sound_values.unbounded_values`):
the value is the certified lower bound, the reported gap bounds how far below
the truth it can be.

The compiled kernel (:func:`safety_values`) sweeps every (s, a) pair once per
step of the horizon.
"""

from __future__ import annotations

import math
from typing import Any

import numba
import numpy as np

from shieldgame.arenas.base import MAX_COUNT, integer, real
from shieldgame.sound_values import ValueIterationError, bound, point_backup, unbounded_values

__all__ = [
    "safety_values",
    "check_horizon",
    "BELOW_ONE",
    "DEFAULT_TOLERANCE",
    "DEFAULT_MAX_SWEEPS",
    "MAX_VALUE_HORIZON",
    "ValueIterationError",
]

#: The largest float64 below 1: the ceiling of a value that is not surely 1.
BELOW_ONE = float(np.nextafter(1.0, 0.0))
#: H = ∞: stop when the certified gap between the upper and lower bound of every state is at most this.
DEFAULT_TOLERANCE = 1e-10
#: H = ∞: give up (ValueIterationError, naming the gap reached) after this many sweeps.
DEFAULT_MAX_SWEEPS = 100_000
#: The largest finite horizon H: H sweeps over every pair of every time layer, one after another
#: (a 256 x 256 slippery lake takes a few ms a sweep, so 10^5 sweeps are minutes); beyond it use H = ∞.
MAX_VALUE_HORIZON = 100_000


def check_horizon(horizon: Any) -> float | int:
    """H as an int in 1..MAX_VALUE_HORIZON, or ``math.inf`` (any positive float infinity); else ValueError/TypeError."""
    if isinstance(horizon, (float, np.floating)) and not isinstance(horizon, bool):
        if math.isinf(horizon) and horizon > 0:
            return math.inf
        raise TypeError(
            f"horizon must be an integer in 1..{MAX_VALUE_HORIZON} or math.inf, got {horizon!r} ({type(horizon).__name__})"
        )
    try:
        return integer(horizon, "horizon", minimum=1, maximum=MAX_VALUE_HORIZON)
    except ValueError as error:
        if isinstance(error, TypeError):
            raise TypeError(
                f"horizon must be an integer in 1..{MAX_VALUE_HORIZON} or math.inf, got {horizon!r}"
            ) from None
        raise ValueError(f"horizon must be an integer in 1..{MAX_VALUE_HORIZON} or math.inf, got {horizon!r}") from None


def check_stopping_rule(tolerance: Any, max_sweeps: Any) -> tuple[float, int]:
    """H = ∞'s stopping rule: tolerance a finite float in (0, 1), max_sweeps an int in 1..MAX_COUNT."""
    return (
        real(tolerance, "tolerance", low=0.0, high=1.0, low_open=True, high_open=True),
        integer(max_sweeps, "max_sweeps", minimum=1, maximum=MAX_COUNT),
    )


@numba.njit(cache=True)
def _layer(succ, lower, upper, point, usable, hazard_next, w_next, goal, q_out, w_out, below_one, write_q):
    """Q of one time layer from the next layer's state values, rounded down; the layer's state values go to ``w_out``.

    ``q_out`` is written only with ``write_q`` (sweeps before the last need the
    state values alone).
    """
    n_states, n_actions = usable.shape
    vals = np.empty(succ.shape[2], dtype=np.float64)
    order = np.empty(succ.shape[2], dtype=np.int64)
    for s in range(n_states):
        best = 0.0
        for a in range(n_actions):
            q = 0.0
            if usable[s, a] and point[s, a]:
                q = point_backup(succ, lower, s, a, hazard_next, w_next, below_one)
            elif usable[s, a]:
                q = bound(succ, lower, upper, point, s, a, hazard_next, w_next, below_one, False, vals, order)
            if write_q:
                q_out[s, a] = q
            if q > best:
                best = q
        w_out[s] = 1.0 if goal[s] else best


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
            _layer(
                succ, lower, upper, point, usable, hazards[nxt], w[nxt], goal, q[t], w_new[t], below_one, h == steps - 1
            )
        w, w_new = w_new, w
    return q


def safety_values(
    successors: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    usable: np.ndarray,
    hazards: np.ndarray,
    goal: np.ndarray,
    horizon: Any,
    *,
    tolerance: Any = DEFAULT_TOLERANCE,
    max_sweeps: Any = DEFAULT_MAX_SWEEPS,
) -> tuple[np.ndarray, int, float]:
    """value_H(t, s, a) for t = 0..T: float64 (T + 1, S, A); the sweeps it took; the certified gap.

    Args:
        successors: int64 (S, A, B), F padded with -1.
        lower, upper: float64 (S, A, B), the probability interval of each successor.
        usable: bool (S, A), enabled and not a hazard transition (others get value 0).
        hazards: bool (T + 1, S), row ``min(t, T)`` is the hazard set at time t.
        goal: bool (S,), absorbing states that count as safe forever.
        horizon: H in 1..MAX_VALUE_HORIZON, or ``math.inf``.
        tolerance, max_sweeps: H = ∞'s stopping rule (the certified gap, a cap on sweeps).

    The last layer holds every t >= T. Sweeps are H for a finite horizon,
    whose gap is 0.0 (the values are rounded down, not bracketed). For H = ∞
    the values are the lower bound and the gap is max(upper - lower) over
    every (t, s, a); :class:`~shieldgame.sound_values.ValueIterationError` when the tolerance is not
    certified within ``max_sweeps``. The arguments are checked before any work.
    """
    horizon = check_horizon(horizon)
    tolerance, max_sweeps = check_stopping_rule(tolerance, max_sweeps)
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
        return unbounded_values(args, tolerance, max_sweeps, BELOW_ONE)
    return _bounded(*args, horizon, BELOW_ONE), horizon, 0.0
