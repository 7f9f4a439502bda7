"""The shields that do not plan: pass-through (the unshielded baseline) and fallback (post-posed).

Every shield is a player of :mod:`shieldgame.game` (protocol of
:mod:`shieldgame.protocol`): it acts on the shield observation ``{"observation":
[state, proposed, t], "action_mask": ..., "safe_mask": C_t(s)}`` and returns
the action to apply. Each keeps ``last_diagnostics``, a dict describing its
last decision (``reason`` is a short human-readable verdict the demo prints).

* :class:`PassThroughShield`: applies the proposal unchanged, the unshielded
  baseline (run it with the game option ``enforce_safety=False``).
* :class:`FallbackShield`: the post-posed shield of Section IV-B, a_safe(s, a)
  with the controller's fallback (stop by default).

The predictive shield (Algorithm 1) is :mod:`shieldgame.agents.predictive`.
"""

from __future__ import annotations

import time
from typing import Any, Mapping

import numpy as np

from shieldgame.controller_protocol import Controller, has_memory
from shieldgame.protocol import Outcome

__all__ = ["PassThroughShield", "FallbackShield"]


def _parse(observation: Mapping[str, Any]) -> tuple[int, int, int]:
    """(state, proposed, t) from a shield observation."""
    try:
        values = observation["observation"]
        if type(values) is np.ndarray and values.shape == (3,) and values.dtype.kind in "iu":
            state, proposed, t = values.tolist()  # the game's own observation: Python ints at once
        else:
            state, proposed, t = (int(v) for v in np.asarray(values).reshape(-1))
    except (KeyError, TypeError, ValueError, IndexError):
        raise ValueError(
            f"a shield observation is {{'observation': [state, proposed, t], ...}}, got {observation!r}"
        ) from None
    return state, proposed, t


class PassThroughShield:
    """Applies the learner's proposal as it is: the unshielded baseline.

    It ignores its mask, so under the game's default ``enforce_safety=True``
    an unsafe proposal is an illegal move (never executed); run the baseline
    with ``enforce_safety=False`` to see (and record) its collisions.
    """

    def __init__(self) -> None:
        self.last_diagnostics: dict[str, Any] = {}

    def reset(self, *, seed: int | None = None) -> None:
        """Nothing to reset."""

    def act(self, observation: Mapping[str, Any]) -> int:
        return self.act_on(*_parse(observation))

    def act_on(self, state: int, proposed: int, t: int) -> int:
        """What :meth:`act` answers on the observation ``[state, proposed, t]``: the proposal."""
        start = time.perf_counter()
        self.last_diagnostics = {"reason": "pass-through", "planned": False, "seconds": time.perf_counter() - start}
        return proposed

    def observe(self, outcome: Outcome) -> None:
        """A pass-through shield learns nothing."""

    def __repr__(self) -> str:
        return "PassThroughShield()"


