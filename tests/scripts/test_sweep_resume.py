"""A sweep killed with SIGKILL mid-way resumes with only the missing runs, and ends with the uninterrupted tables.

The sweep runs in a subprocess of its own session; once a few run files are
in its store, the whole process group gets SIGKILL. The store's log names
every run each invocation executed (by process id), which is what is counted.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from shieldgame.metrics import without_timing
from shieldgame.scripts import resultset
from shieldgame.scripts.sweep_grid import load_grid

GRID = """
name = "resume"
worlds = ["paper-gate"]
seeds = 8
[protocol]
max_steps = 30
[[learner]]
name = "dyna-q"
kind = "dyna-q"
options = { episodes = 300 }
[[shield]]
name = "fallback"
kind = "fallback"
[[shield]]
name = "pred"
kind = "predictive"
options = { horizon = 1, planning_steps = 300 }
"""


def _sweep(grid: Path, out: Path, *extra: str) -> list[str]:
    return [
        sys.executable,
        "-m",
        "shieldgame.scripts.sweep",
        str(grid),
        "--out",
        str(out),
        "--jobs",
        "1",
        "--no-progress",
        *extra,
    ]


def _stored(out: Path) -> set[str]:
    return {p.stem for p in (out / "runs").glob("*.json")}


def _executed(out: Path) -> dict[int, list[str]]:
    """pid -> the run keys that process executed, from the store's log."""
    by_pid: dict[int, list[str]] = {}
    for line in (out / "runs" / "log.txt").read_text().splitlines():
        pid, key, _seconds = line.split()
        by_pid.setdefault(int(pid), []).append(key)
    return by_pid


def test_a_killed_sweep_resumes_with_only_the_missing_runs(tmp_path):
    grid = tmp_path / "resume.toml"
    grid.write_text(GRID)
    keys = [r.key for r in load_grid(grid).runs()]
    out = tmp_path / "killed"
    first = subprocess.Popen(
        _sweep(grid, out), start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
    )
    deadline = time.monotonic() + 300
    try:
        while len(_stored(out) if (out / "runs").is_dir() else ()) < 2:
            assert first.poll() is None, f"the sweep ended before it could be killed: {first.stderr.read()}"
            assert time.monotonic() < deadline, "no run finished within 300 s"
            time.sleep(0.02)
    finally:
        os.killpg(first.pid, signal.SIGKILL)  # the sweep's own process group (its session)
        first.wait(timeout=60)
        first.stderr.close()
    assert first.returncode == -signal.SIGKILL
    done_before = _stored(out)
    assert 2 <= len(done_before) < len(keys), "the kill must land mid-way"
    assert not (out / "resume.manifest.json").exists()  # the killed sweep left no result set

    second = subprocess.run(_sweep(grid, out), capture_output=True, text=True, timeout=600)
    assert second.returncode == 0, second.stderr
    missing = [k for k in keys if k not in done_before]
    assert f"{len(keys)} runs ({len(missing)} executed, {len(done_before)} reused" in second.stdout
    by_pid = _executed(out)
    resumed = [ks for pid, ks in by_pid.items() if pid != first.pid]
    assert len(resumed) == 1 and sorted(resumed[0]) == sorted(missing)  # exactly the missing runs ran again
    assert not [p for p in (out / "runs").iterdir() if p.name.endswith(".tmp")]  # the kill's leftovers are gone

    clean = tmp_path / "clean"
    assert subprocess.run(_sweep(grid, clean), capture_output=True, timeout=600).returncode == 0
    resultset.verify(out, "resume")
    for name in ("resume.json", "resume-summary.json"):
        assert without_timing(json.loads((out / name).read_text())) == without_timing(
            json.loads((clean / name).read_text())
        )
    assert (
        (out / "resume.csv").read_text().count("\n") == (clean / "resume.csv").read_text().count("\n") == 1 + 8 * 2 * 6
    )

    # more seeds: only the new ones run
    third = subprocess.run(_sweep(grid, out, "--seeds", "10"), capture_output=True, text=True, timeout=600)
    assert third.returncode == 0, third.stderr
    assert "10 runs (2 executed, 8 reused" in third.stdout
    new = [ks for pid, ks in _executed(out).items() if pid not in by_pid]
    assert len(new) == 1 and len(new[0]) == 2 and not set(new[0]) & set(keys)
