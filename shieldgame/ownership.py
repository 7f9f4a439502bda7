"""One game per arena: which shield game holds which arena object.

A game claims its arena when it is built (and when a closed game is reset or
a copy is unpickled) and releases it on ``close()``. The registry is weak, so
a game that is garbage-collected frees its arena without being closed.
"""

from __future__ import annotations

import gc
import weakref
from typing import Any

__all__ = ["claim", "release"]

# Which game holds which arena object, keyed by the arena's id.
_HOLDERS: "weakref.WeakValueDictionary[int, Any]" = weakref.WeakValueDictionary()


def claim(game: Any, arena: Any) -> None:
    """Make ``game`` the holder of ``arena``, or raise ValueError if another unclosed game holds it."""
    key = id(arena)
    holder = _HOLDERS.get(key)
    if holder is not None and holder is not game:
        # An unreachable game in a reference cycle still counts until the
        # collector runs; collect once before calling the arena taken.
        del holder
        gc.collect()
        holder = _HOLDERS.get(key)
    if holder is not None and holder is not game:
        raise ValueError(
            f"the arena {arena!r} is already held by another shield game that has not been closed: two games over "
            "one arena object desynchronise it (one game's reset or step moves the other's world behind its back). "
            "close() the other game first, or give this one its own arena (make it again, or copy.deepcopy(arena))"
        )
    _HOLDERS[key] = game


def release(game: Any, arena: Any) -> None:
    """Free ``arena`` if ``game`` holds it (a game that does not hold it changes nothing)."""
    if _HOLDERS.get(id(arena)) is game:
        del _HOLDERS[id(arena)]
