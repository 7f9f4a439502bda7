"""Sound safety values: never above the truth, against an exact rational oracle; the arguments checked up front.

The oracle is independent of the compiled kernels: plain Python over
``fractions.Fraction``. Probabilities are dyadic (integers / 2^45) so that the
floats the controller reads are the exact rationals the oracle uses, and they
add up to exactly 1; the smallest, 2^-45 ≈ 2.8e-14, is a near-zero hazard
probability like the counterexample's. Finite H: the recursion itself, exactly.
H = ∞: the states of value 1 by brute force (the greatest surely-safe set),
then Pmax of reaching them without a hazard as the best of every memoryless
deterministic strategy, each solved exactly by Gaussian elimination.
"""

from __future__ import annotations

import itertools
import math
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from shieldgame import ProbabilisticController, SafetyModel, SafetySpec
from shieldgame.arenas.toy_text import ToyTextArena
from shieldgame.safety_values import MAX_VALUE_HORIZON, ValueIterationError

DENOM = 2**45


def _counterexample(choice: bool) -> ProbabilisticController:
    """State 0 stays with probability 1 - 5e-14 and enters the hazard 1 otherwise: true value 0 (Pmax G !hazard).

    With ``choice``, a state 2 chooses between moving to 0 (value 0) and an
    even gamble between the hazard and a safe sink 3 (value 0.5).
    """
    if choice:
        succ = np.array([[[0, 1], [0, 1]], [[1, -1], [1, -1]], [[0, -1], [1, 3]], [[3, -1], [3, -1]]])
        probs = np.array([[[1 - 5e-14, 5e-14]] * 2, [[1.0, 0.0]] * 2, [[1.0, 0.0], [0.5, 0.5]], [[1.0, 0.0]] * 2])
        safe = np.array([True, False, True, True])
    else:
        succ = np.array([[[0, 1]], [[1, -1]]])
        probs = np.array([[[1 - 5e-14, 5e-14]], [[1.0, 0.0]]])
        safe = np.array([True, False])
    return ProbabilisticController(SafetyModel(succ), SafetySpec.static(safe), probs, horizon=math.inf, delta=0.99)


def test_the_counterexample_is_refused_at_delta_0_99() -> None:
    alone = _counterexample(choice=False)
    assert alone.value(0, 0) == 0.0 and alone.value_gap == 0.0
    assert alone.unmet_states()[0]  # nothing meets 0.99 there: marked, its one action is the safest there is
    ctrl = _counterexample(choice=True)
    assert ctrl.value(2, 0) == 0.0 and ctrl.value(2, 1) == 0.5
    assert not ctrl.allowed(2, 0)[0] and ctrl.allowed(2, 0)[1]
    assert ctrl.a_safe(2, 0, 0) == 1


def test_a_cap_on_sweeps_names_the_gap() -> None:
    """0 stays with 0.999, reaches a safe sink or the hazard with 0.0005 each: value 0.5, slow to certify."""
    succ = np.array([[[0, 1, 2]], [[1, -1, -1]], [[2, -1, -1]]])
    probs = np.array([[[0.999, 0.0005, 0.0005]], [[1.0, 0, 0]], [[1.0, 0, 0]]])
    model, spec = SafetyModel(succ), SafetySpec.static(np.array([True, False, True]))
    with pytest.raises(
        ValueIterationError, match=r"not certified in 10 sweeps: the gap .* is 0\.\d+ > tolerance"
    ) as info:
        ProbabilisticController(model, spec, probs, horizon=math.inf, max_sweeps=10)
    assert 0.0 < info.value.gap <= 1.0 and info.value.sweeps == 10
    ctrl = ProbabilisticController(model, spec, probs, horizon=math.inf, tolerance=1e-9)
    assert ctrl.value_gap <= 1e-9 + 1e-15
    assert 0.5 - 1e-9 - 1e-15 <= ctrl.value(0, 0) <= 0.5


