"""make_learner(...).train() works in every discrete arena: compiled over tabular dynamics, else by stepping the arena.

ToyTextArena (CliffWalking, FrozenLake) and MiniGridArena have no tabular
dynamics (stochastic, or a time-dependent reward); the learners step the
arena itself there, so the world's own dynamics and rewards decide.
"""

from __future__ import annotations

import numpy as np
import pytest

from shieldgame.agents import make_learner
from shieldgame.arenas.toy_text import ToyTextArena


def _greedy_return(learner, arena, seed: int = 0, limit: int = 200) -> tuple[float, bool]:
    learner.training = False
    state, _ = arena.reset(seed=seed)
    total = 0.0
    for _ in range(limit):
        state, reward, terminated, truncated, info = arena.step(learner.act(state))
        total += reward
        if terminated or truncated:
            return total, bool(info["goal"])
    return total, False


def test_dyna_q_through_make_learner_walks_the_cliff_edge_optimally() -> None:
    arena = ToyTextArena("CliffWalking-v1", max_steps=200)
    learner = make_learner("dyna-q", arena, seed=0, episodes=100)  # Table I otherwise
    result = learner.train(arena)
    assert result.episodes == 100 and result.env_steps > 100 and result.updates > result.env_steps
    assert _greedy_return(learner, arena) == (-13.0, True)  # 13 steps along the edge: the optimum


def test_training_by_stepping_is_reproducible_and_learns_frozen_lake() -> None:
    arena = ToyTextArena("FrozenLake-v1", is_slippery=False, max_steps=100)
    a = make_learner("q-learning", arena, seed=3, episodes=200, epsilon=0.3)
    b = make_learner("q-learning", arena, seed=3, episodes=200, epsilon=0.3)
    ra, rb = a.train(arena), b.train(arena)
    assert np.array_equal(a.q, b.q) and np.array_equal(ra.returns, rb.returns)
    assert _greedy_return(a, arena) == (1.0, True)


def test_slippery_worlds_train_on_the_real_sampler() -> None:
    arena = ToyTextArena("FrozenLake-v1", max_steps=50)  # slippery: F is set-valued, training samples the env
    learner = make_learner("dyna-q", arena, seed=0, episodes=30, planning_steps=2)
    result = learner.train(arena)
    assert result.env_steps == int(result.steps.sum()) > 30
    assert learner.model.observed_pairs(np.ones(arena.n_states, dtype=bool))[0].size > 0


def test_minigrid_trains_in_minigrid_itself() -> None:
    pytest.importorskip("minigrid")
    from shieldgame.arenas.minigrid import MiniGridArena

    arena = MiniGridArena("MiniGrid-Empty-5x5-v0")
    learner = make_learner("dyna-q", arena, seed=0, episodes=20, max_steps=60)
    result = learner.train(arena)
    assert result.episodes == 20 and 0 < result.env_steps <= 20 * 60
    # MiniGrid's time-dependent reward (1 - 0.9 * steps / max_steps) comes from MiniGrid itself
    assert any(0.0 < r < 1.0 for r in result.returns)


def test_qnetwork_trains_by_stepping_too() -> None:
    pytest.importorskip("torch")
    arena = ToyTextArena("CliffWalking-v1", max_steps=30)
    learner = make_learner("qnetwork", arena, seed=0, episodes=3, learning_starts=10, batch_size=8)
    result = learner.train(arena)
    assert result.episodes == 3 and result.env_steps == int(result.steps.sum()) > 0
    assert learner.q_table is None and learner.q_values(0).shape == (arena.n_actions,)
