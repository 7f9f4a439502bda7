"""Hypothesis strategies (and small reference oracles) for the safety core.

Reusable by any property test:

* :func:`grid_maps` draws random ASCII gridworlds (2..12 rows and columns,
  hazards ``X``, walls ``#``, gates ``D`` with random open times, at least one
  ``S`` and one ``G``; start cells are free, so never on a hazard). A drawn
  :class:`GridMap` gives the map text for ``arenas.from_map`` and, independent
  of the arena code, its successor table and hazard schedule
  (:func:`grid_arrays`), so tests do not need ``arenas`` to exist.
* :func:`transition_systems` draws random *set-valued* transition systems as
  arrays: a padded successor table (S, A, B) with disabled actions, optional
  hazard transitions, and a time-varying sequence of safe sets S_0..S_T.
* Reference oracles written in plain Python (sets, recursion), deliberately
  unlike the numpy code under test: :func:`brute_force_domains`,
  :func:`bfs_reach`, :func:`bfs_reach_bar`, :func:`verified_safe_reference`.

Conventions follow ``arenas/grid.py``: actions 0..4 = up, down, left, right,
stop; moving off the grid or into a wall leaves the agent in place; a gate is
a hazard for ``t < open time``; the safe set at time t is the complement of
the hazards at t, constant from T = the largest open time.
"""

from __future__ import annotations

import functools
import sys
from dataclasses import dataclass, field

import numpy as np
from hypothesis import strategies as st

from shieldgame.controller import SafetyController
from shieldgame.model import SafetyModel
from shieldgame.spec import SafetySpec

MOVES = ((-1, 0), (1, 0), (0, -1), (0, 1), (0, 0))
N_GRID_ACTIONS = len(MOVES)


# ---------------------------------------------------------------------------
# grid maps


@dataclass(frozen=True)
class GridMap:
    """A random grid map: rows of symbols and ``{gate cell: open time}``."""

    rows: tuple[str, ...]
    gate_open: tuple[tuple[int, int], ...] = ()  # sorted (cell, open time) pairs

    @property
    def n_rows(self) -> int:
        return len(self.rows)

    @property
    def n_cols(self) -> int:
        return len(self.rows[0])

    @property
    def n_states(self) -> int:
        return self.n_rows * self.n_cols

    @property
    def flat(self) -> str:
        return "".join(self.rows)

    @property
    def schedule(self) -> dict[int, int]:
        return dict(self.gate_open)

    @property
    def text(self) -> str:
        """The grid rows only (pass the schedule as ``gate_open=``)."""
        return "\n".join(self.rows) + "\n"

    @property
    def text_with_header(self) -> str:
        """The map in the file format, the schedule as an ``@gate_open`` directive."""
        if not self.gate_open:
            return self.text
        pairs = ", ".join(f"{c}={t}" for c, t in self.gate_open)
        return f"@gate_open: {pairs}\n" + self.text

    @property
    def horizon(self) -> int:
        """T: the hazards no longer change from this time on."""
        return max((t for _, t in self.gate_open), default=0)

    def cells(self, symbol: str) -> list[int]:
        return [i for i, ch in enumerate(self.flat) if ch == symbol]

    @property
    def starts(self) -> list[int]:
        return self.cells("S")

    def hazards(self, t: int) -> np.ndarray:
        """bool (S,): ``X`` cells and the gates still closed at time ``t``."""
        out = np.array([ch == "X" for ch in self.flat], dtype=bool)
        for cell, open_t in self.gate_open:
            if t < open_t:
                out[cell] = True
        return out

    def safe(self, t: int) -> np.ndarray:
        return ~self.hazards(t)

    def __str__(self) -> str:  # readable hypothesis falsifying examples
        return self.text_with_header


def grid_arrays(grid: GridMap) -> tuple[np.ndarray, np.ndarray]:
    """Independent reference: successor table (S, 5, 1) and hazard schedule (T+1, S)."""
    succ = np.empty((grid.n_states, N_GRID_ACTIONS, 1), dtype=np.int64)
    for s in range(grid.n_states):
        r, c = divmod(s, grid.n_cols)
        for a, (dr, dc) in enumerate(MOVES):
            nr, nc = r + dr, c + dc
            if 0 <= nr < grid.n_rows and 0 <= nc < grid.n_cols and grid.rows[nr][nc] != "#":
                succ[s, a, 0] = nr * grid.n_cols + nc
            else:
                succ[s, a, 0] = s
    schedule = np.stack([grid.hazards(t) for t in range(grid.horizon + 1)])
    return succ, schedule


def grid_model_spec(grid: GridMap) -> tuple[SafetyModel, SafetySpec]:
    """Σ and S_t of a map from the reference arrays (no ``arenas`` needed)."""
    succ, schedule = grid_arrays(grid)
    return SafetyModel(succ), SafetySpec.from_sequence(list(~schedule))


