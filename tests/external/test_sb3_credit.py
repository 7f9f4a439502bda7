"""Stable-Baselines3's DQN with the credit replay buffer, trained for real (CPU, a few thousand steps).

What the buffer holds is compared with a log of the view's own steps,
written by a wrapper between the view and the DQN: under ``"both"`` every
intervened step is there twice (the applied action with the world's reward,
the proposal under the penalty), under ``"applied"`` once with the applied
action, under ``"proposed"`` once with the proposal and the step's reward.
"""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
import torch
from stable_baselines3 import DQN

from shieldgame import SafetyController, ShieldedEnv, arenas
from shieldgame.agents import FallbackShield
from shieldgame.agents.sb3_credit import CreditReplayBuffer

STEPS = 3000
PENALTY = 2.0


class _Log(gymnasium.Wrapper):
    """Every step as (state, proposed, applied, world reward, step reward, next state, episode over)."""

    def __init__(self, env: gymnasium.Env) -> None:
        super().__init__(env)
        self.steps: list[tuple[int, int, int, float, float, int, bool]] = []

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.steps.append(
            (
                info["state"],
                info["proposed"],
                info["applied"],
                info["world_reward"],
                float(reward),
                info["next_state"],
                bool(terminated or truncated),
            )
        )  # SB3's done
        return obs, reward, terminated, truncated, info


def _expected(steps, credit: str) -> list[tuple[int, int, float, int, bool]]:
    rows = []
    for s, p, a, world, reward, s2, done in steps:
        if p == a:
            rows.append((s, a, reward, s2, done))
        elif credit == "applied":
            rows.append((s, a, world, s2, done))
        elif credit == "proposed":
            rows.append((s, p, reward, s2, done))
        else:
            rows += [(s, a, world, s2, done), (s, p, reward - PENALTY, s2, done)]
    return rows


@pytest.mark.parametrize("credit", ["both", "applied", "proposed"])
def test_the_credit_replay_buffer_stores_what_the_view_credits(credit: str) -> None:
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        arena = arenas.make("paper-obstacle", phase="test", max_steps=100)
        view = ShieldedEnv(
            arena,
            FallbackShield(SafetyController.for_arena(arena)),
            observation="onehot",
            credit=credit,
            proposal_penalty=PENALTY,
            intervention_reward=-0.5,
        )
        log = _Log(view)
        dqn = DQN(
            "MlpPolicy",
            log,
            replay_buffer_class=CreditReplayBuffer,
            buffer_size=2 * STEPS,
            learning_starts=500,
            exploration_fraction=0.8,
            seed=0,
            device="cpu",
        )
        dqn.learn(STEPS)
    finally:
        torch.set_num_threads(threads)
    buffer = dqn.replay_buffer
    n = buffer.pos
    stored = [
        (
            int(np.argmax(buffer.observations[i, 0])),
            int(buffer.actions[i, 0, 0]),
            float(buffer.rewards[i, 0]),
            int(np.argmax(buffer.next_observations[i, 0])),
            bool(buffer.dones[i, 0]),
        )
        for i in range(n)
    ]
    expected = _expected(log.steps, credit)
    replaced = sum(p != a for _, p, a, *_ in log.steps)
    assert len(log.steps) == STEPS and replaced > 0
    assert len(stored) == len(expected) == STEPS + (replaced if credit == "both" else 0)
    for got, want in zip(stored, expected):
        assert got[:2] == want[:2] and got[3:] == want[3:] and got[2] == pytest.approx(want[2])
    if credit == "both":  # the proposal transitions are in the buffer, under the penalty
        proposals = {(s, p) for s, p, a, *_ in log.steps if p != a}
        assert proposals <= {(s, a) for s, a, *_ in stored}


def test_the_credit_replay_buffer_refuses_what_it_cannot_store() -> None:
    view = ShieldedEnv("paper-obstacle", None, observation="onehot")
    with pytest.raises(ValueError, match="optimize_memory_usage=False"):
        DQN(
            "MlpPolicy",
            view,
            replay_buffer_class=CreditReplayBuffer,
            optimize_memory_usage=True,
            replay_buffer_kwargs={"handle_timeout_termination": False},
            device="cpu",
        )
    with pytest.raises(ValueError, match="n_envs=1"):
        CreditReplayBuffer(10, view.observation_space, view.action_space, device="cpu", n_envs=2)
    buffer = CreditReplayBuffer(10, view.observation_space, view.action_space, device="cpu")
    obs = view.observation_space.sample()[None]
    with pytest.raises(ValueError, match="needs the info\\['credited'\\]"):
        buffer.add(obs, obs, np.array([[0]]), np.array([0.0]), np.array([False]), [{}])
    with pytest.raises(ValueError, match="is not the view's proposal"):
        buffer.add(
            obs, obs, np.array([[1]]), np.array([0.0]), np.array([False]), [{"credited": ((0, 0.0),), "proposed": 0}]
        )
