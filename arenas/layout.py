"""The layout of a grid arena: its symbols, its hazard schedule and its cell numbering.

A :class:`GridLayout` is the parsed form of an ASCII map (the file format is
:mod:`shieldgame.arenas.map_format`): ``rows`` strings of ``cols`` symbols
from :data:`LEGEND`, for every gate ``D`` the first time step at which it
is open, and for every timed symbol the :class:`TimedHazard` saying when its
cells are hazards. Cells are numbered 0-based, row-major; the paper numbers
them from 1 (:func:`paper_to_cell`, :func:`cell_to_paper`).

The hazards over time are a prefix and a periodic tail
(:meth:`GridLayout.hazard_clock`): constant from the last gate's opening and
the end of every finite timed schedule, repeating with the least common
multiple of the timed symbols' periods.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from shieldgame.arenas.base import MOVES, integer, time_step
from shieldgame.arenas.budget import check_time_tables

__all__ = [
    "LEGEND",
    "GateOpen",
    "TimedHazard",
    "GridLayout",
    "paper_to_cell",
    "cell_to_paper",
    "expand_gate_open",
    "check_label_symbols",
    "check_timed_symbols",
]

FREE, START, GOAL, HAZARD, GATE, WALL = ".", "S", "G", "X", "D", "#"
#: What each map symbol means.
LEGEND: dict[str, str] = {
    FREE: "free",
    START: "start (free)",
    GOAL: "goal",
    HAZARD: "hazard",
    GATE: "gate (hazard while closed)",
    WALL: "wall",
}

#: A gate schedule as given: one open time for every gate, or {gate cell: open time}.
GateOpen = int | Mapping[int, int]

#: The names every grid map labels its cells with (beside ``hazard``, which comes from the hazard schedule).
LEGEND_LABELS: dict[str, str] = {START: "start", GOAL: "goal", GATE: "gate"}
#: Characters that cannot be map symbols: they mean something in the header or separate its values.
_RESERVED = set(";@=,+") | {" ", "\t"}
_LABEL_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_\-]*$")


def check_label_symbols(labels: Mapping[str, Any]) -> dict[str, tuple[str, ...]]:
    """``{symbol: label names}`` checked: one-character symbols, never a wall, names of letters, digits, ``_``, ``-``.

    A symbol of :data:`LEGEND` keeps its meaning and gains the labels; any
    other symbol is a free cell with them.
    """
    out: dict[str, tuple[str, ...]] = {}
    for symbol, names in dict(labels).items():
        if (
            not isinstance(symbol, str)
            or len(symbol) != 1
            or symbol in _RESERVED
            or not symbol.isascii()
            or not symbol.isprintable()
        ):
            raise ValueError(
                f"a label symbol must be one printable ASCII character other than space and "
                f"{''.join(sorted(_RESERVED - {' ', chr(9)}))!r}, got {symbol!r}"
            )
        if symbol == WALL:
            raise ValueError(f"the wall symbol {WALL!r} cannot carry labels: no state is ever on a wall")
        names = (names,) if isinstance(names, str) else tuple(names)
        if not names:
            raise ValueError(f"label symbol {symbol!r} declares no label names")
        for name in names:
            if not isinstance(name, str) or not _LABEL_NAME.match(name):
                raise ValueError(
                    f"label name {name!r} of symbol {symbol!r} must start with a letter or '_' and hold "
                    "only letters, digits, '_' and '-'"
                )
        out[symbol] = tuple(dict.fromkeys(names))
    return out


# --------------------------------------------------------------------------
# timed hazards


@dataclass(frozen=True)
class TimedHazard:
    """When the cells of one timed symbol are hazards: closed intervals of time steps, optionally repeating.

    Attributes:
        intervals: ``(first, last)`` pairs of time steps, both included;
            ``last`` None: from ``first`` on for good.
        period: 0: the intervals hold once; P >= 1: the schedule repeats with
            period P from ``tail_from`` on (the intervals in
            ``tail_from .. tail_from + P - 1`` are the first period, those
            before ``tail_from`` the prefix).
        tail_from: where the repeating part starts (with ``period``).

    >>> TimedHazard(((0, 1),), period=4).active(5)
    True
    """

    intervals: tuple[tuple[int, int | None], ...]
    period: int = 0
    tail_from: int = 0

    def __post_init__(self) -> None:
        period = integer(self.period, "the timed hazard's period", minimum=0)
        tail = time_step(self.tail_from, "the timed hazard's tail start")
        if self.tail_from and not period:
            raise ValueError("a timed hazard's 'from' belongs to a repeating schedule ('every P from T')")
        for first, last in self.intervals:
            _check_interval(first, last, period, tail)
        object.__setattr__(self, "period", period)
        object.__setattr__(self, "intervals", tuple((int(a), None if b is None else int(b)) for a, b in self.intervals))

    def clock(self) -> tuple[int, int]:
        """(T, P): the schedule repeats with period P from time T (P = 1: constant from T)."""
        if self.period:
            return self.tail_from, self.period
        ends = [first if last is None else last + 1 for first, last in self.intervals]
        return max(ends, default=0), 1

    def active(self, t: int) -> bool:
        """Whether the cells are hazards at time step ``t``."""
        t = time_step(t)
        if self.period and t >= self.tail_from:
            t = self.tail_from + (t - self.tail_from) % self.period
        return any(first <= t and (last is None or t <= last) for first, last in self.intervals)

    def text(self) -> str:
        """The schedule as the ``@timed`` directive writes it (``3-5, 9-``, ``0-1 every 4 from 6``)."""
        parts = [str(a) if b == a else f"{a}-" if b is None else f"{a}-{b}" for a, b in self.intervals]
        out = ", ".join(parts)
        if self.period:
            out += f" every {self.period}" + (f" from {self.tail_from}" if self.tail_from else "")
        return out


def _check_interval(first: int, last: int | None, period: int, tail: int) -> None:
    """ValueError unless ``first``-``last`` is an interval of time steps that fits the schedule's period."""
    time_step(first, "a timed interval's first step")
    if last is None:
        if period:
            raise ValueError(f"the open interval {first}- never ends; a repeating schedule needs closed intervals")
        return
    if time_step(last, "a timed interval's last step") < first:
        raise ValueError(f"the interval {first}-{last} ends before it starts")
    end = tail + period
    if period and (first < tail <= last or first < end <= last):
        raise ValueError(
            f"the interval {first}-{last} crosses the start or the end of the first period ({tail}..{end - 1}); "
            "split it"
        )
    if period and first >= end:
        raise ValueError(
            f"the interval {first}-{last} lies past the first period ({tail}..{end - 1}); the period repeats "
            "what lies inside it"
        )


