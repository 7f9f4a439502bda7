"""The multi-learner map format: a grid map with one start digit and one goal letter per learner.

The grid map format of :mod:`shieldgame.arenas.grid` (``;`` comments,
``@gate_open`` directive, ``.`` ``X`` ``D`` ``#``), with one start/goal pair
per learner in place of ``S`` and ``G``: ``1`` .. ``9`` are the starts of
learners 0 .. 8, ``a`` .. ``i`` their goals (``a`` pairs with ``1``). A map
with ``k`` learners uses exactly the digits ``1`` .. ``k`` and the letters
``a`` .. the k-th letter, each once; the plain ``S`` and ``G`` of
single-learner maps are refused (they belong to no learner). The joint world
on such a map is :class:`shieldgame.arenas.multi.MultiGridArena`.

``@labels`` and ``@property`` are those of the grid format, for every
learner alike: a label symbol marks cells (not a start digit, goal letter,
``S`` or ``G``: a learner's start and goal are its own), and each learner's
world (:meth:`MultiLayout.learner_layout`) carries the labels and the
property, so a property over them applies to each learner in its own world.
"""

from __future__ import annotations

from dataclasses import dataclass

from shieldgame.arenas.grid import GOAL, START, GateOpen, GridLayout, parse_map

__all__ = ["START_SYMBOLS", "GOAL_SYMBOLS", "MAX_LEARNERS", "FREE", "MultiLayout", "parse_multi_map"]

#: start symbol of learner i is START_SYMBOLS[i], its goal GOAL_SYMBOLS[i]
START_SYMBOLS = "123456789"
GOAL_SYMBOLS = "abcdefghi"
MAX_LEARNERS = len(START_SYMBOLS)
FREE = "."


@dataclass(frozen=True)
class MultiLayout:
    """A parsed multi-learner map: the grid (a :class:`~shieldgame.arenas.layout.GridLayout` whose start/goal
    cells read ``S``/``G``) and each learner's start and goal cell."""

    grid: GridLayout
    starts: tuple[int, ...]
    goals: tuple[int, ...]

    @property
    def n_learners(self) -> int:
        return len(self.starts)

    @property
    def name(self) -> str:
        return self.grid.name

    def learner_layout(self, i: int) -> GridLayout:
        """Learner ``i``'s world alone: its start is the only ``S``, its goal the only ``G``."""
        flat = list(self.grid.flat)
        for cell in (*self.starts, *self.goals):
            flat[cell] = FREE
        flat[self.starts[i]], flat[self.goals[i]] = START, GOAL
        cols = self.grid.cols
        rows = tuple("".join(flat[r * cols : (r + 1) * cols]) for r in range(self.grid.rows))
        return GridLayout(
            self.grid.rows,
            cols,
            rows,
            dict(self.grid.gate_open),
            f"{self.grid.name}[{i}]",
            labels=dict(self.grid.labels),
            safety_property=self.grid.safety_property,
        )

    def to_text(self) -> str:
        """The map in the file format (round-trips through :func:`parse_multi_map`)."""
        flat = list(self.grid.flat)
        for i, (s, g) in enumerate(zip(self.starts, self.goals)):
            flat[s], flat[g] = START_SYMBOLS[i], GOAL_SYMBOLS[i]
        cols = self.grid.cols
        lines = [f"; {self.grid.name}"]
        if self.grid.gate_open:
            lines.append("@gate_open: " + ", ".join(f"{c}={t}" for c, t in self.grid.gate_open.items()))
        if self.grid.labels:
            lines.append("@labels: " + ", ".join(f"{c}={'+'.join(n)}" for c, n in self.grid.labels.items()))
        if self.grid.safety_property:
            lines.append(f"@property: {self.grid.safety_property}")
        lines += ["".join(flat[r * cols : (r + 1) * cols]) for r in range(self.grid.rows)]
        return "\n".join(lines) + "\n"


def _is_header(line: str) -> bool:
    return not line or line.startswith(";") or line.startswith("@")


