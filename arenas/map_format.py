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

:func:`parse_map` reads a map into a :class:`~shieldgame.arenas.layout.GridLayout`.
A directive is one entry of :data:`DIRECTIVES`: its name and the function
that reads its value (the header keeps the value's text; the function runs
only when the value is used). A symbol is one entry of
:data:`shieldgame.arenas.layout.LEGEND`.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from typing import Any

from shieldgame.arenas.layout import LEGEND, GateOpen, GridLayout, check_label_symbols, expand_gate_open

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


#: directive name -> the function reading its value (the text after ``@name:``)
DIRECTIVES: dict[str, Callable[[str], Any]] = {
    "gate_open": _parse_gate_open,
    "labels": _parse_labels,
    "property": str.strip,
}


def parse_map(text: str, *, name: str = "grid", gate_open: GateOpen | None = None) -> GridLayout:
    """Parse map ``text`` (header lines, then grid rows) into a :class:`~shieldgame.arenas.layout.GridLayout`.

    ``gate_open`` overrides the map's own ``@gate_open`` directive.
    """
    if not isinstance(text, str):
        raise ValueError(f"map text must be a str, got {type(text).__name__}")
    directives, rows = _split(text, name)
    labels = _directive(directives, "labels") or {}
    width = _check_grid(rows, name, labels)
    flat = "".join(rows)
    schedule_src = gate_open if gate_open is not None else _directive(directives, "gate_open")
    schedule = {} if schedule_src is None else expand_gate_open(flat, schedule_src)
    return GridLayout(len(rows), width, tuple(rows), schedule, name, labels, _directive(directives, "property"))


def _directive(directives: dict[str, str], key: str) -> Any:
    """The value of directive ``key`` read by its function, ``None`` when the header does not set it."""
    return DIRECTIVES[key](directives[key]) if key in directives else None


def _split(text: str, name: str) -> tuple[dict[str, str], list[str]]:
    """The header's directives ({key: value text}, a later one replacing an earlier) and the grid rows."""
    directives: dict[str, str] = {}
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


def _header_line(lineno: int, line: str, directives: dict[str, str]) -> None:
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
    directives[key] = value


def _check_grid(rows: list[str], name: str, labels: dict[str, tuple[str, ...]]) -> int:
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