def check_timed_symbols(timed: Mapping[str, Any]) -> dict[str, TimedHazard]:
    """``{symbol: TimedHazard}`` checked: one printable character, not a legend symbol, not reserved."""
    out: dict[str, TimedHazard] = {}
    for symbol, schedule in dict(timed).items():
        if (
            not isinstance(symbol, str)
            or len(symbol) != 1
            or symbol in _RESERVED
            or symbol in LEGEND
            or not symbol.isascii()
            or not symbol.isprintable()
        ):
            raise ValueError(
                f"a timed symbol must be one printable ASCII character outside the legend "
                f"{''.join(LEGEND)!r} and other than space and {''.join(sorted(_RESERVED - {' ', chr(9)}))!r}, "
                f"got {symbol!r}"
            )
        if not isinstance(schedule, TimedHazard):
            raise TypeError(f"the schedule of timed symbol {symbol!r} must be a TimedHazard, got {schedule!r}")
        out[symbol] = schedule
    return out


# --------------------------------------------------------------------------
# cell numbering


def paper_to_cell(number: int, n_cells: int | None = None) -> int:
    """The 0-based cell index of the paper's 1-based, row-major cell ``number``.

    With ``n_cells`` the number is also checked against the grid size.
    """
    n = integer(number, "paper cell number")
    if n < 1 or (n_cells is not None and n > n_cells):
        upper = "" if n_cells is None else f"..{n_cells}"
        raise ValueError(f"paper cell number must be in 1{upper}, got {n}")
    return n - 1


def cell_to_paper(cell: int, n_cells: int | None = None) -> int:
    """The paper's 1-based cell number of the 0-based cell index ``cell``."""
    c = integer(cell, "cell index")
    if c < 0 or (n_cells is not None and c >= n_cells):
        upper = "" if n_cells is None else f"..{n_cells - 1}"
        raise ValueError(f"cell index must be in 0{upper}, got {c}")
    return c + 1


# --------------------------------------------------------------------------
# layout


