"""The risk-budget controller's guarantee, step by step, against exact rational arithmetic.

The episode bound P(ever a hazard) <= p rests on one inequality per step:
whatever allowed action is taken, the budgets passed to the successors keep
Σ_{s' not a hazard} P(s') c(s') >= c, c the safety still required (the
remaining risk budget is 1 - c). The oracle here is ``fractions.Fraction``
over the float probabilities, each row divided by its exact sum (the row as
a distribution), not the controller's rounding. Also: the
budget stays in [least risk, 1] (never negative), some action is allowed at
every reachable (state, budget), least risks are never below the exact ones
(finite H, an exact recursion), and on deterministic worlds a zero budget
allows exactly the exact controller's C_t.
"""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest
from gymnasium.envs.toy_text.frozen_lake import generate_random_map
from hypothesis import given, settings
from hypothesis import strategies as st

from shieldgame import PreconditionError, SafetyController, SafetyModel, SafetySpec
from shieldgame.arenas import make
from shieldgame.arenas.base import transition_probabilities
from shieldgame.arenas.toy_text import ToyTextArena
from shieldgame.risk_budget import InfeasibleBudget, RiskBudgetController
from shieldgame.risk_values import ceil_complement


def _lake(size: int, seed: int) -> ToyTextArena:
    return ToyTextArena("FrozenLake-v1", desc=generate_random_map(size=size, p=0.8, seed=seed), is_slippery=True)


def _check_step(ctrl: RiskBudgetController, probs: np.ndarray, state: int, action: int, t: int, memory: tuple) -> None:
    """Every successor's budget in [0, w(s')] and the exact expectation at least the required c."""
    c, h = memory
    succ = ctrl.model.successors[state, action]
    row = [Fraction(float(p)) for p in probs[state, action]]
    total = sum(row, Fraction(0))  # the row as a distribution: a float row need not add up to exactly 1
    expected = Fraction(0)
    for k, s2 in enumerate(succ.tolist()):
        if s2 < 0:
            continue
        c2, h2 = ctrl.advance(memory, state, action, s2, t)
        assert h2 == (h - 1 if h > 0 else h)
        assert 0.0 <= c2 <= 1.0 and ctrl.risk((c2, h2)) >= 0.0
        if ctrl._hazards[min(t + 1, ctrl.horizon), s2]:
            continue  # the episode ends in the hazard: its share of the budget is spent
        assert ctrl.risk((c2, h2)) >= ctrl.least_risk(s2, t + 1, h2 if h2 >= 0 else None)
        expected += row[k] / total * Fraction(c2)
    if h != 0:
        assert expected >= Fraction(c), (state, action, memory)


@settings(max_examples=40)
@given(
    size=st.integers(3, 5),
    seed=st.integers(0, 10**6),
    horizon=st.sampled_from([math.inf, 1, 3, 8]),
    share=st.floats(0.0, 1.0),
    walk=st.integers(0, 2**32 - 1),
    riskiest=st.booleans(),
)
def test_every_step_keeps_the_budget_exactly(
    size: int, seed: int, horizon: float, share: float, walk: int, riskiest: bool
) -> None:
    arena = _lake(size, seed)
    least = RiskBudgetController.for_arena(arena, 1.0, horizon).least_risk(0)
    p = min(1.0, least + share * (1.0 - least))
    ctrl = RiskBudgetController.for_arena(arena, p, horizon)
    _, probs = transition_probabilities(arena)
    rng = np.random.default_rng(walk)
    state, t, memory = 0, 0, ctrl.initial_memory(0)
    # the budget starts at p, rounded toward safety (1 - c <= p) by at most one float
    assert 1 - Fraction(memory[0]) <= Fraction(p) and memory[0] <= math.nextafter(1 - p, math.inf)
    for _ in range(30):
        allowed = np.flatnonzero(ctrl.allowed(state, t, memory))
        assert len(allowed), (state, t, memory)  # a feasible budget always leaves an action
        values = ctrl.action_values(state, t, memory)
        action = int(allowed[np.argmin(values[allowed])] if riskiest else rng.choice(allowed))
        assert ctrl.a_safe(state, action, t, memory) == action
        _check_step(ctrl, probs, state, action, t, memory)
        succ = ctrl.model.successors[state, action]
        k = rng.choice(
            len(succ[succ >= 0]), p=probs[state, action, : len(succ[succ >= 0])] / probs[state, action].sum()
        )
        nxt = int(succ[k])
        memory = ctrl.advance(memory, state, action, nxt, t)
        state, t = nxt, t + 1
        if ctrl._hazards[0, state] or arena.goal_mask[state]:
            break


