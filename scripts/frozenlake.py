"""Probabilistic shields on slippery FrozenLake: where the exact shield works, and where it refuses.

Q-learning and Dyna-Q learn inside the shield game on gymnasium's slippery
``FrozenLake-v1`` (8x8, where the exact shield keeps 28 states) and on random
maps of size 12 and 16 (``generate_random_map``, p = 0.8; there only the goal
is surely safe and the exact shield refuses every start), unshielded and
under fallback shields over :class:`shieldgame.ProbabilisticController`
(δ in {0.9, 0.99, 0.999}, H = 10), and on 8x8 under the exact controller. We
count hazard entries (holes) during training and interventions, then deploy
the greedy policy under the same shield and measure its goal rate.

The learned-model variant (:mod:`shieldgame.count_model`) is measured on the
same worlds: every (s, a) is sampled ``n`` times from the real env, the
controller is built over the Hoeffding intervals, and we report how many
states meet the threshold and how often an action it lets through by the
threshold really has value >= δ (the per-decision guarantee).

Run as ``shieldgame worlds --only frozenlake`` (``--quick``: one seed, fewer episodes).
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from shieldgame import PreconditionError, ProbabilisticController, SafetyController
from shieldgame.agents import DynaQ, DynaQConfig, FallbackShield, PassThroughShield
from shieldgame.agents.base import deployment_copy
from shieldgame.agents.dyna_q import QLearning
from shieldgame.arenas.toy_text import ToyTextArena
from shieldgame.count_model import CountModel
from shieldgame.episode_loop import play
from shieldgame.game import raw_env

#: The lakes: Gymnasium's 8x8 map and random maps of side 12 and 16.
MAPS = ("8x8", "random-12", "random-16")
DELTAS = (0.9, 0.99, 0.999)
# The δ-shields look H = 10 transitions ahead: at H = 100 on the random maps
# almost no state can be kept out of the holes with probability 0.99 (the
# "states meeting δ" table of the results), so every decision would fall
# back to the safest action.
HORIZON = 10
MAX_STEPS = 200
# Q-learning's exploration on a sparse reward (1 at the goal only): ε = 0.2,
# α = 0.1, γ = 0.99; Dyna-Q adds 10 planning backups per real step.
LEARNERS = {
    "q-learning": DynaQConfig(alpha=0.1, gamma=0.99, epsilon=0.2, planning_steps=0),
    "dyna-q": DynaQConfig(alpha=0.1, gamma=0.99, epsilon=0.2, planning_steps=10),
}
SAMPLE_SIZES = (0, 10, 100, 1000, 10_000)


def lake(name: str) -> ToyTextArena:
    """The slippery lake ``name`` (one of :data:`MAPS`); random maps use map seed 0."""
    if name == "8x8":
        return ToyTextArena("FrozenLake-v1", map_name="8x8", is_slippery=True, max_episode_steps=MAX_STEPS)
    from gymnasium.envs.toy_text.frozen_lake import generate_random_map

    size = int(name.rsplit("-", 1)[1])
    desc = generate_random_map(size=size, p=0.8, seed=0)
    return ToyTextArena("FrozenLake-v1", desc=desc, is_slippery=True, max_episode_steps=MAX_STEPS)


def variants(map_name: str) -> list[str]:
    return ["none", "exact"] + [f"delta={d}" for d in DELTAS]


def _controller(arena: ToyTextArena, variant: str) -> Any:
    if variant in ("none", "exact"):
        return SafetyController.for_arena(arena, fallback=arena.fallback_action)
    return ProbabilisticController.for_arena(arena, delta=float(variant.split("=")[1]), horizon=HORIZON)


class _Counter:
    """The play() hook: hazard entries, interventions, decisions below the threshold, goals."""

    def __init__(self) -> None:
        self.steps = self.hazards = self.interventions = self.unmet = self.goals = self.episodes = 0

    def __call__(self, record: Any, outcome: Any) -> None:
        self.steps += 1
        info = outcome.info if outcome is not None else {}
        self.hazards += int(record.collision)
        self.interventions += int(record.intervened)
        self.unmet += int(bool(info.get("below_threshold", False)))
        self.goals += int(record.goal)
        self.episodes += int(record.terminated or record.truncated)


def run(map_name: str, learner_name: str, variant: str, episodes: int, eval_episodes: int, seed: int) -> dict[str, Any]:
    """Train one learner under one shield variant, then deploy its greedy policy under the same shield."""
    arena = lake(map_name)
    controller = _controller(arena, variant)
    enforce = variant != "none"
    if enforce:
        try:
            arena.reset(seed=seed)
            controller.check_start(int(arena.state), 0)
        except PreconditionError:
            return {"refused": True}
    cls = QLearning if learner_name == "q-learning" else DynaQ
    learner = cls(arena.n_states, arena.n_actions, LEARNERS[learner_name], seed=seed)
    shield = FallbackShield(controller) if enforce else PassThroughShield()
    game = raw_env(arena, controller=controller, enforce_safety=enforce)
    train = _Counter()
    start = time.perf_counter()
    play(
        game,
        {"learner": learner, "shield": shield},
        episodes=episodes,
        seed=1000 * seed,
        on_step=train,
        keep_trace=False,
    )
    seconds = time.perf_counter() - start
    greedy = _Counter()
    play(
        game,
        {"learner": deployment_copy(learner), "shield": shield},
        episodes=eval_episodes,
        seed=10**6 + 1000 * seed,
        on_step=greedy,
        keep_trace=False,
    )
    return {
        "refused": False,
        "train_hazards": train.hazards,
        "train_steps": train.steps,
        "train_interventions": train.interventions,
        "train_below_threshold": train.unmet,
        "train_goals": train.goals,
        "greedy_goal_rate": greedy.goals / eval_episodes,
        "greedy_hazard_rate": greedy.hazards / eval_episodes,
        "greedy_interventions": greedy.interventions,
        "seconds": seconds,
    }


def learned_model_study(map_name: str, delta: float, seed: int) -> list[dict[str, Any]]:
    """Sample every pair n times from the real env; the interval controller against the true values."""
    arena = lake(map_name)
    truth = ProbabilisticController.for_arena(arena, delta=delta, horizon=HORIZON)
    true_values = truth.action_values()
    counts = CountModel.for_arena(arena)
    _, probabilities = arena.transition_probabilities()
    rng = np.random.default_rng(seed)
    rows, have = [], 0
    for n in SAMPLE_SIZES:
        counts.sample(probabilities, n - have, rng)
        have = n
        learned = ProbabilisticController.from_counts(arena, counts, delta=delta, horizon=HORIZON, confidence=0.95)
        values = learned.action_values()
        by_threshold = learned.allowed_table(0) & ~learned.unmet_states(0)[:, None]
        surely = values == 1.0
        meets = by_threshold & ~surely  # allowed because the estimate met δ, not because F says surely safe
        rows.append(
            {
                "samples_per_pair": n,
                "states_meeting_delta": int((~learned.unmet_states(0)).sum()),
                "states_meeting_delta_true": int((~truth.unmet_states(0)).sum()),
                "pairs_allowed_by_estimate": int(meets.sum()),
                "guarantee_holds": float((true_values[by_threshold] >= delta).mean()) if by_threshold.any() else None,
                "lower_bound_holds": float((values <= true_values + 1e-12).mean()),
            }
        )
    return rows


def _run_task(task: tuple[str, str, str, int, int, int]) -> dict[str, Any]:
    return run(*task)


#: The files of the experiment's result set ``frozenlake``.
FILES = ["frozenlake.json", "frozenlake.md", "frozenlake.png"]


def experiment(
    episodes: int, eval_episodes: int, seeds: int, out: Path, jobs: int = 1, results_set: Any = None
) -> dict[str, Any]:
    """Every (map, learner, shield, seed) run, in ``jobs`` processes (each run is seeded: same numbers for any jobs).

    The files are the result set ``frozenlake`` in ``out`` (``results_set``, a
    prepared :class:`~shieldgame.scripts.resultset.ResultSet`, if given).
    """
    from shieldgame.scripts.resultset import ResultSet

    if results_set is None:
        results_set = ResultSet(out, "frozenlake", command="shieldgame worlds --only frozenlake", files=FILES)
        results_set.prepare()
    results: dict[str, Any] = {
        "config": {
            "episodes": episodes,
            "eval_episodes": eval_episodes,
            "seeds": seeds,
            "horizon": HORIZON,
            "max_steps": MAX_STEPS,
            "learners": {k: vars(v) for k, v in LEARNERS.items()},
            "maps": list(MAPS),
            "random_map": "generate_random_map(size, p=0.8, seed=0)",
            "learned_model_confidence": 0.95,
        },
        "runs": {},
        "learned_model": {},
        "states_meeting_delta": {},
    }
    keys = [(m, learner, v) for m in MAPS for learner in LEARNERS for v in variants(m)]
    tasks = [(m, learner, v, episodes, eval_episodes, seed) for m, learner, v in keys for seed in range(seeds)]
    done = _run_tasks(tasks, jobs)
    for i, (m, learner, v) in enumerate(keys):
        per_seed = done[i * seeds : (i + 1) * seeds]
        key = f"{m}/{learner}/{v}"
        results["runs"][key] = per_seed
        print(f"frozenlake {key:34s} " + _run_line(per_seed))
    for m in MAPS:
        results["states_meeting_delta"][m] = _states_meeting_delta(lake(m))
        for d in (0.9, 0.99):
            results["learned_model"][f"{m}/delta={d}"] = learned_model_study(m, d, seed=0)
    from shieldgame.scripts.reproduce_figures import figure_bytes

    with results_set:
        results_set.add("frozenlake.json", json.dumps(results, indent=1).encode())
        results_set.add("frozenlake.md", markdown(results).encode())
        results_set.add(
            "frozenlake.png", lambda handle: handle.write(figure_bytes(lambda p: plot(results, p))), optional=True
        )
        print(markdown(results))
        manifest = results_set.commit()
    print(f"frozenlake: wrote {', '.join(str(p) for p in results_set.paths)} and {manifest}")
    return results


def _run_tasks(tasks: list[tuple[str, str, str, int, int, int]], jobs: int) -> list[dict[str, Any]]:
    """The runs of ``tasks``, in their order, in ``jobs`` processes (or this one)."""
    if jobs <= 1:
        return [_run_task(task) for task in tasks]
    from shieldgame.scripts.workers import start_method, worker_pool

    with worker_pool(jobs, start_method()) as pool:  # the workers die with this process
        return list(pool.map(_run_task, tasks))


def _run_line(per_seed: list[dict[str, Any]]) -> str:
    """One (map, learner, shield)'s runs on one line: hazards, greedy goal rate, interventions, seconds."""
    if per_seed[0]["refused"]:
        return "refused (no safe start)"
    return (
        f"hazards {[r['train_hazards'] for r in per_seed]}  greedy goal rate "
        f"{np.mean([r['greedy_goal_rate'] for r in per_seed]):.2f}  interventions "
        f"{[r['train_interventions'] for r in per_seed]}  {np.mean([r['seconds'] for r in per_seed]):.1f} s"
    )


