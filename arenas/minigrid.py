"""Shield any (static) MiniGrid world: state = (position, direction).

:class:`MiniGridArena` wraps a MiniGrid environment (the ``minigrid`` extra)
as a :class:`~shieldgame.arenas.SafetyRelevant` arena. The agent's full state in a
static MiniGrid world is its cell and its heading, so the arena's state index
is ``(y * width + x) * 4 + direction`` (MiniGrid's directions: 0 east, 1
south, 2 west, 3 north). F is read off the world's grid once:

* turn left / turn right change only the direction;
* forward moves into the cell ahead when MiniGrid lets the agent overlap it
  (empty, goal, lava, floor, open door) and leaves it in place otherwise
  (walls, closed doors, boxes, ...);
* lava cells are the hazard (MiniGrid ends the episode there), goal cells are
  terminal and modelled as absorbing, so the controller sees them as a safe
  sink; cells the agent cannot stand on have no enabled action.

Every applied action still goes to the real MiniGrid env, so MiniGrid's own
step decides what happens; :meth:`MiniGridArena.step` only reads the agent's
position and direction back.

| property          | value                                                           |
|-------------------|-----------------------------------------------------------------|
| Action space      | ``Discrete(4)``: 0 turn left, 1 turn right, 2 forward, 3 stop    |
|                   | (0-2 are MiniGrid's own indices; stop is sent as MiniGrid's      |
|                   | ``done``, which changes nothing)                                 |
| Observation space | ``Discrete(width * height * 4)``: the (cell, direction) index     |
| Reward, end       | MiniGrid's own (goal: ``1 - 0.9 * steps / max_steps``; lava ends) |
| ``info``          | ``t``, ``collision`` (entered lava), ``hazards``, ``goal``        |

Why four actions and not MiniGrid's seven: pickup, drop and toggle are the
only ways a static world's grid can change, and ``done`` does nothing; with
only turn/forward/stop the grid stays exactly as F describes it, and the one
stop-like action is the controller's natural fallback. The paper's five-action
convention (up, down, left, right, stop) does not fit a heading-based agent,
so the arena says its own (``action_names``, and ``fallback_action`` = stop,
which ``SafetyController.for_arena(arena)`` uses).

Worlds whose layout is drawn at reset (``LavaGap``: the gap's row) are frozen
at construction: the real env is reset with ``layout_seed`` every episode, so
the grid that F describes is the grid the agent walks. Worlds that change
their grid while running are refused at the first step that changes it
(``check_grid``), never silently mis-modelled. MiniGrid's Dynamic-Obstacles
worlds, whose balls move every step, have their own arena,
:class:`shieldgame.arenas.minigrid_dynamic.DynamicObstaclesArena` (its state
holds the balls' cells), and a MiniGridArena refuses them by name.
"""

from __future__ import annotations

import operator
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from shieldgame.arenas.base import time_step

try:
    import minigrid  # noqa: F401  (registers the MiniGrid-* ids)
    from minigrid.core.constants import DIR_TO_VEC
    from minigrid.envs import DynamicObstaclesEnv
except ImportError as exc:  # pragma: no cover - exercised only without the extra
    raise ImportError(
        "shieldgame.arenas.minigrid needs the minigrid extra: pip install 'shieldgame[minigrid]'"
    ) from exc

__all__ = ["MiniGridArena", "ACTION_NAMES", "TURN_LEFT", "TURN_RIGHT", "FORWARD", "STOP", "ENV_ACTIONS", "make"]

TURN_LEFT, TURN_RIGHT, FORWARD, STOP = 0, 1, 2, 3
ACTION_NAMES: tuple[str, ...] = ("turn left", "turn right", "forward", "stop")
#: The MiniGrid action each arena action is sent as (stop -> ``done``, a no-op).
ENV_ACTIONS: tuple[int, ...] = (0, 1, 2, 6)


