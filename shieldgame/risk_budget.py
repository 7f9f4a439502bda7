"""The episode risk budget: P(the episode ever enters a hazard) <= p from the start, whatever the learner proposes.

The δ-controller (:mod:`shieldgame.probabilistic`) promises probability δ
from *each* decision on, and the risks of many decisions add up. This
controller carries the remaining budget along the episode instead, the
state-augmentation construction of Hamel-De le Court, Belardinelli and
Goodall, "Probabilistic Shielding for Safe Reinforcement Learning" (2025),
in its deterministic form (no grid on the budget, no mixing of two actions):

* The memory is (c, h): c the probability of staying out of hazards that the
  rest of the episode must still keep (the remaining risk budget is b = 1 - c,
  reported rounded up, :meth:`RiskBudgetController.risk`), h the transitions
  left (H finite) or -1 (H = ∞). It starts at c = 1 - p, rounded up.
* An action is allowed at (s, t, c, h) when it is enabled and its value
  q[h, t, s, a] >= c (:mod:`shieldgame.risk_values`), that is when its least
  achievable risk 1 - q fits the budget b. Wherever c <= w[h, t, s] (the
  budget is at least the state's least achievable risk) the safest action is
  allowed, so a feasible budget never runs out of actions.
* After (s, a) -> s' the slack q - c >= 0 is spread evenly over the
  non-hazard successors: c' = w[h-1, t+1, s'] - (q - c) / m, with m the
  non-hazard mass of (s, a), rounded so that c' lies in [0, w(s')] and
  Σ_{s' not a hazard} P(s') c' >= c exactly. A hazard successor ends the
  episode (c' = 0).

**The guarantee.** Let Y_k = c_k while the episode has met no hazard and
Y_k = 0 once it has. Every step keeps E[Y_{k+1} | past] >= Y_k (the sum
above), whatever allowed action was chosen, so P(no hazard in the first n
steps) >= E[Y_n] >= Y_0 >= 1 - p for every n; for H = ∞ the limit gives
P(the episode ever enters a hazard) <= p, for a finite H the same within the
first H transitions (after them every enabled action is allowed: the
promise is spent). It needs only the tables' consistency (q <= the exact
sum over the successors' w), not that they are tight: an H = ∞ iteration
that did not certify its gap is sound too, merely more cautious, and
``risk_gap`` says by how much at most. P is each float row divided by its
exact sum (:mod:`shieldgame.risk_values`: a row of thirds adds up to 1 - 2^-54).

An infeasible budget, p below the least achievable risk at every known start
state, is refused at construction (:class:`InfeasibleBudget`, a
:class:`shieldgame.PreconditionError`); with some feasible starts the
controller builds and ``initial_memory`` at an infeasible one raises the
same message.

It implements :class:`shieldgame.controller_protocol.MemoryController`: the
game carries the memory, asks ``allowed(state, t, memory)`` for the shield's
mask and ``advance`` after every move.
"""

from __future__ import annotations

import math
from fractions import Fraction
from typing import Any, Sequence

import numpy as np
from gymnasium import spaces

from shieldgame.arenas.base import SafetyRelevant, integer, real, time_step
from shieldgame.controller import PreconditionError, model_fingerprint
from shieldgame.model import SafetyModel
from shieldgame.probabilistic import _checked_parts, _probability_table, arena_parts
from shieldgame.risk_values import RiskTables, ceil_complement, risk_tables
from shieldgame.safety_values import DEFAULT_MAX_SWEEPS, DEFAULT_TOLERANCE, check_horizon, check_stopping_rule
from shieldgame.spec import SafetySpec
from shieldgame.starts import known_starts, shown

__all__ = ["RiskBudgetController", "InfeasibleBudget", "Memory"]

#: (c, h): the safety the rest of the episode must keep, and the transitions left (-1: H = ∞)
Memory = tuple


class InfeasibleBudget(PreconditionError):
    """A risk budget below the least achievable risk at the start (``least_risks``: start -> its least risk)."""

    def __init__(self, message: str, least_risks: dict[int, float]) -> None:
        super().__init__(message)
        self.least_risks = least_risks


def check_risk_budget(value: Any) -> float:
    """A risk budget p: a finite number in [0, 1] (ValueError or TypeError naming it)."""
    return real(value, "risk_budget", low=0.0, high=1.0)


