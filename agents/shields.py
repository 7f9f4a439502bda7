"""The shield players: pass-through, fallback (post-posed) and predictive (Algorithm 1).

Every shield is a player of :mod:`shieldgame.game` (protocol of
:mod:`shieldgame.protocol`): it acts on the shield observation ``{"observation":
[state, proposed, t], "action_mask": ..., "safe_mask": C_t(s)}`` and returns
the action to apply. Each keeps ``last_diagnostics``, a dict describing its
last decision (``reason`` is a short human-readable verdict the demo prints).

* :class:`PassThroughShield`: applies the proposal unchanged, the unshielded
  baseline (run it with the game option ``enforce_safety=False``).
* :class:`FallbackShield`: the post-posed shield of Section IV-B, a_safe(s, a)
  with the controller's fallback (stop by default).
* :class:`PredictiveShield`: Algorithm 1 (see its docstring for the pinned
  semantics).
"""

from __future__ import annotations

import dataclasses
import functools
import time
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from shieldgame.agents.base import greedy_action
from shieldgame.arenas.base import MAX_COUNT, MAX_HORIZON, integer, real
from shieldgame.arenas.budget import check_fits
from shieldgame.controller_protocol import Controller
from shieldgame.kernel_args import ModelArrays, kernel_array, model_arrays
from shieldgame.protocol import Outcome
from shieldgame.bitgen import MAX_BOUND, GeneratorHandle, generator_handle
from shieldgame.controller import SafetyController
from shieldgame.planning import (
    GROW, PLANNED, VERIFIED, Convergence, LocalQ, OneCallWorkspace, PlanningSettings, PlanResult, convergence_of,
    one_call_decision, one_call_kernel, plan_and_choose, plan_by_game, plan_compiled, plan_converged, planned_result, warm_up,
    window_by_masks, window_parts,
)

__all__ = ["PassThroughShield", "FallbackShield", "PredictiveShield", "PredictiveConfig", "PLANNING_MODES", "PLANNERS"]

