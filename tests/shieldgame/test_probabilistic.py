"""The probabilistic controller: values, thresholds, δ = 1 against the exact controller, the game and shields."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings

from shieldgame import (
    Controller,
    PreconditionError,
    ProbabilisticController,
    SafetyController,
    SafetyModel,
    SafetySpec,
    arenas,
)
from shieldgame.agents import DynaQ, DynaQConfig, FallbackShield, PredictiveConfig, PredictiveShield
from shieldgame.arenas.catalog import phases
from shieldgame.arenas.toy_text import ToyTextArena
from shieldgame.game import LEARNER, SHIELD, raw_env
from tests.helpers.strategies import arena_from_map, grid_maps

SHIPPED = [(name, phase) for name in arenas.names() for phase in phases(name)]
TOY = [
    ("FrozenLake-v1", {"is_slippery": True}),
    ("FrozenLake-v1", {"map_name": "8x8", "is_slippery": True}),
    ("FrozenLake-v1", {"map_name": "8x8", "is_slippery": False}),
    ("CliffWalking-v1", {"is_slippery": True}),
    ("CliffWalking-v1", {}),
]


def _agrees_with_exact(arena) -> None:
    exact = SafetyController.for_arena(arena)
    prob = ProbabilisticController.for_arena(arena, delta=1.0, horizon=math.inf)
    assert prob.horizon == exact.horizon
    for t in range(exact.horizon + 2):
        c = exact.allowed_table(t)
        nonempty = c.any(axis=1)
        np.testing.assert_array_equal(prob.allowed_table(t)[nonempty], c[nonempty], err_msg=f"t={t}")
        # value 1 exactly on C_t(s), below 1 elsewhere
        values = prob.action_values(t)
        np.testing.assert_array_equal((values == 1.0)[nonempty], c[nonempty])
        assert not prob.unmet_states(t)[nonempty].any()


@pytest.mark.parametrize(("name", "phase"), SHIPPED, ids=[f"{n}-{p}" for n, p in SHIPPED])
def test_delta_one_unbounded_is_the_exact_controller_on_every_shipped_grid(name: str, phase: str) -> None:
    _agrees_with_exact(arenas.make(name, phase))


@pytest.mark.parametrize(("world", "kwargs"), TOY, ids=[f"{w}-{k}" for w, k in TOY])
def test_delta_one_unbounded_is_the_exact_controller_on_toy_text(world: str, kwargs: dict) -> None:
    _agrees_with_exact(ToyTextArena(world, **kwargs))


@settings(max_examples=40, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(grid=grid_maps(max_size=7))
def test_delta_one_unbounded_is_the_exact_controller_on_random_grids(grid) -> None:
    _agrees_with_exact(arena_from_map(grid))


def test_slippery_8x8_values() -> None:
    """Values are probabilities; the holes' neighbours are worth less; more lookahead, never more value."""
    arena = ToyTextArena("FrozenLake-v1", map_name="8x8", is_slippery=True)
    short = ProbabilisticController.for_arena(arena, horizon=5).action_values()
    long = ProbabilisticController.for_arena(arena, horizon=50).action_values()
    inf = ProbabilisticController.for_arena(arena, horizon=math.inf).action_values()
    for v in (short, long, inf):
        assert ((v >= 0) & (v <= 1)).all()
    assert (long <= short + 1e-15).all() and (inf <= long + 1e-15).all()
    holes = np.flatnonzero(arena.hazards(0))
    # from a hole (absorbing), every transition is back into the hole
    assert (inf[holes] == 0).all()
    goal = np.flatnonzero(arena.goal_mask)
    assert (inf[goal] == 1).all()
    # top-left state: left pushes into the wall (surely safe), so does up
    assert inf[0, 0] == 1.0 and inf[0, 3] == 1.0


