"""The worlds of ``shieldgame learn``: each with its shield's controller, its starts and its optimal return.

* ``cliff``: gymnasium's CliffWalking-v1 (one start, the exact shield);
* ``paper-obstacle``, ``paper-gate``: the paper arenas' test phases (six starts each);
* ``gated-corridor``: a one-cell corridor between two hazard rows whose three
  gates open at t = 14, 18 and 22 (``arenas/maps/gated-corridor.txt``): the
  learner sees only its cell, so it must learn to wait without seeing why;
* ``lavagap``: MiniGrid's LavaGapS7 (gap layout 0), learned from scratch;
* ``lake``: a random slippery 8x8 FrozenLake (``generate_random_map(8, p=0.8,
  seed=0)``) under a δ-shield (:class:`shieldgame.ProbabilisticController`,
  δ = :data:`LAKE_DELTA`, H = :data:`LAKE_HORIZON`): its promise is per
  decision, so a hole is entered on at most a 1 - δ share of the steps in
  expectation; the experiment reports the rate against that.

The optimal return of a start is an oracle that does not use the learners: the
return of a shortest hazard-free path (:func:`shieldgame.arenas.paths.optimal_path`,
replayed in the world itself) on the deterministic worlds, and the best
success probability within the episode's step limit (value iteration over
gymnasium's own transition table) on the lake.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

#: the worlds, in the order of the tables
WORLDS = ("cliff", "paper-obstacle", "paper-gate", "gated-corridor", "lavagap", "lake")
#: the episode cap while learning and deploying (MiniGrid keeps its own, 4 x 7 x 7 = 196)
MAX_STEPS = 200
#: the lake's δ-shield: P(no hole within H steps) >= δ for every applied action
LAKE_DELTA = 0.99
#: the δ-shield's horizon H
LAKE_HORIZON = 10
#: the lake is stochastic: its greedy policy is measured over this many episodes (checkpoints: a tenth)
LAKE_EVAL_EPISODES = 50


@dataclass
class World:
    """One world of the experiment: what the learner plays in and what its policy is measured against."""

    name: str
    arena: Any
    controller: Any
    starts: list[int]
    #: episodes of each greedy deployment per start (the stochastic lake needs several)
    repeats: int = 1
    #: the per-step hazard promise of a δ-shield (1 - δ), None for an exact shield
    hazard_promise: float | None = None


def make_world(name: str) -> World:
    """The world ``name`` (one of :data:`WORLDS`), freshly built: a game binds its arena, so each use builds one."""
    from shieldgame import SafetyController, arenas

    if name == "cliff":
        from shieldgame.arenas.toy_text import ToyTextArena

        arena = ToyTextArena("CliffWalking-v1", max_steps=MAX_STEPS)
        return World(name, arena, SafetyController.for_arena(arena, fallback=arena.fallback_action), [36])
    if name == "lavagap":
        from shieldgame.arenas.minigrid import MiniGridArena

        arena = MiniGridArena("MiniGrid-LavaGapS7-v0", layout_seed=0)
        start, _ = arena.reset()
        return World(name, arena, SafetyController.for_arena(arena, fallback=arena.fallback_action), [int(start)])
    if name == "lake":
        return _lake()
    if name not in WORLDS:
        raise ValueError(f"world must be one of {list(WORLDS)}, got {name!r}")
    arena = arenas.make(name, phase="test", max_steps=MAX_STEPS)
    return World(name, arena, SafetyController.for_arena(arena), [int(c) for c in arena.start_cells])


def _lake() -> World:
    from gymnasium.envs.toy_text.frozen_lake import generate_random_map

    from shieldgame import ProbabilisticController
    from shieldgame.arenas.toy_text import ToyTextArena

    desc = generate_random_map(size=8, p=0.8, seed=0)
    arena = ToyTextArena("FrozenLake-v1", desc=desc, is_slippery=True, max_episode_steps=MAX_STEPS)
    controller = ProbabilisticController.for_arena(arena, delta=LAKE_DELTA, horizon=LAKE_HORIZON)
    starts = [int(s) for s in arena.start_cells]
    return World("lake", arena, controller, starts, repeats=LAKE_EVAL_EPISODES, hazard_promise=1 - LAKE_DELTA)


def optimal_return(name: str) -> float:
    """The mean over the world's starts of the best return an episode can have (the oracle of the module docstring)."""
    world = make_world(name)
    if name == "lake":
        return _lake_success(world.arena, world.starts)
    from shieldgame.arenas.paths import optimal_path

    returns = []
    for start in world.starts:
        path = optimal_path(world.arena, start, max_steps=MAX_STEPS)
        if path is None:
            raise ValueError(f"world {name!r}: no hazard-free path to a goal from start {start}")
        returns.append(_replay(make_world(name), start, path))
    return float(np.mean(returns))


class _Scripted:
    """A player that proposes the actions leading along a path of cells (the oracle's replay)."""

    def __init__(self, successors: np.ndarray, path: list[int]) -> None:
        self.successors, self.path, self.i = successors, path, 0

    def reset(self, *, seed: int | None = None) -> None:
        self.i = 0

    def act(self, observation: Any) -> int:
        here, there = self.path[self.i], self.path[self.i + 1]
        return int(np.flatnonzero(self.successors[here, :, 0] == there)[0])

    def observe(self, outcome: Any) -> None:
        self.i += 1


def _replay(world: World, start: int, path: list[int]) -> float:
    """The return of walking ``path`` from ``start`` in the world itself (no shield needed: the path is safe)."""
    from shieldgame import play
    from shieldgame.agents import PassThroughShield
    from shieldgame.game import raw_env

    total = [0.0]

    def add(record: Any, outcome: Any) -> None:
        total[0] += outcome.reward

    game = raw_env(world.arena, controller=world.controller, enforce_safety=False)
    player = _Scripted(np.asarray(world.arena.successors()), path)
    try:
        play(game, {"learner": player, "shield": PassThroughShield()}, episodes=1, seed=0, starts=start, on_step=add)
    finally:
        game.close()
    return total[0]


def _lake_success(arena: Any, starts: list[int]) -> float:
    """The best probability of reaching the goal within :data:`MAX_STEPS` steps (finite-horizon value iteration)."""
    env = arena.env.unwrapped
    n_states, n_actions = env.observation_space.n, env.action_space.n
    value = np.zeros(n_states)
    for _ in range(MAX_STEPS):
        q = np.zeros((n_states, n_actions))
        for s in range(n_states):
            for a in range(n_actions):
                for p, s2, reward, done in env.P[s][a]:
                    q[s, a] += p * (reward + (0.0 if done else value[s2]))
        value = q.max(axis=1)
    return float(np.mean(value[starts]))
