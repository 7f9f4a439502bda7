"""Shields for the k-learner game: fallback and predictive, over either joint controller.

Each shield sits in one seat (``shield_i``) of :mod:`shieldgame.multi_game`
and acts on that seat's observation: its learner's cell, proposal and the
time, the joint state, every proposal and the answers given so far this
cycle, and ``safe_mask``, the answers for which a safe completion of the
joint action still exists. An answer in that mask keeps the joint state in
the controller's winning domain whatever the later shields answer (from
their own masks), so each shield needs only its own seat's view.

* :class:`JointFallbackShield`: a_safe per learner in index order: the
  proposal when it is a safe answer, else the controller's
  ``fallback_answer`` (stop when allowed).
* :class:`JointPredictiveShield`: Algorithm 1 per learner. The verified-safe
  check follows the joint action (the answers given, this proposal, the later
  learners' proposals) and then every learner's greedy action on the joint
  model for N steps, each joint action in the controller's safe set. When it
  fails the shield plans for its learner on that learner's own sample model
  (the single-agent planning of :mod:`shieldgame.planning`, through
  :class:`~shieldgame.agents.PredictiveShield`), with the other
  learners' next cells (the answers already given, the later learners'
  proposals assumed) as hazards of the planning world, frozen as the paper
  freezes time; then ε-greedy on Q_W and the joint a_safe. Either planner of
  :class:`~shieldgame.agents.PredictiveConfig`: the sampler (K
  backups on drawn pairs) or the converged planner (sweeps until
  ``tolerance``, exact ties of Q_W broken at random by the seat's generator).

:func:`fallback_shields` and :func:`predictive_shields` give the players of
every seat of a game.
"""

from __future__ import annotations

import time
from collections import OrderedDict
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from shieldgame.agents.base import greedy_action
from shieldgame.agents.predictive import argmax_random_ties
from shieldgame.agents.shields import PredictiveConfig, PredictiveShield
from shieldgame.arenas.base import STOP, integer
from shieldgame.controller import SafetyController
from shieldgame.model import SafetyModel
from shieldgame.protocol import Outcome
from shieldgame.seats import DEPARTED, shield_seats
from shieldgame.spec import SafetySpec

__all__ = [
    "JointFallbackShield",
    "JointPredictiveShield",
    "fallback_shields",
    "predictive_shields",
    "parse_seat",
    "argmax_random_ties",
]

# Planning worlds (others' cells as hazards) kept per learner; the cells rarely repeat beyond this.
_PLANNING_CACHE = 64


def parse_seat(
    observation: Mapping[str, Any], index: int
) -> tuple[tuple[int, ...], int, int, int, list[int], np.ndarray]:
    """(joint, cell, proposed, t, answers before this seat (stop for learners that left), safe_mask) of a shield seat."""
    cell, proposed, t, mask = _own_view(observation)
    if "joint" in observation:
        joint = tuple(np.asarray(observation["joint"]).tolist())
        answers = np.asarray(observation["answers"])[:index].tolist()
        if DEPARTED in answers:
            answers = [STOP if a == DEPARTED else a for a in answers]
    else:  # the one-learner game keeps the two-player spaces
        joint, answers = (cell,), []
    return joint, cell, proposed, t, answers, mask


def _own_view(observation: Mapping[str, Any]) -> tuple[int, int, int, np.ndarray]:
    """(cell, proposed, t, safe_mask) of a shield seat: the part every decision reads."""
    try:
        own = observation["observation"]
        if own.__class__ is np.ndarray and own.ndim == 1:  # the game's own arrays: no conversions
            cell, proposed, t = own.tolist()
        else:
            cell, proposed, t = np.asarray(own).reshape(-1).tolist()
        mask = np.asarray(observation["safe_mask"])
    except (KeyError, TypeError, ValueError):
        raise ValueError(
            f"a k-learner shield observation is {{'observation': [cell, proposed, t], 'safe_mask': ..., ...}}, "
            f"got {observation!r}"
        ) from None
    return cell, proposed, t, mask


