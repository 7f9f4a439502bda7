"""MiniGrid's Dynamic-Obstacles worlds: the agent's (cell, heading) and the balls' cells, shielded by their occupancy.

:class:`DynamicObstaclesArena` wraps ``MiniGrid-Dynamic-Obstacles-*`` (the
``minigrid`` extra) the way :class:`~shieldgame.arenas.minigrid.MiniGridArena`
wraps a static world, and holds the balls' cells beside the agent's state:
``arena.ball_cells`` (cells numbered ``y * width + x``, in MiniGrid's order of
its obstacles) and ``info["ball_cells"]`` after every step. Its model follows
MiniGrid's own ``DynamicObstaclesEnv.step``:

* **The balls move first.** Each ball in turn jumps to a cell of its 3x3
  neighbourhood drawn uniformly among those that are empty *now* (no wall,
  goal, other ball or the agent; its own cell is not empty, so it leaves it),
  by rejection sampling of at most 101 draws; when every draw fails it stays.
  A ball never enters the agent's cell.
* **Then the agent.** Turns change its heading; forward moves it into the
  cell ahead when that cell is empty or the goal after the balls moved, and
  leaves it in place otherwise.
* **Collision.** The episode ends with reward -1 when the agent moves
  forward into a cell that held a ball (or a wall) *before* the balls moved,
  whether or not the ball has left it since.

The actions are MiniGrid's three (0 turn left, 1 turn right, 2 forward): the
world has no no-op (it maps every other action to turn left), and a turn is
never a collision, so turn left is the fallback. F (``successors()``) is
the agent's move in the room without the balls; forward into a wall is a
hazard transition (it ends the episode), and the balls are movers the
occupancy shield (:class:`shieldgame.ball_occupancy.BallOccupancy`) reads at every step.

Every episode resets the real env with a seed drawn from the arena's own
``np_random`` (the room's walls and goal do not depend on it; the balls'
start cells and moves do), and every step checks that the room without the
balls is still the one F was built from.
"""

from __future__ import annotations

import operator
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from shieldgame.arenas.minigrid import ACTION_NAMES, FORWARD, TURN_LEFT, MiniGridArena

__all__ = ["DynamicObstaclesArena", "KING_MOVES", "BALL_DRAWS", "is_dynamic", "make"]

#: a ball's jumps: the 3x3 neighbourhood, its own cell first (it stays only when no draw finds an empty cell)
KING_MOVES: tuple[tuple[int, int], ...] = tuple((dx, dy) for dy in (0, -1, 1) for dx in (0, -1, 1))
#: MiniGrid's rejection sampling of a ball's next cell: at most this many draws
BALL_DRAWS = 101


def is_dynamic(env: Any) -> bool:
    """Whether ``env`` (an id or an env) is one of MiniGrid's Dynamic-Obstacles worlds."""
    from minigrid.envs import DynamicObstaclesEnv

    if isinstance(env, str):
        return "Dynamic-Obstacles" in env
    return isinstance(getattr(env, "unwrapped", env), DynamicObstaclesEnv)


