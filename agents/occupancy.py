"""The occupancy shield as a shield player: a_safe from where the movers can be, re-observed every step.

:class:`OccupancyShield` plays the shield seat of a mover world
(:class:`shieldgame.movers.MoverArena`): at every step it reads the product
state of its observation as the learner's cell and the movers' positions
(a chaser's cell, a patrol's phase), computes the occupancy shield's safe
actions from them (:class:`shieldgame.occupancy.OccupancyModel`; its
soundness and recursive feasibility are argued there) and applies the
proposal where it is allowed, else stop where allowed, else the first
allowed action. It holds no table over the product: what it computes is of
the learner's cells × the occupancy's horizon.

In a MiniGrid Dynamic-Obstacles world
(:class:`shieldgame.arenas.minigrid_dynamic.DynamicObstaclesArena`) the state
is the agent's (cell, heading) and the shield reads the balls' cells from
the world at every step (:class:`shieldgame.ball_occupancy.BallOccupancy`).
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import Any

from shieldgame.arenas.base import integer
from shieldgame.ball_occupancy import BallOccupancy
from shieldgame.occupancy import OccupancyModel
from shieldgame.protocol import Outcome

__all__ = ["OccupancyShield", "positions_of"]


def positions_of(arena: Any, state: int) -> tuple[int, ...] | None:
    """The movers' positions in product state ``state`` of a mover world (None: a contact state)."""
    out = []
    for component, value in zip(arena.components, arena.values(state)):
        cell = component.cell(value)
        if cell is None:
            return None
        out.append(int(value) if component.mover.kind == "patrol" else cell)
    return tuple(out)


class OccupancyShield:
    """The occupancy shield in the shield seat of ``arena`` (a MoverArena); see the module docstring.

    Args:
        arena: the mover world whose product states the shield observes, or a
            MiniGrid Dynamic-Obstacles arena
            (:class:`shieldgame.arenas.minigrid_dynamic.DynamicObstaclesArena`), whose
            state is the agent's and whose balls the shield reads from the world at every step.
        model: the occupancy model (default: that of the arena's grid and movers,
            :class:`~shieldgame.ball_occupancy.BallOccupancy` for the balls).
    """

    def __init__(self, arena: Any, model: Any = None) -> None:
        balls = hasattr(getattr(arena, "unwrapped", arena), "ball_cells")
        if not balls and (not hasattr(arena, "movers") or not hasattr(arena, "components")):
            raise TypeError(
                f"arena must be a MoverArena (shieldgame.movers) or a DynamicObstaclesArena, got {type(arena).__name__}"
            )
        self.arena = getattr(arena, "unwrapped", arena) if balls else arena
        self._balls = balls
        if model is None:
            model = BallOccupancy(self.arena) if balls else OccupancyModel.for_arena(arena)
        self.model = model
        self.last_diagnostics: dict[str, Any] = {}

    def reset(self, *, seed: int | None = None) -> None:
        """Nothing to reset (the shield is deterministic)."""

    def act(self, observation: Mapping[str, Any]) -> int:
        try:
            state, proposed, t = (int(v) for v in observation["observation"])
        except (KeyError, TypeError, ValueError):
            raise ValueError(
                f"a shield observation is {{'observation': [state, proposed, t], ...}}, got {observation!r}"
            ) from None
        return self.act_on(state, proposed, t)

    def act_on(self, state: int, proposed: int, t: int) -> int:
        """What :meth:`act` answers on the observation ``[state, proposed, t]``."""
        start = time.perf_counter()
        state = integer(state, "state", minimum=0, maximum=self.arena.n_states - 1)
        learner, positions = self._observed(state)
        applied = self.model.a_safe(learner, positions, proposed, t)
        reason = "safe" if applied == proposed else "replaced: the movers may be there"
        self.last_diagnostics = {"reason": reason, "planned": False, "seconds": time.perf_counter() - start}
        return applied

    def _observed(self, state: int) -> tuple[int, tuple[int, ...]]:
        """(the learner's cell or state, the movers' positions) the shield reads for ``state``."""
        if self._balls:
            # the balls are not in the state index: they are read from the world, where they are now
            if state != self.arena.state:
                raise ValueError(
                    f"state {state} is not the world's current state {self.arena.state}: "
                    "the occupancy shield reads the balls where they are now"
                )
            return state, tuple(self.arena.ball_cells)
        positions = positions_of(self.arena, state)
        if positions is None:
            raise ValueError(f"state {state} is a contact: the occupancy shield has nothing to allow")
        return self.arena.world_state(state), positions

    def observe(self, outcome: Outcome) -> None:
        """The occupancy shield learns nothing: it re-reads the movers' positions every step."""

    def __repr__(self) -> str:
        return f"OccupancyShield({self.model!r})"
