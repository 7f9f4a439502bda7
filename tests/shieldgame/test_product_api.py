"""The ways into a safety property: ltl= and labels= on the controllers, env() and ShieldedEnv; the world learner."""

from __future__ import annotations

import numpy as np
import pytest

import shieldgame
from shieldgame import ProbabilisticController, SafetyController, ShieldedEnv, arenas, play
from shieldgame.agents import DynaQ, FallbackShield, PassThroughShield, PredictiveConfig, PredictiveShield
from shieldgame.arenas.fingerprint import arena_fingerprint
from shieldgame.ltl import compile_safety
from shieldgame.product import Product, ProductArena
from shieldgame.protocol import Outcome

BOMBS = "@labels: b=bomb\nSbbb.\n.bbbG\n.....\n"
RULE = "G !(bomb & Y bomb & Y Y bomb)"


def bombs(**options):
    return arenas.from_map(BOMBS, max_steps=40, **options)


def test_labels_without_a_property_are_refused_everywhere() -> None:
    for call in (
        lambda: SafetyController.for_arena(bombs(), labels={"x": [1]}),
        lambda: ProbabilisticController.for_arena(bombs(), labels={"x": [1]}),
        lambda: shieldgame.env(bombs(), labels={"x": [1]}),
        lambda: ShieldedEnv(bombs(), labels={"x": [1]}),
    ):
        with pytest.raises(ValueError, match="labels= is read by a safety property; pass ltl= too"):
            call()


def test_unknown_atoms_and_bad_properties_are_named() -> None:
    with pytest.raises(ValueError, match=r"unknown atom 'bmb' \(known atoms: .*bomb"):
        SafetyController.for_arena(bombs(), ltl="G !bmb")
    with pytest.raises(ValueError, match=r"reads \['key'\], which this world does not label"):
        SafetyController.for_arena(bombs(), ltl=compile_safety("G (bomb -> O key)"))
    with pytest.raises(TypeError, match="ltl must be a formula"):
        SafetyController.for_arena(bombs(), ltl=3)
    with pytest.raises(ValueError, match="a product needs a property"):
        Product(bombs())


def test_the_controller_of_a_property_is_the_product_arenas() -> None:
    world = bombs()
    controller = SafetyController.for_arena(world, ltl=RULE)
    arena = ProductArena(bombs(), RULE)
    assert controller.fingerprint == arena_fingerprint(arena)
    assert controller.n_states == arena.n_states == 15 * 4
    game = shieldgame.env(bombs(), ltl=RULE, controller=controller)  # accepted: built for that product
    assert game.unwrapped.controller is controller
    other = SafetyController.for_arena(bombs(), ltl="G !(start & Y start & Y Y start)")  # as many states
    with pytest.raises(ValueError, match="was not synthesised for the arena"):
        shieldgame.env(bombs(), ltl=RULE, controller=other)


def test_one_product_steps_a_world_object() -> None:
    world = bombs()
    first = ProductArena(world, RULE)
    with pytest.raises(ValueError, match="already held by another shield game"):
        ProductArena(world, RULE)
    first.close()
    ProductArena(world, RULE).close()


def test_a_violation_ends_the_episode_with_the_collision_reward() -> None:
    arena = ProductArena(bombs(), RULE)
    state, info = arena.reset(seed=0, options={"start": 0})
    assert (arena.world_state(state), info["collision"]) == (0, False)
    rewards = []
    for action in (arenas.RIGHT, arenas.RIGHT, arenas.RIGHT):
        state, reward, terminated, truncated, info = arena.step(action)
        rewards.append(reward)
    assert rewards == [-1.0, -1.0, -51.0] and terminated and info["collision"] and not info["world_collision"]
    assert arena.automaton.rejecting[arena.automaton_state(state)]
    assert "automaton state" in arena.render_ansi() and "violated" in arena.render_ansi()
    quiet = ProductArena(bombs(), RULE, violation_reward=0.0, end_on_violation=False)
    quiet.reset(seed=0, options={"start": 0})
    for action in (arenas.RIGHT, arenas.RIGHT, arenas.RIGHT):
        _, reward, terminated, _, info = quiet.step(action)
    assert reward == -1.0 and not terminated and info["collision"]


def test_time_dependent_labels_get_a_clock() -> None:
    gate = arenas.make("paper-gate", phase="test")
    product = Product(gate, "G !hazard")
    assert [type(c).__name__ for c in product.components] == ["Clock", "AutomatonComponent"]
    assert product.components[0].prefix == 3
    static = Product(gate, "G !(gate & Y gate)")  # reads no label that changes with time
    assert [type(c).__name__ for c in static.components] == ["AutomatonComponent"]


