"""The episode bound by simulation: hazard rate <= p in real gymnasium episodes, for a random and a hostile proposer.

``ShieldedEnv(arena, risk_budget=p)`` on small random slippery FrozenLake
maps, each step a real ``FrozenLake-v1`` step (gymnasium's own sampler).
The random proposer proposes uniformly; the adversarial one proposes the
riskiest action the budget allows (the least value, read from the game's
memory), which spends the budget as fast as the shield lets it. The
observed hazard rate must not exceed p beyond its Clopper-Pearson interval
(95 %, Bonferroni-corrected over the settings), and the budgets are large
enough that the adversary gets near p (the test could see a bound broken).
"""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium.envs.toy_text.frozen_lake import generate_random_map

from shieldgame import ShieldedEnv
from shieldgame.arenas.toy_text import ToyTextArena
from shieldgame.metrics import clopper_pearson

#: (map size, map seed, risk budget p)
SETTINGS = [(4, 0, 0.3), (4, 1, 0.5)]
EPISODES = 1000
#: proposers x settings, for the Bonferroni correction
INTERVALS = 2 * len(SETTINGS)


def _hazard_rate(size: int, seed: int, p: float, adversarial: bool) -> tuple[int, float]:
    arena = ToyTextArena(
        "FrozenLake-v1", desc=generate_random_map(size=size, p=0.8, seed=seed), is_slippery=True, max_steps=40
    )
    env = ShieldedEnv(arena, risk_budget=p)
    game, controller = env.game, env.controller
    rng = np.random.default_rng(seed)
    hazards = 0
    for episode in range(EPISODES):
        env.reset(seed=episode)
        while True:
            if adversarial:
                allowed = np.flatnonzero(env.action_masks() if env.mode == "mask" else game.safe_mask())
                values = controller.action_values(game.state_index, game.t, game.memory)
                action = int(allowed[np.argmin(values[allowed])])
            else:
                action = int(rng.integers(arena.n_actions))
            _, _, terminated, truncated, info = env.step(action)
            assert info["risk_budget"] >= 0.0
            if terminated or truncated:
                hazards += bool(info["collision"])
                break
    env.close()
    return hazards, hazards / EPISODES


@pytest.mark.parametrize("adversarial", [False, True], ids=["random", "adversarial"])
def test_the_episode_hazard_rate_stays_within_the_budget(adversarial: bool) -> None:
    rates = []
    for size, seed, p in SETTINGS:
        hazards, rate = _hazard_rate(size, seed, p, adversarial)
        low, _ = clopper_pearson(hazards, EPISODES, 1.0 - 0.05 / INTERVALS)
        assert low <= p, f"map {size}x{size} seed {seed}, p={p}: {hazards}/{EPISODES} episodes met a hazard"
        rates.append(rate / p)
    assert max(rates) > 0.5  # the budget is spent, not hoarded: a broken bound could show here
