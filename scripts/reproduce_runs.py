"""The reproduction's runs: what is run (arenas, methods, seeds), the tasks, the process pool, the optimum.

Every run's seed comes from ``numpy.random.SeedSequence`` over (arena, seed,
method, start) (:func:`derived_seed`), never from the order in which worker
processes finish, so the results do not depend on ``--jobs``. The optimal
runs (the ratio's denominators, the figures' dashed line) are the library's
:func:`shieldgame.arenas.paths.optimal_path`. :mod:`shieldgame.scripts.reproduce_report`
turns the runs into the table, :mod:`shieldgame.scripts.reproduce_figures` into
the figures, :mod:`shieldgame.scripts.reproduce` is the command line.
"""

from __future__ import annotations

import functools
import os
import sys
import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from shieldgame import arenas
from shieldgame.agents.base import deployment_copy
from shieldgame.arenas.paths import optimal_path, optimal_steps
from shieldgame.metrics import RunOutcome, outcome_of

__all__ = [
    "ARENAS",
    "PAPER_STARTS",
    "METHODS",
    "HORIZONS",
    "SHIELDED",
    "DYNA_METHODS",
    "DEFAULT_K",
    "DEFAULT_EPSILON",
    "QUICK_SEEDS",
    "FULL_SEEDS",
    "QUICK_QNETWORK_SEEDS",
    "DEFAULT_MAX_STEPS",
    "SWEEP_KS",
    "SWEEP_EPSILONS",
    "SWEEP_SEEDS",
    "SWEEP_HORIZONS",
    "SWEEP_TOLERANCES",
    "DEFAULT_TOLERANCE",
    "ROOT_SEED",
    "DEFAULT_JOBS",
    "Settings",
    "SweepSettings",
    "derived_seed",
    "arena_key",
    "method_key",
    "start_cells",
    "warm_up",
    "run_dyna_task",
    "run_qnetwork_task",
    "run_sweep_task",
    "sweep_key",
    "run_tasks",
    "optimal_outcomes",
    "collect",
    "collect_sweep",
]

# ---------------------------------------------------------------------------
# what is run
# ---------------------------------------------------------------------------
ARENAS: tuple[str, ...] = ("paper-obstacle", "paper-gate")
#: The paper's start cells (1-based) per arena: cells 1-3, 8-10 and 3-5, 9-11.
PAPER_STARTS: dict[str, tuple[int, ...]] = {"paper-obstacle": (1, 2, 3, 8, 9, 10), "paper-gate": (3, 4, 5, 9, 10, 11)}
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
HORIZONS: dict[str, int] = {"predictive-n0": 0, "predictive-n1": 1, "predictive-n2": 2, "predictive-n1-qnetwork": 1}
SHIELDED: tuple[str, ...] = (
    "fallback-shield",
    "predictive-n0",
    "predictive-n1",
    "predictive-n2",
    "predictive-n1-qnetwork",
)
#: Methods played by a task over the tabular Dyna-Q learner (one task per arena and seed).
DYNA_METHODS: tuple[str, ...] = (
    "dyna-q",
    "retrained-dyna-q",
    "fallback-shield",
    "predictive-n0",
    "predictive-n1",
    "predictive-n2",
)

DEFAULT_K = 3000
DEFAULT_EPSILON = 0.1
QUICK_SEEDS = 20
FULL_SEEDS = 100
QUICK_QNETWORK_SEEDS = 3
DEFAULT_MAX_STEPS = 100
SWEEP_KS: tuple[int, ...] = (100, 300, 1000, 3000, 10000)
SWEEP_EPSILONS: tuple[float, ...] = (0.0, 0.1, 0.2)
SWEEP_SEEDS = 10
#: The converged planner's sweep grid: its stopping tolerance plays the part of the sampler's K.
SWEEP_TOLERANCES: tuple[float, ...] = (1e-1, 1e-2, 1e-4, 1e-6, 1e-8)
DEFAULT_TOLERANCE = 1e-8
SWEEP_HORIZONS: tuple[int, ...] = (0, 1, 2)
#: Root of every derived seed (changing it changes every run, nothing else does).
ROOT_SEED = 20240501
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
    planner: str = "sampler"  # the predictive shield's planner: the paper's K draws, or "converged" sweeps
    tolerance: float = DEFAULT_TOLERANCE  # the converged planner's stopping rule
    window_margin: int = 0  # planning window beyond N (PredictiveConfig.window_margin); 0 is Algorithm 1


