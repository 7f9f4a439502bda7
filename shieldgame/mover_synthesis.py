"""The exact controller of a mover world from a compiled worklist over predecessors, never building F.

The product of a grid with k movers has S × Π V_i states (8 × 8 cells and
two chasers: 64 × 65 × 65), and each (state, action) pair up to Π K_i
successors (25 for two chasers): F as a table is hundreds of megabytes, and
sweeping it to the greatest fixed point takes seconds. The game has
structure that a worklist uses instead:

* the learner's move and each mover's move are independent given the
  learner's cells before and after, so a pair (p, a) has a successor that
  makes contact exactly when, for some mover i, some move of i meets the
  learner: ``safe_i[l, a, v_i]`` (a table of S × A × V_i) decides the pairs
  that are bad from the start;
* a state leaves the safe set when its last good action goes bad, and an
  action goes bad when one of its successors leaves: so each state that
  leaves visits its predecessors once, found from the learner's reverse
  moves and each mover's reverse moves, and a counter of good actions per
  state says when a predecessor leaves in turn.

The states left are the greatest fixed point, D = S ∩ Pre(D) with S the
states without contact, and the good actions of a state of D are C(s): the
maximal safe controller, the same tables as
:class:`~shieldgame.controller.SafetyController` computes from the explicit
product (the tests compare them, and Storm's). Each state and each pair is
handled a bounded number of times: the work is that of the edges of the
game once, not of one sweep per iteration.
"""

from __future__ import annotations

from typing import Any

import numba
import numpy as np

from shieldgame.controller import SafetyController
from shieldgame.model import SafetyModel
from shieldgame.spec import SafetySpec

__all__ = ["MoverTables", "synthesize", "controller_from_tables", "guaranteed_steps"]


class MoverTables:
    """The factored game of a grid and its movers, as the compiled worklist reads it.

    Built from the world's arrays and the movers' components (anything with
    ``cells``, ``moves`` and ``n_values``, as :class:`shieldgame.movers.MoverComponent`);
    :func:`shieldgame.movers.mover_tables` builds it for a mover world.

    Attributes:
        learner: int64 (S, A): the learner's next world state (-1: not enabled); a final state's is itself.
        world_bad: bool (S, A): the step enters a hazard of the world or is a hazard transition.
        cell: int64 (S,): the learner's grid cell of each world state.
        sizes: int64 (k,): V_i, each mover's values (the last one is contact).
        cells: int64 (k, M): the cell of each mover value (M = max V_i - 1; -1 padding).
        moves: int64 (k, M, K): each value's next values (-1 padding).
        final: bool (S,): the world states where the run has ended (goals): every enabled action stays,
            and no mover moves (the product layer's ``final``).
    """

    def __init__(
        self,
        learner: np.ndarray,
        world_bad: np.ndarray,
        cell: np.ndarray,
        components: list[Any],
        final: np.ndarray | None = None,
    ) -> None:
        self.learner = np.ascontiguousarray(learner, dtype=np.int64)
        self.final = (
            np.zeros(len(self.learner), dtype=np.bool_)
            if final is None
            else np.ascontiguousarray(final, dtype=np.bool_)
        )
        self.world_bad = np.ascontiguousarray(world_bad, dtype=np.bool_)
        self.cell = np.ascontiguousarray(cell, dtype=np.int64)
        k = len(components)
        width = max(len(c.cells) for c in components)
        depth = max(c.moves.shape[1] for c in components)
        self.sizes = np.array([c.n_values for c in components], dtype=np.int64)
        self.cells = np.full((k, width), -1, dtype=np.int64)
        self.moves = np.full((k, width, depth), -1, dtype=np.int64)
        for i, c in enumerate(components):
            self.cells[i, : len(c.cells)] = c.cells
            self.moves[i, : len(c.cells), : c.moves.shape[1]] = c.moves

    @property
    def n_states(self) -> int:
        return int(self.learner.shape[0] * np.prod(self.sizes))


