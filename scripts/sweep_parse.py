"""Reading a grid file: every section of the TOML checked, the ``[[learner]]`` and ``[[shield]]`` axes expanded.

:func:`parse` is what :func:`shieldgame.scripts.sweep_grid.parse_grid` runs:
one function a section of the file, called in a fixed order (the first
problem found is the one reported), each raising a
:class:`~shieldgame.scripts.sweep_spec.GridError` that names the file and the
entry. What only the worlds can tell (a learner's options, the start cells,
the size) is :mod:`shieldgame.scripts.sweep_check`'s.
"""

from __future__ import annotations

import itertools
import math
import zlib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from shieldgame.scripts.sweep_spec import (
    DEFAULT_METRICS,
    MAX_NAME,
    MAX_RUNS,
    METRICS,
    SHIELD_KINDS,
    TRAIN_SHIELDS,
    Grid,
    GridError,
    LearnerSpec,
    Protocol,
    ShieldSpec,
    Summary,
    _freeze,
)

__all__ = ["parse"]

_TOP_KEYS = {"name", "worlds", "seeds", "credit", "proposal_penalty", "protocol", "learner", "shield", "summary"}
_LEARNER_KEYS = {"name", "kind", "options", "axes", "train_phase", "train_shield", "seed_key", "seeds"}
_SHIELD_KEYS = {"name", "kind", "options", "axes", "learners", "seed_keys"}
_PROTOCOL_KEYS = {"train_phase", "test_phase", "max_steps", "starts", "train_shield"}
#: The grid-level keys that become axes of every learner that learns by a credit rule.
_CREDIT_KEYS = ("credit", "proposal_penalty")
_SUMMARY_KEYS = {"group_by", "plot_axis", "metrics"}


def _fail(where: str, message: str) -> GridError:
    return GridError(f"{where}: {message}")


def _check_keys(where: str, table: Any, allowed: set[str]) -> Mapping[str, Any]:
    if not isinstance(table, Mapping):
        raise _fail(where, f"expected a table, got {type(table).__name__}")
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise _fail(
            where,
            f"unknown key{'s' if len(unknown) > 1 else ''} {', '.join(unknown)}; known: {', '.join(sorted(allowed))}",
        )
    return table


