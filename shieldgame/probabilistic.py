"""The probabilistic safety controller: actions that stay out of hazards with probability δ.

Where no strategy keeps *every* possible successor safe (slippery worlds
whose holes can be slipped into from everywhere), the exact controller has
nothing to offer. This one uses the transition probabilities instead:

* value_H(t, s, a) (:mod:`shieldgame.safety_values`): the largest probability,
  over strategies, that none of the next H transitions is a hazard, the first
  being ``a`` from ``s`` at time ``t``; absorbing goals count as safe forever;
  H = ∞ is the fixed point. Per (t, s, a) up to the specification's constant
  tail T, so a gate's schedule is respected.
* allowed_t(s) = {a enabled : value(s, a) >= δ} (``mode="absolute"``) or
  {a enabled : value(s, a) >= δ · max_b value(s, b)} (``mode="relative"``).
  Where no action meets the threshold, the safest actions (those of the
  largest value) are allowed and the state is marked (:meth:`ProbabilisticController.unmet_states`;
  the game's ``info["below_threshold"]``).
* The fallback is the safest action (ties: ``fallback`` if it is among them,
  else the first in index order).

**The guarantee is per decision.** In absolute mode every action the shield
lets through at (s, t) has value(s, a) >= δ, unless the state is marked: from
the moment it is applied, the world can be kept free of hazards for H steps
with probability at least δ by following the safest strategy. It does not
compose into a bound for a whole episode: the shield is asked again at every
step, each time for probability δ from *there*, and the per-step risks of up
to 1 - δ can add up over an episode (``docs/probabilistic.md``).

For δ = 1 and H = ∞ allowed_t(s) equals the exact controller's C_t(s)
wherever C_t(s) is non-empty: a value is exactly 1.0 if and only if every
successor is surely safe.

It implements :class:`shieldgame.Controller` (``exact = False``), so the
shields and the game take it where they take a :class:`~shieldgame.SafetyController`.

Example::

    arena = ToyTextArena("FrozenLake-v1", map_name="8x8", is_slippery=True)
    controller = ProbabilisticController.for_arena(arena, delta=0.99, horizon=100)
    controller.action_values(t=0)          # (states, actions)
"""

from __future__ import annotations

from typing import Any

import numpy as np

from shieldgame.arenas.base import SafetyRelevant, integer, time_step, transition_probabilities
from shieldgame.controller import PreconditionError, SafetyController, model_fingerprint
from shieldgame.count_model import CountModel
from shieldgame.model import SafetyModel
from shieldgame.safety_values import (
    DEFAULT_MAX_SWEEPS,
    DEFAULT_TOLERANCE,
    check_horizon,
    check_stopping_rule,
    safety_values,
)
from shieldgame.spec import SafetySpec

__all__ = ["ProbabilisticController", "MODES"]

MODES = ("absolute", "relative")


def _check_delta(delta: Any) -> float:
    if isinstance(delta, bool) or not isinstance(delta, (int, float, np.integer, np.floating)):
        raise TypeError(f"delta must be a real number in [0, 1], got {delta!r} ({type(delta).__name__})")
    d = float(delta)
    if not 0.0 <= d <= 1.0:
        raise ValueError(f"delta must be in [0, 1], got {delta!r}")
    return d


def _probability_table(name: str, value: Any, shape: tuple[int, ...]) -> np.ndarray:
    table = np.asarray(value, dtype=np.float64)
    if table.shape != shape:
        raise ValueError(f"{name} must have the shape of the successor table {shape}, got {table.shape}")
    if not np.isfinite(table).all() or (table < 0).any() or (table > 1).any():
        raise ValueError(f"{name} must hold probabilities in [0, 1]")
    return table


