"""Benchmarks: a section-based harness; every figure is a median of repeated runs.

    python scripts/bench.py                 # all sections
    python scripts/bench.py --quick         # fewer repetitions (CI smoke run)
    python scripts/bench.py --section dyna-q-training

Each section is a function ``section(quick: bool) -> dict`` registered in
:data:`SECTIONS` with :func:`section`; its dict is printed as a table and stored
under the section's name in ``results/bench.json`` (other sections' entries
already in the file are kept). Ratios are only ever formed between figures
measured in the same run on the same machine.
"""

from __future__ import annotations

import argparse
import json
import platform
import random
import statistics
import sys
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

import arenas
from agents import DynaQ, DynaQConfig

RESULTS = Path(__file__).resolve().parent.parent / "results" / "bench.json"

SectionFn = Callable[[bool], dict[str, Any]]
#: name -> benchmark function; other engineers add theirs with @section("name").
SECTIONS: dict[str, SectionFn] = {}


def section(name: str) -> Callable[[SectionFn], SectionFn]:
    """Register a benchmark section under ``name``."""

    def register(fn: SectionFn) -> SectionFn:
        if name in SECTIONS:
            raise ValueError(f"benchmark section {name!r} is registered twice")
        SECTIONS[name] = fn
        return fn

    return register


def median_seconds(run: Callable[[], Any], repeats: int) -> tuple[float, list[float], Any]:
    """Median wall time of ``repeats`` calls of ``run`` (plus all times and the last result)."""
    times, result = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        result = run()
        times.append(time.perf_counter() - start)
    return statistics.median(times), times, result


# ---------------------------------------------------------------------------
# reference: a straightforward dict-based Dyna-Q in pure Python
# ---------------------------------------------------------------------------
def python_dyna_q(dynamics: Any, config: DynaQConfig, seed: int) -> tuple[dict, int, int]:
    """Tabular Dyna-Q as a textbook would write it: dicts for Q and the model, ``random`` for choices.

    Same algorithm and episode rules as the compiled trainer (different random
    stream, so not the same numbers). Returns (Q, env steps, updates).
    """
    rng = random.Random(seed)
    nxt = dynamics.next_state.tolist()
    hazards = dynamics.hazard_schedule.tolist()
    goal = dynamics.goal.tolist()
    starts = dynamics.start_cells.tolist()
    last_row = len(hazards) - 1
    n_actions = len(nxt[0])
    actions = list(range(n_actions))
    q: dict[tuple[int, int], float] = {}
    model: dict[tuple[int, int], tuple[float, int, bool]] = {}
    seen: list[tuple[int, int]] = []
    alpha, gamma, eps = config.alpha, config.gamma, config.epsilon
    max_steps = min(config.max_steps, dynamics.max_steps)
    env_steps = updates = 0

    def update(s: int, a: int, r: float, s2: int, done: bool) -> None:
        target = r if done else r + gamma * max(q.get((s2, b), 0.0) for b in actions)
        old = q.get((s, a), 0.0)
        q[(s, a)] = old + alpha * (target - old)

    for _ in range(config.episodes):
        s = rng.choice(starts)
        for t in range(max_steps):
            if rng.random() < eps:
                a = rng.randrange(n_actions)
            else:
                values = [q.get((s, b), 0.0) for b in actions]
                a = values.index(max(values))
            s2 = nxt[s][a]
            r = dynamics.step_reward
            if hazards[min(t + 1, last_row)][s2]:
                r, done = r + dynamics.collision_reward, True
            elif goal[s2]:
                r, done = r + dynamics.goal_reward, True
            else:
                done = False
            update(s, a, r, s2, done)
            if (s, a) not in model:
                seen.append((s, a))
            model[(s, a)] = (r, s2, done)
            for _ in range(config.planning_steps):
                ps, pa = rng.choice(seen)
                pr, ps2, pdone = model[(ps, pa)]
                update(ps, pa, pr, ps2, pdone)
            updates += 1 + config.planning_steps
            env_steps += 1
            s = s2
            if done:
                break
    return q, env_steps, updates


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


# ---------------------------------------------------------------------------
# harness
# ---------------------------------------------------------------------------
def format_value(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.4g}" if abs(value) < 1e5 else f"{value:.3e}"
    if isinstance(value, dict):
        return ", ".join(f"{k}={format_value(v)}" for k, v in value.items())
    return str(value)


def print_table(name: str, figures: dict[str, Any]) -> None:
    width = max(len(k) for k in figures)
    print(f"\n== {name} ==")
    for key, value in figures.items():
        print(f"  {key:<{width}}  {format_value(value)}")


def write_results(new: dict[str, Any], path: Path = RESULTS) -> None:
    """Merge ``new`` sections into ``path`` (keeping the others), atomically."""
    existing: dict[str, Any] = {}
    if path.is_file():
        try:
            existing = json.loads(path.read_text())
        except json.JSONDecodeError:
            print(f"warning: {path} was not valid JSON; starting it afresh", file=sys.stderr)
    existing.update(new)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(existing, indent=2, sort_keys=True) + "\n")
    tmp.replace(path)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="shieldgame benchmarks")
    parser.add_argument("--quick", action="store_true", help="fewer repetitions")
    parser.add_argument("--section", action="append", choices=sorted(SECTIONS), help="run only these (repeatable)")
    parser.add_argument("--out", type=Path, default=RESULTS, help="results file (merged)")
    args = parser.parse_args(argv)
    machine = {"python": platform.python_version(), "machine": platform.machine(), "processor": platform.processor(),
               "numpy": np.__version__}
    results: dict[str, Any] = {}
    for name in args.section or list(SECTIONS):
        figures = SECTIONS[name](args.quick)
        figures["quick"] = args.quick
        figures["machine"] = machine
        figures["timestamp"] = time.strftime("%Y-%m-%dT%H:%M:%S")
        print_table(name, figures)
        results[name] = figures
    write_results(results, args.out)
    print(f"\nwrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
