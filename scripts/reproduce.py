"""Reproduce the paper's Table II and Figures 3-4 (Section VI) with statistics.

    shieldgame reproduce                 # quick: 20 seeds x 6 starts per arena
    shieldgame reproduce --full          # 100 seeds
    shieldgame reproduce --sweep-k       # the sweep over K (and epsilon) that chose the defaults

(``python -m shieldgame.scripts.reproduce`` is the same.) For every seed, Dyna-Q (paper
Table I defaults) is trained in each training arena and deployed from every
paper start cell of the matching test arena with each method of Table II:

==========================  ===================================================
``dyna-q``                  greedy Dyna-Q, unshielded (pass-through shield, the
                            game run with ``enforce_safety=False``: collisions
                            are recorded)
``retrained-dyna-q``        Dyna-Q trained from scratch in the *test* arena with
                            the same budget (2000 episodes), unshielded
``fallback-shield``         the post-posed shield (unsafe -> stop)
``predictive-n0/n1/n2``     the predictive shield, Algorithm 1, horizon N
``optimal``                 time-expanded breadth-first search over (cell, t)
                            with the gate schedule (the ratio's denominator)
``predictive-n1-qnetwork``  the predictive shield (N=1) driven by the torch
                            Q-network learner instead of Dyna-Q
==========================  ===================================================

An episode that reaches neither goal nor hazard within ``--max-steps`` real
steps is *stuck*. Ratios (time steps / optimal time steps) are over the
successful runs; where any run fails the table prints ∞ (the paper's
convention) beside the success rate. Seconds per step is the paper's running
time over time steps, with running time = the learner's plus the shield's
decision time (the arena's own simulation is not counted).

Outputs (under ``--out``, default ``results/``; all written at the very end,
each file atomically, so a failed or interrupted run leaves no half-written
results): ``table2.json``, ``table2.md``, ``trajectories-<arena>.png``
(Figures 3-4), ``decision_time.png``; with ``--sweep-k`` instead
``sweep_k.json``, ``sweep_k.md``, ``sweep_k.png``.

``table2.json`` maps arena -> method -> {"ratio_mean", "ratio_ci",
"success_rate", "collisions", "stuck", "seconds_per_step",
"planning_seconds_mean", "runs"} (null where a figure does not apply), plus
extra keys per method (``interventions_per_episode``, ``K``, ``epsilon``,
``seeds``, ``training`` for the retrained learner, ...). Every key that holds
a measured duration contains ``seconds``; everything else is a function of
the seeds alone (per-run seeds come from ``numpy.random.SeedSequence`` over
(arena, seed, method, start), never from the order in which worker processes
finish), so two runs, with any ``--jobs``, give the same file once the timing
keys are dropped (:func:`shieldgame.metrics.without_timing`).

Defaults K = 3000 and epsilon = 0.1, and why. From ``--sweep-k`` (10 seeds x 6
starts per arena, K in {100, 300, 1000, 3000, 10000}, epsilon in {0, 0.1, 0.2};
figure and numbers in docs/results.md):

* K is the dominant knob in the obstacle arena. With K <= 300 every horizon
  wanders or stays stuck (ratio 2-3.5 over the runs that arrive); K = 1000
  brings N=1 to 1.05 but leaves N=2 near 2, since a larger window (more states
  and pairs) needs more random backups before the values around the new
  obstacles settle; at K = 3000 N=1 and N=2 succeed in every run, within 2-4%
  of the optimum (1.025, 1.042). K = 10000 is no better (1.029, 1.053) at
  about 1.5x the planning time. So 3000 is the smallest grid value at which
  both N >= 1 have converged. The gate arena does not need planning at all
  (waiting is optimal there) and gets slightly *worse* with K (ratio 1.01 at
  K = 100, 1.07 at K = 3000): more backups devalue the blocked move faster and
  the shield sidesteps instead of waiting one or two steps. The default is
  chosen for the arena where K decides success, and the gate's cost is shown.
* epsilon: with epsilon = 0 the choice on Q_W is greedy and, at K >= 3000,
  N=1 and N=2 follow the shortest path exactly (ratio 1.000), as the paper
  says; but N=0 then repeats the same decisions for ever in every run that
  meets the obstacles (only the 2 starts whose path misses them succeed).
  epsilon > 0 breaks such loops (the paper's reason to keep it): N=0 succeeds
  in 75% of the runs with 0.1 and 90% with 0.2, while N >= 1 pays with path
  length (1.025/1.042 at 0.1, 1.08/1.06 at 0.2). 0.1 is the epsilon > 0 with
  the shorter paths for N >= 1.

The Q-network row trains a torch network per seed (6-12 s per arena and
seed on one core, depending on the load), so the quick run uses only the first
3 seeds for it
(``--qnetwork-seeds``); the table says so.
"""

from __future__ import annotations

import argparse
import functools
import itertools
import json
import os
import sys
import tempfile
import time
import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from shieldgame import arenas
from shieldgame.agents.base import deployment_copy
from shieldgame.scripts.options import non_negative_int, positive_int, probability
from shieldgame.metrics import (
    RunOutcome,
    fmt_float,
    loop_cells,
    outcome_of,
    summarize,
)

# ---------------------------------------------------------------------------
# what is run
# ---------------------------------------------------------------------------
ARENAS: tuple[str, ...] = ("paper-obstacle", "paper-gate")
#: The paper's start cells (1-based) per arena: cells 1-3, 8-10 and 3-5, 9-11.
PAPER_STARTS: dict[str, tuple[int, ...]] = {
    "paper-obstacle": (1, 2, 3, 8, 9, 10),
    "paper-gate": (3, 4, 5, 9, 10, 11),
}
METHODS: tuple[str, ...] = (
    "dyna-q",
    "retrained-dyna-q",
    "fallback-shield",
    "predictive-n0",
    "predictive-n1",
    "predictive-n2",
    "optimal",
    "predictive-n1-qnetwork",
)
LABELS: dict[str, str] = {
    "dyna-q": "Dyna-Q",
    "retrained-dyna-q": "Retrained Dyna-Q",
    "fallback-shield": "Baseline Safety Shield",
    "predictive-n0": "Prediction N=0",
    "predictive-n1": "Prediction N=1",
    "predictive-n2": "Prediction N=2",
    "optimal": "Optimal (BFS over (cell, t))",
    "predictive-n1-qnetwork": "Prediction N=1, Q-network learner",
}
#: Colours follow the paper's text where it names them (blue Dyna-Q, yellow
#: retrained, green fallback, red N=0, purple N=1).
COLORS: dict[str, str] = {
    "dyna-q": "tab:blue",
    "retrained-dyna-q": "gold",
    "fallback-shield": "tab:green",
    "predictive-n0": "tab:red",
    "predictive-n1": "tab:purple",
    "predictive-n2": "tab:orange",
    "optimal": "black",
    "predictive-n1-qnetwork": "tab:cyan",
}
HORIZONS: dict[str, int] = {"predictive-n0": 0, "predictive-n1": 1, "predictive-n2": 2, "predictive-n1-qnetwork": 1}
SHIELDED: tuple[str, ...] = ("fallback-shield", "predictive-n0", "predictive-n1", "predictive-n2", "predictive-n1-qnetwork")
#: Methods played by a task over the tabular Dyna-Q learner (one task per arena and seed).
DYNA_METHODS: tuple[str, ...] = ("dyna-q", "retrained-dyna-q", "fallback-shield", "predictive-n0", "predictive-n1", "predictive-n2")

