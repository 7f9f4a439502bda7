"""Table II's methods on the mover arenas, paper-patrol and paper-chaser, both shield models.

    shieldgame movers table                     # 10 seeds, results/movers-style set in runs/movers/
    shieldgame movers table --smoke             # a minute: 1 seed, 2 starts, small K
    shieldgame movers table --seeds 20 --out results/movers

For ``paper-patrol`` (one patrol along the obstacle row) and ``paper-chaser``
(one chaser on it, moving at random or chasing the learner), from the
paper's start cells 1-3 and 8-10, each seed trains a Dyna-Q learner on the
train phase (no obstacles) and deploys it on the test phase with Table II's
methods:

* ``dyna-q``: unshielded; ``retrained-dyna-q``: Dyna-Q trained on the test
  world itself (it observes its cell and the mover's), unshielded;
* ``fallback-shield``: the exact shield of the movers' game (stop where the
  proposal is unsafe); ``fallback-occupancy``: the occupancy shield's;
* ``predictive-n0/n1/n2``: Algorithm 1 over the product, N = 0, 1, 2, the
  learner's Q and model over its own cell (the shield's values are
  Q(cell of p, a) and its model's next state the product state where the
  learner's recorded cell is reached and the mover stays, or, for the
  patrol, follows its route);
* ``optimal``: the fewest steps the learner can force to the goal without
  contact (``shieldgame.movers.guaranteed_steps``: the shortest path over
  (cell, phase) for the patrol, the attractor against every chaser move).

Per method: success, collisions, stuck (the 100-step limit ran out), steps
to the goal over the successful runs, the ratio of those steps over the
optimum (the patrol: the product world's optimum), and the decision time of
the predictive shield's planned steps. The result set holds
``movers.json`` (every run), ``movers.md`` (the table) and ``movers.png`` (its figure).
"""

from __future__ import annotations

import statistics
import time
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["CASES", "METHODS", "run_case", "table", "main"]

#: (arena, how its chaser moves): the patrol has its schedule
CASES = (("paper-patrol", "schedule"), ("paper-chaser", "random"), ("paper-chaser", "chase"))
METHODS = (
    "dyna-q",
    "retrained-dyna-q",
    "fallback-shield",
    "fallback-occupancy",
    "predictive-n0",
    "predictive-n1",
    "predictive-n2",
    "optimal",
)
#: the paper's start cells 1-3 and 8-10, 0-based
STARTS = (0, 1, 2, 7, 8, 9)
MAX_STEPS = 100


def _seed(*keys: int) -> int:
    return int(np.random.SeedSequence([20261222, *keys]).generate_state(1)[0])


def _shield(method: str, world: Any, controller: Any, seat: Any, k: int, seed: int) -> tuple[Any, bool]:
    """(the shield player of ``method``, whether the game enforces its safe set)."""
    from shieldgame.agents.occupancy import OccupancyShield
    from shieldgame.agents.shields import FallbackShield, PassThroughShield, PredictiveConfig, PredictiveShield

    if method in ("dyna-q", "retrained-dyna-q"):
        return PassThroughShield(), False
    if method == "fallback-shield":
        return FallbackShield(controller), True
    if method == "fallback-occupancy":
        return OccupancyShield(world), True
    return PredictiveShield(
        controller, seat, PredictiveConfig(horizon=int(method[-1]), planning_steps=k, seed=seed)
    ), True


def _run(
    world: Any, controller: Any, learner: Any, method: str, start: int, seed: int, k: int, product_learner: bool
) -> dict[str, Any]:
    import shieldgame
    from shieldgame.agents.base import deployment_copy
    from shieldgame.episode_loop import play

    seat = deployment_copy(learner) if product_learner else world.learner_seat(deployment_copy(learner))
    shield, enforce = _shield(method, world, controller, seat, k, seed)
    game = shieldgame.env(world, controller=controller, enforce_safety=enforce)
    records = list(
        play(game, {"learner": seat, "shield": shield}, episodes=1, seed=seed, starts=start, max_cycles=MAX_STEPS)
    )
    game.close()
    planned = [r.shield_seconds for r in records if r.diagnostics.get("planned")]
    goal = any(r.goal for r in records)
    collisions = sum(r.collision for r in records)
    return {
        "method": method,
        "start": start,
        "seed": seed,
        "steps": len(records),
        "goal": goal,
        "collisions": collisions,
        "stuck": not goal and not collisions,
        "interventions": sum(r.intervened for r in records),
        "planned_seconds": planned,
        "shield_seconds": [r.shield_seconds for r in records],
    }


def _optimal_run(start: int, seed: int, best: int) -> dict[str, Any]:
    """The ``optimal`` row's run: the fewest steps the learner can force (``best``; -1: none)."""
    return {
        "method": "optimal",
        "start": start,
        "seed": seed,
        "steps": best,
        "goal": best >= 0,
        "collisions": 0,
        "stuck": best < 0,
        "interventions": 0,
        "planned_seconds": [],
        "shield_seconds": [],
    }