def test_a_near_end_component_is_given_up_early_with_its_gap() -> None:
    """0 can stay with 1 - 1e-12 (else hazard) or gamble 0.5 on a safe sink: value 0.5, and the upper bound crawls."""
    succ = np.array([[[0, 1], [1, 2]], [[1, -1], [1, -1]], [[2, -1], [2, -1]]])
    probs = np.array([[[1 - 1e-12, 1e-12], [0.5, 0.5]], [[1.0, 0.0]] * 2, [[1.0, 0.0]] * 2])
    model, spec = SafetyModel(succ), SafetySpec.static(np.array([True, False, True]))
    with pytest.raises(
        ValueIterationError, match="after 2048 sweeps .*shrinks too slowly.* is 0.5 > tolerance"
    ) as info:
        ProbabilisticController(model, spec, probs, horizon=math.inf)
    assert info.value.sweeps == 2048 and info.value.gap == pytest.approx(0.5)
    # a finite horizon still answers, and no value of it is below the H = inf truth (0.5)
    assert ProbabilisticController(model, spec, probs, horizon=1000).value(0, 0) > 0.5


@pytest.mark.parametrize("horizon", [2**63, 2**63 - 1, 10**18, MAX_VALUE_HORIZON + 1, 0, -1])
def test_a_horizon_out_of_range_is_refused_before_any_work(horizon: int) -> None:
    arena = ToyTextArena("FrozenLake-v1", is_slippery=True)
    with pytest.raises(
        ValueError, match=rf"horizon must be an integer in 1..{MAX_VALUE_HORIZON} or math.inf, got {horizon}"
    ):
        ProbabilisticController.for_arena(arena, horizon=horizon)


def test_the_stopping_rule_and_horizon_are_checked() -> None:
    arena = ToyTextArena("FrozenLake-v1", is_slippery=True)
    for bad in (math.nan, -math.inf, 2.0):
        with pytest.raises(TypeError, match="horizon must be an integer"):
            ProbabilisticController.for_arena(arena, horizon=bad)
    with pytest.raises(TypeError, match="horizon must be an integer"):
        ProbabilisticController.for_arena(arena, horizon=True)
    for tolerance in (math.nan, math.inf, 0.0, -1e-9, 1.0):
        with pytest.raises(ValueError, match="tolerance must be"):
            ProbabilisticController.for_arena(arena, horizon=math.inf, tolerance=tolerance)
    for sweeps in (0, -5, 2**31):
        with pytest.raises(ValueError, match="max_sweeps must be"):
            ProbabilisticController.for_arena(arena, horizon=math.inf, max_sweeps=sweeps)
    with pytest.raises(TypeError, match="max_sweeps must be an integer"):
        ProbabilisticController.for_arena(arena, horizon=math.inf, max_sweeps=1e6)
    model, spec = SafetyModel(arena.successors()), SafetySpec.from_arena(arena)
    with pytest.raises(ValueError, match="tolerance must be"):  # checked before the tables
        ProbabilisticController(model, spec, np.ones((2, 2, 2)), horizon=math.inf, tolerance=math.nan)
    assert ProbabilisticController.for_arena(arena, horizon=np.float64("inf")).value_horizon == math.inf
    assert ProbabilisticController.for_arena(arena, horizon=np.int64(7)).value_horizon == 7


# ---------------------------------------------------------------------------
# the exact oracle


def _oracle_finite(succ, probs, hazard, horizon: int) -> list[list[Fraction]]:
    S, A, B = succ.shape
    w = [Fraction(1)] * S
    q = [[Fraction(0)] * A for _ in range(S)]
    for _ in range(horizon):
        q = [
            [
                sum(
                    (
                        probs[s][a][k] * (0 if hazard[succ[s, a, k]] else w[succ[s, a, k]])
                        for k in range(B)
                        if succ[s, a, k] >= 0
                    ),
                    Fraction(0),
                )
                for a in range(A)
            ]
            for s in range(S)
        ]
        w = [max(row) for row in q]
    return q


def _solve(matrix: list[list[Fraction]], rhs: list[Fraction]) -> list[Fraction]:
    n = len(rhs)
    m = [row[:] + [r] for row, r in zip(matrix, rhs)]
    for col in range(n):
        pivot = next(r for r in range(col, n) if m[r][col] != 0)
        m[col], m[pivot] = m[pivot], m[col]
        for r in range(n):
            if r != col and m[r][col] != 0:
                f = m[r][col] / m[col][col]
                m[r] = [x - f * y for x, y in zip(m[r], m[col])]
    return [m[i][n] / m[i][i] for i in range(n)]


