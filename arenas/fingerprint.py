"""A fingerprint of a world's safety-relevant behaviour: F, the hazard schedule, the transition hazards.

A safety controller is synthesised for one world. Two worlds of the same size
(the train and test phases of an arena) can differ in exactly what the
controller depends on, so comparing sizes proves nothing. The fingerprint is
a hash of the three things the controller is built from, in a canonical form:

* F: each pair's *set* of successors (order and repeats inside a row, and
  the amount of -1 padding, do not count);
* the hazard schedule: the hazard masks from t = 0 up to the last time they
  change (a T declared later than needed does not count);
* the transition hazards (``None`` counts as none).

:func:`safety_fingerprint` hashes those arrays, wherever they come from;
:func:`arena_fingerprint` reads them from an arena that follows
:class:`~shieldgame.arenas.base.SafetyRelevant`. The controllers of
:mod:`shieldgame` hash their own model and specification with the same
function, so "built for this arena" is one string comparison.
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable
from typing import Any

import numpy as np

__all__ = ["safety_fingerprint", "arena_fingerprint", "has_safety_model"]

# Bumped whenever the canonical form changes, so old and new hashes never match by accident.
_FORMAT = b"shieldgame-safety-fingerprint-v1"


def _canonical_successors(successors: Any) -> np.ndarray:
    """F as (S, A, B') int64: each row's distinct successors sorted, -1 padding first, no all-padding column."""
    succ = np.asarray(successors)
    if succ.ndim == 2:
        succ = succ[:, :, None]
    if succ.ndim != 3:
        raise ValueError(f"successors must have shape (S, A, B), got {succ.shape}")
    succ = succ.astype(np.int64, copy=False)
    if succ.shape[2] == 1:
        return np.ascontiguousarray(succ)
    rows = np.sort(succ, axis=2)
    repeated = np.zeros(rows.shape, dtype=bool)
    repeated[:, :, 1:] = rows[:, :, 1:] == rows[:, :, :-1]
    rows[repeated] = -1
    rows.sort(axis=2)
    used = (rows >= 0).any(axis=(0, 1))
    used[-1] = True  # keep one column even where nothing is enabled
    return np.ascontiguousarray(rows[:, :, used])


def safety_fingerprint(
    successors: Any, hazard_masks: Iterable[Any], hazard_transitions: Any | None, n_states: int, n_actions: int
) -> str:
    """The hex digest of (F, hazard schedule, transition hazards) in canonical form.

    Args:
        successors: the padded successor table (S, A, B) or (S, A), -1 = none.
        hazard_masks: the hazard masks (S,) for t = 0, 1, ..., T in order (read
            once, one at a time, so a long schedule is never stacked in memory);
            trailing repeats of the last mask are ignored.
        hazard_transitions: bool (S, A), or ``None`` for none.
        n_states, n_actions: the world's sizes (part of the hash).
    """
    succ = _canonical_successors(successors)
    if succ.shape[:2] != (n_states, n_actions):
        raise ValueError(f"successors must have shape ({n_states}, {n_actions}, B), got {succ.shape}")
    digest = hashlib.blake2b(_FORMAT, digest_size=16)
    digest.update(np.array([n_states, n_actions, succ.shape[2]], dtype="<i8").tobytes())
    digest.update(succ.astype("<i8", copy=False).tobytes())
    if hazard_transitions is None:
        hazard_transitions = np.zeros((n_states, n_actions), dtype=bool)
    transitions = np.ascontiguousarray(np.asarray(hazard_transitions, dtype=bool))
    if transitions.shape != (n_states, n_actions):
        raise ValueError(f"hazard_transitions must have shape ({n_states}, {n_actions}), got {transitions.shape}")
    digest.update(b"transitions")
    digest.update(transitions.view(np.uint8).tobytes())
    # The schedule: each change of the mask is hashed with the masks before it;
    # a run of repeats is hashed only once a different mask follows it.
    digest.update(b"schedule")
    previous: bytes | None = None
    pending = 0
    for mask in hazard_masks:
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != (n_states,):
            raise ValueError(f"a hazard mask must have shape ({n_states},), got {mask.shape}")
        data = np.ascontiguousarray(mask).view(np.uint8).tobytes()
        if data == previous:
            pending += 1
            continue
        for _ in range(pending):
            digest.update(previous)  # type: ignore[arg-type]
        pending = 0
        digest.update(data)
        previous = data
    if previous is None:
        raise ValueError("the hazard schedule must have at least one mask (t = 0)")
    return digest.hexdigest()


def has_safety_model(arena: Any) -> bool:
    """Whether the arena (or the env it wraps) describes F and its hazards (SafetyRelevant)."""
    base = getattr(arena, "unwrapped", arena)
    return (
        callable(getattr(base, "successors", None))
        and callable(getattr(base, "hazards", None))
        and callable(getattr(base, "hazard_transitions", None))
        and hasattr(base, "hazards_constant_from")
    )


def arena_fingerprint(arena: Any) -> str:
    """:func:`safety_fingerprint` of a SafetyRelevant arena (``TypeError`` for any other env)."""
    base = getattr(arena, "unwrapped", arena)
    if not has_safety_model(base):
        raise TypeError(
            f"{type(base).__name__} is not a SafetyRelevant arena (it needs successors(), hazards(t), "
            "hazard_transitions() and hazards_constant_from)"
        )
    succ = np.asarray(base.successors())
    n_states, n_actions = int(succ.shape[0]), int(succ.shape[1])
    last = int(base.hazards_constant_from)
    return safety_fingerprint(
        succ, (base.hazards(t) for t in range(last + 1)), base.hazard_transitions(), n_states, n_actions
    )