def run_case(
    arena: str,
    policy: str,
    seed: int,
    *,
    k: int = 3000,
    starts: tuple[int, ...] = STARTS,
    retrain_episodes: int | None = None,
) -> list[dict[str, Any]]:
    """Every method of ``METHODS`` on one case (arena, mover policy) for one seed, from every start."""
    from shieldgame import movers
    from shieldgame.agents.dyna_q import DynaQ, DynaQConfig

    case = CASES.index((arena, policy))
    world = movers.make(arena, "test", policy="random" if policy == "schedule" else policy)
    controller = world.safety_controller()
    optimum = movers.guaranteed_steps(world)
    train = movers.make(arena, "train")
    learner = DynaQ.for_arena(train, seed=_seed(case, seed, 0))
    learner.train(train, seed=_seed(case, seed, 0))
    config = DynaQConfig() if retrain_episodes is None else DynaQConfig(episodes=retrain_episodes)
    retrained = DynaQ.for_arena(world, config, seed=_seed(case, seed, 1))
    retrained.train(world, seed=_seed(case, seed, 1))
    out = []
    for start in starts:
        best = int(optimum[world.start_state(start)])
        for method in METHODS:
            if method == "optimal":
                out.append(_optimal_run(start, seed, best))
                continue
            who = retrained if method == "retrained-dyna-q" else learner
            # one seed for every method of a (seed, start): the mover draws the same moves wherever the
            # learner's path leaves them the same, so the methods are compared on the same play
            run = _run(
                world,
                controller,
                who,
                method,
                start,
                _seed(case, seed, 2, start),
                k,
                product_learner=method == "retrained-dyna-q",
            )
            run["optimal"] = best
            out.append(run)
    train.close()
    world.close()
    return out


def _row(runs: list[dict[str, Any]], optimal: bool) -> dict[str, Any]:
    n = len(runs)
    wins = [r for r in runs if r["goal"] and not r["collisions"]]
    planned = [s for r in runs for s in r["planned_seconds"]]
    ratios = [r["steps"] / r["optimal"] for r in wins if r.get("optimal", 0) > 0]
    return {
        "runs": n,
        "success": len(wins) / n,
        "collisions": sum(r["collisions"] > 0 for r in runs) / n,
        "stuck": sum(r["stuck"] for r in runs) / n,
        "steps_to_goal": statistics.mean(r["steps"] for r in wins) if wins else None,
        "ratio": statistics.mean(ratios) if ratios and optimal else None,
        "planned_ms_median": 1e3 * statistics.median(planned) if planned else None,
        "planned_steps": len(planned),
    }


def table(runs: dict[str, list[dict[str, Any]]]) -> tuple[dict[str, Any], str]:
    """(the rows by case and method, the Markdown table) of every case's runs."""
    rows: dict[str, Any] = {}
    lines = [
        "| world | mover | method | success | collisions | stuck | steps to goal | ratio to optimum | "
        "planned decision (ms, median) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for key, case_runs in runs.items():
        arena, policy = key.split("/")
        for method in METHODS:
            row = _row([r for r in case_runs if r["method"] == method], optimal=arena == "paper-patrol")
            rows[f"{key}/{method}"] = row
            fmt = lambda v, spec: "-" if v is None else format(v, spec)  # noqa: E731
            lines.append(
                f"| {arena} | {policy} | {method} | {row['success']:.0%} | {row['collisions']:.0%} | "
                f"{row['stuck']:.0%} | {fmt(row['steps_to_goal'], '.1f')} | {fmt(row['ratio'], '.2f')} | "
                f"{fmt(row['planned_ms_median'], '.2f')} |"
            )
    return rows, "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    """``shieldgame movers table``: run the cases, write the result set, print the table."""
    import json

    from shieldgame.scripts.console import parser as command_parser
    from shieldgame.scripts.mover_figure import figure
    from shieldgame.scripts.options import add_memory_budget, check_budgets, output_path, planning_pairs, positive_int
    from shieldgame.scripts.resultset import ResultSet, ResultSetError

    parser = command_parser("movers table", __doc__)
    parser.add_argument("--seeds", type=positive_int, default=10, help="seeds per case (default: %(default)s)")
    parser.add_argument("--k", type=positive_int, default=3000, help="planning backups K (default: %(default)s)")
    parser.add_argument("--smoke", action="store_true", help="1 seed, 2 starts, K = 100, a short retraining")
    parser.add_argument(
        "--out", type=output_path, default=Path("runs") / "movers", help="output folder (default: %(default)s)"
    )
    add_memory_budget(parser)
    args = parser.parse_args(argv)
    check_budgets(parser, args, {"--k": planning_pairs(args.k)})
    seeds, k, starts, episodes = (1, 100, STARTS[:2], 50) if args.smoke else (args.seeds, args.k, STARTS, None)
    options = {"seeds": seeds, "k": k, "starts": list(starts), "retrain_episodes": episodes, "max_steps": MAX_STEPS}
    result = ResultSet(
        args.out,
        "movers",
        command=" ".join(["shieldgame movers table", *(argv or [])]),
        options=options,
        files=["movers.json", "movers.md", "movers.png"],
    )
    try:
        result.prepare()
    except ResultSetError as err:
        parser.error(f"--out {str(args.out)!r}: {err}")
    tic = time.perf_counter()
    runs = {
        f"{arena}/{policy}": [
            r
            for seed in range(seeds)
            for r in run_case(arena, policy, seed, k=k, starts=starts, retrain_episodes=episodes)
        ]
        for arena, policy in CASES
    }
    rows, text = table(runs)
    seconds = time.perf_counter() - tic
    with result:
        result.add(
            "movers.json",
            json.dumps({"options": options, "rows": rows, "runs": runs, "seconds": seconds}, indent=1).encode(),
        )
        result.add("movers.md", text.encode())
        result.add("movers.png", lambda handle: figure(rows, handle), optional=True)
        result.commit()
    print(text)
    print(f"{seconds:.0f} s; wrote {args.out}")
    return 0
