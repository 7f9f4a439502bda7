"""The risk budget through the game's and the view's APIs: conformance, the memory in observations and infos.

PettingZoo's ``api_test`` and Gymnasium's ``check_env`` on the budget game
and view (the shield's observation gains a ``"memory"`` entry inside its
space); the memory carried by the game is the one ``advance`` gives from
the executed steps; the learner's budget observation, its bins and its
``Box`` column; the mask mode's mask is the budget's.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import api_test

import shieldgame
from shieldgame import ShieldedEnv
from shieldgame.arenas.toy_text import ToyTextArena
from shieldgame.memory_view import BudgetObservation
from shieldgame.risk_budget import RiskBudgetController


def _lake() -> ToyTextArena:
    return ToyTextArena("FrozenLake-v1", map_name="4x4", is_slippery=True, max_steps=30)


def test_the_budget_game_passes_pettingzoos_api_test() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # api_test's style advice (agent names, dict observations)
        api_test(shieldgame.env(_lake(), risk_budget=0.2), num_cycles=100)
        api_test(shieldgame.raw_env(_lake(), risk_budget=0.2), num_cycles=100)


@pytest.mark.parametrize("observation", ["index", "onehot"])
def test_the_budget_view_passes_gymnasiums_check_env(observation: str) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        check_env(
            ShieldedEnv(_lake(), risk_budget=0.2, observation=observation, observe_budget=True), skip_render_check=True
        )


def test_the_game_carries_the_memory_advance_gives() -> None:
    game = shieldgame.raw_env(_lake(), risk_budget=0.2)
    controller = game.controller
    rng = np.random.default_rng(3)
    for episode in range(20):
        game.reset(seed=episode)
        memory = controller.initial_memory(game.state_index, game.t)
        assert game.memory == memory and game.infos["learner"]["risk_budget"] == controller.risk(memory)
        while not (game.terminations["learner"] or game.truncations["learner"]):
            state, t = game.state_index, game.t
            game.step(int(rng.integers(4)))
            shield_obs = game.observe("shield")
            assert game.observation_space("shield").contains(shield_obs)
            assert controller.memory_of(shield_obs["memory"]) == memory  # exact through the float64 vector
            allowed = controller.allowed(state, t, memory)
            assert shield_obs["action_mask"].astype(bool).tolist() == allowed.tolist()
            game.step(int(rng.choice(np.flatnonzero(allowed))))
            step = game.last_step
            assert step["verified_safe"]
            assert step["value"] == controller.action_values(state, t, memory)[step["applied"]]
            memory = controller.advance(memory, state, step["applied"], step["next_state"], t)
            assert game.memory == memory and step["risk_budget"] == controller.risk(memory)


def test_the_learner_sees_its_budget_in_bins_or_as_a_number() -> None:
    index = ShieldedEnv(_lake(), risk_budget=0.2, observe_budget=True, budget_bins=4)
    assert index.observation_space == __import__("gymnasium").spaces.MultiDiscrete([16, 4])
    obs, info = index.reset(seed=0)
    assert obs.tolist() == [0, 3] and info["risk_budget"] == pytest.approx(0.2)  # b = p: the last bin
    bins = BudgetObservation(index.encoding, 0.2, 4)
    assert [bins.bin_of(b) for b in (0.0, 0.049, 0.05, 0.19, 0.2, 0.9)] == [0, 0, 1, 3, 3, 3]
    onehot = ShieldedEnv(_lake(), risk_budget=0.2, observation="onehot", observe_budget=True)
    vector, _ = onehot.reset(seed=0)
    assert vector.shape == (17,) and vector[0] == 1.0 and vector[-1] == np.float32(info["risk_budget"])
    assert BudgetObservation(index.encoding, 0.0, 4).bins == 1  # p = 0: one bin


def test_the_mask_mode_masks_with_the_budget() -> None:
    view = ShieldedEnv(_lake(), risk_budget=0.05, mode="mask")
    rng = np.random.default_rng(0)
    for episode in range(10):
        view.reset(seed=episode)
        done = False
        while not done:
            game = view.game
            expected = view.controller.allowed(game.state_index, game.t, game.memory)
            assert view.action_masks().tolist() == expected.tolist()
            _, _, terminated, truncated, info = view.step(int(rng.choice(np.flatnonzero(expected))))
            assert not info["intervened"]
            done = terminated or truncated


def test_a_finite_horizon_counts_its_steps_and_then_allows_everything() -> None:
    arena = _lake()
    controller = RiskBudgetController.for_arena(arena, 0.05, horizon=3)
    view = ShieldedEnv(arena, controller=controller)
    spent = 0
    for episode in range(20):
        _, info = view.reset(seed=episode)
        assert info["steps_left"] == 3
        for left in (2, 1, 0):
            _, _, terminated, truncated, info = view.step(0)
            assert info["steps_left"] == left
            if terminated or truncated:
                break
        else:
            game = view.game
            assert controller.allowed(game.state_index, game.t, game.memory).tolist() == [True] * 4
            spent += 1
    assert spent > 0
    assert math.isinf(RiskBudgetController.for_arena(arena, 0.05).value_horizon)
