"""Several learners, one world: Dyna-Q learners trained alone, deployed together under k-learner shields.

    shieldgame multi                       # 10 seeds on multi-corridor and multi-crossroads
    shieldgame multi --seeds 3 --out /tmp/multi
    shieldgame multi --planner converged --out results/multi-converged

For every seed each learner of the arena is trained alone with Dyna-Q (the
paper's Table I defaults) in its own world (``learner_arena(i)``: its start
and goal, the same walls and hazards, no other learner), then all of them
are deployed together, greedy, from the map's starts, once per method:

=========================  ===================================================
``unshielded``             pass-through shields, the game run with
                           ``enforce_safety=False`` (collisions recorded)
``centralized-fallback``   the product world's maximal controller; each seat
                           keeps a safe proposal, else the controller's
                           fallback answer (stop when allowed)
``centralized-predictive`` the same controller, predictive seats (N, K below)
``factored-fallback``      one controller per learner, turn order resolving
                           conflicts; fallback seats
``factored-predictive``    the factored controller, predictive seats
=========================  ===================================================

The predictive seats plan with ``--planner``: ``sampler`` (the paper's K
backups on drawn pairs, the default) or ``converged`` (sweeps over the
window until the values settle, K unused; exact ties broken at random by the
seat's seeded generator), as for the two-player predictive shield.

Columns: ``success`` is the share of episodes in which every learner reached
its goal within ``--max-steps`` and nobody collided; ``collisions`` counts
learners that collided (over all episodes); ``path ratio`` is each learner's
steps over its own shortest path alone (breadth-first search in its own
world), averaged over the learners that arrived, so it measures what sharing
the world costs; ``interventions`` are per episode; the decision time is the
mean seconds of one shield seat's decision, and the synthesis time the
controller's (once per arena, on the first seed).

Outputs (under ``--out``, default ``runs/multi``, a git-ignored folder; ``--out results/multi`` regenerates the committed set): ``multi.json``,
``multi.md``, ``trajectories-<arena>.png`` (every method's joint trajectory
for the first seed) and last ``multi.manifest.json``: one result set
(:mod:`shieldgame.scripts.resultset`).
"""

from __future__ import annotations

import argparse
import copy
import json
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from shieldgame import arenas
from shieldgame.arenas.paths import optimal_steps
from shieldgame.scripts.options import (
    add_memory_budget,
    check_budgets,
    non_negative_int,
    output_path,
    planning_pairs,
    positive_int,
)

__all__ = ["METHODS", "build_parser", "run_arena", "main"]

ARENAS = ("multi-corridor", "multi-crossroads")
METHODS = ("unshielded", "centralized-fallback", "centralized-predictive", "factored-fallback", "factored-predictive")
DEFAULT_SEEDS = 10
DEFAULT_K = 3000
DEFAULT_HORIZON = 1
DEFAULT_MAX_STEPS = 100
PLANNERS = ("sampler", "converged")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="shieldgame multi",
        description="Several learners in one world: Dyna-Q learners trained alone, deployed together under "
        "centralized and factored shields (fallback and predictive).",
    )
    parser.add_argument(
        "--seeds", type=positive_int, default=DEFAULT_SEEDS, help="training seeds per arena (default: %(default)s)"
    )
    parser.add_argument(
        "--arenas",
        default=",".join(ARENAS),
        help=f"comma-separated multi-learner arenas (default: %(default)s; known: {', '.join(arenas.multi_names())})",
    )
    parser.add_argument(
        "--k", type=non_negative_int, default=DEFAULT_K, help="predictive planning backups K (default: %(default)s)"
    )
    parser.add_argument(
        "--planner", choices=PLANNERS, default=PLANNERS[0], help="the predictive seats' planner (default: %(default)s)"
    )
    parser.add_argument(
        "--horizon",
        type=non_negative_int,
        default=DEFAULT_HORIZON,
        help="predictive verified-safe horizon N (default: %(default)s)",
    )
    parser.add_argument(
        "--max-steps",
        type=positive_int,
        default=DEFAULT_MAX_STEPS,
        help="joint steps before an episode counts as stuck (default: %(default)s)",
    )
    parser.add_argument(
        "--out", type=output_path, default=Path("runs") / "multi", help="output folder (default: %(default)s)"
    )
    add_memory_budget(parser)
    return parser


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = build_parser()
    args = parser.parse_args(argv)
    # each predictive seat draws its K sampled pairs as one int64 array per planning decision
    check_budgets(parser, args, {"--k": planning_pairs(args.k)})
    names = [n.strip() for n in args.arenas.split(",") if n.strip()]
    unknown = [n for n in names if n not in arenas.multi_names()]
    if not names or unknown:
        parser.error(
            f"argument --arenas: unknown multi-learner arena(s) {unknown or names}; "
            f"known: {', '.join(arenas.multi_names())}"
        )
    args.arenas = tuple(names)
    if args.horizon > 16:
        parser.error("argument --horizon: expected at most 16 (the check follows N + 1 joint steps per decision)")
    return args


