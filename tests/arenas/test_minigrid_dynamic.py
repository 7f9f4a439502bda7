"""MiniGrid's Dynamic-Obstacles rooms through the adapter: the model agrees with MiniGrid's real step, the occupancy
contains where the balls went, the collision rule, and the occupancy shield against random and hostile proposers."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("minigrid")

from shieldgame.arenas.minigrid import FORWARD  # noqa: E402
from shieldgame.arenas.minigrid_dynamic import DynamicObstaclesArena  # noqa: E402
from shieldgame.ball_occupancy import BallOccupancy  # noqa: E402
from shieldgame.scripts.mover_minigrid import stress  # noqa: E402

ROOMS = [
    "MiniGrid-Dynamic-Obstacles-5x5-v0",
    "MiniGrid-Dynamic-Obstacles-8x8-v0",
    "MiniGrid-Dynamic-Obstacles-16x16-v0",
]


def _king(a: int, b: int, width: int) -> int:
    return max(abs(a % width - b % width), abs(a // width - b // width))


@pytest.mark.parametrize("room", ROOMS)
def test_the_model_agrees_with_the_real_step_and_the_occupancy_holds_the_balls(room: str) -> None:
    """Random rollouts: each step is checked against MiniGrid's rules read from its source, not the adapter's F."""
    arena = DynamicObstaclesArena(room)
    model = BallOccupancy(arena)
    succ = arena.successors()[:, :, 0]
    rng = np.random.default_rng(26)
    W = arena.width
    checked = blocked = collisions = 0
    state, info = arena.reset(seed=1)
    for _ in range(100):
        balls, action = arena.ball_cells, int(rng.integers(3))
        reach = model.arrival(balls)
        nxt, reward, terminated, truncated, info = arena.step(action)
        new = info["ball_cells"]
        here, ahead = state // 4, int(arena.ahead[state])
        # each ball jumped within its 3x3 neighbourhood onto a free cell, never onto the agent
        assert all(_king(a, b, W) <= 1 and arena.free_cells[b] and b != here for a, b in zip(balls, new))
        assert all(reach[b] <= 1 for b in new), "the occupancy O(1) misses where a ball went"
        assert len(set(new)) == len(new)
        wall = not arena.free_cells[ahead] and not arena.goal_mask[ahead * 4]
        hit = action == FORWARD and (ahead in balls or wall)
        assert info["collision"] == hit and (reward == -1) == hit
        collisions += hit
        if action == FORWARD and not hit and ahead in new:
            assert nxt == state  # a ball moved in front during the step: blocked, no collision
            blocked += 1
        elif not hit:
            assert nxt == succ[state, action]
        checked += 1
        state = nxt
        if terminated or truncated:
            state, info = arena.reset(seed=int(rng.integers(1 << 30)))
    assert checked == 100 and collisions > 0


def test_forward_into_a_cell_that_held_a_ball_ends_the_episode_even_when_it_left() -> None:
    arena = DynamicObstaclesArena("MiniGrid-Dynamic-Obstacles-5x5-v0")
    base = arena.env.unwrapped
    for seed in range(40):
        state, _ = arena.reset(seed=seed)
        ahead = int(arena.ahead[state])  # (2, 1): the agent starts at (1, 1) facing east
        ball = base.obstacles[0]
        old = tuple(ball.cur_pos)
        base.grid.set(*old, None)
        x, y = ahead % arena.width, ahead // arena.width
        if base.grid.get(x, y) is not None:
            continue
        base.grid.set(x, y, ball)
        ball.cur_pos = (x, y)
        arena.ball_cells = arena._read_balls()
        _, reward, terminated, _, info = arena.step(FORWARD)
        assert terminated and reward == -1 and info["collision"]
        if info["ball_cells"][0] != ahead:
            return  # the ball had left the cell: still a collision
    pytest.fail("the ball never left the cell ahead in 40 tries")


def test_turns_are_always_allowed_and_the_horizon_never_narrows_the_shield() -> None:
    arena = DynamicObstaclesArena("MiniGrid-Dynamic-Obstacles-8x8-v0")
    model = BallOccupancy(arena)
    rng = np.random.default_rng(3)
    free = np.flatnonzero(arena.free_cells)
    for _ in range(30):
        balls = tuple(int(c) for c in rng.choice(free, size=4, replace=False))
        domains = model.domains(balls)
        assert domains.shape[0] >= 2 and (domains[:, arena.standable]).all()
        for s in rng.choice(np.flatnonzero(arena.standable & ~arena.goal_mask), size=10):
            allowed = model.allowed(int(s), balls)
            ahead = int(arena.ahead[s])
            assert allowed[0] and allowed[1]
            clear = bool(arena.free_cells[ahead] or arena.goal_mask[ahead * 4]) and ahead not in balls
            assert allowed[FORWARD] == clear
    with pytest.raises(ValueError, match="cannot be in cell 0"):
        model.allowed(int(arena.start_state), (0, 9, 10, 11))


@pytest.mark.parametrize(("room", "steps"), [(ROOMS[1], 200), (ROOMS[2], 200)])
def test_occupancy_shield_stress_zero_collisions_and_the_unshielded_collide(room: str, steps: int) -> None:
    """CI's short version of ``shieldgame movers minigrid --soak``."""
    shielded = stress(room, steps, seed=26)
    assert shielded["random collisions"] == 0 and shielded["adversarial collisions"] == 0
    assert shielded["adversarial interventions"] > 5 and shielded["random steps"] == steps // 2
    unshielded = stress(room, 200, seed=26, shielded=False)
    assert unshielded["adversarial collisions"] > 0  # the check can fail: without the shield the hostile one collides
