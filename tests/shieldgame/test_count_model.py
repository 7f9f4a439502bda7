"""The learned-model variant: counts over F, Hoeffding intervals, worst-case values of the interval MDP."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shieldgame import ProbabilisticController, SafetyController, SafetyModel, SafetySpec
from shieldgame.arenas.toy_text import ToyTextArena
from shieldgame.count_model import CountModel
from shieldgame.protocol import Outcome


def _lake(**kwargs) -> ToyTextArena:
    return ToyTextArena("FrozenLake-v1", map_name="8x8", is_slippery=True, **kwargs)


def test_counts_follow_the_real_env() -> None:
    arena = ToyTextArena("FrozenLake-v1", is_slippery=True)
    counts = CountModel.for_arena(arena)
    for seed in range(300):
        arena.reset(seed=seed, options={"start": 6})
        nxt = arena.step(1)[0]
        counts.observe(
            Outcome(
                state=6,
                proposed=1,
                applied=1,
                reward=0.0,
                next_state=nxt,
                terminated=False,
                truncated=False,
                t=0,
                info={},
            )
        )
    assert counts.visits[6, 1] == 300 and counts.visits.sum() == 300
    succ = counts.successors[6, 1]
    freq = {int(x): c / 300 for x, c in zip(succ, counts.counts[6, 1]) if x >= 0}
    assert set(freq) == {5, 7, 10}
    assert all(abs(f - 1 / 3) < 0.1 for f in freq.values())


def test_a_transition_outside_F_is_refused() -> None:
    counts = CountModel.for_arena(ToyTextArena("FrozenLake-v1", is_slippery=True))
    with pytest.raises(ValueError, match=r"\(0, 0\) -> 15 is not in F\(s, a\) = \[0, 4\]"):
        counts.record(0, 0, 15)
    with pytest.raises(ValueError, match="state"):
        counts.record(99, 0, 0)


def test_hoeffding_intervals() -> None:
    counts = CountModel(np.array([[[0, 1, 2]], [[1, -1, -1]], [[2, -1, -1]]]))
    lower, upper = counts.intervals(0.95)
    np.testing.assert_array_equal(lower[0, 0], [0, 0, 0])  # unvisited: [0, 1]
    np.testing.assert_array_equal(upper[0, 0], [1, 1, 1])
    counts.counts[0, 0] = [50, 30, 20]
    lower, upper = counts.intervals(0.95)
    eps = math.sqrt(math.log(2 * 3 / 0.05) / (2 * 100))
    np.testing.assert_allclose(lower[0, 0], np.clip([0.5 - eps, 0.3 - eps, 0.2 - eps], 0, 1))
    np.testing.assert_allclose(upper[0, 0], [0.5 + eps, 0.3 + eps, 0.2 + eps])
    assert (lower[:, :, 1:][counts.successors[:, :, 1:] < 0] == 0).all()
    with pytest.raises(ValueError, match="confidence"):
        counts.intervals(1.0)


def test_the_intervals_cover_P_as_often_as_promised() -> None:
    """Per pair, all of its true probabilities lie in their intervals with probability >= 95% (seeded)."""
    arena = _lake()
    _, probs = arena.transition_probabilities()
    rng = np.random.default_rng(11)
    covered = trials = 0
    for _ in range(40):
        counts = CountModel.for_arena(arena)
        counts.sample(probs, 30, rng)
        lower, upper = counts.intervals(0.95)
        ok = ((lower <= probs + 1e-12) & (probs <= upper + 1e-12)).all(axis=2)
        covered += int(ok.sum())
        trials += ok.size
    assert covered / trials >= 0.95


def test_no_samples_is_the_adversarial_reading_of_F() -> None:
    """With no counts every interval is [0, 1]: value 1 exactly where the exact controller allows, else 0."""
    arena = _lake()
    learned = ProbabilisticController.from_counts(arena, CountModel.for_arena(arena), delta=1.0, horizon=math.inf)
    exact = SafetyController.for_arena(arena, fallback=arena.fallback_action)
    np.testing.assert_array_equal(learned.action_values() == 1.0, exact.allowed_table(0))
    assert set(np.unique(learned.action_values())) <= {0.0, 1.0}


def test_the_interval_worst_case_by_hand() -> None:
    # 0 --a0--> {1 (safe forever), 2 (hazard)} with p(1) in [0.6, 0.9], p(2) in [0.1, 0.4]
    succ = np.array([[[1, 2]], [[1, -1]], [[2, -1]]])
    spec = SafetySpec.static(np.array([True, True, False]))
    lower = np.array([[[0.6, 0.1]], [[1.0, 0.0]], [[1.0, 0.0]]])
    upper = np.array([[[0.9, 0.4]], [[1.0, 0.0]], [[1.0, 0.0]]])
    ctrl = ProbabilisticController(SafetyModel(succ), spec, lower=lower, upper=upper, horizon=3)
    assert ctrl.action_values()[0, 0] == pytest.approx(0.6)


def test_learned_values_are_below_the_true_ones_when_the_intervals_hold() -> None:
    arena = _lake()
    model, spec = SafetyModel.from_arena(arena), SafetySpec.from_arena(arena)
    _, probs = arena.transition_probabilities()
    present = model.successors >= 0
    for eps in (0.0, 0.01, 0.1):
        lower = np.where(present, np.clip(probs - eps, 0, 1), 0.0)
        upper = np.where(present, np.clip(probs + eps, 0, 1), 0.0)
        for h in (5, math.inf):
            true = ProbabilisticController(model, spec, probs, horizon=h, goal=arena.goal_mask).action_values()
            worst = ProbabilisticController(
                model, spec, lower=lower, upper=upper, horizon=h, goal=arena.goal_mask
            ).action_values()
            assert (worst <= true + 1e-12).all()
            if eps == 0.0:
                np.testing.assert_allclose(worst, true, atol=1e-12)


def test_more_samples_approach_the_true_values() -> None:
    arena = _lake()
    _, probs = arena.transition_probabilities()
    true = ProbabilisticController.for_arena(arena, horizon=10).action_values()
    counts = CountModel.for_arena(arena)
    rng = np.random.default_rng(5)
    gaps, have = [], 0
    for n in (10, 100, 1000, 10_000):
        counts.sample(probs, n - have, rng)
        have = n
        learned = ProbabilisticController.from_counts(arena, counts, horizon=10).action_values()
        assert (learned <= true + 1e-12).all()
        gaps.append(float((true - learned).max()))
    assert gaps == sorted(gaps, reverse=True) and gaps[-1] < 0.2


def test_from_counts_checks_its_input() -> None:
    arena = _lake()
    with pytest.raises(TypeError, match="counts must be a CountModel"):
        ProbabilisticController.from_counts(arena, np.zeros(3))
    other = CountModel.for_arena(ToyTextArena("FrozenLake-v1", is_slippery=True))
    with pytest.raises(ValueError, match="another successor table"):
        ProbabilisticController.from_counts(arena, other)


@pytest.mark.parametrize(
    ("bad", "message"),
    [
        (lambda c: c.__setitem__((0, 0, 0), -1), "counts must be >= 0, got -1"),
        (lambda c: c.__setitem__((0, 0, 0), 2**62), "counts must be <= 2147483647, got 4611686018427387904"),
        (lambda c: c.__setitem__((0, 0, slice(0, 2)), 2**31 - 1), "more than 2147483647"),
        (lambda c: c.__setitem__((0, 0, 2), 1), "0 where the successor table has no successor"),
    ],
)
def test_mutated_counts_are_refused(bad, message: str) -> None:
    arena = ToyTextArena("FrozenLake-v1", is_slippery=True)
    counts = CountModel.for_arena(arena)
    counts.counts[0, 0, :2] = 5  # pair (0, 0) has two successors (0, 4)
    bad(counts.counts)
    for build in (
        lambda: counts.intervals(),
        lambda: counts.simultaneous_intervals(),
        lambda: ProbabilisticController.from_counts(arena, counts),
    ):
        with pytest.raises(ValueError, match=message):
            build()


def test_counts_replaced_by_a_float_or_overflowing_table_are_refused() -> None:
    arena = ToyTextArena("FrozenLake-v1", is_slippery=True)
    counts = CountModel.for_arena(arena)
    counts.counts = np.full(counts.successors.shape, np.nan)
    with pytest.raises(ValueError, match="counts must be an integer array"):
        ProbabilisticController.from_counts(arena, counts)
    counts.counts = np.zeros(counts.successors.shape, dtype=np.uint64)
    counts.counts[0, 0, 0] = 2**64 - 1  # -1 once cast to int64
    with pytest.raises(ValueError, match="counts must be <="):
        ProbabilisticController.from_counts(arena, counts)
    counts.counts = [[0]]
    with pytest.raises(ValueError, match="counts must be an integer array"):
        counts.intervals()
    with pytest.raises(ValueError, match="n must be <="):
        CountModel.for_arena(arena).sample(np.zeros(counts.successors.shape), 2**31, np.random.default_rng(0))


def test_simultaneous_intervals_by_hand_and_their_keyword() -> None:
    counts = CountModel(np.array([[[0, 1, 2]], [[1, -1, -1]], [[2, -1, -1]]]))
    counts.counts[0, 0] = [50, 30, 20]
    lower, upper = counts.simultaneous_intervals(0.95)
    # N = 1 pair with two or more successors, m = 3, n = 100
    eps = math.sqrt(math.log(2 * 3 * 1 * math.pi**2 * 100**2 / (6 * 0.05)) / (2 * 100))
    np.testing.assert_allclose(upper[0, 0], [0.5 + eps, 0.3 + eps, 0.2 + eps])
    np.testing.assert_allclose(lower[0, 0], np.clip([0.5 - eps, 0.3 - eps, 0.2 - eps], 0, 1))
    per_pair = counts.intervals(0.95)[1][0, 0]
    assert (upper[0, 0] > per_pair).all()
    arena = _lake()
    learned = CountModel.for_arena(arena)
    learned.sample(arena.transition_probabilities()[1], 50, np.random.default_rng(0))
    ctrl = ProbabilisticController.from_counts(arena, learned, simultaneous_confidence=0.9, horizon=5)
    assert ctrl.simultaneous and ctrl.confidence == 0.9
    plain = ProbabilisticController.from_counts(arena, learned, horizon=5)
    assert not plain.simultaneous and plain.confidence == 0.95
    assert (ctrl.action_values() <= plain.action_values()).all()
    with pytest.raises(ValueError, match="not both"):
        ProbabilisticController.from_counts(arena, learned, confidence=0.9, simultaneous_confidence=0.9)
    with pytest.raises(ValueError, match="confidence"):
        ProbabilisticController.from_counts(arena, learned, simultaneous_confidence=1.0)


def _binomial_upper(n: int, p: float, level: float = 0.999) -> int:
    """The smallest k with P(Binomial(n, p) <= k) >= level."""
    cdf, k = 0.0, 0
    while True:
        cdf += math.comb(n, k) * p**k * (1 - p) ** (n - k)
        if cdf >= level:
            return k
        k += 1


def test_simultaneous_values_are_lower_bounds_in_all_but_alpha_of_the_runs() -> None:
    """Every learned value of a run at most the true one (H = 10 and H = inf), in >= 1 - alpha of the runs (seeded)."""
    arena = ToyTextArena("FrozenLake-v1", is_slippery=True)
    _, probs = arena.transition_probabilities()
    alpha, runs = 0.2, 30
    # the sound values of the true P, raised by their certified gap: at least the truth
    truth = {}
    for h in (10, math.inf):
        exact = ProbabilisticController.for_arena(arena, horizon=h)
        truth[h] = exact.action_values() + exact.value_gap
    for n in (5, 200):
        failures = 0
        rng = np.random.default_rng(1000 + n)
        for _ in range(runs):
            counts = CountModel.for_arena(arena)
            counts.sample(probs, n, rng)
            lower, upper = counts.simultaneous_intervals(1 - alpha)
            covered = bool(((lower <= probs) & (probs <= upper)).all())
            below = all(
                (
                    ProbabilisticController.from_counts(
                        arena, counts, horizon=h, simultaneous_confidence=1 - alpha
                    ).action_values()
                    <= truth[h]
                ).all()
                for h in truth
            )
            assert below or not covered  # covered intervals imply lower bounds
            failures += not below
        assert failures <= _binomial_upper(runs, alpha), f"n={n}: {failures} of {runs} runs had a value above the truth"


def test_a_learned_model_with_few_samples_is_certified_at_H_inf() -> None:
    """Wide intervals (5 and 20 samples a pair): the H = inf values are certified and below the true ones."""
    arena = _lake()
    _, probs = arena.transition_probabilities()
    exact = ProbabilisticController.for_arena(arena, horizon=math.inf)
    for n, seed in ((5, 0), (20, 1)):
        counts = CountModel.for_arena(arena)
        counts.sample(probs, n, np.random.default_rng(seed))
        learned = ProbabilisticController.from_counts(arena, counts, horizon=math.inf, simultaneous_confidence=0.95)
        assert learned.value_gap <= 1e-10 + 1e-15
        assert (learned.action_values() <= exact.action_values() + exact.value_gap).all()
