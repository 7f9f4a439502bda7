"""What every shieldable arena tells the safety core.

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

``info`` of ``reset`` and ``step`` carries at least ``t`` (the time step after
the call), ``collision`` (whether the step entered a hazard) and ``hazards``
(the hazard mask at ``t``).

The arena knows nothing of shields: the safety core in :mod:`shieldgame`
builds the model Σ = (S, U_A, F) and the specification from these.
"""

from __future__ import annotations

import operator
from typing import Any, Protocol, runtime_checkable

import numpy as np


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


@runtime_checkable
class SafetyRelevant(Protocol):
    n_states: int
    n_actions: int
    hazards_constant_from: int

    def successors(self) -> np.ndarray: ...

    def hazards(self, t: int) -> np.ndarray: ...

    def hazard_transitions(self) -> np.ndarray | None: ...
