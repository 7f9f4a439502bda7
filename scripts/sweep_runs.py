"""Executing a grid's runs: one training, then one row per deployment (shield configuration x start cell).

:func:`execute_run` is what every backend calls, in whatever process: it
trains the run's learner with its derived seed, then deploys a fresh copy of
the trained learner under each shield configuration from each start cell
(the game refuses unsafe actions for every shield but the pass-through one,
whose collisions are recorded), as ``reproduce`` does. A row holds the
configuration columns, the seeds, the episode's metrics and its timings
(every timing column's name contains ``seconds``:
:func:`shieldgame.metrics.without_timing` drops them, and what is left is a
function of the configuration alone).
"""

from __future__ import annotations

import functools
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from shieldgame import arenas
from shieldgame.agents.base import deployment_copy
from shieldgame.arenas.paths import optimal_steps
from shieldgame.metrics import RunOutcome, outcome_of
from shieldgame.scripts import arena_ids
from shieldgame.scripts.reproduce_runs import arena_key, derived_seed, start_cells, warm_up
from shieldgame.scripts.sweep_grid import RunSpec

__all__ = [
    "execute_run",
    "execute_batch",
    "world_starts",
    "outcome_from_row",
    "row_columns",
    "deployment_controller",
    "ROW_TIMINGS",
]

#: The timing columns of a row (what differs between two executions of the same run).
ROW_TIMINGS = ("decision_seconds", "planned_seconds", "seconds_per_step", "planning_seconds", "training_seconds")


@functools.lru_cache(maxsize=None)
def _toy_text_starts(world: str, phase: str) -> tuple[int, ...]:
    arena = arena_ids.make(world, phase=phase)
    cells = getattr(arena, "start_cells", None)
    if cells is None:
        base = getattr(getattr(arena, "env", None), "unwrapped", None)
        distribution = getattr(base, "initial_state_distrib", None)
        if distribution is None:
            raise ValueError(f"{world} does not say where its episodes start; give [protocol] starts = [cells]")
        cells = np.flatnonzero(np.asarray(distribution) > 0)
    return tuple(int(c) for c in np.asarray(cells).reshape(-1))


def world_starts(world: str, run: RunSpec) -> list[int]:
    """The 0-based start cells of a deployment: the grid's list, or the world's own (the paper's in its arenas)."""
    if not isinstance(run.protocol.starts, str):
        return list(run.protocol.starts)
    if world in arenas.names():
        return start_cells(world)
    return list(_toy_text_starts(world, run.protocol.test_phase))


def _optimal(test: Any, start: int) -> int | None:
    """The optimum of a start in a deterministic world; None where it is unknown (stochastic worlds)."""
    if callable(getattr(test, "start_state", None)):  # a mover world: the product's optimum
        return _mover_optimum(test, start)
    try:
        return optimal_steps(test, start)
    except (ValueError, AttributeError, NotImplementedError):
        return None


def _mover_optimum(test: Any, start: int) -> int | None:
    """The fewest steps to the goal of a world whose movers all patrol (deterministic); None with a chaser.

    Against a chaser the fewest steps the learner can force are a worst case
    (the attractor against every move), not an optimum a run is measured by.
    """
    if any(m.kind != "patrol" for m in test.movers):
        return None
    from shieldgame import movers

    steps = int(movers.guaranteed_steps(test)[test.start_state(int(start))])
    return steps if steps >= 0 else None


def _play(
    test: Any,
    learner: Any,
    shield: Any,
    *,
    controller: Any,
    enforce: bool,
    start: int,
    seed: int,
    max_steps: int,
    optimal: int | None,
) -> RunOutcome:
    from shieldgame.episode_loop import play
    from shieldgame.game import env

    game = env(test, controller=controller, enforce_safety=enforce)
    try:
        trace = play(
            game, {"learner": learner, "shield": shield}, episodes=1, seed=seed, starts=start, max_cycles=max_steps
        )
    finally:
        game.close()  # the next deployment builds its game over the same arena
    return outcome_of(trace, optimal, seed=seed)


def _shield(spec: Any, controller: Any, learner: Any, seed: int) -> Any:
    """The shield of ``spec`` over ``controller`` (the budget's, for a ``risk_budget`` shield: not an option of it)."""
    from shieldgame.agents import make_shield

    options = {k: v for k, v in spec.option_dict.items() if k != "risk_budget"}
    if spec.kind == "predictive":
        return make_shield("predictive", controller, learner, **{**options, "seed": seed})
    return make_shield(spec.kind, controller, learner, **options)


