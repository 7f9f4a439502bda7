"""The ``probabilistic-controller`` section: safety values over H steps and the δ-mask of one state."""

from __future__ import annotations

import statistics
import time
from typing import Any

import numpy as np

from .fixtures import slippery_lake
from .registry import section
from .timing import median_seconds


def _mask_us(ctrl: Any, calls: int) -> tuple[float, float]:
    """Median µs of ``ctrl.allowed(s, 0)`` over 5 batches of ``calls`` random states: wall and CPU time."""
    states = np.random.default_rng(0).integers(ctrl.n_states, size=calls).tolist()
    batches, cpu_batches = [], []
    for _ in range(5):
        start, cpu_start = time.perf_counter(), time.process_time()
        for s in states:
            ctrl.allowed(s, 0)
        batches.append((time.perf_counter() - start) / calls)
        cpu_batches.append((time.process_time() - cpu_start) / calls)
    return 1e6 * statistics.median(batches), 1e6 * statistics.median(cpu_batches)


@section("probabilistic-controller")
def bench_probabilistic_controller(quick: bool) -> dict[str, Any]:
    """value_H for a 256 x 256 slippery lake at H = 100 (target < 0.5 s) and allowed_t(s) of one state (< 2 us)."""
    from shieldgame import ProbabilisticController, SafetyModel, SafetySpec
    from shieldgame.arenas.base import transition_probabilities

    repeats = 3 if quick else 7
    rows = []
    for side in (64, 256):
        arena = slippery_lake(side)
        model, spec = SafetyModel.from_arena(arena), SafetySpec.from_arena(arena)
        _, probs = transition_probabilities(arena)
        goal = arena.goal_mask
        ProbabilisticController(model, spec, probs, horizon=2, goal=goal)  # compile outside the timing
        cpu = []

        def build() -> Any:
            start = time.process_time()
            built = ProbabilisticController(model, spec, probs, horizon=100, goal=goal)
            cpu.append(time.process_time() - start)
            return built

        seconds, _, ctrl = median_seconds(build, repeats)
        # CPU time beside wall time: on the shared machine other processes stretch the wall clock
        rows.append(
            {
                "side": side,
                "states": side * side,
                "actions": arena.n_actions,
                "branching": model.branching,
                "H": 100,
                "seconds_median": seconds,
                "cpu_seconds_median": statistics.median(cpu),
                "unmet_states_delta_0_99": int(ctrl.unmet_states(0).sum()),
            }
        )
    calls = 20_000 if quick else 200_000
    mask_us, mask_cpu_us = _mask_us(ctrl, calls)
    at256, cpu256 = rows[-1]["seconds_median"], rows[-1]["cpu_seconds_median"]
    # Judged on wall time and, separately, on CPU time: on the shared machine the
    # wall clock also counts the time other jobs hold the cores.
    return {
        "repeats": repeats,
        "rows": rows,
        "values_256_H100_seconds": at256,
        "values_256_H100_cpu_seconds": cpu256,
        "values_target_seconds": 0.5,
        "values_meets": at256 < 0.5,
        "values_meets_in_cpu_time": cpu256 < 0.5,
        "mask_one_state_us": mask_us,
        "mask_one_state_cpu_us": mask_cpu_us,
        "mask_target_us": 2.0,
        "mask_meets": mask_us < 2.0,
        "mask_meets_in_cpu_time": mask_cpu_us < 2.0,
        "mask_calls": calls,
    }
