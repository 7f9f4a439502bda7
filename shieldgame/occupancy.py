"""The over-approximated occupancy shield: a safe set from where the movers can be, re-observed every step.

The exact shield of a mover world (:mod:`shieldgame.movers`) is a controller
over the product (learner cell, each mover's value): S × Π V_i states, which
grows with the power of the number of movers. The paper's suggestion for
moving obstacles is an over-approximating prediction instead: the cells a
mover can occupy after i steps from where it was last seen.

**The occupancy.** Seen now (time 0), a chaser in cell m can be, i steps
later, in any cell of its region within i of its moves from m:
``O(i) = {c : d(m, c) <= i}`` (d: shortest path along its moves, walls and
region respected); a patrol in phase p is in ``route[(p + i) mod P]``, which
is known. The world's own hazards join in at their absolute time t + i. A
cell is a hazard at time i when some mover can occupy it then; a step from
l to l' between times i and i + 1 also takes a patrol's swap as a hazard
(l' is the patrol's cell at i and l its cell at i + 1). A chaser's swap
needs no rule of its own: its cell at i is in O(i), which is inside O(i + 1),
so a learner that avoids O(i + 1) never enters it.

**The horizon.** The occupancy is computed over the whole future, which is
finite to store: a chaser's O(i) stops growing once i reaches the farthest
cell of its region (O(i) = O(E) for i >= E), a patrol repeats with its
period P, the world's hazards stop changing at their constant time. So the
hazards of time i are a prefix (up to the largest E and the world's
constant time, counted from now) and a periodic tail (the least common
multiple of the patrols' periods). Over the learner's cells and that time,
the safe sets are computed as the exact controller computes them for a
world with timed hazards: ``D_i = safe_i ∩ Pre_i(D_{i+1})`` backward over
the prefix, the periodic tail as the greatest fixed point around its
cycle. A goal ends the run: a goal cell that is no hazard when the learner
arrives is safe from then on. ``C(l)`` now is the actions whose next cell is
in D_1 by a step that is no hazard.

**Soundness.** Following C (re-computed from the new observation at every
step) never makes contact: an allowed action leads to a cell outside
O(1) ∪ (swaps), and every move of every mover ends in O(1).

**Recursive feasibility.** If the learner is in D_0 and takes an action of
C, it arrives in a cell of D_1 (computed from the old observation). The
movers' new cells lie in O(1), so what the new observation predicts for
time i is inside what the old one predicted for time i + 1:
``O'(i) ⊆ O(i + 1)`` for a chaser (within i moves of a cell within one move
of m is within i + 1 moves of m), ``O'(i) = O(i + 1)`` for a patrol (its
phase moved by one), and the world's hazards at t + 1 + i are the same. The
safe sets only grow when the hazards shrink (Pre is monotone), so the new
D'_0 contains the old D_1: the learner is in D'_0, and C' is not empty.
So from a start in D_0 the shield always has an allowed action, and never
an unsafe one. Because it predicts every mover's whole future without
reacting to its actual moves, the shield is more conservative than the
exact game (which plans a reply to each move): where the exact controller
lets the learner dodge a chaser step by step, the occupancy shield keeps it
out of every cell the chaser could ever reach in time. Against chasers
that roam an open grid that is every cell: the occupancy domain is empty.
It is sound, and its tables are of the learner's cells × the horizon, not of
the product: docs/movers.md measures what it refuses and what it costs.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numba
import numpy as np

from shieldgame.arenas.base import STOP, integer, time_step
from shieldgame.arenas.mover_maps import Mover, check_movers, mover_moves

__all__ = ["OccupancyModel"]

#: arrival time of a cell no chaser can reach
_NEVER = np.int32(1 << 30)


@numba.njit(cache=True)
def _bfs(moves: np.ndarray, source: int) -> np.ndarray:
    """int32 (C,): steps from ``source`` along ``moves`` (``_NEVER`` where unreachable)."""
    n = moves.shape[0]
    out = np.full(n, 1 << 30, dtype=np.int32)
    queue = np.empty(n, dtype=np.int64)
    out[source] = 0
    queue[0] = source
    head, tail = 0, 1
    while head < tail:
        c = queue[head]
        head += 1
        for k in range(moves.shape[1]):
            c2 = moves[c, k]
            if out[c2] == 1 << 30:
                out[c2] = out[c] + 1
                queue[tail] = c2
                tail += 1
    return out


def _hazard_table(
    arrival: np.ndarray,
    world: np.ndarray,
    t0: int,
    routes: np.ndarray,
    lengths: np.ndarray,
    phases: np.ndarray,
    n_layers: int,
) -> tuple[np.ndarray, np.ndarray]:
    """(bool (L, S): a mover may be in the cell at time i, or it is the world's hazard then;
    int64 (L, P, 2): each patrol's swap between i and i + 1, as (its cell at i + 1, its cell at i))."""
    times = np.arange(n_layers)
    hazards = arrival[None, :] <= times[:, None]
    hazards |= world[np.minimum(t0 + times, len(world) - 1)]
    swaps = np.empty((n_layers, len(lengths), 2), dtype=np.int64)
    for j in range(len(lengths)):
        at = routes[j, (phases[j] + times) % lengths[j]]
        hazards[times, at] = True
        swaps[:, j, 0] = routes[j, (phases[j] + times + 1) % lengths[j]]
        swaps[:, j, 1] = at
    return hazards, swaps


@numba.njit(cache=True)
def _step_ok(l, l2, swaps):
    """The step l -> l2 is no swap with a patrol (``swaps``: the layer's (P, 2) rows of :func:`_hazard_table`)."""
    for j in range(swaps.shape[0]):
        if swaps[j, 0] == l and swaps[j, 1] == l2:
            return False
    return True


@numba.njit(cache=True)
def _layer(succ, final, hazards, inside_next, swaps, out):
    """``out[l]``: l is no hazard now and is ``final`` (a goal: the run ends there) or has a step into
    ``inside_next`` (D_{i+1}); returns whether ``out`` changed."""
    changed = False
    for l in range(succ.shape[0]):
        ok = final[l] and not hazards[l]
        if not hazards[l] and not ok:
            for a in range(succ.shape[1]):
                l2 = succ[l, a]
                if l2 >= 0 and inside_next[l2] and _step_ok(l, l2, swaps):
                    ok = True
                    break
        if out[l] != ok:
            out[l] = ok
            changed = True
    return changed


@numba.njit(cache=True)
def _domains(succ, final, hazards, swaps, prefix):
    """bool (L, S): D_i for i = 0 .. L - 1 (the layers from ``prefix`` on repeat; the last is followed by it)."""
    L, S = hazards.shape
    inside = np.ones((L, S), dtype=np.bool_)
    changed = True
    while changed:  # the periodic tail: greatest fixed point around its cycle
        changed = False
        for i in range(L - 1, prefix - 1, -1):
            following = i + 1 if i + 1 < L else prefix
            if _layer(succ, final, hazards[i], inside[following], swaps[i], inside[i]):
                changed = True
    for i in range(prefix - 1, -1, -1):
        _layer(succ, final, hazards[i], inside[i + 1], swaps[i], inside[i])
    return inside


@numba.njit(cache=True)
def _allowed_now(succ, final, inside, swaps, learner):
    """bool (A,): C(learner) now: a step that is no swap into D_1 (all False outside D_0; every enabled action
    at a goal, where the run has ended, as the exact controller has it)."""
    out = np.zeros(succ.shape[1], dtype=np.bool_)
    if not inside[0, learner]:
        return out
    if final[learner]:
        for a in range(succ.shape[1]):
            out[a] = succ[learner, a] >= 0
        return out
    following = 1 if inside.shape[0] > 1 else 0
    for a in range(succ.shape[1]):
        l2 = succ[learner, a]
        out[a] = l2 >= 0 and inside[following, l2] and _step_ok(learner, l2, swaps[0])
    return out


class OccupancyModel:
    """The occupancy shield's model of a grid and its movers (see the module docstring).

    Args:
        world: the learner's grid (a :class:`~shieldgame.arenas.grid.GridArena`).
        movers: the movers (:class:`~shieldgame.arenas.mover_maps.Mover`).

    A *position* of the movers is one entry per mover: a patrol's phase, a
    chaser's cell (what the shield observes now). :meth:`allowed` gives C now
    for the learner's cell; :meth:`domains` the safe sets over the horizon.
    """

    def __init__(self, world: Any, movers: Sequence[Mover]) -> None:
        base = getattr(world, "unwrapped", world)
        self.movers = tuple(movers)
        check_movers(base.layout, self.movers)
        self.world = base
        self.succ = np.ascontiguousarray(base.successors()[:, :, 0], dtype=np.int64)
        self.n_states, self.n_actions = self.succ.shape
        self._final = np.ascontiguousarray(base.goal_mask, dtype=np.bool_)  # a goal ends the run
        if getattr(base, "hazards_period", 1) != 1:  # the horizon below needs hazards that stop changing
            raise ValueError(
                f"the hazards of {base!r} repeat with period {base.hazards_period}; the occupancy model reads "
                "hazards constant from a time on: use the exact shield (world.safety_controller())"
            )
        w_last = int(base.hazards_constant_from)
        self._world = np.stack([np.asarray(base.hazards(t), dtype=np.bool_) for t in range(w_last + 1)])
        self._chasers = [j for j, m in enumerate(self.movers) if m.kind == "chaser"]
        self._patrols = [j for j, m in enumerate(self.movers) if m.kind == "patrol"]
        self._geometry = {m.region: mover_moves(base.layout, m.region) for m in self.movers if m.kind == "chaser"}
        longest = max((len(self.movers[j].cells) for j in self._patrols), default=1)
        self._routes = np.zeros((len(self._patrols), longest), dtype=np.int64)
        self._lengths = np.ones(len(self._patrols), dtype=np.int64)
        for row, j in enumerate(self._patrols):
            route = self.movers[j].cells
            self._routes[row, : len(route)] = route
            self._lengths[row] = len(route)
        self.period = math.lcm(*(int(n) for n in self._lengths)) if self._patrols else 1

    @classmethod
    def for_arena(cls, arena: Any) -> "OccupancyModel":
        """The model of a :class:`~shieldgame.movers.MoverArena`'s grid and movers."""
        return cls(arena.world, arena.movers)

    def _positions(self, positions: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
        """(the chasers' arrival time at every cell, the patrols' phases) of a position."""
        if len(positions) != len(self.movers):
            raise ValueError(f"expected one position per mover ({len(self.movers)}), got {len(positions)}")
        arrival = np.full(self.n_states, _NEVER, dtype=np.int32)
        for j in self._chasers:
            mover = self.movers[j]
            cell = integer(positions[j], f"the cell of mover {j}", minimum=0, maximum=self.n_states - 1)
            if mover.region and cell not in mover.region or self.world.wall_mask[cell]:
                raise ValueError(f"mover {j} ({mover.directive()}) cannot be in cell {cell}")
            np.minimum(arrival, _bfs(self._geometry[mover.region], cell), out=arrival)
        phases = np.array(
            [
                integer(positions[j], f"the phase of mover {j}", minimum=0, maximum=len(self.movers[j].cells) - 1)
                for j in self._patrols
            ],
            dtype=np.int64,
        )
        return arrival, phases

    def domains(self, positions: Sequence[int], t: int = 0) -> np.ndarray:
        """bool (L, S): the safe sets D_i, i = 0 .. L - 1 from now (time ``t``), the last ``period`` repeating."""
        return self._tables(positions, t)[0]

    def _tables(self, positions: Sequence[int], t: int) -> tuple[np.ndarray, np.ndarray]:
        """(D_i over the horizon, each layer's patrol swaps) of a position seen at time ``t``."""
        arrival, phases = self._positions(positions)
        t = time_step(t)
        # the chasers' occupancy stops growing at their last arrival, the world's hazards at their constant time
        reach = arrival[arrival < _NEVER]
        prefix = max(int(reach.max()) if reach.size else 0, len(self._world) - 1 - t, 0)
        hazards, swaps = _hazard_table(
            arrival, self._world, t, self._routes, self._lengths, phases, prefix + self.period
        )
        return _domains(self.succ, self._final, hazards, swaps, prefix), swaps

    def allowed(self, learner: int, positions: Sequence[int], t: int = 0) -> np.ndarray:
        """bool (A,): the actions the occupancy shield allows the learner in cell ``learner`` now (time ``t``)."""
        learner = integer(learner, "the learner's cell", minimum=0, maximum=self.n_states - 1)
        inside, swaps = self._tables(positions, t)
        return _allowed_now(self.succ, self._final, inside, swaps, learner)

    def a_safe(self, learner: int, positions: Sequence[int], proposed: int, t: int = 0) -> int:
        """``proposed`` where allowed, else stop where allowed, else the first allowed action (ValueError: none)."""
        allowed = self.allowed(learner, positions, t)
        proposed = integer(proposed, "the proposed action", minimum=0, maximum=self.n_actions - 1)
        if allowed[proposed]:
            return proposed
        if not allowed.any():
            raise ValueError(
                f"cell {learner} with the movers at {tuple(positions)} is outside the occupancy "
                "shield's domain: some prediction of the movers reaches every way on"
            )
        return STOP if self.n_actions > STOP and allowed[STOP] else int(np.argmax(allowed))

    def __repr__(self) -> str:
        return f"OccupancyModel({self.world!r}, movers={len(self.movers)}, period={self.period})"
