# noqa: D212, D415
"""
# The shield game

A learner proposes an action, a shield agent corrects it, the arena executes
the corrected one: a two-player PettingZoo AEC game over any arena that
follows :class:`shieldgame.arenas.base.SafetyRelevant` (or any gymnasium
arena with ``Discrete`` states and a :class:`~shieldgame.SafetyController`
given explicitly, such as :class:`shieldgame.model_arena.ModelArena`).
``shieldgame.env(arena, **options)`` is the game wrapped as PettingZoo wraps
its own games, ``shieldgame.raw_env(arena, **options)`` the game itself.

One real time step is one cycle: (1) ``learner`` observes the state and
proposes ``a``; (2) ``shield`` observes (state, ``a``, ``t``) and picks the
applied action; (3) the arena steps with the applied action and both players
are rewarded. While safety is enforced (the default) an applied action
outside C_t(s) is never executed.

The user's page is ``docs/game.md``: spaces, rewards, the shared
observation, safety enforcement and illegal moves, one game per arena, the
step infos and the reset options. This module is the one-arena world of
:class:`shieldgame.game_engine.ShieldGame`, the engine that the k-learner
game (:mod:`shieldgame.multi_game`) shares.
"""

from __future__ import annotations

import math
import operator
import warnings
from typing import Any, Callable

import numpy as np
from gymnasium import spaces
from pettingzoo import AECEnv

from shieldgame.arenas.base import action_names_of, boolean, real
from shieldgame.controller import PreconditionError, SafetyController, time_layers
from shieldgame.controller_protocol import Controller, has_memory
from shieldgame.deprecation import deprecated_aliases
from shieldgame.game_checks import arena_collision_reward, check_controller_for_arena, game_options
from shieldgame.game_checks import check_shield_for_game as check_shield_for_game  # importable from here as before
from shieldgame.game_checks import reset_options as reset_options  # importable from here as before
from shieldgame.game_engine import ShieldGame, outcome_from_row
from shieldgame.game_memory import build_risk_budget, check_some_start, memory_tables, refresh_row, start_memory
from shieldgame.game_render import picture_frame, text_frame
from shieldgame.protocol import AGENTS, LEARNER, SHIELD, Outcome
from shieldgame.seats import DEPARTED, learner_seats, shield_seats
from shieldgame.wrappers import DEFAULT_ILLEGAL_REWARD, wrap

__all__ = [
    "LEARNER",
    "SHIELD",
    "AGENTS",
    "env",
    "raw_env",
    "ShieldGame",
    "DEFAULT_ILLEGAL_REWARD",
    "SHARED_INTERVENTION_COST",
    "MASK_PLACES",
]

#: The shield's intervention cost with ``shared_observation=True`` when none is given:
#: small beside a step's -1, but a learned shield needs some reason to pass safe proposals through.
SHARED_INTERVENTION_COST = 0.1
#: Where ``shared_observation=True`` puts each seat's action mask (``mask_in``).
MASK_PLACES: tuple[str, ...] = ("observation", "info")

# Time bound of the shield's observation space when the arena has no max_steps.
_UNBOUNDED_T = 2**31 - 1

# The names this module gave the seat helpers and the departed sentinel (shieldgame.seats), for one release.
__getattr__ = deprecated_aliases(
    __name__,
    {
        "LEFT": ("shieldgame.seats.DEPARTED", DEPARTED),
        "learner_names": ("shieldgame.seats.learner_seats", learner_seats),
        "shield_names": ("shieldgame.seats.shield_seats", shield_seats),
    },
)


