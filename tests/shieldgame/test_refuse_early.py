"""Refused up front: an exact game with no winnable start, an infeasible risk budget, and the budget's own misuse.

An exact shield over a world where no start state has a sure strategy has
nothing to promise; the game says so when it is built (not at the first
reset), naming every start with its least achievable risk and the risk
budget or δ that would work, and those numbers do work. A world with some
bad starts builds, and a reset onto one raises the same kind of message.
An infeasible risk budget is an exception at construction, also under
``python -O`` (no ``assert``).
"""

from __future__ import annotations

import math
import re
import subprocess
import sys

import gymnasium
import numpy as np
import pytest

import shieldgame
from shieldgame import PreconditionError, ProbabilisticController, SafetyController, ShieldedEnv
from shieldgame.agents import FallbackShield
from shieldgame.arenas.toy_text import ToyTextArena
from shieldgame.risk_budget import InfeasibleBudget

TRAPPED = ["HHH", "HSH", "HGH"]  # slippery: every move from the start may slide into a hole


def _trapped() -> ToyTextArena:
    return ToyTextArena("FrozenLake-v1", desc=TRAPPED, is_slippery=True)


def _two_starts() -> ToyTextArena:
    """The stock 4x4 slippery lake drawing its start from state 0 (in dom(C_0)) and state 4 (not)."""
    env = gymnasium.make("FrozenLake-v1", map_name="4x4", is_slippery=True)
    distribution = np.zeros(16)
    distribution[[0, 4]] = 0.5
    env.unwrapped.initial_state_distrib = distribution
    return ToyTextArena(env)


def _numbers(message: str) -> tuple[float, float]:
    budget = float(re.search(r"risk_budget=([0-9.e-]+)\)", message).group(1))
    delta = float(re.search(r"delta <= ([0-9.e-]+)", message).group(1))
    return budget, delta


@pytest.mark.parametrize(
    "build",
    [
        lambda arena: shieldgame.raw_env(arena),
        lambda arena: shieldgame.env(arena),
        lambda arena: ShieldedEnv(arena, FallbackShield(SafetyController.for_arena(arena))),
    ],
    ids=["raw_env", "env", "ShieldedEnv"],
)
def test_no_winnable_start_is_refused_at_construction(build) -> None:
    arena = _trapped()
    with pytest.raises(PreconditionError, match=r"no start state .* is in dom\(C_0\)") as refused:
        build(arena)
    message = str(refused.value)
    assert "state 4: least achievable risk 0.666667" in message
    budget, delta = _numbers(message)
    assert budget >= 2 / 3 and delta <= 1 / 3
    # the numbers it names work: a budget game builds and plays, a δ-controller allows something there
    view = ShieldedEnv(arena, risk_budget=budget)  # the refused game never held the arena
    view.reset(seed=0)
    view.step(0)
    view.close()
    controller = ProbabilisticController.for_arena(arena, delta=delta, horizon=math.inf)
    assert not controller.unmet_states(0)[4]


def test_the_unshielded_baseline_still_builds_where_nothing_is_winnable() -> None:
    arena = _trapped()
    game = shieldgame.raw_env(arena, enforce_safety=False)
    game.reset(seed=0)
    game.close()
    ShieldedEnv(arena).close()  # no shield: the baseline


def test_some_bad_starts_build_and_a_reset_onto_one_raises() -> None:
    arena = _two_starts()
    game = shieldgame.raw_env(arena)
    game.reset(options={"start": 0})
    with pytest.raises(PreconditionError, match=r"state 4 at t=0, which is not in dom\(C_0\)") as refused:
        game.reset(options={"start": 4})
    assert "state 4: least achievable risk" in str(refused.value)
    budget, _ = _numbers(str(refused.value))
    game.close()
    view = ShieldedEnv(arena, risk_budget=budget)
    view.reset(options={"start": 4})  # the named budget is feasible at the bad start
    view.close()


def test_an_infeasible_budget_is_refused_when_the_view_or_game_is_built() -> None:
    arena = _trapped()
    for build in (lambda: ShieldedEnv(arena, risk_budget=0.5), lambda: shieldgame.env(arena, risk_budget=0.5)):
        with pytest.raises(InfeasibleBudget, match=r"risk budget 0.5 is below .* state 4: 0.666667"):
            build()
    shieldgame.raw_env(arena, risk_budget=0.7).close()  # the refusals left the arena free


def test_a_budget_with_some_bad_starts_builds_and_refuses_the_reset() -> None:
    arena = _two_starts()
    least_at_4 = shieldgame.raw_env(arena, risk_budget=1.0).controller.least_risk(4)
    arena = _two_starts()
    view = ShieldedEnv(arena, risk_budget=least_at_4 / 2)
    view.reset(options={"start": 0})
    with pytest.raises(InfeasibleBudget, match="from state 4"):
        view.reset(options={"start": 4})


def test_the_budget_refusal_is_no_assert() -> None:
    code = (
        "from shieldgame.arenas.toy_text import ToyTextArena\n"
        "from shieldgame.risk_budget import RiskBudgetController, InfeasibleBudget\n"
        f"arena = ToyTextArena('FrozenLake-v1', desc={TRAPPED!r}, is_slippery=True)\n"
        "try:\n    RiskBudgetController.for_arena(arena, 0.1)\nexcept InfeasibleBudget:\n    print('refused')\n"
    )
    out = subprocess.run([sys.executable, "-O", "-c", code], capture_output=True, text=True, timeout=600)
    assert out.stdout.strip() == "refused", out.stderr[-2000:]


def test_the_game_refuses_a_shield_move_over_the_budget() -> None:
    arena = _trapped()
    game = shieldgame.raw_env(arena, risk_budget=0.7)
    game.reset(seed=0)
    game.step(3)
    mask = game.observe("shield")["action_mask"]
    # left, down and right slide into the goal with 1/3 (risk 2/3 <= 0.7); up slides into a hole surely
    assert mask.tolist() == [1, 1, 1, 0]
    with pytest.raises(ValueError, match="illegal move by shield"):
        game.step(3)
    assert game.cycles == 0  # nothing was executed
    game.step(1)
    assert game.cycles == 1 and game.last_step["risk_budget"] >= 0.0


def test_misuse_of_the_budget_options_is_named() -> None:
    arena = _trapped()
    with pytest.raises(ValueError, match="controller or risk_budget, not both"):
        shieldgame.raw_env(arena, controller=SafetyController.for_arena(arena), risk_budget=0.7)
    with pytest.raises(ValueError, match="needs enforce_safety=True"):
        shieldgame.raw_env(arena, risk_budget=0.7, enforce_safety=False)
    with pytest.raises(ValueError, match="observe_budget=True needs a risk budget"):
        ShieldedEnv("paper-obstacle", observe_budget=True)