def deployment_controller(spec: Any, test: Any, exact: Any, cache: dict[float, Any]) -> Any:
    """The controller ``spec`` deploys over: the test world's risk-budget controller for its p, else ``exact``."""
    p = spec.risk_budget
    if p is None:
        return exact
    if p not in cache:
        from shieldgame.risk_budget import RiskBudgetController

        cache[p] = RiskBudgetController.for_arena(test, p)
    return cache[p]


class _Tally:
    """A play() hook counting the collisions and interventions of shielded training."""

    def __init__(self) -> None:
        self.steps = self.collisions = self.interventions = 0

    def __call__(self, record: Any, outcome: Any) -> None:
        self.steps += 1
        self.collisions += int(record.collision)
        self.interventions += int(record.intervened)


def _train_shielded(run: RunSpec, learner: Any, train: Any, seed: int) -> dict[str, Any]:
    """Train inside the shield game of the training phase under ``run.train_shield``, by the learner's credit rule.

    As many episodes as the learner's config says, each at most its ``max_steps`` (the arena's own limit
    applies too), from the arena's own start draw.
    """
    from shieldgame import SafetyController
    from shieldgame.agents import make_shield
    from shieldgame.episode_loop import play
    from shieldgame.game import raw_env

    controller = SafetyController.for_arena(train)
    kind = run.train_shield
    shield = make_shield(kind, controller, learner, **({"seed": seed} if kind == "predictive" else {}))
    config = learner.config
    tally = _Tally()
    game = raw_env(train, controller=controller)
    tic = time.perf_counter()
    try:
        play(
            game,
            {"learner": learner, "shield": shield},
            episodes=int(config.episodes),
            seed=seed,
            max_cycles=int(config.max_steps),
            on_step=tally,
            keep_trace=False,
        )
    finally:
        game.close()
    return {
        "episodes": int(config.episodes),
        "env_steps": tally.steps,
        "seconds": time.perf_counter() - tic,
        "collisions": tally.collisions,
        "interventions": tally.interventions,
    }


def _train(run: RunSpec, learner: Any, train: Any, seed: int) -> dict[str, Any]:
    """Train the run's learner (unshielded by its own ``train``, or inside the shield game); what the rows say of it."""
    if run.train_shield != "none":
        return _train_shielded(run, learner, train, seed)
    tic = time.perf_counter()
    result = learner.train(train, seed=seed) if hasattr(learner, "train") else None
    return {
        "episodes": int(getattr(result, "episodes", 0)),
        "env_steps": int(getattr(result, "env_steps", 0)),
        "seconds": float(getattr(result, "seconds", time.perf_counter() - tic)),
        "collisions": None,  # the compiled training loop does not count them
        "interventions": None,
    }


def _row(
    run: RunSpec, shield: Any, start: int, run_seed: int, outcome: RunOutcome, training: dict[str, Any]
) -> dict[str, Any]:
    row: dict[str, Any] = {
        "run": run.key,
        "world": run.world,
        "learner": run.learner.name,
        "learner_kind": run.learner.kind,
        "train_phase": run.learner.train_phase or run.protocol.train_phase,
        "train_shield": run.train_shield,
        "shield": shield.name,
        "shield_kind": shield.kind,
        "enforced": shield.enforce,
        "test_phase": run.protocol.test_phase,
        "max_steps": run.protocol.max_steps,
    }
    row.update({f"learner.{k}": v for k, v in run.learner.option_dict.items()})
    row.update({f"shield.{k}": v for k, v in shield.option_dict.items()})
    ratio = outcome.ratio
    row.update(
        {
            "seed": run.seed,
            "start": int(start),
            "run_seed": int(run_seed),
            "steps": int(outcome.steps),
            "optimal": outcome.optimal,
            "goal": int(bool(outcome.goal)),
            "collision": int(outcome.collisions > 0),
            "success": int(outcome.success),
            "stuck": int(outcome.stuck),
            "ratio": ratio,
            "interventions": int(outcome.interventions),
            "planned_steps": int(outcome.planned_steps),
            "backups": int(outcome.extra.get("backups", 0)),
            "sweeps": int(outcome.extra.get("sweeps", 0)),
            "training_episodes": training["episodes"],
            "training_env_steps": training["env_steps"],
            "training_collisions": training["collisions"],
            "training_interventions": training["interventions"],
            "path": " ".join(str(c) for c in outcome.path),
            "decision_seconds": float(outcome.decision_seconds),
            "planned_seconds": float(outcome.planned_seconds),
            "seconds_per_step": float(outcome.decision_seconds) / outcome.steps if outcome.steps else None,
            "planning_seconds": (
                float(outcome.planned_seconds) / outcome.planned_steps if outcome.planned_steps else None
            ),
            "training_seconds": training["seconds"],
        }
    )
    return row


