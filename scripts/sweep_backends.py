"""Where a sweep's runs execute: a local process pool, or Ray tasks on a local Ray or a cluster.

Both call :func:`shieldgame.scripts.sweep_runs.execute_run` on the same
:class:`~shieldgame.scripts.sweep_spec.RunSpec` objects and hand each
finished run to ``on_done(run, rows, seconds)`` in the driver, in whatever
order they finish; the rows depend only on the run, so the backends agree
once timings are dropped.

* ``local``: one task per run in ``jobs`` worker processes (forked, or a
  forkserver once torch is loaded, as ``reproduce`` does); ``jobs = 1`` runs
  in this process.
* ``ray``: the runs batched into Ray tasks of ``batch`` runs (a network
  learner's run, seconds long, is a task of its own; Ray's own
  guidance: tasks of a few milliseconds lose to their scheduling overhead; a
  run here is 0.1-1 s, so a task of several keeps the overhead small while
  leaving enough tasks to balance the cluster). ``ray.init()`` starts a local
  Ray unless ``address`` names a cluster (``auto``, ``ray://host:10001``);
  the cluster's workers need ``shieldgame`` installed (``pip install
  'shieldgame[ray]'``).
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable, Sequence
from typing import Any

from shieldgame.scripts.sweep_grid import RunSpec
from shieldgame.scripts.sweep_runs import execute_run

__all__ = ["BACKENDS", "run_local", "run_ray", "default_batch", "timed_batch"]

BACKENDS = ("local", "ray")

#: Learners that train for seconds (a network) rather than milliseconds: their runs start first, one per Ray task.
SLOW_LEARNERS = ("qnetwork",)

OnDone = Callable[[RunSpec, list[dict[str, Any]], float], None]


def _timed(run: RunSpec) -> tuple[list[dict[str, Any]], float]:
    tic = time.perf_counter()
    rows = execute_run(run)
    return rows, time.perf_counter() - tic


def timed_batch(runs: Sequence[RunSpec]) -> list[tuple[list[dict[str, Any]], float]]:
    """A Ray task's work: every run of the batch, with its seconds, in the order given."""
    return [_timed(run) for run in runs]


def run_local(runs: Sequence[RunSpec], on_done: OnDone, *, jobs: int) -> None:
    """Execute ``runs`` in ``jobs`` local processes (capped at the runs and the CPUs)."""
    from shieldgame.scripts.reproduce_runs import _start_method, pool_size

    jobs = pool_size(jobs, len(runs))
    if jobs == 1:
        for run in runs:
            rows, seconds = _timed(run)
            on_done(run, rows, seconds)
        return
    from concurrent.futures import as_completed

    from shieldgame.scripts.workers import worker_pool

    with worker_pool(jobs, _start_method()) as pool:  # the workers die with this process
        futures = {pool.submit(_timed, run): run for run in runs}
        for future in as_completed(futures):
            rows, seconds = future.result()
            on_done(futures[future], rows, seconds)


def default_batch(n_runs: int, cpus: int) -> int:
    """Runs per Ray task: about four tasks per CPU (balance) but at most 16 runs a task (resume granularity)."""
    return max(1, min(16, math.ceil(n_runs / max(1, 4 * cpus))))


def run_ray(
    runs: Sequence[RunSpec], on_done: OnDone, *, address: str | None, num_cpus: int | None, batch: int | None
) -> dict[str, Any]:
    """Execute ``runs`` as Ray tasks of ``batch`` runs; returns what was used (cpus, batch, tasks)."""
    from shieldgame.scripts.console import require_extra

    ray = require_extra("ray", "ray", command="sweep", what="--backend ray")
    started_here = not ray.is_initialized()
    if started_here:
        options: dict[str, Any] = {
            "include_dashboard": False,
            "log_to_driver": False,
            "configure_logging": True,
            "logging_level": "warning",
        }
        if address:
            ray.init(address=address, **options)
        else:
            ray.init(num_cpus=num_cpus, **options)
    try:
        cpus = int(ray.cluster_resources().get("CPU", 1))
        size = batch or default_batch(len(runs), cpus)
        remote = ray.remote(num_cpus=1)(timed_batch)
        slow = [run for run in runs if run.learner.kind in SLOW_LEARNERS]
        fast = [run for run in runs if run.learner.kind not in SLOW_LEARNERS]
        # a slow run is a task of its own (batched, it would be the one task everything waits for)
        chunks = [[run] for run in slow] + [fast[i : i + size] for i in range(0, len(fast), size)]
        pending: dict[Any, list[RunSpec]] = {}
        for chunk in chunks:
            pending[remote.remote(chunk)] = chunk
        tasks = len(pending)
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            for ref in done:
                chunk = pending.pop(ref)
                for run, (rows, seconds) in zip(chunk, ray.get(ref)):
                    on_done(run, rows, seconds)
        return {"cpus": cpus, "batch": size, "tasks": tasks}
    finally:
        if started_here:
            ray.shutdown()
        sys.stdout.flush()