def required_safety(p: float) -> float:
    """The smallest float c >= 1 - p, exactly (so c <= w exactly when p >= 1 - w)."""
    exact = Fraction(1) - Fraction(p)
    c = float(exact)
    return math.nextafter(c, math.inf) if Fraction(c) < exact else c


class RiskBudgetController:
    """P(the episode ever enters a hazard) <= ``risk_budget`` (module docstring); a memory controller.

    Args:
        model: the safety-relevant model Σ; its successor table is P's support.
        spec: the safe sets S_t (constant from T on).
        probabilities: float64 (S, A, B), P of each successor of ``model``.
        risk_budget: p in [0, 1], the episode's budget.
        horizon: ``math.inf`` (the default: every transition of the episode)
            or H in 1..MAX_VALUE_HORIZON (P(no hazard in the first H) >= 1 - p).
        goal: bool (S,), absorbing goal states (safe forever; default none).
        fallback: the action preferred among the safest ones (default: the first).
        starts: the start states the budget must be feasible at (at least one of
            them; default: none known, checked at ``initial_memory`` only).
        tolerance, max_sweeps: H = ∞'s interval iteration (it stops there
            without raising: its lower bound is used either way).

    Attributes beyond :class:`~shieldgame.controller_protocol.MemoryController`:
    ``risk_budget``, ``value_horizon`` (H), ``tables``
    (:class:`~shieldgame.risk_values.RiskTables`), ``risk_gap`` (H = ∞: how
    far the least risks may lie above the truth; 0.0 for a finite H),
    ``certified`` and ``starts``.
    """

    #: an allowed action can lead to a hazard (within the budget)
    exact = False

    def __init__(
        self,
        model: SafetyModel,
        spec: SafetySpec,
        probabilities: np.ndarray,
        *,
        risk_budget: float,
        horizon: int | float = math.inf,
        goal: np.ndarray | None = None,
        fallback: int | None = None,
        starts: Sequence[int] | None = None,
        tolerance: float = DEFAULT_TOLERANCE,
        max_sweeps: int = DEFAULT_MAX_SWEEPS,
    ) -> None:
        p = check_risk_budget(risk_budget)
        value_horizon = check_horizon(horizon)
        tolerance, max_sweeps = check_stopping_rule(tolerance, max_sweeps)
        goal, fallback, starts = _checked_parts(model, spec, goal, fallback, starts)
        probs = _checked_probabilities(model, probabilities)
        enabled = model.enabled_table
        self.model, self.spec = model, spec
        self.n_states, self.n_actions = model.n_states, model.n_actions
        self.horizon = spec.constant_from
        self.risk_budget = p
        self.value_horizon = value_horizon
        self.goal = goal
        self.fallback = fallback
        self.starts = starts
        self._hazards = np.stack([~spec.safe(t) for t in range(self.horizon + 1)])
        self._hazard_moves = model.hazard_transitions
        self._enabled = enabled
        self.tables: RiskTables = risk_tables(
            model.successors,
            probs,
            enabled & ~model.hazard_transitions,
            self._hazards,
            goal,
            value_horizon,
            tolerance,
            max_sweeps,
        )
        self.risk_gap = self.tables.gap
        self.certified = self.tables.certified
        self._finite = not math.isinf(value_horizon)
        self._h0 = int(value_horizon) if self._finite else -1
        self._c0 = required_safety(p)
        self._successors = model.successors
        self._planning_args = (probs, tolerance, max_sweeps)
        self._planning: Any = None
        self._successor_lists = model.successors.tolist()  # membership of one row per step: lists beat numpy
        self._q, self._wt, self._mass = self.tables.q, self.tables.w, self.tables.mass
        self._hazard_move_lists = model.hazard_transitions.tolist()
        self._fast: dict[int, tuple] = {}  # H = inf: a layer's tables as lists, made when first met
        self._safest = self._safest_actions()
        self.memory_space = spaces.Box(
            low=np.array([0.0, -1.0]), high=np.array([1.0, float(max(self._h0, 0))]), dtype=np.float64
        )
        if starts is not None and not any(self._c0 <= self._w(self._h0, 0, s) for s in starts):
            raise self._infeasible(starts, 0)

    @classmethod
    def for_arena(
        cls,
        arena: SafetyRelevant,
        risk_budget: float,
        horizon: int | float = math.inf,
        *,
        fallback: int | None = None,
        tolerance: float = DEFAULT_TOLERANCE,
        max_sweeps: int = DEFAULT_MAX_SWEEPS,
    ) -> "RiskBudgetController":
        """Σ, S_t and P from an arena, goals from its ``goal_mask``, the starts from its ``start_cells``."""
        check_risk_budget(risk_budget)
        check_horizon(horizon)
        check_stopping_rule(tolerance, max_sweeps)
        base, model, spec, probs, goal, fallback = arena_parts(arena, fallback)
        return cls(
            model,
            spec,
            probs,
            risk_budget=risk_budget,
            horizon=horizon,
            goal=goal,
            fallback=fallback,
            starts=known_starts(base),
            tolerance=tolerance,
            max_sweeps=max_sweeps,
        )

    @property
    def fingerprint(self) -> str:
        """The hash of F, the hazard schedule and the transition hazards (as the other controllers')."""
        cached = getattr(self, "_fingerprint", None)
        if cached is None:
            cached = self._fingerprint = model_fingerprint(self.model, self.spec)
        return cached

    # -- the tables -----------------------------------------------------------------
    def _layer(self, t: int) -> int:
        return t if t < self.horizon else self.horizon

    def _w(self, h: int, t: int, state: int) -> float:
        return self.tables.w.item(h if h > 0 else 0, self._layer(t), state)

    def _safest_actions(self) -> np.ndarray:
        """int64 (H + 1 or 1, T + 1, S): the enabled action of largest value (ties: ``fallback``, else the first)."""
        q = np.where(self._enabled, self.tables.q, -1.0)
        best = q.max(axis=-1, keepdims=True)
        safest = self._enabled & (q == best)
        out = np.argmax(safest, axis=-1)
        if self.fallback is not None:
            out = np.where(safest[..., self.fallback], self.fallback, out)
        return np.where(self._enabled.any(axis=1), out, -1)

    def _lists(self, layer: int) -> tuple[list, list, list, list, list]:
        """H = inf, one layer: q (-1 where not enabled), mass, the successors' w and hazards at arrival, the safest."""
        arrival = layer + 1 if layer < self.horizon else layer
        lists = (
            np.where(self._enabled, self._q[0, layer], -1.0).tolist(),
            self._mass[layer].tolist(),
            self._wt[0, arrival].tolist(),
            self._hazards[arrival].tolist(),
            self._safest[0, layer].tolist(),
        )
        self._fast[layer] = lists
        return lists

    def least_risk(self, state: int, t: int = 0, steps_left: int | None = None) -> float:
        """The least achievable risk from ``state`` at ``t`` (H finite: within ``steps_left``, default H), rounded up."""
        self.model._check_state(state)
        h = self._steps(steps_left)
        return float(ceil_complement(self._w(h, time_step(t), state)))

    def least_risks(self, t: int = 0, steps_left: int | None = None) -> np.ndarray:
        """float64 (S,): :meth:`least_risk` of every state."""
        h = self._steps(steps_left)
        return ceil_complement(self.tables.w[h if h > 0 else 0, self._layer(time_step(t))])

    def _steps(self, steps_left: int | None) -> int:
        if steps_left is None or not self._finite:
            return self._h0
        return integer(steps_left, "steps_left", minimum=0, maximum=self._h0)

    # -- the memory ---------------------------------------------------------------
    def initial_memory(self, state: int, t: int = 0) -> Memory:
        """(c, h) at the episode's start; :class:`InfeasibleBudget` where the budget is below the least risk."""
        self.model._check_state(state)
        t = time_step(t)
        if self._c0 > self._w(self._h0, t, state):
            raise self._infeasible(sorted(set(self.starts or ()) | {int(state)}), t)
        return (self._c0, self._h0)

    def check_start(self, state: int, t: int = 0) -> None:
        """Raise :class:`InfeasibleBudget` where an episode cannot start with this budget."""
        self.initial_memory(state, t)

    def _infeasible(self, starts: Sequence[int], t: int) -> InfeasibleBudget:
        risks = {int(s): float(ceil_complement(self._w(self._h0, t, int(s)))) for s in starts}
        bad = {s: r for s, r in risks.items() if r > self.risk_budget}
        within = "" if not self._finite else f" within the first {self._h0} transitions"
        listed = ", ".join(f"state {s}: {shown(r, True)}" for s, r in sorted(bad.items()))
        gap = "" if self.certified else f" (the H = inf iteration stopped with a gap of {self.risk_gap:.3g})"
        return InfeasibleBudget(
            f"risk budget {self.risk_budget:g} is below the least achievable risk of entering a hazard{within} "
            f"at t={t} from {listed}{gap}: no strategy keeps it that low there; a risk budget of at least "
            f"{shown(min(bad.values()), True)} would work there",
            risks,
        )

    def memory_vector(self, memory: Memory) -> np.ndarray:
        """The memory as a float64 vector of ``memory_space`` (exact: c is a float, h a small integer)."""
        return np.array(memory, dtype=np.float64)

    def memory_of(self, vector: Any) -> Memory:
        """:meth:`memory_vector` read back (a shield's observation carries it); ValueError if it is not one."""
        values = np.asarray(vector, dtype=np.float64).reshape(-1)
        if values.shape != (2,) or not self.memory_space.contains(values) or values[1] != int(values[1]):
            raise ValueError(f"a risk-budget memory is [c, steps_left] in {self.memory_space}, got {vector!r}")
        return (float(values[0]), int(values[1]))

    def risk(self, memory: Memory) -> float:
        """The remaining risk budget b = 1 - c, rounded up (never below the exact one)."""
        return _ceil_complement(memory[0])

    def memory_info(self, memory: Memory) -> dict[str, Any]:
        """What the game's step record says about the memory: the remaining budget, and the steps left (H finite)."""
        return {"risk_budget": self.risk(memory), "steps_left": memory[1] if self._finite else None}

    # -- decisions ----------------------------------------------------------------
    def action_values(self, state: int, t: int, memory: Memory) -> np.ndarray:
        """float64 (A,): each action's value q (its least achievable risk is 1 - q), a copy."""
        if type(t) is not int or t < 0:
            t = time_step(t)
        h = memory[1]
        return self._q[h if h > 0 else 0, t if t < self.horizon else self.horizon, state].copy()

    def allowed(self, state: int, t: int, memory: Memory) -> np.ndarray:
        """bool (A,): the enabled actions whose value reaches the required c (a copy)."""
        if type(state) is not int or not 0 <= state < self.n_states:
            self.model._check_state(state)
        if type(t) is not int or t < 0:
            t = time_step(t)
        c, h = memory
        return self._enabled[state] & (self._q[h if h > 0 else 0, t if t < self.horizon else self.horizon, state] >= c)

    def fallback_action(self, state: int, t: int, memory: Memory) -> int:
        """The safest enabled action at (state, t) (allowed whenever the budget is feasible there)."""
        h = memory[1]
        action = int(self._safest[h if h > 0 else 0, self._layer(time_step(t)), state])
        if action < 0:
            raise PreconditionError(f"state {state} has no enabled action at t={t}: nothing to allow there")
        return action

    def a_safe(self, state: int, action: int, t: int, memory: Memory) -> int:
        """``action`` if it is allowed at (state, t, memory), else the safest action."""
        if not (
            type(state) is int
            and type(action) is int
            and type(t) is int
            and 0 <= state < self.n_states
            and 0 <= action < self.n_actions
            and t >= 0
        ):  # plain ints in range skip the general checks
            self.model._check_state(state)
            self.model._check_action(action)
            t = time_step(t)
        c, h = memory
        layer = t if t < self.horizon else self.horizon
        if h < 0:  # H = inf: plain lists, one lookup a step
            lists = self._fast.get(layer) or self._lists(layer)
            if lists[0][state][action] >= c:
                return action
            safest = lists[4][state]
            return safest if safest >= 0 else self.fallback_action(state, t, memory)  # none enabled: it says so
        if self._q.item(h, layer, state, action) >= c and self._enabled.item(state, action):
            return action
        return self.fallback_action(state, t, memory)

    def advance(self, memory: Memory, state: int, action: int, next_state: int, t: int) -> Memory:
        """The memory after (state, action) -> next_state at time t (module docstring); the action must be allowed."""
        c, h = memory
        if h == 0:
            return memory  # the horizon is spent: nothing is required any more
        layer = t if t < self.horizon else self.horizon
        if h < 0:
            passed = self._advance_unbounded(c, state, action, next_state, layer)
            if passed is not None:
                return (passed, h)
        q = self._q.item(h if h > 0 else 0, layer, state, action)
        if not (q >= c and self._enabled.item(state, action)):
            raise ValueError(
                f"action {action} at state {state}, t={t} is not allowed by the risk budget (value {q!r} < required "
                f"{c!r}); only allowed actions advance the budget"
            )
        if next_state not in self._successor_lists[state][action]:
            raise ValueError(f"state {next_state} is not a successor of state {state} with action {action} in F")
        after = h - 1 if h > 0 else h
        arrival = layer + 1 if layer < self.horizon else layer
        if self._hazards.item(arrival, next_state) or self._hazard_moves.item(state, action):
            return (0.0, after)  # the episode has met a hazard: nothing is left to keep
        return (
            _passed_on(
                q,
                c,
                self._mass.item(layer, state, action),
                self._wt.item(after if after > 0 else 0, arrival, next_state),
            ),
            after,
        )

    def _advance_unbounded(self, c: float, state: int, action: int, next_state: int, layer: int) -> float | None:
        """H = inf's :meth:`advance` from the layer's lists; None where the general path must decide (or refuse)."""
        lists = self._fast.get(layer) or self._lists(layer)
        q = lists[0][state][action]
        if not (q >= c and next_state in self._successor_lists[state][action]):
            return None
        if lists[3][next_state] or self._hazard_move_lists[state][action]:
            return 0.0  # the episode has met a hazard: nothing is left to keep
        return _passed_on(q, c, lists[1][state][action], lists[2][next_state])

    def planning_controller(self) -> Any:
        """A memoryless controller of the same world for a planner's window: δ = the start's required safety.

        The :class:`shieldgame.ProbabilisticController` over the same P, H and
        goals with δ = 1 - p (rounded up): what the predictive shield plans
        with. It decides nothing the game executes; the budget does.
        """
        if self._planning is None:
            from shieldgame.probabilistic import ProbabilisticController

            probs, tolerance, max_sweeps = self._planning_args
            self._planning = ProbabilisticController(
                self.model,
                self.spec,
                probs,
                delta=self._c0,
                horizon=self.value_horizon,
                goal=np.asarray(self.goal),
                fallback=self.fallback,
                tolerance=tolerance,
                max_sweeps=max_sweeps,
            )
        return self._planning

    def __repr__(self) -> str:
        return (
            f"RiskBudgetController(states={self.n_states}, actions={self.n_actions}, "
            f"risk_budget={self.risk_budget}, H={self.value_horizon}, T={self.horizon})"
        )


