"""``shieldgame risk-budget``: learning proposers stay within the budget, settings keep their seeds, a log resumes."""

from __future__ import annotations

import json

import pytest
from gymnasium.envs.toy_text.frozen_lake import generate_random_map

from shieldgame.arenas.toy_text import ToyTextArena
from shieldgame.metrics import clopper_pearson
from shieldgame.scripts import risk_budget as script
from shieldgame.scripts.resultset import ResultSet
from shieldgame.scripts.risk_budget_proposers import play_stepped

#: the map of tests/shieldgame/test_risk_budget_episodes.py whose least risk fits p = 0.3
DESC = generate_random_map(size=4, p=0.8, seed=0)
EPISODES = 250


@pytest.mark.parametrize("proposer", ["q-learning", "dyna-q"])
def test_a_learner_proposing_under_the_budget_stays_within_p(proposer: str) -> None:
    # the learners learn from every step while the budget shield corrects them; the episode
    # hazard rate must stay <= p within its Clopper-Pearson interval (95 %, two settings)
    arena = ToyTextArena("FrozenLake-v1", desc=DESC, is_slippery=True, max_episode_steps=40)
    env, values = script.view(arena, "budget", 0.3)
    counts = play_stepped(env, arena, values, proposer, EPISODES, seed=3)
    assert counts["episodes"] == EPISODES and counts["steps"] >= EPISODES
    low, _ = clopper_pearson(counts["hazards"], EPISODES, 1 - 0.05 / 2)
    assert low <= 0.3, counts


def _worlds() -> list[dict]:
    lakes = [{"name": f"lake4-{s}", "size": 4, "seed": s, "map": DESC, "least_risk": 0.0} for s in (7, 5)]
    return lakes + [{"name": script.CLIFF, "size": None, "seed": None, "map": None, "least_risk": 0.0}]


def _plan(proposers: tuple[str, ...]) -> dict:
    return {"sizes": (4,), "proposers": proposers, "episodes": 5, "learner_episodes": 4, "dqn_episodes": 2}


def test_a_setting_keeps_its_seed_in_any_plan_and_dqn_runs_on_the_first_small_lake_and_the_cliff() -> None:
    full = script.tasks(_worlds(), (0.1,), _plan(("random", "dqn")))
    alone = script.tasks(_worlds(), (0.1,), _plan(("random",)))
    seeds = {(t["world"]["name"], t["shield"], t["proposer"]): t["seed"] for t in full}
    assert all(seeds[(t["world"]["name"], t["shield"], t["proposer"])] == t["seed"] for t in alone)
    assert {t["world"]["name"] for t in full if t["proposer"] == "dqn"} == {"lake4-5", script.CLIFF}
    assert {t["episodes"] for t in full if t["proposer"] == "dqn"} == {2}
    # world by world: a run cut short holds whole worlds
    names = [t["world"]["name"] for t in full]
    assert names == sorted(names, key=[w["name"] for w in _worlds()].index)


def test_no_play_builds_the_table_from_a_log_alone(tmp_path) -> None:
    found = _worlds()[:1]
    plan = {**_plan(("random",)), "budgets": (0.1,), "jobs": 1, "play": False, "maps": 1, "cliff": False}
    task = script.tasks(found, (0.1,), plan)[0]
    row = {
        "world": "lake4-7",
        "shield": task["shield"],
        "p": task["p"],
        "proposer": "random",
        "seed": task["seed"],
        "episodes": 5,
        "hazards": 1,
        "goals": 2,
        "steps": 40,
        "mean_return": 0.4,
        "seconds": 1.0,
    }
    log = tmp_path / "log.jsonl"
    log.write_text(json.dumps({"worlds": found}) + "\n" + json.dumps(row) + "\n")
    results = ResultSet(tmp_path / "out", "risk_budget", command="test", files=script.FILES, options={})
    results.prepare()
    with results:
        payload = script.experiment(plan, results, resume=log)
        results.commit()
    assert [(r["world"], r["shield"], r["hazards"]) for r in payload["rows"]] == [("lake4-7", task["shield"], 1)]
    assert payload["rows"][0]["rate"] == 0.2
    assert "lake4-7" in (tmp_path / "out" / "risk_budget.md").read_text()
