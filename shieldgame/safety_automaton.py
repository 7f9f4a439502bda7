"""Safety automata: deterministic automata over label sets whose rejecting states are the violations.

A :class:`SafetyAutomaton` reads one label set (the atomic propositions that
hold) per step. Its rejecting states are absorbing: once a prefix of the
trace is bad, every extension is bad, which is what makes it a *safety*
property. A run is a violation exactly when it reaches a rejecting state.

The alphabet is the set of subsets of ``atoms``; a label set is encoded as a
bitmask, bit ``i`` set iff ``atoms[i]`` holds (:meth:`SafetyAutomaton.label_mask`).
The transition table is a numpy int array of shape ``(n_states, 2**len(atoms))``
so a compiled product with a world can index it as ``transitions[q, mask[s]]``.

Build one from a table (:meth:`SafetyAutomaton.from_table`, the constructor
itself), from a function (:meth:`SafetyAutomaton.from_function`), or from a
formula (:func:`shieldgame.ltl.compile_safety`).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from typing import Any

import numpy as np

from shieldgame.arenas.base import integer

#: The most atoms an automaton reads: its table has ``2**len(atoms)`` columns.
MAX_ATOMS = 16


def atom_names(atoms: Any) -> tuple[str, ...]:
    """``atoms`` as a tuple of distinct non-empty strings (at most :data:`MAX_ATOMS`)."""
    if isinstance(atoms, (str, bytes)) or not isinstance(atoms, Iterable):
        raise TypeError(f"atoms must be a sequence of proposition names, got {atoms!r}")
    names = tuple(atoms)
    for name in names:
        if not isinstance(name, str) or not name:
            raise ValueError(f"atoms must be non-empty strings, got {name!r} in {names!r}")
    if len(set(names)) != len(names):
        duplicate = next(name for name in names if names.count(name) > 1)
        raise ValueError(f"atoms must be distinct, got {duplicate!r} twice in {names!r}")
    if len(names) > MAX_ATOMS:
        raise ValueError(
            f"an automaton reads at most {MAX_ATOMS} atoms (its table has 2**atoms columns), got {len(names)}"
        )
    return names


def _label_set(labels: Any) -> frozenset[str]:
    """``labels`` (an iterable of proposition names, not a bare string) as a frozenset."""
    if isinstance(labels, (str, bytes)) or not isinstance(labels, Iterable):
        raise TypeError(f"labels must be a set of proposition names (not a string), got {labels!r}")
    out = frozenset(labels)
    for name in out:
        if not isinstance(name, str):
            raise TypeError(f"labels must be proposition names (str), got {name!r} in {labels!r}")
    return out


def _checked_table(transitions: Any, names: tuple[str, ...]) -> np.ndarray:
    """``transitions`` as an integer array of shape (n_states >= 1, 2**len(names)) of states, refused by entry."""
    table = np.asarray(transitions)
    if table.dtype == bool or not np.issubdtype(table.dtype, np.integer):
        raise TypeError(f"transitions must be an integer array, got dtype {table.dtype}")
    n_labels = 2 ** len(names)
    if table.ndim != 2 or table.shape[0] < 1 or table.shape[1] != n_labels:
        raise ValueError(
            f"transitions must have shape (n_states >= 1, 2**{len(names)} = {n_labels}) for "
            f"atoms {names!r}, got shape {table.shape}"
        )
    n_states = table.shape[0]
    if table.min() < 0 or table.max() >= n_states:
        q, m = np.argwhere((table < 0) | (table >= n_states))[0]
        raise ValueError(f"transitions[{q}, {m}] = {table[q, m]} is not a state (expected 0..{n_states - 1})")
    return table


def _checked_rejecting(rejecting: Any, table: np.ndarray) -> np.ndarray:
    """``rejecting`` as a bool array of one flag per state of ``table``, every rejecting state absorbing."""
    n_states = table.shape[0]
    bad = np.asarray(rejecting)
    if bad.dtype != bool:
        raise TypeError(f"rejecting must be a bool array, got dtype {bad.dtype}")
    if bad.shape != (n_states,):
        raise ValueError(f"rejecting must have shape ({n_states},) (one flag per state), got {bad.shape}")
    for q in np.flatnonzero(bad):
        leaves = np.flatnonzero(table[q] != q)
        if leaves.size:
            m = leaves[0]
            raise ValueError(f"rejecting state {q} must be absorbing, but transitions[{q}, {m}] = {table[q, m]}")
    return bad


class SafetyAutomaton:
    """A deterministic safety automaton over label sets (immutable).

    Args:
        atoms: the proposition names it reads, in bit order (``atoms[i]`` is bit ``i`` of a label mask).
        transitions: int array (n_states, 2**len(atoms)): ``transitions[q, mask]`` is the successor of
            state ``q`` on the label set ``mask``.
        rejecting: bool array (n_states,): the violation states; each must be absorbing
            (every label leads back to itself).
        initial: the state before the first step; not rejecting (the empty trace violates nothing).
        formula: an optional description (the source formula), shown by ``repr``; not part of equality.

    Attributes ``atoms``, ``transitions``, ``rejecting``, ``initial``, ``n_states``
    and ``n_labels`` are read-only; the arrays are read-only copies.

    Labels outside ``atoms`` are ignored when stepping: a world may label more
    propositions than a property mentions.
    """

    __slots__ = ("_atoms", "_transitions", "_rejecting", "_initial", "_formula", "_bit")

    def __init__(
        self, atoms: Sequence[str], transitions: Any, rejecting: Any, initial: int = 0, formula: str | None = None
    ) -> None:
        names = atom_names(atoms)
        table = _checked_table(transitions, names)
        n_states = table.shape[0]
        bad = _checked_rejecting(rejecting, table)
        start = integer(initial, "initial", minimum=0, maximum=n_states - 1)
        if bad[start]:
            raise ValueError(f"the initial state {start} must not be rejecting (the empty trace violates nothing)")
        if formula is not None and not isinstance(formula, str):
            raise TypeError(f"formula must be a string or None, got {formula!r}")
        table = np.array(table, dtype=np.int64)
        table.setflags(write=False)
        bad = np.array(bad, dtype=bool)
        bad.setflags(write=False)
        set_ = object.__setattr__
        set_(self, "_atoms", names)
        set_(self, "_transitions", table)
        set_(self, "_rejecting", bad)
        set_(self, "_initial", start)
        set_(self, "_formula", formula)
        set_(self, "_bit", {name: 1 << i for i, name in enumerate(names)})

    # ------------------------------------------------------------------ constructors

    @classmethod
    def from_table(
        cls, atoms: Sequence[str], transitions: Any, rejecting: Any, initial: int = 0, formula: str | None = None
    ) -> SafetyAutomaton:
        """The automaton with this table (the constructor, by name); see the class docstring."""
        return cls(atoms, transitions, rejecting, initial, formula)

    @classmethod
    def from_function(
        cls,
        atoms: Sequence[str],
        n_states: int,
        delta: Callable[[int, frozenset[str]], int],
        rejecting: Iterable[int],
        initial: int = 0,
        formula: str | None = None,
    ) -> SafetyAutomaton:
        """The automaton with ``delta(q, labels)`` as its transition function, tabulated over every label set.

        ``rejecting`` lists the rejecting states (each must be absorbing).
        """
        names = atom_names(atoms)
        n = integer(n_states, "n_states", minimum=1)
        table = np.empty((n, 2 ** len(names)), dtype=np.int64)
        for mask in range(table.shape[1]):
            labels = frozenset(name for i, name in enumerate(names) if mask >> i & 1)
            for q in range(n):
                table[q, mask] = integer(delta(q, labels), f"delta({q}, {set(labels) or '{}'})")
        bad = np.zeros(n, dtype=bool)
        for q in rejecting:
            bad[integer(q, "a rejecting state", minimum=0, maximum=n - 1)] = True
        return cls(names, table, bad, initial, formula)

    # ------------------------------------------------------------------ read-only attributes

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError(f"SafetyAutomaton is immutable (cannot set {name!r})")

    @property
    def atoms(self) -> tuple[str, ...]:
        """The proposition names, in bit order."""
        return self._atoms

    @property
    def transitions(self) -> np.ndarray:
        """Read-only int64 array (n_states, n_labels): the successor of each state on each label mask."""
        return self._transitions

    @property
    def rejecting(self) -> np.ndarray:
        """Read-only bool array (n_states,): the violation states (absorbing)."""
        return self._rejecting

    @property
    def initial(self) -> int:
        """The state before the first step."""
        return self._initial

    @property
    def formula(self) -> str | None:
        """The formula it was compiled from, if any."""
        return self._formula

    @property
    def n_states(self) -> int:
        """Number of states."""
        return self._transitions.shape[0]

    @property
    def n_labels(self) -> int:
        """Number of label masks, ``2**len(atoms)``."""
        return self._transitions.shape[1]

    # ------------------------------------------------------------------ stepping

    def label_mask(self, labels: Iterable[str]) -> int:
        """The bitmask of a label set (names outside ``atoms`` are ignored)."""
        bit = self._bit
        return sum(bit[name] for name in _label_set(labels) if name in bit)

    def label_masks(self, label_sets: Iterable[Iterable[str]]) -> np.ndarray:
        """The bitmask of each label set, as an int64 array (for a product: one label set per world state)."""
        return np.array([self.label_mask(labels) for labels in label_sets], dtype=np.int64)

    def step(self, state: int, labels: Iterable[str]) -> int:
        """The successor of ``state`` after a step whose label set is ``labels``."""
        q = integer(state, "state", minimum=0, maximum=self.n_states - 1)
        return int(self._transitions[q, self.label_mask(labels)])

    def run(self, trace: Iterable[Iterable[str]]) -> np.ndarray:
        """The states along ``trace`` (a sequence of label sets): length ``len(trace) + 1``, from ``initial``."""
        states = [self._initial]
        for labels in trace:
            states.append(int(self._transitions[states[-1], self.label_mask(labels)]))
        return np.array(states, dtype=np.int64)

    def accepts_prefix(self, trace: Iterable[Iterable[str]]) -> bool:
        """True iff no prefix of ``trace`` is a violation (the run never reaches a rejecting state)."""
        q = self._initial
        for labels in trace:
            q = int(self._transitions[q, self.label_mask(labels)])
            if self._rejecting[q]:
                return False
        return True

    def with_atoms(self, atoms: Sequence[str]) -> SafetyAutomaton:
        """The same property over a larger alphabet: ``atoms`` (a superset of these, any order) in bit order.

        The extra atoms do not change any step; a product over a world's own
        label list can index every property by one mask per world state.
        """
        names = atom_names(atoms)
        missing = [name for name in self._atoms if name not in names]
        if missing:
            raise ValueError(f"with_atoms needs every atom of the automaton, {missing!r} missing from {names!r}")
        masks = np.arange(2 ** len(names))
        old = np.zeros_like(masks)
        for i, name in enumerate(names):
            if name in self._bit:
                old |= ((masks >> i) & 1) * self._bit[name]
        return SafetyAutomaton(names, self._transitions[:, old], self._rejecting, self._initial, self._formula)

    # ------------------------------------------------------------------ minimisation

    def reachable(self) -> np.ndarray:
        """Bool array (n_states,): the states reachable from ``initial``."""
        seen = np.zeros(self.n_states, dtype=bool)
        seen[self._initial] = True
        frontier = np.array([self._initial])
        while frontier.size:
            succ = np.unique(self._transitions[frontier])
            frontier = succ[~seen[succ]]
            seen[frontier] = True
        return seen

    def minimised(self) -> SafetyAutomaton:
        """The equivalent automaton with the fewest states, numbered canonically.

        Unreachable states are dropped, then Moore's partition refinement merges
        states no trace tells apart (every rejecting state becomes one sink).
        States are numbered in breadth-first order from the initial state (0),
        successors by increasing label mask, so two automata accepting the same
        prefixes over the same atoms minimise to equal tables.
        """
        keep = np.flatnonzero(self.reachable())
        index = np.full(self.n_states, -1, dtype=np.int64)
        index[keep] = np.arange(keep.size)
        table = index[self._transitions[keep]]
        block = self._rejecting[keep].astype(np.int64)
        count = np.unique(block).size
        while True:
            signature = np.column_stack([block, block[table]])
            _, block = np.unique(signature, axis=0, return_inverse=True)
            block = block.reshape(-1)
            if block.max() + 1 == count:
                break
            count = int(block.max()) + 1
        # one representative per block, then renumber breadth-first from the initial block
        rep = np.zeros(count, dtype=np.int64)
        rep[block[::-1]] = np.arange(keep.size)[::-1]
        quotient = block[table[rep]]
        bad = self._rejecting[keep][rep]
        start = int(block[index[self._initial]])
        order = [start]
        number = {start: 0}
        for b in order:
            for c in quotient[b]:
                if int(c) not in number:
                    number[int(c)] = len(order)
                    order.append(int(c))
        renumber = np.array([number[b] for b in range(count)], dtype=np.int64)
        new_table = np.empty_like(quotient)
        new_table[renumber] = renumber[quotient]
        new_bad = np.empty_like(bad)
        new_bad[renumber] = bad
        return SafetyAutomaton(self._atoms, new_table, new_bad, 0, self._formula)

    # ------------------------------------------------------------------ value semantics

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, SafetyAutomaton):
            return NotImplemented
        return (
            self._atoms == other._atoms
            and self._initial == other._initial
            and np.array_equal(self._transitions, other._transitions)
            and np.array_equal(self._rejecting, other._rejecting)
        )

    def __hash__(self) -> int:
        return hash((self._atoms, self._initial, self._transitions.tobytes(), self._rejecting.tobytes()))

    def __repr__(self) -> str:
        about = f", formula={self._formula!r}" if self._formula is not None else ""
        return (
            f"SafetyAutomaton(atoms={self._atoms!r}, n_states={self.n_states}, initial={self._initial}, "
            f"rejecting={np.flatnonzero(self._rejecting).tolist()}{about})"
        )