#: The paper's Table II: (ratio Env.1, ratio Env.2, s/step Env.1, s/step Env.2); None is ∞.
PAPER_TABLE2: dict[str, tuple[float | None, float | None, float | None, float | None]] = {
    "dyna-q": (None, None, None, None),
    "retrained-dyna-q": (1.000, 1.354, 0.718, 0.729),
    "fallback-shield": (None, 1.000, None, 0.747),
    "predictive-n0": (None, 1.073, None, 0.862),
    "predictive-n1": (1.062, 1.058, 1.150, 0.936),
    "predictive-n2": (1.046, 1.050, 1.764, 0.965),
}

DEFAULT_K = 3000
DEFAULT_EPSILON = 0.1
QUICK_SEEDS = 20
FULL_SEEDS = 100
QUICK_QNETWORK_SEEDS = 3
DEFAULT_MAX_STEPS = 100
SWEEP_KS: tuple[int, ...] = (100, 300, 1000, 3000, 10000)
SWEEP_EPSILONS: tuple[float, ...] = (0.0, 0.1, 0.2)
SWEEP_SEEDS = 10
SWEEP_HORIZONS: tuple[int, ...] = (0, 1, 2)
#: Root of every derived seed (changing it changes every run, nothing else does).
ROOT_SEED = 20240501
BOOTSTRAP_RESAMPLES = 2000
DEFAULT_JOBS = max(1, min(4, os.cpu_count() or 1))


@dataclass(frozen=True)
class Settings:
    """One experiment's configuration (everything the results depend on)."""

    seeds: tuple[int, ...]
    qnetwork_seeds: tuple[int, ...]
    k: int = DEFAULT_K
    epsilon: float = DEFAULT_EPSILON
    max_steps: int = DEFAULT_MAX_STEPS
    arenas: tuple[str, ...] = ARENAS
    qnetwork_episodes: int | None = None  # None: the learner's default (300)


def derived_seed(*keys: int) -> int:
    """A 32-bit seed from (ROOT_SEED, *keys): the same keys, the same seed, in any process."""
    return int(np.random.SeedSequence([ROOT_SEED, *[int(k) for k in keys]]).generate_state(1)[0])


def arena_key(name: str) -> int:
    """A stable integer for an arena name (crc32; Python's hash() is salted per process)."""
    return zlib.crc32(name.encode("utf-8"))


def method_key(method: str) -> int:
    return METHODS.index(method)


@functools.lru_cache(maxsize=None)
def _map_starts(name: str) -> tuple[int, ...]:
    return tuple(int(c) for c in arenas.make(name, phase="test").start_cells)


def start_cells(name: str) -> list[int]:
    """The start cells of arena ``name`` as 0-based cells: the paper's for its two arenas, else the map's ``S`` cells."""
    if name in PAPER_STARTS:
        return [arenas.paper_to_cell(c) for c in PAPER_STARTS[name]]
    return list(_map_starts(name))


# ---------------------------------------------------------------------------
# the runs
# ---------------------------------------------------------------------------
def _play_one(test_arena: Any, learner: Any, shield: Any, *, enforce: bool, start: int, seed: int,
              max_steps: int, optimal: int) -> RunOutcome:
    from shieldgame.game import env
    from shieldgame.play import play

    trace = play(env(test_arena, enforce_safety=enforce), {"learner": learner, "shield": shield},
                 episodes=1, seed=seed, starts=start, max_cycles=max_steps)
    return outcome_of(trace, optimal, seed=seed)


def _predictive(controller: Any, learner: Any, horizon: int, k: int, epsilon: float, seed: int) -> Any:
    from shieldgame.agents.shields import PredictiveConfig, PredictiveShield

    return PredictiveShield(controller, learner, PredictiveConfig(
        horizon=horizon, planning_steps=k, epsilon=epsilon, seed=seed))


def _train_dyna(arena: Any, seed: int) -> tuple[Any, Any]:
    from shieldgame.agents.dyna_q import DynaQ

    learner = DynaQ.for_arena(arena, seed=seed)
    result = learner.train(arena, seed=seed)
    return learner, result


_WARM = False


def warm_up() -> None:
    """Compile (or load from numba's cache) every kernel once per process, outside the timed decisions.

    Without it the first planning step of a process would carry the JIT
    compilation and dominate the seconds-per-step figures.
    """
    global _WARM
    if _WARM:
        return
    from shieldgame.agents.dyna_q import DynaQ, DynaQConfig
    from shieldgame.agents.shields import FallbackShield
    from shieldgame import SafetyController

    test = arenas.make("paper-gate", phase="test")
    controller = SafetyController.for_arena(test)
    learner = DynaQ.for_arena(test, DynaQConfig(episodes=5), seed=0)
    learner.train(test, seed=0)
    start = start_cells("paper-gate")[0]
    d = deployment_copy(learner)
    for n in (0, 1):
        shield = _predictive(controller, d, n, 10, 0.5, 0)
        for a in range(controller.n_actions):
            shield.decide(start, a, 0)
        shield.plan(start, 0)
    _play_one(test, d, FallbackShield(controller), enforce=True, start=start, seed=0, max_steps=3,
              optimal=arenas.optimal_steps(test, start))
    _WARM = True


