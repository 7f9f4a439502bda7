"""``deployment`` (whole shielded episodes: Table II's per-step figure) and ``controller-synthesis``."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from shieldgame import arenas
from shieldgame.agents.base import deployment_copy

from .fixtures import SYNTHESIS_SIDES, open_grid, trained_learner
from .registry import section
from .timing import median_seconds, stats_ms

# Table II, running time / time-steps in seconds (Env.1 N=0 never reaches the goal: infinite there)
_PAPER_S_PER_STEP = {
    ("paper-obstacle/test", 1): 1.150,
    ("paper-obstacle/test", 2): 1.764,
    ("paper-gate/test", 0): 0.862,
    ("paper-gate/test", 1): 0.936,
    ("paper-gate/test", 2): 0.965,
}


def _deploy_rounds(
    arena: Any, controller: Any, trained: Any, n: int, repeats: int
) -> tuple[list[float], int, int, float]:
    """Shielded episodes from every start cell, ``repeats`` timed rounds after a warm-up round.

    Returns the shield's decision times, the planned steps, the steps and the wall time of the timed rounds.
    """
    import shieldgame
    from shieldgame.agents.shields import PredictiveConfig, PredictiveShield

    starts = [int(s) for s in arena.start_cells]
    shield_times: list[float] = []
    planned = steps = 0
    wall = 0.0
    for r in range(repeats + 1):  # round 0: warm-up
        learner = deployment_copy(trained)
        shield = PredictiveShield(controller, learner, PredictiveConfig(horizon=n, planning_steps=3000))
        game = shieldgame.env(arena)
        start = time.perf_counter()
        trace = shieldgame.play(
            game, {"learner": learner, "shield": shield}, episodes=len(starts), seed=r, starts=starts, max_cycles=200
        )
        elapsed = time.perf_counter() - start
        game.close()  # the next round's game takes the arena
        if r == 0:
            continue
        wall += elapsed
        steps += len(trace)
        shield_times.extend(trace.column("shield_seconds").tolist())
        planned += int(np.nansum(trace.column("diag_planned")))
    return shield_times, planned, steps, wall


@section("deployment")
def bench_deployment(quick: bool) -> dict[str, Any]:
    """Whole shielded episodes in the paper's test arenas from every start cell: the per-step figure of Table II.

    The paper's "running time / time-steps" is over whole runs, verified-safe
    steps included; here: the shield's decision per step (mean, p90), the
    share of steps that planned, and the whole game cycle per step (learner,
    shield, arena, model update, records) from ``shieldgame.play``.
    """
    from shieldgame import SafetyController

    horizons = (0, 1, 2) if quick else (0, 1, 2, 3, 4)
    repeats = 1 if quick else 3
    rows = []
    for name in ("paper-obstacle", "paper-gate"):
        arena = arenas.make(name, phase="test")
        controller = SafetyController.for_arena(arena)
        trained = trained_learner(name)
        for n in horizons:
            shield_times, planned, steps, wall = _deploy_rounds(arena, controller, trained, n, repeats)
            label = f"{name}/test"
            stats = stats_ms(shield_times)
            paper_s = _PAPER_S_PER_STEP.get((label, n))
            rows.append(
                {
                    "world": label,
                    "N": n,
                    "K": 3000,
                    "episodes": len(arena.start_cells) * repeats,
                    "steps": steps,
                    "planned_fraction": planned / max(1, steps),
                    "shield_mean_ms": stats["mean_ms"],
                    "shield_p90_ms": stats["p90_ms"],
                    "cycle_mean_ms": 1e3 * wall / max(1, steps),
                    "paper_s_per_step": paper_s,
                    "paper_over_ours_cycle": (paper_s / (wall / steps)) if paper_s and steps else None,
                }
            )
    return {
        "starts": "the paper's start cells (1-3,8-10 / 3-5,9-11)",
        "max_cycles": 200,
        "repeats": repeats,
        "rows": rows,
    }


@section("controller-synthesis")
def bench_controller_synthesis(quick: bool) -> dict[str, Any]:
    """SafetyController.for_arena (Σ, S_t and the backward synthesis) on open grids up to 512 x 512."""
    import tracemalloc

    from shieldgame import SafetyController

    repeats = 3 if quick else 7
    rows = []
    for side in SYNTHESIS_SIDES:
        arena = open_grid(side)
        seconds, _, ctrl = median_seconds(lambda: SafetyController.for_arena(arena), repeats)
        table_seconds, _, _ = median_seconds(lambda: SafetyController.for_arena(arena).safe_action_table(0), 1)
        tracemalloc.start()
        SafetyController.for_arena(arena)
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        rows.append(
            {
                "side": side,
                "states": side * side,
                "T": ctrl.horizon,
                "dom0": int(ctrl.domain(0).sum()),
                "fixed_point_iterations": ctrl.fixed_point_iterations,
                "seconds_median": seconds,
                "with_safe_table_seconds": table_seconds,
                "peak_mib": peak / 2**20,
            }
        )
    at256 = next(r["seconds_median"] for r in rows if r["side"] == 256)
    return {
        "repeats": repeats,
        "rows": rows,
        "target_256_seconds": 1.0,
        "seconds_256": at256,
        "meets_target": at256 < 1.0,
    }
