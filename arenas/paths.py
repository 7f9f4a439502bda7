"""Shortest hazard-free paths in a deterministic arena, read only through :class:`shieldgame.arenas.base.SafetyRelevant`."""

from __future__ import annotations

from typing import Any

import numpy as np

from shieldgame.arenas.base import integer

__all__ = ["optimal_path", "optimal_steps"]


def optimal_path(
    arena: Any, start: int, *, goal: np.ndarray | None = None, max_steps: int | None = None
) -> list[int] | None:
    """A shortest hazard-free path (cells at t = 0, 1, ...) from ``start`` at t=0 to a goal.

    Breadth-first search over (cell, t), waiting allowed, using only
    ``successors()``, ``hazards(t)``, ``hazards_constant_from`` and
    ``hazard_transitions()``; the goal mask comes from ``goal`` or
    ``arena.goal_mask``. Needs a deterministic arena (branching 1). Ties
    break in the order cells are first reached, actions in index order (up,
    down, left, right, stop), the lowest goal cell first. Returns ``None`` if
    no goal is reachable within ``max_steps`` (default: ``arena.max_steps``
    if it has one).
    """
    nxt = _next_states(arena)
    n_states = nxt.shape[0]
    goal_mask = np.asarray(arena.goal_mask if goal is None else goal, dtype=bool)
    if goal_mask.shape != (n_states,):
        raise ValueError(f"goal must be bool ({n_states},), got {goal_mask.shape}")
    s0 = integer(start, "start cell")
    if not 0 <= s0 < n_states:
        raise ValueError(f"start cell must be in 0..{n_states - 1}, got {s0}")
    if arena.hazards(0)[s0]:
        raise ValueError(f"start cell {s0} is a hazard at t=0")
    if goal_mask[s0]:
        return [s0]
    moves = _moves(arena, nxt)
    limit = max_steps if max_steps is not None else getattr(arena, "max_steps", None)
    horizon = int(arena.hazards_constant_from)
    if limit is None:
        limit = horizon + n_states
    return _search(arena, moves, goal_mask, s0, int(limit), horizon)


def _next_states(arena: Any) -> np.ndarray:
    """int (S, A): the one successor of each (state, action) of a deterministic arena (-1: disabled)."""
    succ = np.asarray(arena.successors())
    if succ.ndim != 3:
        raise ValueError(f"successors() must be (S, A, B), got shape {succ.shape}")
    if succ.shape[2] > 1 and (succ[:, :, 1:] >= 0).any():
        raise ValueError("optimal_steps needs a deterministic arena (branching 1)")
    return succ[:, :, 0]


def _moves(arena: Any, nxt: np.ndarray) -> list[list[int]]:
    """For each state, the cells its enabled actions lead to, in action order (hazardous transitions left out)."""
    bad_tr = arena.hazard_transitions()
    enabled = nxt >= 0
    if bad_tr is not None:
        enabled &= ~np.asarray(bad_tr, dtype=bool)
    return [[int(s2) for s2, ok in zip(nxt[s], enabled[s]) if ok] for s in range(nxt.shape[0])]


def _search(
    arena: Any, moves: list[list[int]], goal_mask: np.ndarray, s0: int, limit: int, horizon: int
) -> list[int] | None:
    """Breadth-first search over (cell, t) from ``s0`` at t=0, at most ``limit`` steps: the path to the first goal."""
    layer: dict[int, int | None] = {s0: None}  # cell -> its parent one step earlier
    parents: list[dict[int, int | None]] = [layer]
    seen: set[int] = set()  # cells reached at some time >= T: once a layer adds none, no goal is reachable
    for t in range(limit):
        hazard = np.asarray(arena.hazards(t + 1), dtype=bool)
        new: dict[int, int | None] = {}
        for s in layer:
            for s2 in moves[s]:
                if not hazard[s2] and s2 not in new:
                    new[s2] = s
        if not new:
            return None
        parents.append(new)
        hits = [s for s in new if goal_mask[s]]
        if hits:
            return _trace_back(parents, min(hits))
        if t + 1 >= horizon:
            # Hazards no longer change, so layers only map into what was reached before.
            if seen.issuperset(new):
                return None
            seen.update(new)
        layer = new
    return None


def _trace_back(parents: list[dict[int, int | None]], end: int) -> list[int]:
    """The path from the first layer's cell to ``end`` in the last layer, following the parents."""
    path = [end]
    for depth in range(len(parents) - 1, 0, -1):
        path.append(int(parents[depth][path[-1]]))  # type: ignore[arg-type]
    return path[::-1]


def optimal_steps(
    arena: Any, start: int, *, goal: np.ndarray | None = None, max_steps: int | None = None
) -> int | None:
    """Fewest steps from ``start`` at t=0 to a goal without entering a hazard: the length of :func:`optimal_path`.

    ``None`` if no goal is reachable within ``max_steps`` (default:
    ``arena.max_steps`` if it has one).
    """
    path = optimal_path(arena, start, goal=goal, max_steps=max_steps)
    return None if path is None else len(path) - 1
