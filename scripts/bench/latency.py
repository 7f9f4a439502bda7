"""The shield's decision latency: ``shield-latency`` (every shield and world), ``planners`` (sampler against converged).

Both time ``act`` on shield observations at t = 0 over cases drawn from
dom(C_0) (:func:`~shieldgame.scripts.bench.fixtures.decision_cases`), split by
the N-step check into planning decisions and verified-safe ones, one round
per shield in turn (:func:`~shieldgame.scripts.bench.timing.time_in_turns`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from shieldgame import arenas

from .fixtures import GRID_SIDES, decision_cases, open_grid, split_cases, synthetic_learner, trained_learner
from .registry import section
from .timing import mean_or_none, stats_ms, time_decisions, time_in_turns

#: the shield-latency section's horizons N
LATENCY_HORIZONS = (0, 1, 2, 3, 4)
PAPER_WORLDS = ("paper-obstacle/test", "paper-gate/test")


def _latency_worlds() -> list[tuple[str, Any, Any]]:
    """(label, arena, learner): the paper's test arenas with trained learners, the open grids with synthetic ones."""
    worlds: list[tuple[str, Any, Any]] = []
    for name in ("paper-obstacle", "paper-gate"):
        arena = arenas.make(name, phase="test")
        worlds.append((f"{name}/test", arena, trained_learner(name)))
    for side in GRID_SIDES:
        arena = open_grid(side)
        worlds.append((f"grid-{side}", arena, synthetic_learner(arena)))
    return worlds


def _latency_configs(
    worlds: list[tuple[str, Any, Any]], budgets: tuple[int, ...], each: int
) -> list[tuple[dict[str, Any], Any, list[tuple[int, int]]]]:
    """(row labels, shield, cases) for every world: pass-through, fallback, and predictive at each N and K."""
    from shieldgame import SafetyController
    from shieldgame.agents.shields import FallbackShield, PassThroughShield, PredictiveConfig, PredictiveShield

    configs: list[tuple[dict[str, Any], Any, list[tuple[int, int]]]] = []
    for label, arena, learner in worlds:
        controller = SafetyController.for_arena(arena)
        pool = decision_cases(controller, 2000, seed=1)
        base = {"world": label, "states": controller.n_states}
        for shield_name, shield in (("pass-through", PassThroughShield()), ("fallback", FallbackShield(controller))):
            configs.append(({**base, "shield": shield_name, "N": None, "K": None}, shield, pool[: 2 * each]))
        for n in LATENCY_HORIZONS:
            probe = PredictiveShield(controller, learner, PredictiveConfig(horizon=n, seed=0))
            plan_cases, safe_cases = split_cases(probe, pool, 0, each)
            for k in budgets:
                shield = PredictiveShield(controller, learner, PredictiveConfig(horizon=n, planning_steps=k, seed=0))
                configs.append(({**base, "shield": "predictive", "N": n, "K": k}, shield, plan_cases + safe_cases))
    return configs


def _planning_figure(
    rows: list[dict[str, Any]], world: str, n: int, key: str = "mean_ms", k: int = 3000
) -> float | None:
    """The planning figure ``key`` of the predictive shield at (world, N, K) in ``rows`` (None if absent)."""
    for row in rows:
        if row["world"] == world and row["shield"] == "predictive" and row["N"] == n and row["K"] == k:
            return row["planning"][key]
    return None


def _ratio(over: float | None, under: float | None) -> float | None:
    """``over / under`` when both are there and nonzero, else None."""
    return (over / under) if under and over else None


