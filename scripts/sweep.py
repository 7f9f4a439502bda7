"""Run an experiment grid, locally or on Ray: one row per deployment, summaries, plots, resumable.

    shieldgame sweep GRID.toml                          # a local process pool
    shieldgame sweep GRID.toml --backend ray            # Ray tasks on a local Ray
    shieldgame sweep GRID.toml --backend ray --address auto   # ... on a running cluster
    shieldgame sweep table2                             # a shipped grid (table2, sweep_k, credit, example) by name
    shieldgame sweep --example                          # print a commented grid file

The grid (:mod:`shieldgame.scripts.sweep_grid`) names the worlds, seeds,
learners, shields, their options and axes, and the protocol. A run is one
training followed by the deployments of every shield configuration that
shares it (:mod:`shieldgame.scripts.sweep_runs`); the backends are
:mod:`shieldgame.scripts.sweep_backends`.

Outputs under ``--out`` (default ``runs/sweeps/<grid name>/``, git-ignored):

* ``runs/<key>.json``: each finished run, written atomically under the hash
  of its configuration (:mod:`shieldgame.scripts.sweep_store`). A sweep that
  was killed, or is run again with more seeds or worlds, executes only the
  runs it does not find; ``runs/log.txt`` lists what each invocation ran.
* the result set ``<name>``: ``<name>.csv`` and ``<name>.json`` (every row:
  configuration columns, seeds, metrics, timings; ``<name>.parquet`` too when
  pyarrow is installed), ``<name>-summary.json`` and ``<name>-summary.md``
  (grouped by ``--group-by`` with 95% bootstrap intervals),
  ``<name>-<metric>.png`` (each metric against ``--plot-axis``), and last the
  manifest ``<name>.manifest.json`` (:mod:`shieldgame.scripts.resultset`).

Timing columns contain ``seconds``; everything else is determined by the
grid, so two sweeps of one grid, on either backend, with any ``--jobs``,
give the same tables once :func:`shieldgame.metrics.without_timing` drops them.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from shieldgame.scripts.options import add_memory_budget, check_budgets, output_path, positive_int
from shieldgame.scripts.resultset import ResultSet, ResultSetError
from shieldgame.scripts.sweep_backends import BACKENDS, SLOW_LEARNERS, run_local, run_ray
from shieldgame.scripts.sweep_grid import MAX_RUNS, Grid, GridError, RunSpec, example_text, load_grid, shipped_grid_path
from shieldgame.scripts.sweep_report import (
    budget_markdown,
    budget_table,
    columns,
    credit_text,
    plot_metric,
    resolve_column,
    rows_csv,
    rows_json,
    rows_parquet,
    summarize_rows,
    summary_markdown,
)
from shieldgame.scripts.sweep_store import RunStore

__all__ = ["build_parser", "parse_args", "main", "run_grid", "SweepStats", "result_files", "unsafe_steps"]


class SweepStats(dict):
    """What a sweep did: ``runs``, ``executed``, ``reused``, ``seconds``, ``run_seconds`` (key -> seconds of each
    executed run, in its worker) and the backend's details (Ray: ``cpus``, ``batch``, ``tasks``)."""


def run_grid(
    grid: Grid,
    *,
    backend: str = "local",
    jobs: int = 1,
    progress: bool = False,
    store: RunStore | None = None,
    address: str | None = None,
    num_cpus: int | None = None,
    batch: int | None = None,
    on_run: Callable[[RunSpec], None] | None = None,
) -> tuple[list[dict[str, Any]], SweepStats]:
    """Every row of ``grid`` (in the grid's order), executing only the runs ``store`` does not hold.

    With a store each finished run is saved as it arrives, so an interrupted
    call loses only the runs in flight.
    """
    tic = time.perf_counter()
    runs = grid.runs()
    found = _stored_rows(store, runs)
    todo = [run for run in runs if run.key not in found]
    todo.sort(key=lambda run: run.learner.kind not in SLOW_LEARNERS)  # stable: the grid's order otherwise
    reused = len(found)
    bar = _progress_bar(grid, len(runs), reused, progress)
    run_seconds: dict[str, float] = {}

    def on_done(run: RunSpec, rows: list[dict[str, Any]], seconds: float) -> None:
        if store is not None:
            store.save(run, rows, seconds)
        found[run.key] = rows
        run_seconds[run.key] = seconds
        if on_run is not None:
            on_run(run)
        bar.update(1)

    details: dict[str, Any] = {}
    try:
        if todo:
            details = _execute(todo, on_done, backend, jobs=jobs, address=address, num_cpus=num_cpus, batch=batch)
    finally:
        bar.close()
    rows = [row for run in runs for row in found[run.key]]
    stats = SweepStats(
        runs=len(runs),
        executed=len(todo),
        reused=reused,
        seconds=time.perf_counter() - tic,
        backend=backend,
        run_seconds=run_seconds,
        **details,
    )
    return rows, stats


