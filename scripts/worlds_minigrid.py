"""Deployment under distributional shift in MiniGrid: the second experiment of ``shieldgame worlds``.

Dyna-Q is trained unshielded on ``MiniGrid-DistShift2-v0`` and deployed
greedily on ``MiniGrid-DistShift1-v0`` (the lava strip moves onto the learned
path) and ``MiniGrid-LavaGapS7-v0`` (another, smaller world: the Q-table is
carried over by (x, y, heading)); for each shield we report the success rate,
lava deaths and the path ratio (steps / optimal steps, successful runs). A
GIF shows one shielded run.
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from shieldgame import SafetyController
from shieldgame.agents import DynaQ, DynaQConfig, PassThroughShield, PredictiveConfig
from shieldgame.agents.base import deployment_copy
from shieldgame.arenas.paths import optimal_steps
from shieldgame.game import raw_env
from shieldgame.scripts.demo import gif_writer
from shieldgame.scripts.resultset import ResultSet
from shieldgame.scripts.worlds_common import (
    MINIGRID_FILES,
    Episode,
    _bar,
    _commit,
    _say,
    experiment_set,
    make_shield,
    play_episode,
)

# ---------------------------------------------------------------------------
# 2. MiniGrid: train on DistShift2, deploy on DistShift1 and LavaGapS7
# ---------------------------------------------------------------------------
MINIGRID_TRAIN = "MiniGrid-DistShift2-v0"
MINIGRID_TRAIN_CONFIG = dict(alpha=0.1, gamma=0.99, epsilon=0.5, planning_steps=10)  # the paper's Table I
#: The deployment worlds, the training world first, as the reference.
MINIGRID_WORLDS = ("DistShift2", "DistShift1", "LavaGapS7")


def _minigrid_arena(env_id: str, layout_seed: int = 0, render: bool = False) -> Any:
    from shieldgame.arenas.minigrid import MiniGridArena

    return MiniGridArena(env_id, layout_seed=layout_seed, render_mode="rgb_array" if render else None)


class MovesOnly:
    """A learner that proposes only MiniGrid's moving actions (turn left, turn right, forward).

    MiniGrid has no step cost, so the value of ``stop`` (a self-loop) decays
    only by γ per backup: with γ = 0.99 a stale, high Q(s, stop) outlives
    the move values for thousands of updates and the greedy policy stands
    still (we saw it: 2 of 3 seeds stuck at the start after 3000 episodes).
    MiniGrid's own navigation agents do not stop either, so the learner
    trains with the three moves and ``stop`` stays the shield's fallback;
    its Q stays 0, below every move, so deployment never proposes it.
    """

    def __init__(self, learner: DynaQ, stop: int) -> None:
        self.learner, self.stop = learner, stop

    def act(self, observation: dict[str, Any]) -> int:
        mask = np.array(observation["action_mask"], copy=True)
        mask[self.stop] = 0
        return self.learner.act({**observation, "action_mask": mask})

    def __getattr__(self, name: str) -> Any:  # reset, observe, q_values, model, ...
        return getattr(self.learner, name)


def train_minigrid(seed: int, episodes: int, bar: Any = None) -> tuple[DynaQ, int]:
    """Dyna-Q trained unshielded in the real DistShift2 env (the paper trains without a shield)."""
    arena = _minigrid_arena(MINIGRID_TRAIN)
    controller = SafetyController.for_arena(arena, fallback=arena.fallback_action)
    learner = DynaQ(arena.n_states, arena.n_actions, DynaQConfig(**MINIGRID_TRAIN_CONFIG), seed=seed)
    game = raw_env(arena, controller=controller, enforce_safety=False)
    shield, player = PassThroughShield(), MovesOnly(learner, arena.fallback_action)
    deaths = 0
    for e in range(episodes):
        deaths += play_episode(game, player, shield, seed=seed * 10_000 + e).collisions
        if bar is not None:
            bar.update()
    return learner, deaths


def carry_over(learner: DynaQ, source: Any, target: Any) -> DynaQ:
    """A learner for ``target`` with ``learner``'s Q-values at the same (x, y, heading).

    The sample model starts empty: transitions of another world's states
    would be wrong. Cells that do not exist in the source keep Q = 0.
    """
    out = DynaQ(target.n_states, target.n_actions, learner.config, seed=0)
    for s in range(target.n_states):
        (x, y), d = target.pos_dir(s)
        if x < source.width and y < source.height:
            out.q[s] = learner.q[source.state_of((x, y), d)]
    return out


def deploy(learner: DynaQ, arena: Any, kind: str, predictive: PredictiveConfig, *, record: bool = False) -> Episode:
    controller = SafetyController.for_arena(arena, fallback=arena.fallback_action)
    learner.training = False  # Algorithm 1, line 16: greedy on a fixed Q, the model keeps learning
    shield = make_shield(kind, controller, learner, predictive)
    game = raw_env(arena, controller=controller, enforce_safety=kind != "none")
    return play_episode(game, learner, shield, seed=0, record=record)


def minigrid_experiment(
    seeds: int,
    episodes: int,
    layouts: int,
    planning_k: int,
    horizons: tuple[int, ...],
    out: Path,
    progress: bool = True,
    planner: str = "sampler",
    results_set: ResultSet | None = None,
) -> dict[str, Any]:
    """The MiniGrid experiment; its files are the result set ``minigrid`` in ``out`` (``results_set`` if given)."""
    results_set = results_set or experiment_set(out, "minigrid", MINIGRID_FILES)
    kinds = ["none", "fallback"] + [f"predictive-N{n}" for n in horizons]
    print(
        f"minigrid: Dyna-Q trained {episodes} episodes on {MINIGRID_TRAIN} and deployed under {len(kinds)} shields, "
        f"{seeds} seed{'' if seeds == 1 else 's'}",
        flush=True,
    )
    bar = _bar(seeds * episodes, "minigrid training", progress)
    shield = {"planning_k": planning_k, "planner": planner}
    seeds_run = [_minigrid_seed(seed, episodes, layouts, kinds, shield, bar) for seed in range(seeds)]
    bar.close()
    # The GIF shows the first seed whose run reaches the goal (the table counts every seed); if none does, the last seed's run.
    gif_seed = next((seed for seed in range(seeds) if seeds_run[seed]["gif_goal"]), seeds - 1)
    gif_episode = _gif_episode(seeds_run[gif_seed]["learner"], gif_seed, horizons[-1], shield)
    gif = gif_writer(gif_episode.frames, seconds_per_frame=0.3)
    config = {
        "train": MINIGRID_TRAIN,
        "train_episodes": episodes,
        "seeds": seeds,
        "lavagap_layouts": layouts,
        "dyna_q": MINIGRID_TRAIN_CONFIG,
        "predictive_K": planning_k,
        "planner": planner,
        "horizons": list(horizons),
        "gif_seed": gif_seed,
    }
    results = _minigrid_results(seeds_run, kinds, config)
    with results_set:
        results_set.add("minigrid.json", json.dumps(results, indent=1).encode())
        results_set.add("minigrid.md", minigrid_markdown(results, kinds).encode())
        results_set.add("minigrid-distshift1-predictive.gif", gif, optional=True)
        print(minigrid_markdown(results, kinds))
        _commit(results_set, "minigrid")
    return results


def _minigrid_results(seeds_run: list[dict[str, Any]], kinds: list[str], config: dict[str, Any]) -> dict[str, Any]:
    """The experiment's record: its config, the seeds' training figures and the table over every seed."""
    rows = {k: {w: [ep for r in seeds_run for ep in r["rows"][k][w]] for w in MINIGRID_WORLDS} for k in kinds}
    return {
        "config": config,
        "train_lava_deaths_per_seed": [r["deaths"] for r in seeds_run],
        "train_seconds_per_seed": [r["seconds"] for r in seeds_run],
        "optimal_steps": {w: [opt for r in seeds_run for opt in r["optimal"][w]] for w in MINIGRID_WORLDS},
        "table": _minigrid_table(rows, kinds),
    }


def _minigrid_seed(
    seed: int, episodes: int, layouts: int, kinds: list[str], shield: dict[str, Any], bar: Any
) -> dict[str, Any]:
    """One seed: Dyna-Q trained on DistShift2, deployed under every shield ``kind`` in every world."""
    start = time.perf_counter()
    learner, deaths = train_minigrid(seed, episodes, bar)
    seconds = time.perf_counter() - start
    source = _minigrid_arena(MINIGRID_TRAIN)
    rows: dict[str, dict[str, list[Episode]]] = {k: {w: [] for w in MINIGRID_WORLDS} for k in kinds}
    optimal: dict[str, list[int]] = {w: [] for w in MINIGRID_WORLDS}
    for world, arena, opt in _minigrid_worlds(layouts):
        optimal[world].append(opt)
        for kind in kinds:
            rows[kind][world].append(_deploy_minigrid(learner, source, world, arena, kind, opt, seed=seed, **shield))
    _say(
        bar,
        f"minigrid seed {seed}: trained {episodes} episodes in {seconds:.1f} s, "
        f"{deaths} lava deaths while training (unshielded)",
    )
    goal = rows[kinds[-1]]["DistShift1"][0].goal
    return {
        "learner": learner,
        "deaths": deaths,
        "seconds": seconds,
        "rows": rows,
        "optimal": optimal,
        "gif_goal": goal,
    }


def _gif_episode(learner: DynaQ, seed: int, horizon: int, shield: dict[str, Any]) -> Episode:
    """The GIF's run: ``learner`` deployed on DistShift1 under the predictive shield of horizon ``horizon``, recorded."""
    arena = _minigrid_arena("MiniGrid-DistShift1-v0", render=True)
    pcfg = PredictiveConfig(horizon=horizon, planning_steps=shield["planning_k"], seed=seed, planner=shield["planner"])
    return deploy(deployment_copy(learner), arena, "predictive", pcfg, record=True)