class MiniGridArena(gymnasium.Env):
    """A static MiniGrid world as a shieldable arena (see the module docstring).

    Args:
        env: a MiniGrid id (made with ``gymnasium.make``) or an env instance.
        layout_seed: the seed every real reset uses, so worlds that draw their
            layout at reset keep one layout (the one F describes).
        check_grid: after each step, check that the grid is still the one F
            was built from (raises ``RuntimeError`` otherwise).
        render_mode: passed to ``gymnasium.make`` when ``env`` is an id.
        **make_kwargs: passed to ``gymnasium.make``.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}
    #: What each action index means (for captions and logs).
    action_names: tuple[str, ...] = ACTION_NAMES
    #: Whether the arena models moving obstacles (the Dynamic-Obstacles arena does)
    moving_obstacles = False

    def __init__(
        self,
        env: str | gymnasium.Env,
        *,
        layout_seed: int = 0,
        check_grid: bool = True,
        render_mode: str | None = None,
        **make_kwargs: Any,
    ) -> None:
        if isinstance(env, str):
            env = gymnasium.make(env, render_mode=render_mode, **make_kwargs)
        elif make_kwargs or render_mode is not None:
            raise ValueError(
                "make arguments (render_mode, ...) only apply when env is a MiniGrid id; got an env instance"
            )
        base = getattr(env, "unwrapped", None)
        if base is None or not hasattr(base, "grid") or not hasattr(base, "agent_dir"):
            raise TypeError(f"env must be a MiniGrid environment, got {type(env).__name__}")
        if isinstance(base, DynamicObstaclesEnv) and not self.moving_obstacles:
            raise ValueError(
                "a Dynamic-Obstacles world's balls move every step: use "
                "shieldgame.arenas.minigrid_dynamic.DynamicObstaclesArena (or minigrid_dynamic.make)"
            )
        self.env = env
        self.name = env.spec.id if env.spec is not None else type(base).__name__
        self.render_mode = env.render_mode
        self.layout_seed = operator.index(layout_seed)
        self.check_grid = bool(check_grid)
        env.reset(seed=self.layout_seed)
        self.width, self.height = int(base.grid.width), int(base.grid.height)
        self._grid_code = base.grid.encode()
        self.start_state = self.state_of(base.agent_pos, base.agent_dir)
        self.n_states = self.width * self.height * 4
        self.n_actions = len(ENV_ACTIONS)
        self.observation_space = spaces.Discrete(self.n_states)
        self.action_space = spaces.Discrete(self.n_actions)
        self.hazards_constant_from = 0
        self.fallback_action = STOP
        self._build(base)
        self._state: int | None = None
        self._t = 0
        self._done = False

    # -- numbering ----------------------------------------------------------
    def state_of(self, pos: Any, direction: int) -> int:
        """The state index of agent position ``pos = (x, y)`` heading ``direction``."""
        x, y = (int(v) for v in pos)
        d = operator.index(direction)
        if not (0 <= x < self.width and 0 <= y < self.height and 0 <= d < 4):
            raise ValueError(f"(x, y, dir) must be within {self.width}x{self.height}x4, got ({x}, {y}, {d})")
        return (y * self.width + x) * 4 + d

    def pos_dir(self, state: int) -> tuple[tuple[int, int], int]:
        """((x, y), direction) of a state index."""
        s = operator.index(state)
        if not 0 <= s < self.n_states:
            raise ValueError(f"state must be in 0..{self.n_states - 1}, got {s}")
        cell, d = divmod(s, 4)
        y, x = divmod(cell, self.width)
        return (x, y), d

    # -- F from the grid ----------------------------------------------------
    def _build(self, base: Any) -> None:
        W, H = self.width, self.height
        succ = np.full((self.n_states, self.n_actions, 1), -1, dtype=np.int64)
        lava = np.zeros(self.n_states, dtype=bool)
        goal = np.zeros(self.n_states, dtype=bool)
        door = np.zeros(self.n_states, dtype=bool)
        standable = np.zeros(self.n_states, dtype=bool)
        for y in range(H):
            for x in range(W):
                obj = base.grid.get(x, y)
                if obj is not None and not obj.can_overlap():
                    continue  # the agent can never stand here: nothing enabled
                kind = None if obj is None else obj.type
                for d in range(4):
                    s = self.state_of((x, y), d)
                    standable[s] = True
                    door[s] = kind == "door"
                    if kind in ("goal", "lava"):
                        # MiniGrid ends the episode here; absorbing keeps the goal a safe sink.
                        succ[s, :, 0] = s
                        lava[s] = kind == "lava"
                        goal[s] = kind == "goal"
                        continue
                    succ[s, TURN_LEFT, 0] = self.state_of((x, y), (d - 1) % 4)
                    succ[s, TURN_RIGHT, 0] = self.state_of((x, y), (d + 1) % 4)
                    succ[s, STOP, 0] = s
                    dx, dy = (int(v) for v in DIR_TO_VEC[d])
                    fx, fy = x + dx, y + dy
                    inside = 0 <= fx < W and 0 <= fy < H
                    ahead = base.grid.get(fx, fy) if inside else None
                    moves = inside and (ahead is None or ahead.can_overlap())
                    succ[s, FORWARD, 0] = self.state_of((fx, fy), d) if moves else s
        succ.setflags(write=False)
        for a in (lava, goal, standable, door):
            a.setflags(write=False)
        self._succ, self._lava, self.goal_mask, self.standable = succ, lava, goal, standable
        self._door = door

    def successors(self) -> np.ndarray:
        """int64 (S, 4, 1): the next state of each (state, action); -1 where the agent cannot stand."""
        return self._succ.copy()

    def hazards(self, t: int) -> np.ndarray:
        """bool (S,): the lava cells, every heading (the same at every t)."""
        time_step(t)
        return self._lava.copy()

    def state_labels(self, t: int = 0) -> dict[str, np.ndarray]:
        """{label: bool (S,)}: ``lava``, ``goal`` and ``door`` (an open door's cell), every heading."""
        return {"lava": self._lava.copy(), "goal": self.goal_mask.copy(), "door": self._door.copy()}

    def hazard_transitions(self) -> None:
        """MiniGrid's accidents are states (lava), never transitions."""
        return None

    # -- gymnasium API ------------------------------------------------------
    @property
    def state(self) -> int | None:
        return self._state

    @property
    def t(self) -> int:
        return self._t

    def _read_state(self) -> int:
        base = self.env.unwrapped
        return self.state_of(base.agent_pos, base.agent_dir)

    def _info(self, collision: bool, goal: bool) -> dict[str, Any]:
        return {"t": self._t, "collision": collision, "hazards": self._lava.copy(), "goal": goal}

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[int, dict[str, Any]]:
        """Reset the real env (with ``layout_seed``); ``options={"start": s}`` places the agent in state ``s``.

        ``seed`` seeds this arena's own ``np_random`` only: the real env's
        seed is the layout, which must stay the one F was built from.
        """
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = set(options) - {"start"}
        if unknown:
            raise ValueError(f"unknown reset options {sorted(unknown)}; expected only 'start'")
        self.env.reset(seed=self.layout_seed)
        base = self.env.unwrapped
        if not np.array_equal(base.grid.encode(), self._grid_code):
            raise RuntimeError(f"{self.name}: the grid changed at reset although layout_seed is fixed")
        if options.get("start") is not None:
            start = operator.index(options["start"])
            if (
                not 0 <= start < self.n_states
                or not self.standable[start]
                or self._lava[start]
                or self.goal_mask[start]
            ):
                raise ValueError(f"start state {start} is not a cell the agent can stand on outside lava and goal")
            (x, y), d = self.pos_dir(start)
            base.agent_pos, base.agent_dir = (x, y), d
        self._state, self._t, self._done = self._read_state(), 0, False
        return self._state, self._info(False, False)

    def step(self, action: int) -> tuple[int, float, bool, bool, dict[str, Any]]:
        """Send ``action`` (as MiniGrid's own action) to the real env and read the state back."""
        if self._state is None:
            raise RuntimeError("step() called before reset()")
        if self._done:
            raise RuntimeError("step() called after the episode ended; call reset()")
        if (
            isinstance(action, (bool, np.bool_))
            or not isinstance(action, (int, np.integer))
            or not 0 <= action < self.n_actions
        ):
            raise ValueError(
                f"action must be an integer in 0..{self.n_actions - 1} ({', '.join(ACTION_NAMES)}), got {action!r}"
            )
        _, reward, terminated, truncated, _ = self.env.step(ENV_ACTIONS[int(action)])
        if self.check_grid and not np.array_equal(self.env.unwrapped.grid.encode(), self._grid_code):
            raise RuntimeError(f"{self.name} changed its grid during a step; MiniGridArena models static worlds only")
        nxt = self._read_state()
        self._state, self._t = nxt, self._t + 1
        self._done = bool(terminated or truncated)
        collision = bool(self._lava[nxt])
        return nxt, float(reward), bool(terminated), bool(truncated), self._info(collision, bool(self.goal_mask[nxt]))

    def render(self) -> Any:
        """MiniGrid's own rgb frame (make the arena with ``render_mode="rgb_array"``)."""
        return self.env.render()

    def render_rgb(self, state: int | None = None, t: int | None = None, **_: Any) -> np.ndarray:
        """MiniGrid's own full-grid picture with the agent in ``state`` (default: where it is).

        The shield game's ``rgb_array`` mode calls this; MiniGrid draws its
        agent from ``agent_pos``/``agent_dir``, so those are set for the frame
        and put back afterwards. Proposed/applied arrows are not drawn (a
        heading-based agent has no arrow per action).
        """
        base = self.env.unwrapped
        saved = (base.agent_pos, base.agent_dir)
        try:
            if state is not None:
                (x, y), d = self.pos_dir(state)
                base.agent_pos, base.agent_dir = (x, y), d
            return base.get_frame(highlight=False, tile_size=getattr(base, "tile_size", 32), agent_pov=False)
        finally:
            base.agent_pos, base.agent_dir = saved

    def render_ansi(self, state: int | None = None, t: int | None = None, **_: Any) -> str:
        """MiniGrid's own text grid (``pprint_grid``: walls ``WG``, lava ``VR``, the agent an arrow) for ``state``."""
        base = self.env.unwrapped
        saved = (base.agent_pos, base.agent_dir)
        try:
            if state is not None:
                (x, y), d = self.pos_dir(state)
                base.agent_pos, base.agent_dir = (x, y), d
            return base.pprint_grid() + "\n"
        finally:
            base.agent_pos, base.agent_dir = saved

    def close(self) -> None:
        self.env.close()

    def __repr__(self) -> str:
        return f"MiniGridArena({self.name!r}, {self.width}x{self.height}, layout_seed={self.layout_seed})"


def make(env_id: str, **kwargs: Any) -> MiniGridArena:
    """``MiniGridArena(env_id, **kwargs)``: e.g. ``make("MiniGrid-DistShift1-v0")`` (a Dynamic-Obstacles id is
    refused, naming its own arena)."""
    return MiniGridArena(env_id, **kwargs)