def _count(where: str, value: Any, *, minimum: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum or value > 2**31 - 1:
        raise _fail(where, f"expected an integer >= {minimum}, got {value!r}")
    return value


def _name(where: str, value: Any) -> str:
    if not isinstance(value, str) or not value.strip():
        raise _fail(where, f"expected a non-empty name, got {value!r}")
    return value


def _axes(where: str, entry: Mapping[str, Any], options: Mapping[str, Any]) -> Mapping[str, Any]:
    """The entry's ``axes`` table, checked: each a non-empty list, none also a fixed option."""
    axes = entry.get("axes", {}) or {}
    if not isinstance(axes, Mapping):
        raise _fail(f"{where}.axes", "expected a table of option = [values]")
    for axis, values in axes.items():
        if not isinstance(values, list) or not values:
            raise _fail(f"{where}.axes.{axis}", f"expected a non-empty list of values, got {values!r}")
        if axis in options:
            raise _fail(f"{where}.axes.{axis}", "is both a fixed option and an axis")
    return axes


def _label(where: str, name: str, values: Mapping[str, Any]) -> str:
    """A point's name: the entry's name formatted with the axis values, or the name with them in brackets."""
    if "{" not in name:
        return f"{name}[" + ",".join(f"{k}={v}" for k, v in values.items()) + "]"
    try:
        return name.format(**values)
    except (KeyError, IndexError, ValueError) as err:
        raise _fail(f"{where}.name", f"{name!r} names an unknown axis: {err}") from None


def _expand(
    where: str, entry: Mapping[str, Any], extra: Mapping[str, list[Any]] | None = None
) -> list[tuple[str, dict[str, Any], str]]:
    """(name, options, seed text) for every point of the entry's axes and then ``extra``'s (the product, in order).

    The seed text is the point's name over the entry's own axes only: a learner's default seed key hashes
    it, so the points of the grid's credit axes (``extra``) train from the same seeds.
    """
    name = _name(f"{where}.name", entry.get("name", entry.get("kind")))
    if not isinstance(entry.get("options", {}), Mapping):
        raise _fail(f"{where}.options", f"expected a table of option = value, got {entry.get('options')!r}")
    options = dict(entry.get("options", {}) or {})
    own = dict(_axes(where, entry, options))
    fixed, extra = _grid_axes(where, extra or {}, options, own)
    options |= fixed
    axes = {**own, **extra}
    if not axes:
        return [(name, options, name)]
    points = math.prod(len(values) for values in axes.values())
    if points > MAX_RUNS:  # counted before the product is made
        raise _fail(f"{where}.axes", f"{points:,} configurations; a grid holds at most {MAX_RUNS:,} runs")
    out = []
    for point in itertools.product(*axes.values()):
        values = dict(zip(axes, point))
        own_values = {k: v for k, v in values.items() if k in own}
        seed_text = _seed_text(name, own_values) if extra else _label(where, name, values)
        out.append((_label(where, name, values), {**options, **values}, seed_text))
    return out


def _grid_axes(
    where: str, extra: Mapping[str, list[Any]], options: Mapping[str, Any], own: Mapping[str, Any]
) -> tuple[dict[str, Any], dict[str, list[Any]]]:
    """The grid's axes for one entry as (fixed options, axes): one value is a fixed option, a list an axis.

    An entry that sets one of them itself is refused.
    """
    for axis in extra:
        if axis in options or axis in own:
            raise _fail(f"{where}.options", f"{axis} is given for the whole grid; the learner may not set it too")
    fixed = {axis: values[0] for axis, values in extra.items() if len(values) == 1}
    return fixed, {axis: values for axis, values in extra.items() if len(values) > 1}


class _Kept(dict):
    """Format fields of the grid's axes kept as written (``{credit}``) when a name is formatted without them."""

    def __missing__(self, key: str) -> str:
        return "{" + key + "}"


def _seed_text(name: str, own: Mapping[str, Any]) -> str:
    """A learner point's name over its own axes only (the text its default seed key hashes)."""
    if "{" in name:
        try:
            return name.format_map(_Kept(own))
        except (IndexError, ValueError):  # a format spec on a missing field: the name as written
            return name
    return f"{name}[" + ",".join(f"{k}={v}" for k, v in own.items()) + "]" if own else name


def _parse_credit(source: str, top: Mapping[str, Any]) -> dict[str, list[Any]]:
    """The grid's ``credit`` and ``proposal_penalty``: each a value or a non-empty list, checked, as axes."""
    from shieldgame.credit import credit_rule, proposal_penalty

    check = {"credit": credit_rule, "proposal_penalty": proposal_penalty}
    axes: dict[str, list[Any]] = {}
    for key in _CREDIT_KEYS:
        if key not in top:
            continue
        values = top[key] if isinstance(top[key], list) else [top[key]]
        if not values:
            raise _fail(f"{source}: {key}", "expected a value or a non-empty list of values")
        try:
            axes[key] = list(dict.fromkeys(check[key](v) for v in values))
        except (ValueError, TypeError) as err:
            raise _fail(f"{source}: {key}", str(err)) from None
    return axes


def _train_shield(where: str, value: Any) -> str:
    if value not in TRAIN_SHIELDS:
        raise _fail(where, f"expected one of {', '.join(map(repr, TRAIN_SHIELDS))}, got {value!r}")
    return value


def _check_world(where: str, world: Any) -> str:
    from shieldgame.scripts import arena_ids

    world = _name(where, world)
    problem = arena_ids.check(world)
    if problem:
        raise _fail(where, problem)
    return world


# One function a section of the file, called by parse_grid in the order the
# checks have always run (the first problem found is the one reported).
def _parse_worlds(source: str, worlds: Any) -> tuple[str, ...]:
    if isinstance(worlds, str):
        worlds = [worlds]
    if not isinstance(worlds, list) or not worlds:
        raise _fail(f"{source}: worlds", "expected a non-empty list of arena names or Gymnasium ids")
    return tuple(dict.fromkeys(_check_world(f"{source}: worlds[{i}]", w) for i, w in enumerate(worlds)))


def _parse_seeds(source: str, value: Any) -> tuple[int, ...]:
    where = f"{source}: seeds"
    if isinstance(value, list):
        if not value:
            raise _fail(where, "expected a count or a non-empty list of seeds")
        return tuple(dict.fromkeys(_count(where, s, minimum=0) for s in value))
    count = _count(where, value)
    if count > MAX_RUNS:  # refused before the seeds are made
        raise _fail(where, f"{count:,} seeds; a grid holds at most {MAX_RUNS:,} runs")
    return tuple(range(count))


def _parse_starts(where: str, starts: Any) -> str | tuple[int, ...]:
    if isinstance(starts, list):
        if not starts:
            raise _fail(where, 'expected "default" or a non-empty list of cells')
        return tuple(_count(where, c, minimum=0) for c in starts)
    if starts != "default":
        raise _fail(where, f'expected "default" or a list of 0-based cells, got {starts!r}')
    return starts


def _parse_protocol(source: str, table: Any) -> Protocol:
    where = f"{source}: [protocol]"
    proto = _check_keys(where, table, _PROTOCOL_KEYS)
    starts = _parse_starts(f"{where} starts", proto.get("starts", "default"))
    return Protocol(
        train_phase=_name(f"{where} train_phase", proto.get("train_phase", "train")),
        test_phase=_name(f"{where} test_phase", proto.get("test_phase", "test")),
        max_steps=_count(f"{where} max_steps", proto.get("max_steps", 100)),
        starts=starts,
        train_shield=_train_shield(f"{where} train_shield", proto.get("train_shield", "none")),
    )


def _entries(source: str, entries: Any, what: str) -> list[Any]:
    """The ``[[what]]`` entries: a non-empty array of tables."""
    if not isinstance(entries, list) or not entries:
        raise _fail(source, f"needs at least one [[{what}]]")
    return entries


def _learner_specs(where: str, entry: Any, protocol: Protocol, credit: Mapping[str, list[Any]]) -> list[LearnerSpec]:
    """The learner configurations of one ``[[learner]]`` entry (one per point of its axes and the grid's credit)."""
    from shieldgame.agents.registry import VALUE_LEARNERS, learner_names

    entry = _check_keys(where, entry, _LEARNER_KEYS)
    kind = _name(f"{where}.kind", entry.get("kind"))
    if kind not in learner_names():
        raise _fail(f"{where}.kind", f"unknown learner {kind!r}; known learners: {', '.join(learner_names())}")
    train_shield = entry.get("train_shield")
    if train_shield is not None:
        train_shield = _train_shield(f"{where}.train_shield", train_shield)
    if kind not in VALUE_LEARNERS:  # it does not learn: the protocol's train_shield does not apply to it
        if train_shield not in (None, "none"):
            raise _fail(
                f"{where}.train_shield", f"a {kind} learner does not train; only {', '.join(VALUE_LEARNERS)} do"
            )
        train_shield = "none"
    trains_shielded = (train_shield or protocol.train_shield) != "none"
    extra = credit if kind in VALUE_LEARNERS else {}
    if extra and not trains_shielded:
        raise _fail(
            where,
            f"the grid's {' and '.join(extra)} only change what a learner learns under a shield, and this one "
            'trains unshielded: set [protocol] train_shield (or the learner\'s) to "fallback" or "predictive"',
        )
    seed_key, limit = entry.get("seed_key"), entry.get("seeds")
    train_phase = None if entry.get("train_phase") is None else _name(f"{where}.train_phase", entry["train_phase"])
    return [
        LearnerSpec(
            name=label,
            kind=kind,
            options=_freeze(options),
            train_phase=train_phase,
            seed_key=(
                zlib.crc32(seed_text.encode("utf-8"))
                if seed_key is None
                else _count(f"{where}.seed_key", seed_key, minimum=0)
            ),
            seeds=None if limit is None else _count(f"{where}.seeds", limit, minimum=0),
            base=str(entry.get("name", kind)),
            train_shield=train_shield,
        )
        for label, options, seed_text in _expand(where, entry, extra)
    ]


def _parse_learners(
    source: str, entries: Any, protocol: Protocol, credit: Mapping[str, list[Any]]
) -> list[LearnerSpec]:
    from shieldgame.agents.registry import VALUE_LEARNERS

    learners = [
        spec
        for i, entry in enumerate(_entries(source, entries, "learner"))
        for spec in _learner_specs(f"{source}: [[learner]] {i + 1}", entry, protocol, credit)
    ]
    if credit and not any(lr.kind in VALUE_LEARNERS for lr in learners):
        raise _fail(
            f"{source}: {next(iter(credit))}", f"no [[learner]] learns by a credit rule ({', '.join(VALUE_LEARNERS)})"
        )
    _unique(source, "learner", [lr.name for lr in learners])
    return learners


def _seed_keys(where: str, seed_keys: Any) -> list[Any]:
    """A shield's ``seed_keys``: non-negative integers or option names (``"epsilon*1e6"`` scales)."""
    if not isinstance(seed_keys, list) or not all(
        (isinstance(k, int) and not isinstance(k, bool) and k >= 0) or isinstance(k, str) for k in seed_keys
    ):
        raise _fail(f"{where}.seed_keys", "expected a list of non-negative integers or option names")
    return seed_keys


def _shield_specs(where: str, entry: Any, known_learners: set[str]) -> list[ShieldSpec]:
    """The shield configurations of one ``[[shield]]`` entry (one per point of its axes)."""
    entry = _check_keys(where, entry, _SHIELD_KEYS)
    kind = _name(f"{where}.kind", entry.get("kind"))
    if kind not in SHIELD_KINDS:
        raise _fail(f"{where}.kind", f"unknown shield {kind!r}; known shields: {', '.join(SHIELD_KINDS)}")
    names = entry.get("learners", [])
    if isinstance(names, str):
        names = [names]
    unknown = [n for n in names if n not in known_learners]
    if unknown:
        raise _fail(f"{where}.learners", f"no learner named {', '.join(map(repr, unknown))}")
    seed_keys = _seed_keys(where, entry.get("seed_keys", []))
    out = []
    for label, options, _ in _expand(where, entry):
        _check_budget(where, kind, options)
        spec = ShieldSpec(
            name=label,
            kind=kind,
            options=_freeze(options),
            learners=tuple(names),
            seed_keys=tuple(seed_keys),
            base=str(entry.get("name", kind)),
        )
        try:
            spec.resolved_seed_keys()
        except (KeyError, ValueError, TypeError, OverflowError) as err:
            raise _fail(f"{where}.seed_keys", f"names no numeric option of the shield: {err}") from None
        out.append(spec)
    return out


def _check_budget(where: str, kind: str, options: Mapping[str, Any]) -> None:
    """A ``risk_budget`` option: p in [0, 1], on a shield that sits in the seat (the game enforces the budget)."""
    if "risk_budget" not in options:
        return
    from shieldgame.risk_budget import check_risk_budget

    if kind == "pass-through":
        raise _fail(f"{where}.options", "risk_budget needs a shield in the seat (fallback or predictive)")
    try:
        check_risk_budget(options["risk_budget"])
    except (ValueError, TypeError) as err:
        raise _fail(f"{where}.options", str(err)) from None


def _parse_shields(source: str, entries: Any, learners: Sequence[LearnerSpec]) -> list[ShieldSpec]:
    entries = _entries(source, entries, "shield")
    known_learners = {lr.name for lr in learners} | {lr.base for lr in learners}
    shields = [
        spec
        for i, entry in enumerate(entries)
        for spec in _shield_specs(f"{source}: [[shield]] {i + 1}", entry, known_learners)
    ]
    _unique(source, "shield", [s.name for s in shields])
    return shields


def _parse_summary(source: str, table: Any) -> Summary:
    where = f"{source}: [summary]"
    summary_table = _check_keys(where, table, _SUMMARY_KEYS)
    metrics = _names(f"{where} metrics", summary_table.get("metrics", list(DEFAULT_METRICS)))
    bad = [m for m in metrics if m not in METRICS]
    if bad:
        raise _fail(f"{where} metrics", f"unknown metric {', '.join(map(repr, bad))}; known: {', '.join(METRICS)}")
    group_by = _names(f"{where} group_by", summary_table.get("group_by", ["world", "learner", "shield"]))
    plot_axis = summary_table.get("plot_axis")
    if plot_axis is not None and (not isinstance(plot_axis, str) or not plot_axis):
        raise _fail(f"{where} plot_axis", f"expected a column name, got {plot_axis!r}")
    return Summary(group_by=group_by, plot_axis=plot_axis, metrics=metrics)


def _parse_name(source: str, name: Any) -> str:
    """The grid's name: it names the result files, so a plain file name stem."""
    if (
        not isinstance(name, str)
        or not name
        or "/" in name
        or "\\" in name
        or name.startswith(".")
        or len(name) > MAX_NAME
        or not name.isprintable()
    ):
        raise _fail(
            f"{source}: name",
            f"expected a plain file name stem of at most {MAX_NAME} printable characters, got {name!r}",
        )
    return name


def _check_phases(source: str, worlds: Sequence[str], protocol: Protocol, learners: Sequence[LearnerSpec]) -> None:
    from shieldgame.scripts import arena_ids

    needed = {protocol.test_phase, protocol.train_phase} | {lr.train_phase for lr in learners if lr.train_phase}
    for world in worlds:
        missing = sorted(needed - set(arena_ids.phases(world)))
        if missing:
            raise _fail(
                f"{source}: worlds",
                f"{world} has no phase {', '.join(map(repr, missing))} "
                f"(its phases: {', '.join(arena_ids.phases(world))})",
            )


def _names(where: str, value: Any) -> tuple[str, ...]:
    """A name or a non-empty list of names (column or metric names)."""
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, list) or not value or not all(isinstance(v, str) and v for v in value):
        raise _fail(where, f"expected a name or a non-empty list of names, got {value!r}")
    return tuple(value)


