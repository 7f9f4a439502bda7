"""The ``decision-glue`` section: one predictive decision end to end against the compiled work inside it."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from shieldgame import arenas

from .fixtures import decision_cases, split_cases, trained_learner
from .registry import section
from .timing import stats_us

#: kind of decision -> (wall seconds, CPU seconds) of each timed call
Timed = dict[str, tuple[list[float], list[float]]]


class _RowsOnly:
    """A learner's values through ``q_values`` only (no ``q_table``): the shield then decides step by step."""

    def __init__(self, learner: Any) -> None:
        self.inner = learner
        self.model = learner.model

    def q_values(self, states: Any) -> np.ndarray:
        return self.inner.q_values(states)


def _record(into: tuple[list[float], list[float]], wall: float, cpu: int) -> None:
    into[0].append(wall)
    into[1].append(cpu / 1e9)


def _time_acts(shield: Any, observations: list[dict[str, Any]], seed: int, into: Timed | None) -> None:
    """Wall and CPU time of ``shield.act`` on each observation (reseeded with ``seed``), into ``into`` if given."""
    shield.reset(seed=seed)
    for obs in observations:
        cpu, start = time.thread_time_ns(), time.perf_counter()
        shield.act(obs)
        wall, cpu = time.perf_counter() - start, time.thread_time_ns() - cpu
        if into is not None:
            _record(into["planned" if shield.last_diagnostics["planned"] else "fast"], wall, cpu)


def _compiled_work_args(shield: Any, controller: Any, learner: Any, horizon: int) -> tuple[Any, ...]:
    """The arguments of the one compiled call a decision makes, on the shield's own arrays.

    The workspace draws from a scratch generator (seed 0), not the shield's.
    """
    from shieldgame import planning

    successors, tables = controller.model.successors, controller.verification_tables()
    arrays = tuple(planning.model_arrays(learner.model, controller.n_states, controller.n_actions))
    workspace = planning.OneCallWorkspace(shield._settings, horizon)
    workspace.use(np.random.default_rng(0))
    return learner.q, successors, tables.safe_actions, tables.layer_of, arrays, workspace


def _time_compiled_work(args: tuple[Any, ...], cases: list[tuple[int, int]], into: Timed | None) -> None:
    """Wall and CPU time of the compiled call alone on each case at t = 0; kept in ``into`` unless None."""
    from shieldgame import planning

    q, successors, safe_actions, layer_of, arrays, workspace = args
    for s, a in cases:
        cpu, start = time.thread_time_ns(), time.perf_counter()
        status = planning.one_call_decision(q, successors, safe_actions, layer_of, arrays, workspace, s, a, 0)[0]
        wall, cpu = time.perf_counter() - start, time.thread_time_ns() - cpu
        if into is not None:
            _record(into["planned" if status == planning.PLANNED else "fast"], wall, cpu)


