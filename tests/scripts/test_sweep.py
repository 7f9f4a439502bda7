"""``shieldgame sweep``: grid files and their errors, run keys, the rows and result set, the reproduction as grids.

Tiny grids (a few hundred training episodes, K = 100, short episodes) keep
the file within seconds; the resume test is tests/scripts/test_sweep_resume.py, the
Ray backend tests/external/test_sweep_ray.py.
"""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shieldgame.metrics import without_timing
from shieldgame.scripts import reproduce_runs as rr
from shieldgame.scripts import resultset, sweep
from shieldgame.scripts.reproduce_grid import collect_grid, collect_sweep_grid, sweep_k_grid, table2_grid
from shieldgame.scripts.reproduce_report import sweep_table, table
from shieldgame.scripts.sweep_grid import GridError, load_grid, parse_grid, shipped_grid
from shieldgame.scripts.sweep_report import summarize_rows

TINY = """
name = "tiny"
worlds = ["paper-gate", "paper-obstacle"]
seeds = 2
[protocol]
max_steps = 30
[[learner]]
name = "dyna-q"
kind = "dyna-q"
options = { episodes = 300 }
[[shield]]
name = "none"
kind = "pass-through"
[[shield]]
name = "fallback"
kind = "fallback"
[[shield]]
name = "pred-N{horizon}"
kind = "predictive"
options = { planning_steps = 100 }
axes = { horizon = [0, 1] }
[summary]
group_by = ["world", "shield"]
metrics = ["success", "ratio", "collision", "seconds_per_step"]
"""


@pytest.fixture()
def tiny_grid(tmp_path: Path) -> Path:
    path = tmp_path / "tiny.toml"
    path.write_text(TINY)
    return path


def _table(out: Path, name: str) -> dict:
    return without_timing(json.loads((out / f"{name}.json").read_text()))


# ---------------------------------------------------------------------------
# grid files
# ---------------------------------------------------------------------------
def test_the_shipped_grids_are_the_reproductions_defaults():
    """table2.toml and sweep_k.toml hold exactly the runs reproduce makes with its default options."""
    defaults = rr.Settings(seeds=tuple(range(rr.QUICK_SEEDS)), qnetwork_seeds=tuple(range(rr.QUICK_QNETWORK_SEEDS)))
    assert table2_grid(defaults).runs() == shipped_grid("table2").runs()
    sweep_defaults = rr.SweepSettings(seeds=tuple(range(rr.SWEEP_SEEDS)))
    assert sweep_k_grid(sweep_defaults).runs() == shipped_grid("sweep_k").runs()
    grid = shipped_grid("table2")
    assert len(grid.runs()) == 2 * (20 + 20 + 3)  # dyna-q and retrained for every seed, the Q-network for 3
    assert [s.name for s in grid.shields if s.kind == "predictive"] == [
        "predictive-n0",
        "predictive-n1",
        "predictive-n2",
        "predictive-n1-qnetwork",
    ]


def test_example_prints_a_grid_that_runs(capsys, tmp_path):
    assert sweep.main(["--example"]) == 0
    text = capsys.readouterr().out
    path = tmp_path / "mine.toml"
    path.write_text(text)
    grid = load_grid(path)
    assert grid.name == "example" and len(grid.shields) == 2 + 3 * 2
    assert grid.shields[2].name == "predictive-N0-K300" and grid.shields[2].option_dict["epsilon"] == 0.1


