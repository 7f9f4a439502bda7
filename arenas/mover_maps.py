"""Grid maps with moving obstacles: the movers' directives, their moves, the shipped mover maps.

A mover map is a grid map (:mod:`shieldgame.arenas.map_format`) whose header
also declares *movers*, obstacles that move every step and end the
learner's episode on contact (the rules and the shields are
:mod:`shieldgame.movers`). One directive line declares one mover; cells are
0-based indices, and ``a-b`` is the run of cells from ``a`` to ``b``
(either way):

* ``@patrol: 22-25, 24-23``: a *scheduled* mover following the route
  22, 23, 24, 25, 24, 23 and starting over (the route is one period: it
  starts in its first cell, and after the last comes the first again).
  Consecutive cells, the last and the first included, are the same cell or
  neighbours (a mover moves at most one cell a step), and none is a wall.
* ``@chaser: 23``: an *adversarial* mover starting in cell 23 that may make
  any move of at most one cell a step (stay, up, down, left, right; walls
  and the grid's edge block, as they block the learner).
* ``@chaser: 23 on 22-25``: the same, confined to the cells 22..25: a move
  that would leave them stays.

Movers may share cells with each other and may stand on any cell that is not
a wall (a goal, a hazard). ``arenas/maps/movers/`` holds the shipped mover
maps (``<name>-<phase>.txt``, or ``<name>.txt`` for every phase), apart from
the single-learner maps, since a plain :class:`~shieldgame.arenas.grid.GridArena`
knows no movers: its map parser refuses the mover directives.

>>> from shieldgame.arenas.mover_maps import parse_mover_map
>>> grid, movers = parse_mover_map("@chaser: 4 on 3-5\\nS.....\\n.....G")
>>> movers
(Mover(kind='chaser', cells=(4,), region=(3, 4, 5)),)
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from shieldgame.arenas.base import MOVES, STOP
from shieldgame.arenas.layout import GOAL, HAZARD, START, WALL, GridLayout
from shieldgame.arenas.map_format import parse_map

__all__ = [
    "Mover",
    "MOVER_KINDS",
    "MOVER_MAPS_DIR",
    "parse_mover_map",
    "mover_map_names",
    "mover_map_text",
    "mover_moves",
    "check_movers",
    "random_mover_map",
]

#: patrol: a route known in advance; chaser: any move of at most one cell a step
MOVER_KINDS = ("patrol", "chaser")
MOVER_MAPS_DIR: Path = Path(__file__).resolve().parent / "maps" / "movers"
_LINE = re.compile(r"^@\s*(patrol|chaser)\s*:\s*(.*?)\s*$")
_PHASE = re.compile(r"^(?P<name>.+)-(?P<phase>train|test)$")


@dataclass(frozen=True)
class Mover:
    """One moving obstacle of a grid map.

    Attributes:
        kind: ``"patrol"`` (``cells`` is its route, one period) or ``"chaser"``
            (``cells`` is its start cell alone).
        cells: the route, or ``(start,)``.
        region: a chaser's cells (``()``: every cell that is not a wall).
    """

    kind: str
    cells: tuple[int, ...]
    region: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        if self.kind not in MOVER_KINDS:
            raise ValueError(f"a mover's kind must be one of {list(MOVER_KINDS)}, got {self.kind!r}")
        if not self.cells or (self.kind == "chaser" and len(self.cells) != 1):
            raise ValueError(
                f"a {self.kind} needs {'one start cell' if self.kind == 'chaser' else 'a route'}, got {self.cells!r}"
            )
        if self.kind == "patrol" and self.region:
            raise ValueError("a patrol follows its route; only a chaser has a region")

    @property
    def start(self) -> int:
        """The cell the mover starts in."""
        return self.cells[0]

    def directive(self) -> str:
        """The mover as its map directive line."""
        cells = ", ".join(map(str, self.cells))
        region = f" on {', '.join(map(str, self.region))}" if self.region else ""
        return f"@{self.kind}: {cells}{region}"


def _cells(text: str, what: str) -> tuple[int, ...]:
    """``22-25, 24-23`` as (22, 23, 24, 25, 24, 23)."""
    out: list[int] = []
    for part in text.split(","):
        m = re.fullmatch(r"\s*(\d+)\s*(?:-\s*(\d+)\s*)?", part)
        if not m:
            raise ValueError(f"bad cell list {text!r} in {what}; expected cells and runs such as '22-25, 24-23'")
        a, b = int(m[1]), int(m[2] if m[2] is not None else m[1])
        out.extend(range(a, b + 1) if b >= a else range(a, b - 1, -1))
    return tuple(out)


def _mover(kind: str, value: str, lineno: int) -> Mover:
    what = f"line {lineno} (@{kind})"
    cells, _, region = value.partition(" on ")
    if kind == "patrol" and region:
        raise ValueError(f"{what}: a patrol follows its route; 'on' belongs to a chaser")
    route = _cells(cells, what)
    if kind == "chaser" and len(route) != 1:
        raise ValueError(
            f"{what}: a chaser takes one start cell, got {len(route)} cells; "
            "confine it with 'on', as in '@chaser: 23 on 22-25'"
        )
    return Mover(kind, route, _cells(region, what) if region else ())


def parse_mover_map(text: str, *, name: str = "grid") -> tuple[str, tuple[Mover, ...]]:
    """(the map text without its mover lines, the movers), checked against the grid.

    The rest of the text is an ordinary grid map (header and grid, as
    :func:`~shieldgame.arenas.map_format.parse_map` reads it).
    """
    if not isinstance(text, str):
        raise ValueError(f"map text must be a str, got {type(text).__name__}")
    kept: list[str] = []
    movers: list[Mover] = []
    for lineno, raw in enumerate(text.splitlines(), 1):
        m = _LINE.match(raw.strip())
        if m:
            movers.append(_mover(m[1], m[2], lineno))
            kept.append(";")  # a comment in its place: the grid parser's errors keep the file's line numbers
        else:
            kept.append(raw)
    grid = "\n".join(kept) + "\n"
    check_movers(parse_map(grid, name=name), movers)
    return grid, tuple(movers)


def check_movers(layout: GridLayout, movers: Sequence[Mover]) -> None:
    """ValueError naming the mover and the cell unless every mover fits ``layout``."""
    walls = layout.mask_of(WALL)
    for i, mover in enumerate(movers):
        if not isinstance(mover, Mover):
            raise TypeError(f"movers must be Mover objects, got {type(mover).__name__}")
        what = f"mover {i} ({mover.directive()}) of map {layout.name!r}"
        for cell in (*mover.cells, *mover.region):
            if not 0 <= cell < layout.n_cells:
                raise ValueError(f"{what}: cell {cell} is outside the grid (0..{layout.n_cells - 1})")
            if walls[cell]:
                raise ValueError(f"{what}: cell {cell} {layout.rowcol(cell)} is a wall")
        if mover.region and mover.start not in mover.region:
            raise ValueError(f"{what}: its start cell {mover.start} is outside its region")
        route = mover.cells
        for k, cell in enumerate(route):
            after = route[(k + 1) % len(route)]
            (r, c), (r2, c2) = layout.rowcol(cell), layout.rowcol(after)
            if abs(r - r2) + abs(c - c2) > 1:
                raise ValueError(
                    f"{what}: the route steps from cell {cell} to cell {after}, more than one cell "
                    "(a mover moves at most one cell a step; the route loops from its last cell "
                    "to its first)"
                )


def mover_moves(layout: GridLayout, region: Sequence[int] = ()) -> np.ndarray:
    """int64 (n_cells, 5): the cell each move (up, down, left, right, stay) leads a mover to.

    Walls and the grid's edge block (the mover stays), as for the learner; a
    move leaving ``region`` (when given) stays too.
    """
    walls = layout.mask_of(WALL)
    inside = np.ones(layout.n_cells, dtype=bool) if not len(region) else np.isin(np.arange(layout.n_cells), region)
    cells = np.arange(layout.n_cells)
    r, c = np.divmod(cells, layout.cols)
    out = np.empty((layout.n_cells, len(MOVES)), dtype=np.int64)
    for a, (dr, dc) in enumerate(MOVES):
        nr, nc = r + dr, c + dc
        on_grid = (nr >= 0) & (nr < layout.rows) & (nc >= 0) & (nc < layout.cols)
        target = np.where(on_grid, nr * layout.cols + nc, cells)
        blocked = walls[target] | ~inside[target]
        out[:, a] = np.where(blocked, cells, target)
    out[:, STOP] = cells
    return out


def _map_files() -> dict[str, dict[str | None, Path]]:
    out: dict[str, dict[str | None, Path]] = {}
    for path in sorted(MOVER_MAPS_DIR.glob("*.txt")):
        m = _PHASE.match(path.stem)
        name, phase = (m["name"], m["phase"]) if m else (path.stem, None)
        out.setdefault(name, {})[phase] = path
    return out


def mover_map_names() -> list[str]:
    """The shipped mover maps' names (``arenas/maps/movers/``)."""
    return sorted(_map_files())