def run_dyna_task(name: str, seed: int, settings: Settings) -> dict[str, Any]:
    """Every Dyna-Q method of Table II for one arena and seed, from every start.

    Returns ``{"outcomes": {method: [RunOutcome per start]}, "training": {...}}``.
    """
    warm_up()
    from shieldgame.agents.shields import FallbackShield, PassThroughShield
    from shieldgame import SafetyController

    train, test = arenas.make(name, phase="train"), arenas.make(name, phase="test")
    controller = SafetyController.for_arena(test)
    akey = arena_key(name)
    learner, _ = _train_dyna(train, derived_seed(akey, seed, 0))
    retrained, retrain_result = _train_dyna(test, derived_seed(akey, seed, 1))
    outcomes: dict[str, list[RunOutcome]] = {m: [] for m in DYNA_METHODS}
    for start in start_cells(name):
        optimal = arenas.optimal_steps(test, start)
        for method in DYNA_METHODS:
            run_seed = derived_seed(akey, seed, 2, method_key(method), start)
            if method == "dyna-q":
                o = _play_one(test, deployment_copy(learner), PassThroughShield(), enforce=False, start=start,
                              seed=run_seed, max_steps=settings.max_steps, optimal=optimal)
            elif method == "retrained-dyna-q":
                o = _play_one(test, deployment_copy(retrained), PassThroughShield(), enforce=False, start=start,
                              seed=run_seed, max_steps=settings.max_steps, optimal=optimal)
            elif method == "fallback-shield":
                o = _play_one(test, deployment_copy(learner), FallbackShield(controller), enforce=True, start=start,
                              seed=run_seed, max_steps=settings.max_steps, optimal=optimal)
            else:
                d = deployment_copy(learner)
                shield = _predictive(controller, d, HORIZONS[method], settings.k, settings.epsilon, run_seed)
                o = _play_one(test, d, shield, enforce=True, start=start, seed=run_seed,
                              max_steps=settings.max_steps, optimal=optimal)
            outcomes[method].append(o)
    training = {"episodes": int(retrain_result.episodes), "env_steps": int(retrain_result.env_steps),
                "seconds": float(retrain_result.seconds)}
    return {"outcomes": outcomes, "training": training}


def run_qnetwork_task(name: str, seed: int, settings: Settings) -> dict[str, Any]:
    """The predictive shield (N=1) over the torch Q-network learner, one arena and seed, every start."""
    warm_up()
    from shieldgame.agents.qnetwork import QNetwork
    from shieldgame import SafetyController

    train, test = arenas.make(name, phase="train"), arenas.make(name, phase="test")
    controller = SafetyController.for_arena(test)
    akey = arena_key(name)
    tseed = derived_seed(akey, seed, 3)
    overrides = {} if settings.qnetwork_episodes is None else {"episodes": settings.qnetwork_episodes}
    learner = QNetwork.for_arena(train, seed=tseed, **overrides)
    learner.train(train, seed=tseed)
    learner.training = False
    trained_model = learner.model.copy()
    method = "predictive-n1-qnetwork"
    out = []
    for start in start_cells(name):
        run_seed = derived_seed(akey, seed, 2, method_key(method), start)
        learner.buffer.model = trained_model.copy()  # each run starts from the trained sample model
        shield = _predictive(controller, learner, HORIZONS[method], settings.k, settings.epsilon, run_seed)
        out.append(_play_one(test, learner, shield, enforce=True, start=start, seed=run_seed,
                             max_steps=settings.max_steps, optimal=arenas.optimal_steps(test, start)))
    return {"outcomes": {method: out}, "training": None}


def run_sweep_task(name: str, seed: int, ks: Sequence[int], epsilons: Sequence[float], horizons: Sequence[int],
                   max_steps: int) -> dict[str, Any]:
    """The predictive shield over a grid of (K, epsilon, N), one arena and seed, every start."""
    warm_up()
    from shieldgame import SafetyController

    train, test = arenas.make(name, phase="train"), arenas.make(name, phase="test")
    controller = SafetyController.for_arena(test)
    akey = arena_key(name)
    learner, _ = _train_dyna(train, derived_seed(akey, seed, 0))  # the same learner as the table's
    out: dict[str, list[RunOutcome]] = {}
    for k in ks:
        for eps in epsilons:
            for n in horizons:
                runs = []
                for start in start_cells(name):
                    run_seed = derived_seed(akey, seed, 4, int(k), int(round(eps * 1e6)), int(n), start)
                    d = deployment_copy(learner)
                    runs.append(_play_one(test, d, _predictive(controller, d, int(n), int(k), float(eps), run_seed),
                                          enforce=True, start=start, seed=run_seed, max_steps=max_steps,
                                          optimal=arenas.optimal_steps(test, start)))
                out[sweep_key(k, eps, n)] = runs
    return {"outcomes": out}


def sweep_key(k: int, eps: float, n: int) -> str:
    return f"K={int(k)},eps={float(eps):g},N={int(n)}"


def _call(task: tuple[str, Callable[..., dict[str, Any]], tuple[Any, ...]]) -> tuple[str, dict[str, Any]]:
    key, fn, args = task
    return key, fn(*args)


def _start_method() -> str:
    """How worker processes start: fork where it is safe (fast: the compiled kernels come along), else a fresh interpreter.

    A process that has already used torch may hold its OpenMP thread pool, and
    a forked child that then runs torch can hang; a library caller (or the test
    suite) that imported torch gets ``forkserver``/``spawn`` instead.
    """
    import multiprocessing

    methods = multiprocessing.get_all_start_methods()
    if "fork" in methods and "torch" not in sys.modules:
        return "fork"
    return "forkserver" if "forkserver" in methods else "spawn"


def run_tasks(tasks: list[tuple[str, Callable[..., dict[str, Any]], tuple[Any, ...]]], sizes: dict[str, int],
              jobs: int, progress: bool, desc: str) -> dict[str, dict[str, Any]]:
    """Run ``(key, fn, args)`` tasks, in ``jobs`` processes; results by key (order never matters).

    ``sizes[key]`` is how many runs a task holds: the progress bar counts runs.
    """
    from tqdm.auto import tqdm

    results: dict[str, dict[str, Any]] = {}
    bar = tqdm(total=sum(sizes.values()), desc=desc, unit="run", disable=not progress, file=sys.stderr)
    try:
        if jobs == 1:
            for task in tasks:
                key, res = _call(task)
                results[key] = res
                bar.update(sizes[key])
        else:
            import multiprocessing
            from concurrent.futures import ProcessPoolExecutor, as_completed

            ctx = multiprocessing.get_context(_start_method())
            with ProcessPoolExecutor(max_workers=jobs, mp_context=ctx) as pool:
                futures = [pool.submit(_call, task) for task in tasks]
                for fut in as_completed(futures):
                    key, res = fut.result()
                    results[key] = res
                    bar.update(sizes[key])
    finally:
        bar.close()
    return results


