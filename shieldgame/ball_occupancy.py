"""The occupancy shield of MiniGrid's Dynamic-Obstacles: where the balls can be, re-observed every step.

The joint configurations of MiniGrid's balls (:mod:`shieldgame.arenas.minigrid_dynamic`)
are far too many for the exact game (16x16 with 8 balls: about 10^18 of them
for each of the agent's 784 states), so the shield predicts each ball's
occupancy from where it is seen now, as :mod:`shieldgame.occupancy` does
for the grid worlds' chasers, under MiniGrid's own rules:

**The occupancy.** A ball in cell m jumps to a cell of its 3x3
neighbourhood that is free in the room (no wall, no goal; the other balls
and the agent only narrow its choice further) or stays, so i steps later it
is in ``O(i) = {c : d(m, c) <= i}``, d the number of such jumps (king moves
over the room's free cells). O(0) is the cell it is seen in. O(i) stops
growing at the farthest free cell: the horizon is that many layers, the
last repeating.

**The hazard.** MiniGrid ends the episode when the agent moves forward into
a cell that held a ball (or a wall) at the step's start: at time i the pair
(s, forward) is a hazard when the cell ahead of s is a wall or in some
ball's O(i). Nothing else is (a ball never enters the agent's cell; a turn
never collides). The safe sets are computed over the agent's states and
that time, backward: ``D_i = goal ∪ {s : some a is no hazard at i and leads
into D_{i+1}}``, the last layer a greatest fixed point. ``C(s)`` now is the
actions that are no hazard at time 0 and lead into D_1.

**Soundness.** The shield reads the balls at every step's start, so O(0)
is where they are: an allowed forward faces a cell that is no wall and
holds no ball, and MiniGrid's collision rule reads exactly that cell.

**Recursive feasibility.** The turns are never hazards and keep the agent
in its state's cell, so every state the agent can stand on is in every D_i:
the shield always allows both turns, and the domain is every standable
state. (The horizon's layers are computed all the same and come out full,
which the tests check: under MiniGrid's rules the occupancy beyond O(0)
never narrows C, and this shield allows exactly what the exact game over
the product allows.)
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numba
import numpy as np

from shieldgame.arenas.base import integer

__all__ = ["BallOccupancy"]

_NEVER = 1 << 30
#: the forward action's index (MiniGrid's)
FORWARD = 2


@numba.njit(cache=True)
def _arrival(jumps: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """int64 (C,): breadth-first jumps from every ball's cell at once (``_NEVER`` where none arrives)."""
    out = np.full(jumps.shape[0], _NEVER, dtype=np.int64)
    queue = np.empty(jumps.shape[0], dtype=np.int64)
    tail = 0
    for c in cells:
        if out[c] != 0:
            out[c] = 0
            queue[tail] = c
            tail += 1
    head = 0
    while head < tail:
        c = queue[head]
        head += 1
        for k in range(jumps.shape[1]):
            c2 = jumps[c, k]
            if c2 >= 0 and out[c2] == _NEVER:
                out[c2] = out[c] + 1
                queue[tail] = c2
                tail += 1
    return out


@numba.njit(cache=True)
def _layer(succ, standable, goal, wall_ahead, ahead, arrival, i, inside_next, out):
    """``out[s]``: s is standable and a goal, or has an action that is no hazard at time i into ``inside_next``;
    returns whether ``out`` changed."""
    changed = False
    for s in range(succ.shape[0]):
        ok = standable[s] and goal[s]
        if standable[s] and not ok:
            for a in range(succ.shape[1]):
                s2 = succ[s, a]
                if s2 < 0 or wall_ahead[s, a] or not inside_next[s2]:
                    continue
                if a == FORWARD and ahead[s] >= 0 and arrival[ahead[s]] <= i:
                    continue
                ok = True
                break
        if out[s] != ok:
            out[s] = ok
            changed = True
    return changed


@numba.njit(cache=True)
def _domains(succ, standable, goal, wall_ahead, ahead, arrival, last):
    """bool (last + 1, S): D_0 .. D_last, the last a greatest fixed point (the occupancy is constant from there)."""
    inside = np.ones((last + 1, succ.shape[0]), dtype=np.bool_)
    while _layer(succ, standable, goal, wall_ahead, ahead, arrival, last, inside[last], inside[last]):
        pass
    for i in range(last - 1, -1, -1):
        _layer(succ, standable, goal, wall_ahead, ahead, arrival, i, inside[i + 1], inside[i])
    return inside


