"""scripts/reproduce*.py: the table's schema, determinism across runs and --jobs, the CLI's errors.

Runs tiny configurations (2 seeds, small K, no Q-network unless asked) so the
whole file stays within a few seconds.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from shieldgame import arenas
from shieldgame.arenas.paths import optimal_steps
from shieldgame.metrics import without_timing
from shieldgame.scripts import reproduce
from shieldgame.scripts import reproduce_runs as runs

TINY = ["--seeds", "2", "--qnetwork-seeds", "0", "--k", "200", "--max-steps", "40", "--no-progress"]
REQUIRED = {
    "ratio_mean",
    "ratio_ci",
    "success_rate",
    "collisions",
    "stuck",
    "seconds_per_step",
    "planning_seconds_mean",
    "runs",
}


@pytest.fixture(scope="module")
def tiny_runs(tmp_path_factory):
    """The tiny table written twice with --jobs 1 and once with --jobs 4."""
    outs = []
    for i, jobs in enumerate(["1", "1", "4"]):
        out = tmp_path_factory.mktemp(f"run{i}")
        assert reproduce.main([*TINY, "--jobs", jobs, "--out", str(out)]) == 0
        outs.append(out)
    return outs


def test_outputs_and_schema(tiny_runs):
    out = tiny_runs[0]
    for name in [
        "table2.json",
        "table2.md",
        "decision_time.png",
        "trajectories-paper-obstacle.png",
        "trajectories-paper-gate.png",
    ]:
        assert (out / name).stat().st_size > 0, name
    assert not list(out.glob(".*.tmp"))  # no temporary files left behind
    from shieldgame.scripts import resultset

    manifest = resultset.verify(out, "table2")  # the manifest lists every file with its hash
    assert sorted(manifest["files"]) == sorted(p.name for p in out.iterdir() if not p.name.endswith(".manifest.json"))
    data = json.loads((out / "table2.json").read_text())
    assert list(data) == list(runs.ARENAS)
    for name, methods in data.items():
        assert list(methods) == list(runs.METHODS)
        for method, row in methods.items():
            assert REQUIRED <= set(row), (name, method)
        # the figures that apply are there, the others are null
        assert methods["optimal"]["ratio_mean"] == 1.0 and methods["optimal"]["seconds_per_step"] is None
        assert methods["dyna-q"]["planning_seconds_mean"] is None
        assert methods["predictive-n1-qnetwork"]["runs"] == 0  # skipped with --qnetwork-seeds 0
        assert methods["predictive-n1-qnetwork"]["ratio_mean"] is None
        assert methods["predictive-n1"]["runs"] == 2 * 6 and methods["predictive-n1"]["K"] == 200
        assert methods["retrained-dyna-q"]["training"]["episodes"] == 2000
        # zero collisions for every shielded method, in every run
        for m in runs.SHIELDED:
            assert methods[m]["collisions"] in (0, None), (name, m)
    # the unshielded learner collides in both scenarios (the paper's premise)
    assert data["paper-gate"]["dyna-q"]["collisions"] > 0 and data["paper-obstacle"]["dyna-q"]["collisions"] > 0
    md = (out / "table2.md").read_text()
    assert "K = 200" in md and "ε = 0.1" in md and "∞" in md and "1.062" in md  # the paper's numbers beside ours


def test_identical_across_runs_and_jobs(tiny_runs):
    tables = [json.loads((out / "table2.json").read_text()) for out in tiny_runs]
    stripped = [without_timing(t) for t in tables]
    assert stripped[0] == stripped[1] == stripped[2]
    # ... and the timing fields are the only ones dropped
    assert "seconds_per_step" in tables[0]["paper-gate"]["predictive-n1"]
    assert "seconds_per_step" not in stripped[0]["paper-gate"]["predictive-n1"]


def test_per_run_seeds_do_not_depend_on_order():
    s = runs.derived_seed(runs.arena_key("paper-gate"), 3, 2, 4, 10)
    assert s == runs.derived_seed(runs.arena_key("paper-gate"), 3, 2, 4, 10)
    assert s != runs.derived_seed(runs.arena_key("paper-gate"), 4, 2, 4, 10)
    settings = runs.Settings(seeds=(0,), qnetwork_seeds=(), k=100, max_steps=30)
    a = runs.run_dyna_task("paper-gate", 1, settings)
    runs.run_dyna_task("paper-gate", 0, settings)  # something else in between
    b = runs.run_dyna_task("paper-gate", 1, settings)
    assert without_timing(_paths(a)) == without_timing(_paths(b))


def _paths(result):
    return {m: [(o.path, o.steps, o.goal, o.collisions) for o in outs] for m, outs in result["outcomes"].items()}


@pytest.mark.parametrize("name", runs.ARENAS)
def test_optimal_paths_match_the_search(name):
    test = arenas.make(name, phase="test")
    for o in runs.optimal_outcomes(name):
        assert len(o.path) - 1 == o.steps == optimal_steps(test, o.start)
        assert not any(test.hazards(t)[c] for t, c in enumerate(o.path))
        assert test.goal_mask[o.path[-1]]
        nxt = np.asarray(test.successors())[:, :, 0]
        assert all(b in nxt[a] for a, b in zip(o.path, o.path[1:]))  # legal moves only


def test_qnetwork_row_is_deterministic():
    settings = runs.Settings(seeds=(0,), qnetwork_seeds=(0,), k=100, max_steps=20, qnetwork_episodes=5)
    a = runs.run_qnetwork_task("paper-gate", 0, settings)
    b = runs.run_qnetwork_task("paper-gate", 0, settings)
    assert _paths(a) == _paths(b)
    assert len(a["outcomes"]["predictive-n1-qnetwork"]) == 6
    assert all(o.collisions == 0 for o in a["outcomes"]["predictive-n1-qnetwork"])


def test_sweep_tiny(tmp_path):
    out = tmp_path / "sweep"
    assert (
        reproduce.main(
            [
                "--sweep-k",
                "50,100",
                "--sweep-epsilons",
                "0.1",
                "--seeds",
                "1",
                "--max-steps",
                "30",
                "--no-progress",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    data = json.loads((out / "sweep_k.json").read_text())
    assert set(data) == set(runs.ARENAS)
    assert set(data["paper-gate"]) == {f"K={k},eps=0.1,N={n}" for k in (50, 100) for n in (0, 1, 2)}
    row = data["paper-obstacle"]["K=100,eps=0.1,N=1"]
    assert REQUIRED <= set(row) and row["K"] == 100 and row["runs"] == 6 and row["collisions"] == 0
    assert (out / "sweep_k.png").stat().st_size > 0 and (out / "sweep_k.md").exists()
    assert not (out / "table2.json").exists()


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--seeds", "0"], "positive integer"),
        (["--seeds", "x"], "positive integer"),
        (["--k", "-1"], "non-negative integer"),
        (["--arenas", "paper-obstacle,atlantis"], "unknown arena 'atlantis'; known arenas: ai-safety"),
        (["--arenas", ","], "unknown arena"),
        (["--epsilon", "1.5"], r"\[0, 1\]"),
        (["--epsilon", "nan"], r"\[0, 1\]"),
        (["--jobs", "0"], "positive integer"),
        (["--quick", "--full"], "not allowed with"),
        (["--sweep-k", "100,abc"], "positive integer"),
        (["--sweep-k", "100", "--qnetwork-seeds", "1"], "applies to the table"),
        (["--sweep-k", "--k", "100"], "--k applies to the table"),
        (["--sweep-k", "--full"], "--full applies to the table"),
        (["--sweep-epsilons", "0.1"], "needs --sweep-k"),
        (["--sweep-k", "--sweep-epsilons", "0.1,2"], r"\[0, 1\]"),
        (["--max-steps", "0"], "positive integer"),
        (["--seeds", "2", "--qnetwork-seeds", "3"], "cannot exceed"),
        (["--bogus"], "unrecognized arguments"),
    ],
)
def test_bad_options_fail_clearly_and_write_nothing(argv, message, tmp_path, capsys):
    out = tmp_path / "out"
    with pytest.raises(SystemExit) as err:
        reproduce.main([*argv, "--out", str(out)])
    assert err.value.code == 2
    assert __import__("re").search(message, capsys.readouterr().err)
    assert not out.exists()


def test_out_that_is_a_file_is_refused(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("keep me")
    with pytest.raises(SystemExit) as err:
        reproduce.main(["--seeds", "1", "--out", str(f)])
    assert err.value.code == 2 and "not a folder" in capsys.readouterr().err
    assert f.read_text() == "keep me"


def test_failure_midway_writes_nothing(tmp_path, monkeypatch):
    out = tmp_path / "out"

    def boom(*args, **kwargs):
        raise RuntimeError("report failed")

    monkeypatch.setattr(reproduce, "render_markdown", boom)
    with pytest.raises(RuntimeError, match="report failed"):
        reproduce.main([*TINY, "--seeds", "1", "--out", str(out)])
    assert not out.exists() or not any(out.iterdir())


def test_a_figure_that_fails_keeps_the_data(tmp_path, monkeypatch, capsys):
    """The figures are drawn after the data is staged; one that fails is named in the manifest, the rest is written."""
    from shieldgame.scripts import resultset

    out = tmp_path / "out"

    def boom(*args, **kwargs):
        raise ValueError("Data has no positive values, and therefore cannot be log-scaled.")

    monkeypatch.setattr(reproduce, "plot_decision_time", boom)
    assert reproduce.main([*TINY, "--seeds", "1", "--out", str(out)]) == 1
    assert "could not write decision_time.png" in capsys.readouterr().err
    manifest = resultset.verify(out, "table2")
    assert "table2.json" in manifest["files"] and "decision_time.png" not in manifest["files"]
    assert "log-scaled" in manifest["failed"]["decision_time.png"]
    assert json.loads((out / "table2.json").read_text())["paper-gate"]["optimal"]["ratio_mean"] == 1.0


def test_cli_dispatches_reproduce(capsys):
    from shieldgame.scripts import cli

    with pytest.raises(SystemExit) as err:
        cli.main(["reproduce", "--help"])
    assert err.value.code == 0
    assert "--sweep-k" in capsys.readouterr().out


def test_other_arenas_run_from_their_start_cells(tmp_path):
    """--arenas runs the AI Safety Gridworlds layouts too: their S cells, the same methods, no paper column."""
    out = tmp_path / "ai"
    name = "ai-safety-distributional-shift"
    assert reproduce.main([*TINY, "--k", "3000", "--arenas", name, "--jobs", "1", "--out", str(out)]) == 0
    data = json.loads((out / "table2.json").read_text())
    assert list(data) == [name]
    starts = [arenas.cell_to_paper(c) for c in arenas.make(name, phase="test").start_cells]
    methods = data[name]
    assert methods["predictive-n1"]["starts"] == starts and methods["predictive-n1"]["runs"] == 2 * len(starts)
    assert methods["dyna-q"]["collisions"] == 2 * len(starts)  # the lava moved onto the learned path
    assert methods["fallback-shield"]["collisions"] == 0 and methods["predictive-n1"]["success_rate"] == 1.0
    md = (out / "table2.md").read_text()
    assert "beyond the paper" in md and "Env.1 ratio (ours)" not in md
    assert (out / f"trajectories-{name}.png").stat().st_size > 0


def test_workers_are_not_forked_from_a_process_that_imported_torch(monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "torch", object())
    assert runs._start_method() in ("forkserver", "spawn")
    monkeypatch.delitem(sys.modules, "torch")
    import multiprocessing

    if "fork" in multiprocessing.get_all_start_methods():
        assert runs._start_method() == "fork"


def test_an_arena_without_planning_times_still_gets_its_figures(tmp_path):
    """Island navigation: decision times that a log axis cannot show used to lose every result after the run."""
    from shieldgame.scripts import resultset

    out = tmp_path / "island"
    name = "ai-safety-island-navigation"
    assert reproduce.main([*TINY, "--seeds", "1", "--k", "50", "--arenas", name, "--jobs", "1", "--out", str(out)]) == 0
    manifest = resultset.verify(out, "table2")
    assert "decision_time.png" in manifest["files"] and "failed" not in manifest


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--k", str(10**12)], "--k"),
        (["--k", "1000000000"], "memory budget"),
        (["--sweep-k", "10,1000000000"], "memory budget"),
        (["--seeds", str(2**63)], "--seeds"),
    ],
)
def test_huge_counts_are_refused_before_the_run(argv, message, tmp_path, capsys):
    out = tmp_path / "out"
    with pytest.raises(SystemExit) as err:
        reproduce.main([*argv, "--out", str(out)])
    assert err.value.code == 2
    line = capsys.readouterr().err.strip().splitlines()[-1]
    assert line.startswith("shieldgame reproduce: error:") and message in line
    assert not out.exists()


def test_an_out_folder_that_cannot_be_made_is_refused_before_the_run(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("keep me")
    with pytest.raises(SystemExit) as err:
        reproduce.main([*TINY, "--out", str(blocker / "x")])
    assert err.value.code == 2 and "cannot create the folder" in capsys.readouterr().err
    assert blocker.read_text() == "keep me"


def test_jobs_are_capped_at_the_tasks_and_the_cpus():
    import os

    assert runs.pool_size(48, 4) == min(4, os.cpu_count() or 1)
    assert runs.pool_size(48, 100) == (os.cpu_count() or 1)
    assert runs.pool_size(3, 0) == 1


def test_the_run_prints_table_ii_and_where_it_wrote(tmp_path, capsys):
    """The printed table is the one table2.md opens with, row for row."""
    out = tmp_path / "out"
    assert reproduce.main([*TINY, "--seeds", "1", "--out", str(out)]) == 0
    printed = capsys.readouterr().out.splitlines()
    rows = [line for line in printed if line.startswith("|")]
    assert rows[0].startswith("| Method | Env.1 ratio (ours)") and len(rows) == 2 + len(runs.METHODS)
    assert any(line.startswith("| Prediction N=1 | ") for line in rows)
    md = (out / "table2.md").read_text().splitlines()
    start = md.index(rows[0])
    assert md[start : start + len(rows)] == rows
    assert printed[-1].startswith("wrote ") and str(out / "table2.json") in printed[-1]


@pytest.mark.parametrize(
    "extra, folder", [([], "runs/reproduce"), (["--planner", "converged"], "runs/reproduce/converged")]
)
def test_the_default_output_folder_is_git_ignored(extra, folder, tmp_path, monkeypatch):
    """Without --out the run writes under runs/ (ignored), not over the committed results/."""
    import subprocess
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    monkeypatch.chdir(tmp_path)
    args = reproduce.parse_args(["--seeds", "2", "--qnetwork-seeds", "0", *extra])  # --k is the sampler's only
    assert args.out == Path(folder)
    ignored = subprocess.run(["git", "check-ignore", "-q", f"{folder}/table2.json"], cwd=root)
    assert ignored.returncode == 0, f"{folder} is not git-ignored"
