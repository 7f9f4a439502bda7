"""Random labelled worlds, random safety automata, and a brute-force oracle of the product controller.

The oracle is written in plain Python (sets, dicts), unlike the numpy layers
of :mod:`shieldgame.components`: it builds the product of a world and an
automaton itself, state (s, c, q) with c the time saturated at T, and takes
the greatest fixed point of "some enabled action keeps every successor in"
over it. A step to s' by (s, a), arriving at time t', moves q to
``table[q][letter]``, the letter being the automaton's bitmask of the labels
of s' at t' and of the pair (s, a); a run starting in s starts in
``table[initial][letter of s at 0]``. At a goal the episode has ended: every
enabled action keeps (s, c, q) as it is.

* :func:`labelled_grids` draws grid maps (:func:`tests.helpers.strategies.grid_maps`)
  with label letters ``a`` (label ``a``), ``b`` (``b``) and ``c`` (both) on
  free cells, declared in an ``@labels`` header.
* :func:`random_automata` draws a safety automaton table over some atoms:
  random successors, rejecting states made absorbing, the initial state not
  rejecting.
* :class:`World`: a world as plain Python (successor sets, labels of a
  state at a time, labels of a pair) from a map or a transition system.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from hypothesis import strategies as st

from shieldgame.safety_automaton import SafetyAutomaton
from tests.helpers.strategies import GridMap, TransitionSystem, grid_arrays, grid_maps

LABEL_LETTERS = {"a": ("a",), "b": ("b",), "c": ("a", "b")}
LABELS_HEADER = "@labels: a=a, b=b, c=a+b\n"


@dataclass(frozen=True)
class LabelledGrid:
    """A grid map whose free cells may show the label letters a, b, c."""

    grid: GridMap

    @property
    def text(self) -> str:
        """The map in the file format, labels and gate schedule in the header."""
        return LABELS_HEADER + self.grid.text_with_header

    def __str__(self) -> str:
        return self.text


@st.composite
def labelled_grids(draw, min_size: int = 2, max_size: int = 7, max_open_time: int = 4) -> LabelledGrid:
    grid = draw(grid_maps(min_size=min_size, max_size=max_size, max_open_time=max_open_time))
    cells = list(grid.flat)
    free = [i for i, ch in enumerate(cells) if ch == "."]
    letters = draw(st.lists(st.sampled_from(".abc"), min_size=len(free), max_size=len(free)))
    for i, letter in zip(free, letters):
        cells[i] = letter
    rows = tuple("".join(cells[r * grid.n_cols : (r + 1) * grid.n_cols]) for r in range(grid.n_rows))
    return LabelledGrid(GridMap(rows, grid.gate_open))


@st.composite
def random_automata(draw, atoms: tuple[str, ...], max_states: int = 5) -> SafetyAutomaton:
    n = draw(st.integers(1, max_states))
    n_labels = 2 ** len(atoms)
    table = [[draw(st.integers(0, n - 1)) for _ in range(n_labels)] for _ in range(n)]
    rejecting = [draw(st.booleans()) for _ in range(n)]
    initial = draw(st.integers(0, n - 1))
    rejecting[initial] = False
    for q in range(n):
        if rejecting[q]:
            table[q] = [q] * n_labels
    return SafetyAutomaton(atoms, np.array(table, dtype=np.int64), np.array(rejecting, dtype=bool), initial)


# ---------------------------------------------------------------------- worlds in plain Python


@dataclass
class World:
    """A world as the oracle reads it: F as sets, labels as sets of names."""

    n_states: int
    n_actions: int
    horizon: int  # T: labels no longer change from here on
    F: list[list[frozenset[int]]]  # F[s][a]
    state_labels: list[list[frozenset[str]]]  # state_labels[t][s], t = 0..T
    pair_labels: list[list[frozenset[str]]]  # pair_labels[s][a]
    goals: frozenset[int] = frozenset()  # the run ends here: nothing moves any more

    def labels(self, s: int, t: int) -> frozenset[str]:
        return self.state_labels[min(t, self.horizon)][s]


def grid_world(labelled: LabelledGrid) -> World:
    """A labelled grid from its map text alone (the strategies' reference successors and hazards)."""
    grid = labelled.grid
    succ, schedule = grid_arrays(grid)
    flat = grid.flat
    rows = []
    for t in range(grid.horizon + 1):
        row = []
        for s, ch in enumerate(flat):
            names = set(LABEL_LETTERS.get(ch, ()))
            names |= {"start"} if ch == "S" else set()
            names |= {"goal"} if ch == "G" else set()
            names |= {"gate"} if ch == "D" else set()
            names |= {"hazard"} if schedule[t, s] else set()
            row.append(frozenset(names))
        rows.append(row)
    F = [[frozenset(int(x) for x in succ[s, a] if x >= 0) for a in range(5)] for s in range(grid.n_states)]
    pairs = [[frozenset() for _ in range(5)] for _ in range(grid.n_states)]
    return World(grid.n_states, 5, grid.horizon, F, rows, pairs, frozenset(grid.cells("G")))


def system_world(system: TransitionSystem, a_states: np.ndarray) -> World:
    """A transition system with ``hazard`` (unsafe states over time, hazard transitions) and a state label ``a``."""
    S, A, T = system.n_states, system.n_actions, system.horizon
    rows = [
        [
            frozenset(({"hazard"} if not system.safe[t, s] else set()) | ({"a"} if a_states[s] else set()))
            for s in range(S)
        ]
        for t in range(T + 1)
    ]
    pairs = [[frozenset({"hazard"} if system.is_hazard(s, a) else set()) for a in range(A)] for s in range(S)]
    return World(S, A, T, [[system.F(s, a) for a in range(A)] for s in range(S)], rows, pairs)


class SystemArena:
    """A :class:`TransitionSystem` as a minimal SafetyRelevant arena with a state label ``a``."""

    def __init__(self, system: TransitionSystem, a_states: np.ndarray) -> None:
        self.system, self.a_states = system, np.asarray(a_states, dtype=bool)
        self.n_states, self.n_actions = system.n_states, system.n_actions
        self.hazards_constant_from = system.horizon

    def successors(self) -> np.ndarray:
        return self.system.successors.copy()

    def hazards(self, t: int) -> np.ndarray:
        return ~self.system.safe_at(t)

    def hazard_transitions(self) -> np.ndarray | None:
        return self.system.hazard_transitions

    def state_labels(self, t: int) -> dict[str, np.ndarray]:
        return {"a": self.a_states.copy()}


# ---------------------------------------------------------------------- the oracle


def letter(automaton: SafetyAutomaton, names: frozenset[str]) -> int:
    return sum(1 << i for i, atom in enumerate(automaton.atoms) if atom in names)


def product_oracle(world: World, automaton: SafetyAutomaton) -> tuple[dict, dict]:
    """(allowed, start): ``allowed[(s, c, q)]`` is the set of safe actions (only for states in the domain);
    ``start[s]`` is the oracle state a run from s starts in."""
    table = automaton.transitions.tolist()
    rejecting = automaton.rejecting.tolist()
    T = world.horizon
    states = [(s, c, q) for s in range(world.n_states) for c in range(T + 1) for q in range(automaton.n_states)]

    def successors(x: tuple[int, int, int], a: int) -> set[tuple[int, int, int]]:
        s, c, q = x
        if s in world.goals:  # the episode has ended: every enabled action stays
            return {x} if world.F[s][a] else set()
        c2 = min(c + 1, T)
        return {
            (s2, c2, table[q][letter(automaton, world.labels(s2, c2) | world.pair_labels[s][a])])
            for s2 in world.F[s][a]
        }

    succ = {(x, a): successors(x, a) for x in states for a in range(world.n_actions)}
    domain = {x for x in states if not rejecting[x[2]]}
    while True:
        keep = {x for x in domain if any(succ[x, a] and succ[x, a] <= domain for a in range(world.n_actions))}
        if keep == domain:
            break
        domain = keep
    allowed = {x: {a for a in range(world.n_actions) if succ[x, a] and succ[x, a] <= domain} for x in domain}
    start = {s: (s, 0, table[automaton.initial][letter(automaton, world.labels(s, 0))]) for s in range(world.n_states)}
    return allowed, start