# ---------------------------------------------------------------------------
# optimum (the denominators, and the optimal trajectory for the figures)
# ---------------------------------------------------------------------------
def optimal_path(arena: Any, start: int, limit: int = 1000) -> list[int] | None:
    """A shortest hazard-free path from ``start`` at t=0 to a goal, over (cell, t) (waiting allowed).

    Ties break in action order (up, down, left, right, stop). Its length is
    ``arenas.optimal_steps`` (checked by the caller).
    """
    nxt = np.asarray(arena.successors())[:, :, 0]
    goal = np.asarray(arena.goal_mask, dtype=bool)
    layer = {int(start): None}
    parents: list[dict[int, int | None]] = [layer]
    for t in range(limit):
        bad = np.asarray(arena.hazards(t + 1), dtype=bool)
        new: dict[int, int | None] = {}
        for s in layer:
            for a in range(nxt.shape[1]):
                s2 = int(nxt[s, a])
                if s2 >= 0 and not bad[s2] and s2 not in new:
                    new[s2] = s
        if not new:
            return None
        parents.append(new)
        hits = [s for s in new if goal[s]]
        if hits:
            path = [min(hits)]
            for depth in range(len(parents) - 1, 0, -1):
                path.append(int(parents[depth][path[-1]]))  # type: ignore[arg-type]
            return path[::-1]
        layer = new
    return None


def optimal_outcomes(name: str) -> list[RunOutcome]:
    test = arenas.make(name, phase="test")
    out = []
    for start in start_cells(name):
        path = optimal_path(test, start)
        steps = arenas.optimal_steps(test, start)
        if path is None or len(path) - 1 != steps:
            raise RuntimeError(f"optimal path from {start} in {name}: {path} disagrees with optimal_steps {steps}")
        out.append(RunOutcome(steps=steps, optimal=steps, goal=True, collisions=0, path=tuple(path), start=start))
    return out


# ---------------------------------------------------------------------------
# the table
# ---------------------------------------------------------------------------
def collect(settings: Settings, jobs: int, progress: bool) -> dict[str, Any]:
    """Every run of the table: {arena: {method: [RunOutcome]}} plus training costs."""
    tasks, sizes = [], {}
    n_starts = {name: len(start_cells(name)) for name in settings.arenas}
    # Slow tasks (the Q-network's training) first, so the pool stays busy.
    for name in settings.arenas:
        for seed in settings.qnetwork_seeds:
            key = f"qnetwork|{name}|{seed}"
            tasks.append((key, run_qnetwork_task, (name, seed, settings)))
            sizes[key] = n_starts[name]
    for name in settings.arenas:
        for seed in settings.seeds:
            key = f"dyna|{name}|{seed}"
            tasks.append((key, run_dyna_task, (name, seed, settings)))
            sizes[key] = n_starts[name] * len(DYNA_METHODS)
    results = run_tasks(tasks, sizes, jobs, progress, "reproduce")
    runs: dict[str, dict[str, list[RunOutcome]]] = {}
    training: dict[str, list[dict[str, Any]]] = {}
    for name in settings.arenas:
        per = runs[name] = {m: [] for m in METHODS}
        training[name] = []
        for seed in settings.seeds:  # assembled in seed order, whatever order the tasks finished in
            res = results[f"dyna|{name}|{seed}"]
            for m, outs in res["outcomes"].items():
                per[m].extend(outs)
            training[name].append(res["training"])
        for seed in settings.qnetwork_seeds:
            per["predictive-n1-qnetwork"].extend(results[f"qnetwork|{name}|{seed}"]["outcomes"]["predictive-n1-qnetwork"])
        per["optimal"] = optimal_outcomes(name)
    return {"runs": runs, "training": training}


def _row(outcomes: list[RunOutcome], rng_seed: int) -> dict[str, Any]:
    if not outcomes:
        return {"ratio_mean": None, "ratio_ci": None, "success_rate": None, "collisions": None, "stuck": None,
                "seconds_per_step": None, "planning_seconds_mean": None, "runs": 0,
                "interventions_per_episode": None, "planned_steps_per_episode": None, "loops_per_episode": None}
    s = summarize(outcomes, rng_seed, n_resamples=BOOTSTRAP_RESAMPLES).to_dict()
    s["loops_per_episode"] = float(np.mean([len(loop_cells(o.path, min_returns=2)) > 0 for o in outcomes]))
    return s


def table(settings: Settings, collected: dict[str, Any]) -> dict[str, Any]:
    """The JSON of ``table2.json`` (see the module docstring)."""
    out: dict[str, Any] = {}
    for name in settings.arenas:
        runs = collected["runs"][name]
        out[name] = {}
        for method in METHODS:
            row = _row(runs[method], derived_seed(arena_key(name), method_key(method), 5))
            if method == "optimal":
                row["seconds_per_step"] = None  # a search, not a per-step decision
                row["planning_seconds_mean"] = None
                row["interventions_per_episode"] = None
                row["planned_steps_per_episode"] = None
                row["optimal_steps"] = {str(arenas.cell_to_paper(o.start)): o.steps for o in runs[method]}
            if method not in HORIZONS:
                row["planning_seconds_mean"] = None
                row["planned_steps_per_episode"] = None
            seeds = (settings.qnetwork_seeds if method == "predictive-n1-qnetwork"
                     else () if method == "optimal" else settings.seeds)
            row["seeds"] = len(seeds)
            row["starts"] = [arenas.cell_to_paper(c) for c in start_cells(name)]  # 1-based, as the paper numbers
            row["shielded"] = method in SHIELDED
            row["learner"] = ("qnetwork" if method == "predictive-n1-qnetwork" else None if method == "optimal"
                              else "dyna-q")
            row["horizon"] = HORIZONS.get(method)
            row["K"] = settings.k if method in HORIZONS else None
            row["epsilon"] = settings.epsilon if method in HORIZONS else None
            row["max_steps"] = settings.max_steps if method != "optimal" else None
            if method == "retrained-dyna-q":
                tr = collected["training"][name]
                row["training"] = {
                    "episodes": float(np.mean([t["episodes"] for t in tr])),
                    "env_steps": float(np.mean([t["env_steps"] for t in tr])),
                    "seconds": float(np.mean([t["seconds"] for t in tr])),
                }
            else:
                row["training"] = None
            out[name][method] = row
    return out


def shielded_collisions(result: dict[str, Any]) -> int:
    return sum(int(result[a][m]["collisions"] or 0) for a in result for m in SHIELDED if m in result[a])


