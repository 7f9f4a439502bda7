"""Worker processes die with their command: SIGKILL of a sweep leaves no worker behind (forked or forkserver).

The sweep runs in a subprocess with two long runs on two workers; once both
workers exist, only the sweep's own process gets SIGKILL (no clean-up runs,
nothing else is signalled). Every process that descended from it must then
be gone (or a zombie: dead, not yet reaped) within a bounded wait; the wait
is a limit, not a measurement of speed.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads the process tree from /proc")

GRID = """
name = "orphans"
worlds = ["paper-gate"]
seeds = 2
[[learner]]
name = "slow"
kind = "dyna-q"
options = { episodes = 2000000 }
[[shield]]
name = "fallback"
kind = "fallback"
"""

#: Runs the sweep CLI with the pool's start method forced (the sweep picks fork unless torch is loaded).
DRIVER = """
import sys
import shieldgame.scripts.reproduce_runs as runs
runs._start_method = lambda: sys.argv[1]
from shieldgame.scripts.cli import main
raise SystemExit(main(sys.argv[2:]))
"""


def _state_and_parent(pid: int) -> tuple[str, int] | None:
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except (FileNotFoundError, ProcessLookupError, PermissionError):
        return None
    fields = text[text.rindex(")") + 2 :].split()
    return fields[0], int(fields[1])


def _descendants(root: int) -> set[int]:
    parents = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            info = _state_and_parent(int(entry.name))
            if info is not None:
                parents[int(entry.name)] = info[1]
    found, frontier = set(), {root}
    while frontier:
        children = {pid for pid, ppid in parents.items() if ppid in frontier} - found
        found |= children
        frontier = children
    return found


def _living(pids: set[int]) -> set[int]:
    out = set()
    for pid in pids:
        info = _state_and_parent(pid)
        if info is not None and info[0] not in ("Z", "X"):
            out.add(pid)
    return out


@pytest.mark.parametrize("method", ["fork", "forkserver"])
def test_sweep_workers_die_with_a_killed_sweep(method: str, tmp_path: Path) -> None:
    grid = tmp_path / "grid.toml"
    grid.write_text(GRID)
    command = [
        sys.executable,
        "-c",
        DRIVER,
        method,
        "sweep",
        str(grid),
        "--out",
        str(tmp_path / "out"),
        "--jobs",
        "2",
        "--no-progress",
    ]
    proc = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    workers: set[int] = set()
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            # the two pool workers (and, with forkserver, the server above them)
            workers = _descendants(proc.pid)
            if len(workers) >= (3 if method == "forkserver" else 2):
                break
            time.sleep(0.2)
        assert proc.poll() is None, f"the sweep ended early: {proc.stderr.read().decode()[-2000:]}"
        assert len(workers) >= 2, "the sweep's workers never started"
        time.sleep(1.0)  # let the workers get into their runs
        workers |= _descendants(proc.pid)
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        deadline = time.monotonic() + 30
        while _living(workers) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert not _living(workers), f"workers {sorted(_living(workers))} outlived their killed sweep"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for pid in _living(workers):  # only processes this test started
            os.kill(pid, signal.SIGKILL)
        if proc.stderr is not None:
            proc.stderr.close()