@settings(max_examples=10)
@given(
    share=st.floats(0.0, 1.0),
    walk=st.integers(0, 2**32 - 1),
    riskiest=st.booleans(),
    start=st.sampled_from([36, 24, 13]),
)
def test_slippery_cliff_walking_keeps_the_budget_exactly(share: float, walk: int, riskiest: bool, start: int) -> None:
    """Hazard transitions (the cliff fall) as well as hazard states: every step's inequality, exactly."""
    arena = ToyTextArena("CliffWalking-v1", is_slippery=True)
    least = RiskBudgetController.for_arena(arena, 1.0).least_risk(start)
    ctrl = RiskBudgetController.for_arena(arena, min(1.0, least + share * (1.0 - least)))
    _, probs = transition_probabilities(arena)
    rng = np.random.default_rng(walk)
    state, t, memory = start, 0, ctrl.initial_memory(start)
    for _ in range(25):
        allowed = np.flatnonzero(ctrl.allowed(state, t, memory))
        assert len(allowed)
        values = ctrl.action_values(state, t, memory)
        action = int(allowed[np.argmin(values[allowed])] if riskiest else rng.choice(allowed))
        _check_step(ctrl, probs, state, action, t, memory)
        succ = ctrl.model.successors[state, action]
        live = succ[succ >= 0]
        nxt = int(live[rng.choice(len(live), p=probs[state, action, : len(live)] / probs[state, action].sum())])
        memory = ctrl.advance(memory, state, action, nxt, t)
        state, t = nxt, t + 1
        if ctrl.model.hazard_transitions[state].all() or arena.goal_mask[state]:
            break


def _exact_risks(ctrl: RiskBudgetController, probs: np.ndarray, steps: int) -> list[Fraction]:
    """1 - max over strategies of P(no hazard in ``steps`` transitions), by the exact recursion (static world)."""
    model, hazard, goal = ctrl.model, ctrl._hazards[0], ctrl.goal
    value = [Fraction(1)] * model.n_states
    for _ in range(steps):
        new = []
        for s in range(model.n_states):
            if goal[s]:
                new.append(Fraction(1))
                continue
            best = Fraction(0)
            for a in range(model.n_actions):
                if not model.enabled_table[s, a] or model.hazard_transitions[s, a]:
                    continue
                total = sum(
                    (
                        Fraction(float(probs[s, a, k])) * value[s2]
                        for k, s2 in enumerate(model.successors[s, a].tolist())
                        if s2 >= 0 and not hazard[s2]
                    ),
                    Fraction(0),
                )
                best = max(best, total)
            new.append(best)
        value = new
    return [1 - v for v in value]


@settings(max_examples=15)
@given(size=st.integers(3, 4), seed=st.integers(0, 10**6), steps=st.integers(1, 6))
def test_least_risks_are_never_below_the_exact_ones(size: int, seed: int, steps: int) -> None:
    arena = _lake(size, seed)
    ctrl = RiskBudgetController.for_arena(arena, 1.0, steps)
    _, probs = transition_probabilities(arena)
    exact = _exact_risks(ctrl, probs, steps)
    for s, risk in enumerate(ctrl.least_risks()):
        assert Fraction(float(risk)) >= exact[s]
        assert float(risk) - float(exact[s]) <= 64 * steps * 2.0**-53  # and close: outward rounding only


def test_ceil_complement_is_the_smallest_float_above_one_minus_x() -> None:
    rng = np.random.default_rng(0)
    xs = np.concatenate([rng.random(2000), rng.random(200) * 1e-12, [0.0, 1.0, 0.5, 2.0**-60, 1 - 2.0**-53]])
    for x, r in zip(xs.tolist(), ceil_complement(xs).tolist()):
        exact = 1 - Fraction(x)
        assert Fraction(r) >= exact and Fraction(math.nextafter(r, -math.inf)) < exact


def test_the_counterexample_has_risk_one_and_refuses_any_budget_below() -> None:
    """State 0 stays with probability 1 - 5e-14 and enters the hazard otherwise: it surely does, eventually."""
    succ = np.array([[[0, 1]], [[1, -1]]])
    probs = np.array([[[1 - 5e-14, 5e-14]], [[1.0, 0.0]]])
    model, spec = SafetyModel(succ), SafetySpec.static(np.array([True, False]))
    assert RiskBudgetController(model, spec, probs, risk_budget=1.0).least_risk(0) == 1.0
    with pytest.raises(InfeasibleBudget, match="least achievable risk") as refused:
        RiskBudgetController(model, spec, probs, risk_budget=0.99, starts=[0])
    assert refused.value.least_risks == {0: 1.0} and isinstance(refused.value, PreconditionError)


@pytest.mark.parametrize("name", ["paper-obstacle", "paper-gate"])
def test_a_zero_budget_on_a_deterministic_world_is_the_exact_controller(name: str) -> None:
    arena = make(name, phase="test")
    exact = SafetyController.for_arena(arena)
    ctrl = RiskBudgetController.for_arena(arena, 0.0)
    for t in range(exact.horizon + 2):
        for s in np.flatnonzero(exact.domain(t)).tolist():
            assert ctrl.allowed(s, t, (1.0, -1)).tolist() == exact.allowed(s, t).tolist(), (s, t)


def test_an_infeasible_budget_is_refused_by_an_exception_naming_the_least_risk() -> None:
    arena = _lake(8, 2)
    least = RiskBudgetController.for_arena(arena, 1.0).least_risk(0)
    assert 0.0 < least < 1.0
    with pytest.raises(InfeasibleBudget, match=r"state 0: 0\.209") as refused:
        RiskBudgetController.for_arena(arena, least / 2)
    assert refused.value.least_risks[0] == least
    RiskBudgetController.for_arena(arena, least)  # exactly the least risk is feasible
    for bad in (-0.1, 1.5, float("nan")):
        with pytest.raises(ValueError, match="risk_budget"):
            RiskBudgetController.for_arena(arena, bad)
    with pytest.raises(TypeError, match="risk_budget"):
        RiskBudgetController.for_arena(arena, "0.1")