PLANNING_MODES = ("compiled", "reference")
_FLOAT64, _INT64, _BOOL = np.dtype(np.float64), np.dtype(np.int64), np.dtype(np.bool_)
PLANNERS = ("sampler", "converged")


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
            replaces unsafe proposals.
    """

    def __init__(self, controller: Controller) -> None:
        _check_controller(controller)
        self.controller = controller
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
        return self.act_on(*_parse(observation))

    def act_on(self, state: int, proposed: int, t: int) -> int:
        """What :meth:`act` answers on the observation ``[state, proposed, t]``: a_safe(state, proposed) at ``t``.

        Same answers and errors as ``controller.a_safe`` (an out-of-range
        state or action, a state outside dom(C_t)), from a table lookup.
        """
        start = time.perf_counter()
        if type(state) is int and type(proposed) is int and type(t) is int and (
                0 <= state < self._n_states and 0 <= proposed < self._n_actions and t >= 0):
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
    if not isinstance(controller, Controller):
        raise TypeError(
            "controller must implement shieldgame.Controller (a SafetyController or a ProbabilisticController), "
            f"got {type(controller).__name__}"
        )


@dataclass(frozen=True)
class PredictiveConfig:
    """Hyperparameters of the predictive shield (Algorithm 1's SafetyFilter(α, γ, ε, K, N)).

    Attributes:
        horizon: N, the verified-safe horizon; planning covers Reach-bar(s_t, N)
            (0..MAX_HORIZON = 2**20 of :mod:`shieldgame.arenas.base`).
        planning_steps: K, the planning backups per unverified step (0..MAX_COUNT; the
            shield also refuses K whose draws, 8 bytes each, exceed the memory budget).
        alpha: learning rate of the planning backups, in (0, 1].
        gamma: discount factor, in [0, 1).
        epsilon: exploration of the epsilon-greedy choice on Q_W, in [0, 1].
        planning: ``"compiled"`` (the numba loop) or ``"reference"`` (the game
            over the model arena); both give bit-identical decisions.
        seed: seeds the shield's own generator (sample draws and ε-greedy).
        planner: ``"sampler"``, the paper's K backups on uniformly drawn
            window pairs, or ``"converged"``: the same backups swept over
            every observed window pair (Gauss-Seidel, full steps) until the
            largest change is below ``tolerance``; K is not used. The
            converged planner breaks ties among exact maxima of Q_W(s_t, .)
            at random (the shield's generator): a converged window keeps the
            learner's exact ties between equally short routes, and the fixed
            order would send the agent back and forth between them.
        tolerance: the converged planner's stopping rule (> 0). When the last
            sweep changed no value by more than ``tolerance``, Q_W is within
            ``gamma * tolerance / (1 - gamma)`` of the window's fixed point
            (about 1e-6 at the defaults).
        max_sweeps: the converged planner's cap on sweeps (1..MAX_COUNT); a decision
            that hits it reports ``converged: False`` in its diagnostics.
        window_margin: extra steps of the planning window beyond N (>= 0):
            Q_W is copied on Reach-bar(s_t, N + margin + 1) and backups run on
            Reach-bar(s_t, N + margin), while the verified-safe check keeps
            horizon N. 0 is Algorithm 1. N + margin is at most MAX_HORIZON.

    α and γ default to the paper's Table I values. The paper leaves K and ε
    open: K = 3000 and ε = 0.1 are what ``shieldgame reproduce --sweep-k``
    chose (the smallest K at which N = 1 and N = 2 converge in the obstacle
    arena; the ε > 0 with the shorter paths; docs/results.md).
    """

    horizon: int = 1
    planning_steps: int = 3000
    alpha: float = 0.1
    gamma: float = 0.99
    epsilon: float = 0.1
    planning: str = "compiled"
    seed: int | None = None
    planner: str = "sampler"
    tolerance: float = 1e-8
    max_sweeps: int = 10_000
    window_margin: int = 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "horizon", integer(self.horizon, "horizon", minimum=0, maximum=MAX_HORIZON))
        object.__setattr__(self, "planning_steps", integer(self.planning_steps, "planning_steps", minimum=0, maximum=MAX_COUNT))
        object.__setattr__(self, "alpha", real(self.alpha, "alpha", low=0.0, high=1.0, low_open=True))
        object.__setattr__(self, "gamma", real(self.gamma, "gamma", low=0.0, high=1.0, high_open=True))
        object.__setattr__(self, "epsilon", real(self.epsilon, "epsilon", low=0.0, high=1.0))
        if self.planning not in PLANNING_MODES:
            raise ValueError(f"planning must be one of {list(PLANNING_MODES)}, got {self.planning!r}")
        if self.seed is not None:
            object.__setattr__(self, "seed", integer(self.seed, "seed", minimum=0))
        if self.planner not in PLANNERS:
            raise ValueError(f"planner must be one of {list(PLANNERS)}, got {self.planner!r}")
        object.__setattr__(self, "tolerance", real(self.tolerance, "tolerance", low=0.0, low_open=True))
        object.__setattr__(self, "max_sweeps", integer(self.max_sweeps, "max_sweeps", minimum=1, maximum=MAX_COUNT))
        object.__setattr__(self, "window_margin", integer(
            self.window_margin, f"window_margin (horizon + window_margin is at most MAX_HORIZON = {MAX_HORIZON})",
            minimum=0, maximum=MAX_HORIZON - self.horizon))


class PredictiveShield:
    """Algorithm 1: verify the proposal for N steps; if that fails, plan on a local copy of Q and choose.

    Args:
        controller: the safety controller C_t (a_safe, the verified-safe check).
        learner: where values and the model come from: anything with
            ``q_values(states)`` and ``model`` (a SampleModel-like object with
            ``next_state``, ``reward``, ``terminal`` arrays): tabular Dyna-Q,
            the torch Q-network. The shield never changes it; the learner
            updates its own model in its ``observe`` (line 16), so the player
            loop must call ``observe`` on the learner every real step.
        config: :class:`PredictiveConfig`.

    One decision at (s_t, proposal p, t):

    1. Verified-safe check (lines 4-5): ``controller.is_verified_safe`` of the
       policy "p at s_t, the learner's greedy action elsewhere", at real time t,
       horizon N. If it passes, p is applied. (The check uses the proposal,
       not the learner's greedy action, so the shield judges what it was asked.)
    2. Otherwise Q_W is a copy of ``learner.q_values`` over Reach-bar(s_t, N+1),
       plus rows for model next-states outside it (a learned model may disagree
       with F; those rows stay at the learner's values).
    3. K planning backups on pairs drawn uniformly (all K indices drawn up
       front from the shield's generator) from the model's observed pairs with
       state in Reach-bar(s_t, N); see :mod:`shieldgame.planning`.
    4. ε-greedy on Q_W at s_t: a uniformly random action with probability ε,
       else the argmax (ties: up, down, left, right, stop).
    5. The applied action is a_safe(s_t, a, t) at the real time t (line 15).

    ``last_diagnostics``: ``reason``, ``planned``, ``reach_n`` =
    |Reach-bar(s_t, N)|, ``reach_n1`` = |Reach-bar(s_t, N+1)|, ``q_w_states``,
    ``pairs`` (observed pairs in the window), ``updates`` (backups made),
    ``explored`` (the ε branch was taken), ``chosen`` (the ε-greedy action,
    before a_safe), ``seconds`` (the whole decision). The sizes and counts are
    0 when the proposal was verified safe (nothing was planned).
    ``last_plan`` is the last planning phase (a
    :class:`~shieldgame.planning.PlanResult`: its window, Q_W, the backups
    made and, for the converged planner, how its sweeps ended); ``last_q_w``
    its Q_W.
    """

    def __init__(self, controller: Controller, learner: Any, config: PredictiveConfig | None = None) -> None:
        _check_controller(controller)
        if not callable(getattr(learner, "q_values", None)) or not hasattr(learner, "model"):
            raise TypeError(
                f"the predictive shield plans with a learner exposing q_values(states) and model, got {type(learner).__name__}"
            )
        model_arrays(learner.model, controller.n_states, controller.n_actions)
        config = PredictiveConfig() if config is None else config
        if not isinstance(config, PredictiveConfig):
            raise TypeError(f"config must be a PredictiveConfig, got {type(config).__name__}")
        dataclasses.replace(config)  # its checks once more: a frozen config can still be changed behind them
        check_fits(f"the predictive shield's K = {config.planning_steps:,} planning draws per decision",
                   8 * config.planning_steps)
        self.controller = controller
        self.learner = learner
        self.config = config
        self.rng = np.random.default_rng(config.seed)
        self.last_diagnostics: dict[str, Any] = {}
        self._last_plan: PlanResult | None = None
        self._last_convergence: Convergence | None = None
        self._pending: tuple | None = None  # a one-call planning phase not yet copied out (see last_plan)
        self._reference_game: Any = None
        self._reference_opponent: FallbackShield | None = None
        self._handle: tuple[np.random.Generator, GeneratorHandle | None] | None = None
        # Decisions on a Q-table run in one compiled call, which draws at most 2**32 pairs.
        self._one_call = controller.n_states * controller.n_actions <= MAX_BOUND
        self._settings = PlanningSettings(
            self._planning_horizon, config.planner, config.planning_steps, config.alpha, config.gamma,
            config.epsilon, config.tolerance, config.max_sweeps,
        )
        # The whole decision in one compiled call (check, window, backups, choice) where the
        # controller is the exact one with an action-index fallback (its a_safe tables are
        # per layer and never change) and the learner has a Q-table; see decide.
        self._one_call_ok = (self._one_call and config.planning == "compiled" and type(controller) is SafetyController
                             and isinstance(controller.fallback, (int, np.integer)))
        # Compiled now, not in the first decision: decisions are timed (diagnostics["seconds"]).
        # (A shield that decides in one call does not compile the two-call decision.)
        warm_up(controller, learner.model, self._planning_horizon, config.planner, two_calls=not self._one_call_ok)
        self._workspace = OneCallWorkspace(self._settings, config.horizon)
        self._checked: tuple | None = None  # the arrays last checked for the one call, by identity
        self._converged = config.planner == "converged"
        if self._one_call_ok:
            self._warm_up_one_call()

    def __getstate__(self) -> dict[str, Any]:
        # A copy draws from its own generator: the C entry points of this one's are not copied.
        state = dict(self.__dict__)
        state["_handle"] = None
        return state

    @property
    def last_plan(self) -> PlanResult | None:
        """The last planning phase (None before the first), for inspection.

        A decision made in one compiled call leaves its window and Q_W in the
        shield's workspace; they are copied into a :class:`~shieldgame.planning.PlanResult` here,
        the first time it is asked for (the same record either way).
        """
        if self._pending is not None:
            self._materialize()
        return self._last_plan

    @property
    def last_convergence(self) -> Convergence | None:
        """How the last converged planning phase ended (None before the first)."""
        if self._pending is not None:
            self._materialize()
        return self._last_convergence

    @property
    def last_q_w(self) -> Mapping[int, np.ndarray] | None:
        """Q_W of the last planning phase as {state: row} (None before the first)."""
        plan = self.last_plan
        return None if plan is None else plan.q_w

    def _materialize(self) -> None:
        work, state, t, sizes, updates, sweeps_change = self._pending
        convergence = None
        if sweeps_change is not None:
            convergence = convergence_of(sweeps_change[0], updates, sweeps_change[1], self.config.tolerance, self.config.gamma)
        self._keep(planned_result(work, self.controller.n_actions, state, t, self._planning_horizon, sizes, updates,
                                  convergence))

    # -- protocol ----------------------------------------------------------
    def reset(self, *, seed: int | None = None) -> None:
        """Reseed the shield's generator if ``seed`` is given."""
        if seed is not None:
            self.rng = np.random.default_rng(seed)

    def observe(self, outcome: Outcome) -> None:
        """Nothing: the learner records the real transition in its own model (line 16)."""

    def act(self, observation: Mapping[str, Any]) -> int:
        start = time.perf_counter()
        state, proposed, t = _parse(observation)
        applied, diag = self.decide(state, proposed, t)
        diag["seconds"] = time.perf_counter() - start
        self.last_diagnostics = diag
        return applied

    # -- Algorithm 1 ---------------------------------------------------------
    def decide(self, state: int, proposed: int, t: int) -> tuple[int, dict[str, Any]]:
        """The applied action for ``proposed`` at (state, t) and the diagnostics (without timing).

        With a learner's Q-table (read in place), the compiled planning and a
        :class:`~shieldgame.SafetyController` with an action-index fallback, a
        decision is one compiled call: the verified-safe check and, if it
        fails, the whole planning phase with its ε-greedy choice
        (:func:`shieldgame.planning.one_call_kernel`). With another controller
        it is two: the controller's verified-safe check, then
        :func:`shieldgame.planning.plan_and_choose`. Otherwise (no table, a
        ``q_values`` that is not the table's own, the reference planning) the
        steps run one by one (:meth:`plan`, then ε-greedy here). All make the
        same decisions, bit for bit, from the same draws.
        """
        if self._one_call_ok and type(state) is int and type(proposed) is int and type(t) is int:
            # The one compiled call. The learner's arrays are checked when they are new
            # objects (shape, dtype, layout: _check_one_call) and recognised by identity
            # afterwards, their dtype and rank read again (what can change in place); the
            # compiled call checks every shape, so an array resized in place is refused
            # there, never read out of bounds. Anything the call does not take (no
            # Q-table, arrays it cannot read, a generator that is not numpy's, a state
            # outside dom(C_t): NOT_FAST, nothing drawn) is decided, or refused by name,
            # step by step. This runs at every step: it is written for the interpreter.
            learner = self.learner
            values = getattr(learner, "q_table", None)  # the learner's code runs here and in its model's
            model = learner.model  # attributes, before the arrays handed to the loop are fetched
            nxt = getattr(model, "next_state", None)
            reward = getattr(model, "reward", None)
            terminal = getattr(model, "terminal", None)
            controller = self.controller
            successors = controller.model.successors
            checked = self._checked
            if (checked is None or values is not checked[0] or nxt is not checked[1] or reward is not checked[2]
                    or terminal is not checked[3] or successors is not checked[4] or controller is not checked[5]
                    or type(learner) is not checked[8] or "q_values" in getattr(learner, "__dict__", ())
                    or values.dtype is not _FLOAT64 or nxt.dtype is not _INT64 or reward.dtype is not _FLOAT64
                    or terminal.dtype is not _BOOL or values.ndim != 2 or nxt.ndim != 2 or reward.ndim != 2
                    or terminal.ndim != 2):
                checked = self._check_one_call(values, nxt, reward, terminal, successors)
            work = self._workspace
            if checked is not None and (self.rng is work.generator or work.use(self.rng)):
                with work.lock:  # numpy's own methods hold it while they draw
                    out = one_call_kernel(values, successors, checked[6], checked[7], nxt, reward, terminal,
                                          work.array, state, proposed, t)
                    if out[0] == GROW:  # nothing was drawn: the same call again, with room for the window
                        work.grow(*out[7:], controller.n_actions)
                        out = one_call_kernel(values, successors, checked[6], checked[7], nxt, reward, terminal,
                                              work.array, state, proposed, t)
                status, applied, chosen, explored, updates, sweeps, change, n1, n0, n_local, n_pairs = out
                if status == VERIFIED:
                    return proposed, {
                        "reason": "verified safe", "planned": False, "reach_n": 0, "reach_n1": 0, "q_w_states": 0,
                        "pairs": 0, "updates": 0, "explored": False, "chosen": proposed,
                    }
                if status == PLANNED:
                    config = self.config
                    diag = {
                        "reason": f"planned over {n0} states, {updates} updates" + (" (explored)" if explored else ""),
                        "planned": True, "reach_n": n0, "reach_n1": n1, "q_w_states": n_local, "pairs": n_pairs,
                        "updates": updates, "explored": explored, "chosen": chosen, "horizon": config.horizon,
                    }
                    sweeps_change = None  # the planner's record is built with the PlanResult, when asked for
                    if self._converged:
                        converged = change < config.tolerance  # as Convergence.converged
                        diag["sweeps"], diag["converged"], diag["change"] = sweeps, converged, change
                        if not converged:
                            diag["reason"] += f" (sweep cap {config.max_sweeps} hit)"
                        sweeps_change = (sweeps, change)
                    # the window and Q_W stay in the workspace until last_plan copies them out
                    self._pending = (work.array, state, t, (n1, n0, n_local, n_pairs), updates, sweeps_change)
                    return applied, diag
        return self._decide_step_by_step(state, proposed, t)

    def _decide_step_by_step(self, state: int, proposed: int, t: int) -> tuple[int, dict[str, Any]]:
        """:meth:`decide` where the one compiled call does not apply (and where it would raise: named errors)."""
        config = self.config
        values = self._value_table()
        if self._verified(values, state, proposed, t):
            return proposed, {
                "reason": "verified safe", "planned": False, "reach_n": 0, "reach_n1": 0, "q_w_states": 0,
                "pairs": 0, "updates": 0, "explored": False, "chosen": proposed,
            }
        handle = None
        if (values is not None and self._one_call and config.planning == "compiled" and values.flags.c_contiguous
                and _values_are_the_table(self.learner)):
            handle = self._generator_handle()
        if handle is not None:
            choice = plan_and_choose(values, self.controller, self.learner.model, state, t, self._settings, self.rng, handle)
            plan = self._keep(choice.plan)
            applied, chosen, explored = choice.applied, choice.chosen, choice.explored
        else:
            plan = self.plan(state, t)
            row = plan.q_w[state]
            # Line 14: ε-greedy on Q_W. One uniform draw decides; exploring draws the action.
            explored = bool(self.rng.random() < config.epsilon)
            if explored:
                chosen = int(self.rng.integers(self.controller.n_actions))
            elif config.planner == "converged":
                chosen = _argmax_random_ties(row, self.rng)
            else:
                chosen = greedy_action(row)
            applied = self.controller.a_safe(state, chosen, t)  # line 15, at the real time t
        diag = {
            "reason": f"planned over {plan.reach_n} states, {plan.updates} updates" + (" (explored)" if explored else ""),
            "planned": True, "reach_n": plan.reach_n, "reach_n1": plan.reach_n1, "q_w_states": plan.q_w_states,
            "pairs": plan.pairs, "updates": plan.updates, "explored": explored, "chosen": chosen,
            "horizon": config.horizon,
        }
        c = plan.convergence
        if c is not None:
            diag.update(sweeps=c.sweeps, converged=c.converged, change=c.change)
            if not c.converged:
                diag["reason"] += f" (sweep cap {config.max_sweeps} hit)"
        return applied, diag

    def _check_one_call(self, values: Any, nxt: Any, reward: Any, terminal: Any, successors: Any) -> tuple | None:
        """The arrays for the one compiled call, checked, or None if it cannot take them (kept for the next calls)."""
        controller, learner = self.controller, self.learner
        shape = (controller.n_states, controller.n_actions)
        if not (isinstance(values, np.ndarray) and values.dtype is _FLOAT64 and values.shape == shape
                and values.flags.c_contiguous and values.flags.aligned and _values_are_the_table(learner)):
            return None
        try:
            model_arrays(ModelArrays(nxt, reward, terminal), *shape)
            kernel_array(successors, "controller.model.successors", (*shape, successors.shape[-1]), np.int64)
        except (ValueError, AttributeError, IndexError):
            return None
        if not (nxt.dtype is _INT64 and reward.dtype is _FLOAT64 and terminal.dtype is _BOOL):
            return None  # equal dtypes that are not numpy's own objects: the per-decision recheck would always miss
        tables = controller.verification_tables()
        if tables.safe_actions is None:
            return None
        self._checked = (values, nxt, reward, terminal, successors, controller, tables.safe_actions, tables.layer_of,
                         type(learner))
        return self._checked

    def _warm_up_one_call(self) -> None:
        """Compile the one call for this shield's array types, on scratch values and a scratch generator."""
        controller = self.controller
        domain = np.flatnonzero(controller.allowed_table(0).any(axis=1))
        if len(domain) == 0:
            return
        arrays = model_arrays(self.learner.model, controller.n_states, controller.n_actions)
        scratch = OneCallWorkspace(self._settings, self.config.horizon)
        scratch.use(np.random.default_rng(0))  # its own generator: the shield's draws are not touched
        tables = controller.verification_tables()
        values = np.zeros((controller.n_states, controller.n_actions), dtype=np.float64)
        one_call_decision(values, controller.model.successors, tables.safe_actions, tables.layer_of, tuple(arrays),
                          scratch, int(domain[0]), 0, 0)

    def verified_safe(self, state: int, proposed: int, t: int) -> bool:
        """isVerifiedSafe of "the proposal at s_t, the learner's greedy action elsewhere" for N steps.

        A learner's ``q_table`` (tabular Dyna-Q, Q-learning) is read in place by
        one compiled loop (:meth:`shieldgame.Controller.is_verified_safe_greedy`, the
        same answer); a learner without one is asked ``q_values(s)`` state by state.
        """
        return self._verified(self._value_table(), state, proposed, t)

    def _verified(self, values: np.ndarray | None, state: int, proposed: int, t: int) -> bool:
        if values is not None:
            return self.controller.is_verified_safe_greedy(values, state, proposed, t, self.config.horizon)
        cache: dict[int, int] = {}

        def policy(s: int) -> int:
            if s == state:
                return proposed
            a = cache.get(s)
            if a is None:
                a = cache[s] = greedy_action(self._learner_row(s))
            return a

        return self.controller.is_verified_safe(policy, state, t, self.config.horizon)

    def _value_table(self) -> np.ndarray | None:
        """The learner's ``q_table`` (the protocol's: ``q_values(s)`` is its row ``s``) when it fits, else None."""
        q = getattr(self.learner, "q_table", None)
        if not isinstance(q, np.ndarray) or q.dtype != np.float64 or q.shape != (self.controller.n_states, self.controller.n_actions):
            return None
        return q

    def _generator_handle(self) -> GeneratorHandle | None:
        """The C entry points of the shield's generator (None if it is not a numpy Generator), kept per generator."""
        rng = self.rng
        if self._handle is None or self._handle[0] is not rng:
            self._handle = (rng, generator_handle(rng))  # holding rng keeps the addresses valid
        return self._handle[1]

    def plan(self, state: int, t: int) -> PlanResult:
        """Lines 7-13 at (s_t, t): Q_W after the planner's backups, with the window and the backups made.

        Each step is its own call here (the window, the learner's
        ``q_values`` over it, the backups); :meth:`decide` makes the same
        phase in one compiled call where the learner has a Q-table.
        """
        if self.config.planning == "compiled":
            return self._keep(self._plan_compiled(state, t))
        return self._keep(self._plan_reference(state, t))

    def _keep(self, plan: PlanResult) -> PlanResult:
        self._pending = None
        self._last_plan = plan
        if plan.convergence is not None:
            self._last_convergence = plan.convergence
        return plan

    def _draws(self, n_pairs: int) -> np.ndarray:
        # All K sample indices at once, from the shield's generator, before
        # either implementation runs: both consume the same numbers.
        if n_pairs == 0 or self.config.planning_steps == 0:
            return np.empty(0, dtype=np.int64)
        return self.rng.integers(n_pairs, size=self.config.planning_steps, dtype=np.int64)

    def _learner_row(self, state: int) -> np.ndarray:
        # A learner is untrusted input: a row of the wrong shape is refused by
        # name (NaN, inf or huge values are accepted: a_safe makes any choice safe).
        row = np.asarray(self.learner.q_values(state))
        if row.shape != (self.controller.n_actions,):
            raise ValueError(
                f"{type(self.learner).__name__}.q_values({state}) returned shape {row.shape}, "
                f"expected ({self.controller.n_actions},)"
            )
        return row

    def _learner_rows(self, states: np.ndarray) -> np.ndarray:
        if len(states) == 0:
            return np.empty((0, self.controller.n_actions), dtype=np.float64)
        rows = np.array(self.learner.q_values(np.asarray(states, dtype=np.int64)), dtype=np.float64, copy=True)
        if rows.shape != (len(states), self.controller.n_actions):
            raise ValueError(
                f"{type(self.learner).__name__}.q_values(<{len(states)} states>) returned shape {rows.shape}, "
                f"expected ({len(states)}, {self.controller.n_actions})"
            )
        return rows

    def _plan_compiled(self, state: int, t: int) -> PlanResult:
        # The learner's model arrays are read once, here: the window and the
        # backups use exactly these objects, whatever the learner does to its
        # model attributes in q_values below. Each compiled call checks them
        # again (shapes, dtypes: O(1)) right before it runs, and the loops
        # range-check the indices they read from them.
        arrays = model_arrays(self.learner.model, self.controller.n_states, self.controller.n_actions)
        win, extra, rows_n1, rows_extra = window_parts(self.controller, arrays, state, t, self._planning_horizon)
        # Two fetches, the window and the model's extra next-states, the same
        # two the reference makes: a network learner then gives the same values.
        q_rows = np.empty((len(win.local_states), self.controller.n_actions), dtype=np.float64)
        q_rows[rows_n1] = self._learner_rows(win.reach_n1)
        if len(extra):
            q_rows[rows_extra] = self._learner_rows(extra)
        draws = self._draws(win.n_pairs) if self.config.planner != "converged" else None
        _same_model(self.learner, arrays)  # the learner's code has run for the last time in this phase
        if draws is None:
            conv = plan_converged(
                q_rows, win, self.controller, arrays, self.config.gamma, self.config.tolerance, self.config.max_sweeps
            )
            return PlanResult(win, LocalQ(win, q_rows), conv.backups, conv)
        updates = plan_compiled(q_rows, win, draws, self.controller, arrays, self.config.alpha, self.config.gamma)
        return PlanResult(win, LocalQ(win, q_rows), updates)

    def _plan_reference(self, state: int, t: int) -> PlanResult:
        from shieldgame.game import raw_env
        from shieldgame.model_arena import ModelArena

        model = self.learner.model
        # Line 8: Q_W(s', .) <- Q(s', .) on Reach-bar(s_t, N+1); plus the
        # model's next-states of the corrected window pairs outside it.
        win, extra, _, _ = window_by_masks(self.controller, model, state, t, self._planning_horizon)
        q_w: dict[int, np.ndarray] = {}
        for states in (win.reach_n1, extra):
            for s, row in zip(states.tolist(), self._learner_rows(states)):
                q_w[s] = row
        if self._reference_game is None or self._reference_game.arena.model is not model:
            arena = ModelArena(model, t=t)
            self._reference_game = raw_env(arena, controller=self.controller)
            self._reference_opponent = FallbackShield(self.controller)
        self._reference_game.arena.time = t  # frozen: the static assumption
        if self.config.planner == "converged":
            conv = self._sweep_by_game(q_w, win.pair_states, win.pair_actions)
            return PlanResult(win, q_w, conv.backups, conv)
        updates = plan_by_game(
            self._reference_game, self._reference_opponent, q_w, win.pair_states, win.pair_actions,
            self._draws(win.n_pairs), self.config.alpha, self.config.gamma,
        )
        return PlanResult(win, q_w, updates)

    def _sweep_by_game(self, q_w: dict[int, np.ndarray], pair_states: np.ndarray, pair_actions: np.ndarray) -> Convergence:
        """The converged planner as the game: one full-step backup per pair and sweep, as the compiled sweeps."""
        config = self.config
        every_pair = np.arange(len(pair_states), dtype=np.int64)
        sweeps = backups = 0
        change = float("inf")
        while len(pair_states) and sweeps < config.max_sweeps:
            before = np.array([q_w[int(s)][int(a)] for s, a in zip(pair_states, pair_actions)])
            backups += plan_by_game(
                self._reference_game, self._reference_opponent, q_w, pair_states, pair_actions, every_pair,
                None, config.gamma,
            )
            after = np.array([q_w[int(s)][int(a)] for s, a in zip(pair_states, pair_actions)])
            change = float(np.max(np.abs(after - before)))  # each pair is backed up once a sweep; NaN propagates
            sweeps += 1
            if change < config.tolerance:
                break
        if not len(pair_states):
            change = 0.0
        converged = change < config.tolerance
        bound = config.gamma * change / (1.0 - config.gamma)
        return Convergence(sweeps, backups, change, converged, bound)

    @property
    def _planning_horizon(self) -> int:
        return self.config.horizon + self.config.window_margin

    def __repr__(self) -> str:
        return f"PredictiveShield({self.controller!r}, {type(self.learner).__name__}, {self.config})"


def _values_are_the_table(learner: Any) -> bool:
    """Whether ``q_values`` is the one written beside ``q_table``, so the protocol's promise holds.

    The class that defines both promises that ``q_values(s)`` is row ``s`` of
    the table, and the shield then reads the table in place. A subclass or an
    instance that replaces ``q_values`` may compute something else, or do
    something whenever it is asked; the shield then asks it, as it asks a
    learner without a table.
    """
    if "q_values" in getattr(learner, "__dict__", ()):
        return False
    cls = type(learner)
    return _defined_by(cls, "q_values") is _defined_by(cls, "q_table")


@functools.lru_cache(maxsize=256)
def _defined_by(cls: type, name: str) -> type | None:
    """The class of ``cls``'s method resolution order whose body defines ``name``."""
    return next((klass for klass in cls.__mro__ if name in vars(klass)), None)


def _argmax_random_ties(row: np.ndarray, rng: np.random.Generator) -> int:
    """An action of largest value, uniformly among exact ties (no draw when the maximum is unique)."""
    values = [float(v) for v in row]  # a handful of actions: plain floats beat numpy's per-call overhead
    best = max(values)
    ties = [a for a, v in enumerate(values) if v == best]
    if len(ties) <= 1:  # unique maximum; with NaNs, no exact maximum: the first index, as greedy_action
        return ties[0] if ties else int(np.argmax(row))
    return ties[int(rng.integers(len(ties)))]


def _same_model(learner: Any, arrays: ModelArrays) -> None:
    """Refuse a learner whose sample model arrays were replaced while the shield read its Q-values.

    The planning loop reads ``arrays`` (what the window was built from, and
    checked again right before the loop) either way; a learner that swaps
    its model in the middle of a decision is broken, and is told so.
    """
    model = learner.model
    for name, before in zip(ModelArrays._fields, arrays):
        if getattr(model, name, None) is not before:
            raise ValueError(
                f"{type(learner).__name__}.model.{name} was replaced during the planning phase "
                f"(while the shield read q_values); a learner's sample model must not change within a decision"
            )