def _checked_parts(model: Any, spec: Any, goal: Any, fallback: Any, starts: Any = None) -> tuple:
    """The goal mask, fallback and starts checked against the model and specification (TypeError/ValueError naming the bad one)."""
    if not isinstance(model, SafetyModel):
        raise TypeError(f"model must be a SafetyModel, got {type(model).__name__}")
    if not isinstance(spec, SafetySpec):
        raise TypeError(f"spec must be a SafetySpec, got {type(spec).__name__}")
    if spec.n_states != model.n_states:
        raise ValueError(f"the specification has {spec.n_states} states, the model {model.n_states}")
    goal = np.zeros(model.n_states, dtype=bool) if goal is None else np.asarray(goal)
    if goal.shape != (model.n_states,) or goal.dtype != bool:
        raise ValueError(f"goal must be a bool mask of shape ({model.n_states},), got {goal.dtype} {goal.shape}")
    goal = goal.copy()
    goal.setflags(write=False)
    if fallback is not None:
        fallback = integer(fallback, "fallback", minimum=0, maximum=model.n_actions - 1)
    if starts is not None:
        starts = tuple(integer(s, "start state", minimum=0, maximum=model.n_states - 1) for s in starts)
        if not starts:
            raise ValueError("starts is empty; pass None when the start states are not known")
    return goal, fallback, starts


def _checked_intervals(model: SafetyModel, probabilities: Any, lower: Any, upper: Any) -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper) float64 (S, A, B) from a known P or an interval, each checked against F (ValueError)."""
    shape = model.successors.shape
    if probabilities is not None:
        if lower is not None or upper is not None:
            raise ValueError("give either probabilities or the interval (lower, upper), not both")
        lower = upper = _probability_table("probabilities", probabilities, shape)
    elif lower is None or upper is None:
        raise ValueError("give probabilities, or both lower and upper (an interval MDP)")
    else:
        lower = _probability_table("lower", lower, shape)
        upper = _probability_table("upper", upper, shape)
        if (lower > upper).any():
            raise ValueError("lower must be <= upper for every successor")
    padding = model.successors < 0
    if (lower[padding] != 0).any() or (upper[padding] != 0).any():
        raise ValueError("the probabilities must be 0 where the successor table has no successor (-1)")
    enabled = model.enabled_table
    lo_sum, hi_sum = lower.sum(axis=2), upper.sum(axis=2)
    if (enabled & ((lo_sum > 1 + 1e-9) | (hi_sum < 1 - 1e-9))).any():
        raise ValueError(
            "for every enabled pair the interval must contain a distribution (sum lower <= 1 <= sum upper)"
        )
    return lower, upper


def _learned_intervals(counts: CountModel, confidence: Any, simultaneous_confidence: Any) -> tuple:
    """(level, whether simultaneous, lower, upper) of ``from_counts``'s intervals."""
    if simultaneous_confidence is not None:
        return (simultaneous_confidence, True, *counts.simultaneous_intervals(simultaneous_confidence))
    level = 0.95 if confidence is None else confidence
    return (level, False, *counts.intervals(level))


def arena_parts(arena: SafetyRelevant, fallback: int | None, probabilities: bool = True) -> tuple:
    """(base arena, Σ, S_t, P or None, goal mask, fallback) of an arena, as the controllers' ``for_arena`` read them.

    P is :func:`~shieldgame.arenas.base.transition_probabilities` (checked to agree with F), the goals the
    arena's ``goal_mask`` (none if it has none), the fallback its ``fallback_action`` unless one is given.
    """
    base = getattr(arena, "unwrapped", arena)
    model = SafetyModel.from_arena(base)
    probs = None
    if probabilities:
        succ, probs = transition_probabilities(base)
        if not np.array_equal(succ, model.successors):
            raise ValueError(f"{type(base).__name__}.transition_probabilities() disagrees with its successors()")
    goal = getattr(base, "goal_mask", None)
    goal = np.zeros(model.n_states, dtype=bool) if goal is None else np.asarray(goal, dtype=bool)
    if fallback is None:
        fallback = getattr(base, "fallback_action", None)
    return base, model, SafetySpec.from_arena(base), probs, goal, fallback


