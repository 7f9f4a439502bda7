"""The labels of a world: which atomic propositions hold in each state (and on each transition).

A safety property (``G φ`` over labels, :mod:`shieldgame.ltl`) reads one label
set per step. A world's labels come from three places, merged by
:func:`labelling_of`:

* ``hazard``, always: the arena's ``hazards(t)`` on states and its
  ``hazard_transitions()`` on (state, action) pairs. Today's meaning of safe,
  "never a hazard", is the property ``G !hazard`` over this one label.
* the arena's own labels, where it has them: ``state_labels(t)`` returning
  ``{name: bool (S,) mask}`` (grid maps: their legend's ``goal``, ``start``,
  ``gate`` and the letters a map declares with ``@labels``; toy_text:
  ``hole``, ``goal``; MiniGrid: ``lava``, ``goal``, ``door``) and
  ``transition_labels()`` returning ``{name: bool (S, A) mask}``. An arena
  whose labels change with time says from when they no longer do as
  ``labels_constant_from`` (default: its ``hazards_constant_from``); one
  whose hazards repeat says its period as ``hazards_period`` (a timed map).
* the user's ``labels=``: a function ``labels(state, t=None) -> set[str]``
  (or ``labels(state)`` for labels that do not change with time), or a
  mapping ``{name: states}`` whose values are a collection of state indices,
  a bool (S,) mask (a state label) or a bool (S, A) mask (a transition label).
  A name the user labels anywhere is the user's: it replaces the arena's
  label of that name (``hazard`` included); every other arena label stays.
  A function's labels must stop changing by the time the world's do, unless
  it is declared periodic: ``PeriodicLabels(labels, period, prefix=0)``
  promises ``labels(s, t + period) == labels(s, t)`` for every ``t >= prefix``,
  and the labels then repeat for ever (a product folds time into a
  :class:`~shieldgame.components.Clock` of prefix + period values).

The result is a :class:`Labelling`: the label names and, per time step, one
int64 bitmask per state (bit ``i`` set iff ``names[i]`` holds), constant from
``constant_from`` on, optionally periodic after it (``period``), plus one
bitmask per (state, action) for the transition labels, which do not change
with time. A step to ``s'`` by ``(s, a)`` at time ``t`` reads the label set
``state labels of s' at t | transition labels of (s, a)``; the start state's
labels at t = 0 are the first letter of the trace.
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from shieldgame.arenas.base import integer, sizes_of, time_step

__all__ = ["HAZARD", "MAX_LABELS", "MAX_PERIOD", "Labelling", "PeriodicLabels", "labelling_of", "UserLabels"]

#: The label every world has: the states and transitions that are hazards today.
HAZARD = "hazard"
#: The most label names a world carries (one bit each of an int64 mask).
MAX_LABELS = 62
#: How far past the declared constant time a labels function is checked for being constant.
_TAIL_CHECK = 8
#: The longest period (and prefix) of :class:`PeriodicLabels`: a product carries prefix + period clock values.
MAX_PERIOD = 4096


@dataclass(frozen=True)
class PeriodicLabels:
    """A labels function ``labels(state, t) -> set[str]`` that repeats with ``period`` from ``prefix`` on.

    The promise, checked over ``prefix .. prefix + 2 * period + 8``:
    ``labels(s, t + period) == labels(s, t)`` for every state s and every
    ``t >= prefix``. The labels are then known at every time step, so an
    episode of any length reads them (``labels(s, t)`` is called for ``t <
    max(prefix, T) + period`` only, T the time the world's own labels stop
    changing); without the declaration, a function's labels must stop
    changing by T.

    Args:
        labels: a function of (state, t) returning the label names that hold.
        period: the period, 1 .. MAX_PERIOD.
        prefix: the time from which the labels repeat, 0 .. MAX_PERIOD.
    """

    labels: Callable[..., Iterable[str]]
    period: int
    prefix: int = 0

    def __post_init__(self) -> None:
        if not callable(self.labels) or not _takes_time(self.labels):
            raise TypeError(f"PeriodicLabels needs a function labels(state, t), got {self.labels!r}")
        object.__setattr__(self, "period", integer(self.period, "the labels' period", minimum=1, maximum=MAX_PERIOD))
        object.__setattr__(self, "prefix", integer(self.prefix, "the labels' prefix", minimum=0, maximum=MAX_PERIOD))


#: What ``labels=`` accepts: a function of (state, t) or of state, its periodic declaration, or {name: states or a mask}.
UserLabels = Callable[..., Iterable[str]] | PeriodicLabels | Mapping[str, Any]


@dataclass(frozen=True, eq=False)
class Labelling:
    """The labels of every state over time and of every (state, action) pair, as bitmasks.

    Attributes:
        names: the label names; bit ``i`` of a mask is ``names[i]``.
        state_masks: read-only int64 (R, S): the labels of each state in row
            :meth:`row` of the time step (R = ``constant_from + period``).
        transition_masks: read-only int64 (S, A): the labels of each pair.
        constant_from: T: from T on the rows repeat with ``period``.
        period: the length of the repeating tail (1: constant from T).
    """

    names: tuple[str, ...]
    state_masks: np.ndarray
    transition_masks: np.ndarray
    constant_from: int = 0
    period: int = 1

    def __post_init__(self) -> None:
        if len(self.names) > MAX_LABELS:
            raise ValueError(f"a world carries at most {MAX_LABELS} label names, got {len(self.names)}")
        rows = self.constant_from + self.period
        if self.state_masks.ndim != 2 or self.state_masks.shape[0] != rows:
            raise ValueError(
                f"state_masks must have {rows} rows (constant_from + period), got {self.state_masks.shape}"
            )
        for array in (self.state_masks, self.transition_masks):
            array.setflags(write=False)

    @property
    def n_states(self) -> int:
        return int(self.state_masks.shape[1])

    @property
    def n_actions(self) -> int:
        return int(self.transition_masks.shape[1])

    @property
    def time_dependent(self) -> bool:
        """Whether some state's labels differ between two time steps."""
        return bool((self.state_masks != self.state_masks[:1]).any())

    def row(self, t: int) -> int:
        """The row of ``state_masks`` that time step ``t`` reads."""
        t = time_step(t)
        if t < self.constant_from + self.period:
            return t
        return self.constant_from + (t - self.constant_from) % self.period

    def bit(self, name: str) -> int:
        """The bitmask of label ``name`` (ValueError naming the known labels if it is not one)."""
        if name not in self.names:
            raise ValueError(f"unknown label {name!r}; this world's labels are {sorted(self.names)}")
        return 1 << self.names.index(name)

    def masks_at(self, t: int) -> np.ndarray:
        """int64 (S,): each state's label bitmask at time ``t`` (read-only)."""
        return self.state_masks[self.row(t)]

    def mask(self, name: str, t: int = 0) -> np.ndarray:
        """bool (S,): the states labelled ``name`` at time ``t``."""
        return (self.masks_at(t) & self.bit(name)) != 0

    def labels(self, state: int, t: int = 0) -> frozenset[str]:
        """The label set of ``state`` at time ``t``."""
        s = integer(state, "state", minimum=0, maximum=self.n_states - 1)
        return self._names_of(int(self.masks_at(t)[s]))

    def transition(self, state: int, action: int) -> frozenset[str]:
        """The label set of the pair (``state``, ``action``)."""
        s = integer(state, "state", minimum=0, maximum=self.n_states - 1)
        a = integer(action, "action", minimum=0, maximum=self.n_actions - 1)
        return self._names_of(int(self.transition_masks[s, a]))

    def step_labels(self, state: int, action: int, next_state: int, t: int) -> frozenset[str]:
        """The label set a step from ``state`` by ``action`` to ``next_state``, arriving at time ``t``, reads."""
        return self.labels(next_state, t) | self.transition(state, action)

    def restricted(self, names: Iterable[str]) -> "Labelling":
        """The labels among ``names`` only (in this labelling's order); one time row where they do not change."""
        wanted = set(names)
        keep = [i for i, name in enumerate(self.names) if name in wanted]
        states = np.zeros_like(self.state_masks)
        pairs = np.zeros_like(self.transition_masks)
        for j, i in enumerate(keep):
            states |= ((self.state_masks >> i) & 1) << j
            pairs |= ((self.transition_masks >> i) & 1) << j
        names_kept = tuple(self.names[i] for i in keep)
        prefix, period = _fold(states, self.constant_from, self.period)
        return Labelling(names_kept, states[: prefix + period].copy(), pairs, prefix, period)

    def _names_of(self, mask: int) -> frozenset[str]:
        return frozenset(name for i, name in enumerate(self.names) if mask >> i & 1)

    def __repr__(self) -> str:
        return (
            f"Labelling(names={list(self.names)}, states={self.n_states}, T={self.constant_from}, period={self.period})"
        )