class BallOccupancy:
    """The occupancy shield's model of a Dynamic-Obstacles arena (see the module docstring).

    Args:
        arena: a :class:`shieldgame.arenas.minigrid_dynamic.DynamicObstaclesArena`.

    A *position* of the balls is one cell per ball (``arena.ball_cells``).
    :meth:`allowed` gives C now for the agent's state, :meth:`domains` the
    safe sets over the horizon.
    """

    def __init__(self, arena: Any) -> None:
        base = getattr(arena, "unwrapped", arena)
        for name in ("free_cells", "ahead", "hazard_transitions", "width", "height"):
            if not hasattr(base, name):
                raise TypeError(f"arena must be a DynamicObstaclesArena, got {type(base).__name__} (no {name})")
        self.width, self.height = int(base.width), int(base.height)
        self.succ = np.ascontiguousarray(base.successors()[:, :, 0], dtype=np.int64)
        self.n_states, self.n_actions = self.succ.shape
        self.free = np.asarray(base.free_cells, dtype=bool)
        self.ahead = np.asarray(base.ahead, dtype=np.int64)
        self.wall_ahead = np.asarray(base.hazard_transitions(), dtype=bool)
        self.goal = np.asarray(base.goal_mask, dtype=bool)
        self.standable = np.asarray(base.standable, dtype=bool)
        self.fallback = int(getattr(base, "fallback_action", 0))
        self._jumps = self._jump_table()

    def _jump_table(self) -> np.ndarray:
        """int64 (cells, 9): the free cells of each cell's 3x3 neighbourhood, -1 padded (a ball's jumps and its stay)."""
        W, H = self.width, self.height
        out = np.full((W * H, 9), -1, dtype=np.int64)
        for cell in np.flatnonzero(self.free):
            y, x = divmod(int(cell), W)
            k = 0
            for dy in (-1, 0, 1):
                for dx in (-1, 0, 1):
                    c = (y + dy) * W + x + dx
                    if 0 <= x + dx < W and 0 <= y + dy < H and self.free[c]:
                        out[cell, k] = c
                        k += 1
        return out

    def arrival(self, positions: Sequence[int]) -> np.ndarray:
        """int64 (cells,): the fewest jumps in which some ball can be in each cell (a large value: never)."""
        cells = np.empty(len(positions), dtype=np.int64)
        for j, cell in enumerate(positions):
            c = integer(cell, f"the cell of ball {j}", minimum=0, maximum=len(self.free) - 1)
            if not self.free[c]:
                raise ValueError(f"ball {j} cannot be in cell {c}: it is a wall or the goal")
            cells[j] = c
        return _arrival(self._jumps, cells)

    def domains(self, positions: Sequence[int]) -> np.ndarray:
        """bool (L, S): the safe sets D_0 .. D_{L-1} from now, the last layer repeating."""
        return self._tables(positions)[1]

    def _tables(self, positions: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
        """(the balls' arrival at every cell, D_i over the horizon) of a position."""
        arrival = self.arrival(positions)
        reach = arrival[arrival < _NEVER]
        last = int(reach.max()) + 1 if reach.size else 1
        inside = _domains(self.succ, self.standable, self.goal, self.wall_ahead, self.ahead, arrival, last)
        return arrival, inside

    def allowed_table(self, positions: Sequence[int]) -> np.ndarray:
        """bool (S, A): what the shield allows in every agent state with the balls at ``positions``."""
        arrival, inside = self._tables(positions)
        enabled = self.succ >= 0
        hazard = self.wall_ahead.copy()
        hazard[:, FORWARD] |= (self.ahead >= 0) & (arrival[np.maximum(self.ahead, 0)] == 0)
        out = enabled & ~hazard & inside[1][np.maximum(self.succ, 0)]
        out[self.goal] = enabled[self.goal]  # the run has ended there: every enabled action, as the exact controller
        out[~inside[0]] = False
        return out

    def allowed(self, state: int, positions: Sequence[int], t: int = 0) -> np.ndarray:
        """bool (A,): the actions the occupancy shield allows in agent state ``state`` with the balls at ``positions``.

        ``t`` is accepted for the shields' common signature; the room's rules do not change with time.
        """
        state = integer(state, "the agent's state", minimum=0, maximum=self.n_states - 1)
        return self.allowed_table(positions)[state]

    def a_safe(self, state: int, positions: Sequence[int], proposed: int, t: int = 0) -> int:
        """``proposed`` where allowed, else the fallback (turn left) where allowed, else the first allowed action."""
        allowed = self.allowed(state, positions, t)
        proposed = integer(proposed, "the proposed action", minimum=0, maximum=self.n_actions - 1)
        if allowed[proposed]:
            return proposed
        if not allowed.any():
            raise ValueError(f"agent state {state} is no state the agent can stand on: nothing to allow")
        return self.fallback if allowed[self.fallback] else int(np.argmax(allowed))

    def __repr__(self) -> str:
        return f"BallOccupancy({self.width}x{self.height}, free cells={int(self.free.sum())})"
