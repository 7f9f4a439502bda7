"""The k-learner shield game: PettingZoo conformance, turn order, masks, leaving, rewards, info and misuse."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pettingzoo.test import api_test, seed_test

import shieldgame
from shieldgame import PreconditionError, arenas
from shieldgame.agents.multi_shields import fallback_shields
from shieldgame.arenas import DOWN, LEFT, RIGHT, STOP, MultiGridArena
from shieldgame.arenas.multi import random_multi_map
from shieldgame.joint_controller import CentralizedController, FactoredController
from shieldgame.multi_game import multi_env, raw_multi_env
from shieldgame.multi_play import play_multi

# Two learners swap the ends of a line with a bay above its middle (the corridor, small).
BAY = """
XX.XX
1b.a2
XXXXX
"""
STRUCTURES = ("centralized", "factored")


@pytest.fixture(scope="module")
def controllers():
    """Controllers per (map, structure), built once: the crossroads' centralized one takes seconds."""
    made: dict[tuple[str, str], object] = {}

    def get(name: str, structure: str):
        if (name, structure) not in made:
            world = arenas.make_multi(name) if name != "bay" else MultiGridArena(BAY, max_steps=40)
            cls = CentralizedController if structure == "centralized" else FactoredController
            made[name, structure] = cls.for_arena(world)
        return made[name, structure]

    return get


def _world(name: str) -> MultiGridArena:
    return arenas.make_multi(name) if name != "bay" else MultiGridArena(BAY, max_steps=40)


def _game(name, structure, controllers, *, wrapped=False, **options):
    make = multi_env if wrapped else raw_multi_env
    return make(_world(name), controller=controllers(name, structure), **options)


# ---------------------------------------------------------------------------
# PettingZoo conformance
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("structure", STRUCTURES)
@pytest.mark.parametrize("name", ["multi-corridor", "multi-crossroads"])
def test_api_test_wrapped_and_raw(name, structure, controllers):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # api_test's style advice (different spaces per seat, dict observations)
        api_test(_game(name, structure, controllers, wrapped=True), num_cycles=200)
        api_test(_game(name, structure, controllers), num_cycles=200)


@pytest.mark.parametrize("structure", STRUCTURES)
def test_seed_test(structure, controllers):
    seed_test(lambda: _game("multi-crossroads", structure, controllers, wrapped=True), num_cycles=200)


def test_structure_names_the_controller():
    game = raw_multi_env(MultiGridArena(BAY), structure="factored")
    assert game.structure == "factored" and isinstance(game.controller, FactoredController)
    assert isinstance(shieldgame.multi_env(MultiGridArena(BAY)).unwrapped.controller, CentralizedController)
    with pytest.raises(ValueError, match="structure must be one of"):
        raw_multi_env(MultiGridArena(BAY), structure="decentral")


# ---------------------------------------------------------------------------
# turn order, observations and masks
# ---------------------------------------------------------------------------
def test_learners_propose_then_shields_answer_in_turn(controllers):
    game = _game("multi-crossroads", "centralized", controllers)
    game.reset()
    assert game.agents == [
        "learner_0",
        "learner_1",
        "learner_2",
        "learner_3",
        "shield_0",
        "shield_1",
        "shield_2",
        "shield_3",
    ]
    order = []
    for _ in range(8):
        agent = game.agent_selection
        order.append(agent)
        obs = game.observe(agent)
        game.step(int(np.flatnonzero(obs["action_mask"])[0]) if agent.startswith("shield") else DOWN)
    assert order == game.possible_agents and game.cycles == 1


def test_shield_sees_joint_state_all_proposals_and_answers_so_far(controllers):
    game = _game("multi-corridor", "centralized", controllers)
    game.reset()
    start = game.joint
    game.step(RIGHT)
    game.step(LEFT)
    first = game.observe("shield_0")
    assert tuple(first["joint"]) == start and first["proposals"].tolist() == [RIGHT, LEFT]
    assert first["answers"].tolist() == [-1, -1]
    assert first["observation"].tolist() == [start[0], RIGHT, 0]
    game.step(RIGHT)
    second = game.observe("shield_1")
    assert second["answers"].tolist() == [RIGHT, -1]
    # Its mask is the controller's, given the answer before it.
    expected = game.controller.answer_mask(start, 0, [RIGHT]).astype(np.int8)
    assert np.array_equal(second["action_mask"], expected) and np.array_equal(second["safe_mask"], expected)
    # Seats not to move see a zero action mask (PettingZoo's convention).
    assert not game.observe("shield_0")["action_mask"].any() and not game.observe("learner_0")["action_mask"].any()