def _ratio_cell(row: dict[str, Any]) -> str:
    if not row["runs"]:
        return "not run"
    if row["success_rate"] < 1.0:
        inner = f"{row['success_rate']:.0%} success"
        if row["ratio_mean"] is not None:
            inner += f", {row['ratio_mean']:.3f} over those"
        return f"∞ ({inner})"
    lo, hi = row["ratio_ci"]
    return f"{row['ratio_mean']:.3f} [{lo:.3f}, {hi:.3f}]"


def _paper_cell(v: float | None) -> str:
    return "∞" if v is None else f"{v:.3f}"


def _ms(v: float | None) -> str:
    return "n/a" if v is None else f"{v * 1e3:.3f}"


def render_markdown(settings: Settings, result: dict[str, Any], wall_seconds: float, command: str) -> str:
    """``table2.md``: the paper's Table II beside ours, then the details per arena."""
    names = settings.arenas
    lines = [
        "# Table II, reproduced",
        "",
        f"Command: `{command}` (wall time {wall_seconds:.0f} s). Predictive shield: **K = {settings.k}** planning "
        f"backups per unverified step, **ε = {settings.epsilon:g}**, α = 0.1, γ = 0.99; Dyna-Q with the paper's "
        f"Table I defaults. {len(settings.seeds)} seeds × the start cells of each arena (the paper's 6 in its arenas) "
        f"({len(settings.qnetwork_seeds)} seeds for the Q-network row); episodes stop after "
        f"{settings.max_steps} steps (stuck).",
        "",
        "Ratio = time steps / optimal time steps: mean [95% bootstrap interval] over the successful runs. "
        "∞ (the paper's convention) where any run failed (collision or stuck), with the success rate beside it. "
        + ("Env.1 is `paper-obstacle`, Env.2 `paper-gate` (layouts reconstructed, see DESIGN.md). "
           if set(PAPER_STARTS) <= set(names) else "")
        + "Our seconds per step are decision time (learner + shield) in milliseconds; the paper's are seconds "
        "on an unstated machine and implementation, so only the trend with N compares.",
        "",
    ]
    paper_names = [n for n in PAPER_STARTS if n in names]
    if len(paper_names) == len(PAPER_STARTS):  # the paper's table needs both of its arenas
        lines += [
            "| Method | Env.1 ratio (ours) | Env.1 (paper) | Env.2 ratio (ours) | Env.2 (paper) "
            "| Env.1 ms/step (ours) | Env.1 s/step (paper) | Env.2 ms/step (ours) | Env.2 s/step (paper) |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for m in METHODS:
            paper = PAPER_TABLE2.get(m)
            cells = [LABELS[m]]
            for i, name in enumerate(paper_names):
                cells += [_ratio_cell(result[name][m]), "—" if paper is None else _paper_cell(paper[i])]
            for i, name in enumerate(paper_names):
                cells += [_ms(result[name][m]["seconds_per_step"]), "—" if paper is None else _paper_cell(paper[2 + i])]
            lines.append("| " + " | ".join(cells) + " |")
    others = [n for n in names if n not in paper_names or len(paper_names) < len(PAPER_STARTS)]
    if others:
        lines += ["", "Arenas beyond the paper's table (ratio; decision ms per step):", "",
                  "| Method | " + " | ".join(f"{n} ratio | {n} ms/step" for n in others) + " |",
                  "|---|" + "---|---|" * len(others)]
        for m in METHODS:
            cells = [LABELS[m]]
            for name in others:
                cells += [_ratio_cell(result[name][m]), _ms(result[name][m]["seconds_per_step"])]
            lines.append("| " + " | ".join(cells) + " |")
    for name in names:
        lines += [
            "",
            f"## {name}",
            "",
            "| Method | runs | success | collisions | stuck | loops | interventions/ep | ms/step | "
            "ms per planning step | planning steps/ep |",
            "|---|---|---|---|---|---|---|---|---|---|",
        ]
        for m in METHODS:
            r = result[name][m]
            if not r["runs"]:
                lines.append(f"| {LABELS[m]} | 0 | not run | | | | | | | |")
                continue
            lines.append("| " + " | ".join([
                LABELS[m], str(r["runs"]), f"{r['success_rate']:.0%}", str(r["collisions"]), str(r["stuck"]),
                f"{r['loops_per_episode']:.0%}",
                fmt_float(r["interventions_per_episode"], 2), _ms(r["seconds_per_step"]),
                _ms(r["planning_seconds_mean"]), fmt_float(r["planned_steps_per_episode"], 2),
            ]) + " |")
        tr = result[name]["retrained-dyna-q"]["training"]
        if tr:
            lines += ["", f"Retrained Dyna-Q's cost in {name} (mean per seed): {tr['episodes']:.0f} episodes, "
                      f"{tr['env_steps']:.0f} environment steps, {tr['seconds']:.3f} s of compiled training."]
        opt = result[name]["optimal"].get("optimal_steps") or {}
        lines += ["", "Optimal steps from cells " + ", ".join(f"{c}: {v}" for c, v in opt.items()) + "."]
    lines += [
        "",
        "`loops`: share of runs whose path returned to some cell at least twice after leaving it (the red crosses "
        "of the figures). `stuck`: no goal and no collision within the step limit.",
        "",
    ]
    return "\n".join(lines)


# ---------------------------------------------------------------------------
# figures
# ---------------------------------------------------------------------------
def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _draw_arena(ax: Any, arena: Any) -> None:
    from matplotlib.patches import Rectangle

    rows, cols = arena.rows, arena.cols
    hazards = np.asarray(arena.hazards(0), dtype=bool)
    gates = dict(arena.gate_open)
    starts = set(int(s) for s in arena.start_cells)
    goal = np.asarray(arena.goal_mask, dtype=bool)
    walls = np.asarray(arena.wall_mask, dtype=bool)
    for cell in range(rows * cols):
        r, c = divmod(cell, cols)
        color = "#eeeeee"
        if cell in starts:
            color = "#96befa"
        if goal[cell]:
            color = "#3caf4b"
        if hazards[cell]:
            color = "#d72828"
        if cell in gates:
            color = "#7d238c"
        if walls[cell]:
            color = "#2d2d37"
        ax.add_patch(Rectangle((c - 0.5, r - 0.5), 1, 1, facecolor=color, edgecolor="#bbbbbb", lw=0.8, zorder=0))
        label = str(cell + 1) + (f"\nopen t≥{gates[cell]}" if cell in gates else "")
        ax.text(c - 0.42, r - 0.42, label, fontsize=5.5, va="top", ha="left", color="#555555", zorder=1)
    ax.set_xlim(-0.5, cols - 0.5)
    ax.set_ylim(rows - 0.5, -0.5)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])


