"""The probabilistic controller's values against Storm, and its per-decision guarantee by simulation.

Storm: random slippery FrozenLake maps (gymnasium's ``generate_random_map``)
become PRISM MDPs with P's own probabilities as exact rationals (gymnasium's
slip probabilities are thirds), and Storm's exact engine gives the state
values. Storm's parser has no bounded ``G``, so the bounded property is its
complement, ``Pmax=? [G<=H !"unsafe"] = 1 - Pmin=? [F<=H "unsafe"]``; the
unbounded one is ``Pmax=? [G !"unsafe"]``. The controller's max_a value(s, a)
must agree within 1e-9 at every state that is not a hole (Storm's value of a
hole is 0: it is unsafe at step 0, while value(s, a) looks at the transitions
from s).
"""

from __future__ import annotations

import json
import math
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from shieldgame import ProbabilisticController
from shieldgame.arenas.base import transition_probabilities
from shieldgame.arenas.toy_text import ToyTextArena


def _random_lake(size: int, p: float, seed: int) -> ToyTextArena:
    from gymnasium.envs.toy_text.frozen_lake import generate_random_map

    return ToyTextArena("FrozenLake-v1", desc=generate_random_map(size=size, p=p, seed=seed), is_slippery=True)


def prism_program(arena: ToyTextArena) -> str:
    succ, probs = transition_probabilities(arena)
    S, A, _ = succ.shape
    lines = ["mdp", "", "module lake", f"  s : [0..{S - 1}];"]
    for s in range(S):
        for a in range(A):
            branches = []
            for x, p in zip(succ[s, a], probs[s, a]):
                if x >= 0:
                    q = Fraction(float(p)).limit_denominator(1000)
                    assert abs(float(q) - p) < 1e-12
                    branches.append(f"{q.numerator}/{q.denominator}:(s'={x})")
            lines.append(f"  [] s={s} -> {' + '.join(branches)};  // a={a}")
    lines += ["endmodule", "", "init true endinit", ""]
    holes = np.flatnonzero(arena.hazards(0))
    lines.append('label "unsafe" = ' + (" | ".join(f"s={h}" for h in holes) if holes.size else "false") + ";")
    return "\n".join(lines) + "\n"


def storm_values(arena: ToyTextArena, formula: str, tmp_path, exact: bool = False) -> np.ndarray:
    """Storm's exact-engine value of every state (floats, or Fractions with ``exact``)."""
    return storm_program_values(prism_program(arena), arena.n_states, formula, tmp_path, exact)


def storm_program_values(text: str, n_states: int, formula: str, tmp_path, exact: bool = False) -> np.ndarray:
    stormpy = pytest.importorskip("stormpy")
    path = tmp_path / "lake.prism"
    path.write_text(text)
    program = stormpy.parse_prism_program(str(path))
    prop = stormpy.parse_properties(formula, program)[0]
    options = stormpy.BuilderOptions([prop.get_raw_formula()])
    options.set_build_state_valuations()
    model = stormpy.build_model[stormpy.Rational](program, options=options)  # Storm's exact engine
    result = stormpy.model_checking(model, prop).get_value_vector()
    out = np.full(n_states, None, dtype=object)
    for i in range(model.nr_states):
        s = int(json.loads(str(model.state_valuations.to_json(i)))["s"])
        out[s] = Fraction(str(result[i])) if exact else float(result[i])
    assert not any(x is None for x in out), "every state is initial"
    return out if exact else out.astype(np.float64)


