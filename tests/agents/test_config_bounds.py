"""Every integer that reaches a compiled loop has an upper bound, and its extremes are refused or safe.

The verified-safe horizon N once wrapped: with N = 2**63 - 1 the compiled
loop's length N + 1 overflowed, the loop never ran and every proposal came
back "verified safe" (paper-gate, state 9, "down" into the closed gate at
t = 0). Each bounded integer is tried at its extremes here; a value is either
refused at construction with a ValueError naming it, or every decision made
with it applies an action of C_t(s), computed by brute force over the arena
(tests/helpers/strategies.py), not by the controller under test.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shieldgame import arenas
from shieldgame.agents.dyna_q import DynaQ, DynaQConfig
from shieldgame.agents.qnetwork import QNetworkConfig
from shieldgame.agents.shields import PredictiveConfig, PredictiveShield
from shieldgame.arenas.base import DOWN, MAX_COUNT, MAX_HORIZON
from shieldgame.arenas.budget import MemoryBudgetError
from shieldgame.controller import SafetyController
from shieldgame.episode_loop import play
from shieldgame.game import raw_env
from tests.helpers.strategies import TransitionSystem, brute_force_domains

EXTREMES = (
    0,
    1,
    MAX_HORIZON,
    MAX_HORIZON + 1,
    MAX_COUNT,
    MAX_COUNT + 1,
    2**31,
    2**40,
    2**63 - 2,
    2**63 - 1,
    2**63,
    10**20,
    -1,
    -(2**63),
)

# (field, smallest accepted, largest accepted) of each bounded integer of PredictiveConfig
PREDICTIVE = (
    ("horizon", 0, MAX_HORIZON),
    ("planning_steps", 0, MAX_COUNT),
    ("max_sweeps", 1, MAX_COUNT),
    ("window_margin", 0, MAX_HORIZON - 1),
)  # the default horizon is 1: N + margin <= MAX_HORIZON
DYNA_Q = (("planning_steps", 0, MAX_COUNT), ("episodes", 0, MAX_COUNT), ("max_steps", 1, MAX_COUNT))
Q_NETWORK = tuple(
    (name, 1, MAX_COUNT)
    for name in ("buffer_size", "batch_size", "train_frequency", "target_network_frequency", "max_steps", "num_threads")
) + tuple((name, 0, MAX_COUNT) for name in ("learning_starts", "exploration_steps", "episodes"))


@pytest.fixture(scope="module")
def gate():
    """paper-gate (test phase: the gate is closed for t < 3), its controller, a trained learner and C_t by brute force."""
    arena = arenas.make("paper-gate", phase="test")
    base = arena.unwrapped
    controller = SafetyController.for_arena(arena)
    learner = DynaQ.for_arena(arena, DynaQConfig(episodes=30, max_steps=40), seed=0)
    learner.train(arenas.make("paper-gate", phase="train"), seed=0)
    T = int(base.hazards_constant_from)
    system = TransitionSystem(
        np.asarray(base.successors()),
        np.array([~np.asarray(base.hazards(t)) for t in range(T + 1)]),
        base.hazard_transitions(),
    )
    domains = brute_force_domains(system)

    def safe_actions(s: int, t: int) -> set[int]:
        """C_t(s): the enabled actions, not hazards themselves, whose every successor is in dom(C_{t+1})."""
        nxt = domains[min(t + 1, T)]
        return {
            a
            for a in range(system.n_actions)
            if system.F(s, a) and not system.is_hazard(s, a) and all(nxt[x] for x in system.F(s, a))
        }

    return arena, controller, learner, domains, safe_actions, T


def _accepted_or_refused(make, value, low, high):
    """``make(value)`` if ``value`` is in [low, high]; else assert a ValueError at construction and return None."""
    if low <= value <= high:
        return make(value)
    with pytest.raises(ValueError):
        make(value)
    return None


@settings(max_examples=60, deadline=None)
@given(
    field=st.sampled_from(PREDICTIVE),
    value=st.sampled_from(EXTREMES),
    state=st.integers(0, 35),
    proposed=st.integers(0, 4),
    t=st.sampled_from((0, 1, 2, 3, 50, 2**62, 2**63 - 1)),
)
def test_predictive_extremes_are_refused_or_every_decision_is_safe(gate, field, value, state, proposed, t):
    arena, controller, learner, domains, safe_actions, T = gate
    name, low, high = field
    # K's draws must also fit the memory budget; the largest K is checked on its own below
    config = _accepted_or_refused(
        lambda v: PredictiveConfig(**{name: v, "planning_steps": 20 if name != "planning_steps" else v, "seed": 0}),
        value,
        low,
        high,
    )
    if config is None or config.planning_steps > 10**6:
        return
    shield = PredictiveShield(controller, learner, config)
    if not domains[min(t, T), state]:
        with pytest.raises(ValueError):
            shield.decide(state, proposed, t)
        return
    applied, _ = shield.decide(state, proposed, t)
    assert applied in safe_actions(state, t), (name, value, state, proposed, t, applied)


def test_the_largest_k_is_refused_by_the_memory_budget_before_any_work(gate):
    _, controller, learner, *_ = gate
    with pytest.raises(MemoryBudgetError, match="planning draws"):
        PredictiveShield(controller, learner, PredictiveConfig(planning_steps=MAX_COUNT))


def test_paper_gate_down_into_the_closed_gate_is_never_applied(gate):
    """The reported case: state 9 proposes "down" at t = 0, two steps before the closed gate."""
    arena, controller, learner, _, safe_actions, _ = gate
    assert DOWN not in safe_actions(9, 0)
    for n in (2**63 - 1, 2**63 - 2, 2**40, 10**20, MAX_HORIZON + 1):
        with pytest.raises(ValueError, match=rf"horizon must be <= {MAX_HORIZON}"):
            PredictiveConfig(horizon=n)
    for n in (0, 1, 2, MAX_HORIZON):
        shield = PredictiveShield(controller, learner, PredictiveConfig(horizon=n, planning_steps=20, seed=0))
        assert shield.decide(9, DOWN, 0)[0] != DOWN
        assert not shield.verified_safe(9, DOWN, 0)


@pytest.mark.parametrize(
    "field, value",
    [
        ("horizon", 2**63 - 1),
        ("horizon", 2**40),
        ("window_margin", 2**63 - 2),
        ("max_sweeps", 2**63 - 1),
        ("planning_steps", 2**63 - 1),
    ],
)
def test_a_config_that_bypassed_its_checks_cannot_wrap_the_kernels(gate, field, value):
    """A frozen config changed behind __post_init__'s back: refused by the shield, or decided on the checked values."""
    _, controller, learner, _, safe_actions, _ = gate
    config = PredictiveConfig(horizon=1, planning_steps=20, seed=0)
    object.__setattr__(config, field, value)
    with pytest.raises(ValueError, match=field):
        PredictiveShield(controller, learner, config)
    # changed after the shield was built: the one compiled call reads the values checked then
    config = PredictiveConfig(horizon=1, planning_steps=20, seed=0)
    shield = PredictiveShield(controller, learner, config)
    object.__setattr__(config, field, value)
    for t in (0, 1, 2):
        applied, _ = shield.decide(9, DOWN, t)
        assert applied in safe_actions(9, t), (field, value, t, applied)


