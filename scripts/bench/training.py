"""The ``dyna-q-training`` section: the compiled Dyna-Q trainer beside the pure-Python reference."""

from __future__ import annotations

from typing import Any

from shieldgame import arenas
from shieldgame.agents import DynaQ, DynaQConfig

from .reference_dyna_q import python_dyna_q
from .registry import section
from .timing import median_seconds


@section("dyna-q-training")
def bench_dyna_q_training(quick: bool) -> dict[str, Any]:
    """The paper configuration (Table I: 2000 episodes x 10 planning steps) on paper-obstacle train."""
    arena = arenas.make("paper-obstacle", phase="train")
    config = DynaQConfig()
    DynaQ.for_arena(arena, config).train(arena, seed=0, episodes=20)  # JIT warm-up (cache load)
    seeds = iter(range(10_000))

    def compiled() -> Any:
        return DynaQ.for_arena(arena, config).train(arena, seed=next(seeds))

    repeats = 5 if quick else 11
    seconds, times, result = median_seconds(compiled, repeats)
    dynamics = arena.tabular_dynamics()
    py_seeds = iter(range(10_000))
    py_repeats = 1 if quick else 3
    py_seconds, py_times, (_, py_steps, py_updates) = median_seconds(
        lambda: python_dyna_q(dynamics, config, next(py_seeds)), py_repeats
    )
    return {
        "arena": "paper-obstacle/train",
        "config": config.to_dict(),
        "repeats": repeats,
        "seconds_median": seconds,
        "seconds_min": min(times),
        "seconds_max": max(times),
        "env_steps": result.env_steps,
        "updates": result.updates,
        "updates_per_s": result.updates / seconds,
        "env_steps_per_s": result.env_steps / seconds,
        "target_seconds": 0.5,
        "meets_target": seconds < 0.5,
        "python_reference_repeats": py_repeats,
        "python_reference_seconds_median": py_seconds,
        "python_reference_updates_per_s": py_updates / py_seconds,
        "python_reference_env_steps": py_steps,
        "speedup_vs_python": py_seconds / seconds,
    }