@settings(max_examples=25)
@given(seed=st.integers(0, 2**16), structure=st.sampled_from(STRUCTURES))
def test_any_sequence_of_masked_answers_is_a_safe_joint_action(seed, structure, controllers):
    """Random proposals, random answers drawn from each shield's mask: never a collision, always verified safe."""
    rng = np.random.default_rng(seed)
    game = _game("bay", structure, controllers)
    game.reset(seed=seed)
    for _ in range(30):
        if not game.agents:
            break
        agent = game.agent_selection
        if game.terminations[agent] or game.truncations[agent]:
            game.step(None)
            continue
        mask = game.observe(agent)["action_mask"]
        game.step(int(rng.choice(np.flatnonzero(mask))))
        step = game.last_step
        if step is not None and game.cycles and agent.startswith("shield"):
            assert not any(step["collisions"]) and step["verified_safe"]
            assert game.controller.is_safe_joint(step["joint"], step["t"], step["joint_applied"])


def test_one_learner_keeps_the_two_player_names_and_spaces():
    world = MultiGridArena("1...\n.X.a\n")
    game = raw_multi_env(world)
    single = shieldgame.raw_env(world.learner_arena(0))
    assert game.possible_agents == ["learner", "shield"] == single.possible_agents
    for agent in game.possible_agents:
        assert game.observation_space(agent) == single.observation_space(agent)
        assert game.action_space(agent) == single.action_space(agent)
    game.reset()
    assert game.observe("learner")["observation"] == world.starts[0]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        api_test(multi_env(MultiGridArena("1...\n.X.a\n")), num_cycles=50)


# ---------------------------------------------------------------------------
# leaving, rewards and info
# ---------------------------------------------------------------------------
def _cycle(game, proposals, answers=None):
    for a in proposals:
        game.step(a)
    for a in answers or proposals:
        game.step(a)


def test_a_learner_at_its_goal_leaves_with_its_shield(controllers):
    # In the bay learner 1 reaches its goal (cell 6, "b") in one step left; learner 0 waits beside it.
    game = _game("bay", "centralized", controllers)
    game.reset(options={"start": (5, 7)})
    _cycle(game, [STOP, LEFT])
    assert game.joint == (5, -1)
    info = game.infos["learner_1"]
    assert info["goal"] and info["next_state"] == 6 and game.rewards["learner_1"] == 49.0
    assert game.terminations["learner_1"] and game.terminations["shield_1"]
    while game.agent_selection in ("learner_1", "shield_1"):
        game.step(None)  # the finished seats step out
    assert game.agents == ["learner_0", "shield_0"] and game.agent_selection == "learner_0"
    # The cell it reached is free from the next step: learner 0 may go there.
    game.step(RIGHT)
    assert game.observe("learner_0")["joint"].tolist() == [5, -1]


def test_shield_reward_and_step_record(controllers):
    game = _game("bay", "centralized", controllers, intervention_cost=0.5)
    game.reset(options={"start": (6, 8)})  # side by side in the line: moving into each other collides
    _cycle(game, [RIGHT, LEFT], [STOP, LEFT])
    step = game.infos["shield_0"]
    assert step["proposed"] == RIGHT and step["applied"] == STOP and step["intervened"]
    assert game.rewards["shield_0"] == -0.5 and game.rewards["shield_1"] == 0.0
    assert step["joint"] == (6, 8) and step["joint_applied"] == (STOP, LEFT) and step["verified_safe"]
    assert set(step) >= {"state", "next_state", "t", "collision", "goal", "next_joint", "joint_proposed"}


def test_unshielded_baseline_records_the_collision(controllers):
    game = _game("bay", "centralized", controllers, enforce_safety=False)
    game.reset(options={"start": (6, 8)})
    _cycle(game, [RIGHT, LEFT])  # both into cell 7: a collision
    assert game.last_step["collisions"] == (True, True) and not game.last_step["verified_safe"]
    assert game.rewards["shield_0"] == -50.0 and game.joint == (-1, -1)
    assert all(game.terminations.values())