def test_a_two_state_chain_by_hand() -> None:
    """0 --a0--> {0: 0.9, 1: 0.1}, 1 is a hazard; 0 --a1--> 2 (safe forever). Values by hand."""
    succ = np.array([[[0, 1], [2, -1]], [[1, -1], [1, -1]], [[2, -1], [2, -1]]])
    probs = np.array([[[0.9, 0.1], [1.0, 0.0]], [[1.0, 0.0], [1.0, 0.0]], [[1.0, 0.0], [1.0, 0.0]]])
    model = SafetyModel(succ)
    spec = SafetySpec.static(np.array([True, False, True]))
    for h in (1, 2, 3, 7):
        ctrl = ProbabilisticController(model, spec, probs, horizon=h, delta=0.85)
        v = ctrl.action_values()
        assert v[0, 1] == 1.0
        assert v[0, 0] == pytest.approx(0.9)  # after one step the safest strategy switches to a1
        assert v[1, 0] == 0.0
    # with a1 removed (made a hazard transition), staying is 0.9^h
    hz = np.zeros((3, 2), dtype=bool)
    hz[0, 1] = True
    for h in (1, 2, 3, 7):
        v = ProbabilisticController(SafetyModel(succ, hz), spec, probs, horizon=h).action_values()
        assert v[0, 0] == pytest.approx(0.9**h)
        assert v[0, 1] == 0.0
    v = ProbabilisticController(SafetyModel(succ, hz), spec, probs, horizon=math.inf).action_values()
    assert v[0, 0] < 1e-12


def test_goals_are_absorbing_and_safe() -> None:
    """A goal state's own moves do not matter: reaching it ends the episode."""
    succ = np.array([[[1]], [[2]], [[2]]])  # 0 -> 1 (goal) -> 2 (hazard)
    spec = SafetySpec.static(np.array([True, True, False]))
    probs = np.ones((3, 1, 1))
    with_goal = ProbabilisticController(SafetyModel(succ), spec, probs, horizon=5, goal=np.array([False, True, False]))
    without = ProbabilisticController(SafetyModel(succ), spec, probs, horizon=5)
    assert with_goal.action_values()[0, 0] == 1.0
    assert without.action_values()[0, 0] == 0.0


def test_thresholds_absolute_and_relative() -> None:
    arena = ToyTextArena("FrozenLake-v1", map_name="8x8", is_slippery=True)
    for delta in (0.5, 0.9, 0.99):
        ab = ProbabilisticController.for_arena(arena, delta=delta, horizon=20)
        rel = ProbabilisticController.for_arena(arena, delta=delta, horizon=20, mode="relative")
        v = ab.action_values()
        best = v.max(axis=1, keepdims=True)
        meets = v >= delta
        unmet = ~meets.any(axis=1)
        np.testing.assert_array_equal(ab.unmet_states(), unmet)
        np.testing.assert_array_equal(ab.allowed_table(0)[~unmet], meets[~unmet])
        np.testing.assert_array_equal(ab.allowed_table(0)[unmet], (v == best)[unmet])
        np.testing.assert_array_equal(rel.allowed_table(0), v >= delta * best)
        assert not rel.unmet_states().any()
        # the fallback is a safest action, and a_safe never returns a disallowed one
        for s in range(arena.n_states):
            fb = ab.fallback_action(s, 0)
            assert v[s, fb] == best[s, 0]
            for a in range(arena.n_actions):
                assert ab.allowed(s, 0)[ab.a_safe(s, a, 0)]
                assert ab.safe_action_table(0)[s, a] == ab.a_safe(s, a, 0)
    # a higher δ allows less where the threshold is met
    lo = ProbabilisticController.for_arena(arena, delta=0.9, horizon=20)
    hi = ProbabilisticController.for_arena(arena, delta=0.99, horizon=20)
    met = ~hi.unmet_states()
    assert (hi.allowed_table(0)[met] <= lo.allowed_table(0)[met]).all()


def test_the_gate_is_respected_per_time_step() -> None:
    arena = arenas.make("paper-gate", "test")
    ctrl = ProbabilisticController.for_arena(arena, delta=0.99, horizon=10)
    gate = arenas.paper_to_cell(16)
    above = gate - arena.cols
    assert ctrl.horizon == 3
    # stepping down into the gate arrives at t + 1: a hazard while t + 1 < 3
    assert ctrl.value(above, arenas.DOWN, 0) == 0.0
    assert ctrl.value(above, arenas.DOWN, 1) == 0.0
    assert ctrl.value(above, arenas.DOWN, 2) == 1.0
    assert ctrl.value(above, arenas.DOWN, 50) == 1.0
    assert not ctrl.allowed(above, 1)[arenas.DOWN] and ctrl.allowed(above, 2)[arenas.DOWN]


