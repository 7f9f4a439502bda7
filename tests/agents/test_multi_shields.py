"""Shields of the k-learner game: fallback and predictive seats, in both structures."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from shieldgame import arenas
from shieldgame.agents import DynaQ, PredictiveConfig
from shieldgame.agents.multi_shields import (
    JointFallbackShield,
    JointPredictiveShield,
    argmax_random_ties,
    fallback_shields,
    predictive_shields,
)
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
    return world, _trained_alone(world)


def _trained_alone(world):
    """One Dyna-Q learner per seat, trained alone on its own route (greedy after, the model keeps learning)."""
    learners = []
    for i in range(world.n_learners):
        alone = world.learner_arena(i)
        learner = DynaQ.for_arena(alone, seed=i)
        learner.train(alone)
        learner.training = False
        learners.append(learner)
    return learners


def _seat(game, agent):
    return game.observe(agent)


@pytest.mark.parametrize("structure", STRUCTURES)
def test_fallback_keeps_a_safe_proposal_and_replaces_an_unsafe_one(structure):
    world = MultiGridArena(BAY)
    controller = controller_for(world, structure)
    game = raw_multi_env(world, controller=controller)
    game.reset(options={"start": (6, 8)})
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


@pytest.mark.parametrize("planner", ["sampler", "converged"])
@pytest.mark.parametrize("structure", STRUCTURES)
def test_predictive_answers_stay_in_the_mask_under_any_proposals(structure, planner, corridor_learners):
    """Random proposals against planning seats: every answer in its seat's mask, no step collides."""
    world, trained = corridor_learners
    learners = [copy.deepcopy(l) for l in trained]
    controller = controller_for(world, structure)
    config = PredictiveConfig(horizon=2, planning_steps=300, planner=planner)
    shields = predictive_shields(controller, world, learners, config, seed=1)
    game = raw_multi_env(world, controller=controller)
    rng = np.random.default_rng(0)
    game.reset()
    planned = steps = 0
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
            diagnostics = shields[agent].last_diagnostics
            planned += diagnostics["planned"]
            assert ("sweeps" in diagnostics) == (planner == "converged" and diagnostics["planned"])
        else:
            action = int(rng.integers(world.n_actions))
        cycles = game.cycles
        game.step(action)
        if game.cycles != cycles:
            assert not any(game.last_step["collisions"]) and game.last_step["verified_safe"]
            steps += 1
    game.close()
    assert planned > 0 and steps > 50  # the random proposals made the seats plan, over many joint steps


@pytest.mark.parametrize("structure", STRUCTURES)
def test_converged_seats_take_four_learners_through_the_crossroads(structure):
    """The converged planner in every seat: all four home, nobody collides, every step in the safe set.

    (In multi-corridor at N = 1 the converged seats often send both learners
    back and forth in step, sometimes until the episode is stuck: exact values
    of the frozen planning worlds, where the sampler's noise breaks the
    symmetry; docs/multi-agent.md.)
    """
    world = arenas.make_multi("multi-crossroads", max_steps=100)
    learners = _trained_alone(world)
    controller = controller_for(world, structure)
    shields = predictive_shields(controller, world, learners, PredictiveConfig(horizon=1, planner="converged"), seed=0)
    game = raw_multi_env(world, controller=controller)
    players = {f"learner_{i}": learner for i, learner in enumerate(learners)} | shields
    trace = play_multi(game, players, episodes=1, seed=0)
    game.close()
    summary = trace.summary()
    assert summary["collisions"] == 0 and summary["success_rate"] == 1.0
    assert all(record.verified_safe for record in trace)
    if structure == "factored":
        assert summary["interventions"] > 0  # the turn order made a seat act


def test_converged_seats_sweep_to_convergence_and_are_seeded(corridor_learners):
    world, trained = corridor_learners
    controller = controller_for(world, "factored")

    def run(seed):
        learners = [copy.deepcopy(l) for l in trained]
        config = PredictiveConfig(horizon=1, planner="converged", epsilon=0.3)
        shields = predictive_shields(controller, world, learners, config, seed=seed)
        players = {"learner_0": learners[0], "learner_1": learners[1]} | shields
        game = raw_multi_env(world, controller=controller)
        records, diagnostics = [], []
        for r in play_multi(game, players, episodes=3, seed=5):
            records.append((r.joint, r.applied))
        for shield in shields.values():
            diagnostics.append({key: value for key, value in shield.last_diagnostics.items() if key != "seconds"})
        game.close()
        return records, diagnostics

    assert run(7) == run(7)  # ties and ε drawn from the seats' seeded generators only
    learners = [copy.deepcopy(l) for l in trained]
    shield = JointPredictiveShield(
        controller, world, learners, 0, PredictiveConfig(horizon=1, planner="converged", seed=0)
    )
    joint, up = world.starts, 0  # up from learner 0's start is into a hazard: not verified safe, so it plans
    mask = controller.answer_mask(joint, 0, [])
    assert not mask[up]
    applied, diagnostics = shield.decide(joint, up, 0, [], np.array([up, STOP]), mask)
    assert diagnostics["planned"] and diagnostics["converged"] and diagnostics["sweeps"] >= 1
    assert diagnostics["change"] < shield.config.tolerance and diagnostics["updates"] > 0
    assert controller.answer_mask(joint, 0, [])[applied]


def test_converged_ties_are_broken_by_the_seats_generator():
    rng = np.random.default_rng(3)
    state = rng.bit_generator.state
    assert argmax_random_ties([0.0, 2.0, 1.0, -1.0, 0.5], rng) == 1
    assert rng.bit_generator.state == state  # a unique maximum draws nothing
    picks = {argmax_random_ties(np.array([1.0, 3.0, 3.0, 0.0, 3.0]), rng) for _ in range(200)}
    assert picks == {1, 2, 4}
    assert argmax_random_ties([float("nan"), 1.0, 2.0], rng) == 0  # np.argmax's answer: no exact maximum
    assert argmax_random_ties([1.0, float("nan"), 2.0], rng) == 2
    a = argmax_random_ties([5.0, 5.0], np.random.default_rng(11))
    assert a == argmax_random_ties([5.0, 5.0], np.random.default_rng(11))


def test_predictive_is_seeded(corridor_learners):
    world, trained = corridor_learners
    controller = controller_for(world, "factored")

    def run():
        learners = [copy.deepcopy(l) for l in trained]
        shields = predictive_shields(
            controller, world, learners, PredictiveConfig(planning_steps=500, epsilon=0.3), seed=7
        )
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
    with pytest.raises(ValueError, match="planning='compiled'"):
        JointPredictiveShield(controller, world, trained, 0, PredictiveConfig(planning="reference"))
    assert STOP == world.fallback_action