def train_alone(world: Any, seed: int) -> list[Any]:
    """One Dyna-Q learner per learner of ``world``, each trained in its own world alone; greedy afterwards."""
    from shieldgame.agents import DynaQ

    learners = []
    for i in range(world.n_learners):
        alone = world.learner_arena(i)
        child = int(np.random.SeedSequence([seed, i]).generate_state(1)[0])
        learner = DynaQ.for_arena(alone, seed=child)
        learner.train(alone)
        learner.training = False
        learners.append(learner)
    return learners


def _episode(
    world: Any,
    method: str,
    learners: list[Any],
    controllers: dict[str, Any],
    k: int,
    horizon: int,
    seed: int,
    planner: str = PLANNERS[0],
) -> dict[str, Any]:
    """One deployment of copies of ``learners`` under ``method``: the episode's figures and joint path."""
    from shieldgame.multi_play import play_multi
    from shieldgame.seats import learner_seats

    players_learners = [copy.deepcopy(learner) for learner in learners]  # deployed models keep learning
    n = world.n_learners
    game, shields = _game_and_shields(world, method, controllers, players_learners, k, horizon, seed, planner)
    players = dict(zip(learner_seats(n), players_learners)) | shields
    try:
        trace = play_multi(game, players, episodes=1, seed=seed)
    finally:
        game.close()  # the next method's game holds the same world
    episode = trace.episodes()[0]
    path = [list(r.joint) for r in trace] + ([list(trace[-1].next_joint)] if len(trace) else [])
    shield_seconds = [s for r in trace for s, c in zip(r.shield_seconds, r.joint) if c >= 0]
    return {
        "steps": episode["steps"],
        "learner_steps": episode["learner_steps"],
        "goals": episode["goals"],
        "collisions": episode["collisions"],
        "interventions": episode["interventions"],
        "success": bool(episode["success"]),
        "shield_seconds": shield_seconds,
        "paths": _learner_paths(world, trace),
        "joint_path": path,
    }


def _game_and_shields(
    world: Any,
    method: str,
    controllers: dict[str, Any],
    players_learners: list[Any],
    k: int,
    horizon: int,
    seed: int,
    planner: str,
) -> tuple[Any, dict[str, Any]]:
    """The joint game of ``method`` and its shield seats (``unshielded``: pass-through, safety not enforced)."""
    from shieldgame.agents import PredictiveConfig
    from shieldgame.agents.multi_shields import fallback_shields, predictive_shields
    from shieldgame.agents.shields import PassThroughShield
    from shieldgame.multi_game import raw_multi_env
    from shieldgame.seats import shield_seats

    if method == "unshielded":
        game = raw_multi_env(
            world,
            controller=controllers["centralized"] if "centralized" in controllers else controllers["factored"],
            enforce_safety=False,
        )
        return game, {name: PassThroughShield() for name in shield_seats(world.n_learners)}
    structure, kind = method.split("-")
    game = raw_multi_env(world, controller=controllers[structure])
    if kind == "fallback":
        return game, fallback_shields(controllers[structure])
    config = PredictiveConfig(horizon=horizon, planning_steps=k, planner=planner)
    return game, predictive_shields(controllers[structure], world, players_learners, config, seed=seed)


def _learner_paths(world: Any, trace: Any) -> list[list[int]]:
    """Each learner's cells over the episode, with the goal or hazard cell it stepped onto last."""
    n = world.n_learners
    arrived_cells = {i: [r.joint[i] for r in trace if r.joint[i] >= 0] for i in range(n)}
    for r in trace:  # the goal cell a learner stepped onto is not in the joint state any more
        for i in range(n):
            if r.goals[i] or r.collisions[i]:
                arrived_cells[i].append(int(world.kernel_args()[0][r.joint[i], r.applied[i]]))
    return [arrived_cells[i] for i in range(n)]