@pytest.mark.parametrize("sees", ["world", "product"])
def test_the_shielded_view_shows_the_learner_the_world_state_or_the_product_state(sees: str) -> None:
    world = bombs()
    env = ShieldedEnv(
        world, FallbackShield(SafetyController.for_arena(world, ltl=RULE)), ltl=RULE, learner_sees=sees, mode="mask"
    )
    n = 15 if sees == "world" else 60
    assert env.observation_space.n == n
    obs, info = env.reset(seed=0, options={"start": 0})
    product = env.arena
    assert obs == (product.world_state(info["state"]) if sees == "world" else info["state"])
    for _ in range(30):
        mask = env.action_masks()
        action = int(np.flatnonzero(mask)[-1])
        obs, reward, terminated, truncated, info = env.step(action)
        assert not info["collision"] and 0 <= obs < n
        if terminated or truncated:
            break
    with pytest.raises(ValueError, match="learner_sees must be one of"):
        ShieldedEnv(bombs(), ltl=RULE, learner_sees="both")


def test_the_world_learner_lifts_values_and_model_and_learns_world_states() -> None:
    arena = ProductArena(bombs(), RULE)
    inner = DynaQ(15, 5, seed=0)
    inner.q[:] = np.random.default_rng(0).normal(size=inner.q.shape)
    learner = arena.world_learner(inner)
    np.testing.assert_array_equal(learner.q_table, inner.q[arena.world_of])
    np.testing.assert_array_equal(learner.q_values(np.arange(60)), inner.q[arena.world_of])
    learner.observe(
        Outcome(
            state=arena.start_state(0),
            proposed=3,
            applied=3,
            reward=-1.0,
            next_state=arena.product_state(1, (1,)),
            terminated=False,
            truncated=False,
            t=0,
        )
    )
    assert inner.model.next_state[0, 3] == 1  # the learner recorded world states
    model = learner.model
    assert model is learner.model  # the same objects while the learner's model is unchanged
    succ = arena.successors()
    for p in range(arena.n_states):
        if arena.world_state(p) == 0:
            assert model.next_state[p, 3] in succ[p, 3] and arena.world_state(int(model.next_state[p, 3])) == 1
            assert model.reward[p, 3] == -1.0
    assert (model.next_state[[p for p in range(60) if arena.world_state(p) != 0]] == -1).all()
    learner.training = False
    assert inner.training is False and learner.config is inner.config


def test_a_predictive_shield_over_the_product_with_a_world_learner_never_violates() -> None:
    game = shieldgame.env(bombs(), ltl=RULE)
    arena, controller = game.unwrapped.arena, game.unwrapped.controller
    learner = arena.world_learner(DynaQ(15, 5, seed=1))
    shield = PredictiveShield(controller, learner, PredictiveConfig(horizon=1, seed=0, planning_steps=200))
    trace = play(game, {"learner": learner, "shield": shield}, episodes=20, seed=0, starts=0)
    assert trace.summary()["collisions"] == 0 and trace.summary()["planned_steps"] > 0
    unshielded = shieldgame.env(bombs(), ltl=RULE, enforce_safety=False)
    walker = unshielded.unwrapped.arena.world_learner(DynaQ(15, 5, seed=1))
    trace = play(unshielded, {"learner": walker, "shield": PassThroughShield()}, episodes=20, seed=0, starts=0)
    assert trace.summary()["collisions"] > 0  # the same learner, unshielded, violates the property


def test_the_probabilistic_controller_of_a_property_is_over_the_product() -> None:
    from shieldgame.arenas.toy_text import ToyTextArena

    lake = ToyTextArena("FrozenLake-v1", is_slippery=True)
    controller = ProbabilisticController.for_arena(
        lake, delta=0.9, horizon=5, ltl="G (!hazard & !(a & Y a))", labels={"a": [1, 2, 5]}
    )
    product = Product(lake, "G (!hazard & !(a & Y a))", {"a": [1, 2, 5]})
    assert controller.n_states == product.n_states
    np.testing.assert_array_equal(controller.goal, product.goal_mask)
    assert (
        controller.fingerprint
        == SafetyController.for_arena(lake, ltl="G (!hazard & !(a & Y a))", labels={"a": [1, 2, 5]}).fingerprint
    )