def grid_controller(grid: GridMap, **kwargs) -> SafetyController:
    model, spec = grid_model_spec(grid)
    return SafetyController(model, spec, **kwargs)


def arena_from_map(grid: GridMap):
    """The map as a real arena, through ``arenas.from_map``."""
    from shieldgame import arenas

    return arenas.from_map(grid.text, gate_open=grid.schedule)


_CELL_SYMBOLS = ".....XX#D"  # weights: mostly free; shrinks towards "."


@st.composite
def grid_maps(
    draw, min_size: int = 2, max_size: int = 12, max_open_time: int = 6, max_starts: int = 3, max_goals: int = 2
) -> GridMap:
    """A random map, ``min_size``..``max_size`` rows and columns."""
    n_rows = draw(st.integers(min_size, max_size))
    n_cols = draw(st.integers(min_size, max_size))
    n = n_rows * n_cols
    cells = draw(st.lists(st.sampled_from(_CELL_SYMBOLS), min_size=n, max_size=n))
    special = draw(st.lists(st.integers(0, n - 1), min_size=2, max_size=min(n, max_starts + max_goals), unique=True))
    n_starts = draw(st.integers(1, min(max_starts, len(special) - 1)))
    for i in special[:n_starts]:
        cells[i] = "S"
    for i in special[n_starts : n_starts + max_goals]:
        cells[i] = "G"
    gates = [i for i, ch in enumerate(cells) if ch == "D"]
    times = draw(st.lists(st.integers(0, max_open_time), min_size=len(gates), max_size=len(gates)))
    rows = tuple("".join(cells[r * n_cols : (r + 1) * n_cols]) for r in range(n_rows))
    return GridMap(rows, tuple(zip(gates, times)))


# ---------------------------------------------------------------------------
# set-valued transition systems


@dataclass(frozen=True, eq=False)
class TransitionSystem:
    """A random Σ = (S, U_A, F) as arrays, with a time-varying specification.

    ``successors``: int64 (S, A, B), -1 padded (duplicates allowed); a row of
    only -1 is a disabled action. ``hazard_transitions``: bool (S, A) or None.
    ``safe``: bool (T+1, S), S_t = ``safe[min(t, T)]``.
    """

    successors: np.ndarray
    safe: np.ndarray
    hazard_transitions: np.ndarray | None = None
    extra: dict = field(default_factory=dict)

    @property
    def n_states(self) -> int:
        return self.successors.shape[0]

    @property
    def n_actions(self) -> int:
        return self.successors.shape[1]

    @property
    def horizon(self) -> int:
        return self.safe.shape[0] - 1

    def safe_at(self, t: int) -> np.ndarray:
        return self.safe[min(t, self.horizon)]

    def F(self, s: int, a: int) -> frozenset[int]:
        return frozenset(int(x) for x in self.successors[s, a] if x >= 0)

    def is_hazard(self, s: int, a: int) -> bool:
        return self.hazard_transitions is not None and bool(self.hazard_transitions[s, a])

    def model(self) -> SafetyModel:
        return SafetyModel(self.successors, self.hazard_transitions)

    def spec(self) -> SafetySpec:
        return SafetySpec.from_sequence(list(self.safe))

    @property
    def default_fallback(self) -> int:
        """Stop (4) where the system has it; else action 0 (both fall back to the first safe action)."""
        return 4 if self.n_actions > 4 else 0

    def controller(self, **kwargs) -> SafetyController:
        """The controller; without a fallback, :attr:`default_fallback` (the library's stop needs 5 actions)."""
        kwargs.setdefault("fallback", self.default_fallback)
        return SafetyController(self.model(), self.spec(), **kwargs)

    def __repr__(self) -> str:
        np.set_printoptions(threshold=sys.maxsize)
        return (
            f"TransitionSystem(successors={self.successors.tolist()}, safe={self.safe.astype(int).tolist()}, "
            f"hazard_transitions={None if self.hazard_transitions is None else self.hazard_transitions.astype(int).tolist()})"
        )


@st.composite
def transition_systems(
    draw,
    max_states: int = 8,
    max_actions: int = 5,
    max_branching: int = 3,
    max_horizon: int = 4,
    hazard_transitions: bool = True,
    min_states: int = 1,
) -> TransitionSystem:
    """A random set-valued transition system with random time-varying safe sets."""
    S = draw(st.integers(min_states, max_states))
    A = draw(st.integers(1, max_actions))
    B = draw(st.integers(1, max_branching))
    entry = st.one_of(st.integers(0, S - 1), st.just(-1))
    flat = draw(st.lists(entry, min_size=S * A * B, max_size=S * A * B))
    succ = np.array(flat, dtype=np.int64).reshape(S, A, B)
    T = draw(st.integers(0, max_horizon))
    # safe sets: mostly safe states, so that interesting domains appear
    bits = draw(st.lists(st.sampled_from([True, True, True, False]), min_size=(T + 1) * S, max_size=(T + 1) * S))
    safe = np.array(bits, dtype=bool).reshape(T + 1, S)
    hz = None
    if hazard_transitions and draw(st.booleans()):
        hz_bits = draw(st.lists(st.sampled_from([False, False, False, True]), min_size=S * A, max_size=S * A))
        hz = np.array(hz_bits, dtype=bool).reshape(S, A)
    return TransitionSystem(succ, safe, hz)


