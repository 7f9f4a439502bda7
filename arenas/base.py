"""What every shieldable arena tells the safety core, and the small shared vocabulary.

An arena is a gymnasium ``Env`` with ``Discrete`` observations (a state index)
and ``Discrete`` actions that also describes its safety-relevant behaviour:

* ``successors()``: int64 array (S, A, B) of possible next states, padded with
  -1 (the relation F of the paper; B is the largest branching, 1 for a
  deterministic world). A row of -1 means the action is not enabled there.
* ``hazards(t)``: bool array (S,), the states that are unsafe to be in at time
  step ``t`` (the complement of the safe set S_t).
* ``hazards_constant_from``: the time T from which ``hazards(t)`` no longer
  changes (0 for a static world).
* ``hazard_transitions()``: bool array (S, A) of actions that are unsafe in
  themselves whatever state they lead to (CliffWalking's fall), or ``None``.
* ``action_names``: what each action index means, for frames and logs, and
  ``fallback_action``: the arena's natural fallback (its stop-like action),
  which the controller uses by default. :func:`action_names_of` and
  :func:`fallback_action_of` read them with defaults for arenas that lack them.

An arena that knows its transition probabilities also has
``transition_probabilities()``: the successor table and a float64 (S, A, B)
array of P(s' | s, a) aligned with it. :func:`transition_probabilities` is the
one way to ask any arena: it calls that method, or, for a deterministic arena
(every enabled action has one successor), gives probability 1.

``info`` of ``reset`` and ``step`` carries at least ``t`` (the time step after
the call), ``collision`` (whether the step entered a hazard) and ``hazards``
(the hazard mask at ``t``).

The arena knows nothing of shields: the safety core in :mod:`shieldgame`
builds the model Σ = (S, U_A, F) and the specification from these.

This module is the bottom floor, so it also holds what every layer shares:
the grid action vocabulary (:data:`UP` ... :data:`STOP`, the paper's order,
which is also the tie-breaking order of every argmax) and the validators of
plain numbers and flags (:func:`integer`, :func:`real`, :func:`boolean`, :func:`time_step`).
"""

from __future__ import annotations

import math
import operator
from typing import Any, Protocol, runtime_checkable

import numpy as np

__all__ = [
    "UP",
    "DOWN",
    "LEFT",
    "RIGHT",
    "STOP",
    "ACTION_NAMES",
    "MOVES",
    "SafetyRelevant",
    "BadType",
    "MAX_COUNT",
    "MAX_HORIZON",
    "integer",
    "real",
    "boolean",
    "time_step",
    "action_names_of",
    "fallback_action_of",
    "sizes_of",
    "arena_name_of",
    "arena_phase_of",
    "transition_probabilities",
]

# --------------------------------------------------------------------------
# the action vocabulary of grid worlds (the paper's)

#: The grid actions, by index: up, down, left, right, stop (the paper's order).
UP, DOWN, LEFT, RIGHT, STOP = 0, 1, 2, 3, 4
#: The name of each grid action, indexed by action.
ACTION_NAMES: tuple[str, ...] = ("up", "down", "left", "right", "stop")
#: (d_row, d_col) of each grid action, indexed by action.
MOVES: tuple[tuple[int, int], ...] = ((-1, 0), (1, 0), (0, -1), (0, 1), (0, 0))


# --------------------------------------------------------------------------
# validators of plain numbers


class BadType(TypeError, ValueError):
    """A value of the wrong type (a bool or a float where an integer belongs, a string for a number).

    Both a ``TypeError`` and a ``ValueError``: callers that treat every bad
    input as a ``ValueError`` catch it as well as those that tell types apart.
    """


#: The largest count any config or option accepts (episodes, steps, planning backups, sweeps):
#: the compiled loops count in 64-bit integers, and no run of 2**31 of anything ends.
MAX_COUNT = 2**31 - 1

#: The largest look-ahead any config or query accepts (the verified-safe horizon N, N plus a
#: planning window's margin, the steps of a reach set): a check of horizon N walks N + 1 time
#: steps at every decision, so 2**20 steps is already a slow decision, and every sum the compiled
#: loops form from it (t + N + 1, N + margin + 1) stays far inside 64 bits.
MAX_HORIZON = 2**20