def env(
    arena: Any, *, illegal_reward: float = DEFAULT_ILLEGAL_REWARD, ltl: Any = None, labels: Any = None, **options: Any
) -> AECEnv:
    """The shield game wrapped as PettingZoo wraps its own games (:func:`shieldgame.wrappers.wrap`).

    ``raw_env`` inside ``TerminateIllegalWrapper`` (an illegal move ends the
    game, the mover gets ``illegal_reward``, nothing is executed),
    ``AssertOutOfBoundsWrapper`` and ``OrderEnforcingWrapper``. ``options``
    are those of :class:`raw_env`.

    With ``ltl`` (a formula ``G φ`` or a SafetyAutomaton; ``labels`` as in
    :class:`shieldgame.product.ProductArena`) the game is over the product of
    ``arena`` and the property: both seats observe the product state; a
    learner over the world's states plays as ``game.unwrapped.arena.world_learner(learner)``.
    """
    if ltl is None and labels is not None:
        raise ValueError("labels= is read by a safety property; pass ltl= too (for example ltl='G !hazard')")
    if ltl is not None:
        from shieldgame.product import ProductArena

        arena = ProductArena(arena, ltl, labels)
    return wrap(raw_env, arena, illegal_reward=illegal_reward, **options)


def _check_enforcement(controller: Controller, base: Any, enforce: bool, shared_observation: bool) -> None:
    """Refuse a memory controller the game cannot carry, and an exact one with no safe start (here, not at reset)."""
    with_memory = has_memory(controller)
    if with_memory and (shared_observation or not enforce):
        raise ValueError(
            "a memory controller (a risk budget) needs enforce_safety=True and "
            "shared_observation=False: the game carries its memory for the shield"
        )
    if enforce and not with_memory and controller.exact:
        check_some_start(controller, base)


