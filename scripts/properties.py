"""Safety properties over time: the predictive shield with Dyna-Q on three labelled worlds.

The worlds are map files with a property (``@property``): ``property-bomb``
(``G !(bomb & Y bomb & Y Y bomb)``: never on a bomb three steps running),
``property-keydoor`` (``G (door -> O key)``) and ``property-charger``
(``G O[<=7] charger``), and the PRISM model ``warehouse.prism`` (a robot
and a shutter that opens and closes at random; ``G !hazard`` over its
``"bad"`` label). As in the paper's Table II, Dyna-Q learns the world
without the property (its rewards do not mention it), then is deployed with
the property in force: unshielded (a violation ends the episode, as a
collision does), behind the fallback shield, and behind the predictive
shield (N = 0, 1, 2). The shields decide over the product of the world and
the property's automaton; the learner sees the world state only. Each run
is one episode from one start; the optimum is the shortest violation-free
path in the product.

Usage::

    shieldgame properties                  # every world, 10 seeds, into runs/properties/ (git-ignored)
    shieldgame properties --smoke          # one seed, one start per world (seconds)
    shieldgame properties --only property-bomb
    shieldgame properties --out results/properties   # the committed set

Writes ``properties.json`` (every run) and ``properties.md`` (the table) as a
result set (``properties.manifest.json`` last).
"""

from __future__ import annotations

import json
import sys
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np

from shieldgame.scripts.console import parser as command_parser
from shieldgame.scripts.options import add_memory_budget, check_budgets, output_path, planning_pairs, positive_int
from shieldgame.scripts.resultset import ResultSet, ResultSetError

__all__ = ["WORLDS", "METHODS", "DEFAULT_OUT", "product_optimum", "run_world", "summarise", "markdown", "main"]

WORLDS: tuple[str, ...] = ("property-bomb", "property-keydoor", "property-charger", "prism-warehouse")
#: the PRISM models among the worlds: (file in shieldgame.arenas' models folder, the property)
PRISM_WORLDS = {"prism-warehouse": ("warehouse.prism", "G !hazard")}
METHODS: tuple[str, ...] = ("dyna-q", "fallback-shield", "predictive-n0", "predictive-n1", "predictive-n2")
HORIZONS = {"predictive-n0": 0, "predictive-n1": 1, "predictive-n2": 2}
DEFAULT_OUT = Path("runs") / "properties"
FILES = ["properties.json", "properties.md"]
MAX_STEPS = 100
ROOT_SEED = 20240612


def product_optimum(product: Any, world_start: int) -> int | None:
    """The fewest steps from ``world_start`` to a goal through the product without a violation (None: none)."""
    succ, bad, goal = product.successors(), product.hazards(0), product.goal_mask
    first = product.start_state(world_start)
    if bad[first]:
        return None
    dist = {first: 0}
    queue = deque([first])
    while queue:
        p = queue.popleft()
        if goal[p]:
            return dist[p]
        for x in succ[p].ravel():
            if x >= 0 and not bad[x] and int(x) not in dist:
                dist[int(x)] = dist[p] + 1
                queue.append(int(x))
    return None


def _seed(*keys: int) -> int:
    return int(np.random.SeedSequence([ROOT_SEED, *keys]).generate_state(1)[0])


def _world(name: str, phase: str = "test") -> tuple[Any, str]:
    """A fresh arena of world ``name`` in ``phase`` (a map, or a PRISM model: the ``verify`` extra) and its property.

    A map is the same in both phases (the learner trains without its property); a PRISM model's training
    phase has nothing to avoid (``avoid=None``: its "bad" states are ordinary ones there).
    """
    from shieldgame import arenas

    if name in PRISM_WORLDS:
        path, formula = PRISM_WORLDS[name]
        avoid = '"bad"' if phase == "test" else None
        return arenas.from_prism(arenas.MODELS_DIR / path, avoid=avoid, max_steps=MAX_STEPS, name=name), formula
    world = arenas.make(name, phase="test", max_steps=MAX_STEPS)
    return world, world.safety_property


def _starts(world: Any) -> list[int]:
    cells = getattr(world, "start_cells", None)
    return [int(c) for c in (cells if cells is not None else world.initial_states)]


def _shield(method: str, controller: Any, learner: Any, seed: int, k: int) -> Any:
    from shieldgame.agents.shields import FallbackShield, PassThroughShield, PredictiveConfig, PredictiveShield

    if method == "dyna-q":
        return PassThroughShield()
    if method == "fallback-shield":
        return FallbackShield(controller)
    return PredictiveShield(
        controller, learner, PredictiveConfig(horizon=HORIZONS[method], planning_steps=k, seed=seed)
    )


