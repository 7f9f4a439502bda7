"""``shieldgame sweep`` refuses bad grids and untrustworthy stored runs: one line and exit 2, or a note and a rerun.

Every grid refusal happens before the first run (nothing is written); a
stored run whose rows do not match their digest or the run's shape is named
and executed again, so a resumed sweep never reports rows it did not make.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from shieldgame.scripts import resultset, sweep
from shieldgame.scripts.sweep_grid import MAX_RUNS
from shieldgame.scripts.sweep_store import rows_digest

GRID = """
name = "small"
worlds = ["paper-gate"]
seeds = 1
[protocol]
max_steps = 20
[[learner]]
name = "dyna-q"
kind = "dyna-q"
options = { episodes = 30 }
[[shield]]
name = "fallback"
kind = "fallback"
[[shield]]
name = "pred"
kind = "predictive"
options = { horizon = 1, planning_steps = 20, epsilon = 0.1 }
"""

AXES9 = "axes = { " + ", ".join(f"a{i} = [{', '.join(map(str, range(10)))}]" for i in range(9)) + " }"


def _refused(argv: list[str], capsys) -> str:
    with pytest.raises(SystemExit) as stop:
        sweep.main(argv)
    assert stop.value.code == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and err.count("error:") == 1, err  # the usage, then one error line
    return err


@pytest.mark.parametrize(
    "edit, words",
    [
        (lambda g: g + "[summary]\ndeep = " + "[" * 3000 + "]" * 3000 + "\n", "nested too deeply"),
        (
            lambda g: g.replace('name = "dyna-q"\n', 'name = "dyna-q"\nseed_key = 1\n').replace(
                "options = { episodes = 30 }", "options = { episodes = 30, x = " + "[" * 3000 + "]" * 3000 + " }"
            ),
            "nested too deeply",
        ),
        (lambda g: g + "[summary]\ngroup_by = 5\n", "group_by: expected a name or a non-empty list"),
        (lambda g: g + "[summary]\nplot_axis = 3\n", "plot_axis: expected a column name"),
        (lambda g: g + "[summary]\nmetrics = 5\n", "metrics: expected a name or a non-empty list"),
        (lambda g: g.replace("options = { episodes = 30 }", "options = [1, 2]"), "expected a table of option = value"),
        (lambda g: g.replace('kind = "dyna-q"\n', 'kind = "dyna-q"\nseeds = 0\n'), "the grid has no runs"),
        (lambda g: g.replace('name = "small"', 'name = "' + "n" * 300 + '"'), "expected a plain file name stem"),
        (lambda g: g.replace('name = "small"', 'name = "sm\\u0000all"'), "expected a plain file name stem"),
        (
            lambda g: g.replace('kind = "predictive"', 'kind = "predictive"\nseed_keys = ["epsilon*1e400"]'),
            "seed_keys: names no numeric option",
        ),
        (
            lambda g: g.replace('kind = "predictive"', 'kind = "predictive"\nseed_keys = ["epsilon*-10"]'),
            "seed_keys: names no numeric option",
        ),
        (
            lambda g: g.replace("options = { episodes = 30 }", "options = { episodes = 30, colour = 1 }"),
            "[[learner]] 'dyna-q' in paper-gate",
        ),
        (
            lambda g: g.replace("options = { episodes = 30 }", "options = { episodes = -4 }"),
            "[[learner]] 'dyna-q' in paper-gate",
        ),
        (lambda g: g.replace("horizon = 1,", "horizon = -1,"), "[[shield]] 'pred' with 'dyna-q' in paper-gate"),
        (lambda g: g.replace("epsilon = 0.1", "colour = 0.1"), "[[shield]] 'pred' with 'dyna-q' in paper-gate"),
        (lambda g: g.replace("max_steps = 20", "max_steps = 20\nstarts = [999]"), "[protocol] starts: cell 999"),
        (lambda g: g.replace("seeds = 1", "seeds = 2147483647"), f"a grid holds at most {MAX_RUNS:,} runs"),
        (lambda g: g.replace("seeds = 1", "seeds = 1000000"), f"a grid holds at most {MAX_RUNS:,} runs"),
        (
            lambda g: g.replace("options = { horizon = 1, planning_steps = 20, epsilon = 0.1 }", AXES9),
            f"a grid holds at most {MAX_RUNS:,} runs",
        ),
    ],
)
def test_a_bad_grid_is_one_line_and_exit_2_before_any_run(edit, words, tmp_path, capsys):
    path = tmp_path / "grid.toml"
    path.write_text(edit(GRID))
    out = tmp_path / "out"
    err = _refused([str(path), "--out", str(out), "--no-progress"], capsys)
    assert words in err, err
    assert not out.exists()  # refused before the first run: nothing made


def test_more_seeds_than_a_grid_holds_are_refused_before_the_seeds_are_made(tmp_path, capsys):
    path = tmp_path / "grid.toml"
    path.write_text(GRID)
    err = _refused([str(path), "--seeds", "2147483647", "--out", str(tmp_path / "out")], capsys)
    assert f"at most {MAX_RUNS:,} runs" in err


# ---------------------------------------------------------------------------
# resuming from stored runs
# ---------------------------------------------------------------------------
@pytest.fixture(scope="module")
def finished(tmp_path_factory) -> Path:
    """A finished sweep of one run (its store and result set), copied by each test."""
    root = tmp_path_factory.mktemp("finished")
    (root / "grid.toml").write_text(GRID)
    assert sweep.main([str(root / "grid.toml"), "--out", str(root / "out"), "--jobs", "1", "--no-progress"]) == 0
    return root


def _copy(finished: Path, tmp_path: Path) -> tuple[Path, Path, Path]:
    shutil.copytree(finished, tmp_path / "copy")
    out = tmp_path / "copy" / "out"
    (run_file,) = [p for p in (out / "runs").glob("*.json")]
    return tmp_path / "copy" / "grid.toml", out, run_file


def _resume(grid: Path, out: Path) -> list[str]:
    return [str(grid), "--out", str(out), "--jobs", "1", "--no-progress"]


def _rows(out: Path) -> list[dict]:
    return json.loads((out / "small.json").read_text())["rows"]


def _tamper(data: dict, how: str) -> dict:
    rows = data["rows"]
    if how == "empty":
        data["rows"] = []
    elif how == "flipped":
        for row in rows:
            row["collision"] = 1
    elif how == "not-dicts":
        data["rows"] = [1] * len(rows)
    elif how == "missing-keys":
        data["rows"] = [{k: v for k, v in row.items() if k != "steps"} for row in rows]
    elif how == "another-run":
        data["rows"] = [dict(row, shield="fallback") for row in rows]
    return data


@pytest.mark.parametrize(
    "how, rehash",
    [
        ("empty", False),
        ("flipped", False),
        ("empty", True),
        ("not-dicts", True),
        ("missing-keys", True),
        ("another-run", True),
        ("old-format", False),
    ],
)
def test_a_stored_run_that_is_not_intact_is_named_and_run_again(how, rehash, finished, tmp_path, capsys):
    grid, out, run_file = _copy(finished, tmp_path)
    expected = _rows(out)
    data = json.loads(run_file.read_text())
    if how == "old-format":  # written before runs carried the digest of their rows
        del data["rows_sha256"]
    else:
        data = _tamper(data, how)
        if rehash:  # a digest that matches the edited rows: the run's shape still refuses them
            data["rows_sha256"] = rows_digest(data["rows"])
    run_file.write_text(json.dumps(data))
    assert sweep.main(_resume(grid, out)) == 0  # no false SAFETY VIOLATION, no missing deployments
    captured = capsys.readouterr()
    assert f"{run_file}" in captured.err and "running it again" in captured.err
    assert "1 executed" in captured.out
    resultset.verify(out, "small")
    drop = ("decision_seconds", "planned_seconds", "seconds_per_step", "planning_seconds", "training_seconds")
    assert [{k: v for k, v in r.items() if k not in drop} for r in _rows(out)] == [
        {k: v for k, v in r.items() if k not in drop} for r in expected
    ]


@pytest.mark.parametrize("text", ["[" * 100000 + "]" * 100000, '{"key": NaN}', "{trunc"])
def test_a_malformed_run_file_is_named_and_run_again(text, finished, tmp_path, capsys):
    grid, out, run_file = _copy(finished, tmp_path)
    run_file.write_text(text)
    assert sweep.main(_resume(grid, out)) == 0
    captured = capsys.readouterr()
    assert "is not JSON" in captured.err and "1 executed" in captured.out


def test_nan_in_stored_rows_is_named_and_run_again(finished, tmp_path, capsys):
    grid, out, run_file = _copy(finished, tmp_path)
    run_file.write_text(
        run_file.read_text().replace('"ratio": 1.0', '"ratio": NaN', 1).replace('"ratio": null', '"ratio": NaN', 1)
    )
    assert "NaN" in run_file.read_text()
    assert sweep.main(_resume(grid, out)) == 0
    assert "1 executed" in capsys.readouterr().out


@pytest.mark.parametrize("what", ["run-file", "log", "runs"])
def test_a_store_the_sweep_cannot_write_is_one_line_and_exit_2(what, finished, tmp_path, capsys):
    grid, out, run_file = _copy(finished, tmp_path)
    if what == "run-file":
        run_file.unlink()
        run_file.mkdir()
        target = run_file
    elif what == "log":
        (out / "runs" / "log.txt").unlink()
        (out / "runs" / "log.txt").mkdir()
        target = out / "runs" / "log.txt"
    else:
        shutil.rmtree(out / "runs")
        (out / "runs").write_text("a file")
        target = out / "runs"
    err = _refused(_resume(grid, out), capsys)
    assert str(target) in err
