"""One check of the options both shield games take, and one wrapping of both: the same input gets the same answer."""

from __future__ import annotations

import pytest
from pettingzoo.utils import wrappers as pz_wrappers

from shieldgame import arenas
from shieldgame.game import env, raw_env
from shieldgame.multi_game import multi_env, raw_multi_env
from shieldgame.ownership import claim, release

GAMES = {
    "one arena": (raw_env, env, lambda: arenas.make("paper-obstacle", phase="test")),
    "joint world": (raw_multi_env, multi_env, lambda: arenas.make_multi("multi-corridor")),
}

BAD = [
    ({"enforce_safety": "yes"}, ValueError, "enforce_safety"),
    ({"max_cycles": 0}, ValueError, "max_cycles"),
    ({"max_cycles": True}, ValueError, "max_cycles"),
    ({"intervention_cost": -0.5}, ValueError, "intervention_cost"),
    ({"intervention_cost": float("nan")}, ValueError, "intervention_cost"),
    ({"collision_penalty": "a lot"}, ValueError, "collision_penalty"),
    ({"render_mode": "window"}, ValueError, "render_mode must be None or one of"),
]


def _error(make, arena, options):
    try:
        make(arena, **options)
    except (ValueError, TypeError) as error:
        return type(error), str(error)
    return None


@pytest.mark.parametrize(("options", "kind", "match"), BAD)
def test_both_games_refuse_a_bad_shared_option_alike_before_holding_the_arena(options, kind, match) -> None:
    answers = []
    for raw, wrapped, make_arena in GAMES.values():
        for make in (raw, wrapped):
            arena = make_arena()
            with pytest.raises(kind, match=match):
                make(arena, **options)
            raw(arena).close()  # nothing held the arena: a game over it can be built
        answers.append(_error(raw, make_arena(), options))
    if "render_mode" not in options:  # each game names its own render modes
        assert answers[0] == answers[1]


@pytest.mark.parametrize("name", list(GAMES))
def test_env_and_multi_env_are_the_same_wrapping(name: str) -> None:
    raw, wrapped, make_arena = GAMES[name]
    game = wrapped(make_arena())
    chain = []
    layer = game
    while isinstance(layer, pz_wrappers.BaseWrapper):
        chain.append(type(layer).__name__)
        layer = layer.env
    assert isinstance(layer, raw)
    assert chain == ["_OrderEnforcing", "AssertOutOfBoundsWrapper", "_IndexActions", "TerminateIllegalWrapper"]
    with pytest.raises(ValueError, match="illegal_reward"):
        wrapped(make_arena(), illegal_reward=float("inf"))
    game.close()


def test_the_ownership_registry_refuses_a_second_holder_and_frees_on_release() -> None:
    arena, first, second = object(), object.__new__(type("Game", (), {})), object.__new__(type("Game", (), {}))
    claim(first, arena)
    claim(first, arena)  # the holder again: nothing changes
    with pytest.raises(ValueError, match="already held by another shield game"):
        claim(second, arena)
    release(second, arena)  # not the holder: nothing changes
    with pytest.raises(ValueError, match="already held"):
        claim(second, arena)
    release(first, arena)
    claim(second, arena)
    release(second, arena)
