"""The whole check of a grid before its first run: its size, and every learner, shield and start in every world.

:func:`shieldgame.scripts.sweep_grid.parse_grid` checks the file's shape;
:func:`check_grid` checks what only the worlds can tell, in the driver,
before any run executes (so no worker meets a configuration it refuses after
others have run):

* the size: the runs (trainings) and the deployments (rows) are counted from
  the grid's entries, without making them, and refused past
  :data:`~shieldgame.scripts.sweep_spec.MAX_RUNS` and
  :data:`~shieldgame.scripts.sweep_spec.MAX_ROWS`;
* every learner configuration is built for every world (its options checked
  by the learner's own config), and every shield configuration with it (the
  shield's options, and the predictive shield's K sampled pairs against the
  memory budget);
* every start cell is a cell of the world's test phase, and, for the shields
  the game enforces, in dom(C_0) (elsewhere no strategy keeps the learner
  safe, and the game refuses the deployment); for a ``risk_budget`` shield,
  a start whose least achievable risk fits the budget instead;
* a learner that trains under a shield (``train_shield``) has a training
  phase whose known start cells are all in dom(C_0) there.
"""

from __future__ import annotations

from typing import Any

from shieldgame.scripts.sweep_grid import MAX_ROWS, MAX_RUNS, Grid, GridError, RunSpec

__all__ = ["count_runs", "check_grid"]


def count_runs(grid: Grid) -> int:
    """How many runs ``grid`` holds, counted from its entries (the runs are not made)."""
    per_world = 0
    for learner in grid.learners:
        if any(s.applies_to(learner) for s in grid.shields):
            per_world += len(grid.seeds) if learner.seeds is None else min(learner.seeds, len(grid.seeds))
    return len(grid.worlds) * per_world


def _starts(grid: Grid, world: str) -> list[int]:
    from shieldgame.scripts.sweep_runs import world_starts

    probe = RunSpec(world, grid.learners[0], 0, grid.shields, grid.protocol)
    try:
        return world_starts(world, probe)
    except ValueError as err:
        raise GridError(f"{grid.source}: [protocol] starts: {err}") from None


def _check_size(grid: Grid) -> None:
    runs = count_runs(grid)
    if runs == 0:
        raise GridError(f"{grid.source}: the grid has no runs (every learner has 0 seeds, or no shield applies to it)")
    if runs > MAX_RUNS:
        raise GridError(
            f"{grid.source}: {runs:,} runs; a grid holds at most {MAX_RUNS:,} runs (split it, or "
            "use fewer seeds or axis values)"
        )
    rows = 0
    for world in grid.worlds:
        starts = len(_starts(grid, world))
        for learner in grid.learners:
            seeds = len(grid.seeds) if learner.seeds is None else min(learner.seeds, len(grid.seeds))
            rows += seeds * starts * sum(1 for s in grid.shields if s.applies_to(learner))
    if rows > MAX_ROWS:
        raise GridError(
            f"{grid.source}: {rows:,} deployments; a grid holds at most {MAX_ROWS:,} rows (split it, "
            "or use fewer seeds, starts or shield configurations)"
        )


def _refusal(err: BaseException) -> str:
    return f"{type(err).__name__}: {err}" if not isinstance(err, ValueError) else str(err)


def _check_world(grid: Grid, world: str) -> None:
    from shieldgame import SafetyController
    from shieldgame.agents import make_learner
    from shieldgame.scripts import arena_ids
    from shieldgame.scripts.sweep_runs import _seated

    test = arena_ids.make(world, phase=grid.protocol.test_phase)
    controller = SafetyController.for_arena(test)
    _check_starts(grid, world, test, controller)
    budgets = _check_budgets(grid, world, test)
    trains: dict[str, Any] = {}
    learners_seen: set[Any] = set()
    shields_seen: set[Any] = set()
    for spec in grid.learners:
        phase = spec.train_phase or grid.protocol.train_phase
        if (spec.kind, spec.options, phase) in learners_seen:  # one check per distinct configuration
            continue
        learners_seen.add((spec.kind, spec.options, phase))
        if phase not in trains:
            trains[phase] = arena_ids.make(world, phase=phase)
        if (spec.train_shield or grid.protocol.train_shield) != "none":
            _check_training_starts(grid, world, spec, trains[phase])
        if spec.kind == "qnetwork":  # one line naming the extra, not an ImportError
            from shieldgame.scripts.console import require_extra

            require_extra("torch", "torch", command="sweep", what=f"[[learner]] {spec.name!r} (qnetwork)")
        try:
            learner = make_learner(spec.kind, trains[phase], seed=0, **spec.option_dict)
        except (ValueError, TypeError, OverflowError) as err:
            raise GridError(f"{grid.source}: [[learner]] {spec.name!r} in {world}: {_refusal(err)}") from None
        _check_shields(grid, world, spec, _seated(test, learner), controller, budgets, shields_seen)