def test_both_controllers_implement_the_interface() -> None:
    arena = ToyTextArena("FrozenLake-v1", is_slippery=True)
    exact = SafetyController.for_arena(arena, fallback=arena.fallback_action)
    prob = ProbabilisticController.for_arena(arena)
    assert isinstance(exact, Controller) and exact.exact
    assert isinstance(prob, Controller) and not prob.exact
    np.testing.assert_array_equal(exact.action_values(0), exact.allowed_table(0).astype(float))
    assert not exact.unmet_states(0).any()
    assert not isinstance(object(), Controller)


def test_the_game_masks_with_allowed_and_records_the_value() -> None:
    arena = ToyTextArena("FrozenLake-v1", map_name="8x8", is_slippery=True, max_steps=200)
    ctrl = ProbabilisticController.for_arena(arena, delta=0.99, horizon=100)
    game = raw_env(arena, controller=ctrl)
    shield = FallbackShield(ctrl)
    rng = np.random.default_rng(0)
    seen_unmet = seen_met = 0
    for episode in range(20):
        game.reset(seed=episode)
        while not (game.terminations[LEARNER] or game.truncations[LEARNER]):
            s, t = game.state_index, game.t
            game.step(int(rng.integers(arena.n_actions)))
            obs = game.observe(SHIELD)
            np.testing.assert_array_equal(obs["action_mask"], ctrl.allowed(s, t).astype(np.int8))
            game.step(shield.act(obs))
            step = game.last_step
            assert step["value"] == ctrl.value(s, step["applied"], t)
            assert step["below_threshold"] == bool(ctrl.unmet_states(t)[s])
            assert step["verified_safe"]
            if step["below_threshold"]:
                seen_unmet += 1
                assert step["value"] == ctrl.action_values(t)[s].max()
            else:
                seen_met += 1
                assert step["value"] >= 0.99
    assert seen_unmet and seen_met


def test_the_game_refuses_a_disallowed_action_under_a_probabilistic_controller() -> None:
    arena = ToyTextArena("FrozenLake-v1", map_name="8x8", is_slippery=True)
    ctrl = ProbabilisticController.for_arena(arena, delta=0.99, horizon=100)
    game = raw_env(arena, controller=ctrl)
    s = 2 * 8 + 2  # next to the hole at (2, 3): not every action is allowed
    bad = int(np.flatnonzero(~ctrl.allowed(s, 0))[0])
    game.reset(seed=0, options={"start": s})
    game.step(bad)
    with pytest.raises(ValueError, match="illegal move by shield"):
        game.step(bad)


def test_the_predictive_shield_runs_on_a_probabilistic_controller() -> None:
    arena = ToyTextArena("FrozenLake-v1", map_name="8x8", is_slippery=True, max_steps=100)
    ctrl = ProbabilisticController.for_arena(arena, delta=0.9, horizon=50)
    learner = DynaQ(arena.n_states, arena.n_actions, DynaQConfig(planning_steps=5), seed=0)
    shield = PredictiveShield(ctrl, learner, PredictiveConfig(horizon=2, planning_steps=50, seed=0))
    game = raw_env(arena, controller=ctrl)
    planned = verified = 0
    for episode in range(5):
        game.reset(seed=episode)
        learner.reset()
        while not (game.terminations[LEARNER] or game.truncations[LEARNER]):
            s, t = game.state_index, game.t
            game.step(learner.act(game.observe(LEARNER)))
            applied = shield.act(game.observe(SHIELD))
            assert ctrl.allowed(s, t)[applied]
            planned += shield.last_diagnostics["planned"]
            verified += not shield.last_diagnostics["planned"]
            game.step(applied)
            from shieldgame.agents.base import Outcome

            step = game.last_step
            learner.observe(
                Outcome(
                    state=s,
                    proposed=step["proposed"],
                    applied=applied,
                    reward=game.rewards[LEARNER],
                    next_state=step["next_state"],
                    terminated=game.terminations[LEARNER],
                    truncated=game.truncations[LEARNER],
                    t=t,
                    info=step,
                )
            )
    assert planned and verified


