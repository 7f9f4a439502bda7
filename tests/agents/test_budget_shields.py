"""The fallback and predictive shields over the risk budget: every applied action is one the budget allows.

The game refuses a shield move outside ``allowed(state, t, memory)``, so a
run with no refused move and every step ``verified_safe`` is a run in which
the shield always answered within the budget. The fallback shield decides
as the view's default seat does (same trajectories from the same seeds);
the predictive shield plans with the budget's memoryless planning
controller and chooses among the actions the memory allows; the registry's
named shields take ``risk_budget``.
"""

from __future__ import annotations

import numpy as np
import pytest

import shieldgame
from shieldgame import ShieldedEnv
from shieldgame.agents import DynaQ, DynaQConfig, FallbackShield, PredictiveConfig, PredictiveShield, make_shielded_env
from shieldgame.agents.simple import RandomAgent
from shieldgame.arenas.toy_text import ToyTextArena
from shieldgame.episode_loop import Trace
from shieldgame.risk_budget import RiskBudgetController


def _lake() -> ToyTextArena:
    return ToyTextArena("FrozenLake-v1", map_name="4x4", is_slippery=True, max_steps=40)


def _every_step_within_the_budget(game, learner, shield, episodes: int) -> Trace:
    trace = shieldgame.play(game, {"learner": learner, "shield": shield}, episodes=episodes, seed=0)
    assert not any(r.illegal for r in trace)
    assert all(r.verified_safe for r in trace)  # the applied action was in the budget's mask
    return trace


def test_the_fallback_shield_answers_within_the_budget() -> None:
    arena = _lake()
    game = shieldgame.raw_env(arena, risk_budget=0.2)
    shield = FallbackShield(game.controller)
    assert shield.takes_memory
    trace = _every_step_within_the_budget(game, RandomAgent(arena.n_actions, seed=1), shield, 60)
    assert any(r.intervened for r in trace)  # the budget replaced some proposals


def test_the_fallback_shield_in_the_view_is_the_default_seat() -> None:
    def run(view: ShieldedEnv) -> list[tuple]:
        rng = np.random.default_rng(0)
        steps = []
        for episode in range(20):
            view.reset(seed=episode)
            done = False
            while not done:
                _, _, terminated, truncated, info = view.step(int(rng.integers(4)))
                steps.append((info["state"], info["proposed"], info["applied"], info["risk_budget"]))
                done = terminated or truncated
        return steps

    controller = RiskBudgetController.for_arena(_lake(), 0.2)
    explicit = run(ShieldedEnv(_lake(), FallbackShield(controller), controller=controller))
    assert explicit == run(ShieldedEnv(_lake(), risk_budget=0.2))


def test_the_fallback_shield_refuses_an_observation_without_the_memory() -> None:
    shield = FallbackShield(RiskBudgetController.for_arena(_lake(), 0.2))
    with pytest.raises(ValueError, match="memory"):
        shield.act({"observation": np.array([0, 1, 0])})


@pytest.mark.parametrize("planner", ["sampler", "converged"])
def test_the_predictive_shield_chooses_within_the_budget(planner: str) -> None:
    arena = _lake()
    game = shieldgame.raw_env(arena, risk_budget=0.1)
    learner = DynaQ(arena.n_states, arena.n_actions, DynaQConfig(planning_steps=5, epsilon=0.3), seed=0)
    shield = PredictiveShield(
        game.controller, learner, PredictiveConfig(horizon=1, planning_steps=50, seed=0, planner=planner, max_sweeps=50)
    )
    trace = _every_step_within_the_budget(game, learner, shield, 30)
    assert any(r.diagnostics.get("planned") for r in trace)


def test_the_registry_builds_named_shields_over_a_budget() -> None:
    view = make_shielded_env(_lake(), "fallback", risk_budget=0.2)
    assert isinstance(view.controller, RiskBudgetController) and view.controller.risk_budget == 0.2
    view.reset(seed=0)
    view.step(1)
    with pytest.raises(ValueError, match="unshielded view"):
        make_shielded_env(_lake(), "none", risk_budget=0.2)