def _synthesize(world: Any) -> tuple[dict[str, Any], dict[str, float]]:
    """The centralized and factored controllers of ``world`` and the seconds each took."""
    from shieldgame.joint_controller import controller_for

    controllers, synthesis = {}, {}
    for structure in ("centralized", "factored"):
        tic = time.perf_counter()
        controllers[structure] = controller_for(world, structure)
        synthesis[structure] = time.perf_counter() - tic
    return controllers, synthesis


def _row(runs: list[dict[str, Any]], optimal: list[int], synthesis_seconds: float | None) -> dict[str, Any]:
    """One method's row of the table, over its episodes ``runs``."""
    ratios = [
        steps / optimal[i]
        for run in runs
        for i, (steps, goal) in enumerate(zip(run["learner_steps"], run["goals"]))
        if goal and optimal[i]
    ]
    seconds = [s for run in runs for s in run["shield_seconds"]]
    return {
        "success_rate": float(np.mean([run["success"] for run in runs])),
        "goal_rate": float(np.mean([g for run in runs for g in run["goals"]])),
        "collisions": int(sum(run["collisions"] for run in runs)),
        "path_ratio_mean": float(np.mean(ratios)) if ratios else None,
        "interventions_per_episode": float(np.mean([run["interventions"] for run in runs])),
        "decision_seconds_mean": float(np.mean(seconds)) if seconds else None,
        "synthesis_seconds": synthesis_seconds,
        "episodes": len(runs),
    }


def run_arena(
    name: str,
    seeds: int,
    k: int,
    horizon: int,
    max_steps: int,
    progress: Callable[[str], None] | None = None,
    planner: str = PLANNERS[0],
) -> dict[str, Any]:
    """Every method on arena ``name`` for ``seeds`` training seeds: the table rows and the first seed's paths."""
    world = arenas.make_multi(name, max_steps=max_steps)
    optimal = [optimal_steps(world.learner_arena(i), world.starts[i]) for i in range(world.n_learners)]
    controllers, synthesis = _synthesize(world)
    episodes: dict[str, list[dict[str, Any]]] = {m: [] for m in METHODS}
    for seed in range(seeds):
        learners = train_alone(world, seed)
        for method in METHODS:
            episodes[method].append(_episode(world, method, learners, controllers, k, horizon, seed, planner))
        if progress is not None:
            progress(f"{name}: seed {seed + 1}/{seeds}")
    rows = {method: _row(runs, optimal, synthesis.get(method.split("-")[0])) for method, runs in episodes.items()}
    return {
        "arena": name,
        "learners": world.n_learners,
        "optimal_steps": optimal,
        "rows": rows,
        "first_seed": {m: episodes[m][0] for m in METHODS},
        "K": k,
        "N": horizon,
        "max_steps": max_steps,
        "seeds": seeds,
        "planner": planner,
    }


def render_markdown(results: dict[str, Any], command: str, wall: float) -> str:
    """The table of every arena and method, with the command that made it."""
    first = next(iter(results.values()))
    planning = (
        f"K = {first['K']}" if first.get("planner", PLANNERS[0]) == "sampler" else "the converged planner (K unused)"
    )
    lines = [
        f"Made by `{command}` in {wall:.0f} s. Greedy Dyna-Q learners trained alone (Table I defaults), "
        f"deployed together; predictive shields with N = {first['N']}, {planning}.",
        "",
    ]
    for name, result in results.items():
        lines += [
            f"**{name}** ({result['learners']} learners, {result['seeds']} seeds, shortest paths alone "
            f"{result['optimal_steps']}, stuck after {result['max_steps']} joint steps)",
            "",
            "| method | success | collisions | path ratio | interventions / episode | decision (ms) | synthesis (s) |",
            "|---|---|---|---|---|---|---|",
        ]
        for method, row in result["rows"].items():
            ratio = "–" if row["path_ratio_mean"] is None else f"{row['path_ratio_mean']:.2f}"
            decision = "–" if row["decision_seconds_mean"] is None else f"{1000 * row['decision_seconds_mean']:.3f}"
            synthesis = "–" if method == "unshielded" else f"{row['synthesis_seconds']:.2f}"
            lines.append(
                f"| {method} | {row['success_rate']:.0%} | {row['collisions']} | {ratio} | "
                f"{row['interventions_per_episode']:.1f} | {decision} | {synthesis} |"
            )
        lines.append("")
    return "\n".join(lines)