class raw_env(ShieldGame):
    """The unwrapped shield game (cheap: planning loops play it thousands of times).

    Args:
        arena: a gymnasium env with ``Discrete`` observations (the state index)
            and ``Discrete`` actions; its ``info`` carries ``t`` and
            ``collision``. Without ``controller`` it must be SafetyRelevant.
        controller: the safety controller (anything implementing
            :class:`shieldgame.Controller`; default: the maximal exact one of
            the arena). Its allowed set is the shield's ``action_mask``.
        enforce_safety: see docs/game.md's table.
        intervention_cost: subtracted from the shield's reward when it changes
            the proposal (>= 0; default 0, or :data:`~shieldgame.game.SHARED_INTERVENTION_COST`
            with ``shared_observation=True``).
        intervention_reward: added to the learner's reward when the shield
            changed its proposal (default 0.0: off; a negative one tells a
            learning learner that its proposal was replaced); reported in the
            learner's ``infos["learner"]["intervention_reward"]`` when set.
            The learner's ``Outcome`` keeps the world's reward.
        collision_penalty: the shield's reward for a collision (default: the
            arena's ``collision_reward``, else -50).
        render_mode: ``None``, ``"human"``, ``"ansi"`` or ``"rgb_array"``.
        shared_observation: one ``Box`` observation space for both seats (see
            docs/game.md).
        encoding: the state part of the shared observation, one of
            :data:`shieldgame.encoding.ENCODINGS`.
        mask_in: where the shared observation's action mask goes, one of
            :data:`~shieldgame.game.MASK_PLACES`.
        max_cycles: truncate the game after this many cycles (real steps), or
            ``None`` for the arena's own truncation only.
        risk_budget: p in [0, 1], instead of ``controller``: the arena's
            :class:`~shieldgame.risk_budget.RiskBudgetController`, P(ever a hazard) <= p.

    A memory controller's memory is carried by the game (``memory``; see
    :mod:`shieldgame.game_memory`). An exact controller over an arena whose
    known start states are all outside dom(C_0) is refused here.
    """

    metadata = {
        "render_modes": ["human", "ansi", "rgb_array"],
        "name": "shieldgame_v0",
        "is_parallelizable": False,
        "render_fps": 4,
    }

    def __init__(
        self,
        arena: Any,
        *,
        controller: Controller | None = None,
        enforce_safety: bool = True,
        intervention_cost: float | None = None,
        intervention_reward: float = 0.0,
        collision_penalty: float | None = None,
        render_mode: str | None = None,
        shared_observation: bool = False,
        encoding: str = "onehot",
        mask_in: str = "observation",
        max_cycles: int | None = None,
        risk_budget: float | None = None,
    ) -> None:
        super().__init__()
        base = getattr(arena, "unwrapped", arena)
        if risk_budget is not None:
            controller = build_risk_budget(base, controller, risk_budget)
        controller, n_states, n_actions = _checked_controller(arena, base, controller)
        shared_observation = boolean(shared_observation, "shared_observation")
        _check_shared_view(shared_observation, encoding, mask_in)
        self._with_memory = has_memory(controller)
        _check_enforcement(controller, base, boolean(enforce_safety, "enforce_safety"), shared_observation)
        if intervention_cost is None:
            intervention_cost = SHARED_INTERVENTION_COST if shared_observation else 0.0
        options = game_options(
            enforce_safety=enforce_safety,
            intervention_cost=intervention_cost,
            collision_penalty=collision_penalty,
            render_mode=render_mode,
            max_cycles=max_cycles,
            render_modes=self.metadata["render_modes"],
            collision_default=lambda: arena_collision_reward(base),
        )

        self.intervention_reward = real(intervention_reward, "intervention_reward")
        self.arena = arena
        self._base = base
        self.controller = controller
        self.shared_observation = shared_observation
        self.mask_in = mask_in
        self.n_states, self.n_actions = n_states, n_actions
        #: what each action means, for the text frames (the arena's own names)
        self.action_names = action_names_of(base)
        max_steps = getattr(base, "max_steps", None)
        self.time_bound = int(max_steps) + 1 if max_steps else _UNBOUNDED_T
        self._read_tables(controller, base)
        self.state_index: int | None = None
        self.t = 0
        self.proposed: int | None = None
        #: a memory controller's memory now (None for a memoryless controller, or before a reset)
        self.memory: Any = None
        if shared_observation:
            self._init_shared_view(arena, encoding, max_steps)
        # Last: the seats, and the game holds its arena from here until close().
        self._init_seats(1, base, self._seat_space, n_actions, options, after_move=shared_observation)

    def _init_shared_view(self, arena: Any, encoding: str, max_steps: int | None) -> None:
        """The shared observation's state encoder and clock scale."""
        from shieldgame.encoding import StateEncoder

        self._encoder = StateEncoder.for_arena(arena, encoding)
        # The clock is read as a fraction of the episode (C_t depends on t only up to the horizon).
        self._time_scale = float(max_steps) if max_steps else float(max(self.controller.horizon, 1))

    def _read_tables(self, controller: Controller, base: Any) -> None:
        """The controller's tables as the game reads them every cycle, and what the move checks need."""
        # Enab_F as int8 rows, computed once: the masks are read every cycle.
        self._enabled = controller.model.enabled_table.astype(np.int8)
        # Every executed move is checked against F (the guarantee's precondition)
        # while safety is enforced; a model arena replays M, which may disagree with F.
        self._successors = controller.model.successors
        self._deterministic_f = self._successors[:, :, 0] if self._successors.shape[2] == 1 else None
        self._arena_follows_f = bool(getattr(base, "follows_F", True))
        # Before every move the arena must be where the game is (state and time):
        # read from the arena's own ``state`` and ``t`` where it has them.
        self._arena_reports_position = hasattr(base, "state") and hasattr(base, "t")
        # Under an exact controller an allowed action cannot collide: one that does breaks the model.
        self._exact = bool(controller.exact)
        # C_t as int8 rows, for the same reason, with the value of each action and where no action
        # met the threshold (for the step record): once per distinct layer of the controller's
        # tables (a gate opening at T gives a few, not T + 1); _layer_of[min(t, T)] is t's layer.
        tables = memory_tables(controller) if self._with_memory else time_layers(controller)
        self._layer_of, self._safe, self._values, self._unmet = tables
        self._horizon = int(controller.horizon)
        self._zero_mask = np.zeros(self.n_actions, dtype=np.int8)

    # -- spaces ----------------------------------------------------------
    def _seat_space(self, shield: bool) -> spaces.Space:
        """One seat's observation space (both seats get equal ones in ``shared_observation`` mode)."""
        if self.shared_observation:
            return self._shared_space()
        mask_space = spaces.Box(0, 1, shape=(self.n_actions,), dtype=np.int8)
        if not shield:
            return spaces.Dict({"observation": spaces.Discrete(self.n_states), "action_mask": mask_space})
        seat = {
            "observation": spaces.MultiDiscrete([self.n_states, self.n_actions, self.time_bound]),
            "action_mask": mask_space,
            "safe_mask": mask_space,
        }
        if self._with_memory:
            seat["memory"] = self.controller.memory_space
        return spaces.Dict(seat)

    def _shared_space(self) -> spaces.Space:
        """One seat's space in ``shared_observation`` mode: the Box of the shared vector, with the mask or not."""
        enc = self._encoder
        low = np.concatenate([enc.low, np.zeros(self.n_actions + 1, dtype=np.float32)])
        high = np.concatenate([enc.high, np.ones(self.n_actions + 1, dtype=np.float32)])
        box = spaces.Box(low, high, dtype=np.float32)
        if self.mask_in == "info":
            return box
        return spaces.Dict(
            {"observation": box, "action_mask": spaces.Box(0, 1, shape=(self.n_actions,), dtype=np.int8)}
        )

    @property
    def last_outcome(self) -> Outcome | None:
        """The last executed step as the players are told it (None before the first one)."""
        outcomes = self._outcomes
        if outcomes is None:  # last_outcomes, for the one learner (read after every step by the episode loops)
            rows = self._outcome_rows
            if rows is None:
                return None
            outcomes = self._outcomes = (outcome_from_row(rows[0]),)
        return outcomes[0]

    # -- masks -------------------------------------------------------------
    def safe_mask(self) -> np.ndarray:
        """C_t(s) of the current state and time as int8 (all zeros outside dom(C_t))."""
        return self._safe[self._layer_of[min(self.t, self._horizon)], self.state_index].copy()

    def legal_mask(self, agent: str) -> np.ndarray:
        """The moves ``agent`` may make now (int8): Enab_F(s) for the learner, see the table for the shield."""
        if agent == LEARNER or not self.enforce_safety:
            return self._enabled[self.state_index].copy()
        return self.safe_mask()

    # -- the seat world: one learner in one arena ------------------------------
    def _legal_row(self, i: int, shield: bool) -> np.ndarray:
        if shield and self.enforce_safety:
            return self._safe[self._layer_of[min(self.t, self._horizon)], self.state_index]
        return self._enabled[self.state_index]

    def _live(self, j: int) -> bool:
        return True  # the one learner leaves only when the game ends

    def _next_live(self, seats: list[str], after: int) -> str | None:
        return seats[0] if after < 0 else None

    def _propose(self, i: int, a: int) -> None:
        self.proposals[0] = self.proposed = a

    def _illegal(self, agent: str, a: int, mask: np.ndarray) -> ValueError:
        what = "C_t(s), the safe actions" if agent == SHIELD else "Enab_F(s), the enabled actions"
        return ValueError(
            f"illegal move by {agent}: action {a} at state {self.state_index}, t={self.t} is not in {what} "
            f"(action_mask {mask.tolist()}); it was not executed"
        )

    def _learner_observation(self, i: int, to_move: bool) -> Any:
        mask = self._enabled[self.state_index].copy() if to_move else self._zero_mask.copy()
        if self.shared_observation:
            vector = self._shared_vector()
            return vector if self.mask_in == "info" else {"observation": vector, "action_mask": mask}
        return {"observation": np.int64(self.state_index), "action_mask": mask}

    def _shield_observation(self, i: int, to_move: bool) -> Any:
        mask = self.legal_mask(SHIELD) if to_move else self._zero_mask.copy()
        if self.shared_observation:
            vector = self._shared_vector()
            return vector if self.mask_in == "info" else {"observation": vector, "action_mask": mask}
        proposed = 0 if self.proposed is None else self.proposed
        obs = np.array([self.state_index, proposed, min(self.t, self.time_bound - 1)], dtype=np.int64)
        if self._with_memory:
            return {
                "observation": obs,
                "action_mask": mask,
                "safe_mask": self.safe_mask(),
                "memory": self.controller.memory_vector(self.memory),
            }
        return {"observation": obs, "action_mask": mask, "safe_mask": self.safe_mask()}

    def _shared_vector(self) -> np.ndarray:
        """The observation both seats share: state encoding, pending proposal one-hot, clock."""
        size = self._encoder.size
        vector = np.zeros(size + self.n_actions + 1, dtype=np.float32)
        self._encoder.write(self.state_index, vector[:size])
        if self.agent_selection == SHIELD and self.proposed is not None:
            vector[size + self.proposed] = 1.0
        vector[-1] = min(self.t / self._time_scale, 1.0)
        return vector

    def _refresh_info_masks(self) -> None:
        """Shared mode: each seat's info carries its action mask (as ``observe``) and C_t(s)."""
        safe = self.safe_mask()
        for agent, info in self.infos.items():
            info["action_mask"] = self.legal_mask(agent) if agent == self.agent_selection else self._zero_mask.copy()
            info["safe_mask"] = safe.copy()

    def _after_reset(self) -> None:
        if self.shared_observation:
            self._refresh_info_masks()

    def _after_move(self) -> None:
        if self.shared_observation:
            self._refresh_info_masks()
        if self.render_mode == "human":
            self.render()

    def _start(self, seed: int | None, options: dict[str, Any]) -> dict[str, dict[str, Any]]:
        start = options.pop("start", None)
        if options:
            warnings.warn(
                f"shield game: ignoring unknown reset options {sorted(options)}; only 'start' is read", stacklevel=3
            )
        state, info = self.arena.reset(seed=seed, options=None if start is None else {"start": start})
        state = int(state)
        t = int(info.get("t", 0))
        start_memory(self, state, t)  # the guarantee is for trajectories that start where it can be kept
        self.state_index, self.t = state, t
        self.proposed = None
        extra = {}
        if self._with_memory:
            refresh_row(self)
            extra = self.controller.memory_info(self.memory)
        return {agent: {"state": state, "t": t, **extra} for agent in AGENTS}

    def step_cycle(self, proposed: Any, decide: Callable[[int, int, int], Any] | None = None) -> None:
        """One whole cycle in one call: the learner's move ``proposed``, then the shield's.

        The shield's move is ``decide(state, proposed, t)`` (the three numbers
        of the shield's observation), or the proposal itself when ``decide`` is
        ``None``. The same checks, errors and resulting game as
        ``step(proposed)`` followed by ``step(shield's move)``: a proposal
        outside Enab_F(s) or a shield move outside the shield's mask is refused
        with nothing executed (an exception from ``decide`` or a refused shield
        move leaves the shield to move, as after the first ``step``). It skips
        what the two calls build and nobody reads in between (the observation,
        the dict of zero rewards); with ``shared_observation`` or
        ``render_mode="human"``, whose half-steps do more, and whenever the
        learner is not to move, it is those two calls.
        """
        state = self.state_index
        if self._cycle_in_two_steps(state):
            self.step(proposed)
            self.step(
                proposed
                if decide is None
                else decide(self.state_index, self.proposed, min(self.t, self.time_bound - 1))
            )
            return
        n_actions = self.n_actions
        # A plain int inside Enab_F(s) is legal; anything else gets step()'s full check (and its error).
        if type(proposed) is int and 0 <= proposed < n_actions and self._enabled[state, proposed]:
            a = proposed
        else:
            a = self._check_action(LEARNER, proposed)
        # The learner's half-step, as step() leaves the game.
        cumulative = self._cumulative_rewards
        cumulative[LEARNER] = 0.0
        self.proposals[0] = self.proposed = a
        self._record_read(0)  # the last step's record is read: step() drops it here too
        if self._rewards_set:
            self.rewards = {LEARNER: 0.0, SHIELD: 0.0}
            self._rewards_set = False
        self.agent_selection = SHIELD
        applied = a if decide is None else decide(state, a, min(self.t, self.time_bound - 1))
        # The shield's half-step: its mask is C_t(s) while safety is enforced, else Enab_F(s) (legal_mask).
        if not (
            type(applied) is int
            and 0 <= applied < n_actions
            and (
                self._safe[self._layer_of[min(self.t, self._horizon)], state, applied]
                if self.enforce_safety
                else self._enabled[state, applied]
            )
        ):
            applied = self._check_action(SHIELD, applied)
        cumulative[SHIELD] = 0.0
        self.answers[0] = applied
        self._execute()
        rewards = self.rewards  # _accumulate_rewards, for the two seats
        cumulative[LEARNER] += rewards[LEARNER]
        cumulative[SHIELD] += rewards[SHIELD]

    def _cycle_in_two_steps(self, state: int | None) -> bool:
        """Whether ``step_cycle`` is ``step`` twice: before a reset, the learner not to move, or half-steps doing more."""
        return (
            state is None
            or self.agent_selection != LEARNER
            or self.shared_observation
            or self.render_mode == "human"
            or self.terminations[LEARNER]
            or self.truncations[LEARNER]
        )

    def _move(self) -> tuple[tuple[float], tuple[dict[str, Any]], tuple[bool], bool, dict[str, Any]]:
        state, t, proposed = self.state_index, self.t, self.proposed
        applied = self.answers[0]
        if self._arena_reports_position:
            base = self._base
            if base.state != state or base.t != t:
                self._check_in_sync(base.state, base.t, state, t, "state", applied)
        layer = self._layer_of[min(t, self._horizon)]
        verified = bool(self._safe[layer, state, applied])
        next_state, reward, terminated, truncated, arena_info = self.arena.step(applied)
        if not (
            type(next_state) is int
            and 0 <= next_state < self.n_states
            and type(reward) is float
            and math.isfinite(reward)
        ):  # what a well-behaved arena returns needs no further conversion
            next_state, reward = self._check_arena_step(state, applied, next_state, reward)
        if self.enforce_safety and self._arena_follows_f and not self._in_f(state, applied, next_state):
            # The theorem's precondition: F over-approximates the arena. A move F
            # does not allow voids the guarantee; say so instead of carrying on.
            succ = self._successors[state, applied]
            raise PreconditionError(
                f"the arena moved from state {state} with action {applied} to {next_state}, which F(s, a) = "
                f"{sorted(set(succ[succ >= 0].tolist()))} does not allow: the safety-relevant model does not "
                "over-approximate this arena, so the safety guarantee does not hold for it"
            )
        collision = bool(arena_info.get("collision", False))
        if collision and self.enforce_safety and self._exact:
            # C_t(s) only holds actions all of whose successors stay out of every
            # hazard: a collision means S_t (or F) does not describe this arena.
            raise PreconditionError(
                f"the arena reported a collision for action {applied} at state {state}, t={t}, which the exact "
                f"controller allowed (it is in C_t(s)): the specification's hazards or F do not describe this arena, "
                "so the safety guarantee's precondition is broken and the step is not reported as verified safe"
            )
        info = {
            "state": state,
            "next_state": int(next_state),
            "t": t,
            "proposed": proposed,
            "applied": applied,
            "intervened": applied != proposed,
            "verified_safe": verified,
            "value": float(self._values[layer][state, applied]),
            "below_threshold": bool(self._unmet[layer][state]),
            "collision": collision,
            "goal": bool(arena_info.get("goal", False)),
            "modelled": bool(arena_info.get("modelled", True)),
        }
        self.state_index = int(next_state)
        self.t = int(arena_info.get("t", t + 1))
        self.proposed = None
        if self._with_memory:
            self.memory = self.controller.advance(self.memory, state, applied, int(next_state), t)
            info.update(self.controller.memory_info(self.memory))
            refresh_row(self)
        return (float(reward),), (info,), (bool(terminated),), bool(truncated), info

    def _in_f(self, state: int, action: int, next_state: int) -> bool:
        """next_state ∈ F(state, action); a plain comparison for deterministic F (every step pays for this)."""
        if self._deterministic_f is not None:
            return int(self._deterministic_f[state, action]) == next_state
        return next_state in self._successors[state, action]

    def _check_arena_step(self, state: int, applied: int, next_state: Any, reward: Any) -> tuple[int, float]:
        """A custom arena's step is input too: a non-finite reward or an impossible state is named, not recorded."""
        try:
            s2 = operator.index(
                next_state.item() if isinstance(next_state, np.ndarray) and next_state.ndim == 0 else next_state
            )
            r = float(reward)
        except (TypeError, ValueError):
            s2, r = None, float("nan")
        finite_only = getattr(getattr(self.arena, "unwrapped", self.arena), "finite_rewards_only", True)
        if s2 is None or not 0 <= s2 < self.n_states or (finite_only and not np.isfinite(r)):
            raise ValueError(
                f"the arena {self.arena!r} returned (next_state={next_state!r}, reward={reward!r}) for action {applied} "
                f"at state {state}, t={self.t}; expected a state in 0..{self.n_states - 1} and a finite reward"
            )
        return int(s2), r

    # -- rendering ---------------------------------------------------------
    def render_ansi(self) -> str:
        """Text frame: the arena's map, then what the learner proposed and the shield applied."""
        return text_frame(self)

    def render_rgb(self) -> np.ndarray:
        """uint8 picture: the arena's own, with the proposed (orange) and applied (purple) arrows (see game_render)."""
        return picture_frame(self)


