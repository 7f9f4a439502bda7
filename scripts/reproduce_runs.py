"""The reproduction's runs: the tasks, the process pool, the optimum, and every run of the table and the sweep.

What is run (arenas, methods, seeds, settings) is :mod:`shieldgame.scripts.reproduce_plan`, whose names
this module also offers. Every run's seed is :func:`~shieldgame.scripts.reproduce_plan.derived_seed` of
(arena, seed, method, start), so the results do not depend on ``--jobs``. The optimal
runs (the ratio's denominators, the figures' dashed line) are the library's
:func:`shieldgame.arenas.paths.optimal_path`. :mod:`shieldgame.scripts.reproduce_report`
turns the runs into the table, :mod:`shieldgame.scripts.reproduce_figures` into
the figures, :mod:`shieldgame.scripts.reproduce` is the command line.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from shieldgame import arenas
from shieldgame.agents.base import deployment_copy
from shieldgame.arenas.paths import optimal_path, optimal_steps
from shieldgame.metrics import RunOutcome, outcome_of
from shieldgame.scripts.reproduce_plan import (
    ARENAS,
    DEFAULT_EPSILON,
    DEFAULT_JOBS,
    DEFAULT_K,
    DEFAULT_MAX_STEPS,
    DEFAULT_TOLERANCE,
    DYNA_METHODS,
    FULL_SEEDS,
    HORIZONS,
    METHODS,
    PAPER_STARTS,
    QUICK_QNETWORK_SEEDS,
    QUICK_SEEDS,
    ROOT_SEED,
    SHIELDED,
    SWEEP_EPSILONS,
    SWEEP_HORIZONS,
    SWEEP_KS,
    SWEEP_SEEDS,
    SWEEP_TOLERANCES,
    Settings,
    SweepSettings,
    arena_key,
    derived_seed,
    method_key,
    start_cells,
)
from shieldgame.scripts.workers import pool_size as pool_size  # re-exported: the sweep's pool reads both from here
from shieldgame.scripts.workers import run_tasks
from shieldgame.scripts.workers import start_method as _start_method  # noqa: F401  (re-exported, as above)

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


def _dyna_players(
    method: str, learner: Any, retrained: Any, controller: Any, settings: Settings, run_seed: int
) -> tuple[Any, Any, bool]:
    """The deployed learner, the shield and whether the game enforces safety, for one Dyna-Q method's run.

    Every run deploys a fresh copy of the learner trained in the train phase (of the one retrained in the
    test phase for ``retrained-dyna-q``): unshielded, under the fallback shield or under the predictive shield.
    """
    from shieldgame.agents.shields import FallbackShield, PassThroughShield

    if method == "retrained-dyna-q":
        return deployment_copy(retrained), PassThroughShield(), False
    deployed = deployment_copy(learner)
    if method == "dyna-q":
        return deployed, PassThroughShield(), False
    if method == "fallback-shield":
        return deployed, FallbackShield(controller), True
    shield = _predictive(
        controller,
        deployed,
        HORIZONS[method],
        settings.k,
        settings.epsilon,
        run_seed,
        settings.planner,
        settings.tolerance,
        settings.window_margin,
    )
    return deployed, shield, True


def run_dyna_task(name: str, seed: int, settings: Settings) -> dict[str, Any]:
    """Every Dyna-Q method of Table II for one arena and seed, from every start.

    Returns ``{"outcomes": {method: [RunOutcome per start]}, "training": {...}}``.
    """
    warm_up()
    from shieldgame import SafetyController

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
            deployed, shield, enforce = _dyna_players(method, learner, retrained, controller, settings, run_seed)
            o = _play_one(
                test,
                deployed,
                shield,
                enforce=enforce,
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