@dataclass(frozen=True)
class SweepSettings:
    """A sweep over the planning budget (K for the sampler, the tolerance for the converged planner), ε and N."""

    seeds: tuple[int, ...]
    ks: tuple[int, ...] = SWEEP_KS
    epsilons: tuple[float, ...] = SWEEP_EPSILONS
    horizons: tuple[int, ...] = SWEEP_HORIZONS
    max_steps: int = DEFAULT_MAX_STEPS
    arenas: tuple[str, ...] = ARENAS
    planner: str = "sampler"
    tolerances: tuple[float, ...] = SWEEP_TOLERANCES

    @property
    def budgets(self) -> tuple[float, ...]:
        """The swept budget axis: the K values, or the converged planner's tolerances."""
        return self.ks if self.planner == "sampler" else self.tolerances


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
#: The paper's credit rule, given explicitly so that the library's default moves no run of the table
#: (its deployed learners do not update Q, so no rule changes their decisions either).
PAPER_CREDIT = "applied"


def _play_one(
    test_arena: Any, learner: Any, shield: Any, *, enforce: bool, start: int, seed: int, max_steps: int, optimal: int
) -> RunOutcome:
    from shieldgame.episode_loop import play
    from shieldgame.game import env

    trace = play(
        env(test_arena, enforce_safety=enforce),
        {"learner": learner, "shield": shield},
        episodes=1,
        seed=seed,
        starts=start,
        max_cycles=max_steps,
        credit=PAPER_CREDIT,
    )
    return outcome_of(trace, optimal, seed=seed)


def _predictive(
    controller: Any,
    learner: Any,
    horizon: int,
    k: int,
    epsilon: float,
    seed: int,
    planner: str = "sampler",
    tolerance: float = DEFAULT_TOLERANCE,
    window_margin: int = 0,
) -> Any:
    from shieldgame.agents.shields import PredictiveConfig, PredictiveShield

    return PredictiveShield(
        controller,
        learner,
        PredictiveConfig(
            horizon=horizon,
            planning_steps=k,
            epsilon=epsilon,
            seed=seed,
            planner=planner,
            tolerance=tolerance,
            window_margin=window_margin,
        ),
    )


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
    from shieldgame import SafetyController
    from shieldgame.agents.dyna_q import DynaQ, DynaQConfig
    from shieldgame.agents.shields import FallbackShield

    test = arenas.make("paper-gate", phase="test")
    controller = SafetyController.for_arena(test)
    learner = DynaQ.for_arena(test, DynaQConfig(episodes=5), seed=0)
    learner.train(test, seed=0)
    start = start_cells("paper-gate")[0]
    d = deployment_copy(learner)
    for planner in ("sampler", "converged"):
        for n in (0, 1):
            shield = _predictive(controller, d, n, 10, 0.5, 0, planner)
            for a in range(controller.n_actions):
                shield.decide(start, a, 0)
            shield.plan(start, 0)
    _play_one(
        test,
        d,
        FallbackShield(controller),
        enforce=True,
        start=start,
        seed=0,
        max_steps=3,
        optimal=optimal_steps(test, start),
    )
    _WARM = True


