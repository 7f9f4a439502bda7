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

import time
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from shieldgame.agents.base import greedy_action
from shieldgame.arenas.base import integer, real
from shieldgame.controller_protocol import Controller
from shieldgame.kernel_args import ModelArrays, model_arrays
from shieldgame.protocol import Outcome
from shieldgame.planning import (
    Convergence, Window, pairs_by_mask, plan_by_game, plan_compiled, plan_converged, warm_up, window_parts,
)

__all__ = ["PassThroughShield", "FallbackShield", "PredictiveShield", "PredictiveConfig", "PLANNING_MODES", "PLANNERS"]

PLANNING_MODES = ("compiled", "reference")
PLANNERS = ("sampler", "converged")


def _parse(observation: Mapping[str, Any]) -> tuple[int, int, int]:
    """(state, proposed, t) from a shield observation."""
    vector = observation.get("observation") if type(observation) is dict else None
    if type(vector) is np.ndarray and vector.shape == (3,) and vector.dtype == np.int64:
        return tuple(vector.tolist())  # the game's own observation: plain ints without a loop
    try:
        state, proposed, t = (int(v) for v in np.asarray(observation["observation"]).reshape(-1))
    except (KeyError, TypeError, ValueError):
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
        horizon: N, the verified-safe horizon; planning covers Reach-bar(s_t, N) (>= 0).
        planning_steps: K, the planning backups per unverified step (>= 0).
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
        max_sweeps: the converged planner's cap on sweeps (>= 1); a decision
            that hits it reports ``converged: False`` in its diagnostics.
        window_margin: extra steps of the planning window beyond N (>= 0):
            Q_W is copied on Reach-bar(s_t, N + margin + 1) and backups run on
            Reach-bar(s_t, N + margin), while the verified-safe check keeps
            horizon N. 0 is Algorithm 1.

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
        object.__setattr__(self, "horizon", integer(self.horizon, "horizon", minimum=0))
        object.__setattr__(self, "planning_steps", integer(self.planning_steps, "planning_steps", minimum=0))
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
        object.__setattr__(self, "max_sweeps", integer(self.max_sweeps, "max_sweeps", minimum=1))
        object.__setattr__(self, "window_margin", integer(self.window_margin, "window_margin", minimum=0))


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
        self.controller = controller
        self.learner = learner
        self.config = config
        self.rng = np.random.default_rng(config.seed)
        self.last_diagnostics: dict[str, Any] = {}
        self.last_q_w: dict[int, np.ndarray] | None = None  # Q_W of the last planning phase, for inspection
        self.last_convergence: Convergence | None = None  # how the last converged planning phase ended
        self._reference_game: Any = None
        self._reference_opponent: FallbackShield | None = None
        # Compiled now, not in the first decision: decisions are timed (diagnostics["seconds"]).
        warm_up(controller, learner.model, self._planning_horizon, config.planner)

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
        """The applied action for ``proposed`` at (state, t) and the diagnostics (without timing)."""
        n = self.config.horizon
        if self.verified_safe(state, proposed, t):
            return proposed, {
                "reason": "verified safe", "planned": False, "reach_n": 0, "reach_n1": 0, "q_w_states": 0,
                "pairs": 0, "updates": 0, "explored": False, "chosen": proposed,
            }
        q_w, win_sizes, updates = self.plan(state, t)
        row = q_w[state]
        # Line 14: ε-greedy on Q_W. One uniform draw decides; exploring draws the action.
        explored = bool(self.rng.random() < self.config.epsilon)
        if explored:
            chosen = int(self.rng.integers(self.controller.n_actions))
        elif self.config.planner == "converged":
            chosen = _argmax_random_ties(row, self.rng)
        else:
            chosen = greedy_action(row)
        applied = self.controller.a_safe(state, chosen, t)  # line 15, at the real time t
        reach_n, reach_n1, n_local, n_pairs = win_sizes
        diag = {
            "reason": f"planned over {reach_n} states, {updates} updates" + (" (explored)" if explored else ""),
            "planned": True, "reach_n": reach_n, "reach_n1": reach_n1, "q_w_states": n_local, "pairs": n_pairs,
            "updates": updates, "explored": explored, "chosen": chosen, "horizon": n,
        }
        if self.last_convergence is not None:
            c = self.last_convergence
            diag.update(sweeps=c.sweeps, converged=c.converged, change=c.change)
            if not c.converged:
                diag["reason"] += f" (sweep cap {self.config.max_sweeps} hit)"
        return applied, diag

    def verified_safe(self, state: int, proposed: int, t: int) -> bool:
        """isVerifiedSafe of "the proposal at s_t, the learner's greedy action elsewhere" for N steps.

        A learner's ``q_table`` (tabular Dyna-Q, Q-learning) is read in place by
        one compiled loop (:meth:`shieldgame.Controller.is_verified_safe_greedy`, the
        same answer); a learner without one is asked ``q_values(s)`` state by state.
        """
        values = self._value_table()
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

    def plan(self, state: int, t: int) -> tuple[dict[int, np.ndarray] | "_LocalQ", tuple[int, int, int, int], int]:
        """Lines 7-13 at (s_t, t): Q_W after K backups, the window sizes and the backups made."""
        if self.config.planning == "compiled":
            return self._plan_compiled(state, t)
        return self._plan_reference(state, t)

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

    def _plan_compiled(self, state: int, t: int) -> tuple["_LocalQ", tuple[int, int, int, int], int]:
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
            self.last_convergence = conv
            updates = conv.backups
        else:
            updates = plan_compiled(q_rows, win, draws, self.controller, arrays, self.config.alpha, self.config.gamma)
        q_w = _LocalQ(win, q_rows)
        self.last_q_w = q_w
        return q_w, (len(win.reach_n), len(win.reach_n1), len(win.local_states), win.n_pairs), updates

    def _plan_reference(self, state: int, t: int) -> tuple[dict[int, np.ndarray], tuple[int, int, int, int], int]:
        from shieldgame.game import raw_env
        from shieldgame.model_arena import ModelArena

        model = self.learner.model
        model_arrays(model, self.controller.n_states, self.controller.n_actions)
        sigma = self.controller.model
        n = self._planning_horizon
        reach_n_mask = sigma.reach_bar(state, n)
        reach_n1 = np.flatnonzero(sigma.reach_bar(state, n + 1))
        pair_states, pair_actions = pairs_by_mask(model, reach_n_mask)
        # Line 8: Q_W(s', .) <- Q(s', .) on Reach-bar(s_t, N+1); plus the
        # model's next-states of the corrected window pairs outside it.
        nexts = set()
        for s, a in zip(pair_states.tolist(), pair_actions.tolist()):
            if self.controller.in_domain(s, t):
                s2 = int(model.next_state[s, self.controller.a_safe(s, a, t)])
                if s2 >= 0:
                    nexts.add(s2)
        extra = np.array(sorted(nexts - set(reach_n1.tolist())), dtype=np.int64)
        _check_successors(extra, self.controller.n_states)
        q_w: dict[int, np.ndarray] = {}
        for states in (reach_n1, extra):
            for s, row in zip(states.tolist(), self._learner_rows(states)):
                q_w[s] = row
        if self._reference_game is None or self._reference_game.arena.model is not model:
            arena = ModelArena(model, t=t)
            self._reference_game = raw_env(arena, controller=self.controller)
            self._reference_opponent = FallbackShield(self.controller)
        self._reference_game.arena.time = t  # frozen: the static assumption
        if self.config.planner == "converged":
            updates = self._sweep_by_game(q_w, pair_states, pair_actions)
        else:
            updates = plan_by_game(
                self._reference_game, self._reference_opponent, q_w, pair_states, pair_actions,
                self._draws(len(pair_states)), self.config.alpha, self.config.gamma,
            )
        self.last_q_w = q_w
        sizes = (int(reach_n_mask.sum()), len(reach_n1), len(q_w), len(pair_states))
        return q_w, sizes, updates

    def _sweep_by_game(self, q_w: dict[int, np.ndarray], pair_states: np.ndarray, pair_actions: np.ndarray) -> int:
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
        self.last_convergence = Convergence(sweeps, backups, change, converged, bound)
        return backups

    @property
    def _planning_horizon(self) -> int:
        return self.config.horizon + self.config.window_margin

    def __repr__(self) -> str:
        return f"PredictiveShield({self.controller!r}, {type(self.learner).__name__}, {self.config})"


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


def _check_successors(states: np.ndarray, n_states: int) -> None:
    """A model successor outside 0..S-1 is corrupt input, named rather than read out of bounds."""
    if len(states) and int(states[-1]) >= n_states:
        raise ValueError(
            f"the learner's sample model claims successor state {int(states[-1])}, outside 0..{n_states - 1}"
        )


class _LocalQ(Mapping[int, np.ndarray]):
    """Q_W of the compiled mode as a read-only {state: row} mapping over its local rows."""

    def __init__(self, win: Window, rows: np.ndarray) -> None:
        self.window = win
        self.rows = rows

    def __getitem__(self, state: int) -> np.ndarray:
        try:
            return self.rows[self.window.local_index(int(state))]
        except ValueError:
            raise KeyError(state) from None

    def __iter__(self):
        return iter(int(s) for s in self.window.local_states)

    def __len__(self) -> int:
        return len(self.window.local_states)