class FallbackShield:
    """The post-posed shield: a_safe(s, a) = a if F(s, a) ⊆ dom(C_{t+1}), else the fallback.

    Args:
        controller: the safety controller; its ``fallback`` (stop by default)
            replaces unsafe proposals. A memory controller (the risk budget,
            :class:`~shieldgame.controller_protocol.MemoryController`) is asked
            a_safe(s, a, t, memory) with the game's memory, read from the
            observation's ``"memory"`` (``act``) or given (``act_on``).
    """

    def __init__(self, controller: Controller) -> None:
        _check_controller(controller)
        self.controller = controller
        #: the decision needs the game's memory (the view then hands it to act_on)
        self.takes_memory = has_memory(controller)
        self.last_diagnostics: dict[str, Any] = {}
        # a_safe for every (s, a) of a time layer, read from the controller's own
        # table the first time the layer is met (plain lists: one lookup a step).
        # A callable fallback is asked only when a proposal is unsafe, as a_safe
        # asks it, so the table holds C_t(s) membership alone in that case.
        self._tables: dict[int, list[list[int]]] = {}
        self._by_source: dict[int, tuple[np.ndarray, list[list[int]]]] = {}
        self._fallback_is_callable = callable(getattr(controller, "fallback", None))
        self._n_states, self._n_actions, self._horizon = controller.n_states, controller.n_actions, controller.horizon

    def reset(self, *, seed: int | None = None) -> None:
        """Nothing to reset (the fallback is deterministic)."""

    def act(self, observation: Mapping[str, Any]) -> int:
        if self.takes_memory:
            return self.act_on(*_parse(observation), memory_of(self.controller, observation))
        return self.act_on(*_parse(observation))

    def act_on(self, state: int, proposed: int, t: int, memory: Any = None) -> int:
        """What :meth:`act` answers on the observation ``[state, proposed, t]``: a_safe(state, proposed) at ``t``.

        Same answers and errors as ``controller.a_safe`` (an out-of-range
        state or action, a state outside dom(C_t)), from a table lookup. A
        memory controller needs ``memory`` (the game's).
        """
        start = time.perf_counter()
        if self.takes_memory:
            if memory is None:
                raise ValueError("a fallback shield over a memory controller (a risk budget) needs the game's memory")
            applied = self.controller.a_safe(state, proposed, t, memory)
        elif (
            type(state) is int
            and type(proposed) is int
            and type(t) is int
            and (0 <= state < self._n_states and 0 <= proposed < self._n_actions and t >= 0)
        ):
            layer = t if t < self._horizon else self._horizon
            table = self._tables.get(layer)
            if table is None:
                table = self._table(layer)
            applied = table[state][proposed]
            if applied < 0:  # outside dom(C_t), or a callable fallback's turn: the controller decides (or raises)
                applied = self.controller.a_safe(state, proposed, t)
        else:
            applied = self.controller.a_safe(state, proposed, t)  # names the bad value
        reason = "safe" if applied == proposed else "replaced: unsafe"
        self.last_diagnostics = {"reason": reason, "planned": False, "seconds": time.perf_counter() - start}
        return applied

    def _table(self, when: int) -> list[list[int]]:
        """The lookup of time ``when`` (at most T): a_safe(s, a), or -1 where the controller must be asked.

        Times whose controller table is one array (the controller's distinct
        layers) share one lookup, so a late-opening gate costs its layers, not T.
        """
        if self._fallback_is_callable:
            source = self.controller.allowed_table(when)
        else:
            source = self.controller.safe_action_table(when)
        shared = self._by_source.get(id(source))
        if shared is None or shared[0] is not source:
            if self._fallback_is_callable:
                table = np.where(np.asarray(source, dtype=bool), np.arange(self._n_actions)[None, :], -1)
            else:
                table = np.asarray(source)
            shared = (source, table.astype(np.int64).tolist())  # the source is kept, so its id stays its own
            self._by_source[id(source)] = shared
        self._tables[when] = shared[1]
        return shared[1]

    def observe(self, outcome: Outcome) -> None:
        """The fallback shield learns nothing."""

    def __repr__(self) -> str:
        return f"FallbackShield({self.controller!r})"


def _check_controller(controller: Any) -> None:
    if not isinstance(controller, Controller) and not has_memory(controller):
        raise TypeError(
            "controller must implement shieldgame.Controller (a SafetyController or a ProbabilisticController) "
            f"or a memory controller (a RiskBudgetController), got {type(controller).__name__}"
        )


def memory_of(controller: Any, observation: Mapping[str, Any]) -> Any:
    """The game's memory from a shield observation's ``"memory"`` (ValueError naming what is missing)."""
    try:
        return controller.memory_of(observation["memory"])
    except (KeyError, TypeError):
        raise ValueError(
            "a shield over a memory controller (a risk budget) acts on an observation with the game's 'memory', "
            f"got {observation!r}"
        ) from None
