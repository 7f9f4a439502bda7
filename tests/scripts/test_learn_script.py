"""scripts/learn.py: the smoke subset runs for real, learns without accidents under a shield, writes its set."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from shieldgame.scripts import learn, learn_report


def test_the_grid_runs_each_unshielded_learner_once_and_leaves_out_what_cannot_run() -> None:
    runs = learn.grid(("cliff",), ("q-learning", "sb3-ppo"), learn.SHIELDS, ("applied", "proposed", "both"), 2)
    cells = {(r.learner, r.shield, r.credit) for r in runs}
    assert ("q-learning", "none", "-") in cells and ("q-learning", "predictive", "applied") in cells
    assert not any(c[1] == "none" and c[2] != "-" for c in cells)
    assert ("sb3-ppo", "predictive", "both") not in cells  # no Q-values to plan with
    assert ("sb3-ppo", "fallback", "applied") not in cells  # an on-policy learner stores its own proposal
    assert len(runs) == 2 * len(cells)


def test_the_masked_ppo_runs_once_with_its_mask_and_the_predictive_shield_can_take_its_own_credits() -> None:
    runs = learn.grid(("cliff",), ("dyna-q", "sb3-maskppo"), learn.SHIELDS, ("applied", "both"), 1, ("both",))
    cells = {(r.learner, r.shield, r.credit) for r in runs}
    assert cells == {
        ("dyna-q", "none", "-"),
        ("dyna-q", "fallback", "applied"),
        ("dyna-q", "fallback", "both"),
        ("dyna-q", "predictive", "both"),
        ("sb3-maskppo", "none", "-"),
        ("sb3-maskppo", "fallback", "mask"),
    }


def test_the_gated_corridor_keeps_its_gates_closed_until_their_times() -> None:
    from shieldgame import arenas
    from shieldgame.arenas.paths import optimal_path

    arena = arenas.make("gated-corridor", phase="test", max_steps=200)
    gates = {21: 14, 25: 18, 29: 22}
    for cell, opens in gates.items():
        assert arena.hazards(opens - 1)[cell] and not arena.hazards(opens)[cell]
    # by hand: the last gate opens at t = 22, two cells before the goal, so t = 24 is the earliest arrival
    path = optimal_path(arena, 16, max_steps=200)
    assert len(path) - 1 == 24 and path[-1] == 31
    assert not any(arena.hazards(t)[cell] for t, cell in enumerate(path))


def test_episodes_to_95_is_the_first_checkpoint_within_5_percent_of_the_optimum() -> None:
    curve = [[20.0, -40.0, 0.0], [40.0, -13.7, 1.0], [60.0, -13.0, 1.0]]
    assert learn.episodes_to(curve, -13.0) == 60.0  # -13.7 is more than 5% of 13 below
    assert learn.episodes_to(curve, -14.0) == 40.0
    assert learn.episodes_to([[10.0, 0.5, 0.5]], 1.0) is None


def test_the_target_holds_unless_the_unshielded_rate_is_above_the_shielded_interval() -> None:
    def row(shield: str, credit: str, goals: int, n: int) -> dict:
        return {
            "world": "w",
            "learner": "q-learning",
            "shield": shield,
            "credit": credit,
            "goal_rate": goals / n,
            "goal_interval": learn_report.wilson(goals, n),
        }

    # Wilson's upper bound of 3/5 is 0.88, of 0/5 is 0.43; the unshielded rate is 5/5
    rows = [row("none", "-", 5, 5), row("fallback", "both", 3, 5), row("predictive", "both", 0, 5)]
    rows.append(row("fallback", "applied", 0, 5))  # not the default credit: not a target row
    verdicts = {t["shield"]: t["holds"] for t in learn_report.target_rows(rows)}
    assert verdicts == {"fallback": False, "predictive": False}
    rows[0] = row("none", "-", 4, 5)  # 0.8 <= 0.88
    assert {t["shield"]: t["holds"] for t in learn_report.target_rows(rows)} == {"fallback": True, "predictive": False}


def test_a_smoke_run_never_collides_under_a_shield_and_writes_its_result_set(tmp_path: Path, capsys) -> None:
    argv = [
        "--smoke",
        "--learners",
        "q-learning,sb3-dqn",
        "--shields",
        "none,fallback",
        "--credits",
        "both",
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
        for shield, credit in (("none", "-"), ("fallback", "both"))
    }
    for r in runs:
        assert 0.0 <= r["goal_rate"] <= 1.0 and 0.0 <= r["unsafe_rate"] <= 1.0 and r["train_steps"] > 0
        if r["shield"] == "fallback":
            assert r["accidents"] == 0 and r["eval_accidents"] == 0, r
    assert any(r["accidents"] > 0 for r in runs if r["shield"] == "none" and r["learner"] == "q-learning")
    assert (tmp_path / "learn.manifest.json").is_file()
    summary, target = (tmp_path / "learn.md").read_text().split("\n\n")
    assert summary.count("\n| cliff |") == len(saved["summary"]) == 4
    assert target.count("\n| cliff |") == 2  # each learner's fallback shield at the default credit
    assert all(len(r["curve"]) == 1 and r["curve"][0][0] == r["train_episodes"] for r in runs)
    assert "learn: wrote" in capsys.readouterr().out
    again = tmp_path / "again"  # --from: the same runs, their table and curves, without running anything
    assert learn.main(["--from", str(tmp_path), "--out", str(again)]) == 0
    assert json.loads((again / "learn.json").read_text())["summary"] == saved["summary"]


def test_the_adapters_smoke_run_deploys_both_networks_without_a_collision(tmp_path: Path) -> None:
    assert learn.main(["--adapters", "--smoke", "--out", str(tmp_path)]) == 0
    rows = json.loads((tmp_path / "adapters.json").read_text())["rows"]
    assert {r["network"] for r in rows} == {"sb3-dqn", "torch-q"}
    assert all(r["collisions"] == 0 and r["starts"] == 6 for r in rows)


@pytest.mark.parametrize(
    "argv",
    [
        ["--worlds", "mars"],
        ["--credits", "all"],
        ["--seeds", "0"],
        ["--learner-options", "alpha"],
        ["--from", "nowhere"],
    ],
)
def test_bad_options_exit_with_a_message_and_write_nothing(argv: list[str], tmp_path: Path, capsys) -> None:
    out = tmp_path / "out"
    with pytest.raises(SystemExit) as exc:
        learn.main([*argv, "--out", str(out)])
    assert exc.value.code == 2
    assert "error:" in capsys.readouterr().err
    assert not out.exists()


def test_q_learning_has_its_own_defaults_and_dyna_q_keeps_table_i() -> None:
    from shieldgame import arenas
    from shieldgame.agents import DynaQ, make_learner
    from shieldgame.agents.dyna_q import QLearning

    arena = arenas.make("paper-gate", phase="test")
    for learner in (QLearning(arena.n_states), make_learner("q-learning", arena, seed=0)):
        assert (learner.config.alpha, learner.config.epsilon, learner.config.planning_steps) == (0.5, 0.1, 0)
    assert make_learner("q-learning", arena, seed=0, epsilon=0.3).config.epsilon == 0.3
    for learner in (DynaQ(arena.n_states), make_learner("dyna-q", arena, seed=0)):
        assert (learner.config.alpha, learner.config.epsilon, learner.config.planning_steps) == (0.1, 0.5, 10)
