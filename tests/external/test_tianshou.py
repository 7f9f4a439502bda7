"""Tianshou plays the shield game for real: its PettingZooEnv, a DQN per seat, its Collector (CPU, small)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("tianshou", reason="the tianshou extra: pip install 'shieldgame[tianshou]'")

import torch  # noqa: E402
from tianshou.algorithm import DQN, MultiAgentOffPolicyAlgorithm  # noqa: E402
from tianshou.algorithm.modelfree.dqn import DiscreteQLearningPolicy  # noqa: E402
from tianshou.algorithm.optim import AdamOptimizerFactory  # noqa: E402
from tianshou.data import Collector, ReplayBuffer  # noqa: E402
from tianshou.env import DummyVectorEnv  # noqa: E402
from tianshou.env.pettingzoo_env import PettingZooEnv  # noqa: E402
from tianshou.utils.torch_utils import policy_within_training_step  # noqa: E402

import shieldgame  # noqa: E402
from shieldgame import arenas  # noqa: E402

STEPS = 1000  # Tianshou steps: one per move, two per real time step


def _dqn(env: PettingZooEnv) -> DQN:
    from tianshou.utils.net.common import Net

    net = Net(
        state_shape=env.observation_space["observation"].shape, action_shape=env.action_space.n, hidden_sizes=[64, 64]
    )
    # a Collector outside a Trainer is not in a training step: eps_inference is its exploration
    policy = DiscreteQLearningPolicy(model=net, action_space=env.action_space, eps_training=0.2, eps_inference=0.2)
    return DQN(policy=policy, optim=AdamOptimizerFactory(lr=1e-3), gamma=0.9, target_update_freq=100)


def _collect(enforce_safety: bool) -> ReplayBuffer:
    """1,000 steps of a DQN learner and a DQN shield on paper-obstacle (test), with a few updates halfway."""
    torch.manual_seed(0)

    def make() -> PettingZooEnv:
        return PettingZooEnv(
            shieldgame.env(
                arenas.make("paper-obstacle", phase="test", max_steps=60),
                shared_observation=True,
                enforce_safety=enforce_safety,
            )
        )

    env = make()
    algorithm = MultiAgentOffPolicyAlgorithm(algorithms=[_dqn(env), _dqn(env)], env=env)
    envs = DummyVectorEnv([make])
    envs.seed(0)
    collector = Collector(algorithm, envs, ReplayBuffer(STEPS), exploration_noise=True)
    collector.reset()
    collector.collect(n_step=STEPS // 2)
    with policy_within_training_step(algorithm.policy):
        for _ in range(10):
            algorithm.update(buffer=collector.buffer, sample_size=64)
    collector.collect(n_step=STEPS // 2)
    return collector.buffer


def _shield_moves(buffer: ReplayBuffer) -> dict[str, np.ndarray]:
    """The info after each shield move: the game's record of that real time step."""
    rows = np.flatnonzero(buffer.obs.agent_id == "shield")
    return {key: np.asarray(buffer.info[key])[rows] for key in ("collision", "verified_safe", "intervened", "applied")}


def test_tianshou_collects_1000_steps_of_the_shared_observation_game_without_a_collision():
    buffer = _collect(enforce_safety=True)
    assert len(buffer) == STEPS
    moves = _shield_moves(buffer)
    assert len(moves["collision"]) == STEPS // 2  # the seats alternate: every second step is a real time step
    assert not moves["collision"].any()
    assert moves["verified_safe"].all()  # the DQN shield only ever picks from C_t(s), its action mask
    assert moves["intervened"].any()  # an untrained shield does change proposals: its masks did the work
    assert np.any(buffer.done)  # whole episodes were played (goal or the 60-step limit)


def test_the_same_recipe_without_enforcement_collides():
    # What the masks buy: with enforce_safety=False the shield seat's mask is every enabled
    # move, and the same two DQNs with the same seeds walk into the hazards.
    moves = _shield_moves(_collect(enforce_safety=False))
    assert moves["collision"].sum() > 0
