"""The shielded view's parts for a memory controller: its default shield, and the budget in the learner's observation.

``ShieldedEnv(arena, risk_budget=p)`` fills the shield seat with
:class:`MemoryFallback` unless a shield is given: a_safe over the game's
memory, the fallback shield's rule (``shieldgame.agents.FallbackShield``
does the same over a memory controller; this one lives here because the
view, in ``shieldgame``, cannot import the players' layer).

``observe_budget=True`` appends the remaining risk budget b to the
learner's observation (:class:`BudgetObservation`):

* ``"index"`` (tabular learners): the observation becomes
  ``MultiDiscrete([S, (T + 1,) bins])``, its last entry the bin of b among
  ``bins`` equal bins of [0, p] (p the episode's budget), ``min(bins - 1,
  floor(bins * b / p))``, so the last bin also holds every b >= p (a
  budget can grow along a lucky branch); p = 0 has one bin;
* ``"onehot"``, ``"rowcol"``: a ``Box`` one wider, its last entry min(b, 1).
"""

from __future__ import annotations

import time
from typing import Any, Mapping

import numpy as np
from gymnasium import spaces

from shieldgame.arenas.base import integer

__all__ = ["MemoryFallback", "BudgetObservation", "DEFAULT_BUDGET_BINS"]

#: how many bins of [0, p] a tabular learner sees the budget in, unless told otherwise
DEFAULT_BUDGET_BINS = 10


class MemoryFallback:
    """The fallback shield over a memory controller: the proposal if allowed with the game's memory, else the safest."""

    #: act_on takes the game's memory as a fourth argument (the view's one-call cycle passes it)
    takes_memory = True

    def __init__(self, controller: Any) -> None:
        self.controller = controller
        self.last_diagnostics: dict[str, Any] = {}

    def reset(self, *, seed: int | None = None) -> None:
        """Nothing to reset: the memory is the game's."""

    def act(self, observation: Mapping[str, Any]) -> int:
        try:
            state, proposed, t = (int(v) for v in np.asarray(observation["observation"]).reshape(-1))
            memory = self.controller.memory_of(observation["memory"])
        except (KeyError, TypeError, ValueError):
            raise ValueError(
                f"a memory shield's observation is {{'observation': [state, proposed, t], 'memory': ..., ...}}, "
                f"got {observation!r}"
            ) from None
        return self.act_on(state, proposed, t, memory)

    def act_on(self, state: int, proposed: int, t: int, memory: Any) -> int:
        """a_safe(state, proposed, t, memory)."""
        start = time.perf_counter()
        applied = self.controller.a_safe(state, proposed, t, memory)
        reason = "safe" if applied == proposed else "replaced: over the budget"
        self.last_diagnostics = {"reason": reason, "planned": False, "seconds": time.perf_counter() - start}
        return applied

    def observe(self, outcome: Any) -> None:
        """Nothing to learn: the game advances the memory."""

    def __repr__(self) -> str:
        return f"MemoryFallback({self.controller!r})"


class BudgetObservation:
    """The view's encoding with the remaining risk budget appended (module docstring)."""

    def __init__(self, encoding: Any, budget: float, bins: Any = DEFAULT_BUDGET_BINS) -> None:
        self.encoding = encoding
        self.budget = float(budget)
        self.bins = integer(bins, "budget_bins", minimum=1, maximum=2**31 - 1) if budget > 0 else 1
        base = encoding.space
        if isinstance(base, spaces.Discrete):
            self.space = spaces.MultiDiscrete([int(base.n), self.bins])
        elif isinstance(base, spaces.MultiDiscrete):
            self.space = spaces.MultiDiscrete(list(base.nvec) + [self.bins])
        else:
            width = base.shape[0] + 1
            self.space = spaces.Box(0.0, 1.0, shape=(width,), dtype=np.float32)

    def bin_of(self, risk: float) -> int:
        """The bin of a remaining budget ``risk`` (0 when the episode's budget is 0)."""
        if self.budget <= 0.0:
            return 0
        return min(self.bins - 1, int(self.bins * risk / self.budget))

    def encode(self, state: int, t: int, risk: float) -> np.ndarray:
        """The observation of (state, t) with the remaining budget ``risk``."""
        inner = self.encoding.encode(state, t)
        if isinstance(self.space, spaces.MultiDiscrete):
            return np.append(np.asarray(inner, dtype=np.int64).reshape(-1), np.int64(self.bin_of(risk)))
        return np.append(inner, np.float32(min(risk, 1.0))).astype(np.float32)