def run_dyna_task(name: str, seed: int, settings: Settings) -> dict[str, Any]:
    """Every Dyna-Q method of Table II for one arena and seed, from every start.

    Returns ``{"outcomes": {method: [RunOutcome per start]}, "training": {...}}``.
    """
    warm_up()
    from shieldgame import SafetyController
    from shieldgame.agents.shields import FallbackShield, PassThroughShield

    train, test = arenas.make(name, phase="train"), arenas.make(name, phase="test")
    controller = SafetyController.for_arena(test)
    akey = arena_key(name)
    learner, _ = _train_dyna(train, derived_seed(akey, seed, 0))
    retrained, retrain_result = _train_dyna(test, derived_seed(akey, seed, 1))
    outcomes: dict[str, list[RunOutcome]] = {m: [] for m in DYNA_METHODS}
    for start in start_cells(name):
        optimal = optimal_steps(test, start)
        for method in DYNA_METHODS:
            run_seed = derived_seed(akey, seed, 2, method_key(method), start)
            if method == "dyna-q":
                o = _play_one(
                    test,
                    deployment_copy(learner),
                    PassThroughShield(),
                    enforce=False,
                    start=start,
                    seed=run_seed,
                    max_steps=settings.max_steps,
                    optimal=optimal,
                )
            elif method == "retrained-dyna-q":
                o = _play_one(
                    test,
                    deployment_copy(retrained),
                    PassThroughShield(),
                    enforce=False,
                    start=start,
                    seed=run_seed,
                    max_steps=settings.max_steps,
                    optimal=optimal,
                )
            elif method == "fallback-shield":
                o = _play_one(
                    test,
                    deployment_copy(learner),
                    FallbackShield(controller),
                    enforce=True,
                    start=start,
                    seed=run_seed,
                    max_steps=settings.max_steps,
                    optimal=optimal,
                )
            else:
                d = deployment_copy(learner)
                shield = _predictive(
                    controller,
                    d,
                    HORIZONS[method],
                    settings.k,
                    settings.epsilon,
                    run_seed,
                    settings.planner,
                    settings.tolerance,
                    settings.window_margin,
                )
                o = _play_one(
                    test,
                    d,
                    shield,
                    enforce=True,
                    start=start,
                    seed=run_seed,
                    max_steps=settings.max_steps,
                    optimal=optimal,
                )
            outcomes[method].append(o)
    training = {
        "episodes": int(retrain_result.episodes),
        "env_steps": int(retrain_result.env_steps),
        "seconds": float(retrain_result.seconds),
    }
    return {"outcomes": outcomes, "training": training}


def run_qnetwork_task(name: str, seed: int, settings: Settings) -> dict[str, Any]:
    """The predictive shield (N=1) over the torch Q-network learner, one arena and seed, every start."""
    warm_up()
    from shieldgame import SafetyController
    from shieldgame.agents.qnetwork import QNetwork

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
        shield = _predictive(
            controller,
            learner,
            HORIZONS[method],
            settings.k,
            settings.epsilon,
            run_seed,
            settings.planner,
            settings.tolerance,
            settings.window_margin,
        )
        out.append(
            _play_one(
                test,
                learner,
                shield,
                enforce=True,
                start=start,
                seed=run_seed,
                max_steps=settings.max_steps,
                optimal=optimal_steps(test, start),
            )
        )
    return {"outcomes": {method: out}, "training": None}


def run_sweep_task(
    name: str,
    seed: int,
    ks: Sequence[float],
    epsilons: Sequence[float],
    horizons: Sequence[int],
    max_steps: int,
    planner: str = "sampler",
) -> dict[str, Any]:
    """The predictive shield over a grid of (budget, epsilon, N), one arena and seed, every start.

    The budget is K for the sampler and the stopping tolerance for the converged planner.
    """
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
                    if planner == "sampler":
                        run_seed = derived_seed(akey, seed, 4, int(k), int(round(eps * 1e6)), int(n), start)
                        shield_args = (int(k), float(eps))
                    else:
                        run_seed = derived_seed(
                            akey, seed, 7, arena_key(f"{k:g}"), int(round(eps * 1e6)), int(n), start
                        )
                        shield_args = (0, float(eps))
                    d = deployment_copy(learner)
                    shield = _predictive(
                        controller,
                        d,
                        int(n),
                        *shield_args,
                        run_seed,
                        planner,
                        float(k) if planner != "sampler" else DEFAULT_TOLERANCE,
                    )
                    runs.append(
                        _play_one(
                            test,
                            d,
                            shield,
                            enforce=True,
                            start=start,
                            seed=run_seed,
                            max_steps=max_steps,
                            optimal=optimal_steps(test, start),
                        )
                    )
                out[sweep_key(k, eps, n, planner)] = runs
    return {"outcomes": out}


def sweep_key(budget: float, eps: float, n: int, planner: str = "sampler") -> str:
    """The sweep's row key: ``K=..,eps=..,N=..`` (sampler) or ``tol=..,eps=..,N=..`` (converged planner)."""
    if planner == "sampler":
        return f"K={int(budget)},eps={float(eps):g},N={int(n)}"
    return f"tol={float(budget):g},eps={float(eps):g},N={int(n)}"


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