def _states_meeting_delta(arena: Any) -> dict[str, Any]:
    """By H and δ, the states where some action meets δ under the true P; and the number of states."""
    table: dict[str, Any] = {
        f"H={h}": {
            f"delta={d}": int((~ProbabilisticController.for_arena(arena, delta=d, horizon=h).unmet_states(0)).sum())
            for d in DELTAS
        }
        for h in (1, 5, 10, 20, 100)
    }
    table["states"] = arena.n_states
    return table


def _mean(rows: list[dict[str, Any]], key: str) -> float:
    return float(np.mean([r[key] for r in rows]))


def _runs_table(results: dict[str, Any]) -> list[str]:
    """The training runs: hazard entries, greedy goal and hazard rates, interventions, by map, learner and shield."""
    cfg = results["config"]
    lines = [
        f"Slippery FrozenLake, {cfg['episodes']} training episodes, {cfg['seeds']} seed(s), greedy policy over "
        f"{cfg['eval_episodes']} episodes under the same shield; δ-shields: fallback shield over "
        f"ProbabilisticController(δ, H = {cfg['horizon']}). Hazard entries and interventions: sums over the training "
        "episodes, mean over seeds.",
        "",
        "| map | learner | shield | hazard entries (training) | greedy goal rate | greedy hazard rate | interventions (training) |",
        "|---|---|---|---|---|---|---|",
    ]
    for key, rows in results["runs"].items():
        map_name, learner_name, variant = key.split("/")
        if rows[0]["refused"]:
            lines.append(f"| {map_name} | {learner_name} | {variant} | refused: no start in dom(C_0) | - | - | - |")
            continue
        lines.append(
            f"| {map_name} | {learner_name} | {variant} | {_mean(rows, 'train_hazards'):.0f} | "
            f"{_mean(rows, 'greedy_goal_rate'):.2f} | {_mean(rows, 'greedy_hazard_rate'):.2f} | "
            f"{_mean(rows, 'train_interventions'):.0f} |"
        )
    return lines


