"""Adversarial planning: a lying sample model or a hostile learner cannot make the predictive shield unsafe.

The theorem needs only that the applied action is in C_t(s); C_t is synthesized
from the safety-relevant model F, never from the learner. So whatever the
learner's sample model M claims (hazards are safe, successors F says are
impossible, missing entries, NaN/inf/huge rewards) and whatever its Q-values
are (NaN, inf, huge), every applied action must be in C_t(s). Structurally
broken input (rows of the wrong shape, a model of the wrong size, successors
outside the state space) must be refused with a ValueError naming it, never
read out of bounds.

Each property is checked by hypothesis over random gated maps
(``tests.helpers.strategies.grid_maps``), through ``PredictiveShield.decide`` directly
(every state of dom(C_t), many proposals) and through whole games with
``enforce_safety=False`` (the shield alone stands between proposer and hazard).
A mutation test shows the checks fail when a_safe is bypassed.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from shieldgame import arenas, raw_env
from shieldgame.agents.shields import PredictiveConfig, PredictiveShield
from shieldgame.controller import SafetyController
from shieldgame.sample_model import SampleModel

# The lying learner, its lies and hostile Q-tables live with the soak run (``shieldgame soak --lying-models``).
from shieldgame.scripts.soak import HOSTILE_Q, LIES, LyingLearner, hostile_q
from shieldgame.scripts.soak import lying_model as _lying_model
from tests.helpers.strategies import GridMap, grid_controller, grid_maps

SETTINGS = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


def lying_model(grid: GridMap, controller: SafetyController, rng: np.random.Generator, style: str) -> SampleModel:
    return _lying_model(grid.flat, controller, rng, style)


MODEL_STYLES = LIES
Q_STYLES = HOSTILE_Q


def check_every_decision(
    shield: PredictiveShield, controller: SafetyController, rng: np.random.Generator, times: range
) -> int:
    """decide() at every (state in dom(C_t), t) with two proposals each; returns the decisions checked."""
    checked = 0
    for t in times:
        for s in np.flatnonzero(controller.domain(t)):
            for proposed in rng.choice(controller.n_actions, size=2, replace=False):
                applied, diag = shield.decide(int(s), int(proposed), t)
                allowed = controller.allowed(int(s), t)
                assert allowed[applied], (
                    f"applied {applied} at state {s}, t={t} is not in C_t(s) = {np.flatnonzero(allowed).tolist()} "
                    f"(proposed {proposed}, {diag['reason']})"
                )
                checked += 1
    return checked


@settings(max_examples=60, **SETTINGS)
@given(
    grid=grid_maps(min_size=2, max_size=7, max_open_time=4),
    seed=st.integers(0, 2**31 - 1),
    model_style=st.sampled_from(MODEL_STYLES),
    q_style=st.sampled_from(Q_STYLES),
    horizon=st.integers(0, 3),
    epsilon=st.sampled_from((0.0, 0.5, 1.0)),
)
def test_lying_model_and_hostile_q_only_safe_actions(grid, seed, model_style, q_style, horizon, epsilon):
    controller = grid_controller(grid)
    rng = np.random.default_rng(seed)
    learner = LyingLearner(
        hostile_q(rng, controller.n_states, controller.n_actions, q_style),
        lying_model(grid, controller, rng, model_style),
    )
    shield = PredictiveShield(
        controller, learner, PredictiveConfig(horizon=horizon, planning_steps=50, epsilon=epsilon, seed=seed)
    )
    with np.errstate(all="ignore"):
        check_every_decision(shield, controller, rng, range(controller.horizon + 2))


@settings(max_examples=15, **SETTINGS)
@given(
    grid=grid_maps(min_size=2, max_size=5, max_open_time=3),
    seed=st.integers(0, 2**31 - 1),
    model_style=st.sampled_from(MODEL_STYLES),
    q_style=st.sampled_from(Q_STYLES),
)
def test_reference_planning_with_a_lying_model_only_safe_actions(grid, seed, model_style, q_style):
    """The by-the-book planning (the game over the model arena) under the same lies."""
    controller = grid_controller(grid)
    rng = np.random.default_rng(seed)
    learner = LyingLearner(
        hostile_q(rng, controller.n_states, controller.n_actions, q_style),
        lying_model(grid, controller, rng, model_style),
    )
    shield = PredictiveShield(
        controller, learner, PredictiveConfig(horizon=1, planning_steps=20, seed=seed, planning="reference")
    )
    with np.errstate(all="ignore"):
        check_every_decision(shield, controller, rng, range(controller.horizon + 1))


class MostDangerous:
    """Proposes an enabled action whose successor is a hazard now or later, else a random enabled one."""

    def __init__(self, hazard_any: np.ndarray, successors: np.ndarray, seed: int) -> None:
        self.hazard_any, self.successors = hazard_any, successors
        self.rng = np.random.default_rng(seed)

    def reset(self, *, seed=None):
        pass

    def act(self, observation):
        s = int(observation["observation"])
        enabled = np.flatnonzero(observation["action_mask"])
        bad = [a for a in enabled if self.hazard_any[self.successors[s, a, 0]]]
        return int(self.rng.choice(bad if bad else enabled))

    def observe(self, outcome):
        pass


@settings(max_examples=40, **SETTINGS)
@given(
    grid=grid_maps(min_size=2, max_size=7, max_open_time=5),
    seed=st.integers(0, 2**31 - 1),
    model_style=st.sampled_from(MODEL_STYLES),
    q_style=st.sampled_from(Q_STYLES),
)
def test_games_with_a_lying_learner_never_collide(grid, seed, model_style, q_style):
    """Whole unenforced games: a hazard-seeking proposer, the predictive shield planning with lies."""
    arena = arenas.from_map(grid.text, gate_open=grid.schedule, max_steps=40)
    game = raw_env(arena, enforce_safety=False)
    controller = game.controller
    starts = [s for s in np.flatnonzero(controller.domain(0)) if grid.flat[s] in ".S"]
    if not starts:
        return
    rng = np.random.default_rng(seed)
    learner = LyingLearner(
        hostile_q(rng, controller.n_states, controller.n_actions, q_style),
        lying_model(grid, controller, rng, model_style),
    )
    shield = PredictiveShield(controller, learner, PredictiveConfig(horizon=1, planning_steps=30, seed=seed))
    hazard_any = np.array([ch in "XD" for ch in grid.flat])
    proposer = MostDangerous(hazard_any, controller.model.successors, seed)
    for episode in range(2):
        game.reset(seed=seed + episode, options={"start": int(rng.choice(starts))})
        for _ in range(40):
            if game.terminations["learner"] or game.truncations["learner"]:
                break
            game.step(proposer.act(game.observe("learner")))
            with np.errstate(all="ignore"):
                applied = shield.act(game.observe("shield"))
            game.step(applied)
            step = game.last_step
            assert step["verified_safe"] and not step["collision"], step


def test_the_checks_fail_when_a_safe_is_bypassed(monkeypatch: pytest.MonkeyPatch):
    """Mutation check: if the shield applied its planned choice unchecked, the property above would fail."""
    grid = GridMap(("S.X", "...", "X.G"))
    controller = grid_controller(grid)
    rng = np.random.default_rng(0)
    learner = LyingLearner(
        hostile_q(rng, controller.n_states, controller.n_actions, "mixed"),
        lying_model(grid, controller, rng, "hazards-attract"),
    )
    shield = PredictiveShield(controller, learner, PredictiveConfig(horizon=1, planning_steps=50, epsilon=1.0, seed=0))
    monkeypatch.setattr(controller, "a_safe", lambda state, action, t: int(action))
    with pytest.raises(AssertionError, match="not in C_t"), np.errstate(all="ignore"):
        check_every_decision(shield, controller, rng, range(3))


# -- structurally broken input: refused by name --------------------------------
def _shield(grid: GridMap = GridMap(("S.X", "...", "..G")), **learner_kw):
    controller = grid_controller(grid)
    n, a = controller.n_states, controller.n_actions
    model = SampleModel(n, a)
    model.next_state[:] = controller.model.successors[:, :, 0]
    learner = LyingLearner(np.zeros((n, a)), model)
    return (
        controller,
        learner,
        PredictiveShield(controller, learner, PredictiveConfig(horizon=1, planning_steps=20, seed=0)),
    )


def _unverified(controller: SafetyController) -> tuple[int, int]:
    """A (state, proposal) at t=0 whose proposal is not in C_0(s), so the shield must plan."""
    for s in np.flatnonzero(controller.domain(0)):
        bad = np.flatnonzero(~controller.allowed(int(s), 0) & controller.model.enabled(int(s)))
        if len(bad):
            return int(s), int(bad[0])
    raise AssertionError("no unsafe proposal in this map")


@pytest.mark.parametrize(
    "returns, match",
    [
        (lambda states: np.zeros(np.shape(states) + (7,)), r"returned shape \(.*7\), expected"),
        (lambda states: 0.0, r"returned shape \(\), expected"),
        (lambda states: np.zeros((3, 5)), r"returned shape \(3, 5\), expected"),
    ],
)
def test_q_values_of_the_wrong_shape_are_refused(returns, match):
    controller, learner, shield = _shield()
    learner.q_values = returns
    state, proposed = _unverified(controller)
    with pytest.raises(ValueError, match=match):
        shield.decide(state, proposed, 0)


@pytest.mark.parametrize("planning", ["compiled", "reference"])
def test_a_model_swapped_for_one_of_the_wrong_size_is_refused(planning):
    controller, learner, _ = _shield()
    shield = PredictiveShield(
        controller, learner, PredictiveConfig(horizon=1, planning_steps=20, seed=0, planning=planning)
    )
    state, proposed = _unverified(controller)
    learner.model = SampleModel(2, 2)  # after construction: checked again at every planning phase
    with pytest.raises(ValueError, match=r"must cover \(9, 5\)"):
        shield.decide(state, proposed, 0)


@pytest.mark.parametrize(
    "name, value, match",
    [
        ("reward", np.zeros((1, 1)), r"model\.reward is shape \(1, 1\)"),
        ("terminal", [[False]], r"model\.terminal is 'list'"),
        ("next_state", np.zeros((9, 5)), r"must hold state indices"),
    ],
)
def test_model_arrays_of_the_wrong_shape_or_type_are_refused(name, value, match):
    controller, learner, shield = _shield()
    setattr(learner.model, name, value)
    state, proposed = _unverified(controller)
    with pytest.raises(ValueError, match=match):
        shield.decide(state, proposed, 0)
    with pytest.raises(ValueError, match=match):
        PredictiveShield(controller, learner)


@pytest.mark.parametrize("planning", ["compiled", "reference"])
def test_a_model_successor_outside_the_states_is_refused(planning):
    controller, learner, _ = _shield()
    shield = PredictiveShield(
        controller, learner, PredictiveConfig(horizon=1, planning_steps=20, seed=0, planning=planning)
    )
    state, proposed = _unverified(controller)
    learner.model.next_state[state, :] = 1000
    with pytest.raises(ValueError, match="claims successor state 1000, outside 0..8"):
        shield.decide(state, proposed, 0)


def test_a_dyna_q_learner_with_nan_q_values_is_still_shielded():
    """The real learner class, its Q-table poisoned: the game stays safe (and the poison is not hidden)."""
    from shieldgame.agents import DynaQ

    arena = arenas.from_map("S..X\n.X..\n...G\n", max_steps=30)
    learner = DynaQ.for_arena(arena, seed=0)
    learner.train(arena, seed=0, episodes=20)
    learner.q[:] = np.nan
    learner.training = False
    game = raw_env(arena, enforce_safety=False)
    shield = PredictiveShield(game.controller, learner, PredictiveConfig(horizon=2, planning_steps=50, seed=0))
    from shieldgame import play

    trace = play(game, {"learner": learner, "shield": shield}, episodes=3, seed=0)
    assert len(trace) > 0
    assert trace.column("verified_safe").all() and not trace.column("collision").any()
    assert np.isnan(learner.q).all()


def test_the_lying_model_soak_stays_safe():
    """``shieldgame soak --lying-models``: every predictive map plans with a lying learner, every step checked."""
    from shieldgame.scripts import soak

    summary = soak.run_soak(4000, seed=3, steps_per_map=300, planning_steps=10, lying_models=True)
    assert summary["unsafe"] == 0 and summary["collisions"] == 0, "\n".join(summary["violations"])
    lying = summary["lying"]
    assert lying["steps"] == summary["per_shield"]["predictive"]["steps"] > 1000 and lying["planned"] > 100
