"""The ``mover-synthesis`` section: the exact controller of worlds with movers, from the compiled worklist."""

from __future__ import annotations

import time
from typing import Any

from .registry import section
from .timing import median_seconds

#: The issue's target: an 8x8 map with two adversarial movers (64^3 = 262,144 product states, 270,400 with
#: the contact values) synthesised in under 2 s.
MOVER_SYNTHESIS_TARGET_SECONDS = 2.0


def _open_grid(side: int) -> str:
    rows = ["S" + "." * (side - 1)] + ["." * side] * (side - 2) + ["." * (side - 1) + "G"]
    return "\n".join(rows) + "\n"


def _cases(side: int) -> list[tuple[str, list[Any]]]:
    """(what, movers): two chasers roaming the grid, and two confined to a row each (a domain that is not empty)."""
    from shieldgame.arenas.mover_maps import Mover

    centre = side * (side // 2) + side // 2
    row_a, row_b = side * 2, side * (side - 3)
    return [
        ("two free chasers", [Mover("chaser", (centre,)), Mover("chaser", (centre + 1,))]),
        (
            "two chasers, one row each",
            [
                Mover("chaser", (row_a + 1,), tuple(range(row_a, row_a + side))),
                Mover("chaser", (row_b + 2,), tuple(range(row_b, row_b + side))),
            ],
        ),
    ]


@section("mover-synthesis")
def bench_mover_synthesis(quick: bool) -> dict[str, Any]:
    """The worklist over predecessors against the fixed point over the explicit product (time, states, domain)."""
    from shieldgame import arenas
    from shieldgame.controller import SafetyController
    from shieldgame.mover_synthesis import synthesize
    from shieldgame.movers import MoverArena, grid_tables

    repeats = 3 if quick else 7
    small = arenas.from_map(_open_grid(3))
    synthesize(grid_tables(small, _cases(3)[0][1]))  # compile (or load from the cache) outside the timings
    rows = []
    for side in (6, 8):
        world = arenas.from_map(_open_grid(side))
        for what, movers in _cases(side):
            tables = grid_tables(world, movers)
            seconds, times, (domain, allowed) = median_seconds(lambda: synthesize(tables), repeats)
            cpu = time.process_time()
            synthesize(tables)
            cpu = time.process_time() - cpu  # on a loaded machine the wall time counts the waits for a core too
            row = {
                "side": side,
                "movers": what,
                "product_states": tables.n_states,
                "worklist_seconds": seconds,
                "worklist_seconds_min": min(times),
                "worklist_cpu_seconds": cpu,
                "domain_states": int(domain.sum()),
                "explicit_seconds": None,
            }
            if side == 6:  # the explicit product: its table alone is B x K = 25 successors a pair
                product = MoverArena(arenas.from_map(_open_grid(side)), movers, check_starts=False)
                explicit, _, ctrl = median_seconds(lambda: SafetyController.for_arena(product), 1 if quick else 3)
                row["explicit_seconds"] = explicit
                same = (ctrl.domain(0) == domain).all() and (ctrl.allowed_table(0) == allowed).all()
                row["explicit_equal"] = bool(same)
                product.close()
            rows.append(row)
    target = next(r for r in rows if r["side"] == 8 and r["movers"] == "two free chasers")
    return {
        "repeats": repeats,
        "rows": rows,
        "target_seconds": MOVER_SYNTHESIS_TARGET_SECONDS,
        "two_chasers_8x8_seconds": target["worklist_seconds"],
        "meets_target": target["worklist_seconds"] < MOVER_SYNTHESIS_TARGET_SECONDS,
    }


#: The issue's target: the occupancy shield's decision on a 32x32 map with 8 movers under 0.1 s.
OCCUPANCY_DECISION_TARGET_SECONDS = 0.1


def _lanes_world(side: int = 32) -> tuple[Any, list[Any], str]:
    """A ``side`` x ``side`` map with 8 movers: 4 patrols along rows (periods 12, 20, 30, 60) and 4 chasers in bands."""
    from shieldgame import arenas
    from shieldgame.arenas.mover_maps import Mover

    movers = []
    for k, length in enumerate((7, 11, 16, 31)):  # back and forth over `length` cells: period 2 * (length - 1)
        row = 4 + 7 * k
        cells = list(range(row * side, row * side + length))
        movers.append(Mover("patrol", tuple(cells + cells[-2:0:-1])))
    for k in range(4):
        top = (2 + 7 * k) * side
        movers.append(Mover("chaser", (top + 5 + 6 * k,), tuple(range(top, top + 2 * side))))
    return arenas.from_map(_open_grid(side)), movers, "4 patrols and 4 chasers in bands"


def _free_world(side: int = 32) -> tuple[Any, list[Any], str]:
    from shieldgame import arenas
    from shieldgame.arenas.mover_maps import Mover

    movers = [Mover("chaser", (side * (3 + 3 * k) + 4 * k + 2,)) for k in range(8)]
    return arenas.from_map(_open_grid(side)), movers, "8 chasers roaming the grid"


def _decisions(model: Any, world: Any, rng: Any, n: int) -> tuple[list[float], int]:
    """Times of ``n`` decisions at random learner cells and mover positions; how many allowed something."""
    times, allowed = [], 0
    free = [c for c in range(world.n_states) if not world.wall_mask[c]]
    for _ in range(n):
        positions = []
        for mover in model.movers:
            if mover.kind == "patrol":
                positions.append(int(rng.integers(len(mover.cells))))
            else:
                positions.append(int(rng.choice(mover.region or free)))
        learner = int(rng.choice(free))
        tic = time.perf_counter()
        mask = model.allowed(learner, positions, 0)
        times.append(time.perf_counter() - tic)
        allowed += bool(mask.any())
    return times, allowed


def _refusals(text: str) -> dict[str, Any]:
    """What the occupancy shield refuses that the exact game allows, on one mover map (states and pairs)."""
    from shieldgame import movers
    from shieldgame.agents.occupancy import positions_of
    from shieldgame.occupancy import OccupancyModel

    world = movers.from_map(text, check_starts=False)
    tic = time.perf_counter()
    exact = world.safety_controller()
    exact_seconds = time.perf_counter() - tic
    model = OccupancyModel.for_arena(world)
    counts = {"exact_states": 0, "occupancy_states": 0, "exact_pairs": 0, "occupancy_pairs": 0}
    times = []
    for p in range(world.n_states):
        positions, cell = positions_of(world, p), world.world_state(p)
        if positions is None or world.world.wall_mask[cell] or cell in world.mover_cells(p):
            continue  # a contact, a wall, a learner on a mover: no run is there
        ex = exact.allowed(p, 0)
        tic = time.perf_counter()
        oc = model.allowed(cell, positions, 0)
        times.append(time.perf_counter() - tic)
        counts["exact_states"] += int(ex.any())
        counts["occupancy_states"] += int(oc.any())
        counts["exact_pairs"] += int(ex.sum())
        counts["occupancy_pairs"] += int(oc.sum())
    world.close()
    refused = 1 - counts["occupancy_pairs"] / counts["exact_pairs"] if counts["exact_pairs"] else None
    return {
        **counts,
        "refused_pairs_fraction": refused,
        "exact_synthesis_seconds": exact_seconds,
        "product_states": world.n_states,
        "occupancy_decision_ms_median": 1e3 * float(sorted(times)[len(times) // 2]),
    }


#: the worlds of the refusal table: the paper's two, and small worlds where the shields differ
REFUSAL_MAPS = {
    "one chaser on a 6x6 grid": "@chaser: 21\nS.....\n......\n......\n......\n......\n.....G\n",
    "one chaser in a band of 2 rows, 6x6": "@chaser: 14 on 12-23\nS.....\n......\n......\n......\n......\n.....G\n",
    "a patrol and a chaser in a band, 6x6": "@patrol: 6-11, 10-7\n@chaser: 26 on 24-35\nS.....\n......\n......\n"
    "......\n......\n.....G\n",
    "two chasers in bands, walls, 6x6": "@chaser: 8 on 6-11\n@chaser: 27 on 24-29\nS..#..\n......\n..#...\n"
    "...#..\n......\n.#...G\n",
}


@section("occupancy-shield")
def bench_occupancy_shield(quick: bool) -> dict[str, Any]:
    """The occupancy shield: its decision on 32x32 with 8 movers, and what it refuses that the exact game allows."""
    import numpy as np

    from shieldgame import movers
    from shieldgame.arenas.mover_maps import mover_map_text
    from shieldgame.occupancy import OccupancyModel

    from .timing import stats_ms

    rng = np.random.default_rng(0)
    n = 30 if quick else 200
    decisions = []
    for make in (_lanes_world, _free_world):
        world, found, what = make()
        model = OccupancyModel(world, found)
        _decisions(model, world, rng, 2)  # compile (or load from the cache) outside the timings
        times, allowed = _decisions(model, world, rng, n)
        values = [len(m.cells) + 1 if m.kind == "patrol" else len(m.region or range(world.n_states)) + 1 for m in found]
        decisions.append(
            {
                "world": f"32x32, {what}",
                "period": model.period,
                **stats_ms(times),
                "decisions_with_an_allowed_action": allowed,
                "exact_product_states_log10": float(np.log10(world.n_states) + np.log10(values).sum()),
            }
        )
    refusals = {name: _refusals(mover_map_text(name, "test")) for name in movers.names()}
    refusals.update({name: _refusals(text) for name, text in REFUSAL_MAPS.items()})
    target = decisions[0]
    return {
        "decisions": decisions,
        "refusals": [{"world": k, **v} for k, v in refusals.items()],
        "target_seconds": OCCUPANCY_DECISION_TARGET_SECONDS,
        "lanes_32x32_decision_ms_median": target["median_ms"],
        "meets_target": max(d["max_ms"] for d in decisions) < 1e3 * OCCUPANCY_DECISION_TARGET_SECONDS,
    }


#: The issue's target: the predictive shield's decision at N = 2 on the exact product under 1 ms.
MOVER_DECISION_TARGET_MS = 1.0


@section("mover-decision")
def bench_mover_decision(quick: bool) -> dict[str, Any]:
    """The predictive shield (N = 0, 1, 2, K = 3000) over the exact product of paper-patrol and paper-chaser."""
    import numpy as np

    from shieldgame import movers
    from shieldgame.agents.base import deployment_copy
    from shieldgame.agents.shields import PredictiveConfig, PredictiveShield

    from .fixtures import synthetic_learner
    from .timing import stats_ms, time_in_turns

    rows = []
    for name in ("paper-patrol", "paper-chaser"):
        world = movers.make(name, "test", policy="chase")
        controller = world.safety_controller()
        train = movers.make(name, "train")
        seat = world.learner_seat(deployment_copy(synthetic_learner(train)))
        # every proposal in every state of the domain: the verified-safe check fails (and the shield plans)
        # where the proposal leads within the mover's reach
        cases = [(int(s), a) for s in np.flatnonzero(controller.domain(0)) for a in range(5)]
        shields = [
            PredictiveShield(controller, seat, PredictiveConfig(horizon=n, planning_steps=3000, seed=0))
            for n in (0, 1, 2)
        ]
        timings = time_in_turns([(shield, cases) for shield in shields], 0, 1 if quick else 3)
        for n, timing in zip((0, 1, 2), timings):
            rows.append(
                {
                    "world": name,
                    "product_states": world.n_states,
                    "N": n,
                    **{f"planned_{k}": v for k, v in stats_ms(timing["planned"]).items()},
                    "verified_median_ms": stats_ms(timing["fast"])["median_ms"],
                }
            )
        world.close()
        train.close()
    at_n2 = [r for r in rows if r["N"] == 2]
    worst = max(r["planned_median_ms"] or 0.0 for r in at_n2)
    return {
        "rows": rows,
        "target_ms": MOVER_DECISION_TARGET_MS,
        "n2_planned_median_ms_worst": worst,
        "meets_target": worst < MOVER_DECISION_TARGET_MS,
    }
