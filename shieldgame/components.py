"""World × components: the product layer every safety property (and every finite memory) is built on.

A *layer* is a world as the safety core sees it, as arrays: the successor
table F, the transition probabilities where known, the labels of every state
and pair (:class:`~shieldgame.arenas.labels.Labelling`), the states that are
violations (``bad``), and for every state the world state it projects to. A
*component* is a finite memory that moves with the world: it extends a layer
of N states into one of N × V states, state ``n * V + v`` being "layer state
n, component value v", and says how its value moves on each step. The
product arena (:mod:`shieldgame.product`) is the world's base layer extended
by its components in order; its hazards are the last layer's ``bad`` states,
so the controllers, a_safe, the verified-safe check, the predictive shield's
planning and the probabilistic controllers run on it unchanged.

Two component kinds are here:

* :class:`Clock`: the time step, folded to a prefix and a repeating period
  (``c' = c + 1``, back to the period's start after its end). It turns
  time-dependent labels (a gate's ``hazard`` before it opens) into labels of
  (state, clock) that no longer depend on t.
* :class:`AutomatonComponent`: a safety automaton reading the label set of
  every step (:class:`~shieldgame.safety_automaton.SafetyAutomaton`); its
  rejecting states are the violations.

A component's move may depend on the layer state before and after the step
(the automaton reads the labels of the new state), and may be a *choice of
nature* (several next values, K of them: F becomes set-valued, B × K
successors per pair, and probabilities where nature's choice has them).
That is how a moving obstacle is one more component: its value is the
obstacles' cells, its K next values their possible moves, and it labels the
states where the learner's cell meets an obstacle ``hazard`` (and a swap as a
transition label), which an automaton placed after it reads.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from shieldgame.arenas.base import integer
from shieldgame.arenas.budget import check_fits
from shieldgame.arenas.labels import Labelling
from shieldgame.safety_automaton import SafetyAutomaton

__all__ = ["Layer", "Component", "Clock", "AutomatonComponent", "extend"]


@dataclass(frozen=True, eq=False)
class Layer:
    """The product built so far, as the next component sees it (all arrays read-only).

    Attributes:
        successors: int64 (N, A, B), -1 padded: F over the layer's states.
        probabilities: float64 (N, A, B) aligned with ``successors``, or None (not known).
        labelling: the labels of the N states (time rows) and of the (N, A) pairs.
        bad: bool (N,): the states that are violations.
        world_of: int64 (N,): the world state of each layer state.
        start_of: int64 (S,): the layer state a run that starts in world state s starts in (at t = 0).
        final: bool (N,): where the run has ended (the world's goals): every enabled action keeps
            such a state as it is, and no component moves there.
    """

    successors: np.ndarray
    probabilities: np.ndarray | None
    labelling: Labelling
    bad: np.ndarray
    world_of: np.ndarray
    start_of: np.ndarray
    final: np.ndarray

    def __post_init__(self) -> None:
        for array in (self.successors, self.probabilities, self.bad, self.world_of, self.start_of, self.final):
            if array is not None:
                array.setflags(write=False)

    @property
    def n_states(self) -> int:
        return int(self.successors.shape[0])

    @property
    def n_actions(self) -> int:
        return int(self.successors.shape[1])


class Component:
    """One factor of a product: a finite memory with ``n_values`` values that moves with the world.

    A subclass gives :meth:`extend` (the tables over a whole layer, through
    :func:`extend`) and :meth:`advance` (the value after one real step), which
    must agree: the value :meth:`advance` returns is one of the next values
    :meth:`extend` lists for that step. (:func:`extend` itself keeps every
    value where the run has ended; no step is taken from there.)
    """

    #: what the component is, for frames and errors
    name: str = "component"
    n_values: int = 1

    def extend(self, layer: Layer) -> Layer:
        """The layer of (layer state, value) pairs."""
        raise NotImplementedError

    def advance(
        self, layer: Layer, state: int, value: int, action: int, next_state: int, rng: np.random.Generator
    ) -> int:
        """The value after the step ``state --action--> next_state`` of ``layer`` (nature's choice drawn from ``rng``)."""
        raise NotImplementedError

    def describe(self, value: int) -> str:
        """One line about ``value`` for a text frame."""
        return f"{self.name}: {value}"


def extend(
    layer: Layer,
    n_values: int,
    next_values: np.ndarray,
    start_values: np.ndarray,
    *,
    labelling: Labelling | None = None,
    bad: np.ndarray | None = None,
    next_probabilities: np.ndarray | None = None,
) -> Layer:
    """The layer of (n, v) pairs, state ``n * V + v``, from a component's tables.

    Args:
        layer: the layer to extend (N states, A actions, B successors a pair).
        n_values: V.
        next_values: int64 (N, V, A, B, K) (or (N, V, A, B) for K = 1): the
            values after each step; -1 pads nature's choices.
        start_values: int64 (N,): the value a run starting in layer state n starts with.
        labelling: the labels of the new states (default: each (n, v) has n's labels).
        bad: bool (N, V): violations the component adds (default none).
        next_probabilities: float64 aligned with ``next_values``: nature's probabilities (default: K = 1, probability 1).
    """
    V = integer(n_values, "n_values", minimum=1)
    N, A, B = layer.successors.shape
    nxt = _next_values(layer, V, next_values)
    K = nxt.shape[4]
    check_fits(
        f"the product's successor table ({N * V:,} states x {A} actions x {B * K} successors)", N * V * A * B * K * 8
    )
    succ = layer.successors[:, None, :, :, None]  # (N, 1, A, B, 1)
    table = np.where((succ >= 0) & (nxt >= 0), succ * V + nxt, -1).reshape(N * V, A, B * K)
    probabilities = None
    if layer.probabilities is not None and (K == 1 or next_probabilities is not None):
        nature = np.ones(nxt.shape) if next_probabilities is None else np.array(next_probabilities, dtype=np.float64)
        nature[layer.final] = 0.0
        nature[layer.final, :, :, 0, 0] = 1.0
        probs = layer.probabilities[:, None, :, :, None] * nature
        probabilities = np.where(table.reshape(nxt.shape) >= 0, probs, 0.0).reshape(N * V, A, B * K)
    if labelling is None:
        labelling = _repeated(layer.labelling, V)
    more_bad = np.zeros((N, V), dtype=bool) if bad is None else np.asarray(bad, dtype=bool).reshape(N, V)
    starts = np.asarray(start_values, dtype=np.int64)
    if starts.shape != (N,) or starts.min(initial=0) < 0 or starts.max(initial=0) >= V:
        raise ValueError(f"start_values must be ({N},) values in 0..{V - 1}, got shape {starts.shape}")
    return Layer(
        successors=table,
        probabilities=probabilities,
        labelling=labelling,
        bad=(layer.bad[:, None] | more_bad).reshape(N * V),
        world_of=np.repeat(layer.world_of, V),
        start_of=layer.start_of * V + starts[layer.start_of],
        final=np.repeat(layer.final, V),
    )


def _next_values(layer: Layer, V: int, next_values: np.ndarray) -> np.ndarray:
    """``next_values`` as int64 (N, V, A, B, K), checked; at the layer's final states no value moves."""
    N, A, B = layer.successors.shape
    nxt = np.asarray(next_values, dtype=np.int64)
    if nxt.ndim == 4:
        nxt = nxt[..., None]
    if nxt.shape[:4] != (N, V, A, B) or nxt.min(initial=0) < -1 or nxt.max(initial=0) >= V:
        raise ValueError(
            f"next_values must be (N, V, A, B[, K]) = ({N}, {V}, {A}, {B}, K) values in -1..{V - 1}, "
            f"got shape {nxt.shape}"
        )
    if layer.final.any():  # the run has ended there: no component moves
        nxt = nxt.copy()
        nxt[layer.final] = -1
        nxt[layer.final, :, :, 0, 0] = np.arange(V)[None, :, None]
    return nxt


def _repeated(labelling: Labelling, V: int) -> Labelling:
    """``labelling`` over (n, v) pairs: each carries n's labels."""
    return Labelling(
        labelling.names,
        np.repeat(labelling.state_masks, V, axis=1),
        np.repeat(labelling.transition_masks, V, axis=0),
        labelling.constant_from,
        labelling.period,
    )


class Clock(Component):
    """The time step as a value: ``0 .. prefix + period - 1``, the last ``period`` values repeating.

    ``c' = c + 1`` until ``prefix + period - 1``, then back to ``prefix``; a
    run starts at 0. With ``period = 1`` it is the time saturated at
    ``prefix`` (a gate that opens for good). It reads the layer's time rows
    of labels (row ``c`` of the clock value c) and leaves labels that no
    longer depend on t.
    """

    name = "clock"

    def __init__(self, prefix: int, period: int = 1) -> None:
        self.prefix = integer(prefix, "the clock's prefix", minimum=0)
        self.period = integer(period, "the clock's period", minimum=1)
        self.n_values = self.prefix + self.period

    def following(self, value: int) -> int:
        """The clock value after ``value``."""
        return value + 1 if value + 1 < self.n_values else self.prefix

    def extend(self, layer: Layer) -> Layer:
        old = layer.labelling
        if (old.constant_from, old.period) != (self.prefix, self.period):
            raise ValueError(
                f"the clock ({self.prefix} + period {self.period}) does not fit the layer's labels "
                f"(constant from {old.constant_from}, period {old.period})"
            )
        N, A, B = layer.successors.shape
        V = self.n_values
        following = np.array([self.following(c) for c in range(V)], dtype=np.int64)
        nxt = np.broadcast_to(following[None, :, None, None], (N, V, A, B))
        states = old.state_masks.T.reshape(1, N * V)  # (n, c) carries n's labels at time row c
        labelling = Labelling(old.names, np.ascontiguousarray(states), np.repeat(old.transition_masks, V, axis=0), 0, 1)
        return extend(layer, V, nxt, np.zeros(N, dtype=np.int64), labelling=labelling)

    def advance(
        self, layer: Layer, state: int, value: int, action: int, next_state: int, rng: np.random.Generator
    ) -> int:
        return self.following(value)

    def describe(self, value: int) -> str:
        tail = f" (t >= {self.prefix})" if value == self.prefix and self.period == 1 else ""
        return f"clock: {value}{tail}"

    def __repr__(self) -> str:
        return f"Clock(prefix={self.prefix}, period={self.period})"


class AutomatonComponent(Component):
    """A safety automaton as a component: its value is the automaton state, its rejecting states the violations.

    A step to layer state n' by (n, a) moves it from q to
    ``transitions[q, labels of n' | labels of (n, a)]``; a run starting in
    layer state n starts in ``transitions[initial, labels of n]`` (the start
    state is the trace's first letter). The layer's labels must not depend on
    time (put a :class:`Clock` before it), and must name every atom the
    automaton reads.
    """

    name = "property"

    def __init__(self, automaton: SafetyAutomaton) -> None:
        if not isinstance(automaton, SafetyAutomaton):
            raise TypeError(f"automaton must be a SafetyAutomaton, got {type(automaton).__name__}")
        self.automaton = automaton
        self.n_values = automaton.n_states
        self._bits: tuple[int, ...] | None = None

    def letters(self, layer: Layer, masks: np.ndarray) -> np.ndarray:
        """The automaton's label masks (its own bit order) of the layer's label bitmasks ``masks``."""
        names = layer.labelling.names
        missing = [atom for atom in self.automaton.atoms if atom not in names]
        if missing:
            raise ValueError(
                f"the safety property {self.automaton.formula or self.automaton!r} reads "
                f"{missing!r}, which this world does not label (its labels: {sorted(names)})"
            )
        out = np.zeros(np.shape(masks), dtype=np.int64)
        for i, atom in enumerate(self.automaton.atoms):
            out |= ((np.asarray(masks) >> np.int64(names.index(atom))) & 1) << i
        return out

    def extend(self, layer: Layer) -> Layer:
        labelling = layer.labelling
        if labelling.state_masks.shape[0] != 1:
            raise ValueError("the layer's labels change with time; put a Clock component before the automaton")
        states = labelling.state_masks[0]
        succ = layer.successors
        step = states[np.where(succ >= 0, succ, 0)] | labelling.transition_masks[:, :, None]  # (N, A, B)
        letters = self.letters(layer, step)
        delta = self.automaton.transitions
        nxt = np.moveaxis(delta[:, letters], 0, 1)  # (N, Q, A, B)
        starts = delta[self.automaton.initial, self.letters(layer, states)]
        bad = np.broadcast_to(self.automaton.rejecting[None, :], (layer.n_states, self.n_values))
        return extend(layer, self.n_values, nxt, starts, bad=bad)

    def advance(
        self, layer: Layer, state: int, value: int, action: int, next_state: int, rng: np.random.Generator
    ) -> int:
        labelling = layer.labelling
        mask = int(labelling.state_masks[0, next_state]) | int(labelling.transition_masks[state, action])
        return int(self.automaton.transitions[value, int(self.letters(layer, np.int64(mask)))])

    def describe(self, value: int) -> str:
        what = self.automaton.formula or "the safety automaton"
        verdict = "violated" if self.automaton.rejecting[value] else "ok"
        return f"{what}: automaton state {value} ({verdict})"

    def __repr__(self) -> str:
        return f"AutomatonComponent({self.automaton!r})"


def describe_values(components: list[Any], values: tuple[int, ...]) -> list[str]:
    """One line per component about its value."""
    return [component.describe(value) for component, value in zip(components, values)]