def test_illegal_answer_is_never_executed(controllers):
    game = _game("bay", "centralized", controllers)
    game.reset(options={"start": (6, 8)})
    game.step(RIGHT)
    game.step(LEFT)
    game.step(RIGHT)  # shield 0 lets learner 0 move right...
    with pytest.raises(ValueError, match="illegal move by shield_1"):
        game.step(LEFT)  # ...so learner 1 may not move left into it
    assert game.arena.state == (6, 8) and game.cycles == 0
    wrapped = _game("bay", "centralized", controllers, wrapped=True)
    wrapped.reset(options={"start": (6, 8)})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # TerminateIllegalWrapper's warning
        for a in (RIGHT, LEFT, RIGHT, LEFT):
            wrapped.step(a)
    assert all(wrapped.terminations.values()) and wrapped.unwrapped.cycles == 0
    assert wrapped.unwrapped.arena.state == (6, 8)


# ---------------------------------------------------------------------------
# misuse: the guarantee's preconditions
# ---------------------------------------------------------------------------
def test_arena_moved_behind_the_games_back_executes_nothing(controllers):
    game = _game("bay", "centralized", controllers)
    game.reset(options={"start": (5, 9)})
    game.arena.reset(options={"start": (6, 8)})
    for a in (STOP, STOP, STOP):
        game.step(a)
    with pytest.raises(PreconditionError, match="reset or stepped outside this game"):
        game.step(STOP)
    assert game.arena.t == 0 and game.arena.state == (6, 8)


def test_controller_for_another_world_is_refused(controllers):
    other = controllers("multi-corridor", "centralized")
    with pytest.raises(ValueError):
        raw_multi_env(MultiGridArena(BAY), controller=other)
    same_size = MultiGridArena(BAY.replace("XX.XX", "XXXXX"))
    with pytest.raises(ValueError, match="another world"):
        raw_multi_env(same_size, controller=controllers("bay", "centralized"))


def test_play_multi_tells_each_learner_its_own_outcome(controllers):
    class Recorder:
        def __init__(self, action):
            self.action, self.outcomes = action, []

        def reset(self, *, seed=None):
            pass

        def act(self, observation):
            return self.action

        def observe(self, outcome):
            self.outcomes.append(outcome)

    game = _game("bay", "factored", controllers, wrapped=True)
    players = {"learner_0": Recorder(RIGHT), "learner_1": Recorder(LEFT)} | fallback_shields(game.unwrapped.controller)
    trace = play_multi(game, players, episodes=2, seed=3, starts=(5, 9))
    assert trace.summary()["collisions"] == 0
    assert all(o.state != -1 for o in players["learner_0"].outcomes)
    assert [o.state for o in players["learner_1"].outcomes][:1] == [9]
    again = play_multi(
        _game("bay", "factored", controllers, wrapped=True),
        {"learner_0": Recorder(RIGHT), "learner_1": Recorder(LEFT)} | fallback_shields(game.unwrapped.controller),
        episodes=2,
        seed=3,
        starts=(5, 9),
    )
    assert [(r.joint, r.applied) for r in trace] == [(r.joint, r.applied) for r in again]


def test_the_two_player_game_and_the_k_learner_game_are_one_loop():
    """raw_env and raw_multi_env run ShieldGame's loop; each gives only its seat world (observations, masks, move)."""
    from shieldgame.game import ShieldGame

    for name in (
        "observe",
        "reset",
        "step",
        "_execute",
        "_check_action",
        "_check_in_sync",
        "render",
        "close",
        "__copy__",
        "__setstate__",
        "last_outcomes",
    ):
        assert getattr(shieldgame.raw_env, name) is getattr(ShieldGame, name), name
        assert getattr(raw_multi_env, name) is getattr(ShieldGame, name), name
    world = MultiGridArena("1...\n.X.a\n")
    single, multi = shieldgame.raw_env(world.learner_arena(0)), raw_multi_env(world)
    assert isinstance(single, ShieldGame) and isinstance(multi, ShieldGame)
    assert single.learners == multi.learners == ["learner"] and single.shields == multi.shields == ["shield"]


