"""``shieldgame movers``: the experiment's result set (smoke size) and the stress run's command line."""

from __future__ import annotations

import json

import pytest

from shieldgame.scripts import cli, mover_table
from shieldgame.scripts.resultset import verify


def test_the_movers_table_writes_a_result_set_and_its_shields_never_meet_a_mover(tmp_path, capsys):
    assert cli.main(["movers", "table", "--smoke", "--out", str(tmp_path)]) == 0
    manifest = verify(tmp_path, "movers")
    assert set(manifest["files"]) == {"movers.json", "movers.md", "movers.png"}
    assert (tmp_path / "movers.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    data = json.loads((tmp_path / "movers.json").read_text())
    assert set(data["runs"]) == {f"{a}/{p}" for a, p in mover_table.CASES}
    for key, runs in data["runs"].items():
        assert {r["method"] for r in runs} == set(mover_table.METHODS)
        for run in runs:
            if run["method"] not in ("dyna-q", "retrained-dyna-q"):
                assert run["collisions"] == 0, (key, run)
            if run["method"] != "optimal":
                ends = run["goal"] + run["stuck"] + (run["collisions"] > 0)
                assert run["steps"] <= mover_table.MAX_STEPS and ends == 1
    assert data["rows"]["paper-patrol/schedule/optimal"]["success"] == 1.0
    text = (tmp_path / "movers.md").read_text()
    assert "| paper-chaser | chase | predictive-n2 |" in text and text in capsys.readouterr().out


def test_the_movers_soak_command_exits_0_without_contacts(tmp_path, capsys):
    out = tmp_path / "soak.json"
    assert cli.main(["movers", "soak", "--steps", "300", "--seed", "1", "--json", str(out)]) == 0
    summary = json.loads(out.read_text())
    assert summary["steps"] >= 300 and summary["contacts"] == 0
    assert "0 contacts" in capsys.readouterr().out


@pytest.mark.parametrize("argv", [["movers"], ["movers", "bogus"], ["movers", "table", "--seeds", "0"]])
def test_bad_movers_commands_are_usage_errors(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(argv)
    assert exc.value.code == 2
    assert "usage: shieldgame movers" in capsys.readouterr().err


def test_the_movers_sweep_grid_deploys_a_cell_learner_on_the_product_without_contact(tmp_path):
    """The shipped grid: Dyna-Q over its cells, the shields over (cell, mover); ratios for the patrol only."""
    from shieldgame.scripts.sweep import run_grid, unsafe_steps
    from shieldgame.scripts.sweep_check import check_grid
    from shieldgame.scripts.sweep_grid import load_grid, shipped_grid_path

    text = shipped_grid_path("movers").read_text().replace("seeds = 10", "seeds = 1")
    text = text.replace("planning_steps = 3000", "planning_steps = 300")
    (tmp_path / "movers.toml").write_text(text)
    grid = load_grid(tmp_path / "movers.toml")
    check_grid(grid)
    rows, _ = run_grid(grid)
    assert len(rows) == 2 * 5 * 6  # worlds x shields x starts, one seed
    assert unsafe_steps(rows) == 0
    shielded = [r for r in rows if r["enforced"]]
    assert shielded and all(r["collision"] == 0 for r in shielded)
    for row in rows:
        if row["world"] == "paper-chaser" or not row["success"]:
            assert row["ratio"] in (None, "")  # no optimum against a chaser (a worst case is not one)
        else:
            assert row["ratio"] >= 1.0  # the product world's optimum is a lower bound of every run
    # the unshielded learner meets the mover somewhere: the shielded rows' zero is not for want of a mover
    assert any(r["collision"] for r in rows if not r["enforced"])