class DynamicObstaclesArena(MiniGridArena):
    """A MiniGrid Dynamic-Obstacles world as an arena whose state holds the balls' cells (see the module docstring).

    Args:
        env: a Dynamic-Obstacles id (made with ``gymnasium.make``) or an env instance.
        check_grid: after each step, check that the room without the balls is
            the one F was built from and that the balls are where MiniGrid's
            obstacles say (``RuntimeError`` otherwise).
        render_mode, **make_kwargs: passed to ``gymnasium.make`` when ``env`` is an id.
    """

    action_names: tuple[str, ...] = ACTION_NAMES[:3]
    moving_obstacles = True

    def __init__(
        self, env: str | gymnasium.Env, *, check_grid: bool = True, render_mode: str | None = None, **make_kwargs: Any
    ) -> None:
        if not is_dynamic(env):
            raise ValueError(f"{env!r} is not a MiniGrid Dynamic-Obstacles world; use MiniGridArena for static ones")
        super().__init__(env, check_grid=False, render_mode=render_mode, **make_kwargs)
        self.check_grid = bool(check_grid)
        self.n_actions = 3
        self.action_space = spaces.Discrete(3)
        self.fallback_action = TURN_LEFT
        self.ball_cells: tuple[int, ...] = ()

    def _build(self, base: Any) -> None:
        """F of the room without its balls (three actions), the cells a ball may stand on and the wall ahead."""
        grid = base.grid
        balls = [(int(x), int(y), grid.get(int(x), int(y))) for x, y in (o.cur_pos for o in base.obstacles)]
        for x, y, _ in balls:
            grid.set(x, y, None)
        try:
            super()._build(base)
            self._grid_code = grid.encode()
            W, H = self.width, self.height
            self.free_cells = np.array([grid.get(x, y) is None for y in range(H) for x in range(W)], dtype=bool)
        finally:
            for x, y, ball in balls:
                grid.set(x, y, ball)
        self._succ = np.ascontiguousarray(self._succ[:, :3])
        self._succ.setflags(write=False)
        ahead = np.full(self.n_states, -1, dtype=np.int64)
        for s in np.flatnonzero(self.standable):
            (x, y), d = self.pos_dir(int(s))
            dx, dy = ((1, 0), (0, 1), (-1, 0), (0, -1))[d]
            if 0 <= x + dx < W and 0 <= y + dy < H:
                ahead[s] = (y + dy) * W + x + dx
        self.ahead = ahead
        wall = np.zeros((self.n_states, 3), dtype=bool)
        moving = self.standable & ~self.goal_mask
        wall[:, FORWARD] = moving & ((ahead < 0) | (self._succ[:, FORWARD, 0] == np.arange(self.n_states)))
        self._wall_ahead = wall
        for table in (self.free_cells, self.ahead, self._wall_ahead):
            table.setflags(write=False)

    def hazard_transitions(self) -> np.ndarray:
        """bool (S, 3): forward facing a wall (MiniGrid ends the episode with -1 there)."""
        return self._wall_ahead.copy()

    @property
    def full_state(self) -> tuple[int, tuple[int, ...]]:
        """(the agent's state, the balls' cells): the world's whole state."""
        if self._state is None:
            raise RuntimeError("full_state read before reset()")
        return self._state, self.ball_cells

    def _read_balls(self) -> tuple[int, ...]:
        return tuple(int(y) * self.width + int(x) for x, y in (o.cur_pos for o in self.env.unwrapped.obstacles))

    def _check_room(self, when: str) -> None:
        """RuntimeError unless the balls stand on free cells and the rest of the grid is the room F describes."""
        grid = self.env.unwrapped.grid
        code = grid.encode()
        for cell in self.ball_cells:
            y, x = divmod(cell, self.width)
            obj = grid.get(x, y)
            if obj is None or obj.type != "ball" or not self.free_cells[cell]:
                raise RuntimeError(f"{self.name}: obstacle at cell {cell} is not a ball on a free cell {when}")
            code[x, y] = self._grid_code[x, y]
        if not np.array_equal(code, self._grid_code):
            raise RuntimeError(f"{self.name}: the room changed {when} (F describes the room without its balls)")

    def _info(self, collision: bool, goal: bool) -> dict[str, Any]:
        info = super()._info(collision, goal)
        info["ball_cells"] = self.ball_cells
        return info

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[int, dict[str, Any]]:
        """Reset the real env with a seed drawn from this arena's ``np_random``; ``options={"start": s}`` starts the
        agent in state ``s`` (MiniGrid then places the balls around it)."""
        gymnasium.Env.reset(self, seed=seed)
        options = dict(options or {})
        unknown = set(options) - {"start"}
        if unknown:
            raise ValueError(f"unknown reset options {sorted(unknown)}; expected only 'start'")
        base = self.env.unwrapped
        saved = (base.agent_start_pos, base.agent_start_dir)
        if options.get("start") is not None:
            start = operator.index(options["start"])
            if not 0 <= start < self.n_states or not self.standable[start] or self.goal_mask[start]:
                raise ValueError(f"start state {start} is not a cell the agent can stand on outside the goal")
            base.agent_start_pos, base.agent_start_dir = self.pos_dir(start)
        try:
            self.env.reset(seed=int(self.np_random.integers(2**31)))
        finally:
            base.agent_start_pos, base.agent_start_dir = saved
        self.ball_cells = self._read_balls()
        self._check_room("at reset")
        self._state, self._t, self._done = self._read_state(), 0, False
        return self._state, self._info(False, False)

    def step(self, action: int) -> tuple[int, float, bool, bool, dict[str, Any]]:
        """Send ``action`` (MiniGrid's own index) to the real env; read the agent and the balls back."""
        if self._state is None:
            raise RuntimeError("step() called before reset()")
        if self._done:
            raise RuntimeError("step() called after the episode ended; call reset()")
        if isinstance(action, (bool, np.bool_)) or not isinstance(action, (int, np.integer)) or not 0 <= action < 3:
            raise ValueError(f"action must be an integer in 0..2 ({', '.join(self.action_names)}), got {action!r}")
        _, reward, terminated, truncated, _ = self.env.step(int(action))
        self.ball_cells = self._read_balls()
        if self.check_grid:
            self._check_room("during a step")
        nxt = self._read_state()
        self._state, self._t = nxt, self._t + 1
        self._done = bool(terminated or truncated)
        collision = bool(terminated and reward < 0)  # MiniGrid's own verdict: -1 and the end
        return nxt, float(reward), bool(terminated), bool(truncated), self._info(collision, bool(self.goal_mask[nxt]))

    def __repr__(self) -> str:
        return f"DynamicObstaclesArena({self.name!r}, {self.width}x{self.height}, balls={len(self.ball_cells)})"


def make(env_id: str, **kwargs: Any) -> DynamicObstaclesArena:
    """``DynamicObstaclesArena(env_id, **kwargs)``: e.g. ``make("MiniGrid-Dynamic-Obstacles-8x8-v0")``."""
    return DynamicObstaclesArena(env_id, **kwargs)