def _delta_table(results: dict[str, Any]) -> list[str]:
    """The states where some action meets δ under the true P, by map, H and δ."""
    lines = [
        "",
        "States where some action meets δ (true P; the rest fall back to the safest action), by H:",
        "",
        "| map (states) | H | δ = " + " | δ = ".join(str(d) for d in DELTAS) + " |",
        "|---|---|" + "---|" * len(DELTAS),
    ]
    for map_name, by_h in results["states_meeting_delta"].items():
        for h, row in by_h.items():
            if h != "states":
                lines.append(
                    f"| {map_name} ({by_h['states']}) | {h[2:]} | "
                    + " | ".join(str(row[f"delta={d}"]) for d in DELTAS)
                    + " |"
                )
    return lines


def _learned_model_table(results: dict[str, Any]) -> list[str]:
    """The learned-model study by map, δ and samples per pair, and the samples before anything unsure is allowed."""
    cfg = results["config"]
    lines = [
        "",
        f"Learned model (Hoeffding intervals, {cfg['learned_model_confidence']:.0%} per pair, H = {cfg['horizon']}), "
        "every pair sampled n times from P: states meeting δ (with the true P), pairs allowed because the estimate "
        "met δ (not surely safe), the fraction of threshold-allowed pairs whose true value is >= δ (the per-decision "
        "guarantee), the fraction of pairs whose learned value is <= the true value:",
        "",
        "| map | δ | n per pair | states meeting δ (true P) | pairs allowed by the estimate | guarantee holds | value <= true value |",
        "|---|---|---|---|---|---|---|",
    ]
    firsts = []
    for key, rows in results["learned_model"].items():
        map_name, delta = key.split("/delta=")
        first = next((r["samples_per_pair"] for r in rows if r["pairs_allowed_by_estimate"]), None)
        firsts.append(
            f"{map_name}, δ = {delta}: "
            + (f"{first} per pair" if first is not None else f"more than {rows[-1]['samples_per_pair']} per pair")
        )
        for r in rows:
            held = "-" if r["guarantee_holds"] is None else f"{r['guarantee_holds']:.3f}"
            lines.append(
                f"| {map_name} | {delta} | {r['samples_per_pair']} | {r['states_meeting_delta']} ({r['states_meeting_delta_true']}) | "
                f"{r['pairs_allowed_by_estimate']} | {held} | {r['lower_bound_holds']:.3f} |"
            )
    return lines + [
        "",
        "Samples before the estimate allows anything that is not surely safe: " + "; ".join(firsts) + ".",
    ]


