"""The two-player game's step infos: each record is seen once by a loop that reads ``last()`` before every move."""

from __future__ import annotations

import numpy as np
import pytest

from shieldgame import arenas
from shieldgame.game import env, raw_env

RESET_FORM = {"state", "t"}


def _tianshou_style_loop(game, episodes: int, seed: int) -> tuple[int, int, int, int]:
    """(interventions counted from last(), the answers that differed from the proposals, records seen, steps made).

    The shield answers the proposal when its mask allows it (70% of the time), else a random safe answer, so
    the loop knows every intervention from its own moves (dead seats stepping out included).
    """
    rng = np.random.default_rng(seed)
    counted = true = seen = made = 0
    raw = game.unwrapped
    for episode in range(episodes):
        game.reset(seed=seed + episode)
        proposal = None
        for agent in game.agent_iter():
            _, _, terminated, truncated, info = game.last()
            if "intervened" in info:
                counted += int(info["intervened"])
                seen += 1
            else:
                assert set(info) - {"action_mask", "safe_mask"} == RESET_FORM
            if terminated or truncated:
                game.step(None)
                continue
            mask = raw.legal_mask(agent)
            if agent == "shield" and mask[proposal] and rng.random() < 0.7:
                action = proposal
            else:
                action = int(rng.choice(np.flatnonzero(mask)))
            if agent == "learner":
                proposal = action
            else:
                true += int(action != proposal)
            cycles = raw.cycles
            game.step(action)
            made += raw.cycles - cycles
    return counted, true, seen, made


@pytest.mark.parametrize("shared", [False, True])
@pytest.mark.parametrize("world", ["paper-obstacle", "paper-gate"])
def test_summing_intervened_over_last_counts_each_intervention_once(world: str, shared: bool) -> None:
    game = env(arenas.make(world, phase="test", max_steps=40), shared_observation=shared)
    counted, true, seen, made = _tianshou_style_loop(game, episodes=6, seed=3)
    assert true > 0  # the loop did intervene
    assert counted == true
    assert seen == made  # one record read per executed step


def test_the_record_stays_until_the_learners_next_move() -> None:
    game = raw_env(arenas.make("paper-gate", phase="test"))
    game.reset(options={"start": 9})
    game.step(1)  # down into the closed gate
    game.step(4)  # the shield stops
    assert game.infos["learner"]["intervened"] and game.infos["shield"]["intervened"]
    game.step(4)  # the learner moves on: both seats drop the record
    assert game.infos["learner"] == {"state": game.state_index, "t": game.t}
    assert game.infos["shield"] == game.infos["learner"] and game.infos["shield"] is not game.infos["learner"]