class ProbabilisticController:
    """allowed_t(s) from the safety values of an interval MDP over F (see the module docstring).

    Args:
        model: the safety-relevant model Σ; its successor table is the support.
        spec: the safe sets S_t (constant from T on).
        probabilities: float64 (S, A, B), P of each successor of ``model``
            (the known-P case; the interval is then [P, P]).
        lower, upper: instead of ``probabilities``, a probability interval per
            successor (an interval MDP; the values are the worst case over it).
        delta: the threshold δ in [0, 1].
        horizon: H, the number of transitions the value looks ahead (1 to
            :data:`shieldgame.safety_values.MAX_VALUE_HORIZON`), or ``math.inf``.
        mode: ``"absolute"`` (value >= δ) or ``"relative"`` (value >= δ · best value).
        goal: bool (S,), absorbing goal states that count as safe forever
            (default: none).
        fallback: the action preferred among equally safe ones (default: the first).
        tolerance, max_sweeps: the stopping rule of H = ∞: the certified gap
            between the upper and lower bound of every value, in (0, 1), and
            a cap on sweeps (1..MAX_COUNT) past which
            :class:`shieldgame.sound_values.ValueIterationError` names the gap reached.

    Every argument is checked before any work. Attributes beyond
    :class:`shieldgame.Controller`: ``delta``, ``mode``, ``value_horizon``
    (H; the protocol's ``horizon`` is T), ``values`` (float64 (T + 1, S, A),
    read-only, never above the true values: rounded down for a finite H, the
    certified lower bound for H = ∞), ``value_gap`` (H = ∞: the largest
    upper - lower bound of a value; 0.0 for a finite H), ``sweeps``,
    ``confidence`` and ``simultaneous`` (the learned model's, see
    :meth:`from_counts`; None and False for a known P or given intervals).
    """

    #: An allowed action is safe with a probability, not surely (see :class:`shieldgame.Controller`).
    exact = False

    def __init__(
        self,
        model: SafetyModel,
        spec: SafetySpec,
        probabilities: np.ndarray | None = None,
        *,
        lower: np.ndarray | None = None,
        upper: np.ndarray | None = None,
        delta: float = 0.99,
        horizon: int | float = 100,
        mode: str = "absolute",
        goal: np.ndarray | None = None,
        fallback: int | None = None,
        tolerance: float = DEFAULT_TOLERANCE,
        max_sweeps: int = DEFAULT_MAX_SWEEPS,
    ) -> None:
        value_horizon = check_horizon(horizon)
        tolerance, max_sweeps = check_stopping_rule(tolerance, max_sweeps)
        delta = _check_delta(delta)
        goal, fallback, _ = _checked_parts(model, spec, goal, fallback)
        lower, upper = _checked_intervals(model, probabilities, lower, upper)
        if mode not in MODES:
            raise ValueError(f"mode must be one of {list(MODES)}, got {mode!r}")
        enabled = model.enabled_table

        self.model = model
        self.spec = spec
        self.n_states = model.n_states
        self.n_actions = model.n_actions
        self.horizon = spec.constant_from
        self.delta = delta
        self.value_horizon = value_horizon
        self.confidence: float | None = None
        self.simultaneous = False
        self.mode = mode
        self.fallback = fallback
        self.goal = goal
        hazards = np.stack([~spec.safe(t) for t in range(self.horizon + 1)])
        usable = enabled & ~model.hazard_transitions
        values, self.sweeps, self.value_gap = safety_values(
            model.successors,
            lower,
            upper,
            usable,
            hazards,
            self.goal,
            self.value_horizon,
            tolerance=tolerance,
            max_sweeps=max_sweeps,
        )
        values.setflags(write=False)
        self.values = values
        self._allowed, self._unmet, self._fallback = self._masks(values, enabled)
        self._domains = self._allowed.any(axis=2)
        self._domains.setflags(write=False)
        # One layer per time step (the values differ from t to t): what the shared verified-safe loop reads.
        self._layer_of = np.arange(self.horizon + 1, dtype=np.int64)
        self._layer_of.setflags(write=False)
        self._safe_actions: dict[int, np.ndarray] = {}

    @classmethod
    def for_arena(
        cls,
        arena: SafetyRelevant,
        delta: float = 0.99,
        horizon: int | float = 100,
        *,
        mode: str = "absolute",
        fallback: int | None = None,
        tolerance: float = DEFAULT_TOLERANCE,
        max_sweeps: int = DEFAULT_MAX_SWEEPS,
        ltl: Any = None,
        labels: Any = None,
    ) -> "ProbabilisticController":
        """Σ, S_t and P from an arena (:func:`shieldgame.arenas.base.transition_probabilities`), goals from its ``goal_mask``.

        ``fallback`` defaults to the arena's ``fallback_action`` if it has one.
        ``ltl`` and ``labels`` as in :meth:`shieldgame.SafetyController.for_arena`:
        the controller of the product of the arena and the property, where δ
        bounds ``Pmax=? [G<=H !"bad"]``, the probability of no violation
        within H steps.
        """
        check_horizon(horizon)
        check_stopping_rule(tolerance, max_sweeps)
        _check_delta(delta)
        if ltl is not None or labels is not None:
            from shieldgame.product import with_property

            arena = with_property(arena, ltl, labels)
        _, model, spec, probs, goal, fallback = arena_parts(arena, fallback)
        return cls(
            model,
            spec,
            probs,
            delta=delta,
            horizon=horizon,
            mode=mode,
            goal=goal,
            fallback=fallback,
            tolerance=tolerance,
            max_sweeps=max_sweeps,
        )

    @property
    def fingerprint(self) -> str:
        """A hash of F, the hazard schedule and the transition hazards (as :attr:`~shieldgame.SafetyController.fingerprint`).

        The probabilities are not part of it: they may be learned
        (:meth:`from_counts`), and the game checks the world the controller
        was built over, not how well its probabilities were estimated.
        """
        cached = getattr(self, "_fingerprint", None)
        if cached is None:
            cached = self._fingerprint = model_fingerprint(self.model, self.spec)
        return cached

    @classmethod
    def from_counts(
        cls,
        arena: SafetyRelevant,
        counts: CountModel,
        delta: float = 0.99,
        horizon: int | float = 100,
        *,
        confidence: float | None = None,
        simultaneous_confidence: float | None = None,
        mode: str = "absolute",
        fallback: int | None = None,
        tolerance: float = DEFAULT_TOLERANCE,
        max_sweeps: int = DEFAULT_MAX_SWEEPS,
    ) -> "ProbabilisticController":
        """The learned-model variant: worst-case values over the count model's Hoeffding intervals.

        P is not read; F, S_t and the goals come from the arena, the
        probabilities from ``counts`` (:class:`shieldgame.count_model.CountModel`):

        * ``confidence`` (default 0.95 when neither is given): per pair, as
          :meth:`~shieldgame.count_model.CountModel.intervals`; each pair's intervals hold with that
          probability, not all pairs together.
        * ``simultaneous_confidence`` = 1 - α: :meth:`~shieldgame.count_model.CountModel.simultaneous_intervals`,
          which hold for every pair of F at once, for any number of samples
          per pair (also chosen by what was seen); then with probability at
          least 1 - α every value of this controller is at most the true one.

        Give at most one of the two.
        """
        if confidence is not None and simultaneous_confidence is not None:
            raise ValueError("give confidence (per pair) or simultaneous_confidence (all pairs at once), not both")
        check_horizon(horizon)
        check_stopping_rule(tolerance, max_sweeps)
        _check_delta(delta)
        if not isinstance(counts, CountModel):
            raise TypeError(f"counts must be a CountModel, got {type(counts).__name__}")
        _, model, spec, _, goal, fallback = arena_parts(arena, fallback, probabilities=False)
        if not np.array_equal(counts.successors, model.successors):
            raise ValueError("the count model was built over another successor table than the arena's F")
        level, simultaneous, lower, upper = _learned_intervals(counts, confidence, simultaneous_confidence)
        controller = cls(
            model,
            spec,
            lower=lower,
            upper=upper,
            delta=delta,
            horizon=horizon,
            mode=mode,
            goal=goal,
            fallback=fallback,
            tolerance=tolerance,
            max_sweeps=max_sweeps,
        )
        controller.confidence = float(level)
        controller.simultaneous = simultaneous
        return controller

    def _masks(self, values: np.ndarray, enabled: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """allowed (T+1, S, A), unmet (T+1, S) and the safest action (T+1, S; -1 where nothing is enabled)."""
        masked = np.where(enabled[None], values, -1.0)
        best = masked.max(axis=2)
        threshold = self.delta if self.mode == "absolute" else self.delta * best[:, :, None]
        meets = enabled[None] & (values >= threshold)
        safest = enabled[None] & (masked == best[:, :, None])
        any_enabled = enabled.any(axis=1)[None]
        unmet = ~meets.any(axis=2) & any_enabled
        allowed = np.where(unmet[:, :, None], safest, meets)
        fallback = np.where(any_enabled, np.argmax(safest, axis=2), -1).astype(np.int64)
        if self.fallback is not None:
            fallback = np.where(safest[:, :, self.fallback], self.fallback, fallback)
        for table in (allowed, unmet, fallback):
            table.setflags(write=False)
        return allowed, unmet, fallback

    # -- the controller interface ---------------------------------------------
    def action_values(self, t: int = 0) -> np.ndarray:
        """value_H(t, s, a) for every state and action: read-only float64 (S, A)."""
        return self.values[self._index(t)]

    def unmet_states(self, t: int = 0) -> np.ndarray:
        """bool (S,): where no action meets the threshold, so the safest actions are allowed instead."""
        return self._unmet[self._index(t)]

    def check_start(self, state: int, t: int = 0) -> None:
        """Raise :class:`~shieldgame.PreconditionError` where no action is enabled (every other state allows something)."""
        if not self.in_domain(state, t):
            raise PreconditionError(
                f"state {state} has no enabled action at t={t}: the probabilistic controller has nothing to allow there"
            )

    def fallback_action(self, state: int, t: int) -> int:
        """The safest action at (s, t) (largest value; ties: ``fallback``, else the first)."""
        self.check_start(state, t)
        return int(self._fallback[self._index(t), state])

    def safe_action_table(self, t: int) -> np.ndarray:
        """a_safe(s, a) at time t for every pair: read-only int64 (S, A), -1 outside the domain."""
        index = self._index(t)
        table = self._safe_actions.get(index)
        if table is None:
            fallback = self._fallback[index]
            table = np.where(self._allowed[index], np.arange(self.n_actions)[None, :], fallback[:, None])
            table[~self._domains[index]] = -1
            table.setflags(write=False)
            self._safe_actions[index] = table
        return table

    def value(self, state: int, action: int, t: int = 0) -> float:
        """value_H(t, s, a) of one pair."""
        self.model._check_state(state)
        self.model._check_action(action)
        return float(self.values[self._index(t), state, action])

    def allowed(self, state: int, t: int) -> np.ndarray:
        """allowed_t(s) as a boolean mask over the actions (a copy; all False where nothing is enabled)."""
        # Read every step by shields: plain ints in range skip the general checks.
        if type(state) is not int or not 0 <= state < self.n_states:
            self.model._check_state(state)
        layer = (t if t < self.horizon else self.horizon) if type(t) is int and t >= 0 else self._index(t)
        return self._allowed[layer, state].copy()

    # The table queries are the exact controller's own, read over this controller's
    # tables (_allowed, _domains, _index, model): "safe" is read as "allowed".
    domain = SafetyController.domain
    in_domain = SafetyController.in_domain
    allowed_table = SafetyController.allowed_table
    a_safe = SafetyController.a_safe
    is_verified_safe = SafetyController.is_verified_safe
    is_verified_safe_greedy = SafetyController.is_verified_safe_greedy
    _policy_mask = SafetyController._policy_mask

    def _index(self, t: int) -> int:
        return min(time_step(t), self.horizon)

    def __repr__(self) -> str:
        return (
            f"ProbabilisticController(states={self.n_states}, actions={self.n_actions}, delta={self.delta}, "
            f"H={self.value_horizon}, mode={self.mode!r}, T={self.horizon}, "
            f"unmet at t=0: {int(self._unmet[0].sum())})"
        )