def _oracle_unbounded(succ, probs, hazard) -> list[list[Fraction]]:
    S, A, B = succ.shape
    nexts = [[[int(x) for x in succ[s, a] if x >= 0] for a in range(A)] for s in range(S)]
    sure = set(range(S))
    while True:  # the greatest set with an action whose every successor is in it and not a hazard
        keep = {
            s
            for s in sure
            if any(nexts[s][a] and all(x in sure and not hazard[x] for x in nexts[s][a]) for a in range(A))
        }
        if keep == sure:
            break
        sure = keep
    best = [Fraction(1) if s in sure else Fraction(0) for s in range(S)]
    for policy in itertools.product(range(A), repeat=S):
        # states that reach `sure` under the policy, through non-hazard successors
        reach = set(sure)
        grew = True
        while grew:
            grew = False
            for s in range(S):
                if s not in reach and any(x in reach and not hazard[x] for x in nexts[s][policy[s]]):
                    reach.add(s)
                    grew = True
        open_ = [s for s in range(S) if s in reach and s not in sure]
        if not open_:
            continue
        index = {s: i for i, s in enumerate(open_)}
        matrix = [[Fraction(int(i == j)) for j in range(len(open_))] for i in range(len(open_))]
        rhs = [Fraction(0)] * len(open_)
        for s in open_:
            a = policy[s]
            for k in range(B):
                x = succ[s, a, k]
                if x < 0 or hazard[x]:
                    continue
                if x in sure:
                    rhs[index[s]] += probs[s][a][k]
                elif x in index:
                    matrix[index[s]][index[x]] -= probs[s][a][k]
        for s, v in zip(open_, _solve(matrix, rhs)):
            best[s] = max(best[s], v)
    return [
        [
            sum(
                (
                    probs[s][a][k] * (0 if hazard[succ[s, a, k]] else best[succ[s, a, k]])
                    for k in range(B)
                    if succ[s, a, k] >= 0
                ),
                Fraction(0),
            )
            for a in range(A)
        ]
        for s in range(S)
    ]


@st.composite
def dyadic_mdps(draw):
    S = draw(st.integers(2, 5))
    A = draw(st.integers(1, 2))
    B = draw(st.integers(1, 3))
    succ = np.full((S, A, B), -1, dtype=np.int64)
    counts = np.zeros((S, A, B), dtype=np.int64)
    for s in range(S):
        for a in range(A):
            targets = draw(st.lists(st.integers(0, S - 1), min_size=1, max_size=B, unique=True))
            # the first successors get small or large dyadic weights (2^-45 is a near-zero hazard), the last the rest
            weights = [draw(st.sampled_from([1, 2, 3, 2**10, 2**30, 2**43])) for _ in targets[1:]]
            weights.insert(0, DENOM - sum(weights))
            succ[s, a, : len(targets)] = targets
            counts[s, a, : len(targets)] = weights
    hazard = np.array(draw(st.lists(st.booleans(), min_size=S, max_size=S)))
    return succ, counts, hazard


def _fractions(counts) -> list:
    S, A, B = counts.shape
    return [[[Fraction(int(counts[s, a, k]), DENOM) for k in range(B)] for a in range(A)] for s in range(S)]


@settings(max_examples=120, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(mdp=dyadic_mdps(), horizon=st.sampled_from([1, 2, 5, 40, math.inf]))
def test_no_value_is_above_the_exact_rational_value(mdp, horizon) -> None:
    """0 ulps above the truth (finite H and H = ∞); below it by at most 64 ulps of 1 per step (finite) or the gap (∞)."""
    succ, counts, hazard = mdp
    probs = counts / DENOM
    assert (probs.sum(axis=2) == 1.0).all() and all(
        Fraction(x) == Fraction(int(c), DENOM) for x, c in zip(probs.ravel(), counts.ravel())
    )
    ctrl = ProbabilisticController(
        SafetyModel(succ), SafetySpec.static(~hazard), probs, horizon=horizon, tolerance=1e-12
    )
    exact = _fractions(counts)
    truth = (
        _oracle_unbounded(succ, exact, hazard) if math.isinf(horizon) else _oracle_finite(succ, exact, hazard, horizon)
    )
    slack = Fraction(ctrl.value_gap) + Fraction(1, 2**50) if math.isinf(horizon) else Fraction(64 * horizon, 2**53)
    values = ctrl.action_values()
    for s in range(succ.shape[0]):
        for a in range(succ.shape[1]):
            got = Fraction(float(values[s, a]))
            assert got <= truth[s][a], f"value({s}, {a}) = {float(got)!r} above the truth {float(truth[s][a])!r}"
            assert truth[s][a] - got <= slack, f"value({s}, {a}) = {float(got)!r}, truth {float(truth[s][a])!r}"
