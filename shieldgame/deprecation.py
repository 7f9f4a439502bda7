"""Deprecated aliases: an old module-level name or option keeps working for one release and warns on every use."""

from __future__ import annotations

import warnings
from collections.abc import Callable, Mapping
from typing import Any

__all__ = ["deprecated_aliases", "deprecated_option"]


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


def deprecated_option(options: dict[str, Any], old: str, new: str, where: str, *, stacklevel: int = 2) -> Any:
    """Pop option ``new`` from ``options``, reading the old spelling ``old`` with a ``DeprecationWarning``.

    Returns the value (None when neither is given); both spellings at once
    raise ``ValueError``. ``where`` names the call in the messages
    ("the k-learner game's reset"); ``stacklevel`` counts from the function
    that calls this one (2: its caller), as ``warnings.warn`` counts.
    """
    if old not in options:
        return options.pop(new, None)
    if new in options:
        raise ValueError(f"{where}: options {old!r} and {new!r} are one option; give only {new!r}")
    warnings.warn(f"{where}: option {old!r} is deprecated and will be removed in the next release; use {new!r}",
                  DeprecationWarning, stacklevel=stacklevel + 1)
    return options.pop(old)
