"""Reproduce the paper's Table II and Figures 3-4 (Section VI) with statistics.

    shieldgame reproduce                 # quick: 20 seeds x 6 starts per arena
    shieldgame reproduce --full          # 100 seeds
    shieldgame reproduce --sweep-k       # the sweep over K (and epsilon) that chose the defaults
    shieldgame reproduce --planner converged --epsilon 0   # the converged planner instead of K draws

(``python -m shieldgame.scripts.reproduce`` is the same.) This module is the
command line; the runs are :mod:`shieldgame.scripts.reproduce_runs`, the table
and its Markdown :mod:`shieldgame.scripts.reproduce_report`, the figures
:mod:`shieldgame.scripts.reproduce_figures`. For every seed, Dyna-Q (paper
Table I defaults) is trained in each training arena and deployed from every
paper start cell of the matching test arena with each method of Table II:

==========================  ===================================================
``dyna-q``                  greedy Dyna-Q, unshielded (pass-through shield, the
                            game run with ``enforce_safety=False``: collisions
                            are recorded)
``retrained-dyna-q``        Dyna-Q trained from scratch in the *test* arena with
                            the same budget (2000 episodes), unshielded
``fallback-shield``         the post-posed shield (unsafe -> stop)
``predictive-n0/n1/n2``     the predictive shield, Algorithm 1, horizon N
``optimal``                 time-expanded breadth-first search over (cell, t)
                            with the gate schedule (the ratio's denominator)
``predictive-n1-qnetwork``  the predictive shield (N=1) driven by the torch
                            Q-network learner instead of Dyna-Q
==========================  ===================================================

An episode that reaches neither goal nor hazard within ``--max-steps`` real
steps is *stuck*. Ratios (time steps / optimal time steps) are over the
successful runs; where any run fails the table prints ∞ (the paper's
convention) beside the success rate. Seconds per step is the paper's running
time over time steps, with running time = the learner's plus the shield's
decision time (the arena's own simulation is not counted).

Outputs (under ``--out``, default ``runs/reproduce/``, a git-ignored folder, so
a run leaves the clone clean; ``--out results`` regenerates the committed
set): ``table2.json``, ``table2.md``,
``trajectories-<arena>.png`` (Figures 3-4), ``episodes-<arena>.html`` (the figure's runs as an
episode page to step through in a browser, :mod:`shieldgame.scripts.html_pages`),
``decision_time.png`` and last
``table2.manifest.json``; with ``--sweep-k`` instead ``sweep_k.json``,
``sweep_k.md``, ``sweep_k.png`` and ``sweep_k.manifest.json``. They are one
result set (:mod:`shieldgame.scripts.resultset`): the folder is checked before
the run, the files are written at the very end with the data before the
figures, and the manifest (the command, its options, every file's hash) last,
so an interrupted run is recognisably incomplete and never mixes with an
earlier run's files; a figure that fails is recorded in the manifest and the
data is kept. ``--jobs`` is capped at the number of tasks and of CPUs.

``table2.json`` maps arena -> method -> {"ratio_mean", "ratio_ci",
"success_rate", "collisions", "stuck", "seconds_per_step",
"planning_seconds_mean", "runs"} (null where a figure does not apply), plus
extra keys per method (``interventions_per_episode``, ``K``, ``epsilon``,
``seeds``, ``training`` for the retrained learner, ...). Every key that holds
a measured duration contains ``seconds``; everything else is a function of
the seeds alone (per-run seeds come from ``numpy.random.SeedSequence`` over
(arena, seed, method, start), never from the order in which worker processes
finish), so two runs, with any ``--jobs``, give the same file once the timing
keys are dropped (:func:`shieldgame.metrics.without_timing`).

Defaults K = 3000 and epsilon = 0.1, and why. From ``--sweep-k`` (10 seeds x 6
starts per arena, K in {100, 300, 1000, 3000, 10000}, epsilon in {0, 0.1, 0.2};
figure and numbers in docs/results.md):

* K is the dominant knob in the obstacle arena. With K <= 300 every horizon
  wanders or stays stuck (ratio 2-3.5 over the runs that arrive); K = 1000
  brings N=1 to 1.05 but leaves N=2 near 2, since a larger window (more states
  and pairs) needs more random backups before the values around the new
  obstacles settle; at K = 3000 N=1 and N=2 succeed in every run, within 2-4%
  of the optimum (1.025, 1.042). K = 10000 is no better (1.029, 1.053) at
  about 1.5x the planning time. So 3000 is the smallest grid value at which
  both N >= 1 have converged. The gate arena does not need planning at all
  (waiting is optimal there) and gets slightly *worse* with K (ratio 1.01 at
  K = 100, 1.07 at K = 3000): more backups devalue the blocked move faster and
  the shield sidesteps instead of waiting one or two steps. The default is
  chosen for the arena where K decides success, and the gate's cost is shown.
* epsilon: with epsilon = 0 the choice on Q_W is greedy and, at K >= 3000,
  N=1 and N=2 follow the shortest path exactly (ratio 1.000), as the paper
  says; but N=0 then repeats the same decisions for ever in every run that
  meets the obstacles (only the 2 starts whose path misses them succeed).
  epsilon > 0 breaks such loops (the paper's reason to keep it): N=0 succeeds
  in 75% of the runs with 0.1 and 90% with 0.2, while N >= 1 pays with path
  length (1.025/1.042 at 0.1, 1.08/1.06 at 0.2). 0.1 is the epsilon > 0 with
  the shorter paths for N >= 1.

The Q-network row trains a torch network per seed (6-12 s per arena and
seed on one core, depending on the load), so the quick run uses only the first
3 seeds for it
(``--qnetwork-seeds``); the table says so.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from pathlib import Path

from shieldgame import arenas
from shieldgame.arenas.catalog import phases
from shieldgame.scripts.console import require_extra
from shieldgame.scripts.options import (
    add_memory_budget,
    check_budgets,
    comma_list,
    non_negative_int,
    output_path,
    planning_pairs,
    positive_float,
    positive_int,
    probability,
)
from shieldgame.scripts.reproduce_figures import (
    episode_page,
    figure_bytes,
    plot_decision_time,
    plot_sweep,
    plot_trajectories,
)
from shieldgame.scripts.reproduce_grid import collect_grid, collect_sweep_grid
from shieldgame.scripts.reproduce_report import (
    render_markdown,
    render_sweep_markdown,
    shielded_collisions,
    summary_lines,
    sweep_table,
    table,
    to_json,
)
from shieldgame.scripts.reproduce_runs import (
    ARENAS,
    DEFAULT_EPSILON,
    DEFAULT_JOBS,
    DEFAULT_K,
    DEFAULT_MAX_STEPS,
    DEFAULT_TOLERANCE,
    FULL_SEEDS,
    QUICK_QNETWORK_SEEDS,
    QUICK_SEEDS,
    SWEEP_EPSILONS,
    SWEEP_KS,
    SWEEP_SEEDS,
    SWEEP_TOLERANCES,
    Settings,
    SweepSettings,
    collect_sweep,
)
from shieldgame.scripts.resultset import ResultSet, ResultSetError

__all__ = ["build_parser", "parse_args", "main", "DEFAULT_OUT"]

#: the default output folder: git-ignored, so a run leaves the clone clean (``--out results`` regenerates the
#: committed set)
DEFAULT_OUT = Path("runs") / "reproduce"


_int_list = comma_list(positive_int, "positive integers")


def _arena_list(text: str) -> tuple[str, ...]:
    names = tuple(dict.fromkeys(p.strip() for p in text.split(",") if p.strip()))
    known = arenas.names()
    unknown = [n for n in names if n not in known]
    if not names or unknown:
        raise argparse.ArgumentTypeError(
            f"unknown arena {', '.join(map(repr, unknown)) or repr(text)}; known arenas: {', '.join(known)}"
        )
    unphased = [n for n in names if not {"train", "test"} <= set(phases(n))]
    if unphased:
        raise argparse.ArgumentTypeError(f"{', '.join(unphased)} lacks a train and a test phase")
    return names


def _float_list(text: str) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated positive numbers, got {text!r}") from None
    if not values or not all(0 < v < float("inf") for v in values):
        raise argparse.ArgumentTypeError(f"expected comma-separated positive numbers, got {text!r}")
    return values


_prob_list = comma_list(probability, "numbers in [0, 1]")


def _add_run_options(parser: argparse.ArgumentParser) -> None:
    """What is run and where it goes: seeds, arenas, output folder, worker processes."""
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument(
        "--quick",
        action="store_true",
        help=f"{QUICK_SEEDS} seeds (default), {QUICK_QNETWORK_SEEDS} for the Q-network row",
    )
    mode.add_argument("--full", action="store_true", help=f"{FULL_SEEDS} seeds, every row")
    parser.add_argument(
        "--seeds", type=positive_int, default=None, help="number of seeds (0..n-1); overrides --quick/--full"
    )
    parser.add_argument(
        "--qnetwork-seeds",
        type=non_negative_int,
        default=None,
        help=f"seeds of the Q-network row (default: {QUICK_QNETWORK_SEEDS} in --quick, all in --full; 0 skips the row)",
    )
    parser.add_argument(
        "--arenas",
        type=_arena_list,
        default=ARENAS,
        metavar="NAME1,NAME2,...",
        help="arenas to run, each trained in its train phase and deployed in its test phase "
        f"(default: {','.join(ARENAS)}; any of {', '.join(arenas.names())}). "
        "The paper's arenas start from its cells, the others from their maps' S cells",
    )
    parser.add_argument(
        "--out",
        type=output_path,
        default=None,
        help=f"output folder (default: {DEFAULT_OUT}/, git-ignored, or {DEFAULT_OUT}/converged/ with "
        "--planner converged; --out results regenerates the committed files)",
    )
    parser.add_argument(
        "--jobs",
        type=positive_int,
        default=DEFAULT_JOBS,
        help=f"worker processes (default {DEFAULT_JOBS}: the CPU count, at most 4); the results do not depend on it",
    )


def _add_shield_options(parser: argparse.ArgumentParser) -> None:
    """The predictive shield's settings and the deployment's step limit."""
    parser.add_argument(
        "--k",
        type=non_negative_int,
        default=None,
        help=f"planning backups K of the predictive shield (default {DEFAULT_K})",
    )
    parser.add_argument(
        "--epsilon",
        type=probability,
        default=None,
        help=f"exploration ε of the shield's choice on Q_W, in [0, 1] (default {DEFAULT_EPSILON})",
    )
    parser.add_argument(
        "--planner",
        choices=("sampler", "converged"),
        default="sampler",
        help="the predictive shield's planner: the paper's K random backups (default) or sweeps to "
        f"the window's fixed point (default output folder then {DEFAULT_OUT}/converged/)",
    )
    parser.add_argument(
        "--tolerance",
        type=positive_float,
        default=None,
        help="the converged planner's stopping rule: the largest change of a sweep (default 1e-8; the error bound is gamma * tolerance / (1 - gamma))",
    )
    parser.add_argument(
        "--window-margin",
        type=non_negative_int,
        default=0,
        help="plan on Reach-bar(s, N + margin) while the verified-safe check keeps N (default 0: Algorithm 1)",
    )
    parser.add_argument(
        "--max-steps",
        type=positive_int,
        default=DEFAULT_MAX_STEPS,
        help=f"step limit of a deployment episode (default {DEFAULT_MAX_STEPS}); beyond it a run is stuck",
    )


def _add_sweep_options(parser: argparse.ArgumentParser) -> None:
    """The sweeps run instead of the table: over K, over the converged planner's tolerance, and their ε values."""
    parser.add_argument(
        "--sweep-k",
        nargs="?",
        const=SWEEP_KS,
        default=None,
        type=_int_list,
        metavar="K1,K2,...",
        help="run the sweep over K instead of the table (default grid: "
        + ",".join(map(str, SWEEP_KS))
        + f"; {SWEEP_SEEDS} seeds unless --seeds)",
    )
    parser.add_argument(
        "--sweep-tolerance",
        nargs="?",
        const=SWEEP_TOLERANCES,
        default=None,
        type=_float_list,
        metavar="T1,T2,...",
        help="with --planner converged: run the sweep over the tolerance instead "
        "of the table (default grid: " + ",".join(f"{t:g}" for t in SWEEP_TOLERANCES) + ")",
    )
    parser.add_argument(
        "--sweep-epsilons",
        type=_prob_list,
        default=None,
        metavar="E1,E2,...",
        help="ε values of the sweep (default " + ",".join(f"{e:g}" for e in SWEEP_EPSILONS) + ")",
    )