# ---------------------------------------------------------------------- building one


def labelling_of(arena: Any, labels: UserLabels | None = None) -> Labelling:
    """The labels of ``arena`` (``hazard``, its own) merged with the user's ``labels`` (see the module docstring)."""
    base = getattr(arena, "unwrapped", arena)
    n_states, n_actions = sizes_of(base)
    if not callable(getattr(base, "hazards", None)) or not hasattr(base, "hazards_constant_from"):
        raise TypeError(
            f"{type(base).__name__} is not a SafetyRelevant arena (it needs hazards(t) and "
            "hazards_constant_from); labels are read from one"
        )
    horizon = time_step(base.hazards_constant_from, "the arena's hazards_constant_from")
    horizon = max(
        horizon, time_step(getattr(base, "labels_constant_from", horizon), "the arena's labels_constant_from")
    )
    user_states, user_pairs, user_names, (prefix, period) = _user_labels(labels, n_states, n_actions, horizon)
    # Hazards that repeat (a map's timed hazards): the rows run over a whole common period of both schedules.
    period = math.lcm(period, integer(getattr(base, "hazards_period", 1), "the arena's hazards_period", minimum=1))
    state_rows: list[dict[str, np.ndarray]] = []
    own = getattr(base, "state_labels", None)
    for t in range(prefix + period):
        row = {HAZARD: _state_mask(base.hazards(t), n_states, f"hazards({t})")}
        if callable(own):
            for name, mask in dict(own(t)).items():
                if name != HAZARD:
                    row[_name(name)] = _state_mask(mask, n_states, f"state_labels({t})[{name!r}]")
        row = {name: mask for name, mask in row.items() if name not in user_names}  # the user's names are theirs
        row.update(user_states(t))
        state_rows.append(row)
    pairs = {HAZARD: _pair_mask(base.hazard_transitions(), n_states, n_actions, "hazard_transitions()")}
    own_pairs = getattr(base, "transition_labels", None)
    if callable(own_pairs):
        for name, mask in dict(own_pairs()).items():
            if name != HAZARD:
                pairs[_name(name)] = _pair_mask(mask, n_states, n_actions, f"transition_labels()[{name!r}]")
    pairs = {name: mask for name, mask in pairs.items() if name not in user_names}
    pairs.update(user_pairs)
    return _pack(state_rows, pairs, n_states, n_actions, period)