def _stored_rows(store: RunStore | None, runs: Sequence[RunSpec]) -> dict[str, list[dict[str, Any]]]:
    """The rows of every run ``store`` holds, by key (the store prepared first)."""
    found: dict[str, list[dict[str, Any]]] = {}
    if store is not None:
        store.prepare()
        for run in runs:
            rows = store.load(run)
            if rows is not None:
                found[run.key] = rows
    return found


def _progress_bar(grid: Grid, total: int, done: int, progress: bool) -> Any:
    from tqdm.auto import tqdm

    return tqdm(
        total=total,
        initial=done,
        desc=f"sweep {grid.name}",
        unit="run",
        disable=not progress,
        file=sys.stderr,
        smoothing=0.1,
    )


def _execute(
    todo: list[RunSpec], on_done: Callable[..., None], backend: str, *, jobs: int, **ray: Any
) -> dict[str, Any]:
    """Run ``todo`` on ``backend``, ``on_done`` per finished run; the backend's details (Ray's: cpus, batch, tasks)."""
    if backend == "local":
        run_local(todo, on_done, jobs=jobs)
        return {}
    if backend == "ray":
        return run_ray(todo, on_done, **ray)
    raise ValueError(f"unknown backend {backend!r}; expected one of {', '.join(BACKENDS)}")


# ---------------------------------------------------------------------------
# the command line
# ---------------------------------------------------------------------------
def _names(text: str) -> tuple[str, ...]:
    names = tuple(p.strip() for p in text.split(",") if p.strip())
    if not names:
        raise argparse.ArgumentTypeError(f"expected comma-separated column names, got {text!r}")
    return names


def _add_ray_options(parser: argparse.ArgumentParser) -> None:
    """The options of ``--backend ray``: the cluster, a local Ray's CPUs, the runs per task."""
    parser.add_argument(
        "--address",
        default=None,
        help="with --backend ray: the cluster to join (auto, ray://HOST:10001); default: a local Ray",
    )
    parser.add_argument(
        "--num-cpus",
        type=positive_int,
        default=None,
        help="with --backend ray and no --address: the local Ray's CPUs (default: all)",
    )
    parser.add_argument(
        "--batch",
        type=positive_int,
        default=None,
        help="with --backend ray: runs per Ray task (default: about 4 tasks per CPU, at most 16)",
    )


