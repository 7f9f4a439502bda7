"""The multi-learner experiment command: a result set with its table and figures, bad options refused."""

from __future__ import annotations

import json

import pytest

from shieldgame.scripts import multi
from shieldgame.scripts.resultset import verify


def test_multi_writes_a_result_set(tmp_path, capsys):
    code = multi.main(["--seeds", "1", "--arenas", "multi-corridor", "--k", "300", "--out", str(tmp_path)])
    assert code == 0
    manifest = verify(tmp_path, "multi")
    assert set(manifest["files"]) == {"multi.json", "multi.md", "trajectories-multi-corridor.png"}
    table = json.loads((tmp_path / "multi.json").read_text())["multi-corridor"]
    assert set(table["rows"]) == set(multi.METHODS)
    for method, row in table["rows"].items():
        if method != "unshielded":
            assert row["collisions"] == 0
    assert table["rows"]["unshielded"]["collisions"] > 0  # trained alone, they meet head-on
    assert "| centralized-predictive |" in (tmp_path / "multi.md").read_text()
    assert "shieldgame multi --seeds 1" in capsys.readouterr().out
    assert manifest["options"]["planner"] == "sampler" and "K = 300" in (tmp_path / "multi.md").read_text()


def test_multi_plans_with_the_converged_planner(tmp_path, capsys):
    code = multi.main(
        ["--seeds", "1", "--arenas", "multi-crossroads", "--planner", "converged", "--out", str(tmp_path)]
    )
    assert code == 0
    manifest = verify(tmp_path, "multi")
    assert manifest["options"]["planner"] == "converged"
    table = json.loads((tmp_path / "multi.json").read_text())["multi-crossroads"]
    assert table["planner"] == "converged"
    for method in ("centralized-predictive", "factored-predictive"):
        assert table["rows"][method]["collisions"] == 0 and table["rows"][method]["success_rate"] == 1.0
    assert "the converged planner" in (tmp_path / "multi.md").read_text()


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--arenas", "paper-gate"], "unknown multi-learner arena"),
        (["--seeds", "0"], "expected a positive integer"),
        (["--horizon", "99"], "at most 16"),
        (["--planner", "exact"], "invalid choice"),
    ],
)
def test_bad_options_are_refused_up_front(argv, message, tmp_path, capsys):
    with pytest.raises(SystemExit) as stop:
        multi.main([*argv, "--out", str(tmp_path)])
    assert stop.value.code == 2 and message in capsys.readouterr().err
    assert not list(tmp_path.iterdir())