def _fold(states: np.ndarray, prefix: int, period: int) -> tuple[int, int]:
    """The shortest (prefix, period) that rows ``states`` (repeating with ``period`` from ``prefix``) repeat with.

    The smallest divisor of the period the tail repeats with, then the
    earliest time from which it does.
    """
    tail = states[prefix : prefix + period]
    period = next(d for d in range(1, period + 1) if period % d == 0 and np.array_equal(tail, np.roll(tail, d, 0)))
    while prefix > 0 and np.array_equal(states[prefix - 1], states[prefix - 1 + period]):
        prefix -= 1
    return prefix, period


def _pack(
    state_rows: list[dict[str, np.ndarray]], pairs: dict[str, np.ndarray], n_states: int, n_actions: int, period: int
) -> Labelling:
    """The merged masks as a :class:`Labelling`: names in first-seen order, ``hazard`` first.

    ``state_rows`` are the times 0 .. R + period - 1, repeating with ``period`` from R on.
    """
    names: list[str] = []
    for row in (*state_rows, pairs):
        names.extend(name for name in row if name not in names)
    if len(names) > MAX_LABELS:
        raise ValueError(f"the world carries {len(names)} label names; at most {MAX_LABELS} are supported")
    bit = {name: np.int64(1) << np.int64(i) for i, name in enumerate(names)}
    states = np.zeros((len(state_rows), n_states), dtype=np.int64)
    for t, row in enumerate(state_rows):
        for name, mask in row.items():
            states[t, mask] |= bit[name]
    transitions = np.zeros((n_states, n_actions), dtype=np.int64)
    for name, mask in pairs.items():
        transitions[mask] |= bit[name]
    prefix, period = _fold(states, len(state_rows) - period, period)
    return Labelling(tuple(names), states[: prefix + period].copy(), transitions, prefix, period)


def _name(name: Any) -> str:
    if not isinstance(name, str) or not name:
        raise ValueError(f"a label name must be a non-empty string, got {name!r}")
    return name


def _state_mask(mask: Any, n_states: int, what: str) -> np.ndarray:
    array = np.asarray(mask)
    if array.shape != (n_states,) or array.dtype != bool:
        raise ValueError(f"{what} must be a bool mask of shape ({n_states},), got {array.dtype} {array.shape}")
    return array


def _pair_mask(mask: Any, n_states: int, n_actions: int, what: str) -> np.ndarray:
    if mask is None:
        return np.zeros((n_states, n_actions), dtype=bool)
    array = np.asarray(mask)
    if array.shape != (n_states, n_actions) or array.dtype != bool:
        raise ValueError(
            f"{what} must be a bool mask of shape ({n_states}, {n_actions}), got {array.dtype} {array.shape}"
        )
    return array


# ---------------------------------------------------------------------- the user's labels


_Tables = tuple[Callable[[int], dict[str, np.ndarray]], dict[str, np.ndarray], frozenset[str]]