def test_verified_safe_follows_every_successor_through_allowed_actions() -> None:
    """N-step check: true iff every reachable (state, policy action) pair is allowed (brute force)."""
    arena = ToyTextArena("FrozenLake-v1", map_name="8x8", is_slippery=True)
    ctrl = ProbabilisticController.for_arena(arena, delta=0.95, horizon=30)
    rng = np.random.default_rng(3)
    succ = ctrl.model.successors
    for _ in range(60):
        policy = rng.integers(arena.n_actions, size=arena.n_states)
        s0, n = int(rng.integers(arena.n_states)), int(rng.integers(0, 4))
        frontier, ok = {s0}, True
        for _ in range(n + 1):
            ok &= all(ctrl.allowed(s, 0)[policy[s]] for s in frontier)
            frontier = {int(x) for s in frontier for x in succ[s, policy[s]] if x >= 0}
        assert ctrl.is_verified_safe(policy, s0, 0, n) == ok
        q = np.zeros((arena.n_states, arena.n_actions))
        q[np.arange(arena.n_states), policy] = 1.0
        assert ctrl.is_verified_safe_greedy(q, s0, int(policy[s0]), 0, n) == ok


def test_bad_input_is_named() -> None:
    arena = ToyTextArena("FrozenLake-v1", is_slippery=True)
    with pytest.raises(ValueError, match=r"delta must be in \[0, 1\], got 1.5"):
        ProbabilisticController.for_arena(arena, delta=1.5)
    with pytest.raises(TypeError, match="delta must be a real number"):
        ProbabilisticController.for_arena(arena, delta="0.9")
    with pytest.raises(ValueError, match=r"horizon must be an integer in 1..100000 or math.inf, got 0"):
        ProbabilisticController.for_arena(arena, horizon=0)
    with pytest.raises(TypeError, match="horizon must be an integer"):
        ProbabilisticController.for_arena(arena, horizon=2.5)
    with pytest.raises(ValueError, match="mode must be one of"):
        ProbabilisticController.for_arena(arena, mode="both")
    model = SafetyModel(arena.successors())
    spec = SafetySpec.from_arena(arena)
    with pytest.raises(ValueError, match="shape of the successor table"):
        ProbabilisticController(model, spec, np.ones((2, 2, 2)))
    with pytest.raises(ValueError, match="either probabilities or the interval"):
        ProbabilisticController(model, spec, np.zeros(model.successors.shape), lower=np.zeros(model.successors.shape))
    with pytest.raises(ValueError, match="lower must be <= upper"):
        ProbabilisticController(
            model,
            spec,
            lower=np.ones(model.successors.shape) * (model.successors >= 0),
            upper=np.zeros(model.successors.shape),
        )
    with pytest.raises(ValueError, match="contain a distribution"):
        ProbabilisticController(model, spec, np.zeros(model.successors.shape))
    with pytest.raises(TypeError, match="must implement shieldgame.Controller"):
        FallbackShield(object())
    with pytest.raises(TypeError, match="must implement shieldgame.Controller"):
        raw_env(arena, controller="exact")
    ctrl = ProbabilisticController.for_arena(arena)
    with pytest.raises(ValueError, match="time step must be a non-negative integer"):
        ctrl.action_values(-1)
    with pytest.raises(ValueError, match="not a state index"):
        ctrl.value(99, 0)


def test_a_state_without_enabled_actions_is_outside_the_domain() -> None:
    succ = np.array([[[1]], [[-1]]])
    ctrl = ProbabilisticController(
        SafetyModel(succ), SafetySpec.static(np.ones(2, dtype=bool)), np.array([[[1.0]], [[0.0]]]), horizon=3
    )
    assert ctrl.in_domain(0, 0) and not ctrl.in_domain(1, 0)
    with pytest.raises(PreconditionError, match="no enabled action"):
        ctrl.check_start(1)
    assert ctrl.action_values()[0, 0] == 0.0  # state 1 is a dead end