def build_parser() -> argparse.ArgumentParser:
    """The command line of ``shieldgame reproduce``."""
    parser = argparse.ArgumentParser(
        prog="shieldgame reproduce",
        description="Reproduce the paper's Table II and Figures 3-4.",
        epilog=f"Defaults: K={DEFAULT_K}, epsilon={DEFAULT_EPSILON} (chosen from --sweep-k; see the script's "
        "docstring and docs/results.md).",
    )
    _add_run_options(parser)
    _add_shield_options(parser)
    _add_sweep_options(parser)
    parser.add_argument("--qnetwork-episodes", type=positive_int, default=None, help=argparse.SUPPRESS)
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_memory_budget(parser)
    return parser


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.out is None:
        args.out = DEFAULT_OUT / ("converged" if args.planner == "converged" else "")
    _check_planner_options(parser, args)
    if args.out.exists() and not args.out.is_dir():
        parser.error(f"--out {str(args.out)!r} exists and is not a folder")
    _check_sweep_options(parser, args)
    args.k = DEFAULT_K if args.k is None else args.k
    args.tolerance = DEFAULT_TOLERANCE if args.tolerance is None else args.tolerance
    args.epsilon = DEFAULT_EPSILON if args.epsilon is None else args.epsilon
    args.sweep_epsilons = SWEEP_EPSILONS if args.sweep_epsilons is None else args.sweep_epsilons
    _set_seeds(parser, args)
    if args.sweep_k is None and args.qnetwork_seeds > 0:  # one line now, not a traceback from a worker later
        require_extra("torch", "torch", command="reproduce", what="the Q-network row (--qnetwork-seeds 0 skips it)")
    # the predictive shield draws its K sampled pairs as one int64 array per planning decision
    k_max = max(args.sweep_k) if args.sweep_k is not None else args.k
    check_budgets(parser, args, {"--sweep-k" if args.sweep_k is not None else "--k": planning_pairs(k_max)})
    args.argv = list(sys.argv[1:] if argv is None else argv)
    try:  # the output folder must take the results now, not after the run
        result_set(args).prepare()
    except ResultSetError as err:
        parser.error(f"--out {str(args.out)!r}: {err}")
    return args