def _user_labels(
    labels: UserLabels | None, n_states: int, n_actions: int, horizon: int
) -> tuple[Callable[[int], dict[str, np.ndarray]], dict[str, np.ndarray], frozenset[str], tuple[int, int]]:
    """(t -> {name: state mask}, {name: pair mask}, every name they define, (R, period)) of the user's ``labels``.

    The labels of every time repeat with ``period`` from R on (R >= ``horizon``, the world's T).
    """
    if labels is None:
        return (lambda t: {}), {}, frozenset(), (horizon, 1)
    if isinstance(labels, Mapping):
        return *_mapping_labels(labels, n_states, n_actions), (horizon, 1)
    if isinstance(labels, PeriodicLabels):
        start = max(horizon, labels.prefix)
        return *_function_labels(labels.labels, n_states, start, labels.period, labels.prefix), (start, labels.period)
    if callable(labels):
        return *_function_labels(labels, n_states, horizon), (horizon, 1)
    raise TypeError(
        f"labels must be a function labels(state, t=None) -> set of names, PeriodicLabels, or a mapping "
        f"{{name: states}}, got {labels!r} ({type(labels).__name__})"
    )


def _mapping_labels(labels: Mapping[str, Any], n_states: int, n_actions: int) -> _Tables:
    states: dict[str, np.ndarray] = {}
    pairs: dict[str, np.ndarray] = {}
    for name, value in labels.items():
        name = _name(name)
        array = np.asarray(value) if not isinstance(value, (set, frozenset)) else np.array(sorted(value))
        if array.dtype == bool and array.shape == (n_states, n_actions) and array.ndim == 2:
            pairs[name] = array
        elif array.dtype == bool:
            states[name] = _state_mask(array, n_states, f"labels[{name!r}]")
        else:
            mask = np.zeros(n_states, dtype=bool)
            for s in np.atleast_1d(array).tolist():
                mask[integer(s, f"a state of labels[{name!r}]", minimum=0, maximum=n_states - 1)] = True
            states[name] = mask
    return (lambda t: dict(states)), pairs, frozenset(states) | frozenset(pairs)


def _function_labels(
    labels: Callable[..., Iterable[str]], n_states: int, start: int, period: int = 1, prefix: int | None = None
) -> _Tables:
    """The tables of a labels function whose labels repeat with ``period`` from ``start`` on (checked past it).

    ``prefix`` is the time the user declared the repetition from (None: a
    function not declared periodic, whose labels must stop changing by ``start``).
    """
    timed = _takes_time(labels)
    call = (lambda s, t: labels(s, t)) if timed else (lambda s, t: labels(s))
    times = range(start + 2 * period + _TAIL_CHECK) if timed else range(1)
    rows = [[_label_set(call(s, t), s, t) for s in range(n_states)] for t in times]
    for t in range((start if prefix is None else prefix) + period, len(rows)):
        if rows[t] != rows[t - period]:
            s = next(i for i in range(n_states) if rows[t][i] != rows[t - period][i])
            if prefix is None:
                raise ValueError(
                    f"labels({s}, {t}) differs from labels({s}, {start}): the user's labels must stop "
                    f"changing by the time the world's do (t = {start}), or be declared periodic (PeriodicLabels)"
                )
            raise ValueError(
                f"labels({s}, {t}) differs from labels({s}, {t - period}): the labels declared periodic "
                f"(period {period} from t = {prefix}) must repeat"
            )
    rows = rows[: start + period] if timed else rows
    names = sorted(set().union(*(set().union(*row) for row in rows)))
    masks = [{name: np.array([name in row[s] for s in range(n_states)], dtype=bool) for name in names} for row in rows]
    return _periodic_rows(masks, start, period), {}, frozenset(names)


def _periodic_rows(masks: list[dict[str, np.ndarray]], start: int, period: int) -> Callable[[int], dict]:
    """t -> the masks of time t: one row for all times, or the rows with a tail repeating with ``period`` from ``start``.

    A caller may read past the rows (a common period of the world's and the
    user's schedules can be longer than the user's own).
    """
    if len(masks) == 1:
        return lambda t: dict(masks[0])
    return lambda t: dict(masks[t if t < len(masks) else start + (t - start) % period])


def _takes_time(function: Callable[..., Any]) -> bool:
    """Whether ``function`` can be called as ``function(state, t)``."""
    try:
        inspect.signature(function).bind(0, 0)
    except TypeError:
        return False
    except ValueError:  # a builtin without a signature: call it with the time
        return True
    return True


def _label_set(value: Any, state: int, t: int) -> frozenset[str]:
    if isinstance(value, (str, bytes)) or not isinstance(value, Iterable):
        raise TypeError(f"labels({state}, {t}) must return a set of label names (not a string), got {value!r}")
    out = frozenset(value)
    for name in out:
        _name(name)
    return out