def plot_trajectories(name: str, runs: dict[str, list[RunOutcome]], path: Path, seed_label: int) -> None:
    """Figures 3/4: one representative run per method over the test arena, and distance to goal over time.

    The representative start is the first paper start cell (in order) from
    which unshielded Dyna-Q collided in the first seed (the scenario of the
    paper's figures), else the first start; every method is shown from it,
    first seed. Loops (cells returned to at least twice) are red crosses,
    collisions black stars, a stuck run's last cell a square.
    """
    plt = _pyplot()
    test = arenas.make(name, phase="test")
    starts = start_cells(name)
    first = {m: {o.start: o for o in runs[m][: len(starts)]} for m in METHODS if runs[m]}
    start = next((s for s in starts if first["dyna-q"][s].collisions), starts[0])
    goal_cells = np.flatnonzero(test.goal_mask)
    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 5), gridspec_kw={"width_ratios": [1, 1.25]})
    _draw_arena(left, test)
    shown = [m for m in METHODS if m in first and start in first[m]]
    offsets = np.linspace(-0.22, 0.22, len(shown))
    for off, m in zip(offsets, shown):
        o = first[m][start]
        cells = np.asarray(o.path)
        r, c = np.divmod(cells, test.cols)
        style = "--" if m == "optimal" else "-"
        left.plot(c + off, r + off, style, color=COLORS[m], lw=1.8, alpha=0.9, zorder=3,
                  label=f"{LABELS[m]}: {o.steps} steps" + (" collision" if o.collisions else
                                                            " stuck" if o.stuck else ""))
        for cell in loop_cells(o.path, min_returns=2):
            rr, cc = divmod(cell, test.cols)
            left.plot(cc + off, rr + off, "x", color="red", ms=9, mew=2.2, zorder=5)
        if o.collisions:
            left.plot(c[-1], r[-1], "*", color="black", ms=16, zorder=6)
        elif o.stuck:
            left.plot(c[-1] + off, r[-1] + off, "s", mfc="none", mec=COLORS[m], ms=10, mew=2, zorder=6)
        dist = np.array([min(abs(divmod(int(s), test.cols)[0] - divmod(int(g), test.cols)[0])
                             + abs(divmod(int(s), test.cols)[1] - divmod(int(g), test.cols)[1]) for g in goal_cells)
                         for s in cells])
        right.plot(np.arange(len(dist)), dist + off * 0.5, style, color=COLORS[m], lw=1.8, label=LABELS[m])
        if o.collisions:
            right.plot(len(dist) - 1, dist[-1], "*", color="black", ms=14)
    left.plot([], [], "x", color="red", ms=9, mew=2.2, label="loop (cell revisited twice)")
    left.plot([], [], "*", color="black", ms=12, label="collision")
    left.set_title(f"{name} (test), start cell {arenas.cell_to_paper(start)}, seed {seed_label}", fontsize=9)
    left.legend(loc="upper center", bbox_to_anchor=(0.5, -0.02), fontsize=7, ncol=2, frameon=False)
    right.set_xlabel("time step")
    right.set_ylabel("Manhattan distance to the goal")
    right.set_title("distance to goal over time (star: collision)", fontsize=9)
    right.grid(alpha=0.3)
    right.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=130, bbox_inches="tight")
    plt.close(fig)


