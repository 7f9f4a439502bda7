"""The predictive shield, Algorithm 1: verify the proposal for N steps; if that fails, plan on Q_W and choose.

:class:`PredictiveShield` is a shield player of :mod:`shieldgame.game` (see
:mod:`shieldgame.agents.fallback` for the protocol and the shields that do
not plan); its hyperparameters are :class:`~shieldgame.agents.predictive_config.PredictiveConfig`.
A decision runs on one of two paths: the compiled one
(:mod:`shieldgame.compiled_decision`; step by step for learners without a
Q-table) and the reference, by the book (:mod:`shieldgame.reference_planning`);
both make the same decisions from the same draws.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence
from typing import Any, Mapping

import numpy as np

from shieldgame.agents.base import greedy_action
from shieldgame.agents.fallback import FallbackShield, _check_controller, _parse, memory_of
from shieldgame.agents.learner_values import (
    BOOL,
    FLOAT64,
    INT64,
    OneCallArrays,
    learner_row,
    learner_rows,
    one_call_arrays,
    same_model,
    values_are_the_table,
)
from shieldgame.agents.predictive_config import PredictiveConfig
from shieldgame.arenas.budget import check_fits
from shieldgame.bitgen import MAX_BOUND, GeneratorHandle, generator_handle
from shieldgame.compiled_decision import (
    PLANNED,
    VERIFIED,
    DecisionOutcome,
    OneCallWorkspace,
    one_call_decision,
    planned_result,
)
from shieldgame.compiled_planning import PlanningSettings, plan_and_choose
from shieldgame.controller import SafetyController
from shieldgame.controller_protocol import Controller, has_memory
from shieldgame.kernel_args import model_arrays
from shieldgame.planners import Convergence, LocalQ, PlanResult, convergence_of, plan_compiled, plan_converged
from shieldgame.protocol import Outcome
from shieldgame.reference_planning import plan_by_game, sweep_by_game, window_by_masks
from shieldgame.warm_up import warm_up, warm_up_one_call
from shieldgame.window import window_parts

__all__ = ["PredictiveShield", "argmax_random_ties"]


def _checked_setup(controller: Controller, learner: Any, config: PredictiveConfig | None) -> PredictiveConfig:
    """The shield's config (default: PredictiveConfig()), once the learner and the config are checked."""
    if not callable(getattr(learner, "q_values", None)) or not hasattr(learner, "model"):
        raise TypeError(
            f"the predictive shield plans with a learner exposing q_values(states) and model, got {type(learner).__name__}"
        )
    model_arrays(learner.model, controller.n_states, controller.n_actions)
    config = PredictiveConfig() if config is None else config
    if not isinstance(config, PredictiveConfig):
        raise TypeError(f"config must be a PredictiveConfig, got {type(config).__name__}")
    dataclasses.replace(config)  # its checks once more: a frozen config can still be changed behind them
    check_fits(
        f"the predictive shield's K = {config.planning_steps:,} planning draws per decision", 8 * config.planning_steps
    )
    return config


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
        config: :class:`~shieldgame.agents.PredictiveConfig`.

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
    :class:`~shieldgame.planners.PlanResult`: its window, Q_W, the backups
    made and, for the converged planner, how its sweeps ended); ``last_q_w``
    its Q_W.

    Over a memory controller (the risk budget, ``memory_controller``) the shield
    plans with its memoryless ``planning_controller()`` (``controller``) and
    chooses among the actions the game's memory allows (:meth:`decide_with_memory`).
    """

    def __init__(self, controller: Controller, learner: Any, config: PredictiveConfig | None = None) -> None:
        _check_controller(controller)
        #: the memory controller whose memory decides (None for a memoryless controller)
        self.memory_controller = controller if has_memory(controller) else None
        if self.memory_controller is not None:
            controller = self.memory_controller.planning_controller()
        config = _checked_setup(controller, learner, config)
        self.controller = controller
        self.learner = learner
        self.config = config
        self.rng = np.random.default_rng(config.seed)
        self.last_diagnostics: dict[str, Any] = {}
        self._last_plan: PlanResult | None = None
        self._last_convergence: Convergence | None = None
        # a one-call planning phase not yet copied out (see last_plan), and the workspace array holding it
        self._pending: DecisionOutcome | None = None
        self._pending_work: np.ndarray | None = None
        self._reference_game: Any = None
        self._reference_opponent: FallbackShield | None = None
        self._handle: tuple[np.random.Generator, GeneratorHandle | None] | None = None
        # Decisions on a Q-table run in one compiled call, which draws at most 2**32 pairs.
        self._one_call = controller.n_states * controller.n_actions <= MAX_BOUND
        self._settings = PlanningSettings(
            self._planning_horizon,
            config.planner,
            config.planning_steps,
            config.alpha,
            config.gamma,
            config.epsilon,
            config.tolerance,
            config.max_sweeps,
        )
        # The whole decision in one compiled call (check, window, backups, choice) where the
        # controller is the exact one with an action-index fallback (its a_safe tables are
        # per layer and never change) and the learner has a Q-table; see decide.
        self._one_call_ok = (
            self._one_call
            and config.planning == "compiled"
            and type(controller) is SafetyController
            and isinstance(controller.fallback, (int, np.integer))
        )
        # Compiled now, not in the first decision: decisions are timed (diagnostics["seconds"]).
        # (A shield that decides in one call does not compile the two-call decision.)
        warm_up(controller, learner.model, self._planning_horizon, config.planner, two_calls=not self._one_call_ok)
        self._workspace = OneCallWorkspace(self._settings, config.horizon)
        self._checked: OneCallArrays | None = None  # the arrays last checked for the one call, by identity
        self._converged = config.planner == "converged"
        if self._one_call_ok:
            warm_up_one_call(controller, learner.model, self._settings, config.horizon)

    def __getstate__(self) -> dict[str, Any]:
        # A copy draws from its own generator: the C entry points of this one's are not copied.
        state = dict(self.__dict__)
        state["_handle"] = None
        return state

    @property
    def last_plan(self) -> PlanResult | None:
        """The last planning phase (None before the first), for inspection.

        A decision made in one compiled call leaves its window and Q_W in the
        shield's workspace; they are copied into a :class:`~shieldgame.planners.PlanResult` here,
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
        out, config = self._pending, self.config
        convergence = None
        if self._converged:
            convergence = convergence_of(out.sweeps, out.updates, out.change, config.tolerance, config.gamma)
        self._keep(
            planned_result(self._pending_work, self.controller.n_actions, self._planning_horizon, out, convergence)
        )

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
        memory = None if self.memory_controller is None else memory_of(self.memory_controller, observation)
        applied, diag = (
            self.decide(state, proposed, t) if memory is None else self.decide_with_memory(state, proposed, t, memory)
        )
        diag["seconds"] = time.perf_counter() - start
        self.last_diagnostics = diag
        return applied

    # -- Algorithm 1 ---------------------------------------------------------
    def decide(self, state: int, proposed: int, t: int) -> tuple[int, dict[str, Any]]:
        """The applied action for ``proposed`` at (state, t) and the diagnostics (without timing).

        With a learner's Q-table (read in place), the compiled planning and a
        :class:`~shieldgame.SafetyController` with an action-index fallback, a decision is one compiled
        call, :func:`shieldgame.compiled_decision.one_call_decision` (the verified-safe check and, if it
        fails, the whole planning phase with its ε-greedy choice), answering a named
        :class:`~shieldgame.compiled_decision.DecisionOutcome`. The learner's arrays are checked when they
        are new objects (shape, dtype, layout: ``learner_values.one_call_arrays``), then recognised by
        identity, their dtype and rank read again (what can change in place); the compiled call checks
        every shape, so an array resized in place is refused there, never read out of bounds. Anything
        that call does not take (no Q-table, arrays it cannot read, a generator that is not numpy's, a
        state outside dom(C_t): nothing drawn) is decided, or refused by name, by ``_decide_step_by_step``.
        All make the same decisions, bit for bit, from the same draws. This runs at every step and is
        written for the interpreter: the recognition is one inline condition (a method call, or a tuple
        of the eight dtypes and ranks, costs a verified-safe decision a measurable few per cent).
        """
        if self._one_call_ok and type(state) is int and type(proposed) is int and type(t) is int:
            learner = self.learner
            values = getattr(learner, "q_table", None)  # the learner's code runs here and in its model's
            model = learner.model  # attributes, before the arrays handed to the loop are fetched
            nxt = getattr(model, "next_state", None)
            reward = getattr(model, "reward", None)
            terminal = getattr(model, "terminal", None)
            c = self._checked
            if (
                c is None
                or values is not c.values
                or nxt is not c.next_state
                or reward is not c.reward
                or terminal is not c.terminal
                or self.controller is not c.controller
                or self.controller.model.successors is not c.successors
                or type(learner) is not c.learner_type
                or "q_values" in getattr(learner, "__dict__", ())
                or values.dtype is not FLOAT64
                or nxt.dtype is not INT64
                or reward.dtype is not FLOAT64
                or terminal.dtype is not BOOL
                or values.ndim != 2
                or nxt.ndim != 2
                or reward.ndim != 2
                or terminal.ndim != 2
            ):
                c = self._recheck(values, nxt, reward, terminal)
            work = self._workspace
            if c is not None and (self.rng is work.generator or work.use(self.rng)):
                out = one_call_decision(
                    c.values, c.successors, c.safe_actions, c.layer_of, c.model, work, state, proposed, t
                )
                status = out.status
                if status == VERIFIED:
                    diag = _VERIFIED.copy()  # a copy beats a literal of nine keys, at every verified step
                    diag["chosen"] = proposed
                    return proposed, diag
                if status == PLANNED:
                    # the window and Q_W stay in the workspace until last_plan copies them out
                    self._pending, self._pending_work = out, work.array
                    return out.applied, self._planned(out)
        return self._decide_step_by_step(state, proposed, t)

    def decide_with_memory(self, state: int, proposed: int, t: int, memory: Any) -> tuple[int, dict[str, Any]]:
        """:meth:`decide` with the game's ``memory``: the proposal if allowed and verified, else ``_choose`` among the allowed."""
        allowed = np.flatnonzero(self.memory_controller.allowed(state, t, memory))
        if proposed in allowed and self._verified(self._value_table(), state, proposed, t):
            return proposed, _verified(proposed)
        plan = self.plan(state, t)
        row = np.asarray(plan.q_w[state])[allowed]
        explored = bool(self.rng.random() < self.config.epsilon)
        if explored:
            chosen = int(allowed[self.rng.integers(len(allowed))])
        elif self._converged:
            chosen = int(allowed[argmax_random_ties(row, self.rng)])
        else:
            chosen = int(allowed[greedy_action(row)])
        applied = self.memory_controller.a_safe(state, chosen, t, memory)  # the chosen action: it is allowed
        return applied, self._planned(_planned_outcome(plan, applied, chosen, explored))

    def _recheck(self, values: Any, nxt: Any, reward: Any, terminal: Any) -> OneCallArrays | None:
        """The arrays for the one compiled call, checked anew (kept for the next decisions), or None."""
        checked = one_call_arrays(
            self.learner, self.controller, values, nxt, reward, terminal, self.controller.model.successors
        )
        if checked is not None:
            self._checked = checked
        return checked

    def _planned(self, out: DecisionOutcome) -> dict[str, Any]:
        """The diagnostics of a planning decision (a converged planner's Convergence is built with its PlanResult)."""
        config = self.config
        reach_n, updates, explored = out.reach_n, out.updates, out.explored
        diag = {
            "reason": f"planned over {reach_n} states, {updates} updates" + (" (explored)" if explored else ""),
            "planned": True,
            "reach_n": reach_n,
            "reach_n1": out.reach_n1,
            "q_w_states": out.q_w_states,
            "pairs": out.pairs,
            "updates": updates,
            "explored": explored,
            "chosen": out.chosen,
            "horizon": config.horizon,
        }
        if self._converged:
            converged = out.change < config.tolerance  # as Convergence.converged
            diag["sweeps"], diag["converged"], diag["change"] = out.sweeps, converged, out.change
            if not converged:
                diag["reason"] += f" (sweep cap {config.max_sweeps} hit)"
        return diag

    def _decide_step_by_step(self, state: int, proposed: int, t: int) -> tuple[int, dict[str, Any]]:
        """:meth:`decide` where the one compiled call does not apply (and where it would raise: named errors).

        Algorithm 1 as it reads, at (s_t, proposal p, t): lines 4-5, p at s_t
        and the learner's greedy action elsewhere verified safe for N steps,
        then p is applied; else lines 7-13, the planning phase (:meth:`plan`:
        Q_W copied from Q over the window, then the planner's backups,
        compiled or as the shield game over the model), and lines 14-15,
        ε-greedy on Q_W(s_t, .) corrected by a_safe at the real time t
        (``_choose``). Where the learner's Q-table can be read in place,
        lines 7-15 are one compiled call after the controller's own check
        (:func:`~shieldgame.compiled_planning.plan_and_choose`, the same draws).
        """
        values = self._value_table()
        if self._verified(values, state, proposed, t):  # lines 4-5
            return proposed, _verified(proposed)
        handle = self._two_call_handle(values)
        if handle is not None:  # lines 7-15 in one compiled call
            choice = plan_and_choose(
                values, self.controller, self.learner.model, state, t, self._settings, self.rng, handle
            )
            plan = self._keep(choice.plan)
            applied, chosen, explored = choice.applied, choice.chosen, choice.explored
        else:
            plan = self.plan(state, t)  # lines 7-13
            applied, chosen, explored = self._choose(plan.q_w[state], state, t)  # lines 14-15
        return applied, self._planned(_planned_outcome(plan, applied, chosen, explored))

    def _two_call_handle(self, values: np.ndarray | None) -> GeneratorHandle | None:
        """The generator handle for :func:`~shieldgame.compiled_planning.plan_and_choose` on ``values``, if it applies."""
        if (
            values is not None
            and self._one_call
            and self.config.planning == "compiled"
            and values.flags.c_contiguous
            and values_are_the_table(self.learner)
        ):
            return self._generator_handle()
        return None

    def _choose(self, row: np.ndarray, state: int, t: int) -> tuple[int, int, bool]:
        """Lines 14-15 on Q_W(s_t, .): ε-greedy, then a_safe at the real time t: (applied, chosen, explored).

        One uniform draw decides; exploring draws the action. The sampler
        takes the first maximum, the converged planner breaks exact ties at random.
        """
        explored = bool(self.rng.random() < self.config.epsilon)
        if explored:
            chosen = int(self.rng.integers(self.controller.n_actions))
        elif self._converged:
            chosen = argmax_random_ties(row, self.rng)
        else:
            chosen = greedy_action(row)
        return self.controller.a_safe(state, chosen, t), chosen, explored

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
                a = cache[s] = greedy_action(learner_row(self.learner, s, self.controller.n_actions))
            return a

        return self.controller.is_verified_safe(policy, state, t, self.config.horizon)

    def _value_table(self) -> np.ndarray | None:
        """The learner's ``q_table`` (the protocol's: ``q_values(s)`` is its row ``s``) when it fits, else None."""
        q = getattr(self.learner, "q_table", None)
        if (
            not isinstance(q, np.ndarray)
            or q.dtype != np.float64
            or q.shape != (self.controller.n_states, self.controller.n_actions)
        ):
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
        self._pending = self._pending_work = None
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
        q_rows[rows_n1] = learner_rows(self.learner, self.controller.n_actions, win.reach_n1)
        if len(extra):
            q_rows[rows_extra] = learner_rows(self.learner, self.controller.n_actions, extra)
        draws = self._draws(win.n_pairs) if self.config.planner != "converged" else None
        same_model(self.learner, arrays)  # the learner's code has run for the last time in this phase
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
            for s, row in zip(states.tolist(), learner_rows(self.learner, self.controller.n_actions, states)):
                q_w[s] = row
        if self._reference_game is None or self._reference_game.arena.model is not model:
            arena = ModelArena(model, t=t)
            self._reference_game = raw_env(arena, controller=self.controller)
            self._reference_opponent = FallbackShield(self.controller)
        self._reference_game.arena.time = t  # frozen: the static assumption
        if self.config.planner == "converged":
            conv = sweep_by_game(
                self._reference_game,
                self._reference_opponent,
                q_w,
                win.pair_states,
                win.pair_actions,
                self.config.gamma,
                self.config.tolerance,
                self.config.max_sweeps,
            )
            return PlanResult(win, q_w, conv.backups, conv)
        updates = plan_by_game(
            self._reference_game,
            self._reference_opponent,
            q_w,
            win.pair_states,
            win.pair_actions,
            self._draws(win.n_pairs),
            self.config.alpha,
            self.config.gamma,
        )
        return PlanResult(win, q_w, updates)

    @property
    def _planning_horizon(self) -> int:
        return self.config.horizon + self.config.window_margin

    def __repr__(self) -> str:
        return f"PredictiveShield({self.controller!r}, {type(self.learner).__name__}, {self.config})"