def _unique(source: str, what: str, names: Sequence[str]) -> None:
    seen: set[str] = set()
    for n in names:
        if n in seen:
            raise _fail(source, f"two [[{what}]] configurations are named {n!r} (names label the rows)")
        seen.add(n)


def parse(data: Mapping[str, Any], *, source: str = "<grid>") -> Grid:
    """A :class:`~shieldgame.scripts.sweep_spec.Grid` from the parsed TOML ``data``; GridError naming ``source``
    and the entry otherwise."""
    top = _check_keys(source, data, _TOP_KEYS)
    worlds = _parse_worlds(source, top.get("worlds"))
    seeds = _parse_seeds(source, top.get("seeds", 1))
    protocol = _parse_protocol(source, top.get("protocol", {}))
    credit = _parse_credit(source, top)
    learners = _parse_learners(source, top.get("learner"), protocol, credit)
    shields = _parse_shields(source, top.get("shield"), learners)
    _check_phases(source, worlds, protocol, learners)
    summary = _parse_summary(source, top.get("summary", {}))
    name = _parse_name(source, top.get("name", Path(source).stem if source != "<grid>" else "sweep"))
    return Grid(
        name=name,
        worlds=worlds,
        seeds=seeds,
        learners=tuple(learners),
        shields=tuple(shields),
        protocol=protocol,
        summary=summary,
        source=source,
    )
