"""scripts/learn.py: the smoke subset runs for real, learns without accidents under a shield, writes its set."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from shieldgame.scripts import learn


def test_the_grid_runs_each_unshielded_learner_once_and_leaves_out_what_cannot_run() -> None:
    runs = learn.grid(("cliff",), ("q-learning", "sb3-ppo"), learn.SHIELDS, ("applied", "proposed", "both"), 2)
    cells = {(r.learner, r.shield, r.credit) for r in runs}
    assert ("q-learning", "none", "-") in cells and ("q-learning", "predictive", "applied") in cells
    assert not any(c[1] == "none" and c[2] != "-" for c in cells)
    assert ("sb3-ppo", "predictive", "both") not in cells  # no Q-values to plan with
    assert ("sb3-ppo", "fallback", "applied") not in cells  # an on-policy learner stores its own proposal
    assert len(runs) == 2 * len(cells)


def test_a_smoke_run_never_collides_under_a_shield_and_writes_its_result_set(tmp_path: Path, capsys) -> None:
    argv = [
        "--smoke",
        "--learners",
        "q-learning,sb3-dqn",
        "--shields",
        "none,fallback",
        "--credits",
        "applied,both",
        "--no-progress",
        "--out",
        str(tmp_path),
    ]
    assert learn.main(argv) == 0
    saved = json.loads((tmp_path / "learn.json").read_text())
    runs = saved["runs"]
    assert {(r["learner"], r["shield"], r["credit"]) for r in runs} == {
        (learner, shield, credit)
        for learner in ("q-learning", "sb3-dqn")
        for shield, credit in (("none", "-"), ("fallback", "applied"), ("fallback", "both"))
    }
    for r in runs:
        assert 0.0 <= r["goal_rate"] <= 1.0 and 0.0 <= r["unsafe_rate"] <= 1.0 and r["train_steps"] > 0
        if r["shield"] == "fallback":
            assert r["accidents"] == 0, r
    assert any(r["accidents"] > 0 for r in runs if r["shield"] == "none" and r["learner"] == "q-learning")
    assert (tmp_path / "learn.manifest.json").is_file()
    assert (tmp_path / "learn.md").read_text().count("\n| cliff |") == len(saved["summary"]) == 6
    assert "learn: wrote" in capsys.readouterr().out


def test_the_adapters_smoke_run_deploys_both_networks_without_a_collision(tmp_path: Path) -> None:
    assert learn.main(["--adapters", "--smoke", "--out", str(tmp_path)]) == 0
    rows = json.loads((tmp_path / "adapters.json").read_text())["rows"]
    assert {r["network"] for r in rows} == {"sb3-dqn", "torch-q"}
    assert all(r["collisions"] == 0 and r["starts"] == 6 for r in rows)


@pytest.mark.parametrize(
    "argv", [["--worlds", "mars"], ["--credits", "all"], ["--seeds", "0"], ["--learner-options", "alpha"]]
)
def test_bad_options_exit_with_a_message_and_write_nothing(argv: list[str], tmp_path: Path, capsys) -> None:
    out = tmp_path / "out"
    with pytest.raises(SystemExit) as exc:
        learn.main([*argv, "--out", str(out)])
    assert exc.value.code == 2
    assert "error:" in capsys.readouterr().err
    assert not out.exists()
