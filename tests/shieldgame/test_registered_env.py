"""``gymnasium.make("shieldgame/Shielded-v0", ...)`` is shielded unless asked otherwise, and says so.

The masks are checked against a controller built here from a fresh copy of
the arena (not the view's own), and the collisions are the arena's.
"""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest

import shieldgame  # noqa: F401  (registers the id)
from shieldgame import SafetyController, ShieldedEnv, arenas
from shieldgame.agents import FallbackShield

ID = "shieldgame/Shielded-v0"
ARENA = "paper-obstacle"
OPTIONS = {"max_steps": 60}


def _controller() -> SafetyController:
    return SafetyController.for_arena(arenas.make(ARENA, phase="test", **OPTIONS))


def _hostile_run(env: gymnasium.Env, controller: SafetyController, steps: int, seed: int) -> list[dict]:
    """Every step's info under a proposer that picks an unsafe action whenever one exists, else a random one."""
    rng = np.random.default_rng(seed)
    view = env.unwrapped
    env.reset(seed=seed)
    infos = []
    for _ in range(steps):
        unsafe = np.flatnonzero(~controller.allowed(view.state, view.t))
        pool = unsafe if len(unsafe) and rng.random() < 0.8 else np.arange(env.action_space.n)
        _, _, terminated, truncated, info = env.step(int(rng.choice(pool)))
        infos.append(info)
        if terminated or truncated:
            env.reset()
    return infos


@pytest.mark.parametrize("mode", ["correct", "mask"])
def test_make_without_a_shield_is_shielded_by_the_fallback_shield(mode: str) -> None:
    env = gymnasium.make(ID, arena=ARENA, phase="test", mode=mode, arena_options=OPTIONS)
    controller = _controller()
    view = env.unwrapped
    assert isinstance(view.shield, FallbackShield)
    assert "shield=FallbackShield" in repr(view)
    infos = _hostile_run(env, controller, 1500, seed=3)
    assert all(info["shielded"] for info in infos)
    assert not any(info["collision"] for info in infos)
    assert sum(info["intervened"] for info in infos) > 100  # the proposer really was hostile


def test_the_mask_of_make_without_a_shield_is_c_t_of_s() -> None:
    env = gymnasium.make(ID, arena=ARENA, phase="test", mode="mask", arena_options=OPTIONS)
    controller = _controller()
    view = env.unwrapped
    rng = np.random.default_rng(0)
    _, info = env.reset(seed=0)
    restricted = 0
    for _ in range(400):
        expected = controller.allowed(view.state, view.t)
        assert np.array_equal(info["action_mask"], expected)
        assert np.array_equal(view.action_masks(), expected)
        restricted += not expected.all()
        _, _, terminated, truncated, info = env.step(int(rng.integers(env.action_space.n)))
        if terminated or truncated:
            _, info = env.reset()
    assert restricted > 20  # states where C_t(s) is not every action were met


def test_shield_by_name_and_by_object() -> None:
    env = gymnasium.make(ID, arena=ARENA, phase="test", shield="fallback", arena_options=OPTIONS)
    assert isinstance(env.unwrapped.shield, FallbackShield)
    assert not any(info["collision"] for info in _hostile_run(env, _controller(), 500, seed=1))
    controller = _controller()
    player = FallbackShield(controller)
    env = gymnasium.make(ID, arena=arenas.make(ARENA, phase="test", **OPTIONS), shield=player, controller=controller)
    assert env.unwrapped.shield is player
    _, info = env.reset(seed=0)
    assert info["shielded"] is True


def test_shield_none_is_the_unshielded_baseline_and_says_so() -> None:
    env = gymnasium.make(ID, arena=ARENA, phase="test", shield="none", mode="mask", arena_options=OPTIONS)
    view = env.unwrapped
    assert view.shield is None
    assert "shield=None (unshielded)" in repr(view)
    _, info = env.reset(seed=0)
    assert info["shielded"] is False and info["action_mask"].all()
    infos = _hostile_run(env, _controller(), 300, seed=2)
    assert not any(info["shielded"] for info in infos)
    assert any(info["collision"] for info in infos)  # nothing in the seat: the hostile proposer collides


def test_shielded_env_itself_keeps_its_unshielded_default() -> None:
    view = ShieldedEnv(ARENA, phase="test")
    assert view.shield is None and "shield=None (unshielded)" in repr(view)
    assert view.reset(seed=0)[1]["shielded"] is False


def test_an_unknown_shield_name_lists_the_names() -> None:
    with pytest.raises(ValueError, match=r"unknown shield 'fallbak'.*fallback.*predictive.*'none'"):
        gymnasium.make(ID, arena=ARENA, shield="fallbak")
    with pytest.raises(TypeError, match="shield must be a player"):
        gymnasium.make(ID, arena=ARENA, shield=3)