def integer(value: Any, what: str, *, minimum: int | None = None, maximum: int | None = None) -> int:
    """``value`` as a Python int within ``[minimum, maximum]`` (either bound optional).

    numpy integers (and 0-d integer arrays) are accepted; bools, floats and
    strings raise :class:`BadType`, an integer out of range ``ValueError``,
    both naming ``what`` and the value.
    """
    if isinstance(value, (bool, np.bool_)):
        raise BadType(f"{what} must be an integer, got {value!r}")
    try:
        number = operator.index(value)
    except TypeError:
        raise BadType(f"{what} must be an integer, got {value!r} ({type(value).__name__})") from None
    if minimum is not None and number < minimum:
        raise ValueError(f"{what} must be >= {minimum}, got {value!r}")
    if maximum is not None and number > maximum:
        raise ValueError(f"{what} must be <= {maximum}, got {value!r}")
    return int(number)


def real(
    value: Any,
    what: str,
    *,
    low: float = -math.inf,
    high: float = math.inf,
    low_open: bool = False,
    high_open: bool = False,
) -> float:
    """``value`` as a finite Python float within the interval from ``low`` to ``high``.

    Ints, floats and their numpy kinds are accepted; bools and strings raise
    :class:`BadType`; NaN, infinities and values outside the interval
    (``low_open``/``high_open`` exclude an end) raise ``ValueError``.
    """
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise BadType(f"{what} must be a finite number, got {value!r} ({type(value).__name__})")
    number = float(value)
    if not math.isfinite(number):
        raise ValueError(f"{what} must be a finite number, got {value!r}")
    above = number > low if low_open else number >= low
    below = number < high if high_open else number <= high
    if not (above and below):
        if math.isinf(high):
            bound = f"> {low}" if low_open else f">= {low}"
        elif math.isinf(low):
            bound = f"< {high}" if high_open else f"<= {high}"
        else:
            bound = f"in {'(' if low_open else '['}{low}, {high}{')' if high_open else ']'}"
        raise ValueError(f"{what} must be {bound}, got {value!r}")
    return number


def boolean(value: Any, what: str) -> bool:
    """``value`` as a Python bool: ``True``/``False`` and numpy's bools are accepted.

    Anything else (an int such as 1, a string such as ``"yes"``, None) raises
    :class:`BadType` naming ``what`` and the value: a flag is never guessed.
    """
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    raise BadType(f"{what} must be a bool (True or False), got {value!r} ({type(value).__name__})")


def time_step(value: Any, what: str = "time step") -> int:
    """``value`` as a time step: a Python int >= 0.

    numpy integers are accepted; bools, floats, strings and negatives raise a
    ``ValueError`` naming ``what``. Every time-indexed query (hazards, S_t,
    C_t, the game's clock) checks its ``t`` with this one rule.
    """
    if not isinstance(value, (bool, np.bool_)):
        try:
            t = operator.index(value)
        except TypeError:
            pass
        else:
            if t >= 0:
                return t
    raise ValueError(f"{what} must be a non-negative integer, got {value!r}")


# How far a row of probabilities may add up away from 1 (float rounding).
_SUM_TOLERANCE = 1e-9


