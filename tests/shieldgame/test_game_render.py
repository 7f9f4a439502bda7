"""Frames of the game over worlds that are not grid maps: toy_text through gymnasium's own renderer, MiniGrid."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest

import shieldgame
from shieldgame.arenas.toy_text import ToyTextArena

CLIFF_UP, CLIFF_RIGHT = 0, 1  # CliffWalking's own indices: up, right, down, left


def _own_frame(env_id: str, state: int, mode: str, **kw):
    """What gymnasium's env draws for ``state`` when made with ``render_mode=mode``."""
    env = gymnasium.make(env_id, render_mode=mode, **kw)
    env.reset(seed=0)
    env.unwrapped.s = state
    return env.render()


@pytest.mark.parametrize("env_id,kw", [("CliffWalking-v1", {}), ("FrozenLake-v1", {"is_slippery": False})])
def test_rgb_array_through_the_game_is_gymnasiums_picture(env_id, kw):
    arena = ToyTextArena(env_id, **kw)  # made without a render mode: the game renders anyway
    game = shieldgame.env(arena, render_mode="rgb_array")
    game.reset(seed=0)
    frame = game.render()
    own = _own_frame(env_id, arena.state, "rgb_array", **kw)
    assert frame.dtype == np.uint8 and frame.shape == own.shape
    assert np.array_equal(frame, own)  # nothing proposed yet: gymnasium's frame as it is
    assert arena.env.render_mode is None  # the real env was not switched to another mode


def test_the_overlay_draws_the_arenas_own_actions_on_the_toy_text_frame():
    arena = ToyTextArena("CliffWalking-v1")
    game = shieldgame.env(arena, render_mode="rgb_array")
    game.reset(seed=0)
    plain = game.render()
    game.step(CLIFF_RIGHT)  # from the start cell: into the cliff
    pending = game.render()
    changed = np.argwhere(np.any(pending != plain, axis=2))
    assert len(changed)
    cell = plain.shape[1] // arena.cols  # 64 px cells, the start at row 3, column 0
    assert set((changed[:, 0] // cell).tolist()) == {3}  # the arrow is in the start cell's row ...
    assert changed[:, 1].min() >= cell / 2 - cell * 0.1  # ... from the cell's middle, pointing right: "right" is 1 here
    assert changed[:, 1].max() > cell
    assert not game.unwrapped.safe_mask()[CLIFF_RIGHT]
    game.step(CLIFF_UP)
    after = game.render()
    assert game.unwrapped.last_step["applied"] == CLIFF_UP and not game.unwrapped.last_step["collision"]
    assert after.shape == plain.shape and not np.array_equal(after, pending)


@pytest.mark.parametrize("env_id,kw", [("CliffWalking-v1", {}), ("FrozenLake-v1", {"is_slippery": False})])
def test_ansi_frames_show_the_world_and_name_the_arenas_actions(env_id, kw):
    arena = ToyTextArena(env_id, **kw)
    game = shieldgame.env(arena, render_mode="ansi")
    game.reset(seed=0)
    text = game.render()
    assert text.startswith(_own_frame(env_id, arena.state, "ansi", **kw).rstrip("\n"))  # the env's own map
    assert "state=" not in text
    game.step(1)  # CliffWalking: right (the cliff); FrozenLake: down
    pending = game.render()
    assert f"learner proposed {arena.action_names[1]}" in pending
    safe = int(np.flatnonzero(game.last()[0]["action_mask"])[0])
    game.step(safe)
    done = game.render()
    assert f"proposed {arena.action_names[1]}, applied {arena.action_names[safe]}" in done


def test_minigrid_frames_through_the_game():
    pytest.importorskip("minigrid")
    from shieldgame.arenas.minigrid import MiniGridArena

    arena = MiniGridArena("MiniGrid-LavaGapS5-v0")
    game = shieldgame.env(arena, render_mode="rgb_array")
    game.reset(seed=0)
    plain = game.render()
    game.step(2)  # forward: a heading has no arrow per action, so the frame is MiniGrid's own
    assert np.array_equal(game.render(), plain)
    game.close()
    text = shieldgame.raw_env(arena, render_mode="ansi")
    text.reset(seed=0)
    text.step(2)
    assert "learner proposed forward" in text.render()