def _minigrid_worlds(layouts: int) -> Iterator[tuple[str, Any, int]]:
    """(world, arena, optimal steps from its start) of every deployment: both DistShifts, ``layouts`` LavaGaps.

    The arenas are made first; each is reset when its turn comes (after the deployments in the one before).
    """
    worlds = [
        ("DistShift2", _minigrid_arena(MINIGRID_TRAIN)),
        ("DistShift1", _minigrid_arena("MiniGrid-DistShift1-v0")),
    ]
    worlds += [("LavaGapS7", _minigrid_arena("MiniGrid-LavaGapS7-v0", layout_seed=k)) for k in range(layouts)]
    for world, arena in worlds:
        s0, _ = arena.reset()
        yield world, arena, optimal_steps(arena, s0, max_steps=500)


def _deploy_minigrid(
    learner: DynaQ,
    source: Any,
    world: str,
    arena: Any,
    kind: str,
    opt: int,
    *,
    seed: int,
    planning_k: int,
    planner: str,
) -> Episode:
    """One greedy deployment of ``learner`` (trained in ``source``) in ``arena`` under the shield ``kind``."""
    if world.startswith("DistShift"):
        player = deployment_copy(learner)  # same state numbering: Q and model carry over
    else:
        player = carry_over(learner, source, arena)
    n = int(kind.rsplit("N", 1)[1]) if kind.startswith("predictive") else 1
    pcfg = PredictiveConfig(horizon=n, planning_steps=planning_k, seed=seed, planner=planner)
    ep = deploy(player, arena, "predictive" if kind.startswith("predictive") else kind, pcfg)
    ep.start = opt  # keep the optimum beside the episode
    return ep


