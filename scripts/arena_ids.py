"""What ``--arena`` accepts: shieldgame's arenas, Gymnasium toy_text ids and MiniGrid ids.

``train`` and ``demo`` take any of

* a shieldgame arena name (``paper-obstacle``, ...; ``shieldgame.arenas.names()``),
  with its train and test phases, or a mover arena (``paper-patrol``,
  ``paper-chaser``; ``shieldgame.movers.names()``: a train phase without
  movers, a test phase whose state is the product with them);
* a Gymnasium toy_text id (``CliffWalking-v1``, ``FrozenLake-v1``, ...),
  shielded through its own transition table (``shieldgame.arenas.toy_text``);
* a MiniGrid id (``MiniGrid-LavaGapS7-v0``, ...; the minigrid extra),
  through ``shieldgame.arenas.minigrid``.

A Gymnasium or MiniGrid world is the same world in both phases. Its episode
limit is the id's own (``max_episode_steps``), else :data:`DEFAULT_MAX_STEPS`.
"""

from __future__ import annotations

from typing import Any

import gymnasium

from shieldgame import arenas, movers
from shieldgame.arenas import catalog

__all__ = ["ARENA_HELP", "DEFAULT_MAX_STEPS", "check", "make", "phases"]

#: Episode limit of a Gymnasium id that has none of its own (CliffWalking's episodes never truncate).
DEFAULT_MAX_STEPS = 200

ARENA_HELP = (
    f"a shieldgame arena ({', '.join(arenas.names() + movers.names())}), a Gymnasium toy_text id "
    "(CliffWalking-v1, FrozenLake-v1, ...) or a MiniGrid id (MiniGrid-LavaGapS7-v0, ...; the minigrid extra)"
)


def _is_minigrid(name: str) -> bool:
    return name.startswith("MiniGrid-")


def check(name: str) -> str | None:
    """Why ``name`` is not an arena ``--arena`` accepts, or None (MiniGrid ids need the minigrid extra)."""
    if name in arenas.names() or name in movers.names():
        return None
    if _is_minigrid(name):
        try:
            import minigrid  # noqa: F401  (registers the MiniGrid ids)
        except ImportError:
            return f"{name} needs minigrid, which is not installed: pip install 'shieldgame[minigrid]'"
    if name not in gymnasium.registry:
        return f"unknown arena {name!r}; expected {ARENA_HELP}"
    if not _is_minigrid(name) and "toy_text" not in str(gymnasium.registry[name].entry_point):
        return f"{name} is not a toy_text world (only those publish the transition table a shield needs)"
    return None


def phases(name: str) -> list[str]:
    """The phases of ``name``: a shieldgame arena's own, both for a Gymnasium or MiniGrid world."""
    return catalog.phases(name) if name in arenas.names() else list(catalog.PHASES)  # a mover arena has both


def make(name: str, phase: str = "train", **options: Any) -> Any:
    """The arena ``name`` in ``phase`` (see the module docstring); ``options`` go to the arena's constructor."""
    if name in arenas.names():
        return arenas.make(name, phase=phase, **options)
    if name in movers.names():
        return movers.make(name, phase, **options)
    problem = check(name)
    if problem:
        raise ValueError(problem)
    if _is_minigrid(name):
        from shieldgame.arenas.minigrid import MiniGridArena

        return MiniGridArena(name, **options)
    from shieldgame.arenas.toy_text import ToyTextArena

    limit = gymnasium.registry[name].max_episode_steps
    options.setdefault("max_steps", limit or DEFAULT_MAX_STEPS)
    return ToyTextArena(name, **options)