#: The columns every row has, in order (the options' columns ``learner.*``/``shield.*`` come from the grid).
FIXED_COLUMNS = (
    "run",
    "world",
    "learner",
    "learner_kind",
    "train_phase",
    "train_shield",
    "shield",
    "shield_kind",
    "enforced",
    "test_phase",
    "max_steps",
    "seed",
    "start",
    "run_seed",
    "steps",
    "optimal",
    "goal",
    "collision",
    "success",
    "stuck",
    "ratio",
    "interventions",
    "planned_steps",
    "backups",
    "sweeps",
    "training_episodes",
    "training_env_steps",
    "training_collisions",
    "training_interventions",
    "path",
    "decision_seconds",
    "planned_seconds",
    "seconds_per_step",
    "planning_seconds",
    "training_seconds",
)


def row_columns(grid: Any) -> list[str]:
    """The columns a grid's rows can have, known before any run (to check ``--group-by`` up front)."""
    options = [f"learner.{k}" for lr in grid.learners for k, _ in lr.options]
    options += [f"shield.{k}" for s in grid.shields for k, _ in s.options]
    return list(FIXED_COLUMNS) + list(dict.fromkeys(options))


def execute_run(run: RunSpec) -> list[dict[str, Any]]:
    """Train the run's learner, deploy it under each of its shields from each start; the rows, in that order."""
    warm_up()
    from shieldgame import SafetyController
    from shieldgame.agents import make_learner

    world, spec, protocol = run.world, run.learner, run.protocol
    train = arena_ids.make(world, phase=spec.train_phase or protocol.train_phase)
    test = arena_ids.make(world, phase=protocol.test_phase)
    controller = SafetyController.for_arena(test)
    akey = arena_key(world)
    training_seed = derived_seed(akey, run.seed, spec.seed_key)
    learner = make_learner(spec.kind, train, seed=training_seed, **spec.option_dict)
    training = _train(run, learner, train, training_seed)
    rows = []
    starts = world_starts(world, run)
    optimal = {start: _optimal(test, start) for start in starts}
    budgets: dict[float, Any] = {}
    for shield_spec in run.shields:
        keys = shield_spec.resolved_seed_keys()
        deployed_over = deployment_controller(shield_spec, test, controller, budgets)
        for start in starts:
            run_seed = derived_seed(akey, run.seed, *keys, start)
            deployed = _seated(test, deployment_copy(learner))
            shield = _shield(shield_spec, deployed_over, deployed, run_seed)
            outcome = _play(
                test,
                deployed,
                shield,
                controller=deployed_over,
                enforce=shield_spec.enforce,
                start=start,
                seed=run_seed,
                max_steps=protocol.max_steps,
                optimal=optimal[start],
            )
            rows.append(_row(run, shield_spec, start, run_seed, outcome, training))
    return rows


def _seated(test: Any, learner: Any) -> Any:
    """``learner`` as the test world's learner seat: a mover world's product seat for a learner over its cells.

    A learner trained where no mover is (the train phase) keeps its Q-table
    over its own cells, as the paper's Dyna-Q does; the product world projects
    it onto (cell, movers) for the shields (:meth:`shieldgame.movers.MoverWorld.learner_seat`).
    """
    seat = getattr(test, "learner_seat", None)
    if callable(seat) and getattr(learner, "n_states", test.n_states) != test.n_states:
        return seat(learner)
    return learner


def execute_batch(runs: Sequence[RunSpec]) -> list[tuple[str, list[dict[str, Any]]]]:
    """Several runs in one task (a Ray task's unit of work): ``[(key, rows)]`` in the order given."""
    return [(run.key, execute_run(run)) for run in runs]


def outcome_from_row(row: dict[str, Any]) -> RunOutcome:
    """The :class:`~shieldgame.metrics.RunOutcome` a row was made from (what the reproduction's table and figures read)."""
    path = tuple(int(c) for c in str(row["path"]).split()) if row.get("path") not in (None, "") else ()
    return RunOutcome(
        steps=int(row["steps"]),
        optimal=None if row.get("optimal") in (None, "") else int(row["optimal"]),
        goal=bool(int(row["goal"])),
        collisions=int(row["collision"]),
        interventions=int(row["interventions"]),
        decision_seconds=float(row.get("decision_seconds") or 0.0),
        planned_steps=int(row["planned_steps"]),
        planned_seconds=float(row.get("planned_seconds") or 0.0),
        path=path,
        seed=int(row["run_seed"]),
        start=int(row["start"]),
        extra={"backups": int(row["backups"]), "sweeps": int(row["sweeps"])},
    )