class JointFallbackShield:
    """The post-posed shield of one seat: the proposal if it is a safe answer, else ``fallback_answer``.

    Args:
        controller: the game's joint controller.
        index: the learner this shield answers for (0-based).
    """

    def __init__(self, controller: Any, index: int) -> None:
        self.controller = controller
        self.index = integer(index, "index", minimum=0, maximum=int(controller.n_learners) - 1)
        self.last_diagnostics: dict[str, Any] = {}

    def reset(self, *, seed: int | None = None) -> None:
        """Nothing to reset (the fallback is deterministic)."""

    def act(self, observation: Mapping[str, Any]) -> int:
        start = time.perf_counter()
        _, proposed, t, mask = _own_view(observation)
        if mask[proposed]:  # a safe proposal: the joint state and the answers before it are not needed
            applied, reason = proposed, "safe"
        else:
            joint, _, proposed, t, answers, mask = parse_seat(observation, self.index)
            applied, reason = int(self.controller.fallback_answer(joint, t, answers)), "replaced: unsafe"
        self.last_diagnostics = {"reason": reason, "planned": False, "seconds": time.perf_counter() - start}
        return applied

    def observe(self, outcome: Outcome) -> None:
        """The fallback shield learns nothing."""

    def __repr__(self) -> str:
        return f"JointFallbackShield(index={self.index})"


