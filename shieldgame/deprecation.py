"""Deprecated aliases: an old module-level name or option keeps working for one release and warns on every use."""

from __future__ import annotations

import importlib
import importlib.machinery
import types
import warnings
from collections.abc import Callable, Mapping
from typing import Any

__all__ = [
    "deprecated_aliases",
    "deprecated_option",
    "deprecated_value",
    "moved_module",
    "moved_names",
    "warn_deprecated",
]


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
        warn_deprecated(f"{module}.{name}", new)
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
    warnings.warn(
        f"{where}: option {old!r} is deprecated and will be removed in the next release; use {new!r}",
        DeprecationWarning,
        stacklevel=stacklevel + 1,
    )
    return options.pop(old)


def deprecated_value(value: Any, renamed: Mapping[str, str], what: str, *, stacklevel: int = 2) -> Any:
    """``value``, or the new spelling of an old one (``renamed``: old -> new), read with a ``DeprecationWarning``.

    ``what`` names the option in the message (``"credit"``); ``stacklevel`` counts as in
    :func:`deprecated_option`.
    """
    if not isinstance(value, str) or value not in renamed:
        return value
    new = renamed[value]
    warnings.warn(
        f"{what}={value!r} is deprecated and will be removed in the next release; use {what}={new!r}",
        DeprecationWarning,
        stacklevel=stacklevel + 1,
    )
    return new


def moved_module(old: str, new: str) -> types.ModuleType:
    """A stand-in for the renamed module ``old``, to put in ``sys.modules``: its names are ``new``'s, and each warns.

    ``from <old> import name`` and ``<old>.name`` warn with a ``DeprecationWarning``
    naming ``<new>.name`` and return that object; ``new`` is imported only then,
    so registering the stand-in costs nothing. It is a module of its own
    and no file, so the package never gets it as an attribute.
    """
    module = types.ModuleType(old, f"Deprecated: the module {old} is now {new}.")
    module.__spec__ = importlib.machinery.ModuleSpec(old, None)

    def __getattr__(name: str) -> Any:
        if name == "__all__":  # ``from <old> import *``: the new module's names, each of which warns
            warn_deprecated(old, new)
            return list(getattr(importlib.import_module(new), "__all__", ()))
        if name.startswith("__"):
            raise AttributeError(f"module {old!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(new), name)  # AttributeError as the new module raises it
        warn_deprecated(f"{old}.{name}", f"{new}.{name}")
        return value

    module.__getattr__ = __getattr__  # type: ignore[method-assign]
    return module


def moved_names(
    package: str, homes: Mapping[str, str], *, otherwise: Callable[[str], Any] | None = None
) -> Callable[[str], Any]:
    """A package ``__getattr__`` serving the names withdrawn from its top (name -> the module that defines it).

    Each access to a withdrawn name warns with a ``DeprecationWarning`` naming
    the import to use, ``<home>.<name>``, and returns that object; the home is
    imported only then, so a package that withdraws a heavy name stays cheap to
    import. Nothing is cached in the package: every access warns. Any other
    name goes to ``otherwise`` (the package's own lazy names), or raises
    ``AttributeError`` as a module does.
    """

    def __getattr__(name: str) -> Any:
        home = homes.get(name)
        if home is not None:
            warn_deprecated(f"{package}.{name}", f"{home}.{name}")
            return getattr(importlib.import_module(home), name)
        if otherwise is not None:
            return otherwise(name)
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    return __getattr__


def warn_deprecated(old: str, new: str, *, stacklevel: int = 2) -> None:
    """Warn (``DeprecationWarning``) that the name ``old`` goes in the next release and ``new`` replaces it.

    ``stacklevel`` counts as :func:`warnings.warn` does, from this function's caller: the default points at
    the line that used the old name when the caller is a module's ``__getattr__``.
    """
    warnings.warn(
        f"{old} is deprecated and will be removed in the next release; use {new}",
        DeprecationWarning,
        stacklevel=stacklevel + 1,
    )
