"""The exact product of MiniGrid's 5x5 Dynamic-Obstacles room: its odds against MiniGrid's real step, and the exact
and δ controllers over it against the occupancy shield, which never builds it."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("minigrid")

from shieldgame import SafetyController  # noqa: E402
from shieldgame.arenas.minigrid import FORWARD  # noqa: E402
from shieldgame.arenas.minigrid_dynamic import DynamicObstaclesArena  # noqa: E402
from shieldgame.ball_occupancy import BallOccupancy  # noqa: E402
from shieldgame.ball_product import BallProduct  # noqa: E402
from shieldgame.metrics import clopper_pearson  # noqa: E402
from shieldgame.probabilistic import ProbabilisticController  # noqa: E402

ROOM = "MiniGrid-Dynamic-Obstacles-5x5-v0"


@pytest.fixture(scope="module")
def product():
    arena = DynamicObstaclesArena(ROOM)
    arena.reset(seed=0)
    return BallProduct(arena)


def _place(arena: DynamicObstaclesArena, state: int, balls: tuple[int, ...]) -> None:
    """Put MiniGrid's own agent and balls where (state, balls) says."""
    base = arena.env.unwrapped
    for ball in base.obstacles:
        base.grid.set(*ball.cur_pos, None)
    for ball, cell in zip(base.obstacles, balls):
        x, y = cell % arena.width, cell // arena.width
        base.grid.set(x, y, ball)
        ball.cur_pos = (x, y)
    base.agent_pos, base.agent_dir = arena.pos_dir(state)
    arena.ball_cells = tuple(balls)
    arena._state, arena._done = state, False


def test_the_odds_agree_with_minigrids_real_step(product) -> None:
    arena = product.arena
    W = arena.width
    # the agent faces a free cell; both balls have several free cells around them, one of them the cell ahead
    cases = [(arena.state_of((1, 1), 0), (2 * W + 2, 3 * W + 1), FORWARD)]
    for state, balls, action in cases:
        i = product.state_of(state, balls)
        support = dict(zip(product.successors()[i, action], product.transition_probabilities()[1][i, action]))
        counts: dict[int, int] = {}
        runs = 400
        arena.reset(seed=26)
        for _ in range(runs):
            _place(arena, state, balls)
            nxt, _, _, _, info = arena.step(action)
            key = product.collision if info["collision"] else product.state_of(nxt, info["ball_cells"])
            assert support.get(key, 0) > 0, f"MiniGrid went to {key}, which the product gives no probability"
            counts[key] = counts.get(key, 0) + 1
        top = max(counts, key=counts.get)
        lo, hi = clopper_pearson(counts[top], runs, 0.999)
        assert lo <= support[top] <= hi and len(counts) > 3


def test_the_exact_and_delta_controllers_allow_what_the_occupancy_shield_allows(product) -> None:
    occupancy = BallOccupancy(product.arena)
    exact = SafetyController.for_arena(product)
    delta = ProbabilisticController.for_arena(product, delta=0.99, horizon=2)
    assert exact.domain(0)[: product.collision].all()
    tables: dict[tuple[int, ...], np.ndarray] = {}
    for i, (state, balls) in enumerate(product.states):
        if balls not in tables:
            tables[balls] = occupancy.allowed_table(balls)
        allowed = tables[balls][state]
        np.testing.assert_array_equal(allowed, occupancy.allowed(state, balls))
        np.testing.assert_array_equal(exact.allowed(i, 0), allowed, err_msg=f"{state} {balls}")
        np.testing.assert_array_equal(delta.allowed(i, 0), allowed, err_msg=f"{state} {balls}")
    assert {0.0, 1.0} == set(np.unique(delta.values[0][: product.collision]))


def test_a_room_too_large_is_refused_by_name() -> None:
    arena = DynamicObstaclesArena("MiniGrid-Dynamic-Obstacles-8x8-v0")
    arena.reset(seed=0)
    with pytest.raises(ValueError, match="occupancy shield"):
        BallProduct(arena)