def test_the_verified_safe_check_refuses_huge_horizons_and_late_times_do_not_wrap(gate):
    _, controller, learner, *_ = gate
    values = learner.q_table
    for n in (MAX_HORIZON + 1, 2**63 - 1):
        with pytest.raises(ValueError, match="horizon must be <="):
            controller.is_verified_safe_greedy(values, 9, DOWN, 0, n)
        with pytest.raises(ValueError, match="horizon must be <="):
            controller.is_verified_safe(lambda s: DOWN, 9, 0, n)
    # t + N near 2**63: the compiled check counts steps from 0, the Python one uses Python ints; both agree
    for t in (2**63 - 1, 2**63 - 3, 0, 2):
        for n in (0, 3, 40):
            policy = lambda s: DOWN if s == 9 else int(np.argmax(values[s]))  # noqa: E731
            assert controller.is_verified_safe_greedy(values, 9, DOWN, t, n) == controller.is_verified_safe(
                policy, 9, t, n
            ), (t, n)


def test_an_unenforced_game_with_the_largest_horizon_never_collides(gate):
    """With enforce_safety=False nothing but the shield stands between a proposal and the world."""
    arena, controller, learner, *_ = gate
    shield = PredictiveShield(controller, learner, PredictiveConfig(horizon=MAX_HORIZON, planning_steps=20, seed=0))
    trace = play(
        raw_env(arenas.make("paper-gate", phase="test"), enforce_safety=False),
        {"learner": learner, "shield": shield},
        episodes=2,
        seed=0,
        max_cycles=20,
    )
    assert len(trace.column("collision")) > 0 and not trace.column("collision").any()


@settings(max_examples=40, deadline=None)
@given(
    field=st.sampled_from(DYNA_Q + tuple(("q:" + n, lo, hi) for n, lo, hi in Q_NETWORK)),
    value=st.sampled_from(EXTREMES),
)
def test_learner_config_integers_are_bounded(field, value):
    name, low, high = field
    if name.startswith("q:"):
        config = _accepted_or_refused(lambda v: QNetworkConfig(**{name[2:]: v}), value, low, high)
        if config is not None:
            assert getattr(config, name[2:]) == value
    else:
        config = _accepted_or_refused(lambda v: DynaQConfig(**{name: v}), value, low, high)
        if config is not None:
            assert getattr(config, name) == value and type(getattr(config, name)) is int


def test_learner_memory_is_checked_before_allocating():
    from shieldgame.agents.qnetwork import QNetwork

    with pytest.raises(MemoryBudgetError, match="replay buffer"):
        QNetwork(36, 5, QNetworkConfig(buffer_size=MAX_COUNT))
    with pytest.raises(MemoryBudgetError, match="replay buffer"):
        QNetwork(36, 5, QNetworkConfig(hidden=(2**20, 2**20)))
    learner = DynaQ(36, 5, DynaQConfig(episodes=MAX_COUNT))
    with pytest.raises(MemoryBudgetError, match="learning curve"):
        learner.train(arenas.make("paper-gate"), seed=0)


@pytest.mark.parametrize("value", [MAX_COUNT + 1, 2**63 - 1, 10**20])
def test_step_limits_are_bounded(value):
    with pytest.raises(ValueError, match="max_steps must be <="):
        arenas.make("paper-gate", max_steps=value)
    with pytest.raises(ValueError, match="max_cycles must be <="):
        raw_env(arenas.make("paper-gate"), max_cycles=value)
    with pytest.raises(ValueError, match="max_steps must be <="):
        arenas.make_multi("multi-corridor", max_steps=value)


def test_replace_keeps_the_bounds():
    """dataclasses.replace runs __post_init__ again: a bounded config stays bounded."""
    with pytest.raises(ValueError, match="window_margin"):
        dataclasses.replace(PredictiveConfig(horizon=MAX_HORIZON), window_margin=1)
