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

from shieldgame import arenas
from shieldgame.agents import DynaQ, DynaQConfig, deployment_copy
from shieldgame.scripts.console import parser as command_parser

#: Default output file, relative to the current directory (never inside the installed package).
RESULTS = Path("results") / "bench.json"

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
# worlds for the shield benchmarks
# ---------------------------------------------------------------------------
GRID_SIDES = (8, 16, 32, 64, 128, 256)
SYNTHESIS_SIDES = (8, 16, 32, 64, 128, 256, 512)
HAZARD_FRACTION = 0.10
GATE_FRACTION = 0.01
GATE_OPEN = 3


def open_grid_text(side: int, seed: int = 0) -> str:
    """An open ``side`` x ``side`` grid map: ~10% hazards, ~1% gates closed for t < 3, S top-left, G bottom-right."""
    rng = np.random.default_rng(seed)
    u = rng.random((side, side))
    grid = np.full((side, side), ".", dtype="<U1")
    grid[u < HAZARD_FRACTION] = "X"
    grid[(u >= HAZARD_FRACTION) & (u < HAZARD_FRACTION + GATE_FRACTION)] = "D"
    if not (grid == "D").any():  # small grids: one gate, so that every grid has a time-varying S_t
        grid[side // 2, side // 2] = "D"
    grid[0, 0], grid[-1, -1] = "S", "G"
    return f"@gate_open: {GATE_OPEN}\n" + "\n".join("".join(row) for row in grid)


def open_grid(side: int, seed: int = 0) -> Any:
    return arenas.from_map(open_grid_text(side, seed), name=f"grid-{side}")


def synthetic_learner(arena: Any, seed: int = 0) -> Any:
    """A Dyna-Q learner sized for ``arena`` with seeded random Q and every pair in its model.

    Training a learner on a 256 x 256 grid is not what this benchmark is
    about; a model that knows every pair is the largest planning window the
    world can give, and random values make the verified-safe check fail often
    enough to time planning decisions.
    """
    dyn = arena.tabular_dynamics()
    learner = DynaQ.for_arena(arena, seed=seed)
    learner.q[:] = np.random.default_rng(seed).normal(size=learner.q.shape)
    model = learner.model
    nxt = np.asarray(dyn.next_state, dtype=np.int64)
    hazard = dyn.hazard_schedule[0][nxt]
    goal = dyn.goal[nxt]
    model.next_state[:] = nxt
    model.reward[:] = dyn.step_reward + np.where(hazard, dyn.collision_reward, 0.0) + np.where(goal, dyn.goal_reward, 0.0)
    model.terminal[:] = hazard | goal
    learner.training = False
    return learner


def trained_learner(name: str) -> Any:
    """Dyna-Q trained in the paper arena's training phase (Table I defaults, seed 0), deployed greedily."""
    train = arenas.make(name, phase="train")
    learner = DynaQ.for_arena(train, seed=0)
    learner.train(train, seed=0)
    learner.training = False
    return learner


def decision_cases(controller: Any, count: int, seed: int, t: int = 0) -> list[tuple[int, int]]:
    """``count`` (state, proposal) pairs: states drawn from dom(C_t), proposals uniform."""
    rng = np.random.default_rng(seed)
    dom = np.flatnonzero(controller.domain(t))
    states = rng.choice(dom, size=count)
    proposals = rng.integers(controller.n_actions, size=count)
    return [(int(s), int(a)) for s, a in zip(states, proposals)]


def split_cases(shield: Any, cases: list[tuple[int, int]], t: int, each: int) -> tuple[list, list]:
    """Up to ``each`` cases whose proposal fails the N-step check (planning) and ``each`` that pass it.

    ``verified_safe`` is deterministic and draws nothing, so asking it first
    changes none of the decisions timed afterwards.
    """
    plan, safe = [], []
    for case in cases:
        (safe if shield.verified_safe(*case, t) else plan).append(case)
    return plan[:each], safe[:each]


def _stats_ms(times: list[float]) -> dict[str, Any]:
    if not times:
        return {"n": 0, "mean_ms": None, "median_ms": None, "p90_ms": None, "max_ms": None}
    a = np.asarray(times) * 1e3
    return {"n": int(a.size), "mean_ms": float(a.mean()), "median_ms": float(np.median(a)),
            "p90_ms": float(np.percentile(a, 90)), "max_ms": float(a.max())}


def _stats_us(times: list[float]) -> dict[str, Any]:
    """:func:`_stats_ms` in microseconds (the decision-glue figures are a few to a few tens of them)."""
    return {key.replace("_ms", "_us"): (v * 1e3 if key.endswith("_ms") and v is not None else v)
            for key, v in _stats_ms(times).items()}


def time_decisions(shield: Any, cases: list[tuple[int, int]], t: int, rounds: int,
                   into: dict[str, list] | None = None, first_round: int = 0) -> dict[str, list]:
    """Time ``shield.act`` on every case, ``rounds`` times; split planning decisions from the rest.

    The shield is reseeded before each round (with the round's number), so
    every round makes the same decisions and the same planning work; its
    diagnostics say which decisions planned. Timings are appended to ``into``
    (a fresh dict by default), so rounds can be interleaved between shields.
    """
    into = {"planned": [], "fast": [], "reach_n1": []} if into is None else into
    observations = [{"observation": np.array([s, a, t], dtype=np.int64)} for s, a in cases]
    for r in range(first_round, first_round + rounds):
        shield.reset(seed=r)
        for obs in observations:
            start = time.perf_counter()
            shield.act(obs)
            dt = time.perf_counter() - start
            diag = shield.last_diagnostics
            if diag.get("planned"):
                into["planned"].append(dt)
                if r == 1:
                    into["reach_n1"].append(int(diag["reach_n1"]))
            else:
                into["fast"].append(dt)
    return into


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
    from shieldgame.agents.shields import FallbackShield, PassThroughShield, PredictiveConfig, PredictiveShield
    from shieldgame import SafetyController

    horizons = (0, 1, 2, 3, 4)
    budgets = (100, 1000, 3000) if quick else (100, 1000, 3000, 10000)
    each = 20 if quick else 40
    rounds = 3 if quick else 5
    worlds: list[tuple[str, Any, Any]] = []
    for name in ("paper-obstacle", "paper-gate"):
        arena = arenas.make(name, phase="test")
        worlds.append((f"{name}/test", arena, trained_learner(name)))
    for side in GRID_SIDES:
        arena = open_grid(side)
        worlds.append((f"grid-{side}", arena, synthetic_learner(arena)))

    configs: list[tuple[dict[str, Any], Any, list[tuple[int, int]]]] = []
    for label, arena, learner in worlds:
        controller = SafetyController.for_arena(arena)
        pool = decision_cases(controller, 2000, seed=1)
        base = {"world": label, "states": controller.n_states}
        for shield_name, shield in (("pass-through", PassThroughShield()), ("fallback", FallbackShield(controller))):
            configs.append(({**base, "shield": shield_name, "N": None, "K": None}, shield, pool[: 2 * each]))
        for n in horizons:
            probe = PredictiveShield(controller, learner, PredictiveConfig(horizon=n, seed=0))
            plan_cases, safe_cases = split_cases(probe, pool, 0, each)
            for k in budgets:
                shield = PredictiveShield(controller, learner, PredictiveConfig(horizon=n, planning_steps=k, seed=0))
                configs.append(({**base, "shield": "predictive", "N": n, "K": k}, shield, plan_cases + safe_cases))
    timings = [{"planned": [], "fast": [], "reach_n1": []} for _ in configs]
    for r in range(rounds + 1):
        for (_, shield, cases), into in zip(configs, timings):
            time_decisions(shield, cases, 0, 1, into if r else None, first_round=r)
    rows: list[dict[str, Any]] = []
    for (row, _, _), timed in zip(configs, timings):
        rows.append({
            **row, "planning": _stats_ms(timed["planned"]), "verified_safe": _stats_ms(timed["fast"]),
            "decision": _stats_ms(timed["planned"] + timed["fast"]),
            "reach_n1_mean": float(np.mean(timed["reach_n1"])) if timed["reach_n1"] else None,
        })

    reference = _reference_planning(quick)

    def planning(world: str, n: int, key: str = "mean_ms", k: int = 3000) -> float | None:
        for row in rows:
            if row["world"] == world and row["shield"] == "predictive" and row["N"] == n and row["K"] == k:
                return row["planning"][key]
        return None

    paper = ("paper-obstacle/test", "paper-gate/test")
    n2 = max(planning(w, 2) or 0.0 for w in paper)
    n4 = max(planning(w, 4) or 0.0 for w in paper)
    g8, g256 = planning("grid-8", 2), planning(f"grid-{GRID_SIDES[-1]}", 2)
    g8m, g256m = planning("grid-8", 2, "median_ms"), planning(f"grid-{GRID_SIDES[-1]}", 2, "median_ms")
    ratio = (g256 / g8) if g8 and g256 else None
    ratio_median = (g256m / g8m) if g8m and g256m else None
    targets = {
        "paper_N2_K3000_planning_mean_ms": n2, "paper_N2_target_ms": 1.0, "paper_N2_meets": n2 < 1.0,
        "paper_N4_K3000_planning_mean_ms": n4, "paper_N4_target_ms": 5.0, "paper_N4_meets": n4 < 5.0,
        "grid256_over_grid8_N2_K3000_mean": ratio,
        "grid256_over_grid8_N2_K3000_median": ratio_median,
        # judged on medians: one pre-empted decision (a 4 ms time slice) moves a small sample's mean
        "grid_ratio_target": 2.0, "grid_ratio_meets": ratio_median is not None and ratio_median < 2.0,
        "paper_table2_seconds_per_step": [0.7, 1.8],
        "speedup_vs_paper_1.8s_at_N2": 1.8 / (n2 / 1e3) if n2 else None,
    }
    return {"cases_each": each, "rounds": rounds, "t": 0, "horizons": list(horizons), "budgets": list(budgets),
            "targets": targets, "reference_mode": reference, "rows": rows}


@section("planners")
def bench_planners(quick: bool) -> dict[str, Any]:
    """The converged planner beside the paper's sampler (K = 3000): the same planning decisions, timed in turns.

    Both shields see the same cases (proposals that fail the N-step check at
    t = 0), one round each in turn, so load on the shared machine falls on
    both alike; round 0 is an untimed warm-up. Sweeps and backups per decision
    come from the converged shield's diagnostics.
    """
    from shieldgame.agents.shields import PredictiveConfig, PredictiveShield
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
            probe = PredictiveShield(controller, learner, PredictiveConfig(horizon=n, seed=0))
            cases = split_cases(probe, pool, 0, each)[0]
            shields = {
                "sampler": PredictiveShield(controller, learner, PredictiveConfig(horizon=n, seed=0)),
                "converged": PredictiveShield(controller, learner, PredictiveConfig(horizon=n, planner="converged", seed=0)),
            }
            timed = {key: {"planned": [], "fast": [], "reach_n1": []} for key in shields}
            sweeps: list[int] = []
            backups: list[int] = []
            for r in range(rounds + 1):
                for key, shield in shields.items():
                    time_decisions(shield, cases, 0, 1, timed[key] if r else None, first_round=r)
            conv = shields["converged"]
            conv.reset(seed=0)
            for s, a in cases:
                conv.act({"observation": np.array([s, a, 0], dtype=np.int64)})
                diag = conv.last_diagnostics
                if diag.get("planned"):
                    sweeps.append(int(diag["sweeps"]))
                    backups.append(int(diag["updates"]))
            sampler_ms = _stats_ms(timed["sampler"]["planned"])
            converged_ms = _stats_ms(timed["converged"]["planned"])
            speedup = (sampler_ms["median_ms"] / converged_ms["median_ms"]) if converged_ms["median_ms"] else None
            rows.append({
                "world": f"{name}/test", "N": n, "sampler_K3000": sampler_ms, "converged": converged_ms,
                "speedup_median": speedup,
                "sweeps_mean": float(np.mean(sweeps)) if sweeps else None, "sweeps_max": max(sweeps, default=None),
                "backups_mean": float(np.mean(backups)) if backups else None,
            })
    n2 = [row["speedup_median"] for row in rows if row["N"] == 2 and row["speedup_median"] is not None]
    worst = min(n2) if n2 else None
    targets = {"N2_speedup_min": worst, "N2_speedup_target": 3.0, "N2_meets": worst is not None and worst >= 3.0}
    return {"cases_each": each, "rounds": rounds, "t": 0, "targets": targets, "rows": rows}


def _reference_planning(quick: bool) -> dict[str, Any]:
    """The paper's sampling played as the game over the model (the reference mode) beside the compiled mode."""
    from shieldgame.agents.shields import PredictiveConfig, PredictiveShield
    from shieldgame import SafetyController

    arena = arenas.make("paper-obstacle", phase="test")
    learner = trained_learner("paper-obstacle")
    controller = SafetyController.for_arena(arena)
    cases = decision_cases(controller, 200, seed=1)
    out: dict[str, Any] = {"world": "paper-obstacle/test", "N": 2, "K": 3000}
    shields = {mode: PredictiveShield(controller, learner, PredictiveConfig(horizon=2, seed=0, planning=mode))
               for mode in ("compiled", "reference")}
    # the same planning decisions for both: cases whose proposal is not verified safe
    unsafe = [c for c in cases if not shields["compiled"].verified_safe(*c, 0)][: (3 if quick else 8)]
    decided = {}
    for mode, shield in shields.items():
        time_decisions(shield, unsafe[:1], 0, 1)  # warm-up
        timed = time_decisions(shield, unsafe, 0, 1)
        out[mode] = _stats_ms(timed["planned"])
        shield.reset(seed=0)
        decided[mode] = [shield.decide(s, a, 0)[0] for s, a in unsafe]
    out["same_decisions"] = decided["compiled"] == decided["reference"]
    c, r = out["compiled"]["mean_ms"], out["reference"]["mean_ms"]
    out["speedup"] = r / c if c and r else None
    return out


class _RowsOnly:
    """A learner's values through ``q_values`` only (no ``q_table``): the shield then decides step by step."""

    def __init__(self, learner: Any) -> None:
        self.inner = learner
        self.model = learner.model

    def q_values(self, states: Any) -> np.ndarray:
        return self.inner.q_values(states)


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

    from shieldgame.agents.shields import PredictiveConfig, PredictiveShield
    from shieldgame import SafetyController, planning

    each = 20 if quick else 40
    rounds = 5 if quick else 15
    arena = arenas.make("paper-obstacle", phase="test")
    learner = trained_learner("paper-obstacle")
    controller = SafetyController.for_arena(arena)
    config = PredictiveConfig(horizon=2, planning_steps=3000, seed=0)
    shields = {"one call": PredictiveShield(controller, learner, config),
               "step by step": PredictiveShield(controller, _RowsOnly(learner), config)}
    plan_cases, safe_cases = split_cases(shields["one call"], decision_cases(controller, 2000, seed=1), 0, each)
    # wall and CPU time of each call: on a loaded machine the CPU time is the steadier figure
    timed = {key: {kind: ([], []) for kind in ("planned", "fast")} for key in (*shields, "compiled work")}
    # the one compiled call a decision makes, on the shield's own arrays, drawing from a scratch generator
    successors, tables = controller.model.successors, controller.verification_tables()
    arrays = tuple(planning.model_arrays(learner.model, controller.n_states, controller.n_actions))
    workspace = planning.OneCallWorkspace(shields["one call"]._settings, config.horizon)
    workspace.use(np.random.default_rng(0))
    observations = [{"observation": np.array([s, a, 0], dtype=np.int64)} for s, a in plan_cases + safe_cases]
    load_before = os.getloadavg()[0]

    def record(into: tuple[list[float], list[float]], wall: float, cpu: int) -> None:
        into[0].append(wall)
        into[1].append(cpu / 1e9)

    for r in range(rounds + 1):
        for key, shield in shields.items():
            shield.reset(seed=r)
            for obs in observations:
                cpu, start = time.thread_time_ns(), time.perf_counter()
                shield.act(obs)
                wall, cpu = time.perf_counter() - start, time.thread_time_ns() - cpu
                if r:
                    record(timed[key]["planned" if shield.last_diagnostics["planned"] else "fast"], wall, cpu)
        for s, a in plan_cases + safe_cases:
            cpu, start = time.thread_time_ns(), time.perf_counter()
            status = planning.one_call_decision(learner.q, successors, tables.safe_actions, tables.layer_of, arrays,
                                                workspace, s, a, 0)[0]
            wall, cpu = time.perf_counter() - start, time.thread_time_ns() - cpu
            if r:
                record(timed["compiled work"]["planned" if status == planning.PLANNED else "fast"], wall, cpu)
    decided = {}
    for key, shield in shields.items():
        shield.reset(seed=0)
        decided[key] = [shield.decide(s, a, 0)[0] for s, a in plan_cases + safe_cases]
    rows = [{"path": key, "planning": _stats_us(timed[key]["planned"][0]), "verified_safe": _stats_us(timed[key]["fast"][0]),
             "planning_cpu": _stats_us(timed[key]["planned"][1]), "verified_safe_cpu": _stats_us(timed[key]["fast"][1])}
            for key in timed]
    one = rows[0]
    plan_mean_us, plan_median_us = one["planning"]["mean_us"], one["planning"]["median_us"]
    safe_median_us = one["verified_safe"]["median_us"]
    kernel_median_us = rows[2]["planning"]["median_us"]
    step_median_us = rows[1]["planning"]["median_us"]
    targets = {
        "planning_mean_us": plan_mean_us, "planning_median_us": plan_median_us, "planning_target_us": 40.0,
        "meets_planning_mean": plan_mean_us < 40.0, "meets_planning_median": plan_median_us < 40.0,
        "verified_safe_median_us": safe_median_us, "verified_safe_target_us": 5.0,
        "meets_verified_safe_median": safe_median_us < 5.0,
        "compiled_work_median_us": kernel_median_us, "glue_median_us": plan_median_us - kernel_median_us,
        "compiled_work_verified_safe_median_us": rows[2]["verified_safe"]["median_us"],
        "glue_verified_safe_median_us": safe_median_us - rows[2]["verified_safe"]["median_us"],
        "step_by_step_over_one_call_median": step_median_us / plan_median_us,
        "cpu_planning_median_us": one["planning_cpu"]["median_us"],
        "cpu_verified_safe_median_us": one["verified_safe_cpu"]["median_us"],
        "cpu_compiled_work_median_us": rows[2]["planning_cpu"]["median_us"],
    }
    return {"world": "paper-obstacle/test", "N": 2, "K": 3000, "cases_each": each, "rounds": rounds,
            "same_decisions": decided["one call"] == decided["step by step"],
            "load_average_1min": [load_before, os.getloadavg()[0]], "targets": targets,
            "rows": rows}


@section("deployment")
def bench_deployment(quick: bool) -> dict[str, Any]:
    """Whole shielded episodes in the paper's test arenas from every start cell: the per-step figure of Table II.

    The paper's "running time / time-steps" is over whole runs, verified-safe
    steps included; here: the shield's decision per step (mean, p90), the
    share of steps that planned, and the whole game cycle per step (learner,
    shield, arena, model update, records) from ``shieldgame.play``.
    """
    import shieldgame
    from shieldgame.agents.shields import PredictiveConfig, PredictiveShield
    from shieldgame import SafetyController

    horizons = (0, 1, 2) if quick else (0, 1, 2, 3, 4)
    repeats = 1 if quick else 3
    # Table II, running time / time-steps in seconds (Env.1 N=0 never reaches the goal: infinite there)
    paper = {("paper-obstacle/test", 1): 1.150, ("paper-obstacle/test", 2): 1.764,
             ("paper-gate/test", 0): 0.862, ("paper-gate/test", 1): 0.936, ("paper-gate/test", 2): 0.965}
    rows = []
    for name in ("paper-obstacle", "paper-gate"):
        arena = arenas.make(name, phase="test")
        controller = SafetyController.for_arena(arena)
        trained = trained_learner(name)
        starts = [int(s) for s in arena.start_cells]
        for n in horizons:
            shield_times: list[float] = []
            planned = steps = 0
            wall = 0.0
            for r in range(repeats + 1):  # round 0: warm-up
                learner = deployment_copy(trained)
                shield = PredictiveShield(controller, learner, PredictiveConfig(horizon=n, planning_steps=3000))
                game = shieldgame.env(arena)
                start = time.perf_counter()
                trace = shieldgame.play(game, {"learner": learner, "shield": shield}, episodes=len(starts), seed=r,
                                        starts=starts, max_cycles=200)
                elapsed = time.perf_counter() - start
                game.close()  # the next round's game takes the arena
                if r == 0:
                    continue
                wall += elapsed
                steps += len(trace)
                shield_times.extend(trace.column("shield_seconds").tolist())
                planned += int(np.nansum(trace.column("diag_planned")))
            label = f"{name}/test"
            stats = _stats_ms(shield_times)
            paper_s = paper.get((label, n))
            rows.append({"world": label, "N": n, "K": 3000, "episodes": len(starts) * repeats, "steps": steps,
                         "planned_fraction": planned / max(1, steps), "shield_mean_ms": stats["mean_ms"],
                         "shield_p90_ms": stats["p90_ms"], "cycle_mean_ms": 1e3 * wall / max(1, steps),
                         "paper_s_per_step": paper_s,
                         "paper_over_ours_cycle": (paper_s / (wall / steps)) if paper_s and steps else None})
    return {"starts": "the paper's start cells (1-3,8-10 / 3-5,9-11)", "max_cycles": 200, "repeats": repeats, "rows": rows}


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
        rows.append({"side": side, "states": side * side, "T": ctrl.horizon, "dom0": int(ctrl.domain(0).sum()),
                     "fixed_point_iterations": ctrl.fixed_point_iterations, "seconds_median": seconds,
                     "with_safe_table_seconds": table_seconds, "peak_mib": peak / 2**20})
    at256 = next(r["seconds_median"] for r in rows if r["side"] == 256)
    return {"repeats": repeats, "rows": rows, "target_256_seconds": 1.0, "seconds_256": at256, "meets_target": at256 < 1.0}


# ---------------------------------------------------------------------------
# joint controllers for several learners
# ---------------------------------------------------------------------------
#: (structure, k, side) of the multi-synthesis table
MULTI_SYNTHESIS_CASES = [("centralized", 2, 8), ("centralized", 3, 8)] + [("factored", k, 16) for k in range(2, 9)]
MULTI_SYNTHESIS_TARGETS = {"centralized_k3_8x8_seconds": 2.0, "factored_k8_16x16_seconds": 1.0}
#: where sections write their figures: beside the results file (main sets it from --out)
FIGURES_DIR = RESULTS.parent


def multi_world(side: int, k: int, seed: int = 0) -> Any:
    """A random side x side map with k start/goal pairs, a tenth of its cells hazards, one gate opening at t = 3."""
    return arenas.random_multi_map(side, side, k, seed, hazard_density=0.1, wall_density=0.05, gates=1, gate_open=3)


def plot_multi_synthesis(rows: list[dict[str, Any]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_time, ax_mem) = plt.subplots(1, 2, figsize=(10, 4))
    for structure, marker in (("centralized", "o"), ("factored", "s")):
        mine = [r for r in rows if r["structure"] == structure]
        label = f"{structure} ({mine[0]['side']}x{mine[0]['side']})"
        ax_time.plot([r["k"] for r in mine], [r["seconds_median"] for r in mine], marker=marker, label=label)
        ax_mem.plot([r["k"] for r in mine], [r["peak_mib"] for r in mine], marker=marker, label=label)
    ax_time.axhline(MULTI_SYNTHESIS_TARGETS["centralized_k3_8x8_seconds"], color="C0", ls=":", lw=1,
                    label="target centralized k=3 (2 s)")
    ax_time.axhline(MULTI_SYNTHESIS_TARGETS["factored_k8_16x16_seconds"], color="C1", ls=":", lw=1,
                    label="target factored k=8 (1 s)")
    for ax, what in ((ax_time, "synthesis time, median (s)"), (ax_mem, "peak memory during synthesis (MiB)")):
        ax.set_yscale("log")
        ax.set_xlabel("learners k")
        ax.set_ylabel(what)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("Joint controller synthesis against the number of learners")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


@section("multi-synthesis")
def bench_multi_synthesis(quick: bool) -> dict[str, Any]:
    """Centralized (k = 2, 3 on 8x8) and factored (k = 2..8 on 16x16) joint controller synthesis: time and memory."""
    import tracemalloc

    from shieldgame.joint_controller import controller_for

    repeats = 3 if quick else 7
    controller_for(multi_world(4, 2), "centralized")  # compile (or load from the cache) outside the timings
    controller_for(multi_world(4, 2), "factored")
    rows = []
    for structure, k, side in MULTI_SYNTHESIS_CASES:
        world = multi_world(side, k)
        seconds, times, ctrl = median_seconds(lambda: controller_for(world, structure), repeats)
        tracemalloc.start()
        controller_for(world, structure)
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        rows.append({"structure": structure, "k": k, "side": side, "cells": side * side, "T": ctrl.horizon,
                     "joint_states": (side * side + 1) ** k if structure == "centralized" else None,
                     "seconds_median": seconds, "seconds_min": min(times), "table_mib": ctrl.nbytes / 2**20,
                     "peak_mib": peak / 2**20})
    centralized = next(r for r in rows if (r["structure"], r["k"]) == ("centralized", 3))
    factored = next(r for r in rows if (r["structure"], r["k"]) == ("factored", 8))
    figure = FIGURES_DIR / "multi_synthesis.png"
    plot_multi_synthesis(rows, figure)
    return {
        "repeats": repeats, "rows": rows, "figure": str(figure), **MULTI_SYNTHESIS_TARGETS,
        "centralized_k3_8x8_median": centralized["seconds_median"],
        "factored_k8_16x16_median": factored["seconds_median"],
        "meets_centralized_target": centralized["seconds_median"] < MULTI_SYNTHESIS_TARGETS["centralized_k3_8x8_seconds"],
        "meets_factored_target": factored["seconds_median"] < MULTI_SYNTHESIS_TARGETS["factored_k8_16x16_seconds"],
    }


# ---------------------------------------------------------------------------
# the probabilistic controller: safety values and the δ-mask
# ---------------------------------------------------------------------------
def slippery_lake(side: int, hole_fraction: float = 0.1, seed: int = 0) -> Any:
    """A side x side slippery FrozenLake (gymnasium's own P) with holes at random cells: 3 successors per move."""
    from shieldgame.arenas.toy_text import ToyTextArena

    rng = np.random.default_rng(seed)
    cells = np.where(rng.random((side, side)) < hole_fraction, "H", "F")
    cells[0, 0], cells[-1, -1] = "S", "G"
    return ToyTextArena("FrozenLake-v1", desc=["".join(row) for row in cells], is_slippery=True)


@section("probabilistic-controller")
def bench_probabilistic_controller(quick: bool) -> dict[str, Any]:
    """value_H for a 256 x 256 slippery lake at H = 100 (target < 0.5 s) and allowed_t(s) of one state (< 2 us)."""
    from shieldgame import ProbabilisticController, SafetyModel, SafetySpec
    from shieldgame.arenas import transition_probabilities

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
        rows.append({"side": side, "states": side * side, "actions": arena.n_actions, "branching": model.branching,
                     "H": 100, "seconds_median": seconds, "cpu_seconds_median": statistics.median(cpu),
                     "unmet_states_delta_0_99": int(ctrl.unmet_states(0).sum())})
    calls = 20_000 if quick else 200_000
    states = np.random.default_rng(0).integers(ctrl.n_states, size=calls).tolist()
    batches, cpu_batches = [], []
    for _ in range(5):
        start, cpu_start = time.perf_counter(), time.process_time()
        for s in states:
            ctrl.allowed(s, 0)
        batches.append((time.perf_counter() - start) / calls)
        cpu_batches.append((time.process_time() - cpu_start) / calls)
    mask_us, mask_cpu_us = 1e6 * statistics.median(batches), 1e6 * statistics.median(cpu_batches)
    at256, cpu256 = rows[-1]["seconds_median"], rows[-1]["cpu_seconds_median"]
    # Judged on wall time and, separately, on CPU time: on the shared machine the
    # wall clock also counts the time other jobs hold the cores.
    return {"repeats": repeats, "rows": rows, "values_256_H100_seconds": at256, "values_256_H100_cpu_seconds": cpu256,
            "values_target_seconds": 0.5, "values_meets": at256 < 0.5, "values_meets_in_cpu_time": cpu256 < 0.5,
            "mask_one_state_us": mask_us, "mask_one_state_cpu_us": mask_cpu_us, "mask_target_us": 2.0,
            "mask_meets": mask_us < 2.0, "mask_meets_in_cpu_time": mask_cpu_us < 2.0, "mask_calls": calls}


# ---------------------------------------------------------------------------
# game overhead, measured like pettingzoo.test.performance_benchmark
# ---------------------------------------------------------------------------
def aec_cycles(game: Any, seconds: float, seed: int = 0) -> dict[str, float]:
    """pettingzoo.test.performance_benchmark's loop for ``seconds``: random legal moves, reset on game end.

    The same loop as PettingZoo's (a cycle is one pass over ``num_agents``
    agents, each ``last()`` then ``step``), with ``perf_counter``, a seeded
    ``random`` and a time budget of our choosing instead of its 5 s.
    """
    rng = random.Random(seed)
    cycles = turns = 0
    game.reset(seed=seed)
    start = time.perf_counter()
    while True:
        cycles += 1
        for agent in game.agent_iter(game.num_agents):
            obs, reward, termination, truncation, info = game.last()
            if termination or truncation:
                action = None
            elif isinstance(obs, dict) and "action_mask" in obs:
                action = rng.choice(np.flatnonzero(obs["action_mask"]).tolist())
            else:
                action = game.action_space(agent).sample()
            game.step(action)
            turns += 1
            if all(game.terminations.values()) or all(game.truncations.values()):
                game.reset()
        elapsed = time.perf_counter() - start
        if elapsed > seconds:
            break
    return {"cycles_per_s": cycles / elapsed, "turns_per_s": turns / elapsed}


@section("game-overhead")
def bench_game_overhead(quick: bool) -> dict[str, Any]:
    """AEC cycles/s of shieldgame.env and raw_env (paper-obstacle test) beside PettingZoo's tictactoe_v3."""
    import shieldgame
    from pettingzoo.classic import tictactoe_v3

    budget = 0.5 if quick else 2.0
    rounds = 3 if quick else 5
    makers = {
        "shieldgame.env": lambda: shieldgame.env(arenas.make("paper-obstacle", phase="test")),
        "shieldgame.raw_env": lambda: shieldgame.raw_env(arenas.make("paper-obstacle", phase="test")),
        "shieldgame.env(shared_observation)": lambda: shieldgame.env(arenas.make("paper-obstacle", phase="test"),
                                                                     shared_observation=True),
        "tictactoe_v3.env": lambda: tictactoe_v3.env(),
    }
    samples: dict[str, list[dict[str, float]]] = {name: [] for name in makers}
    for r in range(rounds):  # interleaved, so that load on the machine hits every game alike
        for name, make in makers.items():
            samples[name].append(aec_cycles(make(), budget, seed=r))
    out: dict[str, Any] = {"seconds_per_round": budget, "rounds": rounds}
    for name, runs in samples.items():
        out[name] = {key: statistics.median(run[key] for run in runs) for key in ("cycles_per_s", "turns_per_s")}
    tic = out["tictactoe_v3.env"]["cycles_per_s"]
    out["env_over_tictactoe"] = out["shieldgame.env"]["cycles_per_s"] / tic
    out["raw_over_tictactoe"] = out["shieldgame.raw_env"]["cycles_per_s"] / tic
    out["shared_over_env"] = out["shieldgame.env(shared_observation)"]["cycles_per_s"] / out["shieldgame.env"]["cycles_per_s"]
    return out


@section("pettingzoo-performance")
def bench_pettingzoo_performance(quick: bool) -> dict[str, Any]:
    """pettingzoo.test.performance_benchmark itself (its fixed 5 s loop) on the game, both observation modes.

    Its printed "turns per second" and "cycles per second" are read back; quick
    mode runs the default game only.
    """
    import contextlib
    import io
    import re

    import shieldgame
    from pettingzoo.test import performance_benchmark

    games = {"shieldgame.env": {}, "shieldgame.env(shared_observation)": {"shared_observation": True}}
    if quick:
        games = dict(list(games.items())[:1])
    out: dict[str, Any] = {"seconds_each": 5}
    for name, options in games.items():
        printed = io.StringIO()
        with contextlib.redirect_stdout(printed):
            performance_benchmark(shieldgame.env(arenas.make("paper-obstacle", phase="test"), **options))
        text = printed.getvalue()
        figures = {key: float(m.group(1)) for key in ("turns", "cycles")
                   if (m := re.search(rf"([0-9.e+]+) {key} per second", text))}
        out[name] = {"turns_per_s": figures.get("turns"), "cycles_per_s": figures.get("cycles")}
    return out


# ---------------------------------------------------------------------------
# the k-learner game
# ---------------------------------------------------------------------------
def shielded_cycles(game: Any, shields: dict[str, Any], seconds: float, seed: int = 0) -> float:
    """Mean seconds per executed cycle of an unwrapped game: uniform proposals, the shields' own answers.

    Each seat observes, then moves (a learner uniformly at random, a shield
    by its player's ``act``), as an episode loop does; resets are not timed.
    """
    rng = random.Random(seed)
    raw = game.unwrapped
    n_actions = int(raw.action_space(raw.possible_agents[0]).n)
    cycles, spent = 0, 0.0
    game.reset(seed=seed)
    while spent < seconds:
        start = time.perf_counter()
        for _ in range(1000):
            if not raw.agents:
                break
            agent = raw.agent_selection
            if raw.terminations[agent] or raw.truncations[agent]:
                raw.step(None)
                continue
            obs = raw.observe(agent)
            shield = shields.get(agent)
            before = raw.cycles
            raw.step(shield.act(obs) if shield is not None else rng.randrange(n_actions))
            cycles += raw.cycles != before
        spent += time.perf_counter() - start
        if not raw.agents or all(raw.terminations.values()) or all(raw.truncations.values()):
            game.reset(seed=rng.randrange(2**31))
    return spent / max(cycles, 1)


@section("multi-game")
def bench_multi_game(quick: bool) -> dict[str, Any]:
    """A shielded joint step, 4 learners on a random 16x16 map (factored, fallback shields, raw game), beside the two-player cycle.

    Target: the joint step within 4x of the two-player unwrapped cycle
    (paper-obstacle test, the fallback shield), measured in the same run,
    interleaved rounds, medians. Also the synthesis times of both
    controllers on that map (centralized only up to 2 learners there: its
    table grows as (S+1)^k).
    """
    import shieldgame
    from shieldgame import SafetyController
    from shieldgame.agents.multi_shields import fallback_shields
    from shieldgame.agents.shields import FallbackShield
    from shieldgame.joint_controller import FactoredController
    from shieldgame.multi_game import raw_multi_env

    budget = 0.5 if quick else 2.0
    rounds = 3 if quick else 5
    world = arenas.random_multi_map(16, 16, 4, 0, max_steps=200)
    tic = time.perf_counter()
    factored = FactoredController.for_arena(world)
    synthesis = time.perf_counter() - tic
    multi = raw_multi_env(world, controller=factored)
    multi_shields = fallback_shields(factored)
    single_arena = arenas.make("paper-obstacle", phase="test")
    single = shieldgame.raw_env(single_arena)
    single_shields = {"shield": FallbackShield(SafetyController.for_arena(single_arena))}
    shielded_cycles(multi, multi_shields, 0.1)  # first calls (compiled code, caches) outside the timing
    shielded_cycles(single, single_shields, 0.1)
    joint, two = [], []
    for r in range(rounds):
        joint.append(shielded_cycles(multi, multi_shields, budget, seed=r))
        two.append(shielded_cycles(single, single_shields, budget, seed=r))
    joint_us, two_us = 1e6 * statistics.median(joint), 1e6 * statistics.median(two)
    return {
        "world": world.name, "learners": world.n_learners, "rounds": rounds, "seconds_per_round": budget,
        "factored_synthesis_s": synthesis,
        "joint_step_us": joint_us, "two_player_cycle_us": two_us, "ratio": joint_us / two_us, "target_ratio": 4.0,
        "meets_target": joint_us / two_us <= 4.0,
    }


# ---------------------------------------------------------------------------
# the shielded Gymnasium view (third-party learners)
# ---------------------------------------------------------------------------
def view_steps(env: Any, actions: list[int]) -> tuple[float, float]:
    """Mean (wall, CPU) seconds per ``env.step`` over ``actions`` (reset on episode end, resets not timed)."""
    env.reset(seed=0)
    wall = cpu = 0.0
    step = env.step
    i, n = 0, len(actions)
    while i < n:
        tic, cpu_tic = time.perf_counter(), time.process_time()
        while i < n:
            _, _, terminated, truncated, _ = step(actions[i])
            i += 1
            if terminated or truncated:
                break
        wall += time.perf_counter() - tic
        cpu += time.process_time() - cpu_tic
        env.reset()
    return wall / n, cpu / n


@section("shielded-env")
def bench_shielded_env(quick: bool) -> dict[str, Any]:
    """ShieldedEnv.step with the fallback shield (paper-obstacle, test) and MaskablePPO's wall time in mask mode.

    The step target: under 40 us mean over 100,000 random proposals, beside
    the game's own two-call cycle on the same proposals (raw_env, the shield's
    observation, FallbackShield.act), rounds interleaved, wall and CPU time
    (CPU time is what a loaded machine distorts least). The training target:
    MaskablePPO on the shielded mask-mode view within 1.05x of the same
    training (seed, steps) on the unshielded mask-mode view: a warm-up pair,
    then pairs in alternating order, the median of the per-pair ratios. The
    view's own step in the training configuration (one-hot, mask mode),
    shielded and unshielded, says how much of a ratio the view itself explains.
    """
    import torch
    from sb3_contrib import MaskablePPO

    from shieldgame.agents import make_shielded_env

    steps = 20_000 if quick else 100_000
    rounds = 3 if quick else 5
    actions = np.random.default_rng(0).integers(5, size=steps).tolist()
    view: list[tuple[float, float]] = []
    raw: list[tuple[float, float]] = []
    for _ in range(rounds):  # interleaved, so that load on the machine hits both alike
        view.append(view_steps(make_shielded_env("paper-obstacle", "fallback", phase="test"), actions))
        raw.append(_raw_cycles(actions))
    out: dict[str, Any] = {
        "steps": steps, "rounds": rounds,
        "step_us_median": 1e6 * statistics.median(w for w, _ in view),
        "step_us_rounds": [1e6 * w for w, _ in view],
        "step_cpu_us_median": 1e6 * statistics.median(c for _, c in view),
        "raw_env_cycle_us_median": 1e6 * statistics.median(w for w, _ in raw),
        "raw_env_cycle_cpu_us_median": 1e6 * statistics.median(c for _, c in raw),
        "step_over_raw_cycle": statistics.median(v[0] / r[0] for v, r in zip(view, raw)),
        "target_step_us": 40.0,
    }
    out["meets_step_target"] = out["step_us_median"] < 40.0

    # The view as MaskablePPO drives it: what the shield adds to a training step.
    train_options = dict(phase="test", mode="mask", observation="onehot", arena_options={"max_steps": 100})
    short = actions[: steps // 4]
    per_step = {name: [] for name in ("shielded", "unshielded")}
    for _ in range(rounds):
        per_step["shielded"].append(view_steps(make_shielded_env("paper-obstacle", "fallback", **train_options), short)[0])
        per_step["unshielded"].append(view_steps(make_shielded_env("paper-obstacle", None, **train_options), short)[0])
    out["mask_view_step_us"] = {name: 1e6 * statistics.median(v) for name, v in per_step.items()}

    train_steps = 2048 if quick else 8192
    pairs = 2 if quick else 5
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        def train(shield: str | None) -> tuple[float, float]:
            env = make_shielded_env("paper-obstacle", shield, **train_options)
            model = MaskablePPO("MlpPolicy", env, n_steps=256, batch_size=64, seed=0, device="cpu")
            tic, cpu_tic = time.perf_counter(), time.process_time()
            model.learn(train_steps)
            return time.perf_counter() - tic, time.process_time() - cpu_tic

        train(None), train("fallback")  # warm-up: torch's and the policy's first calls, both views
        runs: list[dict[str | None, tuple[float, float]]] = []
        for r in range(pairs):
            order = (None, "fallback") if r % 2 == 0 else ("fallback", None)
            runs.append({shield: train(shield) for shield in order})
    finally:
        torch.set_num_threads(threads)
    wall_ratios = [run["fallback"][0] / run[None][0] for run in runs]
    cpu_ratios = [run["fallback"][1] / run[None][1] for run in runs]
    unshielded = statistics.median(run[None][0] for run in runs)
    view_extra = (out["mask_view_step_us"]["shielded"] - out["mask_view_step_us"]["unshielded"]) * 1e-6 * train_steps
    out.update({
        "maskable_ppo_steps": train_steps, "maskable_ppo_pairs": pairs,
        "maskable_ppo_unshielded_seconds": unshielded,
        "maskable_ppo_shielded_seconds": statistics.median(run["fallback"][0] for run in runs),
        "maskable_ppo_ratio": statistics.median(wall_ratios),
        "maskable_ppo_ratios": wall_ratios,
        "maskable_ppo_cpu_ratio": statistics.median(cpu_ratios),
        "maskable_ppo_step_ms_unshielded": 1e3 * unshielded / train_steps,
        # 1 + (what the shielded view's step costs beyond the unshielded one) / the unshielded training time
        "ratio_from_view_step": 1.0 + view_extra / unshielded,
        "target_ratio": 1.05,
    })
    out["meets_training_target"] = out["maskable_ppo_ratio"] <= 1.05
    return out


def _raw_cycles(actions: list[int]) -> tuple[float, float]:
    """Mean (wall, CPU) seconds per raw_env cycle (learner move, shield observation, fallback decision, shield move)."""
    import shieldgame
    from shieldgame import SafetyController
    from shieldgame.agents import FallbackShield

    arena = arenas.make("paper-obstacle", phase="test")
    shield = FallbackShield(SafetyController.for_arena(arena))
    game = shieldgame.raw_env(arena)
    game.reset(seed=0)
    tic, cpu_tic = time.perf_counter(), time.process_time()
    for a in actions:
        game.step(a)
        game.step(shield.act(game.observe("shield")))
        if game.terminations["learner"] or game.truncations["learner"]:
            game.reset()
    return (time.perf_counter() - tic) / len(actions), (time.process_time() - cpu_tic) / len(actions)


# ---------------------------------------------------------------------------
# gated worlds: a gate that opens late, on a small and a very large map
# ---------------------------------------------------------------------------
#: When the gates of the gated-world maps open, and the two map sides compared.
GATED_OPEN = 100
GATED_SIDES = (8, 1000)


def gated_grid_text(side: int, gate_open: int = GATED_OPEN, seed: int = 0) -> str:
    """A ``side`` x ``side`` map, built in code: ~10% hazards, ~1% gates (at least one) closed for t < ``gate_open``."""
    return open_grid_text(side, seed).replace(f"@gate_open: {GATE_OPEN}", f"@gate_open: {int(gate_open)}", 1)


class _RandomProposals:
    """The game's learner seat: uniformly random enabled proposals; every outcome goes to the deployed learner.

    A deployed Dyna-Q learner with random Q values proposes one fixed action
    per state and soon walks a short loop the shield never needs to plan for;
    random proposals keep the shield deciding all over the map, while the
    learner (whose Q and model the shield plans with) updates its model as in
    deployment (Algorithm 1, line 16).
    """

    def __init__(self, learner: Any, seed: int) -> None:
        from shieldgame.agents import RandomAgent

        self.learner = learner
        self.proposer = RandomAgent(learner.n_actions, seed=seed)

    def reset(self, *, seed: int | None = None) -> None:
        self.proposer.reset(seed=seed)
        self.learner.reset(seed=seed)

    def act(self, observation: Any) -> int:
        return self.proposer.act(observation)

    def observe(self, outcome: Any) -> None:
        self.learner.observe(outcome)


def _rss_bytes(field: str = "VmRSS") -> int | None:
    """This process's resident memory (``VmRSS``) or its peak since the last reset (``VmHWM``), Linux only."""
    try:
        with open("/proc/self/status") as status:
            for line in status:
                if line.startswith(field + ":"):
                    return int(line.split()[1]) * 1024
    except OSError:
        return None
    return None


def _reset_peak_rss() -> bool:
    """Restart the kernel's peak-RSS count (``VmHWM``) from the current RSS; False where it cannot."""
    try:
        with open("/proc/self/clear_refs", "w") as refs:
            refs.write("5")
        return True
    except OSError:
        return False


@section("gated-world")
def bench_gated_world(quick: bool) -> dict[str, Any]:
    """Planning decisions and memory in a world whose gates open at T = 100: 8 x 8 against 1000 x 1000.

    Each world is played in the shield game (``shieldgame.play``) with the
    predictive shield (N = 2, K = 3000) planning with a deployed Dyna-Q
    learner whose model knows every pair and whose Q is random, and
    uniformly random proposals in the learner's seat (see
    :class:`_RandomProposals`), so proposals often fail the N-step check and
    the shield plans. Episodes last the arenas' 1,000
    steps, so every episode's times cross T. The two worlds are played in
    turns, 1,000 steps at a time, so a change of load on the machine falls
    on both alike. The decision figures are the shield's decision seconds
    of the steps where it planned.

    Memory is the large world's resident set: after its first step, and the
    peak over all its steps (the kernel's high-water mark, restarted after
    the first step, so the world's construction does not count).

    Targets: the large map's median planning decision within 2x of the small
    map's, and the peak memory within 1.2x of the memory after the first step.
    """
    import shieldgame
    from shieldgame import SafetyController
    from shieldgame.agents.shields import PredictiveConfig, PredictiveShield

    total_steps = 10_000
    chunk = 1_000
    worlds = []
    for side in GATED_SIDES:
        tic = time.perf_counter()
        arena = arenas.from_map(gated_grid_text(side), name=f"gated-{side}")
        controller = SafetyController.for_arena(arena)
        learner = synthetic_learner(arena)
        shield = PredictiveShield(controller, learner, PredictiveConfig(horizon=2, planning_steps=3000, seed=0))
        game = shieldgame.raw_env(arena, controller=controller)
        worlds.append({
            "side": side, "game": game, "learner": _RandomProposals(learner, seed=0), "shield": shield,
            "planned": [], "steps": 0,
            "setup_seconds": time.perf_counter() - tic, "layers": controller.n_layers, "T": controller.horizon,
            "rss_first_step": None, "rss_peak_sampled": 0, "chunks": 0, "max_t": 0,
        })
    big = worlds[-1]
    peak_reset = False

    def hook_for(world: dict[str, Any], stop_at: int) -> Callable[[Any, Any], bool]:
        def on_step(record: Any, outcome: Any) -> bool:
            nonlocal peak_reset
            world["steps"] += 1
            world["max_t"] = max(world["max_t"], int(record.t))
            if record.diagnostics.get("planned"):
                world["planned"].append(float(record.shield_seconds))
            if world is big:
                rss = _rss_bytes()
                if world["rss_first_step"] is None:
                    world["rss_first_step"] = rss
                    peak_reset = _reset_peak_rss()
                if rss is not None:
                    world["rss_peak_sampled"] = max(world["rss_peak_sampled"], rss)
            return world["steps"] >= stop_at
        return on_step

    while any(w["steps"] < total_steps for w in worlds):
        for world in worlds:
            if world["steps"] >= total_steps:
                continue
            stop_at = min(total_steps, world["steps"] + chunk)
            shieldgame.play(world["game"], {"learner": world["learner"], "shield": world["shield"]},
                            episodes=None, seed=world["chunks"], on_step=hook_for(world, stop_at), keep_trace=False)
            world["chunks"] += 1
    rss_peak = _rss_bytes("VmHWM") if peak_reset else None
    if rss_peak is None or big["rss_peak_sampled"] > rss_peak:
        rss_peak = big["rss_peak_sampled"] or None

    rows = []
    for world in worlds:
        rows.append({
            "side": world["side"], "states": world["side"] ** 2, "T": world["T"], "controller_layers": world["layers"],
            "setup_seconds": world["setup_seconds"], "steps": world["steps"], "max_t": world["max_t"],
            "planning": _stats_ms(world["planned"]),
        })
    small_ms, big_ms = rows[0]["planning"]["median_ms"], rows[-1]["planning"]["median_ms"]
    ratio = big_ms / small_ms if small_ms and big_ms else None
    first = big["rss_first_step"]
    memory_ratio = rss_peak / first if rss_peak and first else None
    targets = {
        f"planning_median_ms_{GATED_SIDES[0]}": small_ms, f"planning_median_ms_{GATED_SIDES[-1]}": big_ms,
        "decision_ratio": ratio, "decision_ratio_target": 2.0,
        "meets_decision_target": ratio is not None and ratio <= 2.0,
        "rss_after_first_step_mib": first / 2**20 if first else None,
        "rss_peak_mib": rss_peak / 2**20 if rss_peak else None,
        "peak_measured_by": "VmHWM" if peak_reset else "VmRSS sampled after every step",
        "memory_ratio": memory_ratio, "memory_ratio_target": 1.2,
        "meets_memory_target": memory_ratio is not None and memory_ratio <= 1.2,
    }
    return {"N": 2, "K": 3000, "gate_open": GATED_OPEN, "steps_each": total_steps, "chunk": chunk,
            "targets": targets, "rows": rows}


# ---------------------------------------------------------------------------
# harness
# ---------------------------------------------------------------------------
def format_value(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.4g}" if abs(value) < 1e5 else f"{value:.3e}"
    if isinstance(value, dict):
        return ", ".join(f"{k}={format_value(v)}" for k, v in value.items())
    return str(value)


#: section -> the columns of its ``rows`` table on stdout: (header, dotted key into a row).
ROW_COLUMNS: dict[str, list[tuple[str, str]]] = {
    "shield-latency": [
        ("world", "world"), ("S", "states"), ("shield", "shield"), ("N", "N"), ("K", "K"),
        ("|R(N+1)|", "reach_n1_mean"), ("n plan", "planning.n"),
        ("plan mean ms", "planning.mean_ms"), ("plan med", "planning.median_ms"), ("plan p90", "planning.p90_ms"),
        ("n safe", "verified_safe.n"), ("safe mean ms", "verified_safe.mean_ms"), ("safe med", "verified_safe.median_ms"),
        ("safe p90", "verified_safe.p90_ms"), ("all med ms", "decision.median_ms"), ("all p90", "decision.p90_ms"),
    ],
    "multi-synthesis": [
        ("structure", "structure"), ("k", "k"), ("grid", "side"), ("T", "T"), ("joint states", "joint_states"),
        ("median s", "seconds_median"), ("min s", "seconds_min"), ("tables MiB", "table_mib"),
        ("peak MiB", "peak_mib"),
    ],
    "decision-glue": [
        ("path", "path"), ("n plan", "planning.n"), ("plan mean us", "planning.mean_us"),
        ("plan med", "planning.median_us"), ("plan p90", "planning.p90_us"), ("n safe", "verified_safe.n"),
        ("safe med us", "verified_safe.median_us"), ("safe p90", "verified_safe.p90_us"),
        ("cpu plan med", "planning_cpu.median_us"), ("cpu safe med", "verified_safe_cpu.median_us"),
    ],
    "planners": [
        ("world", "world"), ("N", "N"), ("n", "converged.n"), ("sampler med ms", "sampler_K3000.median_ms"),
        ("converged med ms", "converged.median_ms"), ("speed-up", "speedup_median"),
        ("sweeps mean", "sweeps_mean"), ("sweeps max", "sweeps_max"), ("backups mean", "backups_mean"),
    ],
}


def _lookup(row: dict[str, Any], dotted: str) -> Any:
    value: Any = row
    for part in dotted.split("."):
        value = value.get(part) if isinstance(value, dict) else None
    return value


def print_rows(name: str, rows: list[dict[str, Any]]) -> None:
    columns = ROW_COLUMNS.get(name) or [(key, key) for key in rows[0]]
    cells = [[("-" if v is None else format_value(v)) for v in (_lookup(row, key) for _, key in columns)] for row in rows]
    widths = [max(len(header), *(len(c[i]) for c in cells)) for i, (header, _) in enumerate(columns)]
    print("  " + "  ".join(h.rjust(w) for (h, _), w in zip(columns, widths)))
    for c in cells:
        print("  " + "  ".join(v.rjust(w) for v, w in zip(c, widths)))


def print_table(name: str, figures: dict[str, Any]) -> None:
    width = max(len(k) for k in figures)
    print(f"\n== {name} ==")
    for key, value in figures.items():
        if key == "rows" and isinstance(value, list) and value:
            continue
        print(f"  {key:<{width}}  {format_value(value)}")
    rows = figures.get("rows")
    if isinstance(rows, list) and rows:
        print_rows(name, rows)


def read_results(path: Path) -> dict[str, Any]:
    """The sections already in ``path`` ({} if there is no file); ValueError naming the file if it is not ours.

    A file listed in a result-set manifest must still match it (see
    :mod:`shieldgame.scripts.resultset`).
    """
    from shieldgame.scripts.resultset import check_output

    if not path.is_file():
        return {}
    check_output(path)
    try:
        existing = json.loads(path.read_bytes().decode("utf-8"))
    except UnicodeDecodeError as err:
        raise ValueError(f"{path} is not UTF-8 text ({err.reason} at byte {err.start}); not a benchmark results file") from None
    except (ValueError, RecursionError) as err:
        raise ValueError(f"{path} is not valid JSON ({err}); not a benchmark results file") from None
    if not isinstance(existing, dict):
        raise ValueError(f"{path} holds a JSON {type(existing).__name__}, expected an object of benchmark sections")
    return existing


def results_set(path: Path, argv: list[str]) -> Any:
    """The results file as a result set of its own (``<stem>.manifest.json`` beside it)."""
    from shieldgame.scripts.resultset import ResultSet

    return ResultSet(path.parent, path.stem, command=" ".join(["shieldgame bench", *argv]),
                     options={"argv": argv}, files=[path.name])


def write_results(new: dict[str, Any], path: Path = RESULTS, argv: list[str] | None = None) -> None:
    """Merge ``new`` sections into ``path`` (keeping the others), with its manifest written last."""
    existing = read_results(path)
    existing.update(new)
    with results_set(path, list(argv or [])) as results:
        results.prepare()
        results.add(path.name, (json.dumps(existing, indent=2, sort_keys=True) + "\n").encode())
        results.commit()


@section("sweep")
def bench_sweep(quick: bool) -> dict[str, Any]:
    """The sweep engine against the reproduction's own loops, Ray against the local pool (scripts/sweep_bench.py)."""
    from shieldgame.scripts.sweep_bench import measure

    return measure(quick)


def main(argv: list[str] | None = None) -> int:
    from shieldgame.scripts.resultset import ResultSetError, check_target

    argv = list(sys.argv[1:] if argv is None else argv)
    parser = command_parser("bench", __doc__)
    parser.add_argument("--quick", action="store_true", help="fewer repetitions")
    parser.add_argument("--section", action="append", choices=sorted(SECTIONS), help="run only these (repeatable)")
    parser.add_argument("--out", type=Path, default=RESULTS,
                        help="results file, merged with the sections already in it (default: %(default)s)")
    args = parser.parse_args(argv)
    if args.out.is_dir():  # fail before the (minutes of) measuring, not at the write
        parser.error(f"--out {str(args.out)!r} is a directory; expected a results file")
    try:
        check_target(args.out)  # a device, FIFO or link is refused before it is read (a FIFO would block)
        read_results(args.out)  # the sections to keep must be readable now, not after the run
        results_set(args.out, argv).prepare()
    except (ResultSetError, ValueError) as err:
        parser.error(f"--out {str(args.out)!r}: {err}")
    global FIGURES_DIR
    FIGURES_DIR = args.out.parent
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
    write_results(results, args.out, argv)
    print(f"\nwrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