@settings(max_examples=20)
@given(seed=st.integers(0, 2**16))
def test_one_learner_game_plays_as_the_two_player_game(seed):
    """k = 1: the same observations, masks, rewards and step records as shieldgame.raw_env on the learner's world."""
    world = MultiGridArena("@gate_open: 3\n1..X\n.#D.\n...a\n", max_steps=30)
    multi = raw_multi_env(world)
    single = shieldgame.raw_env(world.learner_arena(0))
    rng = np.random.default_rng(seed)
    multi.reset()
    single.reset(options={"start": world.starts[0]})
    for _ in range(40):
        if not single.agents or not multi.agents:
            assert not single.agents and not multi.agents
            break
        agent = single.agent_selection
        assert multi.agent_selection == agent
        if single.terminations[agent] or single.truncations[agent]:
            assert multi.terminations[agent] or multi.truncations[agent]
            single.step(None)
            multi.step(None)
            continue
        seen, expected = multi.observe(agent), single.observe(agent)
        assert set(seen) == set(expected)
        for key in expected:
            assert np.array_equal(seen[key], expected[key]), (agent, key)
        mask = expected["action_mask"]
        action = int(rng.choice(np.flatnonzero(mask)))
        single.step(action)
        multi.step(action)
        assert multi.rewards == single.rewards
        if agent == "shield":
            record, expected_record = multi.infos["shield"], single.infos["shield"]
            for key in (
                "state",
                "next_state",
                "t",
                "proposed",
                "applied",
                "intervened",
                "verified_safe",
                "collision",
                "goal",
            ):
                assert record[key] == expected_record[key], key


def test_a_game_owns_its_world(controllers):
    import copy

    world = MultiGridArena(BAY)
    game = raw_multi_env(world, controller=controllers("bay", "centralized"))
    with pytest.raises(ValueError, match="already held"):
        raw_multi_env(world, controller=controllers("bay", "centralized"))
    with pytest.raises(ValueError, match="copy.copy"):
        copy.copy(game)
    twin = copy.deepcopy(game)  # copies the world with the game
    assert twin.arena is not world
    game.close()
    other = raw_multi_env(world, controller=controllers("bay", "centralized"))  # released: a new game may hold it
    other.reset()
    other.close()
    with pytest.raises(ValueError):
        wrapped = multi_env(MultiGridArena(BAY), controller=controllers("bay", "centralized"))
        copy.copy(wrapped)


@settings(max_examples=30)
@given(seed=st.integers(0, 2**16), k=st.integers(2, 5), enforce=st.booleans())
def test_every_seat_mask_is_the_controllers_answer_mask(seed, k, enforce):
    """The game asks the controller once per seat and answer, without re-checking the joint state: its masks must be
    answer_mask's own, for the seat to move and for every seat observed out of turn, shielded or not."""
    world = random_multi_map(5, 5, k, seed, gates=1, gate_open=2, max_steps=25)
    controller = FactoredController.for_arena(world)
    game = raw_multi_env(world, controller=controller, enforce_safety=enforce)
    rng = np.random.default_rng(seed)
    game.reset(seed=seed)
    for _ in range(60):
        if not game.agents:
            break
        agent = game.agent_selection
        if game.terminations[agent] or game.truncations[agent]:
            game.step(None)
            continue
        joint = game.joint
        for i, name in enumerate(game.shields):
            seen = game.observe(name)["safe_mask"]
            if joint[i] == -1:
                assert not seen.any()
                continue
            # The controller reads answers not given yet as stop; the game's answers say -1 for them.
            expected = controller.answer_mask(joint, game.t, [STOP if a == -1 else a for a in game.answers[:i]])
            assert np.array_equal(seen, expected.astype(np.int8)), (name, joint, game.answers)
        mask = game.observe(agent)["action_mask"]
        game.step(int(rng.choice(np.flatnonzero(mask))) if mask.any() else STOP)
        if agent.startswith("shield") and game.last_step is not None and game.cycles:
            step = game.last_step
            assert step["verified_safe"] == controller.is_safe_joint(step["joint"], step["t"], step["joint_applied"])
