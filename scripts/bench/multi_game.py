"""The ``multi-game`` section: a shielded joint step of the k-learner game beside the two-player cycle."""

from __future__ import annotations

import os
import random
import statistics
import time
from typing import Any

from shieldgame import arenas
from shieldgame.arenas.multi import random_multi_map

from .registry import section


def shielded_cycles(game: Any, shields: dict[str, Any], seconds: float, seed: int = 0) -> float:
    """Mean seconds per executed cycle of an unwrapped game: uniform proposals, the shields' own answers.

    Each seat observes, then moves (a learner uniformly at random, a shield
    by its player's ``act``), as an episode loop does; resets are not timed.
    """
    rng = random.Random(seed)
    raw = game.unwrapped
    n_actions = int(raw.action_space(raw.possible_agents[0]).n)
    cycles, spent = 0, 0.0
    game.reset(seed=seed)
    while spent < seconds:
        start = time.perf_counter()
        for _ in range(1000):
            if not raw.agents:
                break
            agent = raw.agent_selection
            if raw.terminations[agent] or raw.truncations[agent]:
                raw.step(None)
                continue
            obs = raw.observe(agent)
            shield = shields.get(agent)
            before = raw.cycles
            raw.step(shield.act(obs) if shield is not None else rng.randrange(n_actions))
            cycles += raw.cycles != before
        spent += time.perf_counter() - start
        if not raw.agents or all(raw.terminations.values()) or all(raw.truncations.values()):
            game.reset(seed=rng.randrange(2**31))
    return spent / max(cycles, 1)


def parallel_steps(view: Any, seconds: float, seed: int = 0) -> float:
    """Mean seconds per step of the Parallel API view: uniform proposals of every learner still in it.

    One ``step`` is one cycle (the proposals, the shields' answers inside the
    view, the world's move, every learner's observation); resets are not timed.
    """
    rng = random.Random(seed)
    n_actions = int(view.action_space(view.possible_agents[0]).n)
    steps, spent = 0, 0.0
    view.reset(seed=seed)
    while spent < seconds:
        start = time.perf_counter()
        for _ in range(1000):
            if not view.agents:
                break
            view.step({agent: rng.randrange(n_actions) for agent in view.agents})
            steps += 1
        spent += time.perf_counter() - start
        if not view.agents:
            view.reset(seed=rng.randrange(2**31))
    return spent / max(steps, 1)


@section("multi-game")
def bench_multi_game(quick: bool) -> dict[str, Any]:
    """A shielded joint step, 4 learners on a random 16x16 map (factored, fallback shields), beside the two-player cycle.

    The joint step twice: a cycle of the raw AEC game (every seat observes and
    moves) and a step of the Parallel API view (``multi_parallel_env``: the
    learners at once, the fallback shields inside). Target: each within 4x of
    the two-player unwrapped cycle (paper-obstacle test, the fallback shield),
    measured in the same run, interleaved rounds, medians.
    """
    import shieldgame
    from shieldgame import SafetyController
    from shieldgame.agents.multi_shields import fallback_shields
    from shieldgame.agents.shields import FallbackShield
    from shieldgame.joint_controller import FactoredController
    from shieldgame.multi_game import raw_multi_env
    from shieldgame.multi_parallel import multi_parallel_env

    budget = 0.5 if quick else 2.0
    rounds = 3 if quick else 5
    world = random_multi_map(16, 16, 4, 0, max_steps=200)
    tic = time.perf_counter()
    factored = FactoredController.for_arena(world)
    synthesis = time.perf_counter() - tic
    multi = raw_multi_env(world, controller=factored)
    multi_shields = fallback_shields(factored)
    single_arena = arenas.make("paper-obstacle", phase="test")
    single = shieldgame.raw_env(single_arena)
    single_shields = {"shield": FallbackShield(SafetyController.for_arena(single_arena))}
    # The same map again: a game holds its world, and the view plays its own game (the controller fits both).
    view = multi_parallel_env(random_multi_map(16, 16, 4, 0, max_steps=200), controller=factored)
    shielded_cycles(multi, multi_shields, 0.1)  # first calls (compiled code, caches) outside the timing
    shielded_cycles(single, single_shields, 0.1)
    parallel_steps(view, 0.1)
    joint, parallel, two = [], [], []
    for r in range(rounds):
        joint.append(shielded_cycles(multi, multi_shields, budget, seed=r))
        parallel.append(parallel_steps(view, budget, seed=r))
        two.append(shielded_cycles(single, single_shields, budget, seed=r))
    joint_us, two_us = 1e6 * statistics.median(joint), 1e6 * statistics.median(two)
    parallel_us = 1e6 * statistics.median(parallel)
    return {
        "world": world.name,
        "learners": world.n_learners,
        "rounds": rounds,
        "seconds_per_round": budget,
        "factored_synthesis_s": synthesis,
        "joint_step_us": joint_us,
        "two_player_cycle_us": two_us,
        "ratio": joint_us / two_us,
        "target_ratio": 4.0,
        "meets_target": joint_us / two_us <= 4.0,
        "parallel_step_us": parallel_us,
        "parallel_ratio": parallel_us / two_us,
        "parallel_meets_target": parallel_us / two_us <= 4.0,
        "load_average": os.getloadavg()[0],
    }
