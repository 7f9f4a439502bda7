"""What the one-arena game adds for a memory controller, and its early refusal of worlds it cannot start in.

A :class:`shieldgame.controller_protocol.MemoryController` (the risk budget)
decides on (state, t, memory). The game keeps the memory
(``game.memory``): ``initial_memory`` at ``reset``, ``advance`` after every
executed move. Its tables keep their shape: a single layer whose row of
the *current* state is rewritten every cycle with ``allowed(state, t,
memory)`` and the actions' values, so every check the game makes on the
shield's move (the mask, the refusal of a move outside it, the step
record's ``verified_safe`` and ``value``) reads the memory's verdict
through the same lookups as a memoryless controller's, and a memoryless
game pays nothing for it.

:func:`check_some_start` is the construction-time refusal of an exact game
over a world where no known start state is in dom(C_0)
(:mod:`shieldgame.starts`); :func:`refused_start` the same message at a
``reset`` onto such a start.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from shieldgame.controller import PreconditionError
from shieldgame.starts import known_starts, unwinnable_message

__all__ = ["memory_tables", "refresh_row", "start_memory", "check_some_start", "refused_start", "build_risk_budget"]


def memory_tables(controller: Any) -> tuple[np.ndarray, np.ndarray, tuple[np.ndarray], tuple[np.ndarray]]:
    """(layer_of, allowed, values, unmet) shaped as :func:`shieldgame.controller.time_layers`'s, one writable layer."""
    n_states, n_actions = controller.n_states, controller.n_actions
    layer_of = np.zeros(controller.horizon + 1, dtype=np.int64)
    layer_of.setflags(write=False)
    return (
        layer_of,
        np.zeros((1, n_states, n_actions), dtype=np.int8),
        (np.zeros((n_states, n_actions), dtype=np.float64),),
        (np.zeros(n_states, dtype=bool),),
    )


def refresh_row(game: Any) -> None:
    """Write the memory's verdict on the game's current (state, t) into its single layer."""
    state, t, memory, controller = game.state_index, game.t, game.memory, game.controller
    game._safe[0, state] = controller.allowed(state, t, memory)
    game._values[0][state] = controller.action_values(state, t, memory)


def start_memory(game: Any, state: int, t: int) -> None:
    """At ``reset``: a memory controller's initial memory (it refuses a start it cannot afford); else the start check.

    An exact controller's refusal names the start and the other known starts
    without a sure strategy, with their least achievable risks
    (:func:`refused_start`); the δ-controller refuses only where nothing is enabled.
    """
    controller = game.controller
    if game._with_memory:
        game.memory = controller.initial_memory(state, t)
    elif game.enforce_safety and game._exact and not controller.in_domain(state, t):
        raise refused_start(controller, game._base, state, t)
    elif game.enforce_safety:
        controller.check_start(state, t)


def check_some_start(controller: Any, base: Any) -> None:
    """Raise :class:`~shieldgame.controller.PreconditionError` when the arena names its starts and none is in dom(C_0) of ``controller``."""
    starts = known_starts(base)
    if not starts or any(controller.in_domain(s, 0) for s in starts):
        return
    raise PreconditionError(unwinnable_message(controller, base, starts, 0))


def refused_start(controller: Any, base: Any, state: int, t: int) -> PreconditionError:
    """The error of a ``reset`` onto ``state`` outside dom(C_t): the state and the other known starts without a sure strategy."""
    starts = set(known_starts(base) or ())
    bad = sorted({s for s in starts if not controller.in_domain(s, t)} | {int(state)})
    return PreconditionError(unwinnable_message(controller, base, bad, t, reset=int(state)))


def build_risk_budget(arena: Any, controller: Any, risk_budget: Any) -> Any:
    """The game's controller for ``risk_budget=p``: the arena's :class:`~shieldgame.risk_budget.RiskBudgetController` (H = ∞)."""
    if controller is not None:
        raise ValueError("give controller or risk_budget, not both (a risk-budget controller is a controller)")
    from shieldgame.risk_budget import RiskBudgetController

    return RiskBudgetController.for_arena(arena, risk_budget)
