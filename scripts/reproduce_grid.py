"""The reproduction as grids: Table II (``grids/table2.toml``) and the K/ε sweep (``grids/sweep_k.toml``).

``reproduce`` runs the shipped grid with its options applied
(:func:`table2_grid`, :func:`sweep_k_grid`) through
:func:`shieldgame.scripts.sweep.run_grid`, then turns the rows back into the
runs per arena and method that :mod:`shieldgame.scripts.reproduce_report` and
:mod:`shieldgame.scripts.reproduce_figures` render (:func:`collected_from_rows`,
:func:`sweep_collected_from_rows`). The grids give every method the seed keys
the reproduction's own loops use (:mod:`shieldgame.scripts.reproduce_runs`),
so both paths make the same decisions.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from shieldgame.metrics import RunOutcome
from shieldgame.scripts.reproduce_runs import (
    DEFAULT_TOLERANCE,
    METHODS,
    Settings,
    SweepSettings,
    optimal_outcomes,
    sweep_key,
)
from shieldgame.scripts.sweep_grid import Grid, _freeze, shipped_grid
from shieldgame.scripts.sweep_runs import outcome_from_row

__all__ = [
    "table2_grid",
    "sweep_k_grid",
    "collected_from_rows",
    "sweep_collected_from_rows",
    "collect_grid",
    "collect_sweep_grid",
]


def _with_options(spec: Any, **changes: Any) -> Any:
    return replace(spec, options=_freeze({**spec.option_dict, **changes}))


def table2_grid(settings: Settings) -> Grid:
    """The shipped Table II grid with ``settings`` applied (arenas, seeds, K, ε, planner, step limit, Q-network seeds)."""
    grid = shipped_grid("table2")
    predictive = {
        "planning_steps": settings.k,
        "epsilon": settings.epsilon,
        "planner": settings.planner,
        "tolerance": settings.tolerance,
        "window_margin": settings.window_margin,
    }
    shields = tuple(_with_options(s, **predictive) if s.kind == "predictive" else s for s in grid.shields)
    learners = []
    for learner in grid.learners:
        if learner.kind == "qnetwork":
            if not settings.qnetwork_seeds:
                continue
            learner = replace(learner, seeds=len(settings.qnetwork_seeds))
            if settings.qnetwork_episodes is not None:
                learner = _with_options(learner, episodes=settings.qnetwork_episodes)
        learners.append(learner)
    if tuple(settings.qnetwork_seeds) != tuple(settings.seeds[: len(settings.qnetwork_seeds)]):
        raise ValueError("the Q-network row's seeds must be the first of the table's seeds")
    return grid.with_(
        worlds=tuple(settings.arenas),
        seeds=tuple(settings.seeds),
        learners=tuple(learners),
        shields=shields,
        protocol=replace(grid.protocol, max_steps=settings.max_steps),
    )


def sweep_k_grid(settings: SweepSettings) -> Grid:
    """The shipped K/ε sweep with ``settings``' arenas, seeds, K and ε values, horizons and step limit."""
    if settings.planner != "sampler":
        raise ValueError("the K/ε grid is the sampler's; the converged planner's tolerance sweep has its own loop")
    grid = shipped_grid("sweep_k")
    template = grid.shields[0]  # the axes' points differ only in the options set below
    shields = []
    for k in settings.ks:
        for eps in settings.epsilons:
            for n in settings.horizons:
                shields.append(
                    replace(
                        template,
                        name=sweep_key(k, eps, n),
                        options=_freeze(
                            {
                                "planner": "sampler",
                                "tolerance": DEFAULT_TOLERANCE,
                                "window_margin": 0,
                                "planning_steps": int(k),
                                "epsilon": float(eps),
                                "horizon": int(n),
                            }
                        ),
                    )
                )
    return grid.with_(
        worlds=tuple(settings.arenas),
        seeds=tuple(settings.seeds),
        shields=tuple(shields),
        protocol=replace(grid.protocol, max_steps=settings.max_steps),
    )


def _by(rows: list[dict[str, Any]], world: str, shield: str) -> list[RunOutcome]:
    return [outcome_from_row(r) for r in rows if r["world"] == world and r["shield"] == shield]


def collected_from_rows(settings: Settings, rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The rows as ``reproduce_runs.collect`` returns its runs: {"runs": {arena: {method: [...]}}, "training": ...}.

    The rows come in the grid's order (seed, then start, within each method),
    the order of the reproduction's own loops.
    """
    runs: dict[str, dict[str, list[RunOutcome]]] = {}
    training: dict[str, list[dict[str, Any]]] = {}
    for name in settings.arenas:
        per = runs[name] = {m: [] for m in METHODS}
        for method in METHODS:
            if method != "optimal":
                per[method] = _by(rows, name, method)
        per["optimal"] = optimal_outcomes(name)
        firsts: dict[int, dict[str, Any]] = {}
        for r in rows:
            if r["world"] == name and r["learner"] == "retrained-dyna-q":
                firsts.setdefault(int(r["seed"]), r)
        training[name] = [
            {
                "episodes": firsts[s]["training_episodes"],
                "env_steps": firsts[s]["training_env_steps"],
                "seconds": firsts[s]["training_seconds"],
            }
            for s in settings.seeds
        ]
    return {"runs": runs, "training": training}


def sweep_collected_from_rows(
    settings: SweepSettings, rows: list[dict[str, Any]]
) -> dict[str, dict[str, list[RunOutcome]]]:
    """The rows as ``reproduce_runs.collect_sweep`` returns its runs: {arena: {"K=..,eps=..,N=..": [...]}}."""
    return {
        name: {
            sweep_key(k, eps, n): _by(rows, name, sweep_key(k, eps, n))
            for k in settings.ks
            for eps in settings.epsilons
            for n in settings.horizons
        }
        for name in settings.arenas
    }


def collect_grid(settings: Settings, jobs: int, progress: bool) -> dict[str, Any]:
    """Every run of the table through the sweep engine (the local backend, no run store)."""
    from shieldgame.scripts.sweep import run_grid

    rows, _ = run_grid(table2_grid(settings), jobs=jobs, progress=progress)
    return collected_from_rows(settings, rows)


def collect_sweep_grid(settings: SweepSettings, jobs: int, progress: bool) -> dict[str, dict[str, list[RunOutcome]]]:
    """Every run of the K/ε sweep through the sweep engine."""
    from shieldgame.scripts.sweep import run_grid

    rows, _ = run_grid(sweep_k_grid(settings), jobs=jobs, progress=progress)
    return sweep_collected_from_rows(settings, rows)