def argmax_random_ties(row: Sequence[float], rng: np.random.Generator) -> int:
    """An action of largest value, uniformly among exact ties by ``rng`` (no draw when the maximum is unique).

    The maximum is taken with ``>`` from the first value on, so a NaN first
    leaves no exact maximum (then action 0, as ``np.argmax``) and a later NaN
    is passed over. The converged planner's choice (here and in the k-learner
    shields of :mod:`shieldgame.agents.multi_shields`); the compiled loops
    make the same choice with the same draw.
    """
    values = [float(v) for v in row]  # a handful of actions: plain floats beat numpy's per-call overhead
    best = max(values)
    ties = [a for a, v in enumerate(values) if v == best]
    if len(ties) <= 1:  # unique maximum; with NaNs, no exact maximum: the first index, as greedy_action
        return ties[0] if ties else int(np.argmax(row))
    return ties[int(rng.integers(len(ties)))]


_VERIFIED = {
    "reason": "verified safe",
    "planned": False,
    "reach_n": 0,
    "reach_n1": 0,
    "q_w_states": 0,
    "pairs": 0,
    "updates": 0,
    "explored": False,
}


def _planned_outcome(plan: PlanResult, applied: int, chosen: int, explored: bool) -> DecisionOutcome:
    """A planning decision made step by step, as the record the one compiled call answers."""
    c = plan.convergence
    return DecisionOutcome(
        status=PLANNED,
        applied=applied,
        chosen=chosen,
        explored=explored,
        updates=plan.updates,
        sweeps=0 if c is None else c.sweeps,
        change=0.0 if c is None else c.change,
        reach_n1=plan.reach_n1,
        reach_n=plan.reach_n,
        q_w_states=plan.q_w_states,
        pairs=plan.pairs,
    )


def _verified(proposed: int) -> dict[str, Any]:
    """The diagnostics of a decision whose proposal passed the N-step check (nothing was planned): a new dict."""
    diag = _VERIFIED.copy()  # a copy beats a literal of nine keys, at every verified step
    diag["chosen"] = proposed
    return diag