def _check_planner_options(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """The sampler's options (--k, --sweep-k) and the converged planner's (--tolerance, --sweep-tolerance) apart."""
    if args.planner == "converged":
        for option, value in (("--k", args.k), ("--sweep-k", args.sweep_k)):
            if value is not None:
                parser.error(f"{option} is the sampler's planning budget; the converged planner takes --tolerance")
    else:
        for option, value in (("--tolerance", args.tolerance), ("--sweep-tolerance", args.sweep_tolerance)):
            if value is not None:
                parser.error(f"{option} applies to --planner converged")


def _check_sweep_options(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """A sweep takes none of the table's options; --sweep-epsilons needs a sweep."""
    if args.sweep_k is None and args.sweep_tolerance is None:
        if args.sweep_epsilons is not None:
            parser.error("--sweep-epsilons needs --sweep-k or --sweep-tolerance")
        return
    flag = "--sweep-k" if args.sweep_k is not None else "--sweep-tolerance"
    for option, value in (
        ("--qnetwork-seeds", args.qnetwork_seeds),
        ("--k", args.k),
        ("--tolerance", args.tolerance),
        ("--epsilon", args.epsilon),
        ("--full", args.full or None),
        ("--window-margin", args.window_margin or None),
    ):
        if value is not None:
            parser.error(
                f"{option} applies to the table, not to {flag} (the sweep takes {flag} V1,V2,..., "
                "--sweep-epsilons and --seeds)"
            )


def _set_seeds(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """``args.n_seeds`` and ``args.qnetwork_seeds`` from --seeds, --qnetwork-seeds and --full."""
    full = bool(args.full)
    n_seeds = args.seeds if args.seeds is not None else (FULL_SEEDS if full else QUICK_SEEDS)
    if args.qnetwork_seeds is None:
        args.qnetwork_seeds = n_seeds if full else min(QUICK_QNETWORK_SEEDS, n_seeds)
    if args.qnetwork_seeds > n_seeds:
        parser.error(f"--qnetwork-seeds ({args.qnetwork_seeds}) cannot exceed the number of seeds ({n_seeds})")
    args.n_seeds = n_seeds


def result_set(args: argparse.Namespace) -> ResultSet:
    """The run's result set: the table's (``table2``) or a sweep's (``sweep_k``, ``sweep_tolerance``) files."""
    if args.sweep_k is not None or args.sweep_tolerance is not None:
        name = "sweep_k" if args.sweep_k is not None else "sweep_tolerance"
        files = [f"{name}.json", f"{name}.md", f"{name}.png"]
    else:
        name = "table2"
        files = [
            "table2.json",
            "table2.md",
            *(f"trajectories-{a}.png" for a in args.arenas),
            *(f"episodes-{a}.html" for a in args.arenas),
            "decision_time.png",
        ]
    options = {k: v for k, v in vars(args).items() if k != "argv"}
    return ResultSet(
        args.out, name, command=" ".join(["shieldgame reproduce", *args.argv]), options=options, files=files
    )


def _render(draws: dict[str, Callable[[Path], None]]) -> dict[str, bytes | Exception]:
    """Each figure's PNG bytes, or the error that stopped it (a figure never costs the data)."""
    out: dict[str, bytes | Exception] = {}
    for filename, draw in draws.items():
        try:
            out[filename] = figure_bytes(draw)
        except Exception as err:
            out[filename] = err
    return out


def _stage(results: ResultSet, data: dict[str, bytes], figures: dict[str, bytes | Exception]) -> None:
    """The data files first, then the figures; a figure that failed is recorded in the manifest instead."""
    for filename, payload in data.items():
        results.add(filename, payload)
    for filename, png in figures.items():
        if isinstance(png, Exception):
            results.record_failure(filename, png)
        else:
            results.add(filename, png)


def _run_sweep(args: argparse.Namespace, results: ResultSet, command: str, tic: float, progress: bool) -> int:
    """The K/ε or tolerance sweep, staged in ``results``; the shielded collisions."""
    seeds = tuple(range(args.seeds if args.seeds is not None else SWEEP_SEEDS))
    if args.sweep_k is not None:
        ss = SweepSettings(
            seeds=seeds,
            ks=tuple(args.sweep_k),
            epsilons=tuple(args.sweep_epsilons),
            max_steps=args.max_steps,
            arenas=args.arenas,
        )
    else:
        ss = SweepSettings(
            seeds=seeds,
            epsilons=tuple(args.sweep_epsilons),
            max_steps=args.max_steps,
            arenas=args.arenas,
            planner=args.planner,
            tolerances=tuple(args.sweep_tolerance),
        )
    stem = results.name
    # the K/ε sweep is a shipped grid; the converged planner's tolerance sweep keeps its own loop
    gather = collect_sweep_grid if ss.planner == "sampler" else collect_sweep
    result = sweep_table(ss, gather(ss, args.jobs, progress))
    wall = time.perf_counter() - tic
    data = {
        f"{stem}.json": to_json(result).encode(),
        f"{stem}.md": render_sweep_markdown(ss, result, wall, command).encode(),
    }
    _stage(results, data, _render({f"{stem}.png": lambda p: plot_sweep(ss, result, p)}))
    return sum(int(r["collisions"]) for rows in result.values() for r in rows.values())  # all shielded


def _run_table(
    args: argparse.Namespace, results: ResultSet, command: str, tic: float, progress: bool
) -> tuple[int, list[str]]:
    """Table II and its figures and pages, staged in ``results``; the shielded collisions and the summary lines."""
    settings = Settings(
        seeds=tuple(range(args.n_seeds)),
        qnetwork_seeds=tuple(range(args.qnetwork_seeds)),
        k=args.k,
        epsilon=args.epsilon,
        max_steps=args.max_steps,
        qnetwork_episodes=args.qnetwork_episodes,
        arenas=args.arenas,
        planner=args.planner,
        tolerance=args.tolerance,
        window_margin=args.window_margin,
    )
    collected = collect_grid(settings, args.jobs, progress)  # the shipped grid grids/table2.toml
    result = table(settings, collected)
    wall = time.perf_counter() - tic
    data = {
        "table2.json": to_json(result).encode(),
        "table2.md": render_markdown(settings, result, wall, command).encode(),
    }
    for name in settings.arenas:
        data[f"episodes-{name}.html"] = episode_page(name, collected["runs"][name], settings).encode()
    draws: dict[str, Callable[[Path], None]] = {
        f"trajectories-{name}.png": lambda p, name=name: plot_trajectories(
            name, collected["runs"][name], p, settings.seeds[0]
        )
        for name in settings.arenas
    }
    draws["decision_time.png"] = lambda p: plot_decision_time(settings, result, p)
    _stage(results, data, _render(draws))
    return shielded_collisions(result), summary_lines(settings, result)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = parse_args(argv)
    command = "shieldgame reproduce" + ("" if not argv else " " + " ".join(argv))
    progress = not args.no_progress
    tic = time.perf_counter()
    results = result_set(args)
    summary: list[str] = []
    # a figure that fails is recorded in the manifest; the data is kept
    with results:
        if args.sweep_k is not None or args.sweep_tolerance is not None:
            bad = _run_sweep(args, results, command, tic, progress)
        else:
            bad, summary = _run_table(args, results, command, tic, progress)
        manifest = results.commit()
    if summary:  # Table II as computed (the sweeps' tables are in their .md files)
        print(
            "\n".join(["Table II (ratio = time steps / optimal time steps; decision ms per step):", "", *summary, ""])
        )
    written = [str(p) for p in results.paths]
    print(f"wrote {', '.join(written)} and {manifest} in {time.perf_counter() - tic:.1f} s")
    if results.failed:
        print(
            f"shieldgame reproduce: error: could not write {', '.join(results.failed)} (the data is written; "
            "the manifest records the failure)",
            file=sys.stderr,
        )
    if bad:
        print(f"SAFETY VIOLATION: shielded methods collided {bad} times", file=sys.stderr)
        return 1
    return 1 if results.failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
