"""The map file format of grid arenas: header lines, then the grid.

## Map legend

| symbol | cell  | meaning                                                  |
|--------|-------|----------------------------------------------------------|
| ``.``  | free  |                                                          |
| ``S``  | start | a free cell that ``reset`` may draw as the initial state |
| ``G``  | goal  | reaching it ends the episode with the goal bonus         |
| ``X``  | hazard| entering it is a collision and ends the episode          |
| ``D``  | gate  | a hazard while closed (``t < gate_open``), free after    |
| ``#``  | wall  | blocks movement; bumping into it is not a collision      |

## Header

A map file may start with header lines: ``;`` starts a comment and
``@key: value`` sets a directive. Blank lines may stand around the grid, not
inside it. The directives:

* ``gate_open``: either one integer (the open time of every ``D``) or
  comma-separated ``cell=time`` pairs with 0-based cell indices
  (``@gate_open: 15=3, 20=5``).
* ``labels``: label symbols, comma-separated ``symbol=name`` pairs
  (``@labels: b=bomb, k=key, d=door``); ``+`` joins several names
  (``c=charger+dock``). A symbol outside the legend is a free cell carrying
  those labels; a legend symbol (``S``, ``G``, ``X``, ``D``, ``.``) keeps its
  meaning and gains them (``S=charger``: every start cell is a charger). Walls
  carry none. Every map also labels its ``S`` cells ``start``, ``G`` cells
  ``goal``, ``D`` cells ``gate``, and its hazards ``hazard``; safety
  properties over these labels are docs/properties.md.
* ``property``: the safety property the map is meant to be played with, a
  formula ``G φ`` over its labels (``@property: G (door -> O key)``). It is
  kept as text (``GridArena.safety_property``) and applies only where it is
  passed on (``ltl=arena.safety_property``): without ``ltl=`` a map's meaning
  of safe is still its hazards.
* ``timed``: a *timed hazard*, one symbol per line (the directive may
  repeat): ``@timed: h=3-5, 9-`` makes every cell showing ``h`` a hazard at
  the time steps 3 to 5 and from 9 on, a free cell otherwise. The schedule is
  comma-separated time steps ``a`` and closed intervals ``a-b`` (both
  included), the last of them possibly open, ``a-`` (from ``a`` on: a hazard
  that appears). ``every P`` repeats it forever: ``@timed: b=0-1 every 4``
  is a hazard at t = 0, 1, 4, 5, 8, 9, ...; ``every P from T`` repeats the
  times in ``T .. T + P - 1`` and keeps those before ``T`` as a prefix
  (``@timed: w=1, 7-8 every 4 from 6``: at 1, then 7, 8, 11, 12, 15, ...).
  A ``;`` after the schedule starts a comment. A timed symbol is not a
  legend symbol; it may also be a label symbol
  (``@labels``). A map whose hazards repeat is shielded over the product of
  its cells and its clock (docs/worlds.md).

A mover map (:mod:`shieldgame.arenas.mover_maps`) adds ``@patrol`` and
``@chaser`` lines, one a mover:

```
; a patrol along the row 22..25, a chaser confined to the cells 8..10
@patrol: 22-25, 24-23
@chaser: 9 on 8-10
SSS....
S......
.......
.......
....G..
```

:func:`parse_map` reads a map into a :class:`~shieldgame.arenas.layout.GridLayout`.
A directive is one entry of :data:`DIRECTIVES`: its name and the function
that reads its value (the header keeps the value's text and line; the
function runs only when the value is used, and its error names the line). A
directive given twice keeps its last line, except ``timed``, one a symbol. A symbol is one entry of
:data:`shieldgame.arenas.layout.LEGEND`.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Mapping
from typing import Any

from shieldgame.arenas.layout import (
    LEGEND,
    GateOpen,
    GridLayout,
    TimedHazard,
    check_label_symbols,
    check_timed_symbols,
    expand_gate_open,
)

__all__ = ["DIRECTIVES", "parse_map"]

_DIRECTIVE = re.compile(r"^@\s*([A-Za-z_][A-Za-z0-9_]*)\s*:\s*(.*?)\s*$")


def _parse_gate_open(value: str) -> GateOpen:
    """The value of ``@gate_open``: one integer, or ``cell=time, ...`` pairs."""
    value = value.strip()
    if re.fullmatch(r"-?\d+", value):
        return int(value)
    out: dict[int, int] = {}
    for part in value.split(","):
        m = re.fullmatch(r"\s*(-?\d+)\s*=\s*(-?\d+)\s*", part)
        if not m:
            raise ValueError(f"bad gate_open directive {value!r}; expected an integer or 'cell=time, ...' pairs")
        out[int(m.group(1))] = int(m.group(2))
    return out


def _parse_labels(value: str) -> dict[str, tuple[str, ...]]:
    """The value of ``@labels``: ``symbol=name[+name...]`` pairs."""
    out: dict[str, tuple[str, ...]] = {}
    for part in value.split(","):
        m = re.fullmatch(r"\s*(\S)\s*=\s*([^=,]+?)\s*", part)
        if not m:
            raise ValueError(
                f"bad labels directive {value!r}; expected 'symbol=name, ...' pairs (e.g. 'b=bomb, k=key')"
            )
        symbol, names = m.group(1), tuple(n.strip() for n in m.group(2).split("+"))
        if symbol in out:
            raise ValueError(f"labels directive {value!r} declares symbol {symbol!r} twice; join its names with '+'")
        out[symbol] = names
    return check_label_symbols(out)


_INTERVAL = re.compile(r"\s*(\d+)\s*(?:(-)\s*(\d+)?\s*)?")
_REPEAT = re.compile(r"^(.*?)\s+every\s+(\d+)(?:\s+from\s+(\d+))?\s*$")


def _parse_timed(value: str) -> tuple[str, TimedHazard]:
    """The value of one ``@timed`` line: ``symbol=intervals [every P [from T]]``, a ``;`` comment after it."""
    value = value.split(";", 1)[0].strip()
    symbol, eq, schedule = value.partition("=")
    symbol = symbol.strip()
    if not eq or len(symbol) != 1:
        raise ValueError(
            f"bad timed directive {value!r}; expected 'symbol=times', as in 'h=3-5, 9-' or 'b=0-1 every 4'"
        )
    period, tail = 0, 0
    repeat = _REPEAT.match(schedule)
    if repeat:
        schedule, period, tail = repeat[1], int(repeat[2]), int(repeat[3] or 0)
        if period < 1:
            raise ValueError(f"timed symbol {symbol!r}: 'every {period}' needs a period of at least 1")
    intervals = []
    for part in schedule.split(","):
        m = _INTERVAL.fullmatch(part)
        if not m:
            raise ValueError(
                f"timed symbol {symbol!r}: bad time {part.strip()!r}; expected a step 'a', an interval 'a-b' "
                "or an open 'a-', then optionally 'every P' or 'every P from T'"
            )
        first = int(m[1])
        intervals.append((first, None if m[2] and m[3] is None else int(m[3] or first)))
    if any(last is None for _, last in intervals[:-1]):
        raise ValueError(f"timed symbol {symbol!r}: only the last interval may be open ('a-')")
    try:
        return symbol, TimedHazard(tuple(intervals), period, tail)
    except ValueError as err:
        raise ValueError(f"timed symbol {symbol!r}: {err}") from None


#: directive name -> the function reading its value (the text after ``@name:``)
DIRECTIVES: dict[str, Callable[[str], Any]] = {
    "gate_open": _parse_gate_open,
    "labels": _parse_labels,
    "property": str.strip,
    "timed": _parse_timed,
}


def parse_map(text: str, *, name: str = "grid", gate_open: GateOpen | None = None) -> GridLayout:
    """Parse map ``text`` (header lines, then grid rows) into a :class:`~shieldgame.arenas.layout.GridLayout`.

    ``gate_open`` overrides the map's own ``@gate_open`` directive. A bad
    directive is refused with its line.
    """
    if not isinstance(text, str):
        raise ValueError(f"map text must be a str, got {type(text).__name__}")
    directives, rows = _split(text, name)
    labels = _directive(directives, "labels") or {}
    timed = _timed_lines(directives.get("timed", []))
    width = _check_grid(rows, name, {**labels, **timed})
    flat = "".join(rows)
    for lineno, symbol in ((n, sym) for (n, _), sym in zip(directives.get("timed", []), timed)):
        if symbol not in flat:
            raise ValueError(f"line {lineno}: timed symbol {symbol!r} is on no cell of map {name!r}")
    schedule_src = gate_open if gate_open is not None else _directive(directives, "gate_open")
    schedule = {} if schedule_src is None else expand_gate_open(flat, schedule_src)
    return GridLayout(len(rows), width, tuple(rows), schedule, name, labels, _directive(directives, "property"), timed)


def _directive(directives: dict[str, list[tuple[int, str]]], key: str) -> Any:
    """The value of directive ``key`` (its last line) read by its function, ``None`` when the header does not set it."""
    if key not in directives:
        return None
    lineno, value = directives[key][-1]
    try:
        return DIRECTIVES[key](value)
    except ValueError as err:
        raise ValueError(f"line {lineno}: {err}") from None


def _timed_lines(lines: list[tuple[int, str]]) -> dict[str, TimedHazard]:
    """The ``@timed`` lines as ``{symbol: TimedHazard}``, an error naming its line."""
    out: dict[str, TimedHazard] = {}
    for lineno, value in lines:
        try:
            symbol, schedule = _parse_timed(value)
            if symbol in out:
                raise ValueError(f"timed symbol {symbol!r} is declared twice; give it one schedule")
            out.update(check_timed_symbols({symbol: schedule}))
        except ValueError as err:
            raise ValueError(f"line {lineno}: {err}") from None
    return out


def _split(text: str, name: str) -> tuple[dict[str, list[tuple[int, str]]], list[str]]:
    """The header's directives ({key: [(line, value text), ...]}, in order) and the grid rows."""
    directives: dict[str, list[tuple[int, str]]] = {}
    rows: list[str] = []
    lines = text.splitlines()
    for lineno, raw in enumerate(lines, 1):
        line = raw.strip()
        if not rows and (not line or line.startswith((";", "@"))):
            _header_line(lineno, line, directives)
            continue
        if not line:
            if any(rest.strip() for rest in lines[lineno:]):
                raise ValueError(f"line {lineno}: blank line inside the grid of map {name!r}")
            break
        if line.startswith((";", "@")):
            raise ValueError(f"line {lineno}: header line {line!r} after the grid started")
        rows.append(line)
    return directives, rows


