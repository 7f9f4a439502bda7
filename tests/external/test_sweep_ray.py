"""The Ray backend on a local Ray of 2 CPUs gives the local backend's tables once timings are dropped.

Ray is in the ``dev`` extra (``pip install 'shieldgame[ray]'``), so CI runs this.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import pytest

from shieldgame.metrics import without_timing
from shieldgame.scripts import resultset, sweep
from shieldgame.scripts.reproduce_grid import table2_grid
from shieldgame.scripts.reproduce_runs import Settings
from shieldgame.scripts.sweep import run_grid

GRID = """
name = "small"
worlds = ["paper-gate", "paper-obstacle"]
seeds = 2
[protocol]
max_steps = 30
[[learner]]
name = "dyna-q"
kind = "dyna-q"
options = { episodes = 300 }
[[shield]]
name = "unshielded"
kind = "pass-through"
[[shield]]
name = "pred-N{horizon}"
kind = "predictive"
options = { planning_steps = 200 }
axes = { horizon = [0, 2] }
[summary]
group_by = ["world", "shield.horizon"]
"""


@pytest.fixture(scope="module", autouse=True)
def local_ray() -> Iterator[None]:
    """One local Ray of 2 CPUs for the file (the backend joins a Ray that is already running)."""
    import ray

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, logging_level="warning")
    yield
    ray.shutdown()


def test_ray_with_two_cpus_gives_the_local_tables(tmp_path: Path, capsys) -> None:
    grid = tmp_path / "small.toml"
    grid.write_text(GRID)
    local, ray = tmp_path / "local", tmp_path / "ray"
    assert sweep.main([str(grid), "--out", str(local), "--jobs", "1", "--no-progress"]) == 0
    # one run per Ray task: 4 runs in 4 tasks, finishing in any order
    assert sweep.main([str(grid), "--out", str(ray), "--backend", "ray", "--batch", "1", "--no-progress"]) == 0
    assert "4 runs (4 executed, 0 reused" in capsys.readouterr().out
    resultset.verify(ray, "small")
    for name in ("small.json", "small-summary.json"):
        a = without_timing(json.loads((local / name).read_text()))
        b = without_timing(json.loads((ray / name).read_text()))
        assert a == b, name
    rows = json.loads((ray / "small.json").read_text())["rows"]
    assert len(rows) == 2 * 2 * 3 * 6 and any(r["collision"] for r in rows if not r["enforced"])


def test_the_table2_grid_on_ray_makes_the_local_rows() -> None:
    """The shipped grid (two seeds, no Q-network) through batched Ray tasks: the rows of the local pool."""
    grid = table2_grid(Settings(seeds=(0, 1), qnetwork_seeds=(), k=300, max_steps=40))
    local, _ = run_grid(grid, jobs=1)
    remote, stats = run_grid(grid, backend="ray", batch=3)
    assert stats["cpus"] == 2 and stats["tasks"] == 3  # 8 runs in batches of 3
    assert without_timing(remote) == without_timing(local)