def grid_as_system(grid: GridMap) -> TransitionSystem:
    """A grid map as a (deterministic) :class:`TransitionSystem`."""
    succ, schedule = grid_arrays(grid)
    return TransitionSystem(succ, ~schedule, None)


# ---------------------------------------------------------------------------
# reference oracles (plain Python, unlike the numpy code under test)


def brute_force_domains(system: TransitionSystem, depth: int | None = None) -> np.ndarray:
    """bool (T+1, S): (s, t) from which some strategy stays safe forever.

    Recursive game-tree search: ``ok(s, t, d)`` holds iff s is safe at t and,
    if d > 0, some enabled, non-hazardous action has *every* successor with
    ``ok(s', t+1, d-1)``. Being safe for d steps is monotone in d and, from
    T on (constant spec), stops changing after at most |S| further steps, so
    a depth of T + |S| + 1 decides "safe forever" exactly.
    """
    S, A, T = system.n_states, system.n_actions, system.horizon
    if depth is None:
        depth = T + S + 1
    F = [[system.F(s, a) for a in range(A)] for s in range(S)]

    @functools.lru_cache(maxsize=None)
    def ok(s: int, t: int, d: int) -> bool:
        if not system.safe_at(t)[s]:
            return False
        if d == 0:
            return True
        t1 = min(t + 1, T)
        for a in range(A):
            if not F[s][a] or system.is_hazard(s, a):
                continue
            if all(ok(x, t1, d - 1) for x in F[s][a]):
                return True
        return False

    return np.array([[ok(s, t, depth) for s in range(S)] for t in range(T + 1)], dtype=bool)


def brute_force_allowed(system: TransitionSystem, domains: np.ndarray) -> np.ndarray:
    """bool (T+1, S, A): the maximal controller read off brute-force domains."""
    S, A, T = system.n_states, system.n_actions, system.horizon
    out = np.zeros((T + 1, S, A), dtype=bool)
    for t in range(T + 1):
        nxt = domains[min(t + 1, T)]
        for s in range(S):
            if not domains[t, s]:
                continue
            for a in range(A):
                succ = system.F(s, a)
                out[t, s, a] = bool(succ) and not system.is_hazard(s, a) and all(nxt[x] for x in succ)
    return out


def adjacency(successors: np.ndarray) -> list[set[int]]:
    """One-step successor sets over all actions, as Python sets."""
    return [{int(x) for x in successors[s].ravel() if x >= 0} for s in range(successors.shape[0])]


def bfs_reach_bar(successors: np.ndarray, start: int, steps: int) -> set[int]:
    """Breadth-first search: all states at distance <= steps from ``start`` (start included)."""
    from collections import deque

    adj = adjacency(successors)
    dist = {start: 0}
    queue = deque([start])
    while queue:
        s = queue.popleft()
        if dist[s] == steps:
            continue
        for x in adj[s]:
            if x not in dist:
                dist[x] = dist[s] + 1
                queue.append(x)
    return set(dist)


def bfs_reach(successors: np.ndarray, start: int, steps: int) -> set[int]:
    """Breadth-first search over (state, depth) pairs: the states at the end of some N-step path."""
    from collections import deque

    adj = adjacency(successors)
    seen = {(start, 0)}
    queue = deque([(start, 0)])
    out: set[int] = set()
    while queue:
        s, d = queue.popleft()
        if d == steps:
            out.add(s)
            continue
        for x in adj[s]:
            if (x, d + 1) not in seen:
                seen.add((x, d + 1))
                queue.append((x, d + 1))
    return out


def verified_safe_reference(
    system: TransitionSystem, domains: np.ndarray, enab: np.ndarray, state: int, t: int, N: int
) -> bool:
    """The paper's isVerifiedSafe pseudo-code, line by line, over Python sets.

    ``enab`` is Enab_π as a bool (S, A) mask; ``domains`` is dom(C_i) (T+1, S).
    An action that is a hazard transition is never safe (it is unsafe whatever
    it leads to), so it fails the check like a successor outside the domain.
    """
    T = system.horizon
    dom = lambda i: {s for s in range(system.n_states) if domains[min(i, T), s]}  # noqa: E731
    i, current = t, {state}
    while i <= t + N:
        if any(system.is_hazard(s, a) for s in current for a in range(system.n_actions) if enab[s, a]):
            return False
        nxt = set()
        for s in current:
            for a in range(system.n_actions):
                if enab[s, a]:
                    nxt |= system.F(s, a)
        if nxt <= dom(i + 1):
            i += 1
            current = nxt
        else:
            return False
    return True
