"""Worker process pools whose workers die with the command that started them.

A :class:`~concurrent.futures.ProcessPoolExecutor`'s workers wait on their
task queue forever once the process that owns the pool is killed (SIGKILL
runs no clean-up), and a worker busy with a run goes on computing it. Every
pool of the command line (``sweep``, ``reproduce``, ``worlds``) is made by
:func:`worker_pool`, whose initializer :func:`die_with_parent` ties each
worker's life to its parent's:

* on Linux, ``prctl(PR_SET_PDEATHSIG, SIGKILL)``: the kernel kills the worker
  when its parent dies (the command itself for ``fork`` and ``spawn``
  workers; the forkserver for ``forkserver`` workers, which exits when the
  command that started it dies);
* everywhere, a watchdog thread that ends the worker once its parent process
  changes (it was re-parented: the parent died) or the command's process is
  gone. It runs between Python bytecodes, so a worker inside one long compiled
  call notices at the call's end; the Linux signal needs no such point.
"""

from __future__ import annotations

import os
import sys
import threading
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from typing import Any

__all__ = ["worker_pool", "die_with_parent", "start_method", "pool_size", "run_tasks", "WATCH_SECONDS"]

#: How often the watchdog looks at the parent (seconds).
WATCH_SECONDS = 0.5

_PR_SET_PDEATHSIG = 1  # linux/prctl.h


def _parent_death_signal() -> bool:
    """Ask the kernel to SIGKILL this process when its parent dies (Linux); True if it took."""
    if not sys.platform.startswith("linux"):
        return False
    import ctypes
    import ctypes.util
    import signal

    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        return libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # exists, but not ours to signal
        return True
    return True


def die_with_parent(owner: int) -> None:
    """A pool initializer: end this worker when its parent or the process ``owner`` (the command) dies."""
    parent = os.getppid()
    _parent_death_signal()
    if parent != os.getppid() or not _alive(owner):  # it died before the signal was asked for
        os._exit(1)

    def watch() -> None:
        event = threading.Event()
        while not event.wait(WATCH_SECONDS):
            if os.getppid() != parent or not _alive(owner):
                os._exit(1)

    threading.Thread(target=watch, name="die-with-parent", daemon=True).start()


def worker_pool(jobs: int, start_method: str) -> ProcessPoolExecutor:
    """A pool of ``jobs`` worker processes started by ``start_method``, each dying with this process."""
    import multiprocessing

    return ProcessPoolExecutor(
        max_workers=jobs,
        mp_context=multiprocessing.get_context(start_method),
        initializer=die_with_parent,
        initargs=(os.getpid(),),
    )


def _call(task: tuple[str, Callable[..., dict[str, Any]], tuple[Any, ...]]) -> tuple[str, dict[str, Any]]:
    key, fn, args = task
    return key, fn(*args)


def start_method() -> str:
    """How worker processes start: fork where it is safe (fast: the compiled kernels come along), else a fresh interpreter.

    A process that has already used torch may hold its OpenMP thread pool, and
    a forked child that then runs torch can hang; a library caller (or the test
    suite) that imported torch gets ``forkserver``/``spawn`` instead.
    """
    import multiprocessing

    methods = multiprocessing.get_all_start_methods()
    if "fork" in methods and "torch" not in sys.modules:
        return "fork"
    return "forkserver" if "forkserver" in methods else "spawn"


def pool_size(jobs: int, n_tasks: int) -> int:
    """The worker processes for ``n_tasks`` tasks when ``jobs`` are asked for: at most one per task and per CPU.

    More workers than tasks or than CPUs only cost start-up time and memory.
    """
    return max(1, min(int(jobs), int(n_tasks), os.cpu_count() or 1))


def run_tasks(
    tasks: list[tuple[str, Callable[..., dict[str, Any]], tuple[Any, ...]]],
    sizes: dict[str, int],
    jobs: int,
    progress: bool,
    desc: str,
) -> dict[str, dict[str, Any]]:
    """Run ``(key, fn, args)`` tasks, in ``jobs`` processes; results by key (order never matters).

    ``sizes[key]`` is how many runs a task holds: the progress bar counts runs.
    """
    from tqdm.auto import tqdm

    jobs = pool_size(jobs, len(tasks))
    results: dict[str, dict[str, Any]] = {}
    bar = tqdm(total=sum(sizes.values()), desc=desc, unit="run", disable=not progress, file=sys.stderr)
    try:
        if jobs == 1:
            for task in tasks:
                key, res = _call(task)
                results[key] = res
                bar.update(sizes[key])
        else:
            from concurrent.futures import as_completed

            with worker_pool(jobs, start_method()) as pool:  # the workers die with this process
                futures = [pool.submit(_call, task) for task in tasks]
                for fut in as_completed(futures):
                    key, res = fut.result()
                    results[key] = res
                    bar.update(sizes[key])
    finally:
        bar.close()
    return results