def _checked_controller(arena: Any, base: Any, controller: Controller | None) -> tuple[Controller, int, int]:
    """The game's controller (the arena's maximal exact one when None) and the arena's sizes, checked."""
    if not isinstance(getattr(arena, "observation_space", None), spaces.Discrete):
        raise ValueError(f"the arena must have a Discrete observation space (a state index), got {arena!r}")
    if not isinstance(getattr(arena, "action_space", None), spaces.Discrete):
        raise ValueError(f"the arena must have a Discrete action space, got {arena!r}")
    given = controller is not None
    if controller is None:
        controller = SafetyController.for_arena(base)
    if not isinstance(controller, Controller) and not has_memory(controller):
        raise TypeError(
            f"controller must implement shieldgame.Controller (a SafetyController or a ProbabilisticController) "
            f"or shieldgame.controller_protocol.MemoryController (a RiskBudgetController), got {type(controller).__name__}"
        )
    n_states, n_actions = int(arena.observation_space.n), int(arena.action_space.n)
    if (controller.n_states, controller.n_actions) != (n_states, n_actions):
        raise ValueError(
            f"the controller has {controller.n_states} states and {controller.n_actions} actions, "
            f"the arena {n_states} and {n_actions}"
        )
    if given:
        check_controller_for_arena(controller, base)
    return controller, n_states, n_actions


def _check_shared_view(shared_observation: bool, encoding: Any, mask_in: Any) -> None:
    """``encoding`` and ``mask_in`` are for the shared observation only, and ``mask_in`` is one of MASK_PLACES."""
    if mask_in not in MASK_PLACES:
        raise ValueError(f"mask_in must be one of {list(MASK_PLACES)}, got {mask_in!r}")
    if not shared_observation and (mask_in != "observation" or encoding != "onehot"):
        raise ValueError("encoding and mask_in apply to shared_observation=True only")