def plot_joint_trajectories(name: str, result: dict[str, Any], path: Path) -> None:
    """One panel per method: the map and every learner's path of the first seed (star: collision)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    world = arenas.make_multi(name)
    rows, cols = world.rows, world.cols
    colors = plt.get_cmap("tab10").colors
    fig, axes = plt.subplots(1, len(METHODS), figsize=(3.2 * len(METHODS), 3.2 * rows / cols + 0.9))
    hazards, walls = world.hazards(world.hazards_constant_from), world.wall_mask
    for ax, method in zip(np.atleast_1d(axes), METHODS):
        run = result["first_seed"][method]
        shade = np.where(hazards, 0.55, np.where(walls, 0.2, 1.0)).reshape(rows, cols)
        ax.imshow(shade, cmap="gray", vmin=0, vmax=1, extent=(-0.5, cols - 0.5, rows - 0.5, -0.5))
        offsets = np.linspace(-0.15, 0.15, world.n_learners)
        for i, cells in enumerate(run["paths"]):
            r, c = np.divmod(np.asarray(cells, dtype=int), cols)
            ax.plot(c + offsets[i], r + offsets[i], "-", color=colors[i % 10], lw=1.8, alpha=0.9)
            sr, sc = divmod(world.starts[i], cols)
            gr, gc = divmod(world.goals[i], cols)
            ax.plot(sc, sr, "o", color=colors[i % 10], ms=7)
            ax.plot(gc, gr, "s", mfc="none", mec=colors[i % 10], ms=9, mew=2)
            if not run["goals"][i] and run["collisions"] and len(cells):
                ax.plot(c[-1], r[-1], "*", color="black", ms=14, zorder=5)
        verdict = "success" if run["success"] else ("collision" if run["collisions"] else "stuck")
        ax.set_title(f"{method}\n{run['steps']} joint steps, {verdict}", fontsize=8)
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle(f"{name}: joint trajectories, seed 0 (circle: start, square: goal, star: collision)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)


def _results_set(args: argparse.Namespace, command: str) -> Any:
    from shieldgame.scripts.resultset import ResultSet

    files = ["multi.json", "multi.md", *(f"trajectories-{n}.png" for n in args.arenas)]
    options = {
        "seeds": args.seeds,
        "arenas": list(args.arenas),
        "k": args.k,
        "horizon": args.horizon,
        "max_steps": args.max_steps,
        "planner": args.planner,
    }
    return ResultSet(args.out, "multi", command=command, options=options, files=files)


def _add_outputs(results_set: Any, results: dict[str, Any], command: str, wall: float) -> None:
    """Stage the table (JSON and Markdown) and each arena's trajectory figure (a failed figure is recorded)."""
    from shieldgame.scripts.reproduce_figures import figure_bytes
    from shieldgame.scripts.resultset import jsonable

    table = {name: {key: value for key, value in r.items() if key != "first_seed"} for name, r in results.items()}
    results_set.add("multi.json", (json.dumps(jsonable(table), indent=2, sort_keys=True) + "\n").encode())
    results_set.add("multi.md", render_markdown(results, command, wall).encode())
    for name, result in results.items():
        filename = f"trajectories-{name}.png"
        try:
            results_set.add(filename, figure_bytes(lambda p, n=name, r=result: plot_joint_trajectories(n, r, p)))
        except Exception as err:  # a figure never costs the data
            results_set.record_failure(filename, err)


def main(argv: list[str] | None = None) -> int:
    from shieldgame.scripts.resultset import ResultSetError

    argv = list(sys.argv[1:] if argv is None else argv)
    args = parse_args(argv)
    command = "shieldgame multi" + ("" if not argv else " " + " ".join(argv))
    results_set = _results_set(args, command)
    try:
        results_set.prepare()
    except ResultSetError as err:
        print(f"shieldgame multi: error: {err}", file=sys.stderr)
        return 2
    tic = time.perf_counter()
    with results_set:
        results = {
            name: run_arena(
                name,
                args.seeds,
                args.k,
                args.horizon,
                args.max_steps,
                progress=lambda text: print(text, file=sys.stderr, flush=True),
                planner=args.planner,
            )
            for name in args.arenas
        }
        wall = time.perf_counter() - tic
        _add_outputs(results_set, results, command, wall)
        manifest = results_set.commit()
    print(render_markdown(results, command, wall))
    print(f"wrote {', '.join(str(p) for p in results_set.paths)} and {manifest}")
    shielded = sum(r["rows"][m]["collisions"] for r in results.values() for m in METHODS if m != "unshielded")
    if shielded:
        print(f"SAFETY VIOLATION: shielded methods collided {shielded} times", file=sys.stderr)
        return 1
    return 1 if results_set.failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