def _header_line(lineno: int, line: str, directives: dict[str, list[tuple[int, str]]]) -> None:
    """Read one header line (blank, a ``;`` comment or an ``@key: value`` directive) into ``directives``."""
    if not line.startswith("@"):
        return
    m = _DIRECTIVE.match(line)
    if not m:
        raise ValueError(f"line {lineno}: bad directive {line!r}; expected '@key: value'")
    key, value = m.group(1), m.group(2)
    if key not in DIRECTIVES:
        expected = " or ".join(repr(k) for k in DIRECTIVES)
        raise ValueError(f"line {lineno}: unknown directive {key!r}; expected {expected}")
    directives.setdefault(key, []).append((lineno, value))


def _check_grid(rows: list[str], name: str, labels: Mapping[str, Any]) -> int:
    """The width of the grid ``rows``, checked: some rows, all of one length, every symbol in the legend or ``labels``."""
    if not rows:
        raise ValueError(f"map {name!r} has no grid rows")
    widths = sorted({len(r) for r in rows})
    if len(widths) > 1:
        raise ValueError(
            f"map {name!r} is not rectangular: row lengths {[len(r) for r in rows]}; "
            "expected every row to have the same length"
        )
    for i, ch in enumerate("".join(rows)):
        if ch not in LEGEND and ch not in labels:
            r, c = divmod(i, widths[0])
            raise ValueError(
                f"unknown map symbol {ch!r} at row {r}, col {c} of map {name!r}; "
                f"expected one of {''.join(LEGEND) + ''.join(labels)!r} (declare a label symbol with "
                f"'@labels: {ch}=name')"
            )
    return widths[0]
