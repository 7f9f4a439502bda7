"""A reference for grid worlds with movers, written from the rules in plain Python (tuples, sets, loops).

Deliberately unlike the code under test (numpy product layers, the compiled
worklist): the map is read from its text, the learner and the movers move
by the grid's rule (walls and the edge block), and the game is solved by
the naive greatest fixed point over every state.

* A state is ``(learner cell, x_1, ..., x_k)``: ``x_i`` is a patrol's phase
  or a chaser's cell.
* :meth:`Reference.outcomes`: for a state and an action, the set of next
  states over every joint move of the movers, or None when some joint move
  makes contact (the same cell after the step, or a swap) or the learner
  enters a hazard. A goal ends the run: from there the state stays as it is.
* :meth:`Reference.solve`: the states from which some strategy never makes
  contact, and the safe actions of each.
"""

from __future__ import annotations

import itertools

from tests.helpers.strategies import MOVES


def _cells(text: str) -> list[int]:
    out: list[int] = []
    for part in text.split(","):
        a, _, b = part.strip().partition("-")
        lo, hi = int(a), int(b or a)
        out += list(range(lo, hi + 1)) if hi >= lo else list(range(lo, hi - 1, -1))
    return out


class Reference:
    """A mover map read from its text (``@patrol`` / ``@chaser`` lines, ``;`` comments, then the grid)."""

    def __init__(self, text: str) -> None:
        self.rows: list[str] = []
        self.movers: list[tuple[str, list[int], set[int] | None]] = []  # (kind, route or [start], region)
        for line in text.splitlines():
            line = line.strip()
            if not line or line.startswith(";"):
                continue
            if line.startswith("@patrol:"):
                self.movers.append(("patrol", _cells(line.split(":", 1)[1]), None))
            elif line.startswith("@chaser:"):
                start, _, region = line.split(":", 1)[1].partition(" on ")
                self.movers.append(("chaser", _cells(start), set(_cells(region)) if region else None))
            else:
                self.rows.append(line)
        self.n_rows, self.n_cols = len(self.rows), len(self.rows[0])
        self.flat = "".join(self.rows)

    def step(self, cell: int, move: tuple[int, int], region: set[int] | None = None) -> int:
        r, c = divmod(cell, self.n_cols)
        r2, c2 = r + move[0], c + move[1]
        if not (0 <= r2 < self.n_rows and 0 <= c2 < self.n_cols):
            return cell
        target = r2 * self.n_cols + c2
        if self.flat[target] == "#" or (region is not None and target not in region):
            return cell
        return target

    def mover_cell(self, i: int, x: int) -> int:
        kind, cells, _ = self.movers[i]
        return cells[x] if kind == "patrol" else x

    def mover_next(self, i: int, x: int) -> set[int]:
        kind, cells, region = self.movers[i]
        if kind == "patrol":
            return {(x + 1) % len(cells)}
        return {self.step(x, m, region) for m in MOVES}

    def states(self) -> list[tuple[int, ...]]:
        learner = [c for c, ch in enumerate(self.flat) if ch != "#"]
        options = []
        for kind, cells, region in self.movers:
            if kind == "patrol":
                options.append(range(len(cells)))
            else:
                options.append(sorted(region) if region else learner)
        return [(l, *xs) for l in learner for xs in itertools.product(*options)]

    def outcomes(self, state: tuple[int, ...], action: int) -> set[tuple[int, ...]] | None:
        l, xs = state[0], state[1:]
        if self.flat[l] == "G":  # the run has ended: the learner stays and nothing moves
            return {state}
        l2 = self.step(l, MOVES[action])
        if self.flat[l2] == "X":
            return None
        out = set()
        for xs2 in itertools.product(*(sorted(self.mover_next(i, x)) for i, x in enumerate(xs))):
            for i, (x, x2) in enumerate(zip(xs, xs2)):
                m, m2 = self.mover_cell(i, x), self.mover_cell(i, x2)
                if l2 == m2 or (l2 == m and m2 == l):
                    return None
            out.add((l2, *xs2))
        return out

    def solve(self) -> dict[tuple[int, ...], set[int]]:
        """{state: its safe actions} for the states from which some strategy never makes contact."""
        table = {s: {a: self.outcomes(s, a) for a in range(len(MOVES))} for s in self.states()}
        alive = set(table)
        while True:
            keep = {s for s in alive if any(o is not None and o <= alive for o in table[s].values())}
            if keep == alive:
                break
            alive = keep
        return {s: {a for a, o in table[s].items() if o is not None and o <= alive} for s in alive}

    def start(self, learner: int) -> tuple[int, ...] | None:
        """The state an episode from ``learner`` starts in (None: it starts on a mover or a hazard)."""
        xs = tuple(0 if kind == "patrol" else cells[0] for kind, cells, _ in self.movers)
        if self.flat[learner] == "X" or any(self.mover_cell(i, x) == learner for i, x in enumerate(xs)):
            return None
        return (learner, *xs)
