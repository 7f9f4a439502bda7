"""The world a teaching page plays and draws: a grid, or a product of a grid (movers, a clock).

The pages (:mod:`shieldgame.scripts.html_pages`) draw a grid map. The world
they play is that grid itself, or a product over it: a mover world
(:class:`shieldgame.movers.MoverArena`, whose state is the learner's cell
and the movers' values) or a grid whose hazards repeat (``@timed ... every
P``), played over the product of its cells and its clock with the property
``G !hazard``. :class:`PageWorld` holds both and translates: a product state
to the learner's cell and the movers' cells, a start cell to the product
state a run starts in, the learner to a seat that observes its cell.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from shieldgame import SafetyController
from shieldgame.product import Product, ProductArena

__all__ = ["PageWorld", "page_world"]

#: the most successor entries of a product the play page carries (its tables are JSON)
MAX_PRODUCT_ENTRIES = 400_000


class PageWorld:
    """The arena a page plays (``world``), the grid it draws (``grid``) and the controller over the world's states.

    Args:
        arena: a grid arena, a mover world or any product arena over a grid.
        controller: the controller over ``arena``'s states (default: the
            maximal one; a mover world's own).
    """

    def __init__(self, arena: Any, controller: SafetyController | None = None) -> None:
        base = getattr(arena, "unwrapped", arena)
        self.owned = False
        if isinstance(base, Product):
            if not isinstance(base, ProductArena):
                raise TypeError(f"the pages play an arena; {base!r} is a product without one (use ProductArena)")
            self.world, self.grid = base, getattr(base.world, "unwrapped", base.world)
        elif getattr(base, "hazards_period", 1) > 1:  # hazards that repeat: over the cells and the clock
            self.world, self.grid, self.owned = ProductArena(base, "G !hazard"), base, True
        else:
            self.world, self.grid = base, base
        if not hasattr(self.grid, "layout") or not hasattr(self.grid, "tabular_dynamics"):
            raise TypeError(f"the HTML pages draw grid arenas (with a layout and tabular dynamics), got {self.grid!r}")
        if controller is None:
            own = getattr(self.world, "safety_controller", None)
            controller = own() if callable(own) else SafetyController.for_arena(self.world)
        self.controller = controller

    @property
    def product(self) -> bool:
        """Whether the world's states are product states (not the grid's cells)."""
        return self.world is not self.grid

    def cell(self, state: int) -> int:
        """The learner's cell in world state ``state``."""
        return self.world.world_state(state) if self.product else int(state)

    def movers(self, state: int) -> list[int | None]:
        """The movers' cells in world state ``state`` (None for one that met the learner); [] without movers."""
        cells = getattr(self.world, "mover_cells", None)
        return [None if c is None else int(c) for c in cells(state)] if callable(cells) else []

    def start(self, cell: int) -> int:
        """The world state a run that starts in ``cell`` starts in."""
        return self.world.start_state(cell) if self.product else int(cell)

    def seat(self, player: Any) -> Any:
        """``player`` (over the grid's cells) in the world's learner seat."""
        return self.world.world_learner(player) if self.product else player

    def starts(self) -> list[int]:
        """The grid's start cells in the controller's domain at t = 0."""
        return [int(s) for s in self.grid.start_cells if self.controller.in_domain(self.start(int(s)), 0)]

    def domain0(self) -> str:
        """'1' for each cell whose start state is in dom(C_0), '0' otherwise."""
        walls = self.grid.wall_mask
        return "".join(
            "1" if not walls[c] and self.controller.in_domain(self.start(c), 0) else "0"
            for c in range(self.grid.n_states)
        )

    def close(self) -> None:
        """Release the grid where this page built the product over it."""
        if self.owned:
            self.world.close()

    def product_dynamics(self) -> dict[str, Any]:
        """What the play page steps a product with: successors, cells, movers, violations, goals, a_safe."""
        controller = self.controller
        if controller.horizon != 0:
            raise ValueError(f"the product's safe sets change with time (T={controller.horizon}); expected none")
        successors = controller.model.successors
        if successors.size > MAX_PRODUCT_ENTRIES:
            raise ValueError(
                f"the product of {self.grid.name!r} has {successors.size:,} successor entries; the play page "
                f"carries at most {MAX_PRODUCT_ENTRIES:,}"
            )
        table = controller.safe_action_table(0)
        final = self.world.layers[-1].final
        return {
            "product": True,
            "pnext": [[[int(x) for x in row if x >= 0] for row in pair] for pair in successors],
            "cell": [int(c) for c in self.world.world_of],
            "mcells": [self.movers(p) for p in range(self.world.n_states)],
            "bad": "".join("1" if b else "0" for b in self.world.hazards(0)),
            "final": "".join("1" if f else "0" for f in np.asarray(final)),
            "start_of": [self.start(c) for c in range(self.grid.n_states)],
            "safe": ["".join("x" if a < 0 else str(int(a)) for a in table.reshape(-1))],
        }


def page_world(arena: Any, controller: SafetyController | None = None) -> PageWorld:
    """``arena`` as a :class:`PageWorld` (one passes through, its controller kept)."""
    return arena if isinstance(arena, PageWorld) else PageWorld(arena, controller)
