"""The wrapped shield game: the raw game inside the wrappers PettingZoo puts around its own games.

:func:`wrap` is the one wrapping of both ``shieldgame.env`` (one learner)
and ``shieldgame.multi_env`` (k learners).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from pettingzoo import AECEnv
from pettingzoo.utils import wrappers

from shieldgame.arenas.base import real

__all__ = ["wrap", "DEFAULT_ILLEGAL_REWARD"]

#: Reward of the player whose move ``env()``'s TerminateIllegalWrapper refuses
#: (the same value PettingZoo's classic games use).
DEFAULT_ILLEGAL_REWARD = -1.0


def wrap(
    raw: Callable[..., AECEnv], arena: Any, *, illegal_reward: float = DEFAULT_ILLEGAL_REWARD, **options: Any
) -> AECEnv:
    """``raw(arena, **options)`` wrapped as PettingZoo wraps its own games.

    Inside ``TerminateIllegalWrapper`` (an illegal move ends the game, the
    mover gets ``illegal_reward``, nothing is executed),
    ``AssertOutOfBoundsWrapper`` and ``OrderEnforcingWrapper``; a ``bool`` or
    numpy integer action is passed on as a plain int. ``illegal_reward`` is
    checked before the game is built.
    """
    illegal = real(illegal_reward, "illegal_reward")
    game: AECEnv = raw(arena, **options)
    game = wrappers.TerminateIllegalWrapper(game, illegal_reward=illegal)
    game = _IndexActions(game)
    game = wrappers.AssertOutOfBoundsWrapper(game)
    return _OrderEnforcing(game)


class _OrderEnforcing(wrappers.OrderEnforcingWrapper):
    """PettingZoo's order enforcing, and a shallow copy refused as ``raw_env`` refuses it (it would share the game)."""

    def __copy__(self) -> "_OrderEnforcing":
        raise ValueError(
            "copy.copy(game) would give two games over one arena object (see raw_env); "
            "copy.deepcopy(game) or pickle copies the arena with the game"
        )


class _IndexActions(wrappers.BaseWrapper):
    """Passes a ``bool`` or numpy integer action on as a plain int (``True`` is read as 1, like ``raw_env``).

    ``TerminateIllegalWrapper`` indexes the action mask with the action, and a
    bool there would select a boolean mask instead of an element.
    """

    def step(self, action: Any) -> None:
        if isinstance(action, (bool, np.bool_, np.integer)):
            action = int(action)
        super().step(action)
