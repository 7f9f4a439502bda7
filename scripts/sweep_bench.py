"""The ``sweep`` section of ``shieldgame bench``: the sweep engine's overhead, Ray against the local pool, per-task cost.

Three figures, each a median over alternating repetitions in one run:

* ``reproduce_ratio``: the quick reproduction's runs and table through the
  shipped grid (``reproduce`` today) over the same through the
  reproduction's own loops (:func:`shieldgame.scripts.reproduce_runs.collect`,
  the code path before the grid); target <= 1.1.
* ``ray_ratio``: the quick grid on a local Ray of 2 CPUs over the local pool
  with 2 workers, Ray's start-up included (``ray_ratio_warm``: a Ray already
  running); target <= 1.5.
* ``per_task_overhead_seconds``: what a Ray task costs beyond its runs (the
  2-CPU wall time times 2, less the runs' own seconds in the workers, over
  the tasks), and from it :func:`cluster_estimate`, the expected wall time
  and speed-up on more CPUs.

``--quick`` uses 4 seeds (1 for the Q-network) instead of 20 (3), one repetition.
"""

from __future__ import annotations

import math
import statistics
import time
from typing import Any

__all__ = ["measure", "cluster_estimate"]


def cluster_estimate(run_seconds: list[float], overhead: float, batch: int, cpus: int, startup: float) -> float:
    """Estimated wall seconds of the runs on ``cpus`` CPUs: start-up, then the tasks dealt out longest first.

    Each task is ``batch`` runs plus ``overhead``; a greedy longest-first
    schedule over the CPUs gives the makespan (the longest task bounds it
    from below however many CPUs there are).
    """
    tasks = [sum(run_seconds[i : i + batch]) + overhead for i in range(0, len(run_seconds), batch)]
    loads = [0.0] * max(1, cpus)
    for t in sorted(tasks, reverse=True):
        i = loads.index(min(loads))
        loads[i] += t
    return startup + max(loads)


def _reproduce_times(settings: Any, jobs: int, repeats: int) -> tuple[float, float]:
    """Median seconds of the quick reproduction through its own loops and through the grid."""
    from shieldgame.scripts import reproduce_runs as rr
    from shieldgame.scripts.reproduce_grid import collect_grid
    from shieldgame.scripts.reproduce_report import table

    old_times, new_times = [], []
    for _ in range(repeats):  # alternating, so a change of load hits both paths alike
        tic = time.perf_counter()
        table(settings, rr.collect(settings, jobs, False))
        old_times.append(time.perf_counter() - tic)
        tic = time.perf_counter()
        table(settings, collect_grid(settings, jobs, False))
        new_times.append(time.perf_counter() - tic)
    return statistics.median(old_times), statistics.median(new_times)


def _ray_times(grid: Any, jobs: int, repeats: int) -> dict[str, Any]:
    """Median seconds of the grid on the local pool, on a fresh local Ray (start-up apart) and its run statistics."""
    import ray

    from shieldgame.scripts.sweep import run_grid

    local_times, ray_times, warm_times, startups = [], [], [], []
    stats: dict[str, Any] = {}
    run_seconds: list[float] = []
    for _ in range(repeats):
        tic = time.perf_counter()
        run_grid(grid, jobs=jobs)
        local_times.append(time.perf_counter() - tic)
        tic = time.perf_counter()
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, logging_level="warning")
        startups.append(time.perf_counter() - tic)
        try:
            tic = time.perf_counter()
            _, stats = run_grid(grid, backend="ray")
            warm_times.append(time.perf_counter() - tic)
            run_seconds = list(stats["run_seconds"].values())
        finally:
            ray.shutdown()
        ray_times.append(startups[-1] + warm_times[-1])
    local, cold, warm = (statistics.median(x) for x in (local_times, ray_times, warm_times))
    return {
        "local": local,
        "cold": cold,
        "warm": warm,
        "startup": statistics.median(startups),
        "stats": stats,
        "run_seconds": run_seconds,
    }


def measure(quick: bool) -> dict[str, Any]:
    from shieldgame.scripts import reproduce_runs as rr
    from shieldgame.scripts.reproduce_grid import table2_grid

    seeds, qseeds = (4, 1) if quick else (rr.QUICK_SEEDS, rr.QUICK_QNETWORK_SEEDS)
    settings = rr.Settings(seeds=tuple(range(seeds)), qnetwork_seeds=tuple(range(qseeds)))
    repeats = 1 if quick else 3
    jobs = 2
    rr.warm_up()
    old, new = _reproduce_times(settings, jobs, repeats)
    timed = _ray_times(table2_grid(settings), jobs, repeats)
    local, cold, warm, startup = timed["local"], timed["cold"], timed["warm"], timed["startup"]
    stats, run_seconds = timed["stats"], timed["run_seconds"]
    overhead = max(0.0, (warm * stats["cpus"] - sum(run_seconds)) / stats["tasks"])
    estimates = {
        str(c): round(cluster_estimate(sorted(run_seconds, reverse=True), overhead, stats["batch"], c, startup), 2)
        for c in (2, 8, 32, 128)
    }
    return {
        "seeds": seeds,
        "qnetwork_seeds": qseeds,
        "repeats": repeats,
        "jobs": jobs,
        "reproduce_loops_seconds": round(old, 2),
        "reproduce_grid_seconds": round(new, 2),
        "reproduce_ratio": round(new / old, 3),
        "reproduce_target": 1.1,
        "local_seconds": round(local, 2),
        "ray_seconds": round(cold, 2),
        "ray_warm_seconds": round(warm, 2),
        "ray_startup_seconds": round(startup, 2),
        "ray_ratio": round(cold / local, 3),
        "ray_ratio_warm": round(warm / local, 3),
        "ray_target": 1.5,
        "runs": len(run_seconds),
        "ray_tasks": stats["tasks"],
        "ray_batch": stats["batch"],
        "run_seconds_sum": round(sum(run_seconds), 2),
        "run_seconds_max": round(max(run_seconds), 2),
        "per_task_overhead_seconds": round(overhead, 3),
        "estimated_seconds_on_cpus": estimates,
        "estimated_speedup_on_128_cpus": round((sum(run_seconds) + startup) / estimates["128"], 1)
        if not math.isclose(estimates["128"], 0.0)
        else None,
    }
