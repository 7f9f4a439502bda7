"""The k-learner game's shared observation (shared_observation, encoding, mask_in: the two-player game's options)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import shieldgame
from shieldgame import arenas
from shieldgame.arenas import MultiGridArena
from shieldgame.arenas.multi import random_multi_map
from shieldgame.multi_game import SHARED_INTERVENTION_COST, multi_env, raw_multi_env

CORRIDOR = "XXXX.XXXX\n1b.....a2\nXXXXXXXXX\n"


def _expected_vector(game, seat: int, n_cells: int) -> np.ndarray:
    """The documented layout, written out by hand for the "index" encoding (a cell is its own number)."""
    k, a = game.n_learners, game.n_actions
    seats = np.zeros(2 * k)
    seats[seat] = 1
    cells = np.zeros(2 * k)
    for i, c in enumerate(game.joint):
        if c >= 0:
            cells[2 * i : 2 * i + 2] = (c, 1)
    proposals = np.zeros(k * a)
    if game.agent_selection.startswith("shield"):
        for i, p in enumerate(game.proposals):
            if p >= 0:
                proposals[i * a + p] = 1
    answers = np.zeros(k * a)
    for i, p in enumerate(game.answers):
        if p >= 0:
            answers[i * a + p] = 1
    clock = [min(game.t / game._world.max_steps, 1.0)]
    return np.concatenate([seats, cells, proposals, answers, clock]).astype(np.float32)


@settings(max_examples=20)
@given(seed=st.integers(0, 2**16), k=st.integers(2, 4), mask_in=st.sampled_from(["observation", "info"]))
def test_every_seat_sees_the_documented_vector_in_one_space(seed, k, mask_in):
    world = random_multi_map(4, 4, k, seed, gates=1, gate_open=2, max_steps=20)
    game = raw_multi_env(world, structure="factored", shared_observation=True, encoding="index", mask_in=mask_in)
    spaces = [game.observation_space(name) for name in game.possible_agents]
    assert all(space == spaces[0] for space in spaces)
    rng = np.random.default_rng(seed)
    game.reset(seed=seed)
    for _ in range(60):
        if not game.agents:
            break
        agent = game.agent_selection
        if game.terminations[agent] or game.truncations[agent]:
            game.step(None)
            continue
        for seat, name in enumerate(game.possible_agents):
            if name not in game.agents:
                continue
            obs = game.observe(name)
            assert game.observation_space(name).contains(obs)
            vector = obs if mask_in == "info" else obs["observation"]
            np.testing.assert_array_equal(vector, _expected_vector(game, seat, world.n_cells))
            mask = obs["action_mask"] if mask_in == "observation" else game.infos[name]["action_mask"]
            expected = game.legal_mask(name) if name == agent else np.zeros(game.n_actions, dtype=np.int8)
            np.testing.assert_array_equal(mask, expected)
            i = game._index[name]
            np.testing.assert_array_equal(game.infos[name]["safe_mask"], game.safe_mask(i))
        mask = game.legal_mask(agent)
        game.step(int(rng.choice(np.flatnonzero(mask))))
        if game.cycles and agent.startswith("shield") and game.last_step is not None:
            assert not any(game.last_step["collisions"]) and game.last_step["verified_safe"]


@settings(max_examples=15)
@given(
    seed=st.integers(0, 2**16),
    encoding=st.sampled_from(["onehot", "rowcol", "index"]),
    mask_in=st.sampled_from(["observation", "info"]),
)
def test_one_learner_shares_the_two_player_games_observation(seed, encoding, mask_in):
    """k = 1: the same shared observation, masks, rewards and infos as shieldgame.raw_env on the learner's world."""
    world = MultiGridArena("@gate_open: 3\n1..X\n.#D.\n...a\n", max_steps=30)
    options = {"shared_observation": True, "encoding": encoding, "mask_in": mask_in}
    multi = raw_multi_env(world, **options)
    single = shieldgame.raw_env(world.learner_arena(0), **options)
    assert multi.observation_space("learner") == single.observation_space("learner")
    assert multi.intervention_cost == single.intervention_cost == SHARED_INTERVENTION_COST
    rng = np.random.default_rng(seed)
    multi.reset()
    single.reset(options={"start": world.starts[0]})
    for _ in range(40):
        if not single.agents:
            assert not multi.agents
            break
        agent = single.agent_selection
        if single.terminations[agent] or single.truncations[agent]:
            single.step(None)
            multi.step(None)
            continue
        for seat in single.agents:
            seen, expected = multi.observe(seat), single.observe(seat)
            if mask_in == "info":
                np.testing.assert_array_equal(seen, expected)
                for key in ("action_mask", "safe_mask"):
                    np.testing.assert_array_equal(multi.infos[seat][key], single.infos[seat][key])
            else:
                assert set(seen) == set(expected)
                for key in expected:
                    np.testing.assert_array_equal(seen[key], expected[key])
        mask = single.legal_mask(agent)
        action = int(rng.choice(np.flatnonzero(mask)))
        single.step(action)
        multi.step(action)
        assert multi.rewards == single.rewards


def test_the_options_are_checked_as_in_the_two_player_game():
    world = MultiGridArena(CORRIDOR)
    with pytest.raises(ValueError, match="mask_in must be one of"):
        raw_multi_env(world, structure="factored", shared_observation=True, mask_in="elsewhere")
    with pytest.raises(ValueError, match="shared_observation=True only"):
        raw_multi_env(world, structure="factored", mask_in="info")
    with pytest.raises(ValueError, match="encoding must be one of"):
        raw_multi_env(world, structure="factored", shared_observation=True, encoding="binary")
    with pytest.raises(ValueError, match="shared_observation"):
        raw_multi_env(world, structure="factored", shared_observation="yes")
    game = raw_multi_env(world, structure="factored", shared_observation=True, intervention_cost=0.0)
    assert game.intervention_cost == 0.0
    game.close()
    assert raw_multi_env(world, structure="factored").intervention_cost == 0.0


def test_the_wrapped_game_ends_on_a_move_outside_the_info_mask():
    """mask_in="info": TerminateIllegalWrapper reads the mask from the info and refuses (never executes) the move."""
    world = MultiGridArena(CORRIDOR)
    game = multi_env(world, structure="centralized", shared_observation=True, mask_in="info")
    game.reset(options={"start": (12, 13)})
    game.step(arenas.STOP)
    game.step(arenas.LEFT)  # learner 1 walks into learner 0
    game.step(arenas.STOP)
    mask = game.infos["shield_1"]["action_mask"]
    assert not mask[arenas.LEFT]
    game.step(arenas.LEFT)
    assert world.state == (12, 13) and world.t == 0
    assert all(game.terminations.values()) and game.rewards["shield_1"] == -1.0