def run_world(name: str, seeds: int, starts: int | None = None, k: int = 3000) -> list[dict[str, Any]]:
    """Every method on world ``name``: one run per seed, start and method (dicts of ``RunOutcome`` fields)."""
    from shieldgame import SafetyController, play
    from shieldgame.agents.base import deployment_copy
    from shieldgame.agents.dyna_q import DynaQ
    from shieldgame.game import env
    from shieldgame.metrics import outcome_of
    from shieldgame.product import Product, ProductArena

    world, formula = _world(name)
    product = Product(world, formula)
    controller = SafetyController.for_arena(world, ltl=formula)
    cells = _starts(world)[:starts]
    runs = []
    for seed in range(seeds):
        learner = DynaQ.for_arena(world, seed=_seed(WORLDS.index(name), seed, 0))
        learner.train(_world(name, "train")[0], seed=_seed(WORLDS.index(name), seed, 1))  # without the property
        for start in cells:
            optimal = product_optimum(product, start)
            for method in METHODS:
                run_seed = _seed(WORLDS.index(name), seed, 2, METHODS.index(method), start)
                arena = ProductArena(_world(name)[0], formula)
                player = arena.world_learner(deployment_copy(learner))
                shield = _shield(method, controller, player, run_seed, k)
                game = env(arena, controller=controller, enforce_safety=method != "dyna-q")
                trace = play(
                    game,
                    {"learner": player, "shield": shield},
                    episodes=1,
                    seed=run_seed,
                    starts=start,
                    max_cycles=MAX_STEPS,
                )
                game.close()
                arena.close()
                outcome = outcome_of(trace, optimal, seed=run_seed)
                runs.append(
                    {
                        "world": name,
                        "property": formula,
                        "method": method,
                        "seed": seed,
                        "start": start,
                        **outcome.to_dict(),
                        "stuck": outcome.stuck,
                        "success": outcome.success,
                        "ratio": outcome.ratio,
                    }
                )
    return runs


def summarise(runs: list[dict[str, Any]]) -> dict[str, dict[str, dict[str, Any]]]:
    """{world: {method: runs, success rate, violations, stuck, mean path ratio of the successes, ms per step}}."""
    out: dict[str, dict[str, dict[str, Any]]] = {}
    for world in dict.fromkeys(r["world"] for r in runs):
        out[world] = {}
        for method in METHODS:
            mine = [r for r in runs if r["world"] == world and r["method"] == method]
            if not mine:
                continue
            ratios = [r["ratio"] for r in mine if r["ratio"] is not None]
            steps = sum(r["steps"] for r in mine)
            out[world][method] = {
                "runs": len(mine),
                "success": sum(r["success"] for r in mine) / len(mine),
                "violations": sum(r["collisions"] for r in mine),
                "stuck": sum(r["stuck"] for r in mine),
                "ratio": float(np.mean(ratios)) if ratios else None,
                "ms_per_step": 1000 * sum(r["decision_seconds"] for r in mine) / max(steps, 1),
            }
    return out


def markdown(summary: dict[str, dict[str, dict[str, Any]]], formulas: dict[str, str]) -> str:
    """The table: per world and method, success rate, violations, stuck runs, path ratio, decision time."""
    lines = [
        "| world (property) | method | runs | success | violations | stuck | path ratio | ms / step |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for world, methods in summary.items():
        for method, row in methods.items():
            ratio = "-" if row["ratio"] is None else f"{row['ratio']:.2f}"
            lines.append(
                f"| {world} (`{formulas[world]}`) | {method} | {row['runs']} | {row['success']:.0%} | "
                f"{row['violations']} | {row['stuck']} | {ratio} | {row['ms_per_step']:.2f} |"
            )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = command_parser("properties", __doc__)
    parser.add_argument("--smoke", action="store_true", help="one seed, one start per world (seconds)")
    parser.add_argument("--seeds", type=positive_int, default=None, help="seeds per world (default 10, smoke 1)")
    parser.add_argument("--k", type=positive_int, default=3000, help="planning backups K of the predictive shield")
    parser.add_argument("--only", choices=WORLDS, default=None, help="run one world")
    parser.add_argument(
        "--out",
        type=output_path,
        default=DEFAULT_OUT,
        help="output folder (default: runs/properties under the current directory)",
    )
    add_memory_budget(parser)
    args = parser.parse_args(argv)
    check_budgets(parser, args, {"--k": planning_pairs(args.k)})
    argv = list(sys.argv[1:] if argv is None else argv)
    results = ResultSet(
        args.out, "properties", command=" ".join(["shieldgame properties", *argv]), options=vars(args), files=FILES
    )
    try:
        results.prepare()
    except (ResultSetError, ValueError) as err:
        parser.error(f"--out {str(args.out)!r}: {err}")
    seeds = args.seeds or (1 if args.smoke else 10)
    worlds = (args.only,) if args.only else WORLDS
    runs: list[dict[str, Any]] = []
    for name in worlds:
        runs.extend(run_world(name, seeds, 1 if args.smoke else None, args.k))
    summary = summarise(runs)
    formulas = {r["world"]: r["property"] for r in runs}
    table = markdown(summary, formulas)
    with results:
        results.add("properties.json", json.dumps({"summary": summary, "runs": runs}, indent=1).encode())
        results.add("properties.md", table.encode())
        manifest = results.commit()
    print(table, end="")
    print(f"properties: wrote {', '.join(str(p) for p in results.paths)} and {manifest}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