@pytest.mark.parametrize(
    "text, message",
    [
        (TINY.replace("seeds = 2", "seeds = 2\ncolour = 1"), "unknown key colour"),
        (TINY.replace('kind = "dyna-q"', 'kind = "sarsa"'), "unknown learner 'sarsa'; known learners: dyna-q"),
        (TINY.replace('kind = "fallback"', 'kind = "wall"'), "unknown shield 'wall'"),
        (TINY.replace("seeds = 2", "seeds = 0"), "seeds: expected an integer >= 1"),
        (TINY.replace("seeds = 2", "seeds = []"), "a non-empty list of seeds"),
        (TINY.replace('"paper-obstacle"]', '"atlantis"]'), "unknown arena 'atlantis'"),
        (TINY.replace('"paper-obstacle"]', '"CartPole-v1"]'), "not a toy_text world"),
        (TINY.replace("max_steps = 30", "max_steps = -3"), "max_steps: expected an integer >= 1"),
        (TINY.replace("max_steps = 30", 'test_phase = "later"'), "has no phase 'later'"),
        (TINY.replace('name = "pred-N{horizon}"', 'name = "pred-{depth}"'), "names an unknown axis"),
        (TINY.replace("axes = { horizon = [0, 1] }", "axes = { horizon = [] }"), "a non-empty list of values"),
        (
            TINY.replace("axes = { horizon = [0, 1] }", "axes = { planning_steps = [1, 2] }"),
            "is both a fixed option and an axis",
        ),
        (TINY.replace('name = "fallback"', 'name = "none"'), "two [[shield]] configurations are named 'none'"),
        (TINY.replace('kind = "fallback"', 'kind = "fallback"\nlearners = ["q"]'), "no learner named 'q'"),
        (TINY.replace('kind = "fallback"', 'kind = "fallback"\nseed_keys = ["horizon"]'), "names no numeric option"),
        (TINY.replace('metrics = ["success"', 'metrics = ["joy"'), "unknown metric 'joy'"),
        (TINY.replace('worlds = ["paper-gate", "paper-obstacle"]', ""), "worlds"),
        ('worlds = ["paper-gate"]\n', "needs at least one [[learner]]"),
    ],
)
def test_bad_grids_are_refused_naming_the_entry(text, message, tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(GridError, match="bad.toml") as err:
        load_grid(path)
    assert message in str(err.value)
    out = tmp_path / "out"
    with pytest.raises(SystemExit) as stop:  # the command: a usage error naming it, nothing written
        sweep.main([str(path), "--out", str(out)])
    assert stop.value.code == 2 and message in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.parametrize(
    "argv, message",
    [
        ([], "a grid file is required"),
        (["nowhere.toml"], "no such grid file"),
        (["table2", "--address", "auto"], "--address applies to --backend ray"),
        (["table2", "--backend", "ray", "--address", "auto", "--num-cpus", "2"], "--num-cpus sizes a local Ray"),
        (["table2", "--jobs", "0"], "positive integer"),
        (["table2", "--group-by", "world,colour"], "no column 'colour'"),
        (["table2", "--plot-axis", "depth"], "no column 'depth'"),
    ],
)
def test_bad_options_are_usage_errors(argv, message, tmp_path, capsys):
    with pytest.raises(SystemExit) as stop:
        sweep.main([*argv, "--out", str(tmp_path / "out")])
    assert stop.value.code == 2 and message in capsys.readouterr().err


def test_not_valid_toml_is_named(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text("worlds = [\n")
    with pytest.raises(GridError, match="broken.toml: not valid TOML"):
        load_grid(path)


@settings(max_examples=30)
@given(st.permutations(["horizon", "planning_steps", "epsilon"]), st.integers(0, 3))
def test_a_run_key_is_its_configuration_not_the_files_spelling(order, seed):
    """The key does not depend on the order options are written in; any change of configuration changes it."""
    values = {"horizon": 1, "planning_steps": 100, "epsilon": 0.1}
    options = ", ".join(f"{k} = {values[k]}" for k in order)
    text = TINY.replace(
        "options = { planning_steps = 100 }\naxes = { horizon = [0, 1] }", f"options = {{ {options} }}"
    ).replace('name = "pred-N{horizon}"', 'name = "pred"')
    import tomllib

    runs = parse_grid(tomllib.loads(text)).runs()
    reference = parse_grid(tomllib.loads(text.replace(options, "epsilon = 0.1, horizon = 1, planning_steps = 100")))
    assert [r.key for r in runs] == [r.key for r in reference.runs()]
    run = runs[seed % len(runs)]
    changed = [
        replace(run, seed=run.seed + 7),
        replace(run, world="paper-obstacle" if run.world == "paper-gate" else "paper-gate"),
        replace(run, protocol=replace(run.protocol, max_steps=31)),
        replace(run, shields=run.shields[:-1]),
        replace(run, learner=replace(run.learner, seed_key=run.learner.seed_key + 1)),
    ]
    assert len({run.key, *(c.key for c in changed)}) == 1 + len(changed)


def test_a_shipped_grid_runs_by_name_and_more_seeds_only_add_runs():
    grid = shipped_grid("table2")
    more = grid.with_(seeds=tuple(range(25)))
    keys, more_keys = {r.key for r in grid.runs()}, {r.key for r in more.runs()}
    assert keys < more_keys and len(more_keys - keys) == 2 * (5 + 5)  # the Q-network keeps its first 3 seeds


# ---------------------------------------------------------------------------
# a sweep's outputs
# ---------------------------------------------------------------------------
def test_a_tiny_sweep_writes_its_result_set_the_same_with_any_jobs(tiny_grid, tmp_path, capsys):
    one, two = tmp_path / "one", tmp_path / "two"
    assert sweep.main([str(tiny_grid), "--out", str(one), "--jobs", "1", "--no-progress"]) == 0
    assert "4 runs (4 executed, 0 reused" in capsys.readouterr().out
    assert sweep.main([str(tiny_grid), "--out", str(two), "--jobs", "2", "--no-progress"]) == 0
    manifest = resultset.verify(one, "tiny")
    names = set(manifest["files"])
    assert {"tiny.csv", "tiny.json", "tiny-summary.json", "tiny-summary.md", "tiny-ratio.png"} <= names
    assert "failed" not in manifest
    assert _table(one, "tiny") == _table(two, "tiny")
    assert without_timing(json.loads((one / "tiny-summary.json").read_text())) == without_timing(
        json.loads((two / "tiny-summary.json").read_text())
    )
    rows = json.loads((one / "tiny.json").read_text())["rows"]
    assert len(rows) == 2 * 2 * 4 * 6  # worlds x seeds x shields x starts
    assert all(r["collision"] == 0 for r in rows if r["enforced"])  # the shields never let one through
    assert any(r["collision"] for r in rows if r["shield"] == "none")  # the unshielded learner does collide
    csv_lines = (one / "tiny.csv").read_text().splitlines()
    assert len(csv_lines) == 1 + len(rows)
    header = csv_lines[0].split(",")
    assert header.index("shield.horizon") < header.index("seed") < header.index("steps")
    summary = json.loads((one / "tiny-summary.json").read_text())
    assert summary["group_by"] == ["world", "shield"] and len(summary["groups"]) == 2 * 4
    md = (one / "tiny-summary.md").read_text()
    assert "| paper-obstacle | none | 12 |" in md
    # run again: every run is found in the store, the tables are the same
    assert sweep.main([str(tiny_grid), "--out", str(one), "--jobs", "1", "--no-progress"]) == 0
    assert "4 runs (0 executed, 4 reused" in capsys.readouterr().out
    assert _table(one, "tiny") == _table(two, "tiny")


def test_summaries_group_by_any_column_with_bootstrap_intervals():
    rows = [
        {"world": "a", "shield.horizon": h, "success": s, "ratio": r, "seconds_per_step": 0.001}
        for h in (0, 1)
        for s, r in ((1, 1.0), (1, 1.5), (0, None), (1, 2.0))
    ]
    out = summarize_rows(rows, ["horizon"], ["success", "ratio"])
    assert [g["shield.horizon"] for g in out] == [0, 1]
    g = out[0]
    assert g["rows"] == 4 and g["success_mean"] == 0.75 and g["ratio_n"] == 3 and g["ratio_mean"] == 1.5
    lo, hi = g["ratio_ci"]
    assert 1.0 <= lo < 1.5 < hi <= 2.0
    assert summarize_rows(rows, ["horizon"], ["success", "ratio"]) == out  # seeded: the same intervals
    with pytest.raises(ValueError, match="no column 'depth'"):
        summarize_rows(rows, ["depth"], ["success"])


def test_a_gymnasium_world_sweeps_from_its_own_start(tmp_path):
    text = """
name = "cliff"
worlds = ["CliffWalking-v1"]
seeds = 1
[protocol]
max_steps = 60
[[learner]]
name = "q"
kind = "q-learning"
options = { episodes = 50 }
[[shield]]
name = "fallback"
kind = "fallback"
"""
    path = tmp_path / "cliff.toml"
    path.write_text(text)
    out = tmp_path / "out"
    assert sweep.main([str(path), "--out", str(out), "--jobs", "1", "--no-progress"]) == 0
    rows = json.loads((out / "cliff.json").read_text())["rows"]
    assert [r["start"] for r in rows] == [36] and rows[0]["collision"] == 0


def test_a_missing_ray_is_one_line_with_the_install_command(tiny_grid, tmp_path):
    code = (
        "import sys; sys.modules['ray'] = None\n"
        "from shieldgame.scripts import cli\n"
        f"raise SystemExit(cli.main(['sweep', {str(tiny_grid)!r}, '--backend', 'ray', '--out', 'out']))\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert lines == [
        "shieldgame sweep: --backend ray needs ray, which is not installed: pip install 'shieldgame[ray]'"
    ], done.stderr
    assert not (tmp_path / "out").exists()


# ---------------------------------------------------------------------------
# the reproduction through its grids makes the reproduction's decisions
# ---------------------------------------------------------------------------
def test_table2_through_the_grid_equals_the_reproductions_own_loops():
    settings = rr.Settings(seeds=(0,), qnetwork_seeds=(0,), k=200, max_steps=40, qnetwork_episodes=5)
    old = table(settings, rr.collect(settings, 1, False))
    new = table(settings, collect_grid(settings, 1, False))
    assert without_timing(new) == without_timing(old)
    assert new["paper-gate"]["predictive-n1-qnetwork"]["runs"] == 6 and new["paper-obstacle"]["dyna-q"]["runs"] == 6


def test_the_k_sweep_through_the_grid_equals_the_reproductions_own_loops():
    ss = rr.SweepSettings(seeds=(0,), ks=(50, 100), epsilons=(0.0, 0.1), horizons=(0, 1), max_steps=30)
    old = sweep_table(ss, rr.collect_sweep(ss, 1, False))
    new = sweep_table(ss, collect_sweep_grid(ss, 1, False))
    assert without_timing(new) == without_timing(old)
    assert set(new["paper-gate"]) == {f"K={k},eps={e:g},N={n}" for k in (50, 100) for e in (0.0, 0.1) for n in (0, 1)}
