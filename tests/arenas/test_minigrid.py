"""The MiniGrid adapter: F from the grid agrees with MiniGrid's own step on every (state, action)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("minigrid")

from shieldgame import SafetyController  # noqa: E402
from shieldgame.arenas.minigrid import ENV_ACTIONS, FORWARD, STOP, TURN_LEFT, MiniGridArena  # noqa: E402

WORLDS = ["MiniGrid-DistShift1-v0", "MiniGrid-DistShift2-v0", "MiniGrid-LavaGapS7-v0", "MiniGrid-LavaCrossingS9N1-v0"]


@pytest.mark.parametrize("world", WORLDS)
def test_F_agrees_with_the_real_step(world: str) -> None:
    """Place the real agent (agent_pos, agent_dir) in every standable state and apply every action."""
    arena = MiniGridArena(world)
    succ = arena.successors()[:, :, 0]
    base = arena.env.unwrapped
    checked = 0
    for s in np.flatnonzero(arena.standable):
        if arena.goal_mask[s] or arena.hazards(0)[s]:
            continue  # terminal: MiniGrid ends the episode there; F makes them absorbing
        for a in range(arena.n_actions):
            arena.reset(options={"start": int(s)})
            (x, y), d = arena.pos_dir(int(s))
            assert tuple(base.agent_pos) == (x, y) and base.agent_dir == d
            nxt, _, terminated, _, info = arena.step(a)
            assert nxt == succ[s, a], (
                f"{world}: F({arena.pos_dir(int(s))}, {a}) = {arena.pos_dir(int(succ[s, a]))}, MiniGrid went to {arena.pos_dir(nxt)}"
            )
            assert info["collision"] == bool(arena.hazards(1)[nxt])
            assert terminated == bool(arena.goal_mask[nxt] or arena.hazards(1)[nxt])
            checked += 1
    assert checked > 100


def test_walls_block_and_actions_map_to_minigrid() -> None:
    arena = MiniGridArena("MiniGrid-DistShift1-v0")
    s, _ = arena.reset()
    assert arena.pos_dir(s) == ((1, 1), 0) and s == arena.start_state
    assert ENV_ACTIONS[:3] == (0, 1, 2) and ENV_ACTIONS[STOP] == 6  # stop is MiniGrid's no-op "done"
    north = arena.state_of((1, 1), 3)
    assert arena.successors()[north, FORWARD, 0] == north  # wall above
    assert arena.successors()[s, TURN_LEFT, 0] == north
    wall = arena.state_of((0, 0), 0)
    assert (arena.successors()[wall] == -1).all()  # nobody stands in a wall
    lava = arena.hazards(0)
    # DistShift1: lava strips in rows 1 and 2, columns 3..5, every heading
    cells = {arena.pos_dir(int(i))[0] for i in np.flatnonzero(lava)}
    assert cells == {(x, y) for x in (3, 4, 5) for y in (1, 2)}


@pytest.mark.parametrize("world", WORLDS)
def test_shielded_random_agent_never_enters_lava(world: str) -> None:
    arena = MiniGridArena(world)
    controller = SafetyController.for_arena(arena, fallback=arena.fallback_action)
    rng = np.random.default_rng(3)
    accidents, steps = 0, 0
    for episode in range(5):
        s, info = arena.reset(seed=episode)
        controller.check_start(s, 0)
        done = False
        while not done:
            applied = controller.a_safe(s, int(rng.integers(arena.n_actions)), info["t"])
            s, _, terminated, truncated, info = arena.step(applied)
            accidents += info["collision"]
            steps += 1
            done = terminated or truncated
    assert accidents == 0 and steps > 100


def test_unshielded_random_agent_finds_the_lava() -> None:
    arena = MiniGridArena("MiniGrid-LavaGapS7-v0")
    rng = np.random.default_rng(3)
    deaths = 0
    for episode in range(20):
        arena.reset(seed=episode)
        done = False
        while not done:
            _, _, terminated, truncated, info = arena.step(int(rng.integers(arena.n_actions)))
            deaths += info["collision"]
            done = terminated or truncated
    assert deaths > 0


def test_layout_is_frozen_by_layout_seed() -> None:
    """LavaGap draws its gap at reset; the arena keeps the one F describes."""
    a, b = MiniGridArena("MiniGrid-LavaGapS7-v0", layout_seed=0), MiniGridArena("MiniGrid-LavaGapS7-v0", layout_seed=5)
    for seed in range(3):
        a.reset(seed=seed)
        assert np.array_equal(a.env.unwrapped.grid.encode(), a._grid_code)
    assert not np.array_equal(a.hazards(0), b.hazards(0))  # another seed, another gap


def test_dynamic_worlds_are_refused_by_name_and_have_their_own_arena() -> None:
    from shieldgame.arenas.minigrid import make as make_static
    from shieldgame.arenas.minigrid_dynamic import DynamicObstaclesArena, make

    for build in (MiniGridArena, make_static):
        with pytest.raises(ValueError, match="DynamicObstaclesArena"):
            build("MiniGrid-Dynamic-Obstacles-5x5-v0")

    arena = make("MiniGrid-Dynamic-Obstacles-5x5-v0")
    assert isinstance(arena, DynamicObstaclesArena) and arena.n_actions == 3
    _, info = arena.reset(seed=0)
    assert len(info["ball_cells"]) == 2


def test_a_grid_that_changes_during_a_step_is_refused() -> None:
    from minigrid.core.world_object import Wall

    arena = MiniGridArena("MiniGrid-DistShift1-v0")
    arena.reset()
    assert arena.env.unwrapped.grid.get(4, 4) is None
    arena.env.unwrapped.grid.set(4, 4, Wall())  # something other than the agent changes the grid
    with pytest.raises(RuntimeError, match="static"):
        arena.step(STOP)


def test_rgb_render_comes_from_minigrid() -> None:
    arena = MiniGridArena("MiniGrid-DistShift1-v0", render_mode="rgb_array")
    arena.reset()
    frame = arena.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    # render_rgb draws any state without moving the real agent
    elsewhere = arena.render_rgb(arena.state_of((2, 3), 1))
    assert elsewhere.shape == frame.shape and (elsewhere != frame).any()
    assert tuple(arena.env.unwrapped.agent_pos) == (1, 1)
    assert np.array_equal(arena.render_rgb(), arena.render_rgb(arena.state))  # (render() also highlights the view)


def test_bad_input() -> None:
    arena = MiniGridArena("MiniGrid-DistShift1-v0")
    with pytest.raises(RuntimeError, match="before reset"):
        arena.step(0)
    arena.reset()
    with pytest.raises(ValueError, match="action"):
        arena.step(4)
    with pytest.raises(ValueError, match="start state"):
        arena.reset(options={"start": arena.state_of((0, 0), 0)})  # a wall
    with pytest.raises(ValueError, match="start state"):
        arena.reset(options={"start": arena.state_of((3, 1), 0)})  # lava
    with pytest.raises(TypeError, match="MiniGrid"):
        MiniGridArena(__import__("gymnasium").make("FrozenLake-v1"))


def test_in_the_shield_game_with_rgb_frames() -> None:
    """The MiniGrid arena plays in the game unchanged, and the game's rgb_array mode draws it."""
    from shieldgame.agents import FallbackShield
    from shieldgame.game import LEARNER, SHIELD, raw_env

    arena = MiniGridArena("MiniGrid-LavaGapS7-v0")
    controller = SafetyController.for_arena(arena, fallback=arena.fallback_action)
    game = raw_env(arena, controller=controller, render_mode="rgb_array")
    shield = FallbackShield(controller)
    rng = np.random.default_rng(1)
    game.reset(seed=0)
    assert game.render().shape == arena.render_rgb().shape
    deaths = 0
    while not (game.terminations[LEARNER] or game.truncations[LEARNER]):
        game.step(int(rng.integers(arena.n_actions)))
        game.step(shield.act(game.observe(SHIELD)))
        deaths += game.last_step["collision"]
    assert deaths == 0 and game.cycles > 10
