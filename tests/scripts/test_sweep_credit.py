"""``sweep`` grids with credit rules (learners trained under a shield) and episode risk budgets (shields over them)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from shieldgame.scripts.sweep import run_grid, unsafe_steps
from shieldgame.scripts.sweep_check import check_grid
from shieldgame.scripts.sweep_grid import GridError, load_grid, shipped_grid
from shieldgame.scripts.sweep_report import budget_markdown, budget_table

CREDIT = """
name = "credit"
worlds = ["CliffWalking-v1"]
seeds = 1
credit = ["applied", "both"]
proposal_penalty = 1.0
[protocol]
max_steps = 40
train_shield = "fallback"
[[learner]]
name = "q"
kind = "q-learning"
options = { episodes = 8, alpha = 0.5, epsilon = 0.1, max_steps = 60 }
[[learner]]
name = "random"
kind = "random"
[[shield]]
name = "fallback"
kind = "fallback"
[[shield]]
name = "unshielded"
kind = "pass-through"
"""

BUDGET = """
name = "budget"
worlds = ["FrozenLake-v1"]
seeds = 8
[protocol]
max_steps = 30
starts = [0]
[[learner]]
name = "q"
kind = "q-learning"
options = { episodes = 20 }
[[shield]]
name = "budget-{risk_budget}"
kind = "fallback"
axes = { risk_budget = [0.05, 0.4] }
"""


def _grid(tmp_path: Path, text: str):
    path = tmp_path / "grid.toml"
    path.write_text(text)
    return load_grid(path)


def test_the_credit_axis_expands_every_learner_that_learns_by_a_rule_on_the_same_seeds(tmp_path):
    grid = _grid(tmp_path, CREDIT)
    q = [lr for lr in grid.learners if lr.kind == "q-learning"]
    assert [lr.name for lr in q] == ["q[credit=applied]", "q[credit=both]"]
    assert [lr.option_dict["credit"] for lr in q] == ["applied", "both"]
    assert all(lr.option_dict["proposal_penalty"] == 1.0 for lr in q)  # one value: a fixed option
    assert len({lr.seed_key for lr in q}) == 1  # the rules are compared on the same training seeds
    assert [lr.name for lr in grid.learners if lr.kind == "random"] == ["random"]  # it learns by no rule
    assert len({run.key for run in grid.runs()}) == 3


@pytest.mark.parametrize(
    "change, message",
    [
        (('train_shield = "fallback"', ""), "trains unshielded: set \\[protocol\\] train_shield"),
        (('credit = ["applied", "both"]', 'credit = ["applied", "bribe"]'), "credit must be one of"),
        (('credit = ["applied", "both"]', "credit = []"), "credit: expected a value or a non-empty list"),
        (("proposal_penalty = 1.0", "proposal_penalty = -1.0"), "proposal_penalty"),
        (('train_shield = "fallback"', 'train_shield = "wall"'), "train_shield: expected one of"),
        (("alpha = 0.5,", 'credit = "proposed", alpha = 0.5,'), "credit is given for the whole grid"),
        (('kind = "q-learning"', 'kind = "random"\nseeds = 1'), "no \\[\\[learner\\]\\] learns by a credit rule"),
    ],
)
def test_bad_credit_settings_are_refused_naming_the_entry(tmp_path, change, message):
    text = CREDIT.replace(*change)
    if "no \\[\\[" in message:  # the random learner's options would be refused first
        text = text.replace("options = { episodes = 8, alpha = 0.5, epsilon = 0.1, max_steps = 60 }\n", "")
    with pytest.raises(GridError, match=message):
        _grid(tmp_path, text)


def test_a_learner_trained_under_a_shield_learns_by_its_rule_without_an_accident(tmp_path):
    grid = _grid(tmp_path, CREDIT)
    check_grid(grid)
    rows, _ = run_grid(grid)
    by_learner: dict[str, list[dict]] = {}
    for row in rows:
        by_learner.setdefault(row["learner"], []).append(row)
    applied, both = by_learner["q[credit=applied]"], by_learner["q[credit=both]"]
    for row in applied + both:
        assert row["train_shield"] == "fallback"
        assert row["training_collisions"] == 0  # an exact shield: no accident while learning
        assert row["training_episodes"] == 8 and row["training_env_steps"] > 0
        assert row["learner.credit"] in ("applied", "both")
    # The rule reached the learner: credited with its replaced proposals ("both"), the learner stops
    # proposing the cliff; credited with the applied move only it never learns that it is replaced.
    assert applied[0]["training_interventions"] > both[0]["training_interventions"]
    assert unsafe_steps(rows) == 0
    assert {r["shield"] for r in by_learner["random"]} == {"fallback", "unshielded"}


def test_a_risk_budget_shield_deploys_over_the_budget_and_reports_its_hazard_rate(tmp_path):
    grid = _grid(tmp_path, BUDGET)
    check_grid(grid)
    rows, _ = run_grid(grid)
    assert {r["shield.risk_budget"] for r in rows} == {0.05, 0.4}
    table = budget_table(rows)
    for entry in table:
        mine = [r for r in rows if r["shield"] == entry["shield"]]
        assert entry["episodes"] == len(mine) == 8
        assert entry["hazards"] == sum(r["collision"] for r in mine)  # counted from the rows themselves
        assert entry["low"] <= entry["hazard_rate"] <= entry["high"]
        assert entry["within"]  # P(hazard) <= p: the exact interval's low end is at most p
    text = budget_markdown(table)
    assert "## Risk budgets" in text and re.search(r"\| budget-0\.05 \| 0\.05 \| 8 \|", text)
    assert unsafe_steps(rows) == 0  # a budget's hazards are not an exact shield's violations


@pytest.mark.parametrize(
    "change, message",
    [
        (("risk_budget = [0.05, 0.4]", "risk_budget = [1.5]"), "risk_budget"),
        (('kind = "fallback"', 'kind = "pass-through"'), "risk_budget needs a shield in the seat"),
    ],
)
def test_bad_budgets_are_refused_when_the_grid_is_read(tmp_path, change, message):
    with pytest.raises(GridError, match=message):
        _grid(tmp_path, BUDGET.replace(*change))


def test_an_infeasible_budget_is_refused_before_any_run(tmp_path):
    # cell 6 lies between two holes: every action risks one, its least achievable risk is about 0.39
    text = BUDGET.replace("starts = [0]", "starts = [6]").replace("[0.05, 0.4]", "[0.1]")
    grid = _grid(tmp_path, text)
    with pytest.raises(GridError, match="budget-0.1.*FrozenLake-v1"):
        check_grid(grid)


def test_the_shipped_credit_grid_compares_the_rules_under_the_fallback_shield():
    grid = shipped_grid("credit")
    rules = {lr.option_dict.get("credit") for lr in grid.learners}
    assert rules == {"applied", "proposed", "both"}
    assert grid.protocol.train_shield == "fallback"
    assert {s.kind for s in grid.shields} == {"fallback", "pass-through"}