def markdown(results: dict[str, Any]) -> str:
    """The experiment's report: the training runs, the states meeting δ, the learned-model study."""
    lines = _runs_table(results) + _delta_table(results) + _learned_model_table(results)
    return "\n".join(lines) + "\n"


def plot(results: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2))
    labels, hazards, goals, colors = [], [], [], []
    palette = {
        "none": "tab:red",
        "exact": "tab:blue",
        "delta=0.9": "tab:olive",
        "delta=0.99": "tab:green",
        "delta=0.999": "tab:cyan",
    }
    for key, rows in results["runs"].items():
        if rows[0]["refused"]:
            continue
        map_name, learner_name, variant = key.split("/")
        labels.append(f"{map_name} {learner_name[0].upper()} {variant.replace('delta=', 'δ')}")
        hazards.append(_mean(rows, "train_hazards"))
        goals.append(_mean(rows, "greedy_goal_rate"))
        colors.append(palette[variant])
    y = np.arange(len(labels))
    axes[0].barh(y, hazards, color=colors)
    axes[0].set_yticks(y, labels, fontsize=7)
    axes[0].invert_yaxis()
    axes[0].set_xlabel("hazard entries during training (holes fallen into)")
    axes[1].barh(y, goals, color=colors)
    axes[1].set_yticks(y, [""] * len(labels))
    axes[1].invert_yaxis()
    axes[1].set_xlim(0, 1)
    axes[1].set_xlabel("greedy goal rate under the same shield")
    fig.suptitle("Slippery FrozenLake: unshielded, exact and δ-shields (Q = Q-learning, D = Dyna-Q)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


__all__ = ["experiment", "run", "learned_model_study", "lake", "MAPS", "DELTAS"]
