"""scripts/frozenlake.py: the exact shield never falls in, refuses the random maps, δ-shields record their values."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from shieldgame.scripts import frozenlake, worlds


def test_exact_shield_never_falls_in_and_refuses_where_nothing_is_surely_safe() -> None:
    exact = frozenlake.run("8x8", "q-learning", "exact", episodes=15, eval_episodes=5, seed=0)
    assert not exact["refused"] and exact["train_hazards"] == 0 and exact["train_steps"] > 0
    assert frozenlake.run("random-12", "q-learning", "exact", episodes=1, eval_episodes=1, seed=0) == {"refused": True}
    none = frozenlake.run("8x8", "q-learning", "none", episodes=15, eval_episodes=5, seed=0)
    assert none["train_interventions"] == 0 and none["train_hazards"] > 0


def test_delta_shield_runs_and_counts_its_fallbacks() -> None:
    r = frozenlake.run("random-12", "dyna-q", "delta=0.99", episodes=5, eval_episodes=3, seed=1)
    assert not r["refused"]
    assert r["train_below_threshold"] > 0  # random maps: many states where nothing meets 0.99
    assert 0 <= r["greedy_goal_rate"] <= 1


def test_learned_model_study_keeps_the_per_decision_guarantee() -> None:
    rows = frozenlake.learned_model_study("8x8", 0.9, seed=0)
    assert [r["samples_per_pair"] for r in rows] == list(frozenlake.SAMPLE_SIZES)
    assert rows[0]["pairs_allowed_by_estimate"] == 0  # no samples: only surely safe actions
    assert rows[-1]["pairs_allowed_by_estimate"] > 0
    for r in rows:
        assert r["guarantee_holds"] == 1.0 and r["lower_bound_holds"] == 1.0
        assert r["states_meeting_delta"] <= r["states_meeting_delta_true"]


def test_the_table_and_figure(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setattr(frozenlake, "MAPS", ("8x8",))
    monkeypatch.setattr(frozenlake, "DELTAS", (0.9,))
    monkeypatch.setattr(frozenlake, "LEARNERS", {"q-learning": frozenlake.LEARNERS["q-learning"]})
    monkeypatch.setattr(frozenlake, "SAMPLE_SIZES", (0, 100))
    results = frozenlake.experiment(episodes=3, eval_episodes=2, seeds=1, out=tmp_path)
    assert set(results["runs"]) == {"8x8/q-learning/none", "8x8/q-learning/exact", "8x8/q-learning/delta=0.9"}
    saved = json.loads((tmp_path / "frozenlake.json").read_text())
    assert saved["runs"].keys() == results["runs"].keys()
    table = (tmp_path / "frozenlake.md").read_text()
    assert "| 8x8 | q-learning | exact |" in table and "guarantee holds" in table
    assert (tmp_path / "frozenlake.png").stat().st_size > 0
    assert np.isfinite(saved["runs"]["8x8/q-learning/delta=0.9"][0]["greedy_goal_rate"])


def test_worlds_only_frozenlake_runs_this_experiment(tmp_path: Path, monkeypatch) -> None:
    calls = []
    monkeypatch.setattr(frozenlake, "experiment", lambda **kwargs: calls.append(kwargs))
    assert worlds.main(["--only", "frozenlake", "--seeds", "2", "--jobs", "2", "--out", str(tmp_path)]) == 0
    results_set = calls[0].pop("results_set")  # prepared up front: the experiment's result set in --out
    assert (results_set.folder, results_set.name) == (tmp_path, "frozenlake")
    assert calls == [{"episodes": 1000, "eval_episodes": 200, "seeds": 2, "out": tmp_path, "jobs": 2}]
