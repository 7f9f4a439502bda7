"""What the shields and the game need of a safety controller.

Two controllers implement it: the exact :class:`shieldgame.SafetyController`
(C_t(s), every possible successor kept safe forever) and the
:class:`shieldgame.ProbabilisticController` (allowed_t(s), actions that keep
the world free of hazards for H steps with probability at least δ). The
game's shield mask is ``allowed_table(t)[s]``; the fallback and predictive
shields read "safe" as "allowed": a_safe replaces a proposal outside the mask
by the fallback, and the N-step verified-safe check follows every possible
successor (F) of the policy, requiring each visited (state, action) to be
allowed.

``exact`` tells the two apart where the meaning differs: under an exact
controller an allowed action can never lead to a hazard, under a
probabilistic one it can (with probability at most 1 - δ per decision).
"""

from __future__ import annotations

from typing import Any, Callable, Protocol, Union, runtime_checkable

import numpy as np

from shieldgame.model import SafetyModel

__all__ = ["Controller", "is_controller"]

Policy = Union[np.ndarray, Callable[[int], int]]


@runtime_checkable
class Controller(Protocol):
    """A safety controller as the shields and the game use it.

    Attributes:
        model: the safety-relevant model Σ (F, Enab_F, hazard transitions).
        n_states, n_actions: the sizes of Σ.
        horizon: T, the time from which the tables no longer change (queries at
            t >= T read layer T).
        exact: True when an allowed action is surely safe (C_t), False when it
            is safe with a probability (allowed_t).
    """

    model: SafetyModel
    n_states: int
    n_actions: int
    horizon: int
    exact: bool

    def domain(self, t: int) -> np.ndarray:
        """bool (S,): the states where some action is allowed at time t."""
        ...

    def in_domain(self, state: int, t: int) -> bool: ...

    def check_start(self, state: int, t: int = 0) -> None:
        """Raise :class:`shieldgame.PreconditionError` where the controller has nothing to allow."""
        ...

    def allowed(self, state: int, t: int) -> np.ndarray:
        """bool (A,): the allowed actions at (state, t)."""
        ...

    def allowed_table(self, t: int) -> np.ndarray:
        """bool (S, A), read-only: the allowed actions of every state at time t."""
        ...

    def action_values(self, t: int = 0) -> np.ndarray:
        """float64 (S, A), read-only: the value of each action at time t (1.0 = surely safe)."""
        ...

    def unmet_states(self, t: int = 0) -> np.ndarray:
        """bool (S,), read-only: states where no action met the threshold and the safest is allowed instead."""
        ...

    def a_safe(self, state: int, action: int, t: int) -> int:
        """``action`` if allowed at (state, t), else the fallback action."""
        ...

    def fallback_action(self, state: int, t: int) -> int: ...

    def safe_action_table(self, t: int) -> np.ndarray:
        """int64 (S, A): a_safe for every pair at time t, -1 outside the domain."""
        ...

    def is_verified_safe(self, policy: Policy, state: int, t: int, horizon: int) -> bool: ...

    def is_verified_safe_greedy(self, values: np.ndarray, state: int, proposed: int, t: int, horizon: int) -> bool: ...


def is_controller(value: Any) -> bool:
    """Whether ``value`` implements :class:`Controller` (every attribute and method is there)."""
    return isinstance(value, Controller)