def build_parser() -> argparse.ArgumentParser:
    from shieldgame.scripts.console import parser as make_parser
    from shieldgame.scripts.reproduce_runs import DEFAULT_JOBS

    parser = make_parser("sweep", __doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument(
        "grid", nargs="?", help="the grid file (TOML), or a shipped grid's name: table2, sweep_k, credit, example"
    )
    parser.add_argument("--example", action="store_true", help="print a commented example grid and exit")
    parser.add_argument(
        "--backend",
        choices=BACKENDS,
        default="local",
        help="local: a process pool (default); ray: Ray tasks (pip install 'shieldgame[ray]')",
    )
    _add_ray_options(parser)
    parser.add_argument(
        "--jobs",
        type=positive_int,
        default=DEFAULT_JOBS,
        help=f"with --backend local: worker processes (default {DEFAULT_JOBS}); the rows do not depend on it",
    )
    parser.add_argument("--out", type=output_path, default=None, help="output folder (default: runs/sweeps/<name>/)")
    parser.add_argument(
        "--seeds",
        type=positive_int,
        default=None,
        help="run seeds 0..n-1 instead of the grid's (more seeds reuse the runs already done)",
    )
    parser.add_argument(
        "--group-by",
        type=_names,
        default=None,
        metavar="COL1,COL2,...",
        help="the summary's grouping columns (default: the grid's [summary] group_by)",
    )
    parser.add_argument(
        "--plot-axis",
        default=None,
        metavar="COL",
        help="the plots' x axis, a grouping column (default: the grid's plot_axis, else the last grouping column)",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_memory_budget(parser)
    return parser


def _grid_path(text: str) -> Path:
    path = Path(text)
    if not path.exists() and "/" not in text and not text.endswith(".toml"):
        shipped = shipped_grid_path(text)
        if shipped.is_file():
            return shipped
    return path


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.example:
        return args
    if args.grid is None:
        parser.error("a grid file is required (shieldgame sweep --example prints one)")
    _check_backend(parser, args)
    check_budgets(parser, args, {})
    if args.seeds is not None and args.seeds > MAX_RUNS:
        parser.error(f"argument --seeds: {args.seeds:,} seeds; a grid holds at most {MAX_RUNS:,} runs")
    grid = _load_checked_grid(parser, args)
    args.grid_spec = grid
    args.group_by, args.plot_axis = _summary_columns(parser, args, grid)
    args.out = args.out or Path("runs") / "sweeps" / grid.name
    if args.out.exists() and not args.out.is_dir():
        parser.error(f"--out {str(args.out)!r} exists and is not a folder")
    args.argv = list(sys.argv[1:] if argv is None else argv)
    try:  # the output folder and its run store must take the results now, not after the runs
        RunStore(args.out / "runs").check(grid.runs())
        result_set(args).prepare()
    except (ResultSetError, ValueError) as err:
        parser.error(f"--out {str(args.out)!r}: {err}")
    return args


def _check_backend(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """The Ray options only with --backend ray, and Ray installed for it."""
    if args.backend != "ray":
        for option, value in (("--address", args.address), ("--num-cpus", args.num_cpus), ("--batch", args.batch)):
            if value is not None:
                parser.error(f"{option} applies to --backend ray")
    elif args.address and args.num_cpus is not None:
        parser.error("--num-cpus sizes a local Ray; a cluster (--address) has its own")
    else:  # one line now, not after the folder is prepared
        from shieldgame.scripts.console import require_extra

        require_extra("ray", "ray", command="sweep", what="--backend ray")


def _load_checked_grid(parser: argparse.ArgumentParser, args: argparse.Namespace) -> Grid:
    """The grid file with ``--seeds`` applied, every run's configuration checked (an argparse error otherwise)."""
    from shieldgame.scripts.sweep_check import check_grid

    try:
        grid = load_grid(_grid_path(args.grid))
        if args.seeds is not None:
            grid = grid.with_(seeds=tuple(range(args.seeds)))
        check_grid(grid)  # every run's configuration, before the first run
    except GridError as err:
        parser.error(str(err))
    return grid


def _summary_columns(
    parser: argparse.ArgumentParser, args: argparse.Namespace, grid: Grid
) -> tuple[tuple[str, ...], str]:
    """The summary's grouping columns (the plot axis last) and the plot axis, resolved against the rows' columns."""
    from shieldgame.scripts.sweep_runs import row_columns

    group_by = tuple(args.group_by or grid.summary.group_by)
    plot_axis = args.plot_axis or grid.summary.plot_axis or group_by[-1]
    group_by = group_by + (plot_axis,)  # the plots' axis is a grouping column (duplicates dropped below)
    known = row_columns(grid)
    try:  # a typo in a column is an error now, not after the runs
        group_by = tuple(dict.fromkeys(resolve_column(g, known) for g in group_by))
        plot_axis = resolve_column(plot_axis, known)
    except ValueError as err:
        parser.error(f"--group-by/--plot-axis: {err}")
    return group_by, plot_axis


def result_files(name: str, metrics: Sequence[str], *, parquet: bool) -> list[str]:
    """The files of a sweep's result set, data first."""
    return (
        [f"{name}.csv", f"{name}.json"]
        + ([f"{name}.parquet"] if parquet else [])
        + [f"{name}-summary.json", f"{name}-summary.md"]
        + [f"{name}-{m}.png" for m in metrics]
    )


def _has_pyarrow() -> bool:
    import importlib.util

    return importlib.util.find_spec("pyarrow") is not None


def result_set(args: argparse.Namespace) -> ResultSet:
    grid = args.grid_spec
    options = {k: v for k, v in vars(args).items() if k not in ("argv", "grid_spec")}
    return ResultSet(
        args.out,
        grid.name,
        command=" ".join(["shieldgame sweep", *args.argv]),
        options=options,
        files=result_files(grid.name, grid.summary.metrics, parquet=_has_pyarrow()),
    )


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    if args.example:
        print(example_text(), end="")
        return 0
    grid: Grid = args.grid_spec
    results = result_set(args)
    store = RunStore(args.out / "runs")
    rows, stats = run_grid(
        grid,
        backend=args.backend,
        jobs=args.jobs,
        progress=not args.no_progress,
        store=store,
        address=args.address,
        num_cpus=args.num_cpus,
        batch=args.batch,
    )
    manifest = _write_results(results, args, grid, rows, stats)
    print(
        f"sweep {grid.name}: {stats['runs']} runs ({stats['executed']} executed, {stats['reused']} reused from "
        f"{store.folder}) in {stats['seconds']:.1f} s; wrote {len(results.paths)} files and {manifest}"
    )
    unsafe = unsafe_steps(rows)
    if unsafe:
        print(f"SAFETY VIOLATION: exact shields let {unsafe} collisions happen", file=sys.stderr)
        return 1
    return 1 if results.failed else 0


def unsafe_steps(rows: Sequence[dict[str, Any]]) -> int:
    """Collisions an exact shield let happen: in deployments it enforced, and while learning under it (once a run).

    A risk-budget shield's collisions are its hazards, which its budget bounds in probability only
    (the report compares their rate with p).
    """
    deployed = sum(int(r["collision"]) for r in rows if r["enforced"] and r.get("shield.risk_budget") in (None, ""))
    trained = {r["run"]: int(r.get("training_collisions") or 0) for r in rows if r.get("train_shield") != "none"}
    return deployed + sum(trained.values())


def _write_results(
    results: ResultSet, args: argparse.Namespace, grid: Grid, rows: list[dict[str, Any]], stats: SweepStats
) -> Path:
    """The result set's files (rows, summaries with the risk budgets' hazard rates, plots); the manifest's path."""
    from shieldgame.scripts.reproduce_figures import figure_bytes
    from shieldgame.scripts.reproduce_report import to_json

    name, metrics = grid.name, grid.summary.metrics
    group_by, axis = list(args.group_by), args.plot_axis
    summary = summarize_rows(rows, group_by, metrics)
    budgets = budget_table(rows)
    meta = {"grid": name, "source": grid.source, "runs": stats["runs"], "columns": columns(rows)}
    with results:
        results.add(f"{name}.csv", rows_csv(rows))
        results.add(f"{name}.json", rows_json(rows, meta))
        parquet = rows_parquet(rows)
        if parquet is not None:
            results.add(f"{name}.parquet", parquet)
        summary_json = {"group_by": group_by, "groups": summary} | ({"risk_budgets": budgets} if budgets else {})
        results.add(f"{name}-summary.json", to_json(summary_json).encode())
        preamble = (
            f"Grid `{grid.source}`: {stats['runs']} runs ({stats['executed']} executed now, "
            f"{stats['reused']} reused), {len(rows)} deployments; backend {args.backend}." + credit_text(rows)
        )
        text = summary_markdown(f"Sweep {name}", summary, group_by, metrics, preamble) + budget_markdown(budgets)
        results.add(f"{name}-summary.md", text.encode())
        for metric in metrics:
            try:
                png = figure_bytes(lambda p, metric=metric: plot_metric(summary, axis, metric, p))
            except Exception as err:  # a figure never costs the data
                results.record_failure(f"{name}-{metric}.png", err)
            else:
                results.add(f"{name}-{metric}.png", png)
        return results.commit()


if __name__ == "__main__":
    raise SystemExit(main())