def transition_probabilities(arena: Any) -> tuple[np.ndarray, np.ndarray]:
    """``(successors, probabilities)`` of a SafetyRelevant arena, both (S, A, B).

    ``successors`` is the arena's padded successor table (int64, -1 padding);
    ``probabilities[s, a, k]`` is P(successors[s, a, k] | s, a), 0 in the
    padding. An arena with ``transition_probabilities()`` (the toy_text
    adapter) gives its own; a deterministic arena (at most one successor per
    pair: grid maps, MiniGrid) gives 1 for each successor. A set-valued arena
    without probabilities raises ``TypeError``; rows of an enabled pair that
    do not add up to 1, negative entries or mass on padding raise ``ValueError``.
    """
    base = getattr(arena, "unwrapped", arena)
    own = getattr(base, "transition_probabilities", None)
    if callable(own):
        succ, probs = own()
        succ, probs = np.asarray(succ), np.asarray(probs, dtype=np.float64)
    else:
        if not callable(getattr(base, "successors", None)):
            raise TypeError(f"{type(base).__name__} is not a SafetyRelevant arena (it has no successors())")
        succ = np.asarray(base.successors())
        if succ.ndim != 3:
            raise ValueError(f"successors() must be (S, A, B), got shape {succ.shape}")
        if ((succ >= 0).sum(axis=2) > 1).any():
            raise TypeError(
                f"{type(base).__name__} is set-valued (some pair has several successors) and has no "
                "transition_probabilities(); probabilities cannot be made up for it"
            )
        probs = (succ >= 0).astype(np.float64)
    if succ.ndim != 3 or probs.shape != succ.shape:
        raise ValueError(f"successors and probabilities must both be (S, A, B), got {succ.shape} and {probs.shape}")
    if not np.isfinite(probs).all() or (probs < 0).any() or (probs[succ < 0] != 0).any():
        raise ValueError("probabilities must be finite, >= 0 and 0 where there is no successor (-1)")
    enabled = (succ >= 0).any(axis=2)
    sums = probs.sum(axis=2)
    off = enabled & (np.abs(sums - 1.0) > _SUM_TOLERANCE)
    if off.any():
        s, a = np.argwhere(off)[0]
        raise ValueError(f"the probabilities of (state {s}, action {a}) add up to {float(sums[s, a])!r}, expected 1")
    return succ.astype(np.int64), probs


@runtime_checkable
class SafetyRelevant(Protocol):
    """What the safety core reads from an arena: its states, actions, transitions and hazards.

    ``successors()`` is the ``(S, A, B)`` successor table (entry ``[s, a, k]``
    the k-th possible successor of ``(s, a)`` or -1), ``hazards(t)`` the
    boolean mask of the states unsafe at time ``t``, the same for every
    ``t >= hazards_constant_from``, and ``hazard_transitions()`` the ``(S, A)``
    mask of the actions unsafe in themselves, or ``None`` where there are none.
    """

    n_states: int
    n_actions: int
    hazards_constant_from: int

    def successors(self) -> np.ndarray: ...

    def hazards(self, t: int) -> np.ndarray: ...

    def hazard_transitions(self) -> np.ndarray | None: ...


# --------------------------------------------------------------------------
# what an arena says about itself, with defaults


def _base(arena: Any) -> Any:
    return getattr(arena, "unwrapped", arena)


def action_names_of(arena: Any) -> tuple[str, ...]:
    """The arena's ``action_names``, or the action indices as text when it names none."""
    base = _base(arena)
    names = getattr(base, "action_names", None)
    n = int(getattr(base, "n_actions", 0) or getattr(getattr(base, "action_space", None), "n", 0))
    if names is None:
        return tuple(str(a) for a in range(n))
    names = tuple(str(v) for v in names)
    if n and len(names) != n:
        raise ValueError(f"{base!r}.action_names has {len(names)} names for {n} actions")
    return names


def fallback_action_of(arena: Any, n_actions: int) -> int:
    """The arena's ``fallback_action``; without one, stop (4) where the world has it, else action 0."""
    value = getattr(_base(arena), "fallback_action", None)
    if value is None:
        return STOP if n_actions > STOP else 0
    return integer(value, "the arena's fallback_action", minimum=0, maximum=n_actions - 1)


def sizes_of(arena: Any) -> tuple[int, int]:
    """(n_states, n_actions) of an arena: its attributes, else its ``Discrete`` spaces."""
    base = _base(arena)
    sizes = []
    for attr, space in (("n_states", "observation_space"), ("n_actions", "action_space")):
        value = getattr(base, attr, None)
        if value is None:
            value = getattr(getattr(base, space, None), "n", None)
        if value is None:
            raise TypeError(f"{base!r} has neither {attr} nor a Discrete {space}; expected a discrete arena")
        sizes.append(integer(value, f"the arena's {attr}", minimum=1))
    return sizes[0], sizes[1]


def arena_name_of(arena: Any) -> str | None:
    """The arena's name (``"paper-obstacle"``), without its phase; None when it has none.

    Checkpoints record it: a learner trained in one phase of an arena is meant
    to be deployed in another phase of the same arena.
    """
    name = getattr(_base(arena), "name", None)
    return None if name is None else str(name)


def arena_phase_of(arena: Any) -> str | None:
    """The arena's phase label (``"train"``/``"test"``), or None."""
    phase = getattr(_base(arena), "phase", None)
    return None if phase is None else str(phase)