def _latency_targets(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The issue's targets: N = 2 and N = 4 in the paper's arenas, the 256 x 256 grid against the 8 x 8 one."""
    n2 = max(_planning_figure(rows, w, 2) or 0.0 for w in PAPER_WORLDS)
    n4 = max(_planning_figure(rows, w, 4) or 0.0 for w in PAPER_WORLDS)
    biggest = f"grid-{GRID_SIDES[-1]}"
    ratio = _ratio(_planning_figure(rows, biggest, 2), _planning_figure(rows, "grid-8", 2))
    ratio_median = _ratio(
        _planning_figure(rows, biggest, 2, "median_ms"), _planning_figure(rows, "grid-8", 2, "median_ms")
    )
    return {
        "paper_N2_K3000_planning_mean_ms": n2,
        "paper_N2_target_ms": 1.0,
        "paper_N2_meets": n2 < 1.0,
        "paper_N4_K3000_planning_mean_ms": n4,
        "paper_N4_target_ms": 5.0,
        "paper_N4_meets": n4 < 5.0,
        "grid256_over_grid8_N2_K3000_mean": ratio,
        "grid256_over_grid8_N2_K3000_median": ratio_median,
        # judged on medians: one pre-empted decision (a 4 ms time slice) moves a small sample's mean
        "grid_ratio_target": 2.0,
        "grid_ratio_meets": ratio_median is not None and ratio_median < 2.0,
        "paper_table2_seconds_per_step": [0.7, 1.8],
        "speedup_vs_paper_1.8s_at_N2": 1.8 / (n2 / 1e3) if n2 else None,
    }


@section("shield-latency")
def bench_shield_latency(quick: bool) -> dict[str, Any]:
    """Per-step decision latency of each shield (``act`` on a shield observation at t = 0).

    For the predictive shield the cases are split by the N-step check:
    proposals that fail it (the shield plans: "plan" columns, the full
    decision including the check) and proposals that pass it (the
    verified-safe fast path: "safe" columns). Every configuration is timed
    once per round and the rounds go over all configurations in turn, so a
    change of load on the (shared) machine falls on all of them alike; round
    0 is an untimed warm-up (it also loads the compiled kernels).
    """
    budgets = (100, 1000, 3000) if quick else (100, 1000, 3000, 10000)
    each = 20 if quick else 40
    rounds = 3 if quick else 5
    configs = _latency_configs(_latency_worlds(), budgets, each)
    timings = time_in_turns([(shield, cases) for _, shield, cases in configs], 0, rounds)
    rows = [
        {
            **row,
            "planning": stats_ms(timed["planned"]),
            "verified_safe": stats_ms(timed["fast"]),
            "decision": stats_ms(timed["planned"] + timed["fast"]),
            "reach_n1_mean": mean_or_none(timed["reach_n1"]),
        }
        for (row, _, _), timed in zip(configs, timings)
    ]
    reference = _reference_planning(quick)
    return {
        "cases_each": each,
        "rounds": rounds,
        "t": 0,
        "horizons": list(LATENCY_HORIZONS),
        "budgets": list(budgets),
        "targets": _latency_targets(rows),
        "reference_mode": reference,
        "rows": rows,
    }


def _converged_work(shield: Any, cases: list[tuple[int, int]]) -> tuple[list[int], list[int]]:
    """Sweeps and backups of each planning decision ``shield`` makes on ``cases`` (reseeded with 0 first)."""
    sweeps: list[int] = []
    backups: list[int] = []
    shield.reset(seed=0)
    for s, a in cases:
        shield.act({"observation": np.array([s, a, 0], dtype=np.int64)})
        diag = shield.last_diagnostics
        if diag.get("planned"):
            sweeps.append(int(diag["sweeps"]))
            backups.append(int(diag["updates"]))
    return sweeps, backups


def _planner_row(
    world: str, n: int, controller: Any, learner: Any, pool: list[tuple[int, int]], each: int, rounds: int
) -> dict[str, Any]:
    """One row of ``planners``: the sampler and the converged planner on the same planning decisions at N = ``n``."""
    from shieldgame.agents.shields import PredictiveConfig, PredictiveShield

    probe = PredictiveShield(controller, learner, PredictiveConfig(horizon=n, seed=0))
    cases = split_cases(probe, pool, 0, each)[0]
    sampler = PredictiveShield(controller, learner, PredictiveConfig(horizon=n, seed=0))
    converged = PredictiveShield(controller, learner, PredictiveConfig(horizon=n, planner="converged", seed=0))
    sampler_timed, converged_timed = time_in_turns([(sampler, cases), (converged, cases)], 0, rounds)
    sweeps, backups = _converged_work(converged, cases)
    sampler_ms = stats_ms(sampler_timed["planned"])
    converged_ms = stats_ms(converged_timed["planned"])
    speedup = (sampler_ms["median_ms"] / converged_ms["median_ms"]) if converged_ms["median_ms"] else None
    return {
        "world": world,
        "N": n,
        "sampler_K3000": sampler_ms,
        "converged": converged_ms,
        "speedup_median": speedup,
        "sweeps_mean": mean_or_none(sweeps),
        "sweeps_max": max(sweeps, default=None),
        "backups_mean": mean_or_none(backups),
    }


@section("planners")
def bench_planners(quick: bool) -> dict[str, Any]:
    """The converged planner beside the paper's sampler (K = 3000): the same planning decisions, timed in turns.

    Both shields see the same cases (proposals that fail the N-step check at
    t = 0), one round each in turn, so load on the shared machine falls on
    both alike; round 0 is an untimed warm-up. Sweeps and backups per decision
    come from the converged shield's diagnostics.
    """
    from shieldgame import SafetyController

    each = 30 if quick else 60
    rounds = 3 if quick else 7
    rows: list[dict[str, Any]] = []
    for name in ("paper-obstacle", "paper-gate"):
        arena = arenas.make(name, phase="test")
        learner = trained_learner(name)
        controller = SafetyController.for_arena(arena)
        pool = decision_cases(controller, 2000, seed=1)
        for n in (0, 1, 2):
            rows.append(_planner_row(f"{name}/test", n, controller, learner, pool, each, rounds))
    n2 = [row["speedup_median"] for row in rows if row["N"] == 2 and row["speedup_median"] is not None]
    worst = min(n2) if n2 else None
    targets = {"N2_speedup_min": worst, "N2_speedup_target": 3.0, "N2_meets": worst is not None and worst >= 3.0}
    return {"cases_each": each, "rounds": rounds, "t": 0, "targets": targets, "rows": rows}


def _reference_planning(quick: bool) -> dict[str, Any]:
    """The paper's sampling played as the game over the model (the reference mode) beside the compiled mode."""
    from shieldgame import SafetyController
    from shieldgame.agents.shields import PredictiveConfig, PredictiveShield

    arena = arenas.make("paper-obstacle", phase="test")
    learner = trained_learner("paper-obstacle")
    controller = SafetyController.for_arena(arena)
    cases = decision_cases(controller, 200, seed=1)
    out: dict[str, Any] = {"world": "paper-obstacle/test", "N": 2, "K": 3000}
    shields = {
        mode: PredictiveShield(controller, learner, PredictiveConfig(horizon=2, seed=0, planning=mode))
        for mode in ("compiled", "reference")
    }
    # the same planning decisions for both: cases whose proposal is not verified safe
    unsafe = [c for c in cases if not shields["compiled"].verified_safe(*c, 0)][: (3 if quick else 8)]
    decided = {}
    for mode, shield in shields.items():
        time_decisions(shield, unsafe[:1], 0, 1)  # warm-up
        timed = time_decisions(shield, unsafe, 0, 1)
        out[mode] = stats_ms(timed["planned"])
        shield.reset(seed=0)
        decided[mode] = [shield.decide(s, a, 0)[0] for s, a in unsafe]
    out["same_decisions"] = decided["compiled"] == decided["reference"]
    c, r = out["compiled"]["mean_ms"], out["reference"]["mean_ms"]
    out["speedup"] = r / c if c and r else None
    return out
