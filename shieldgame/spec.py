"""Safety specifications: a time-indexed sequence of safe sets S_t.

A specification must become constant from some time T on (a gate that opens
for good, a static world); the controller synthesis works backward from that
constant tail, so T is part of the specification, not a guess.

What a user says is safe is a property (``ltl=`` of the controllers, a
formula ``G φ`` or a safety automaton: docs/properties.md); a SafetySpec is
what a controller reads of it, the safe sets of the world it is built over.
:meth:`SafetySpec.from_arena` of a world is the property ``G !hazard``
computed directly (equal, state for state, to the product of the world with
``G !hazard``); of a product (:class:`shieldgame.ProductArena`) it is the
complement of the property's violations.
"""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np

from shieldgame.arenas.base import SafetyRelevant, time_step

# How far past the declared T a callable specification is checked for being
# constant. A callable cannot be proven constant; this catches the usual
# mistake (a T that is too small) without pretending to more.
_TAIL_CHECK = 8


class SafetySpec:
    """S_t for t = 0, 1, 2, ...: ``safe(t)`` is a boolean mask over the states.

    Args:
        safe_at: callable t -> bool mask (S,) of the safe states at time t.
        n_states: number of states.
        constant_from: T, the time from which ``safe_at(t) == safe_at(T)``.
    """

    def __init__(self, safe_at: Callable[[int], np.ndarray], n_states: int, constant_from: int = 0) -> None:
        if not isinstance(constant_from, (int, np.integer)) or constant_from < 0:
            raise ValueError(f"constant_from must be a non-negative integer time step, got {constant_from!r}")
        self.n_states = int(n_states)
        self.constant_from = int(constant_from)
        table = [self._mask(safe_at(t), t) for t in range(self.constant_from + 1)]
        tail = table[-1]
        for t in range(self.constant_from + 1, self.constant_from + 1 + _TAIL_CHECK):
            if not np.array_equal(self._mask(safe_at(t), t), tail):
                raise ValueError(
                    f"the safety specification is not constant from T={self.constant_from}: S_{t} differs from "
                    f"S_{self.constant_from}; pass the time from which it no longer changes"
                )
        self._table = np.stack(table)
        self._table.setflags(write=False)

    @classmethod
    def static(cls, safe: np.ndarray) -> "SafetySpec":
        """The same safe set at every time step."""
        safe = np.asarray(safe, dtype=bool)
        return cls(lambda t: safe, len(safe), 0)

    @classmethod
    def from_sequence(cls, masks: Sequence[np.ndarray]) -> "SafetySpec":
        """S_0, ..., S_T given explicitly; the last one holds forever after."""
        if len(masks) == 0:
            raise ValueError("from_sequence needs at least one safe set")
        masks = [np.asarray(m, dtype=bool) for m in masks]
        return cls(lambda t: masks[min(t, len(masks) - 1)], len(masks[0]), len(masks) - 1)

    @classmethod
    def from_arena(cls, arena: SafetyRelevant) -> "SafetySpec":
        """S_t = the complement of the arena's hazards at time t."""
        arena = getattr(arena, "unwrapped", arena)
        if not callable(getattr(arena, "hazards", None)) or not hasattr(arena, "hazards_constant_from"):
            raise TypeError(
                f"{type(arena).__name__} is not a SafetyRelevant arena (it needs hazards(t) and hazards_constant_from)"
            )
        period = getattr(arena, "hazards_period", 1)
        if period != 1:  # no constant tail: time has to be part of the state
            raise ValueError(
                f"the hazards of {arena!r} repeat with period {period} from t={arena.hazards_constant_from}; "
                "build the controller over the product of its states and its clock: pass ltl='G !hazard'"
            )
        return cls(lambda t: ~np.asarray(arena.hazards(t), dtype=bool), arena.n_states, arena.hazards_constant_from)

    def safe(self, t: int) -> np.ndarray:
        """S_t as a read-only boolean mask."""
        return self._table[min(time_step(t), self.constant_from)]

    def _mask(self, mask: np.ndarray, t: int) -> np.ndarray:
        mask = np.asarray(mask)
        if mask.shape != (self.n_states,):
            raise ValueError(f"safe set S_{t} must be a mask of shape ({self.n_states},), got shape {mask.shape}")
        if mask.dtype != bool:
            raise ValueError(f"safe set S_{t} must be boolean, got dtype {mask.dtype}")
        return mask.copy()
