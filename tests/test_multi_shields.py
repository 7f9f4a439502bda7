"""Shields of the k-learner game: fallback and predictive seats, in both structures."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from shieldgame import arenas
from shieldgame.agents import DynaQ, PredictiveConfig
from shieldgame.agents.multi_shields import JointFallbackShield, JointPredictiveShield, fallback_shields, predictive_shields
from shieldgame.arenas import LEFT, RIGHT, STOP, MultiGridArena
from shieldgame.joint_controller import controller_for
from shieldgame.multi_game import raw_multi_env
from shieldgame.multi_play import play_multi

BAY = """
XX.XX
1b.a2
XXXXX
"""
STRUCTURES = ("centralized", "factored")


@pytest.fixture(scope="module")
def corridor_learners():
    """Dyna-Q learners trained alone on their own routes of multi-corridor (greedy, the model keeps learning)."""
    world = arenas.make_multi("multi-corridor", max_steps=100)
    learners = []
    for i in range(world.n_learners):
        alone = world.learner_arena(i)
        learner = DynaQ.for_arena(alone, seed=i)
        learner.train(alone)
        learner.training = False
        learners.append(learner)
    return world, learners


def _seat(game, agent):
    return game.observe(agent)


@pytest.mark.parametrize("structure", STRUCTURES)
def test_fallback_keeps_a_safe_proposal_and_replaces_an_unsafe_one(structure):
    world = MultiGridArena(BAY)
    controller = controller_for(world, structure)
    game = raw_multi_env(world, controller=controller)
    game.reset(options={"starts": (6, 8)})
    game.step(RIGHT)
    game.step(LEFT)
    first = JointFallbackShield(controller, 0).act(_seat(game, "shield_0"))
    assert first == RIGHT  # a safe completion exists (learner 1 stops)
    game.step(first)
    second = JointFallbackShield(controller, 1).act(_seat(game, "shield_1"))
    assert second == controller.fallback_answer((6, 8), 0, [RIGHT]) and second != LEFT
    game.step(second)
    assert not any(game.last_step["collisions"])


def test_fallback_shields_name_every_seat():
    controller = controller_for(MultiGridArena(BAY), "factored")
    shields = fallback_shields(controller)
    assert list(shields) == ["shield_0", "shield_1"] and [s.index for s in shields.values()] == [0, 1]


@pytest.mark.parametrize("structure", STRUCTURES)
def test_predictive_passes_the_corridor_without_collision(structure, corridor_learners):
    """Greedy learners trained alone meet head-on; the predictive shields plan round each other."""
    world, trained = corridor_learners
    learners = [copy.deepcopy(l) for l in trained]
    controller = controller_for(world, structure)
    shields = predictive_shields(controller, world, learners, PredictiveConfig(horizon=1, planning_steps=3000), seed=0)
    game = raw_multi_env(world, controller=controller)
    players = {"learner_0": learners[0], "learner_1": learners[1]} | shields
    trace = play_multi(game, players, episodes=1, seed=0)
    game.close()
    summary = trace.summary()
    assert summary["collisions"] == 0 and summary["success_rate"] == 1.0
    assert summary["interventions"] > 0  # they would have met: the shields had to act
    for record in trace:
        assert record.verified_safe


def test_predictive_passes_a_verified_safe_proposal(corridor_learners):
    world, trained = corridor_learners
    learners = [copy.deepcopy(l) for l in trained]
    controller = controller_for(world, "centralized")
    shield = JointPredictiveShield(controller, world, learners, 0, PredictiveConfig(horizon=1, seed=0))
    game = raw_multi_env(world, controller=controller)
    game.reset()  # far apart: each learner's greedy step is safe for N + 1 joint steps
    game.step(learners[0].act(game.observe("learner_0")))
    game.step(learners[1].act(game.observe("learner_1")))
    observation = game.observe("shield_0")
    game.close()
    applied = shield.act(observation)
    assert applied == observation["observation"][1] and shield.last_diagnostics["reason"] == "verified safe"


@pytest.mark.parametrize("structure", STRUCTURES)
def test_predictive_answers_stay_in_the_mask_under_any_proposals(structure, corridor_learners):
    """Random proposals against planning seats: every answer in its seat's mask (the game would refuse it otherwise)."""
    world, trained = corridor_learners
    learners = [copy.deepcopy(l) for l in trained]
    controller = controller_for(world, structure)
    shields = predictive_shields(controller, world, learners, PredictiveConfig(horizon=2, planning_steps=300), seed=1)
    game = raw_multi_env(world, controller=controller)
    rng = np.random.default_rng(0)
    game.reset()
    for _ in range(600):
        if not game.agents:
            game.reset()
            continue
        agent = game.agent_selection
        if game.terminations[agent] or game.truncations[agent]:
            game.step(None)
            continue
        obs = game.observe(agent)
        if agent.startswith("shield"):
            action = shields[agent].act(obs)
            assert obs["action_mask"][action]
        else:
            action = int(rng.integers(world.n_actions))
        game.step(action)
    game.close()


def test_predictive_is_seeded(corridor_learners):
    world, trained = corridor_learners
    controller = controller_for(world, "factored")

    def run():
        learners = [copy.deepcopy(l) for l in trained]
        shields = predictive_shields(controller, world, learners, PredictiveConfig(planning_steps=500, epsilon=0.3), seed=7)
        players = {"learner_0": learners[0], "learner_1": learners[1]} | shields
        game = raw_multi_env(world, controller=controller)
        records = [(r.joint, r.applied) for r in play_multi(game, players, episodes=2, seed=5)]
        game.close()
        return records

    assert run() == run()


def test_predictive_needs_every_learner(corridor_learners):
    world, trained = corridor_learners
    controller = controller_for(world, "factored")
    with pytest.raises(ValueError, match="all 2 learners"):
        JointPredictiveShield(controller, world, trained[:1], 0)
    assert STOP == world.fallback_action
