"""shieldgame.metrics: Table II's figures from played episodes (ratios, intervals, timings, loops)."""

from __future__ import annotations

import numpy as np
import pytest

from shieldgame import SafetyController, arenas
from shieldgame.agents.dyna_q import DynaQ, DynaQConfig
from shieldgame.agents.shields import FallbackShield, PassThroughShield, PredictiveConfig, PredictiveShield
from shieldgame.arenas.paths import optimal_steps
from shieldgame.episode_loop import play
from shieldgame.game import env
from shieldgame.metrics import (
    RunOutcome,
    bootstrap_ci,
    find_cycle,
    fmt_float,
    is_timing_key,
    loop_cells,
    outcome_of,
    path_ratio,
    planning_seconds_mean,
    seconds_per_step,
    stay_cells,
    summarize,
    without_timing,
)


# -- path_ratio ----------------------------------------------------------------
def test_path_ratio_values_and_errors():
    assert path_ratio(10, 10) == 1.0
    assert path_ratio(13, 6) == pytest.approx(13 / 6)
    assert path_ratio(np.int64(12), 6) == 2.0
    for steps, optimal in [(5, 0), (5, -1), (-1, 3), (True, 1), (3, 1.5), (2.0, 1)]:
        with pytest.raises(ValueError):
            path_ratio(steps, optimal)
    with pytest.raises(ValueError, match="shorter than the optimum"):
        path_ratio(5, 6)


# -- bootstrap_ci ----------------------------------------------------------------
def test_bootstrap_ci_is_seeded_and_brackets_the_mean():
    rng = np.random.default_rng(1)
    x = rng.normal(1.0, 0.2, size=200)
    lo, hi = bootstrap_ci(x, 7)
    assert lo < x.mean() < hi
    assert bootstrap_ci(x, 7) == (lo, hi)  # same seed, same interval
    assert bootstrap_ci(x, np.random.default_rng(7)) == (lo, hi)
    assert bootstrap_ci(x, 8) != (lo, hi)
    # roughly mean +- 1.96 standard errors
    se = x.std(ddof=1) / np.sqrt(len(x))
    assert hi - lo == pytest.approx(2 * 1.96 * se, rel=0.2)
    # a wider confidence gives a wider interval
    lo99, hi99 = bootstrap_ci(x, 7, confidence=0.99)
    assert lo99 < lo and hi99 > hi


def test_bootstrap_ci_edge_cases():
    assert bootstrap_ci([]) is None
    assert bootstrap_ci([1.25]) == (1.25, 1.25)
    assert bootstrap_ci([2.0, 2.0, 2.0]) == (2.0, 2.0)
    with pytest.raises(ValueError):
        bootstrap_ci([1.0, float("inf")])
    with pytest.raises(ValueError):
        bootstrap_ci([1.0, 2.0], confidence=1.0)
    with pytest.raises(ValueError):
        bootstrap_ci([1.0, 2.0], n_resamples=0)


# -- RunOutcome / summarize --------------------------------------------------------
def _o(steps, optimal=10, goal=True, collisions=0, **kw):
    return RunOutcome(steps=steps, optimal=optimal, goal=goal, collisions=collisions, **kw)


def test_run_outcome_classification():
    ok, crash, stuck = _o(12), _o(3, goal=False, collisions=1), _o(100, goal=False)
    assert ok.success and not ok.stuck and ok.ratio == pytest.approx(1.2)
    assert not crash.success and not crash.stuck and crash.ratio is None
    assert stuck.stuck and not stuck.success and stuck.ratio is None
    assert _o(5, optimal=None).ratio is None
    assert _o(12, path=(1, 2)).to_dict()["path"] == [1, 2]


def test_summarize_counts_and_ratio_over_successes_only():
    runs = [
        _o(10, decision_seconds=1.0, planned_steps=2, planned_seconds=0.5, interventions=2),
        _o(15, decision_seconds=2.0),
        _o(3, goal=False, collisions=1, decision_seconds=0.5),
        _o(100, goal=False, decision_seconds=4.0, planned_steps=6, planned_seconds=3.0, interventions=10),
    ]
    s = summarize(runs, 0)
    assert s.runs == 4 and s.collisions == 1 and s.stuck == 1
    assert s.success_rate == 0.5 and s.any_failed
    assert s.ratio_mean == pytest.approx((1.0 + 1.5) / 2)
    lo, hi = s.ratio_ci
    assert 1.0 <= lo <= s.ratio_mean <= hi <= 1.5
    assert s.seconds_per_step == pytest.approx(7.5 / 128)  # total decision time over total steps
    assert s.planning_seconds_mean == pytest.approx(3.5 / 8)
    assert s.interventions_per_episode == 3.0 and s.planned_steps_per_episode == 2.0
    d = s.to_dict()
    assert set(d) >= {
        "ratio_mean",
        "ratio_ci",
        "success_rate",
        "collisions",
        "stuck",
        "seconds_per_step",
        "planning_seconds_mean",
        "runs",
    }
    assert isinstance(d["ratio_ci"], list)
    # nothing succeeded: no ratio, and the method counts as failed
    none = summarize([_o(3, goal=False, collisions=1)])
    assert none.ratio_mean is None and none.ratio_ci is None and none.success_rate == 0.0
    assert none.planning_seconds_mean is None
    with pytest.raises(ValueError):
        summarize([])


