"""Deprecated aliases: an old module-level name keeps working for one release and warns on every access."""

from __future__ import annotations

import warnings
from collections.abc import Callable, Mapping
from typing import Any

__all__ = ["deprecated_aliases"]


def deprecated_aliases(module: str, aliases: Mapping[str, tuple[str, Any]]) -> Callable[[str], Any]:
    """A module ``__getattr__`` serving ``aliases`` (old name -> (the new name to use, its object)).

    Each access to an old name warns with a ``DeprecationWarning`` naming the
    new one and returns the new object itself; any other missing name raises
    ``AttributeError`` as a module does.
    """

    def __getattr__(name: str) -> Any:
        alias = aliases.get(name)
        if alias is None:
            raise AttributeError(f"module {module!r} has no attribute {name!r}")
        new, value = alias
        warnings.warn(f"{module}.{name} is deprecated and will be removed in the next release; use {new}",
                      DeprecationWarning, stacklevel=2)
        return value

    return __getattr__
