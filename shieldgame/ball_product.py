"""The exact product of a small Dynamic-Obstacles room: the agent's state and every ball's cell, with MiniGrid's odds.

The occupancy shield (:mod:`shieldgame.ball_occupancy`) never builds the
product of the agent and the balls; this module does, for rooms small
enough (``MiniGrid-Dynamic-Obstacles-5x5-v0``: 36 agent states × 56 ball
placements), so that the exact controller and the δ-shields
(:class:`shieldgame.probabilistic.ProbabilisticController`) can be computed
over it and compared with the occupancy shield, and so that a δ-shield can
play in the real room.

:class:`BallProduct` is a SafetyRelevant arena (successors, transition
probabilities, hazards) whose states are (agent state, the balls' cells in
MiniGrid's order) and one more, *collision*, the only hazard. A step follows
MiniGrid's ``DynamicObstaclesEnv.step`` (:mod:`shieldgame.arenas.minigrid_dynamic`):

* forward facing a wall or a ball ends in collision (probability 1);
* otherwise each ball in turn draws its next cell uniformly among the free
  cells of its 3x3 neighbourhood not held by the agent, the balls that
  already moved (at their new cells) or those still to move (at their old
  ones); MiniGrid samples at most 101 of the 9 cells, so with ``f`` such
  cells it stays with probability ``(1 - f/9)^101`` and goes to each with
  ``(1 - (1 - f/9)^101) / f``;
* then the agent turns, or moves forward unless a ball now holds the cell
  ahead. The goal is absorbing.
"""

from __future__ import annotations

from collections.abc import Sequence
from itertools import permutations
from typing import Any

import numpy as np

from shieldgame.arenas.base import integer

__all__ = ["BallProduct", "ProductShield", "MAX_PRODUCT_STATES"]

#: the largest product this module builds (the successor table is states × 3 × up to 9^balls)
MAX_PRODUCT_STATES = 200_000
FORWARD = 2