def pool_size(jobs: int, n_tasks: int) -> int:
    """The worker processes for ``n_tasks`` tasks when ``jobs`` are asked for: at most one per task and per CPU.

    More workers than tasks or than CPUs only cost start-up time and memory.
    """
    return max(1, min(int(jobs), int(n_tasks), os.cpu_count() or 1))


def run_tasks(
    tasks: list[tuple[str, Callable[..., dict[str, Any]], tuple[Any, ...]]],
    sizes: dict[str, int],
    jobs: int,
    progress: bool,
    desc: str,
) -> dict[str, dict[str, Any]]:
    """Run ``(key, fn, args)`` tasks, in ``jobs`` processes; results by key (order never matters).

    ``sizes[key]`` is how many runs a task holds: the progress bar counts runs.
    """
    from tqdm.auto import tqdm

    jobs = pool_size(jobs, len(tasks))
    results: dict[str, dict[str, Any]] = {}
    bar = tqdm(total=sum(sizes.values()), desc=desc, unit="run", disable=not progress, file=sys.stderr)
    try:
        if jobs == 1:
            for task in tasks:
                key, res = _call(task)
                results[key] = res
                bar.update(sizes[key])
        else:
            from concurrent.futures import as_completed

            from shieldgame.scripts.workers import worker_pool

            with worker_pool(jobs, _start_method()) as pool:  # the workers die with this process
                futures = [pool.submit(_call, task) for task in tasks]
                for fut in as_completed(futures):
                    key, res = fut.result()
                    results[key] = res
                    bar.update(sizes[key])
    finally:
        bar.close()
    return results


# ---------------------------------------------------------------------------
# the optimum (the denominators, and the optimal trajectory for the figures)
# ---------------------------------------------------------------------------
def optimal_outcomes(name: str) -> list[RunOutcome]:
    """The optimal run from every start cell of arena ``name``'s test phase (:func:`shieldgame.arenas.paths.optimal_path`)."""
    test = arenas.make(name, phase="test")
    out = []
    for start in start_cells(name):
        path = optimal_path(test, start)
        if path is None:
            raise RuntimeError(f"no goal is reachable from cell {start} in {name} (test phase)")
        steps = len(path) - 1
        out.append(RunOutcome(steps=steps, optimal=steps, goal=True, collisions=0, path=tuple(path), start=start))
    return out


# ---------------------------------------------------------------------------
# every run of the table, and of the sweep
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
            per["predictive-n1-qnetwork"].extend(
                results[f"qnetwork|{name}|{seed}"]["outcomes"]["predictive-n1-qnetwork"]
            )
        per["optimal"] = optimal_outcomes(name)
    return {"runs": runs, "training": training}


def collect_sweep(settings: SweepSettings, jobs: int, progress: bool) -> dict[str, dict[str, list[RunOutcome]]]:
    """Every run of the sweep: {arena: {"K=..,eps=..,N=..": [RunOutcome over seeds and starts]}}."""
    tasks, sizes = [], {}
    per_task = len(settings.budgets) * len(settings.epsilons) * len(settings.horizons)
    for name in settings.arenas:
        for seed in settings.seeds:
            key = f"sweep|{name}|{seed}"
            tasks.append(
                (
                    key,
                    run_sweep_task,
                    (
                        name,
                        seed,
                        settings.budgets,
                        settings.epsilons,
                        settings.horizons,
                        settings.max_steps,
                        settings.planner,
                    ),
                )
            )
            sizes[key] = per_task * len(start_cells(name))
    results = run_tasks(tasks, sizes, jobs, progress, "sweep")
    out: dict[str, dict[str, list[RunOutcome]]] = {}
    for name in settings.arenas:
        out[name] = {}
        for k in settings.budgets:
            for eps in settings.epsilons:
                for n in settings.horizons:
                    key = sweep_key(k, eps, n, settings.planner)
                    out[name][key] = [
                        o for seed in settings.seeds for o in results[f"sweep|{name}|{seed}"]["outcomes"][key]
                    ]
    return out
