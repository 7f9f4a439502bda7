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

:class:`MemoryController` is the protocol beside it for controllers whose
decision depends on the episode's history, not only on (state, t): the
risk-budget controller (:class:`shieldgame.risk_budget.RiskBudgetController`,
the remaining budget), and in the same way a product with a safety automaton
(the automaton's state). The game carries the memory: ``initial_memory`` at
``reset``, ``allowed(state, t, memory)`` for the shield's mask every cycle,
``advance`` after every executed move; the shield's observation carries it as
``memory_vector(memory)`` (a point of ``memory_space``). A memory is an
immutable value the controller defines (a tuple of numbers), so a product of
two memories is the tuple of both.
"""

from __future__ import annotations

from typing import Any, Callable, Protocol, Union, runtime_checkable

import numpy as np

from shieldgame.model import SafetyModel

__all__ = ["Controller", "is_controller", "MemoryController", "has_memory"]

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


@runtime_checkable
class MemoryController(Protocol):
    """A safety controller whose allowed actions depend on a memory the game carries along the episode.

    Attributes:
        model, n_states, n_actions, horizon, exact: as :class:`Controller`'s.
        memory_space: a ``gymnasium.spaces.Box``: where :meth:`memory_vector` puts a memory.
    """

    model: SafetyModel
    n_states: int
    n_actions: int
    horizon: int
    exact: bool
    memory_space: Any

    def initial_memory(self, state: int, t: int = 0) -> Any:
        """The memory an episode starts with at (state, t); :class:`shieldgame.PreconditionError` if none can."""
        ...

    def allowed(self, state: int, t: int, memory: Any) -> np.ndarray:
        """bool (A,): the allowed actions at (state, t) with this memory (some, wherever the memory came from the game)."""
        ...

    def action_values(self, state: int, t: int, memory: Any) -> np.ndarray:
        """float64 (A,): the value of each action at (state, t) with this memory (what the step record reports)."""
        ...

    def a_safe(self, state: int, action: int, t: int, memory: Any) -> int:
        """``action`` if allowed, else the fallback action."""
        ...

    def fallback_action(self, state: int, t: int, memory: Any) -> int: ...

    def advance(self, memory: Any, state: int, action: int, next_state: int, t: int) -> Any:
        """The memory after the allowed move (state, action) -> next_state at time t."""
        ...

    def memory_vector(self, memory: Any) -> np.ndarray:
        """The memory as a point of :attr:`memory_space` (exact: :meth:`memory_of` reads it back)."""
        ...

    def memory_of(self, vector: Any) -> Any: ...

    def memory_info(self, memory: Any) -> dict[str, Any]:
        """What the game's step record says about the memory (for example the remaining risk budget)."""
        ...


def has_memory(controller: Any) -> bool:
    """Whether ``controller`` carries a memory (it has :class:`MemoryController`'s ``initial_memory`` and ``advance``)."""
    return callable(getattr(controller, "initial_memory", None)) and callable(getattr(controller, "advance", None))