@numba.njit(cache=True)
def _reverse(succ: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The predecessors of each target of ``succ`` (rows, columns): CSR (start, row, column), -1 entries skipped."""
    count = np.zeros(n + 1, dtype=np.int64)
    for r in range(succ.shape[0]):
        for c in range(succ.shape[1]):
            if succ[r, c] >= 0:
                count[succ[r, c] + 1] += 1
    start = np.cumsum(count)
    fill = start[:-1].copy()
    rows = np.empty(start[-1], dtype=np.int64)
    cols = np.empty(start[-1], dtype=np.int64)
    for r in range(succ.shape[0]):
        for c in range(succ.shape[1]):
            s2 = succ[r, c]
            if s2 >= 0:
                rows[fill[s2]] = r
                cols[fill[s2]] = c
                fill[s2] += 1
    return start, rows, cols


@numba.njit(cache=True)
def _safe_moves(learner, cell, cells, moves, sizes):
    """bool (k, S, A, M): no move of mover i from value v meets the learner stepping (l, a)."""
    k, width, depth = moves.shape
    S, A = learner.shape
    out = np.zeros((k, S, A, width), dtype=np.bool_)
    for i in range(k):
        for l in range(S):
            here = cell[l]
            for a in range(A):
                if learner[l, a] < 0:
                    continue
                there = cell[learner[l, a]]
                for v in range(sizes[i] - 1):
                    m = cells[i, v]
                    ok = True
                    for j in range(depth):
                        v2 = moves[i, v, j]
                        if v2 < 0:
                            continue
                        m2 = cells[i, v2]
                        if there == m2 or (there == m and m2 == here):
                            ok = False
                            break
                    out[i, l, a, v] = ok
    return out


@numba.njit(cache=True)
def _initial(learner, world_bad, final, safe, sizes, good, count, inside):
    """Mark the states without contact (``inside``), their pairs without a contact move (``good``), and count those.

    Where the learner's cell is ``final`` (a goal: the run has ended) every enabled action is good: it stays,
    and no mover moves.
    """
    S, A = learner.shape
    k = sizes.shape[0]
    total = 1
    for i in range(k):
        total *= sizes[i]
    values = np.empty(k, dtype=np.int64)
    for p in range(S * total):
        l, rest = divmod(p, total)
        clear = True
        for i in range(k - 1, -1, -1):
            rest, values[i] = divmod(rest, sizes[i])
            if values[i] == sizes[i] - 1:
                clear = False
        if not clear:
            continue
        inside[p] = True
        n = 0
        for a in range(A):
            if learner[l, a] < 0 or world_bad[l, a]:
                continue
            ok = True
            for i in range(k if not final[l] else 0):
                if not safe[i, l, a, values[i]]:
                    ok = False
                    break
            good[p, a] = ok
            n += ok
        count[p] = n


@numba.njit(cache=True)
def _undo(l, a, total, stride, values, digit, m_start, m_rows, good, count, inside, stack, top):
    """Undo the pair (p, a) of each predecessor p = (l, the movers' predecessors of ``values``); push those emptied.

    ``digit`` is scratch space of k entries (one per mover).
    """
    k = values.shape[0]
    for i in range(k):
        digit[i] = m_start[i, values[i]]
    while True:  # an odometer over the k movers' reverse lists
        p = l * total
        for i in range(k):
            p += m_rows[i, digit[i]] * stride[i]
        if good[p, a]:
            good[p, a] = False
            count[p] -= 1
            if count[p] == 0 and inside[p]:
                inside[p] = False
                stack[top] = p
                top += 1
        i = k - 1
        while i >= 0:
            digit[i] += 1
            if digit[i] < m_start[i, values[i] + 1]:
                break
            digit[i] = m_start[i, values[i]]
            i -= 1
        if i < 0:
            return top


@numba.njit(cache=True)
def _worklist(learner, sizes, l_start, l_rows, l_cols, m_start, m_rows, good, count, inside):
    """Remove the states without a good action, and undo the pairs that lead to them, until none is left."""
    k = sizes.shape[0]
    stride = np.ones(k, dtype=np.int64)
    for i in range(k - 2, -1, -1):
        stride[i] = stride[i + 1] * sizes[i + 1]
    total = stride[0] * sizes[0]
    stack = np.empty(inside.shape[0], dtype=np.int64)
    top = 0
    for p in range(inside.shape[0]):
        if inside[p] and count[p] == 0:
            inside[p] = False
            stack[top] = p
            top += 1
    values = np.empty(k, dtype=np.int64)
    digit = np.empty(k, dtype=np.int64)
    removed = 0
    while top > 0:
        top -= 1
        q = stack[top]
        removed += 1
        l2, rest = divmod(q, total)
        for i in range(k - 1, -1, -1):
            rest, values[i] = divmod(rest, sizes[i])
        for e in range(l_start[l2], l_start[l2 + 1]):
            top = _undo(
                l_rows[e], l_cols[e], total, stride, values, digit, m_start, m_rows, good, count, inside, stack, top
            )
    return removed


def synthesize(tables: MoverTables) -> tuple[np.ndarray, np.ndarray]:
    """(dom(C), C): bool (N,) and bool (N, A) of the maximal safe controller of the movers' game."""
    S, A = tables.learner.shape
    N = tables.n_states
    k, width, depth = tables.moves.shape
    safe = _safe_moves(tables.learner, tables.cell, tables.cells, tables.moves, tables.sizes)
    good = np.zeros((N, A), dtype=np.bool_)
    count = np.zeros(N, dtype=np.int32)
    inside = np.zeros(N, dtype=np.bool_)
    _initial(tables.learner, tables.world_bad, tables.final, safe, tables.sizes, good, count, inside)
    l_start, l_rows, l_cols = _reverse(tables.learner, S)
    # each mover's reverse moves, padded to one width so that the kernel reads them as 2-D arrays
    reverse = [_reverse(tables.moves[i], width)[:2] for i in range(k)]
    longest = max(len(rows) for _, rows in reverse)
    m_start = np.stack([start for start, _ in reverse])
    m_rows = np.full((k, max(longest, 1)), -1, dtype=np.int64)
    for i, (_, rows) in enumerate(reverse):
        m_rows[i, : len(rows)] = rows
    _worklist(tables.learner, tables.sizes, l_start, l_rows, l_cols, m_start, m_rows, good, count, inside)
    good &= inside[:, None]
    return inside, good


class _GivenTables(SafetyController):
    """A :class:`~shieldgame.controller.SafetyController` whose dom(C) and C come from :func:`synthesize` (a world constant in time)."""

    def __init__(
        self, model: SafetyModel, spec: SafetySpec, fallback: Any, tables: tuple[np.ndarray, np.ndarray]
    ) -> None:
        self._given = tables
        super().__init__(model, spec, fallback)

    def _synthesize(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        domain, allowed = self._given
        del self._given
        out = (domain[None].copy(), allowed[None].copy(), np.zeros(1, dtype=np.int64))
        for table in out:
            table.setflags(write=False)
        return out


def controller_from_tables(arena: Any, tables: tuple[np.ndarray, np.ndarray], fallback: Any = None) -> SafetyController:
    """The :class:`~shieldgame.controller.SafetyController` of ``arena`` (a mover world) with the (dom(C), C) that :func:`synthesize` gave."""
    from shieldgame.arenas.base import fallback_action_of

    model = SafetyModel.from_arena(arena)
    if fallback is None:
        fallback = fallback_action_of(arena, model.n_actions)
    return _GivenTables(model, SafetySpec.from_arena(arena), fallback, tables)


def guaranteed_steps(world: Any) -> np.ndarray:
    """int64 (N,): the fewest steps in which the learner can force reaching a goal without contact (-1: it cannot).

    Against every play of the movers (an attractor over the product: a state
    is ranked k + 1 when one action leads, whatever the movers do, only to
    states without contact ranked k or less). With patrols alone the world is
    deterministic and this is the shortest path over (cell, phases): the
    optimum a ratio of steps is taken over.
    """
    succ = world.layers[-1].successors
    bad = world.layers[-1].bad
    goal = world.goal_mask
    if goal is None:
        raise ValueError(f"{world!r} names no goal cells")
    rank = np.where(goal & ~bad, 0, -1).astype(np.int64)
    enabled = (succ >= 0).any(axis=2)
    level = 0
    while True:
        ranked = np.append(rank >= 0, True)  # index -1 (padding) counts as ranked
        forced = (ranked[succ].all(axis=2) & enabled).any(axis=1) & (rank < 0) & ~bad
        if not forced.any():
            return rank
        level += 1
        rank[forced] = level