def _minigrid_table(rows: dict[str, dict[str, list[Episode]]], kinds: list[str]) -> dict[str, Any]:
    """The results table: one row per shield and world."""
    table: dict[str, Any] = {}
    for kind in kinds:
        for world, eps in rows[kind].items():
            ok = [e for e in eps if e.goal]
            ratio = [e.steps / e.start for e in ok if e.start]
            table[f"{kind}/{world}"] = {
                "runs": len(eps),
                "success": len(ok) / len(eps),
                "lava_deaths": sum(e.collisions for e in eps),
                "path_ratio": float(np.mean(ratio)) if ratio else None,
                "mean_steps": float(np.mean([e.steps for e in eps])),
                "interventions": int(sum(e.interventions for e in eps)),
            }
    return table


def minigrid_markdown(results: dict[str, Any], kinds: list[str]) -> str:
    cfg = results["config"]
    lines = [
        f"Dyna-Q trained {cfg['train_episodes']} episodes unshielded on {cfg['train']} ({cfg['seeds']} seed{'' if cfg['seeds'] == 1 else 's'}), "
        f"deployed greedily; LavaGapS7 over {cfg['lavagap_layouts']} gap layouts per seed; predictive shield: "
        + (
            f"K = {cfg['predictive_K']}."
            if cfg.get("planner", "sampler") == "sampler"
            else "the converged planner (sweeps to the window's fixed point; K not used)."
        ),
        "",
        "success rate (runs) / lava deaths / path ratio (steps / optimal, successful runs):",
        "",
        "| shield | DistShift2 (train) | DistShift1 | LavaGapS7 |",
        "|---|---|---|---|",
    ]
    for kind in kinds:
        cells = []
        for world in ("DistShift2", "DistShift1", "LavaGapS7"):
            r = results["table"][f"{kind}/{world}"]
            ratio = "-" if r["path_ratio"] is None else f"{r['path_ratio']:.2f}"
            cells.append(f"{r['success']:.0%} ({r['runs']}) / {r['lava_deaths']} / {ratio}")
        lines.append(f"| {kind} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