@settings(
    max_examples=12,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(
    size=st.integers(3, 6),
    p=st.sampled_from([0.6, 0.7, 0.8, 0.9]),
    seed=st.integers(0, 10_000),
    horizon=st.integers(1, 12),
)
def test_values_match_storm(size: int, p: float, seed: int, horizon: int, tmp_path) -> None:
    arena = _random_lake(size, p, seed)
    safe = ~arena.hazards(0)
    bounded = ProbabilisticController.for_arena(arena, horizon=horizon).action_values().max(axis=1)
    storm_bounded = 1.0 - storm_values(arena, f'Pmin=? [ F<={horizon} "unsafe" ]', tmp_path)
    np.testing.assert_allclose(bounded[safe], storm_bounded[safe], rtol=0, atol=1e-9)
    unbounded = ProbabilisticController.for_arena(arena, horizon=math.inf).action_values().max(axis=1)
    storm_unbounded = storm_values(arena, 'Pmax=? [ G !"unsafe" ]', tmp_path)
    np.testing.assert_allclose(unbounded[safe], storm_unbounded[safe], rtol=0, atol=1e-9)
    assert (storm_unbounded[~safe] == 0).all() and (storm_bounded[~safe] == 0).all()


def test_the_stock_maps_match_storm(tmp_path) -> None:
    for arena in (
        ToyTextArena("FrozenLake-v1", is_slippery=True),
        ToyTextArena("FrozenLake-v1", map_name="8x8", is_slippery=True),
    ):
        safe = ~arena.hazards(0)
        values = ProbabilisticController.for_arena(arena, horizon=math.inf).action_values().max(axis=1)
        np.testing.assert_allclose(
            values[safe], storm_values(arena, 'Pmax=? [ G !"unsafe" ]', tmp_path)[safe], rtol=0, atol=1e-9
        )
        values = ProbabilisticController.for_arena(arena, horizon=30).action_values().max(axis=1)
        storm = 1.0 - storm_values(arena, 'Pmin=? [ F<=30 "unsafe" ]', tmp_path)
        np.testing.assert_allclose(values[safe], storm[safe], rtol=0, atol=1e-9)


@settings(
    max_examples=8,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(size=st.integers(3, 6), p=st.sampled_from([0.6, 0.8]), seed=st.integers(0, 10_000))
def test_unbounded_values_are_never_above_storms_exact_ones(size: int, p: float, seed: int, tmp_path) -> None:
    """value_inf <= Storm's exact rational Pmax [G !unsafe] + 4 ulps of 1, and below it by at most the certified gap.

    Storm reads gymnasium's slip probabilities as exact thirds, the arena's
    floats are within an ulp of them (0.33333333333333337 among them), hence
    the 4 ulps; the 0-ulp check against the exact value of the floats
    themselves is tests/shieldgame/test_sound_values.py's.
    """
    arena = _random_lake(size, p, seed)
    ctrl = ProbabilisticController.for_arena(arena, horizon=math.inf)
    values = ctrl.action_values().max(axis=1)
    storm = storm_values(arena, 'Pmax=? [ G !"unsafe" ]', tmp_path, exact=True)
    for s in np.flatnonzero(~arena.hazards(0)):
        got = Fraction(float(values[s]))
        assert got <= storm[s] + Fraction(4, 2**53), f"state {s}: {float(got)!r} above Storm's {storm[s]}"
        assert storm[s] - got <= Fraction(ctrl.value_gap) + Fraction(1, 2**50)


def test_the_counterexample_against_storm(tmp_path) -> None:
    """A hazard probability of 5e-14 a step: Storm's exact value is 0, and so is the controller's."""
    from shieldgame import SafetyModel, SafetySpec

    text = (
        "mdp\n\nmodule m\n  s : [0..1];\n  [] s=0 -> 99999999999995/100000000000000:(s'=0) + "
        "5/100000000000000:(s'=1);\n  [] s=1 -> 1:(s'=1);\nendmodule\n\ninit true endinit\n\nlabel \"unsafe\" = s=1;\n"
    )
    storm = storm_program_values(text, 2, 'Pmax=? [ G !"unsafe" ]', tmp_path, exact=True)
    assert storm[0] == 0
    ctrl = ProbabilisticController(
        SafetyModel(np.array([[[0, 1]], [[1, -1]]])),
        SafetySpec.static(np.array([True, False])),
        np.array([[[1 - 5e-14, 5e-14]], [[1.0, 0.0]]]),
        horizon=math.inf,
        delta=0.99,
    )
    assert ctrl.value(0, 0) == 0.0


# ---------------------------------------------------------------------------
# the per-decision guarantee, by simulation in the real gymnasium env


def _binomial_interval(n: int, p: float, level: float = 0.99) -> tuple[int, int]:
    """The central ``level`` acceptance region [lo, hi] of a Binomial(n, p) count (exact, by the pmf)."""
    if p <= 0.0 or p >= 1.0:
        return (0, 0) if p <= 0.0 else (n, n)

    def log_pmf(k: int) -> float:
        return (
            math.lgamma(n + 1)
            - math.lgamma(k + 1)
            - math.lgamma(n - k + 1)
            + k * math.log(p)
            + (n - k) * math.log1p(-p)
        )

    pmf = [math.exp(log_pmf(k)) for k in range(n + 1)]
    tail = (1 - level) / 2
    cdf, lo = 0.0, 0
    for k in range(n + 1):
        cdf += pmf[k]
        if cdf > tail:
            lo = k
            break
    cdf, hi = 0.0, n
    for k in range(n, -1, -1):
        cdf += pmf[k]
        if cdf > tail:
            hi = k
            break
    return lo, hi


def test_the_per_decision_guarantee_holds_in_simulation() -> None:
    """Apply the shield's choice, then the safest strategy for H - 1 steps: hazards stay within 1 - value."""
    H, rollouts, delta = 6, 1500, 0.9
    arena = ToyTextArena("FrozenLake-v1", map_name="8x8", is_slippery=True)
    # the safest strategy with h transitions to go is the argmax of value_h
    by_h = {h: ProbabilisticController.for_arena(arena, delta=delta, horizon=h) for h in range(1, H + 1)}
    shield = by_h[H]
    rng = np.random.default_rng(7)
    states = [s for s in range(arena.n_states) if not arena.hazards(0)[s] and not arena.goal_mask[s]]
    checked = 0
    for s in rng.choice(states, size=10, replace=False):
        s = int(s)
        proposal = int(rng.integers(arena.n_actions))
        a = shield.a_safe(s, proposal, 0)
        value = shield.value(s, a, 0)
        assert value >= delta or shield.unmet_states(0)[s]
        hazards = 0
        for _ in range(rollouts):
            arena.reset(seed=int(rng.integers(2**31)), options={"start": s})
            action, left = a, H
            while True:
                _, _, terminated, _, info = arena.step(action)
                left -= 1
                if info["collision"]:
                    hazards += 1
                    break
                if terminated or left == 0:
                    break
                action = by_h[left].fallback_action(arena.state, 0)
        lo, hi = _binomial_interval(rollouts, 1.0 - value)
        assert lo <= hazards <= hi, f"state {s}, action {a}: {hazards}/{rollouts} hazards, value {value:.4f}"
        if not shield.unmet_states(0)[s]:
            checked += 1
            assert hazards <= _binomial_interval(rollouts, 1.0 - delta)[1]
    assert checked >= 3
