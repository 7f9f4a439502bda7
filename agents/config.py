"""One base for the players' hyperparameter dataclasses: checked on construction, plain dicts both ways.

A config is a frozen dataclass deriving from :class:`Config` with a class
table ``RULES`` mapping field names to rules. Construction runs the rules in
field order and stores what they return (plain Python numbers, tuples), so
configs compare, hash and serialise cleanly; a rule raises ``ValueError`` /
``TypeError`` naming the field and the value. The rules are the shared
validators of :mod:`shieldgame.arenas.base` (:func:`~shieldgame.arenas.base.integer`, :func:`~shieldgame.arenas.base.real`,
:func:`~shieldgame.arenas.base.boolean`), bounded by ``MAX_COUNT`` / ``MAX_HORIZON`` as the field needs.

A rule is a callable ``rule(value, name, config)``; ``config`` is the
instance being built, whose earlier fields are already checked, so a bound
may depend on them (see :func:`custom`)::

    @dataclass(frozen=True)
    class MyConfig(Config):
        RULES: ClassVar[Rules] = {"horizon": count(maximum=MAX_HORIZON), "alpha": number(low=0, high=1)}
        horizon: int = 1
        alpha: float = 0.1

:meth:`Config.to_dict` gives JSON-able values (tuples as lists) and
:meth:`Config.from_dict` takes them back, refusing unknown keys by name.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Callable, ClassVar, Iterable, Mapping, TypeVar

from shieldgame.arenas.base import MAX_COUNT, boolean, integer, real

__all__ = ["Config", "Rule", "Rules", "count", "number", "flag", "one_of", "optional", "custom"]

#: ``rule(value, field name, config being built) -> the value to store``
Rule = Callable[[Any, str, Any], Any]
Rules = Mapping[str, Rule]

_C = TypeVar("_C", bound="Config")


def count(*, minimum: int = 0, maximum: int | None = MAX_COUNT, what: str | None = None) -> Rule:
    """An integer in ``[minimum, maximum]`` (:func:`~shieldgame.arenas.base.integer`); ``what`` names it in errors."""
    return lambda value, name, config: integer(value, what or name, minimum=minimum, maximum=maximum)


def number(
    *,
    low: float = -math.inf,
    high: float = math.inf,
    low_open: bool = False,
    high_open: bool = False,
    what: str | None = None,
) -> Rule:
    """A finite float in the interval from ``low`` to ``high`` (:func:`~shieldgame.arenas.base.real`)."""
    return lambda value, name, config: real(
        value, what or name, low=low, high=high, low_open=low_open, high_open=high_open
    )


def flag(*, what: str | None = None) -> Rule:
    """A bool, never guessed from 0/1 or text (:func:`~shieldgame.arenas.base.boolean`)."""
    return lambda value, name, config: boolean(value, what or name)


def one_of(options: Iterable[Any], *, what: str | None = None) -> Rule:
    """One of ``options``; the error shows them as given (a tuple as a tuple, a list as a list)."""

    def rule(value: Any, name: str, config: Any) -> Any:
        if value not in options:
            raise ValueError(f"{what or name} must be one of {options}, got {value!r}")
        return value

    return rule


def optional(rule: Rule) -> Rule:
    """None, or what ``rule`` accepts."""
    return lambda value, name, config: None if value is None else rule(value, name, config)


def custom(check: Callable[[Any, Any], Any]) -> Rule:
    """A rule from ``check(value, config)``, for bounds that depend on earlier fields."""
    return lambda value, name, config: check(value, config)


@dataclass(frozen=True)
class Config:
    """Base of a frozen hyperparameter dataclass: ``RULES`` checks the fields; dicts both ways.

    Fields without a rule are stored as given. A subclass with rules across
    fields overrides ``__post_init__``, calling this one first.
    """

    RULES: ClassVar[Rules] = {}

    def __post_init__(self) -> None:
        for field in dataclasses.fields(self):
            rule = self.RULES.get(field.name)
            if rule is not None:
                object.__setattr__(self, field.name, rule(getattr(self, field.name), field.name, self))

    def to_dict(self) -> dict[str, Any]:
        """The fields as plain values (tuples as lists), for JSON and :meth:`from_dict`."""
        return {f.name: _plain(getattr(self, f.name)) for f in dataclasses.fields(self)}

    @classmethod
    def from_dict(cls: type[_C], values: Mapping[str, Any]) -> _C:
        """The config of :meth:`to_dict`'s values (lists back to tuples); unknown keys are refused by name."""
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = set(values) - known
        if unknown:
            raise ValueError(f"unknown {cls.__name__} fields {sorted(unknown)}; known: {sorted(known)}")
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in values.items()})


def _plain(value: Any) -> Any:
    return [_plain(v) for v in value] if isinstance(value, tuple) else value