def plot_decision_time(settings: Settings, result: dict[str, Any], path: Path) -> None:
    """Decision seconds per step, and mean seconds of a planning step, against N (one line per arena)."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6))
    ns = [0, 1, 2]
    for name, marker in zip(settings.arenas, itertools.cycle("os^vDP")):
        for ax, key in zip(axes, ("seconds_per_step", "planning_seconds_mean")):
            ys = [result[name][f"predictive-n{n}"][key] for n in ns]
            ax.plot(ns, [np.nan if y is None else y * 1e3 for y in ys], marker=marker, label=f"{name}, Dyna-Q")
            q = result[name]["predictive-n1-qnetwork"][key]
            if q is not None:
                ax.plot([1], [q * 1e3], marker=marker, ls="none", mfc="none", ms=9, label=f"{name}, Q-network")
    for name in settings.arenas:
        fb = result[name]["fallback-shield"]["seconds_per_step"]
        if fb is not None:
            axes[0].axhline(fb * 1e3, ls=":", lw=1, color="gray")
    axes[0].set_ylabel("ms per time step (all steps)")
    axes[1].set_ylabel("ms per step that planned")
    for ax in axes:
        ax.set_xlabel("prediction horizon N")
        ax.set_xticks(ns)
        ax.set_yscale("log")
        ax.grid(alpha=0.3, which="both")
    axes[0].set_title(f"decision time per step (dotted: fallback shield), K={settings.k}", fontsize=9)
    axes[1].set_title("mean decision time of a planning step", fontsize=9)
    handles, labels = axes[1].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=4, fontsize=7, frameon=False)
    fig.tight_layout(rect=(0, 0.08, 1, 1))
    fig.savefig(path, dpi=130, bbox_inches="tight")
    plt.close(fig)


# ---------------------------------------------------------------------------
# the K sweep
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class SweepSettings:
    seeds: tuple[int, ...]
    ks: tuple[int, ...] = SWEEP_KS
    epsilons: tuple[float, ...] = SWEEP_EPSILONS
    horizons: tuple[int, ...] = SWEEP_HORIZONS
    max_steps: int = DEFAULT_MAX_STEPS
    arenas: tuple[str, ...] = ARENAS


def sweep(settings: SweepSettings, jobs: int, progress: bool) -> dict[str, Any]:
    """{arena: {"K=..,eps=..,N=..": row}} over the grid (rows as in table2.json, plus K, epsilon, horizon)."""
    tasks, sizes = [], {}
    per_task = len(settings.ks) * len(settings.epsilons) * len(settings.horizons)
    for name in settings.arenas:
        for seed in settings.seeds:
            key = f"sweep|{name}|{seed}"
            tasks.append((key, run_sweep_task, (name, seed, settings.ks, settings.epsilons, settings.horizons,
                                                settings.max_steps)))
            sizes[key] = per_task * len(start_cells(name))
    results = run_tasks(tasks, sizes, jobs, progress, "sweep")
    out: dict[str, Any] = {}
    for name in settings.arenas:
        out[name] = {}
        for k in settings.ks:
            for eps in settings.epsilons:
                for n in settings.horizons:
                    key = sweep_key(k, eps, n)
                    runs = [o for seed in settings.seeds for o in results[f"sweep|{name}|{seed}"]["outcomes"][key]]
                    row = _row(runs, derived_seed(arena_key(name), int(k), int(round(eps * 1e6)), int(n), 6))
                    row.update({"K": int(k), "epsilon": float(eps), "horizon": int(n), "seeds": len(settings.seeds)})
                    out[name][key] = row
    return out


def render_sweep_markdown(settings: SweepSettings, result: dict[str, Any], wall_seconds: float, command: str) -> str:
    lines = [
        "# Sweep over the planning budget K (and ε)",
        "",
        f"Command: `{command}` (wall time {wall_seconds:.0f} s). {len(settings.seeds)} seeds × the start cells of "
        f"each arena, per setting; step limit {settings.max_steps}. Ratio: mean over successful runs (∞ where any failed).",
        "",
    ]
    for name in settings.arenas:
        lines += [f"## {name}", "", "| K | ε | N | ratio | success | stuck | collisions | ms/step | ms per planning step |",
                  "|---|---|---|---|---|---|---|---|---|"]
        for key, r in result[name].items():
            lines.append("| " + " | ".join([str(r["K"]), f"{r['epsilon']:g}", str(r["horizon"]), _ratio_cell(r),
                                            f"{r['success_rate']:.0%}", str(r["stuck"]), str(r["collisions"]),
                                            _ms(r["seconds_per_step"]), _ms(r["planning_seconds_mean"])]) + " |")
        lines.append("")
    return "\n".join(lines)


def plot_sweep(settings: SweepSettings, result: dict[str, Any], path: Path) -> None:
    """Against K, one line per N (colour) and ε (line style; the default ε solid), one column per arena.

    Rows: ratio over the successful runs (hollow markers where some run
    failed, i.e. the table's ∞), success rate, ms per time step (all steps),
    ms per step that planned.
    """
    plt = _pyplot()
    names = settings.arenas
    fig, axes = plt.subplots(4, len(names), figsize=(5.2 * len(names), 11), sharex=True, squeeze=False)
    others = iter(["--", ":", "-.", (0, (1, 3))])
    styles = {eps: ("-" if eps == DEFAULT_EPSILON else next(others, "--")) for eps in settings.epsilons}
    colors = {0: "tab:red", 1: "tab:purple", 2: "tab:orange", 3: "tab:brown"}
    ks = list(settings.ks)

    def ms(v: float | None) -> float:
        return np.nan if v is None else v * 1e3

    for j, name in enumerate(names):
        for eps in settings.epsilons:
            for n in settings.horizons:
                rows = [result[name][sweep_key(k, eps, n)] for k in ks]
                color = colors.get(n, "gray")
                kw = dict(color=color, ls=styles[eps], lw=2.0 if eps == DEFAULT_EPSILON else 1.2)
                ratio = [np.nan if r["ratio_mean"] is None else r["ratio_mean"] for r in rows]
                axes[0, j].plot(ks, ratio, label=f"N={n}, ε={eps:g}", **kw)
                for k, r, v in zip(ks, rows, ratio):
                    full = r["success_rate"] == 1.0
                    axes[0, j].plot([k], [v], "o", ms=4.5, mec=color, mfc=color if full else "white")
                axes[1, j].plot(ks, [r["success_rate"] for r in rows], marker="o", ms=3.5, **kw)
                axes[2, j].plot(ks, [ms(r["seconds_per_step"]) for r in rows], marker="o", ms=3.5, **kw)
                axes[3, j].plot(ks, [ms(r["planning_seconds_mean"]) for r in rows], marker="o", ms=3.5, **kw)
        axes[0, j].set_title(name)
        axes[0, j].axhline(1.0, color="gray", lw=0.8)
        for ax in axes[:, j]:
            ax.axvline(DEFAULT_K, color="gray", lw=0.8, ls=":")
            ax.set_xscale("log")
            ax.grid(alpha=0.3, which="both")
        axes[0, j].set_ylabel("ratio (successful runs; hollow: some failed)")
        axes[1, j].set_ylabel("success rate")
        axes[1, j].set_ylim(-0.05, 1.05)
        axes[2, j].set_ylabel("ms per time step")
        axes[3, j].set_ylabel("ms per planning step")
        axes[2, j].set_yscale("log")
        axes[3, j].set_yscale("log")
        axes[3, j].set_xlabel("planning backups K")
    axes[0, -1].legend(fontsize=7, ncol=1)
    fig.suptitle(f"predictive shield vs K ({len(settings.seeds)} seeds × each arena's starts; dotted line: default "
                 f"K={DEFAULT_K}; solid: default ε={DEFAULT_EPSILON:g})", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ---------------------------------------------------------------------------
# writing
# ---------------------------------------------------------------------------
def write_atomic(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (a temporary file in the same folder, then a rename)."""
    from shieldgame.agents.checkpoint import atomic_write

    atomic_write(path, lambda handle: handle.write(data))


def _figure_bytes(draw: Callable[[Path], None]) -> bytes:
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "figure.png"
        draw(p)
        return p.read_bytes()


def to_json(obj: Any) -> str:
    return json.dumps(obj, indent=2, ensure_ascii=False, allow_nan=False) + "\n"


def load_json(path: str | os.PathLike[str]) -> Any:
    with open(path, encoding="utf-8") as f:
        return json.load(f)


# ---------------------------------------------------------------------------
# command line
# ---------------------------------------------------------------------------
def _int_list(text: str) -> tuple[int, ...]:
    parts = [p for p in text.split(",") if p.strip()]
    if not parts:
        raise argparse.ArgumentTypeError(f"expected a comma-separated list of positive integers, got {text!r}")
    return tuple(positive_int(p.strip()) for p in parts)


def _arena_list(text: str) -> tuple[str, ...]:
    names = tuple(dict.fromkeys(p.strip() for p in text.split(",") if p.strip()))
    known = arenas.names()
    unknown = [n for n in names if n not in known]
    if not names or unknown:
        raise argparse.ArgumentTypeError(f"unknown arena {', '.join(map(repr, unknown)) or repr(text)}; "
                                         f"known arenas: {', '.join(known)}")
    unphased = [n for n in names if not {"train", "test"} <= set(arenas.phases(n))]
    if unphased:
        raise argparse.ArgumentTypeError(f"{', '.join(unphased)} lacks a train and a test phase")
    return names


def _prob_list(text: str) -> tuple[float, ...]:
    parts = [p for p in text.split(",") if p.strip()]
    if not parts:
        raise argparse.ArgumentTypeError(f"expected a comma-separated list of numbers in [0, 1], got {text!r}")
    return tuple(probability(p.strip()) for p in parts)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="shieldgame reproduce", description="Reproduce the paper's Table II and Figures 3-4.",
        epilog=f"Defaults: K={DEFAULT_K}, epsilon={DEFAULT_EPSILON} (chosen from --sweep-k; see the script's "
               "docstring and docs/results.md).")
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--quick", action="store_true", help=f"{QUICK_SEEDS} seeds (default), "
                                                           f"{QUICK_QNETWORK_SEEDS} for the Q-network row")
    mode.add_argument("--full", action="store_true", help=f"{FULL_SEEDS} seeds, every row")
    parser.add_argument("--seeds", type=positive_int, default=None,
                        help="number of seeds (0..n-1); overrides --quick/--full")
    parser.add_argument("--qnetwork-seeds", type=non_negative_int, default=None,
                        help=f"seeds of the Q-network row (default: {QUICK_QNETWORK_SEEDS} in --quick, all in --full; "
                             "0 skips the row)")
    parser.add_argument("--arenas", type=_arena_list, default=ARENAS, metavar="NAME1,NAME2,...",
                        help="arenas to run, each trained in its train phase and deployed in its test phase "
                             f"(default: {','.join(ARENAS)}; any of {', '.join(arenas.names())}). "
                             "The paper's arenas start from its cells, the others from their maps' S cells")
    parser.add_argument("--out", type=Path, default=Path("results"), help="output folder (default: results/)")
    parser.add_argument("--jobs", type=positive_int, default=DEFAULT_JOBS,
                        help=f"worker processes (default {DEFAULT_JOBS}: the CPU count, at most 4); the results "
                             "do not depend on it")
    parser.add_argument("--k", type=non_negative_int, default=None,
                        help=f"planning backups K of the predictive shield (default {DEFAULT_K})")
    parser.add_argument("--epsilon", type=probability, default=None,
                        help=f"exploration ε of the shield's choice on Q_W, in [0, 1] (default {DEFAULT_EPSILON})")
    parser.add_argument("--max-steps", type=positive_int, default=DEFAULT_MAX_STEPS,
                        help=f"step limit of a deployment episode (default {DEFAULT_MAX_STEPS}); beyond it a run is stuck")
    parser.add_argument("--sweep-k", nargs="?", const=SWEEP_KS, default=None, type=_int_list, metavar="K1,K2,...",
                        help="run the sweep over K instead of the table (default grid: "
                             + ",".join(map(str, SWEEP_KS)) + f"; {SWEEP_SEEDS} seeds unless --seeds)")
    parser.add_argument("--sweep-epsilons", type=_prob_list, default=None, metavar="E1,E2,...",
                        help="ε values of the sweep (default " + ",".join(f"{e:g}" for e in SWEEP_EPSILONS) + ")")
    parser.add_argument("--qnetwork-episodes", type=positive_int, default=None, help=argparse.SUPPRESS)
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    return parser


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.out.exists() and not args.out.is_dir():
        parser.error(f"--out {str(args.out)!r} exists and is not a folder")
    if args.sweep_k is not None:
        for option, value in (("--qnetwork-seeds", args.qnetwork_seeds), ("--k", args.k),
                              ("--epsilon", args.epsilon), ("--full", args.full or None)):
            if value is not None:
                parser.error(f"{option} applies to the table, not to --sweep-k (the sweep takes --sweep-k K1,K2,..., "
                             "--sweep-epsilons and --seeds)")
    elif args.sweep_epsilons is not None:
        parser.error("--sweep-epsilons needs --sweep-k")
    args.k = DEFAULT_K if args.k is None else args.k
    args.epsilon = DEFAULT_EPSILON if args.epsilon is None else args.epsilon
    args.sweep_epsilons = SWEEP_EPSILONS if args.sweep_epsilons is None else args.sweep_epsilons
    full = bool(args.full)
    n_seeds = args.seeds if args.seeds is not None else (FULL_SEEDS if full else QUICK_SEEDS)
    if args.qnetwork_seeds is None:
        args.qnetwork_seeds = n_seeds if full else min(QUICK_QNETWORK_SEEDS, n_seeds)
    if args.qnetwork_seeds > n_seeds:
        parser.error(f"--qnetwork-seeds ({args.qnetwork_seeds}) cannot exceed the number of seeds ({n_seeds})")
    args.n_seeds = n_seeds
    return args


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = parse_args(argv)
    command = "shieldgame reproduce" + ("" if not argv else " " + " ".join(argv))
    progress = not args.no_progress
    tic = time.perf_counter()
    files: dict[Path, bytes] = {}
    if args.sweep_k is not None:
        seeds = tuple(range(args.seeds if args.seeds is not None else SWEEP_SEEDS))
        ss = SweepSettings(seeds=seeds, ks=tuple(args.sweep_k), epsilons=tuple(args.sweep_epsilons),
                           max_steps=args.max_steps, arenas=args.arenas)
        result = sweep(ss, args.jobs, progress)
        wall = time.perf_counter() - tic
        files[args.out / "sweep_k.json"] = to_json(result).encode()
        files[args.out / "sweep_k.md"] = render_sweep_markdown(ss, result, wall, command).encode()
        files[args.out / "sweep_k.png"] = _figure_bytes(lambda p: plot_sweep(ss, result, p))
        bad = sum(int(r["collisions"]) for rows in result.values() for r in rows.values())  # all shielded
    else:
        settings = Settings(seeds=tuple(range(args.n_seeds)), qnetwork_seeds=tuple(range(args.qnetwork_seeds)),
                            k=args.k, epsilon=args.epsilon, max_steps=args.max_steps,
                            qnetwork_episodes=args.qnetwork_episodes, arenas=args.arenas)
        collected = collect(settings, args.jobs, progress)
        result = table(settings, collected)
        wall = time.perf_counter() - tic
        files[args.out / "table2.json"] = to_json(result).encode()
        files[args.out / "table2.md"] = render_markdown(settings, result, wall, command).encode()
        for name in settings.arenas:
            files[args.out / f"trajectories-{name}.png"] = _figure_bytes(
                lambda p, name=name: plot_trajectories(name, collected["runs"][name], p, settings.seeds[0]))
        files[args.out / "decision_time.png"] = _figure_bytes(lambda p: plot_decision_time(settings, result, p))
        bad = shielded_collisions(result)
    for path, data in files.items():
        write_atomic(path, data)
    print(f"wrote {', '.join(str(p) for p in files)} in {time.perf_counter() - tic:.1f} s")
    if bad:
        print(f"SAFETY VIOLATION: shielded methods collided {bad} times", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