def _ceil_complement(x: float) -> float:
    """:func:`shieldgame.risk_values.ceil_complement` of one Python float (the same TwoSum, without numpy)."""
    total = 1.0 - x
    virtual = total - 1.0
    error = (1.0 - (total - virtual)) + (-x - virtual)
    return math.nextafter(total, math.inf) if error > 0.0 else total


def _passed_on(q: float, c: float, mass: float, w_next: float) -> float:
    """c' = w' - (q - c) / mass, rounded so that c' >= the exact value and 0 <= c' <= w'.

    The slack and its share are rounded down (one float toward 0 after the
    nearest-rounded operation), the difference up; so Σ P(s') c' over the
    non-hazard successors is at least Σ P(s') w' - (q - c) >= c.
    """
    slack = q - c
    if slack <= 0.0:
        return w_next
    share = math.nextafter(math.nextafter(slack, 0.0) / mass, 0.0)
    if share <= 0.0:
        return w_next
    passed = math.nextafter(w_next - share, math.inf)
    if passed > w_next:
        return w_next
    return passed if passed > 0.0 else 0.0


def _checked_probabilities(model: SafetyModel, probabilities: Any) -> np.ndarray:
    """P float64 (S, A, B) checked against F: 0 on padding, each enabled pair's row adding up to 1 (ValueError)."""
    probs = _probability_table("probabilities", probabilities, model.successors.shape)
    if (probs[model.successors < 0] != 0).any():
        raise ValueError("the probabilities must be 0 where the successor table has no successor (-1)")
    if (model.enabled_table & (np.abs(probs.sum(axis=2) - 1.0) > 1e-9)).any():
        raise ValueError("the probabilities of every enabled pair must add up to 1")
    return probs