def test_seconds_helpers_without_steps():
    assert seconds_per_step([]) is None
    assert planning_seconds_mean([_o(10)]) is None


# -- outcome_of on real traces ------------------------------------------------------
@pytest.fixture(scope="module")
def gate():
    test = arenas.make("paper-gate", phase="test")
    train = arenas.make("paper-gate", phase="train")
    learner = DynaQ.for_arena(train, DynaQConfig(), seed=0)
    learner.train(train, seed=0)
    learner.training = False
    return test, learner, SafetyController.for_arena(test)


def test_outcome_of_collision_and_success(gate):
    test, learner, controller = gate
    start = arenas.paper_to_cell(4)
    # unshielded: straight down into the closed gate
    trace = play(
        env(test, enforce_safety=False),
        {"learner": learner, "shield": PassThroughShield()},
        episodes=1,
        seed=0,
        starts=start,
    )
    o = outcome_of(trace, optimal_steps(test, start), seed=0)
    assert o.collisions == 1 and not o.goal and not o.success and o.ratio is None
    assert o.path[0] == start and o.path[-1] == arenas.paper_to_cell(16) and len(o.path) == o.steps + 1
    assert o.start == start and o.seed == 0 and o.decision_seconds > 0
    # the fallback shield waits for the gate: optimal here
    trace = play(
        env(test), {"learner": learner, "shield": FallbackShield(controller)}, episodes=1, seed=0, starts=start
    )
    o = outcome_of(trace, optimal_steps(test, start))
    assert o.success and o.ratio == 1.0 and o.interventions >= 1 and o.planned_steps == 0


def test_outcome_of_counts_planning_steps(gate):
    test, learner, controller = gate
    start = arenas.paper_to_cell(4)
    shield = PredictiveShield(controller, learner, PredictiveConfig(horizon=1, planning_steps=200))
    trace = play(env(test), {"learner": learner, "shield": shield}, episodes=1, seed=0, starts=start)
    o = outcome_of(trace, optimal_steps(test, start))
    planned = int(np.nansum(trace.column("diag_planned")))
    assert o.planned_steps == planned >= 1
    assert 0 < o.planned_seconds <= o.decision_seconds


def test_outcome_of_refuses_multi_episode_and_empty(gate):
    test, learner, controller = gate
    trace = play(
        env(test),
        {"learner": learner, "shield": FallbackShield(controller)},
        episodes=2,
        seed=0,
        starts=arenas.paper_to_cell(4),
    )
    with pytest.raises(ValueError, match="one-episode"):
        outcome_of(trace, 6)
    with pytest.raises(ValueError):
        outcome_of([], 6)


# -- loops -----------------------------------------------------------------------------
def test_loop_and_stay_cells():
    path = [1, 2, 3, 2, 3, 2, 4, 4, 4, 4]
    assert loop_cells(path) == [2, 3]
    assert loop_cells(path, min_returns=2) == [2]  # 2 comes back twice, 3 once
    assert loop_cells([5, 5, 5, 6]) == []  # standing still is not a loop
    assert stay_cells(path) == [4]
    assert stay_cells(path, min_stay=4) == []
    assert stay_cells([7, 7, 8], min_stay=1) == [7]
    with pytest.raises(ValueError):
        loop_cells(path, min_returns=0)
    with pytest.raises(ValueError):
        stay_cells(path, min_stay=0)


def test_find_cycle():
    assert find_cycle([0, 1, 2, 3, 4]) is None
    assert find_cycle([0, 1, 5, 6, 5, 6, 5, 6]) == (2, 2)
    assert find_cycle([0, 1, 2, 2, 2]) == (2, 1)
    assert find_cycle([9, 1, 2, 3, 1, 2, 3]) == (1, 3)
    assert find_cycle([]) is None
    with pytest.raises(ValueError):
        find_cycle([1, 2], min_repeats=1)


# -- timing keys and formatting ------------------------------------------------------
def test_without_timing_drops_every_duration():
    result = {
        "arena": {
            "m": {
                "ratio_mean": 1.0,
                "seconds_per_step": 0.1,
                "planning_seconds_mean": None,
                "training": {"episodes": 2000, "seconds": 0.02},
                "runs": [{"decision_seconds": 1}],
            }
        }
    }
    assert without_timing(result) == {"arena": {"m": {"ratio_mean": 1.0, "training": {"episodes": 2000}, "runs": [{}]}}}
    assert is_timing_key("seconds_per_step") and not is_timing_key("ratio_ci") and not is_timing_key(3)


def test_fmt_float():
    assert fmt_float(None) == "n/a" and fmt_float(float("nan")) == "n/a"
    assert fmt_float(1.23456) == "1.235" and fmt_float(2, 1) == "2.0"