def _glue_targets(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The targets from the rows (one call, step by step, compiled work): medians, glue, CPU time."""
    one, step, work = rows
    plan_mean_us, plan_median_us = one["planning"]["mean_us"], one["planning"]["median_us"]
    safe_median_us = one["verified_safe"]["median_us"]
    kernel_median_us = work["planning"]["median_us"]
    return {
        "planning_mean_us": plan_mean_us,
        "planning_median_us": plan_median_us,
        "planning_target_us": 40.0,
        "meets_planning_mean": plan_mean_us < 40.0,
        "meets_planning_median": plan_median_us < 40.0,
        "verified_safe_median_us": safe_median_us,
        "verified_safe_target_us": 5.0,
        "meets_verified_safe_median": safe_median_us < 5.0,
        "compiled_work_median_us": kernel_median_us,
        "glue_median_us": plan_median_us - kernel_median_us,
        "compiled_work_verified_safe_median_us": work["verified_safe"]["median_us"],
        "glue_verified_safe_median_us": safe_median_us - work["verified_safe"]["median_us"],
        "step_by_step_over_one_call_median": step["planning"]["median_us"] / plan_median_us,
        "cpu_planning_median_us": one["planning_cpu"]["median_us"],
        "cpu_verified_safe_median_us": one["verified_safe_cpu"]["median_us"],
        "cpu_compiled_work_median_us": work["planning_cpu"]["median_us"],
    }


def _time_rounds(
    shields: dict[str, Any], compiled_work: tuple[Any, ...], cases: list[tuple[int, int]], rounds: int
) -> dict[str, Timed]:
    """Each shield's ``act`` and the compiled work alone over all cases, ``rounds`` times after an untimed round 0."""
    # wall and CPU time of each call: on a loaded machine the CPU time is the steadier figure
    timed: dict[str, Timed] = {
        key: {kind: ([], []) for kind in ("planned", "fast")} for key in (*shields, "compiled work")
    }
    observations = [{"observation": np.array([s, a, 0], dtype=np.int64)} for s, a in cases]
    for r in range(rounds + 1):
        for key, shield in shields.items():
            _time_acts(shield, observations, r, timed[key] if r else None)
        _time_compiled_work(compiled_work, cases, timed["compiled work"] if r else None)
    return timed


@section("decision-glue")
def bench_decision_glue(quick: bool) -> dict[str, Any]:
    """One predictive decision end to end against its compiled work (paper-obstacle/test, N = 2, K = 3000).

    Timed per ``act`` call (wall and CPU time), as in ``shield-latency``: "one call" is the
    shield on Dyna-Q's Q-table (the verified-safe check and, when it fails,
    window, backups and ε-greedy, all in one compiled call), "step by step"
    the same learner seen through ``q_values`` only (the window, the
    learner's rows, the draws and the backups as separate calls: the path
    of a learner without a table). "compiled work" times that one compiled
    call alone (with its lock and argument passing) on the same cases, so
    "glue" (decision median minus it) is the Python around it. Both shields make the same decisions; the rounds go
    over all of them in turn, round 0 untimed.
    """
    import os

    from shieldgame import SafetyController
    from shieldgame.agents.shields import PredictiveConfig, PredictiveShield

    each = 20 if quick else 40
    rounds = 5 if quick else 15
    arena = arenas.make("paper-obstacle", phase="test")
    learner = trained_learner("paper-obstacle")
    controller = SafetyController.for_arena(arena)
    config = PredictiveConfig(horizon=2, planning_steps=3000, seed=0)
    shields = {
        "one call": PredictiveShield(controller, learner, config),
        "step by step": PredictiveShield(controller, _RowsOnly(learner), config),
    }
    plan_cases, safe_cases = split_cases(shields["one call"], decision_cases(controller, 2000, seed=1), 0, each)
    cases = plan_cases + safe_cases
    compiled_work = _compiled_work_args(shields["one call"], controller, learner, config.horizon)
    load_before = os.getloadavg()[0]
    timed = _time_rounds(shields, compiled_work, cases, rounds)
    decided = {}
    for key, shield in shields.items():
        shield.reset(seed=0)
        decided[key] = [shield.decide(s, a, 0)[0] for s, a in cases]
    rows = [
        {
            "path": key,
            "planning": stats_us(timed[key]["planned"][0]),
            "verified_safe": stats_us(timed[key]["fast"][0]),
            "planning_cpu": stats_us(timed[key]["planned"][1]),
            "verified_safe_cpu": stats_us(timed[key]["fast"][1]),
        }
        for key in timed
    ]
    return {
        "world": "paper-obstacle/test",
        "N": 2,
        "K": 3000,
        "cases_each": each,
        "rounds": rounds,
        "same_decisions": decided["one call"] == decided["step by step"],
        "load_average_1min": [load_before, os.getloadavg()[0]],
        "targets": _glue_targets(rows),
        "rows": rows,
    }