def _check_starts(grid: Grid, world: str, test: Any, controller: Any) -> None:
    """Every start cell exists in ``world`` and, when a shield is enforced, lies in dom(C_0)."""
    enforced = any(s.enforce and s.risk_budget is None for s in grid.shields)
    for start in _starts(grid, world):
        try:
            test.reset(options={"start": int(start)})
        except (ValueError, TypeError) as err:
            raise GridError(f"{grid.source}: [protocol] starts: cell {start} in {world}: {_refusal(err)}") from None
        # a mover world's start is a cell; its state is the product's (cell, the movers' start)
        state = test.start_state(int(start)) if callable(getattr(test, "start_state", None)) else int(start)
        if enforced and not controller.in_domain(state, 0):
            raise GridError(
                f"{grid.source}: [protocol] starts: cell {start} of {world} is not in dom(C_0): no "
                "strategy keeps it safe, so a shield cannot deploy from it"
            )


def _check_budgets(grid: Grid, world: str, test: Any) -> dict[float, Any]:
    """Each ``risk_budget`` shield's controller over the test world; a start it cannot afford is refused."""
    from shieldgame.scripts.sweep_runs import deployment_controller

    budgets: dict[float, Any] = {}
    for shield in grid.shields:
        if shield.risk_budget is None:
            continue
        try:
            controller = deployment_controller(shield, test, None, budgets)
            for start in _starts(grid, world):
                controller.check_start(int(start), 0)
        except (ValueError, TypeError) as err:
            raise GridError(f"{grid.source}: [[shield]] {shield.name!r} in {world}: {_refusal(err)}") from None
    return budgets


def _check_training_starts(grid: Grid, world: str, spec: Any, train: Any) -> None:
    """A learner trained under a shield starts its episodes where one keeps it safe (every known start in dom(C_0))."""
    from shieldgame import SafetyController
    from shieldgame.starts import known_starts

    controller = SafetyController.for_arena(train)
    bad = [
        int(s) for s in known_starts(getattr(train, "unwrapped", train)) or () if not controller.in_domain(int(s), 0)
    ]
    if bad:
        raise GridError(
            f"{grid.source}: [[learner]] {spec.name!r} in {world}: it trains under a shield, and the training "
            f"phase's start cells {bad} are not in dom(C_0): no strategy keeps a learner safe from them"
        )


def _check_shields(
    grid: Grid, world: str, spec: Any, learner: Any, controller: Any, budgets: dict[float, Any], seen: set[Any]
) -> None:
    """Every shield configuration that deploys after ``spec`` can be made (once per configuration and learner kind)."""
    from shieldgame.arenas.budget import check_fits
    from shieldgame.scripts.options import planning_pairs
    from shieldgame.scripts.sweep_runs import _shield

    for shield in grid.shields:
        if not shield.applies_to(spec) or (shield.kind, shield.options, spec.kind) in seen:
            continue
        seen.add((shield.kind, shield.options, spec.kind))
        try:
            steps = shield.option_dict.get("planning_steps")
            if shield.kind == "predictive" and isinstance(steps, int) and not isinstance(steps, bool):
                _, each, what = planning_pairs(steps)
                check_fits(f"planning_steps {steps:,} ({what})", steps * each)
            over = controller if shield.risk_budget is None else budgets[shield.risk_budget]
            _shield(shield, over, learner, 0)
        except (ValueError, TypeError, OverflowError) as err:
            raise GridError(
                f"{grid.source}: [[shield]] {shield.name!r} with {spec.name!r} in {world}: {_refusal(err)}"
            ) from None


def check_grid(grid: Grid) -> None:
    """Refuse (GridError naming the file and the entry) a grid that any of its runs would refuse, before any run."""
    _check_size(grid)
    for world in grid.worlds:
        _check_world(grid, world)