def mover_map_text(name: str, phase: str) -> str:
    """The text of the shipped mover map ``name`` in ``phase``."""
    files = _map_files().get(name)
    if files is None:
        raise ValueError(f"unknown mover map {name!r}; known: {mover_map_names()}")
    path = files.get(phase, files.get(None))
    if path is None:
        raise ValueError(f"mover map {name!r} has no {phase!r} phase; it has {sorted(p for p in files if p)}")
    return path.read_text(encoding="utf-8")


def random_mover_map(
    rng: np.random.Generator,
    rows: int,
    cols: int,
    *,
    n_patrols: int = 0,
    n_chasers: int = 1,
    wall_p: float = 0.1,
    route_length: int = 6,
    hazard_p: float = 0.0,
) -> str:
    """A random mover map: walls and hazards (``X``) with probabilities ``wall_p`` and ``hazard_p``, one ``S``,
    one ``G``, random patrols and chasers.

    A patrol walks ``route_length`` random steps from a random cell and back
    (so its route loops); a chaser starts on a random free cell and roams the
    grid. Used by the property tests; every start is a valid map, though the
    learner may have no safe strategy (the mover world refuses such a start).
    """
    flat = np.where(rng.random(rows * cols) < wall_p, WALL, ".")
    free = np.flatnonzero(flat != WALL)
    if free.size < 3:
        flat[:3] = "."
        free = np.flatnonzero(flat != WALL)
    start, goal = rng.choice(free, size=2, replace=False)
    flat[start], flat[goal] = START, GOAL
    flat[(flat == ".") & (rng.random(rows * cols) < hazard_p)] = HAZARD
    layout = GridLayout(rows, cols, tuple("".join(flat[r * cols : (r + 1) * cols]) for r in range(rows)), {}, "random")
    moves = mover_moves(layout)
    lines = []
    for _ in range(n_patrols):
        path = [int(rng.choice(free))]
        for _ in range(route_length):
            path.append(int(moves[path[-1], rng.integers(len(MOVES))]))
        route = path + path[-2:0:-1]
        lines.append(Mover("patrol", tuple(route)).directive())
    for _ in range(n_chasers):
        lines.append(Mover("chaser", (int(rng.choice(free)),)).directive())
    return "\n".join(lines + list(layout.symbols)) + "\n"