class BallProduct:
    """The product of a Dynamic-Obstacles arena's agent and its balls (see the module docstring).

    Args:
        arena: a :class:`shieldgame.arenas.minigrid_dynamic.DynamicObstaclesArena`
            (reset once, so that its number of balls is known).
    """

    def __init__(self, arena: Any) -> None:
        base = getattr(arena, "unwrapped", arena)
        n_balls = len(getattr(base, "ball_cells", ()))
        if n_balls == 0:
            raise ValueError("reset the arena first: the product needs its balls (arena.ball_cells)")
        self.arena, self.n_balls = base, n_balls
        free = np.flatnonzero(base.free_cells)
        agent = np.flatnonzero(base.standable)
        count = len(agent) * int(np.prod(np.arange(len(free) - n_balls + 1, len(free) + 1, dtype=float)))
        if count > MAX_PRODUCT_STATES:
            raise ValueError(
                f"{base.name}: the product has about {count:,} states (more than {MAX_PRODUCT_STATES:,}); "
                "shield it with the occupancy shield (shieldgame.agents.occupancy.OccupancyShield)"
            )
        self.states: list[tuple[int, tuple[int, ...]]] = [
            (int(s), tuple(int(c) for c in balls))
            for s in agent
            for balls in permutations(free, n_balls)
            if int(s) // 4 not in balls
        ]
        self.index = {key: i for i, key in enumerate(self.states)}
        self.collision = len(self.states)
        self.n_states, self.n_actions = len(self.states) + 1, 3
        self.hazards_constant_from = 0
        self.fallback_action = int(base.fallback_action)
        self.goal_mask = np.zeros(self.n_states, dtype=bool)
        self.goal_mask[: self.collision] = [base.goal_mask[s] for s, _ in self.states]
        self._moves = base.successors()[:, :, 0]
        self._wall_ahead = base.hazard_transitions()[:, FORWARD]
        self._succ, self._probs = self._tables()

    def _ball_moves(self, agent_cell: int, balls: tuple[int, ...]) -> dict[tuple[int, ...], float]:
        """{the balls' next cells: probability} after MiniGrid moves them in turn."""
        W, free = self.arena.width, self.arena.free_cells
        out: dict[tuple[int, ...], float] = {balls: 1.0}
        for i in range(len(balls)):
            nxt: dict[tuple[int, ...], float] = {}
            for placed, p in out.items():
                held = set(placed) | {agent_cell}
                y, x = divmod(placed[i], W)
                cells = [
                    (y + dy) * W + x + dx
                    for dy in (-1, 0, 1)
                    for dx in (-1, 0, 1)
                    if free[(y + dy) * W + x + dx] and (y + dy) * W + x + dx not in held
                ]
                stay = (1.0 - len(cells) / 9.0) ** 101
                for c, q in [(placed[i], stay)] + [(c, (1.0 - stay) / len(cells)) for c in cells]:
                    if q > 0:
                        key = placed[:i] + (c,) + placed[i + 1 :]
                        nxt[key] = nxt.get(key, 0.0) + p * q
            out = nxt
        return out

    def _step(self, s: int, balls: tuple[int, ...], a: int, placed: dict[tuple[int, ...], float]) -> dict[int, float]:
        """{successor index: probability} of (agent state s, balls) under action a (``placed``: the balls' moves)."""
        base = self.arena
        if base.goal_mask[s]:
            return {self.index[(s, balls)]: 1.0}
        if a == FORWARD and (self._wall_ahead[s] or int(base.ahead[s]) in balls):
            return {self.collision: 1.0}
        out: dict[int, float] = {}
        moved = int(self._moves[s, a])
        for cells, p in placed.items():
            s2 = s if a == FORWARD and int(base.ahead[s]) in cells else moved
            k = self.index[(s2, cells)]
            out[k] = out.get(k, 0.0) + p
        return out

    def _tables(self) -> tuple[np.ndarray, np.ndarray]:
        rows = []
        for s, balls in self.states:
            placed = self._ball_moves(s // 4, balls)  # the balls move before the agent, whatever it does
            rows.append([self._step(s, balls, a, placed) for a in range(3)])
        width = max(len(r) for row in rows for r in row)
        succ = np.full((self.n_states, 3, width), -1, dtype=np.int64)
        probs = np.zeros((self.n_states, 3, width), dtype=np.float64)
        for i, row in enumerate(rows):
            for a, r in enumerate(row):
                succ[i, a, : len(r)] = list(r)
                probs[i, a, : len(r)] = list(r.values())
                probs[i, a, : len(r)] /= probs[i, a, : len(r)].sum()
        succ[self.collision, :, 0] = self.collision  # the collision stays
        probs[self.collision, :, 0] = 1.0
        return succ, probs

    # -- the SafetyRelevant interface -------------------------------------
    def successors(self) -> np.ndarray:
        """int64 (N, 3, B): each product state's successors, -1 padded."""
        return self._succ.copy()

    def transition_probabilities(self) -> tuple[np.ndarray, np.ndarray]:
        """(successors, their probabilities under MiniGrid's ball moves)."""
        return self._succ.copy(), self._probs.copy()

    def hazards(self, t: int = 0) -> np.ndarray:
        """bool (N,): the collision state (the same at every t)."""
        out = np.zeros(self.n_states, dtype=bool)
        out[self.collision] = True
        return out

    def hazard_transitions(self) -> np.ndarray:
        """No hazard transitions: a collision is the state it leads to."""
        return np.zeros((self.n_states, 3), dtype=bool)

    def state_of(self, agent_state: int, balls: Sequence[int]) -> int:
        """The product index of (agent state, the balls' cells)."""
        key = (integer(agent_state, "the agent's state"), tuple(int(c) for c in balls))
        if key not in self.index:
            raise ValueError(f"(agent state, balls) = {key} is no product state of {self.arena.name}")
        return self.index[key]

    def __repr__(self) -> str:
        return f"BallProduct({self.arena.name!r}, balls={self.n_balls}, states={self.n_states})"


class ProductShield:
    """A controller over a :class:`BallProduct` (exact or δ) in the shield seat of its Dynamic-Obstacles arena.

    At every step it reads the agent's state and the balls' cells from the
    world, and applies ``controller.a_safe`` at their product index.
    """

    def __init__(self, product: BallProduct, controller: Any) -> None:
        self.product, self.controller = product, controller
        self.last_diagnostics: dict[str, Any] = {}

    def reset(self, *, seed: int | None = None) -> None:
        """Nothing to reset."""

    def act_on(self, state: int, proposed: int, t: int) -> int:
        """The applied action for ``proposed`` in agent state ``state`` (the world's current one)."""
        arena = self.product.arena
        if state != arena.state:
            raise ValueError(f"state {state} is not the world's current state {arena.state}")
        applied = int(self.controller.a_safe(self.product.state_of(state, arena.ball_cells), proposed, 0))
        self.last_diagnostics = {"reason": "safe" if applied == proposed else "replaced", "planned": False}
        return applied

    def __repr__(self) -> str:
        return f"ProductShield({self.product!r}, {type(self.controller).__name__})"