@dataclass(frozen=True)
class GridLayout:
    """A parsed ASCII map: the grid of symbols, the gate schedule and the label symbols.

    ``gate_open`` maps every gate cell (0-based index) to the first time step
    at which it is open; it is empty when the map has no ``D``. ``labels``
    maps a symbol to the label names its cells carry (a map's ``@labels``
    directive): a legend symbol keeps its meaning, any other is a free cell.
    ``safety_property`` is the ``@property`` directive's formula, as text.
    ``timed`` maps a timed symbol (the ``@timed`` directive) to when its
    cells are hazards; they are free cells otherwise.
    """

    rows: int
    cols: int
    symbols: tuple[str, ...]  # one string per row
    gate_open: Mapping[int, int] = field(default_factory=dict)
    name: str = "grid"
    labels: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    safety_property: str | None = None
    timed: Mapping[str, TimedHazard] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "labels", check_label_symbols(self.labels))
        object.__setattr__(self, "timed", check_timed_symbols(self.timed))
        if self.safety_property is not None and (
            not isinstance(self.safety_property, str) or not self.safety_property.strip()
        ):
            raise ValueError(
                f"map {self.name!r}: the safety property must be a formula 'G ...', got {self.safety_property!r}"
            )
        self._check_symbols()
        object.__setattr__(self, "gate_open", self._checked_gate_open())
        missing = [symbol for symbol in self.timed if symbol not in self.flat]
        if missing:
            raise ValueError(f"map {self.name!r} declares timed symbol(s) {missing} that no cell shows")
        if self.gate_open:  # every table of the world has a layer per time step up to the last opening
            cell, latest = max(self.gate_open.items(), key=lambda item: item[1])
            check_time_tables(
                f"map {self.name!r}: gate_open time {latest:,} of cell {cell}",
                latest,
                self.rows * self.cols,
                len(MOVES),
            )
        prefix, period = self.hazard_clock()
        check_time_tables(
            f"map {self.name!r}: hazards over {prefix:,} + {period:,} time steps", prefix + period - 1, self.n_cells, 5
        )

    def _check_symbols(self) -> None:
        """The grid is rows x cols symbols of the legend, with a start cell and a goal cell."""
        if self.rows < 1 or self.cols < 1:
            raise ValueError(f"grid must be at least 1x1, got {self.rows}x{self.cols}")
        if len(self.symbols) != self.rows or any(len(r) != self.cols for r in self.symbols):
            raise ValueError(
                f"symbols must be {self.rows} rows of {self.cols} characters, "
                f"got row lengths {[len(r) for r in self.symbols]}"
            )
        for r, row in enumerate(self.symbols):
            for c, ch in enumerate(row):
                if ch not in LEGEND and ch not in self.labels and ch not in self.timed:
                    raise ValueError(
                        f"unknown map symbol {ch!r} at row {r}, col {c}; "
                        f"expected one of {''.join(LEGEND) + ''.join(self.labels)!r} (declare a label symbol with "
                        f"'@labels: {ch}=name')"
                    )
        flat = self.flat
        if START not in flat:
            raise ValueError(f"map {self.name!r} has no start cell ({START!r}); expected at least one")
        if GOAL not in flat:
            raise ValueError(f"map {self.name!r} has no goal cell ({GOAL!r}); expected at least one")

    def _checked_gate_open(self) -> dict[int, int]:
        """``gate_open`` checked (exactly the gate cells, each with a time step), as sorted plain ints."""
        flat = self.flat
        gates = {i for i, ch in enumerate(flat) if ch == GATE}
        schedule = dict(self.gate_open)
        for cell, time in schedule.items():
            if cell not in gates:
                what = (
                    f"a {LEGEND[flat[cell]]!r} cell ({flat[cell]!r})"
                    if isinstance(cell, int) and 0 <= cell < len(flat)
                    else "not a cell of the grid"
                )
                raise ValueError(
                    f"gate_open names cell {cell!r}, which is {what}; expected one of the gate cells {sorted(gates)}"
                )
            time_step(time, f"gate_open time of cell {cell}")
        missing = sorted(gates - schedule.keys())
        if missing:
            raise ValueError(
                f"map {self.name!r} has gate cells {missing} without an open time; "
                "expected a gate_open schedule (an int for every gate, or cell=time pairs)"
            )
        return {int(k): int(v) for k, v in sorted(schedule.items())}

    # -- views -------------------------------------------------------------

    @property
    def flat(self) -> str:
        """All symbols, row-major."""
        return "".join(self.symbols)

    @property
    def n_cells(self) -> int:
        return self.rows * self.cols

    def cells_of(self, symbol: str) -> np.ndarray:
        """int64 indices of the cells showing ``symbol``."""
        return np.array([i for i, ch in enumerate(self.flat) if ch == symbol], dtype=np.int64)

    def mask_of(self, symbol: str) -> np.ndarray:
        """bool (S,) mask of the cells showing ``symbol``."""
        return np.frombuffer(self.flat.encode("ascii"), dtype=np.uint8) == ord(symbol)

    def hazard_clock(self) -> tuple[int, int]:
        """(T, P): the hazards repeat with period P from time T on (P = 1: constant from T)."""
        prefix = max(self.gate_open.values(), default=0)
        period = 1
        for schedule in self.timed.values():
            t, p = schedule.clock()
            prefix, period = max(prefix, t), math.lcm(period, p)
        return prefix, period

    def hazard_rows(self) -> np.ndarray:
        """bool (T + P, S): the hazards at t = 0 .. T + P - 1 (:meth:`hazard_clock`); later times repeat the last P."""
        prefix, period = self.hazard_clock()
        rows = np.repeat(self.mask_of(HAZARD)[None, :], prefix + period, axis=0)
        for cell, open_t in self.gate_open.items():
            rows[:open_t, cell] = True
        for symbol, schedule in self.timed.items():
            cells = self.mask_of(symbol)
            for t in range(prefix + period):
                if schedule.active(t):
                    rows[t, cells] = True
        return rows

    def label_masks(self) -> dict[str, np.ndarray]:
        """{label name: bool (S,) mask}: the legend's ``start``, ``goal``, ``gate`` and the declared label symbols."""
        out: dict[str, np.ndarray] = {}
        pairs = [(symbol, (name,)) for symbol, name in LEGEND_LABELS.items()] + list(self.labels.items())
        for symbol, names in pairs:
            mask = self.mask_of(symbol)
            for name in names:
                out[name] = out[name] | mask if name in out else mask
        return out

    def rowcol(self, cell: int) -> tuple[int, int]:
        """(row, col) of the 0-based cell index."""
        c = integer(cell, "cell index")
        if not 0 <= c < self.n_cells:
            raise ValueError(f"cell index must be in 0..{self.n_cells - 1}, got {c}")
        return divmod(c, self.cols)

    def cell(self, row: int, col: int) -> int:
        """0-based cell index of (row, col)."""
        r, c = integer(row, "row"), integer(col, "col")
        if not (0 <= r < self.rows and 0 <= c < self.cols):
            raise ValueError(f"(row, col) must be within {self.rows}x{self.cols}, got ({r}, {c})")
        return r * self.cols + c

    def with_gate_open(self, gate_open: GateOpen | None) -> GridLayout:
        """A copy with a new gate schedule (``None`` keeps the current one)."""
        if gate_open is None:
            return self
        return GridLayout(
            self.rows,
            self.cols,
            self.symbols,
            expand_gate_open(self, gate_open),
            self.name,
            self.labels,
            self.safety_property,
            self.timed,
        )

    def to_text(self) -> str:
        """The map in the file format (round-trips through :func:`shieldgame.arenas.map_format.parse_map`)."""
        lines = [f"; {self.name}"]
        if self.gate_open:
            pairs = ", ".join(f"{k}={v}" for k, v in self.gate_open.items())
            lines.append(f"@gate_open: {pairs}")
        if self.labels:
            lines.append("@labels: " + ", ".join(f"{sym}={'+'.join(names)}" for sym, names in self.labels.items()))
        if self.safety_property:
            lines.append(f"@property: {self.safety_property}")
        lines.extend(f"@timed: {symbol}={schedule.text()}" for symbol, schedule in self.timed.items())
        return "\n".join([*lines, *self.symbols]) + "\n"


def expand_gate_open(layout_like: Any, gate_open: GateOpen) -> dict[int, int]:
    """An int or a mapping as a full {gate cell: open time} schedule.

    ``layout_like`` is a :class:`GridLayout` or its row-major symbols (a str).
    """
    flat = layout_like.flat if isinstance(layout_like, GridLayout) else layout_like
    gates = [i for i, ch in enumerate(flat) if ch == GATE]
    if isinstance(gate_open, Mapping):
        return {integer(k, "gate_open cell"): time_step(v, f"gate_open time of cell {k}") for k, v in gate_open.items()}
    t = time_step(gate_open, "gate_open")
    if not gates:
        raise ValueError(f"gate_open={t} given but the map has no gate cells ({GATE!r})")
    return {g: t for g in gates}
