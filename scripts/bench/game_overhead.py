"""Game overhead as PettingZoo's ``performance_benchmark`` times it: ``game-overhead``, ``pettingzoo-performance``."""

from __future__ import annotations

import random
import statistics
import time
from typing import Any

import numpy as np

from shieldgame import arenas

from .registry import section


def aec_cycles(game: Any, seconds: float, seed: int = 0) -> dict[str, float]:
    """pettingzoo.test.performance_benchmark's loop for ``seconds``: random legal moves, reset on game end.

    The same loop as PettingZoo's (a cycle is one pass over ``num_agents``
    agents, each ``last()`` then ``step``), with ``perf_counter``, a seeded
    ``random`` and a time budget of our choosing instead of its 5 s.
    """
    rng = random.Random(seed)
    cycles = turns = 0
    game.reset(seed=seed)
    start = time.perf_counter()
    while True:
        cycles += 1
        for agent in game.agent_iter(game.num_agents):
            obs, reward, termination, truncation, info = game.last()
            if termination or truncation:
                action = None
            elif isinstance(obs, dict) and "action_mask" in obs:
                action = rng.choice(np.flatnonzero(obs["action_mask"]).tolist())
            else:
                action = game.action_space(agent).sample()
            game.step(action)
            turns += 1
            if all(game.terminations.values()) or all(game.truncations.values()):
                game.reset()
        elapsed = time.perf_counter() - start
        if elapsed > seconds:
            break
    return {"cycles_per_s": cycles / elapsed, "turns_per_s": turns / elapsed}


@section("game-overhead")
def bench_game_overhead(quick: bool) -> dict[str, Any]:
    """AEC cycles/s of shieldgame.env and raw_env (paper-obstacle test) beside PettingZoo's tictactoe_v3."""
    from pettingzoo.classic import tictactoe_v3

    import shieldgame

    budget = 0.5 if quick else 2.0
    rounds = 3 if quick else 5
    makers = {
        "shieldgame.env": lambda: shieldgame.env(arenas.make("paper-obstacle", phase="test")),
        "shieldgame.raw_env": lambda: shieldgame.raw_env(arenas.make("paper-obstacle", phase="test")),
        "shieldgame.env(shared_observation)": lambda: shieldgame.env(
            arenas.make("paper-obstacle", phase="test"), shared_observation=True
        ),
        "tictactoe_v3.env": lambda: tictactoe_v3.env(),
    }
    samples: dict[str, list[dict[str, float]]] = {name: [] for name in makers}
    for r in range(rounds):  # interleaved, so that load on the machine hits every game alike
        for name, make in makers.items():
            samples[name].append(aec_cycles(make(), budget, seed=r))
    out: dict[str, Any] = {"seconds_per_round": budget, "rounds": rounds}
    for name, runs in samples.items():
        out[name] = {key: statistics.median(run[key] for run in runs) for key in ("cycles_per_s", "turns_per_s")}
    tic = out["tictactoe_v3.env"]["cycles_per_s"]
    out["env_over_tictactoe"] = out["shieldgame.env"]["cycles_per_s"] / tic
    out["raw_over_tictactoe"] = out["shieldgame.raw_env"]["cycles_per_s"] / tic
    out["shared_over_env"] = (
        out["shieldgame.env(shared_observation)"]["cycles_per_s"] / out["shieldgame.env"]["cycles_per_s"]
    )
    return out


@section("pettingzoo-performance")
def bench_pettingzoo_performance(quick: bool) -> dict[str, Any]:
    """pettingzoo.test.performance_benchmark itself (its fixed 5 s loop) on the game, both observation modes.

    Its printed "turns per second" and "cycles per second" are read back; quick
    mode runs the default game only.
    """
    import contextlib
    import io
    import re

    from pettingzoo.test import performance_benchmark

    import shieldgame

    games = {"shieldgame.env": {}, "shieldgame.env(shared_observation)": {"shared_observation": True}}
    if quick:
        games = dict(list(games.items())[:1])
    out: dict[str, Any] = {"seconds_each": 5}
    for name, options in games.items():
        printed = io.StringIO()
        with contextlib.redirect_stdout(printed):
            performance_benchmark(shieldgame.env(arenas.make("paper-obstacle", phase="test"), **options))
        text = printed.getvalue()
        figures = {
            key: float(m.group(1))
            for key in ("turns", "cycles")
            if (m := re.search(rf"([0-9.e+]+) {key} per second", text))
        }
        out[name] = {"turns_per_s": figures.get("turns"), "cycles_per_s": figures.get("cycles")}
    return out
