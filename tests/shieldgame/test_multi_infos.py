"""The k-learner game's step infos (each record once) and its reset option ``start``."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shieldgame.arenas import LEFT, RIGHT, STOP, MultiGridArena
from shieldgame.arenas.multi import random_multi_map
from shieldgame.multi_game import raw_multi_env

CORRIDOR = "XXXX.XXXX\n1b.....a2\nXXXXXXXXX\n"
RESET_FORM = {"state", "t", "joint"}


@settings(max_examples=25)
@given(seed=st.integers(0, 2**16), k=st.integers(1, 4), shared=st.booleans())
def test_a_loop_reading_last_before_every_move_sees_each_step_record_once(seed, k, shared):
    """Summing ``intervened`` over what last() shows counts every intervention once: the test's own count of the
    answers it gave that differ from the proposals it gave (dead seats stepping out included)."""
    world = random_multi_map(5, 5, k, seed, gates=1, gate_open=2, max_steps=30)
    game = raw_multi_env(world, structure="factored", shared_observation=shared)
    rng = np.random.default_rng(seed)
    counted = interventions = records_seen = records_made = 0
    for episode in range(2):
        game.reset(seed=seed + episode)
        proposals: dict[int, int] = {}
        for agent in game.agent_iter():
            _, _, terminated, truncated, info = game.last()
            if "intervened" in info:
                counted += info["intervened"]
                records_seen += 1
            else:
                assert set(info) - {"action_mask", "safe_mask"} == RESET_FORM
            if terminated or truncated:
                game.step(None)
                continue
            i = game._index[agent]
            mask = game.legal_mask(agent)
            # Shields answer the proposal when they may, else a random safe answer: some interventions.
            if agent in game.shields and mask[proposals[i]] and rng.random() < 0.7:
                action = proposals[i]
            else:
                action = int(rng.choice(np.flatnonzero(mask)))
            if agent in game.learners:
                proposals[i] = action
            else:
                interventions += action != proposals[i]
            cycles = game.cycles
            game.step(action)
            if game.cycles != cycles:
                records_made += sum(1 for o in game.last_outcomes if o is not None)
    assert records_seen == records_made
    assert counted == interventions


def test_the_record_stays_on_both_seats_until_the_learners_next_move():
    world = MultiGridArena(CORRIDOR)
    game = raw_multi_env(world, structure="centralized")
    game.reset(options={"start": (12, 14)})
    for action in (RIGHT, STOP, RIGHT, STOP):
        game.step(action)
    assert game.infos["learner_0"]["applied"] == game.infos["shield_0"]["applied"] == RIGHT
    assert game.infos["learner_0"] is not game.infos["shield_0"]  # each seat its own dict
    game.step(STOP)  # learner 0 proposes: its record ends on both its seats, learner 1's does not
    assert set(game.infos["learner_0"]) == set(game.infos["shield_0"]) == RESET_FORM
    assert game.infos["shield_0"] == {"state": 13, "t": 1, "joint": (13, 14)}
    assert game.infos["learner_1"]["applied"] == game.infos["shield_1"]["applied"] == STOP
    game.step(LEFT)
    assert set(game.infos["shield_1"]) == RESET_FORM


def test_start_is_the_one_spelling_and_starts_still_works():
    world = MultiGridArena(CORRIDOR)
    game = raw_multi_env(world, structure="factored")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the new spelling warns about nothing
        game.reset(options={"start": (12, 14)})
    assert game.joint == (12, 14)
    with pytest.warns(DeprecationWarning, match="'starts' is deprecated.*use 'start'"):
        game.reset(options={"starts": (11, 15)})
    assert game.joint == (11, 15)
    with pytest.raises(ValueError, match="one option"):
        game.reset(options={"start": (12, 14), "starts": (12, 14)})
    with pytest.raises(ValueError, match="one cell per learner"):
        game.reset(options={"start": 12})
    with pytest.warns(UserWarning, match="ignoring unknown reset options \\['begin'\\]"):
        game.reset(options={"begin": 1})


def test_one_learner_takes_a_single_start_cell_as_the_two_player_game():
    world = MultiGridArena("1...\n.X.a\n")
    game = raw_multi_env(world)
    game.reset(options={"start": 2})
    assert game.joint == (2,)
    game.reset(options={"start": (3,)})
    assert game.joint == (3,)