class JointPredictiveShield:
    """Algorithm 1 for one seat of the k-learner game.

    Args:
        controller: the game's joint controller (the safe answers, the joint safe set).
        arena: the joint world (its ``joint_step`` rule and ``learner_arena(i)``).
        learners: every learner of the game, in index order (their Q-tables
            give the greedy actions of the verified-safe check; learner
            ``index``'s sample model is what this shield plans on).
        index: the learner this shield answers for.
        config: :class:`~shieldgame.agents.PredictiveConfig` (N, K, α, γ, ε, seed).

    One decision at (joint, proposals, answers so far, t):

    1. Verified-safe check: the joint action "answers given, this proposal,
       the later learners' proposals", then every learner's greedy action on
       its own Q, for N + 1 joint steps along the one step rule; each joint
       action must be in the controller's safe set. If it holds the proposal
       is applied.
    2. Otherwise Q_W is planned on the learner's own sample model
       (:meth:`~shieldgame.agents.PredictiveShield.plan`) in the
       learner's own world with the other learners' next cells as hazards.
    3. ε-greedy on Q_W at the learner's cell, then the joint a_safe: the
       chosen action if it is a safe answer, else ``fallback_answer``. With
       the converged planner the greedy choice breaks exact ties of Q_W at
       random (the seat's generator), as the two-player predictive shield
       does: a converged window keeps the learner's ties between equally
       short routes.

    ``last_diagnostics``: ``reason``, ``planned``, ``chosen``, ``explored``,
    ``updates``, ``blocked`` (the cells treated as hazards), ``seconds``;
    after a converged planning phase also ``sweeps``, ``converged`` and
    ``change`` (the last sweep's largest change).
    """

    def __init__(
        self, controller: Any, arena: Any, learners: Sequence[Any], index: int, config: PredictiveConfig | None = None
    ) -> None:
        world = getattr(arena, "unwrapped", arena)
        k = int(controller.n_learners)
        if len(learners) != k:
            raise ValueError(f"the predictive shield needs all {k} learners of the game, got {len(learners)}")
        self.index = integer(index, "index", minimum=0, maximum=k - 1)
        config = PredictiveConfig() if config is None else config
        if not isinstance(config, PredictiveConfig):
            raise TypeError(f"config must be a PredictiveConfig, got {type(config).__name__}")
        if config.planning != "compiled":
            raise ValueError(
                "the k-learner predictive shield plans with the compiled planners (planning='compiled'), "
                f"got planning={config.planning!r}"
            )
        self.controller = controller
        self.world = world
        self.learners = list(learners)
        self.config = config
        self.rng = np.random.default_rng(config.seed)
        own = world.learner_arena(self.index)
        self._own_world = getattr(own, "unwrapped", own)
        self._model = SafetyModel.from_arena(self._own_world)
        self._moves = np.ascontiguousarray(self._model.successors[:, :, 0])
        self._hazard_times = int(self._own_world.hazards_constant_from)
        self._planners: OrderedDict[frozenset[int], PredictiveShield | None] = OrderedDict()
        self.last_diagnostics: dict[str, Any] = {}
        # Compiled now, not in the first decision: the learner's own world, nothing blocked.
        self._planner(frozenset())

    # -- protocol ------------------------------------------------------------
    def reset(self, *, seed: int | None = None) -> None:
        """Reseed the shield's generator if ``seed`` is given."""
        if seed is not None:
            self.rng = np.random.default_rng(seed)

    def observe(self, outcome: Outcome) -> None:
        """Nothing: each learner records its own transition in its own model."""

    def act(self, observation: Mapping[str, Any]) -> int:
        start = time.perf_counter()
        joint, cell, proposed, t, answers, mask = parse_seat(observation, self.index)
        proposals = np.asarray(observation.get("proposals", [proposed]), dtype=np.int64)
        applied, diag = self.decide(joint, proposed, t, answers, proposals, mask)
        diag["seconds"] = time.perf_counter() - start
        self.last_diagnostics = diag
        return applied

    # -- Algorithm 1, per seat -----------------------------------------------
    def decide(
        self,
        joint: tuple[int, ...],
        proposed: int,
        t: int,
        answers: Sequence[int],
        proposals: np.ndarray,
        mask: np.ndarray,
    ) -> tuple[int, dict[str, Any]]:
        """The applied action for this seat's proposal and the diagnostics (without timing)."""
        i = self.index
        first = self._first_joint_action(joint, answers, proposed, proposals)
        if mask[proposed] and self.verified_safe(joint, t, first):
            return proposed, {
                "reason": "verified safe",
                "planned": False,
                "chosen": proposed,
                "explored": False,
                "updates": 0,
                "blocked": (),
            }
        blocked = frozenset(
            int(self._moves[joint[j], first[j]]) for j in range(len(joint)) if j != i and joint[j] != DEPARTED
        )
        row, updates, convergence = self._planned_row(blocked, joint[i], t)
        explored, chosen = self._choose(row, proposed, len(mask))
        applied = chosen if mask[chosen] else int(self.controller.fallback_answer(joint, t, list(answers)))
        reason = (f"planned, {updates} updates" if row is not None else "no planning world (cell blocked)") + (
            " (explored)" if explored else ""
        )
        diag = {
            "reason": reason,
            "planned": row is not None,
            "chosen": chosen,
            "explored": explored,
            "updates": updates,
            "blocked": tuple(sorted(blocked)),
        }
        if convergence is not None:
            diag.update(sweeps=convergence.sweeps, converged=convergence.converged, change=convergence.change)
            if not convergence.converged:
                diag["reason"] += f" (sweep cap {self.config.max_sweeps} hit)"
        return applied, diag

    def _planned_row(self, blocked: frozenset[int], cell: int, t: int) -> tuple[np.ndarray | None, int, Any]:
        """(Q_W at ``cell``, the planning updates, the converged planner's record) in the world with ``blocked``
        as hazards; (None, 0, None) when there is no planning world or ``cell`` is outside its domain."""
        planner = self._planner(blocked)
        if planner is None or not planner.controller.in_domain(cell, t):
            return None, 0, None
        planner.rng = self.rng  # one seeded generator for the draws and the ε choice
        plan = planner.plan(cell, t)
        return np.asarray(plan.q_w[cell]), plan.updates, plan.convergence

    def _choose(self, row: np.ndarray | None, proposed: int, n_actions: int) -> tuple[bool, int]:
        """(explored, chosen): ε-greedy on Q_W (exact ties at random with the converged planner), else the proposal."""
        explored = bool(self.rng.random() < self.config.epsilon)
        if explored:
            return True, int(self.rng.integers(n_actions))
        if row is None:
            return False, proposed
        if self.config.planner == "converged":
            return False, argmax_random_ties(row, self.rng)
        return False, greedy_action(row)

    def verified_safe(self, joint: tuple[int, ...], t: int, first: tuple[int, ...]) -> bool:
        """The joint action ``first``, then every learner's greedy action, safe for N + 1 joint steps."""
        controller, world = self.controller, self.world
        action = first
        for step in range(self.config.horizon + 1):
            if all(c == DEPARTED for c in joint):
                return True
            if not controller.in_domain(joint, t + step) or not controller.is_safe_joint(joint, t + step, action):
                return False
            joint, _ = world.joint_step(joint, action, t + step)
            joint = tuple(int(c) for c in joint)
            action = self._greedy_joint(joint)
        return True

    def _first_joint_action(
        self, joint: tuple[int, ...], answers: Sequence[int], proposed: int, proposals: np.ndarray
    ) -> tuple[int, ...]:
        i = self.index
        action = []
        for j in range(len(joint)):
            if joint[j] == DEPARTED:
                action.append(STOP)
            elif j < i:
                action.append(int(answers[j]))
            elif j == i:
                action.append(int(proposed))
            else:
                p = int(proposals[j]) if j < len(proposals) else DEPARTED
                action.append(STOP if p == DEPARTED else p)
        return tuple(action)

    def _greedy_joint(self, joint: tuple[int, ...]) -> tuple[int, ...]:
        return tuple(
            STOP if c == DEPARTED else greedy_action(np.asarray(self.learners[j].q_values(c)))
            for j, c in enumerate(joint)
        )

    def _planner(self, blocked: frozenset[int]) -> PredictiveShield | None:
        """The single-agent predictive shield of this learner's world with ``blocked`` as hazards (cached)."""
        if blocked in self._planners:
            self._planners.move_to_end(blocked)
            return self._planners[blocked]
        cells = np.fromiter(blocked, dtype=np.int64, count=len(blocked))
        world = self._own_world

        def safe_at(time_step: int) -> np.ndarray:
            safe = ~np.asarray(world.hazards(time_step), dtype=bool)
            safe[cells] = False
            return safe

        spec = SafetySpec(safe_at, self._model.n_states, self._hazard_times)
        controller = SafetyController(self._model, spec, STOP)
        planner = None
        if controller.domain(0).any() or controller.domain(self._hazard_times).any():
            planner = PredictiveShield(controller, self.learners[self.index], self.config)
        self._planners[blocked] = planner
        if len(self._planners) > _PLANNING_CACHE:
            self._planners.popitem(last=False)
        return planner

    def __repr__(self) -> str:
        return f"JointPredictiveShield(index={self.index}, {self.config})"


def fallback_shields(controller: Any) -> dict[str, JointFallbackShield]:
    """One :class:`JointFallbackShield` per shield seat of a game over ``controller``."""
    k = int(controller.n_learners)
    return {name: JointFallbackShield(controller, i) for i, name in enumerate(shield_seats(k))}


def predictive_shields(
    controller: Any,
    arena: Any,
    learners: Sequence[Any],
    config: PredictiveConfig | None = None,
    *,
    seed: int | None = None,
) -> dict[str, JointPredictiveShield]:
    """One :class:`JointPredictiveShield` per seat; seat i's generator is seeded from (``seed``, i)."""
    k = int(controller.n_learners)
    config = PredictiveConfig() if config is None else config
    seeds = np.random.SeedSequence(seed).spawn(k) if seed is not None else [None] * k
    shields = {}
    for i, name in enumerate(shield_seats(k)):
        seat_config = config if seeds[i] is None else _with_seed(config, int(seeds[i].generate_state(1)[0]))
        shields[name] = JointPredictiveShield(controller, arena, learners, i, seat_config)
    return shields


def _with_seed(config: PredictiveConfig, seed: int) -> PredictiveConfig:
    from dataclasses import replace

    return replace(config, seed=seed)