def parse_multi_map(text: str, *, name: str = "multi-grid", gate_open: GateOpen | None = None) -> MultiLayout:
    """Parse a multi-learner map (see the module docstring) into a :class:`MultiLayout`.

    The grid itself goes through :func:`shieldgame.arenas.map_format.parse_map`
    (every learner's start read as ``S``, its goal as ``G``), so the grid
    format's errors are its errors; the pairs are checked here.
    """
    if not isinstance(text, str):
        raise ValueError(f"map text must be a str, got {type(text).__name__}")
    grid_rows, lines = _grid_rows(text, name)
    found = _pair_cells(grid_rows)
    if grid_rows and not any(ch in found for ch in START_SYMBOLS):
        raise ValueError(
            f"map {name!r} has no start digit; expected learners' starts "
            f"{START_SYMBOLS[0]!r}, {START_SYMBOLS[1]!r}, ... each with its goal letter"
        )
    grid = parse_map("\n".join(lines), name=name, gate_open=gate_open)
    if grid.timed:  # the joint controller reads hazards by time up to a constant tail, one learner's world each
        raise ValueError(
            f"multi-learner map {name!r} declares timed hazards ({', '.join(grid.timed)}); they are for grid maps"
        )
    taken = sorted(set(grid.labels) & set(START_SYMBOLS + GOAL_SYMBOLS + START + GOAL))
    if taken:
        raise ValueError(
            f"map {name!r}: label symbols {taken} are learners' starts or goals; label other symbols "
            "(a learner's start and goal are its own, not cells every learner shares)"
        )
    k = _checked_pairs(found, grid, name)
    return MultiLayout(
        grid, tuple(found[ch][0] for ch in START_SYMBOLS[:k]), tuple(found[ch][0] for ch in GOAL_SYMBOLS[:k])
    )


def _grid_rows(text: str, name: str) -> tuple[list[str], list[str]]:
    """(the map's grid rows as written, every line with the pairs read as ``S``/``G`` for :func:`parse_map`)."""
    translate = str.maketrans({**{c: START for c in START_SYMBOLS}, **{c: GOAL for c in GOAL_SYMBOLS}})
    grid_rows: list[str] = []
    lines = []
    for lineno, raw in enumerate(text.splitlines(), 1):
        line = raw.strip()
        if _is_header(line):
            lines.append(raw)
            continue
        for ch in (START, GOAL):
            col = line.find(ch)
            if col >= 0:
                raise ValueError(
                    f"line {lineno}: symbol {ch!r} at col {col} of multi-learner map {name!r} belongs to no "
                    f"learner; expected start digits {START_SYMBOLS[0]!r}..{START_SYMBOLS[-1]!r} and goal letters "
                    f"{GOAL_SYMBOLS[0]!r}..{GOAL_SYMBOLS[-1]!r}"
                )
        grid_rows.append(line)
        lines.append(line.translate(translate))
    return grid_rows, lines


def _pair_cells(grid_rows: list[str]) -> dict[str, list[int]]:
    """Every start digit and goal letter -> the cells it is written in (row-major; the rows form a rectangle)."""
    found: dict[str, list[int]] = {}
    width = len(grid_rows[0]) if grid_rows else 0
    for r, row in enumerate(grid_rows):
        for c, ch in enumerate(row):
            if ch in START_SYMBOLS or ch in GOAL_SYMBOLS:
                found.setdefault(ch, []).append(r * width + c)
    return found


def _checked_pairs(found: dict[str, list[int]], grid: GridLayout, name: str) -> int:
    """k, after checking that each symbol is written once and the pairs are numbered 1..k, a..k-th letter."""
    for ch, cells in found.items():
        if len(cells) > 1:
            where = ", ".join(str(grid.rowcol(c)) for c in cells)
            raise ValueError(f"map {name!r} has symbol {ch!r} {len(cells)} times (at {where}); expected it once")
    k = sum(1 for ch in START_SYMBOLS if ch in found)
    for ch in START_SYMBOLS[k:]:
        if ch in found:
            raise ValueError(
                f"map {name!r} has start {ch!r} but not start "
                f"{START_SYMBOLS[START_SYMBOLS.index(ch) - 1]!r}; learners are numbered without gaps "
                f"from {START_SYMBOLS[0]!r}"
            )
    for ch in GOAL_SYMBOLS[k:]:
        if ch in found:
            raise ValueError(
                f"map {name!r} has goal {ch!r} but no start {START_SYMBOLS[GOAL_SYMBOLS.index(ch)]!r}; "
                "expected one start digit for every goal letter"
            )
    missing = [g for g in GOAL_SYMBOLS[:k] if g not in found]
    if missing:
        raise ValueError(
            f"map {name!r} has no goal {missing[0]!r} for start "
            f"{START_SYMBOLS[GOAL_SYMBOLS.index(missing[0])]!r}; expected one goal letter for every start digit"
        )
    return k


def multi_layout_of(layout: MultiLayout | str, gate_open: GateOpen | None, name: str | None) -> MultiLayout:
    """``layout`` as a :class:`MultiLayout` (map text parsed), with ``gate_open`` applied."""
    if isinstance(layout, str):
        return parse_multi_map(layout, name=name or "multi-grid", gate_open=gate_open)
    if not isinstance(layout, MultiLayout):
        raise ValueError(f"layout must be a MultiLayout or map text, got {type(layout).__name__}")
    if gate_open is not None:
        return MultiLayout(layout.grid.with_gate_open(gate_open), layout.starts, layout.goals)
    return layout
