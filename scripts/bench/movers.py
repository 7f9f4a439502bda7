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
        ("two chasers, one row each", [Mover("chaser", (row_a + 1,), tuple(range(row_a, row_a + side))),
                                       Mover("chaser", (row_b + 2,), tuple(range(row_b, row_b + side)))]),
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
            row = {"side": side, "movers": what, "product_states": tables.n_states, "worklist_seconds": seconds,
                   "worklist_seconds_min": min(times), "worklist_cpu_seconds": cpu,
                   "domain_states": int(domain.sum()), "explicit_seconds": None}
            if side == 6:  # the explicit product: its table alone is B x K = 25 successors a pair
                product = MoverArena(arenas.from_map(_open_grid(side)), movers, check_starts=False)
                explicit, _, ctrl = median_seconds(lambda: SafetyController.for_arena(product), 1 if quick else 3)
                row["explicit_seconds"] = explicit
                same = (ctrl.domain(0) == domain).all() and (ctrl.allowed_table(0) == allowed).all()
                row["explicit_equal"] = bool(same)
                product.close()
            rows.append(row)
    target = next(r for r in rows if r["side"] == 8 and r["movers"] == "two free chasers")
    return {"repeats": repeats, "rows": rows, "target_seconds": MOVER_SYNTHESIS_TARGET_SECONDS,
            "two_chasers_8x8_seconds": target["worklist_seconds"],
            "meets_target": target["worklist_seconds"] < MOVER_SYNTHESIS_TARGET_SECONDS}
