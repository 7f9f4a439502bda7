# noqa: D212, D415
"""
# The shielded Gymnasium view

``ShieldedEnv(arena, shield=..., mode=...)`` is the shield game seen from the
learner's seat: a plain ``gymnasium.Env`` that any single-agent library
(Stable-Baselines3, sb3-contrib's MaskablePPO, CleanRL, ...) can train on,
while the shield seat is filled by a shield player (for example
``FallbackShield(SafetyController.for_arena(arena))``) or left empty (``None``:
the unshielded baseline). Every ``step`` is one cycle of the game in
:mod:`shieldgame.game`: the learner's action is the proposal, the shield
player picks the applied action, the game checks it against C_t(s) and the
arena executes it. The view re-implements none of the rules; with a shield in
the seat the game refuses (``ValueError``, nothing executed) any applied
action outside C_t(s), whatever the shield or the learner do.

| Creation           | ``ShieldedEnv(arena, shield=None, mode="correct", observation="index", time=False, credit="both", intervention_reward=0.0)`` |
|--------------------|---------------------------------------------------------------------------------------|
| Actions            | ``Discrete(A)``, the arena's actions (up, down, left, right, stop in grid arenas)       |
| Observations       | ``"index"``: ``Discrete(S)``; ``"onehot"``: ``Box(0, 1, (S,))``; ``"rowcol"``: ``Box(0, 1, (2,))`` (grids) |
| ``time=True``      | appends ``min(t, T) / T`` (``Box``) or ``min(t, T)`` (``"index"`` becomes ``MultiDiscrete([S, T + 1])``), ``T`` the arena's ``max_steps`` |
| Reward             | the arena's reward of the executed (applied) step, plus ``intervention_reward`` when the shield replaced the proposal |
| Termination        | the arena terminates (goal, collision); truncation: the arena's ``max_steps``          |
| Modes              | ``"correct"``: any action, the shield corrects; ``"mask"``: ``action_masks()`` is C_t(s) |

## Modes

``mode="correct"``: the learner acts on the whole action space and the shield
replaces what is unsafe. ``info`` of every step is the game's step record
(``proposed``, ``applied``, ``intervened``, ``collision``, ``verified_safe``,
``state``, ``next_state``, ``t``, ``goal``, ``modelled``), with
``info["shielded"]`` (in ``reset``'s info too): whether a shield is in the
seat (the ``repr`` says it as well). A third-party
learner stores its own action, the proposal, with the outcome (proposal
credit).

## Reward and credit

The reward is the world's (``info["world_reward"]``) plus
``intervention_reward`` on a step where the shield replaced the proposal
(``info["intervention_reward"]``, 0.0 on every other step). The term is off
(0.0) by default; a negative one tells any learner, on-policy ones included,
that its proposal was replaced, so it learns to propose safe moves.

``credit`` (``"applied"``, ``"proposed"`` or ``"both"``, :mod:`shieldgame.credit`)
and ``proposal_penalty`` say which transitions the learner should store for
the step: ``info["credited"]`` lists them as ``(action, reward)`` pairs, each
with the step's observation, next observation and ending. The applied
action is credited with the world's reward, the proposal with the step's
reward (minus ``proposal_penalty`` under ``"both"``). A learner that stores
its own action with the step's reward has proposal credit whatever the
view says; :class:`shieldgame.agents.sb3_credit.CreditReplayBuffer` makes an
off-policy Stable-Baselines3 learner (DQN) store ``info["credited"]`` instead.

``mode="mask"``: :meth:`ShieldedEnv.action_masks` returns C_t(s) as a bool
array (sb3-contrib's convention: MaskablePPO finds it through ``env_method``
in vector envs) and ``info["action_mask"]`` carries the same mask for the new
state. Without a shield the mask is Enab_F(s) (every enabled action), so the
unshielded baseline trains with the same algorithm. An action outside the
mask is still corrected by the shield, never executed as it is.

In both modes ``info["action_mask"]`` and ``action_masks()`` are the mask of
the mode (``"correct"``: Enab_F(s), the whole enabled action space).

## The recorded sample model

Every real transition is recorded in ``ShieldedEnv.sample_model`` (a
:class:`shieldgame.sample_model.SampleModel`, kept across episodes), so the predictive
shield can plan for a learner that keeps no model of its own (see
:mod:`shieldgame.agents.adapters`). It records ``(s, applied) -> (r, s')``
with the world's reward, the transition that happened, which is what the
predictive shield's planning reads, whatever the credit. Pass
``sample_model=`` to record into an existing model (a deployed learner's,
Algorithm 1 line 16).

## The risk budget

``ShieldedEnv(arena, risk_budget=p)`` keeps P(the episode ever enters a
hazard) <= p (:mod:`shieldgame.risk_budget`): the game carries the remaining
budget, the seat holds the fallback shield over it unless ``shield`` is
given, ``info`` has ``risk_budget`` and ``steps_left``, and
``observe_budget=True`` shows the learner the budget
(:mod:`shieldgame.memory_view`). An infeasible budget is refused here.

## The registered id

``gymnasium.make("shieldgame/Shielded-v0", arena=..., ...)`` builds the view
through :func:`shieldgame.agents.make_shielded_env`, which is safe by default:
without ``shield=`` the seat holds the fallback shield over the arena's
maximal controller. It takes shield names (``"fallback"``, ``"predictive"``
with ``learner=``, ``"none"`` for the unshielded baseline) or a shield player.
``ShieldedEnv(arena)`` itself keeps ``shield=None``: the unshielded baseline.

## Arenas and vector envs

``arena`` is an arena name (built with ``shieldgame.arenas.make(name,
phase=phase)``) or an arena object, which the view's game then owns: each
view has its own arena, so a vector-env factory builds one per env, for
example ``DummyVecEnv([lambda: ShieldedEnv("paper-obstacle", ...)] * 4)``.
The game's controller is ``controller`` if given, else the maximal
controller of the arena, built here; a shield whose own controller disagrees
with it is refused by the game at its first unsafe move, never obeyed.
"""

from __future__ import annotations

import operator
from typing import Any, Mapping

import gymnasium
import numpy as np
from gymnasium import spaces

from shieldgame.arenas.base import integer, real
from shieldgame.controller import SafetyController, time_layers
from shieldgame.controller_protocol import has_memory
from shieldgame.credit import CREDITS as _CREDITS
from shieldgame.credit import DEFAULT_CREDIT, DEFAULT_PROPOSAL_PENALTY, credit_rule
from shieldgame.credit import proposal_penalty as _penalty
from shieldgame.deprecation import deprecated_aliases
from shieldgame.encoding import OBSERVATIONS, Encoding, _choice
from shieldgame.memory_view import DEFAULT_BUDGET_BINS, BudgetObservation, MemoryFallback
from shieldgame.protocol import LEARNER
from shieldgame.sample_model import SampleModel

__all__ = ["ShieldedEnv", "Encoding", "MODES", "OBSERVATIONS"]

MODES = ("correct", "mask")

# The credit rules are shieldgame.credit's, for every place a learner learns; the name this module had, for one release.
__getattr__ = deprecated_aliases(__name__, {"CREDITS": ("shieldgame.credit.CREDITS", _CREDITS)})


def _check_view_args(shield: Any, render_mode: str | None, render_modes: list[str]) -> None:
    """Refuse a render mode the view has not and a shield that is not a player."""
    if render_mode is not None and render_mode not in render_modes:
        raise ValueError(f"render_mode must be None or one of {render_modes}, got {render_mode!r}")
    if shield is not None and not all(callable(getattr(shield, m, None)) for m in ("reset", "act", "observe")):
        raise TypeError(
            f"shield must be a player with reset, act and observe (for example FallbackShield(controller)) "
            f"or None for the unshielded baseline, got {type(shield).__name__}"
        )


def _named_arena(arena: Any, phase: str, arena_options: Mapping[str, Any] | None) -> Any:
    """The arena of a name (with its phase and options), or the arena object itself (no options)."""
    if isinstance(arena, str):
        from shieldgame import arenas

        return arenas.make(arena, phase=phase, **dict(arena_options or {}))
    if arena_options:
        raise ValueError("arena_options apply to a named arena; configure an arena object when building it")
    return arena


def _checked_sample_model(sample_model: SampleModel | None, n_states: int, n_actions: int) -> SampleModel:
    """The view's sample model: a new one, or the given one if it is over (n_states, n_actions)."""
    if sample_model is None:
        return SampleModel(n_states, n_actions)
    if not isinstance(sample_model, SampleModel) or (sample_model.n_states, sample_model.n_actions) != (
        n_states,
        n_actions,
    ):
        raise ValueError(
            f"sample_model must be a SampleModel over ({n_states}, {n_actions}) (states, actions), got {sample_model!r}"
        )
    return sample_model


class ShieldedEnv(gymnasium.Env):
    """The shield game as a single-agent ``gymnasium.Env`` for the learner's seat.

    Args:
        arena: an arena name (see ``shieldgame.arenas.names()``) or an arena
            object (a SafetyRelevant gymnasium env); the view's game owns it.
        shield: the shield player (``reset``/``act``/``observe``, acting on the
            game's shield observation), or ``None`` for the unshielded baseline
            (the proposal is applied; the game records collisions). A shield
            that also offers ``act_on(state, proposed, t)``, the answer ``act``
            gives on the observation ``[state, proposed, t]`` (the fallback and
            pass-through shields do), is asked through it, so the cycle runs
            in one game call without building that observation; a subclass
            that overrides ``act`` alone is asked through its ``act``.
        mode: ``"correct"`` or ``"mask"`` (see the module docstring).
        observation: ``"index"``, ``"onehot"`` or ``"rowcol"``.
        time: append the time step to the observation (worlds whose hazards
            change with time, such as the gate).
        credit: ``"applied"``, ``"proposed"`` or ``"both"``: the transitions
            ``info["credited"]`` lists for the learner to store (module docstring).
        proposal_penalty: under ``"both"``, subtracted from the replaced
            proposal's reward in ``info["credited"]`` (>= 0).
        intervention_reward: added to the reward of a step where the shield
            replaced the proposal (default 0.0: off); reported in
            ``info["intervention_reward"]``, apart from ``info["world_reward"]``.
        phase: the phase of a named arena (``"train"`` or ``"test"``).
        controller: the game's safety controller (default: the arena's maximal one).
        sample_model: record into this model instead of a new one.
        render_mode: ``None``, ``"ansi"`` or ``"rgb_array"`` (the game's frames).
        arena_options: options for a named arena (``max_steps``, ...).
        ltl: a safety property (a formula ``G φ`` over the arena's labels, or a
            SafetyAutomaton): the view's game is over the product of the arena
            and the property, whose violations are its collisions
            (docs/properties.md); None: the arena's hazards.
        labels: the user's labels for ``ltl`` (override or add to the arena's).
        learner_sees: with ``ltl``, what the learner's observation encodes:
            ``"world"`` (the world state, default) or ``"product"`` (the
            product state, which includes the automaton state).
        risk_budget: p in [0, 1]: the game's controller is the arena's
            :class:`shieldgame.risk_budget.RiskBudgetController` (P(the episode
            ever enters a hazard) <= p), and the shield seat holds the fallback
            shield over it unless ``shield`` is given.
        observe_budget: append the remaining risk budget to the observation
            (:mod:`shieldgame.memory_view`; ``"index"``: as one of
            ``budget_bins`` bins of [0, p]).
    """

    metadata = {"render_modes": ["ansi", "rgb_array"], "render_fps": 4}

    def __init__(
        self,
        arena: Any,
        shield: Any = None,
        *,
        mode: str = "correct",
        observation: str = "index",
        time: bool = False,
        credit: str = DEFAULT_CREDIT,
        proposal_penalty: float = DEFAULT_PROPOSAL_PENALTY,
        intervention_reward: float = 0.0,
        phase: str = "train",
        controller: SafetyController | None = None,
        sample_model: SampleModel | None = None,
        render_mode: str | None = None,
        arena_options: Mapping[str, Any] | None = None,
        ltl: Any = None,
        labels: Any = None,
        learner_sees: str = "world",
        risk_budget: float | None = None,
        observe_budget: bool = False,
        budget_bins: int = DEFAULT_BUDGET_BINS,
    ) -> None:
        from shieldgame.game import raw_env  # loads PettingZoo, only when a view is built
        from shieldgame.game_checks import check_shield_for_game

        self.mode = _choice("mode", mode, MODES)
        self.credit = credit_rule(credit)
        self.proposal_penalty = _penalty(proposal_penalty)
        self.intervention_reward = real(intervention_reward, "intervention_reward")
        _choice("observation", observation, OBSERVATIONS)
        _check_view_args(shield, render_mode, self.metadata["render_modes"])
        arena = _named_arena(arena, phase, arena_options)
        arena, seen_arena, self._seen = _with_property(arena, ltl, labels, learner_sees)
        # The game validates the arena and controller and owns the arena from here on.
        memory = _carries_memory(controller, risk_budget)  # the game carries a memory: always shielded
        self.game = raw_env(
            arena,
            controller=controller,
            enforce_safety=shield is not None or memory,
            render_mode=render_mode,
            risk_budget=risk_budget,
        )
        shield = _seat_shield(self.game, shield, memory)
        try:
            check_shield_for_game(self.game, shield)
            self.encoding = Encoding.for_arena(seen_arena, observation, time=time)
            self._budget_view = _budget_view(self.game, self.encoding, observe_budget, budget_bins)
        except ValueError:
            self.game.close()  # refused: the arena is free again
            raise
        self.shield = shield
        n_actions = self.game.n_actions
        self.sample_model = _checked_sample_model(sample_model, self.game.n_states, n_actions)
        self.observation_space = (self._budget_view or self.encoding).space
        self.action_space, self.render_mode = spaces.Discrete(n_actions), render_mode
        self._read_masks(shield is not None, memory)
        self._act_on = _with_memory(self.game, shield, _decision_of(shield), memory)
        self._n_actions = n_actions
        self._done = True

    def _read_masks(self, shielded: bool, memory: bool) -> None:
        """The learner's masks, read from the game's controller once.

        C_t(s) in mask mode with a shield, stored once per distinct layer of
        the controller (a gate opening at T = 100 gives a few layers, not
        T + 1), Enab_F(s) otherwise; _mask_layer_of[min(t, T)] is t's layer
        (copied per step). A memory controller's mask is the game's, cycle by cycle.
        """
        ctrl = self.game.controller
        self._live_mask = memory and self.mode == "mask"
        if self.mode == "mask" and shielded and not memory:
            layers = time_layers(ctrl)
            self._mask_layer_of = layers.layer_of
            self._masks = layers.allowed.astype(bool)
        else:
            self._mask_layer_of = np.zeros(1, dtype=np.int64)
            self._masks = np.asarray(ctrl.model.enabled_table, dtype=bool)[None]
        self._mask_horizon = len(self._mask_layer_of) - 1

    # -- what the view is made of -------------------------------------------
    @property
    def arena(self) -> Any:
        """The arena the view's game owns."""
        return self.game.arena

    @property
    def controller(self) -> SafetyController:
        """The game's safety controller (the C_t that every applied action is checked against)."""
        return self.game.controller

    @property
    def state(self) -> int | None:
        """The current state index (``None`` before the first reset)."""
        return self.game.state_index

    @property
    def t(self) -> int:
        """The current time step."""
        return self.game.t

    def action_masks(self) -> np.ndarray:
        """The learner's mask now, as bool (A,): C_t(s) in mask mode with a shield, else Enab_F(s)."""
        if self.game.state_index is None:
            raise RuntimeError("action_masks() called before reset()")
        return self._mask()

    def _mask(self) -> np.ndarray:
        game = self.game
        if self._live_mask:
            return game.safe_mask().astype(bool)
        return self._masks[self._mask_layer_of[min(game.t, self._mask_horizon)], game.state_index].copy()

    # -- gymnasium API ----------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        """Start an episode; ``options={"start": cell}`` picks the start state.

        ``seed`` is None or an integer >= 0 (a bool, numpy's or Python's, is
        neither), ``options`` None or a dict; anything else raises before any work.
        """
        from shieldgame.game_checks import reset_options

        seed = None if seed is None else integer(seed, "seed", minimum=0)
        options = reset_options(options)
        super().reset(seed=seed)
        self.game.reset(seed=seed, options=options)
        if self.shield is not None:
            # The shield's own generator gets a seed of its own, derived from the episode's.
            shield_seed = None if seed is None else int(np.random.SeedSequence([int(seed), 1]).generate_state(1)[0])
            self.shield.reset(seed=shield_seed)
        self._done = False
        game = self.game
        info = {
            "state": game.state_index,
            "t": game.t,
            "action_mask": self._mask(),
            "shielded": self.shield is not None,
        }
        if game.memory is not None:
            info.update(game.controller.memory_info(game.memory))
        return self._observe(game.state_index, game.t), info

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        """One cycle of the game: ``action`` is the proposal; the shield picks the applied action."""
        if self._done:
            raise RuntimeError("step() called before reset() or after the episode ended; call reset()")
        game = self.game
        # A plain int in range is what learners pass; anything else goes through the full conversion.
        proposed = (
            action if type(action) is int and 0 <= action < self._n_actions else _action_index(action, self._n_actions)
        )
        shield = self.shield
        try:
            if shield is None or self._act_on is not None:
                # One call for the whole cycle: the learner's move (refused if not enabled: nothing changes),
                # then the shield's answer to [state, proposed, t] without the observation being built (the
                # proposal itself when unshielded, where the game runs with enforce_safety=False).
                # The game refuses an applied action outside C_t(s): ValueError, nothing executed.
                game.step_cycle(proposed, self._act_on)
            else:
                game.step(proposed)
                game.step(shield.act(game.observe("shield")))
        except BaseException:
            if game.agent_selection == LEARNER:
                raise  # the proposal itself was refused: the game still waits for the learner
            # The game waits for the shield's move now; only a reset starts a clean cycle.
            self._done = True
            raise
        step = game.last_step
        reward = game.rewards["learner"]
        terminated = game.terminations["learner"]
        truncated = game.truncations["learner"]
        state, applied, next_state = step["state"], step["applied"], step["next_state"]
        self.sample_model.update(state, applied, reward, next_state, terminated)  # what happened, whatever the credit
        if shield is not None:
            shield.observe(game.last_outcome)  # the game's one Outcome of this step
        self._done = terminated or truncated
        info = dict(step)
        info["action_mask"] = self._mask()
        info["shielded"] = shield is not None
        reward = self._credit(info, reward)
        return self._observe(next_state, game.t), reward, terminated, truncated, info

    def _observe(self, state: int, t: int) -> Any:
        """The learner's observation of ``state`` (the world state where it sees the world), with the budget if shown."""
        seen = self._seen_state(state)
        if self._budget_view is None:
            return self.encoding.encode(seen, t)
        game = self.game
        return self._budget_view.encode(seen, t, game.controller.risk(game.memory))

    def _seen_state(self, state: int) -> int:
        """The state the learner observes: the world state of a product state where it sees the world."""
        return state if self._seen is None else int(self._seen[state])

    def _credit(self, info: dict[str, Any], world_reward: float) -> float:
        """The step's reward (the world's, plus the intervention term); fills the reward and credit entries of ``info``."""
        proposed, applied = info["proposed"], info["applied"]
        term = self.intervention_reward if proposed != applied else 0.0
        reward = world_reward + term
        info["world_reward"], info["intervention_reward"] = world_reward, term
        if proposed == applied:
            info["credited"] = ((applied, reward),)
        elif self.credit == "applied":
            info["credited"] = ((applied, world_reward),)
        elif self.credit == "proposed":
            info["credited"] = ((proposed, reward),)
        else:
            info["credited"] = ((applied, world_reward), (proposed, reward - self.proposal_penalty))
        return reward

    def render(self) -> str | np.ndarray | None:
        """The game's frame (the arena with the last proposed and applied actions)."""
        return self.game.render()

    def close(self) -> None:
        self.game.close()

    def encode_states(self, states: Any, t: int = 0) -> np.ndarray:
        """The observations of ``states`` at time ``t`` as a batch (what a network sees)."""
        return self.encoding.encode_batch(states, t)

    def __repr__(self) -> str:
        seat = "None (unshielded)" if self.shield is None else type(self.shield).__name__
        return (
            f"ShieldedEnv(arena={self.arena!r}, shield={seat}, mode={self.mode!r}, "
            f"observation={self.encoding.kind!r}, time={self.encoding.time_bound is not None})"
        )


LEARNER_VIEWS = ("world", "product")


def _with_property(arena: Any, ltl: Any, labels: Any, learner_sees: str) -> tuple[Any, Any, np.ndarray | None]:
    """(the game's arena, the arena the learner's observation encodes, product -> observed state or None).

    With ``ltl`` the game's arena is the product of ``arena`` and the property
    (:class:`shieldgame.product.ProductArena`); the learner observes the
    world state (``learner_sees="world"``, the paper's Dyna-Q) or the product
    state (``"product"``, world and automaton state in one index).
    """
    _choice("learner_sees", learner_sees, LEARNER_VIEWS)
    if ltl is None:
        if labels is not None:
            raise ValueError("labels= is read by a safety property; pass ltl= too (for example ltl='G !hazard')")
        return arena, arena, None
    from shieldgame.product import ProductArena

    product = ProductArena(arena, ltl, labels)
    if learner_sees == "product":
        return product, product, None
    return product, arena, product.world_of


def _decision_of(shield: Any) -> Any:
    """``shield.act_on`` when it is the same decision as ``shield.act``, else ``None``.

    A shield player may offer ``act_on(state, proposed, t)``: the action
    ``act`` returns on the shield observation ``[state, proposed, t]``, without
    the observation being built (the library's fallback and pass-through
    shields do). It counts only where one class defines both methods, so a
    subclass that overrides ``act`` alone (or an instance given its own
    ``act``) is still asked through ``act``.
    """
    if shield is None or {"act", "act_on"} & set(getattr(shield, "__dict__", ())):
        return None

    def owner(name: str) -> type | None:
        return next((klass for klass in type(shield).__mro__ if name in vars(klass)), None)

    act_on = getattr(shield, "act_on", None)
    if not callable(act_on) or owner("act_on") is not owner("act"):
        return None
    return act_on


def _carries_memory(controller: Any, risk_budget: Any) -> bool:
    """Whether the view's game will carry a memory (a risk budget, or a given memory controller)."""
    return risk_budget is not None or has_memory(controller)


def _seat_shield(game: Any, shield: Any, memory: bool) -> Any:
    """The shield seat: ``shield``, or the fallback over the game's memory controller when none is given."""
    return MemoryFallback(game.controller) if memory and shield is None else shield


def _with_memory(game: Any, shield: Any, act_on: Any, memory: bool) -> Any:
    """The one-call decision: ``act_on``, over a memory controller given the game's memory if the shield takes it."""
    if not memory:
        return act_on
    if act_on is None or not getattr(shield, "takes_memory", False):
        return None
    return lambda state, proposed, t: act_on(state, proposed, t, game.memory)


def _budget_view(game: Any, encoding: Encoding, observe: Any, bins: Any) -> BudgetObservation | None:
    """The observation with the budget appended (``observe_budget=True``), or None."""
    from shieldgame.arenas.base import boolean

    if not boolean(observe, "observe_budget"):
        return None
    if not callable(getattr(game.controller, "risk", None)):
        raise ValueError("observe_budget=True needs a risk budget (risk_budget=p or a RiskBudgetController)")
    return BudgetObservation(encoding, game.controller.risk_budget, bins)


def _action_index(action: Any, n_actions: int) -> int:
    """``action`` as an int in 0..A-1 (numpy integers and 0-d arrays too), or ValueError."""
    if isinstance(action, np.ndarray) and action.ndim == 0:
        action = action.item()
    if isinstance(action, np.bool_):  # read as Python's True is (1), as the game reads both
        action = bool(action)
    try:
        a = operator.index(action)
    except TypeError:
        raise ValueError(f"the action must be an integer in 0..{n_actions - 1}, got {action!r}") from None
    if not 0 <= a < n_actions:
        raise ValueError(f"the action {a} is outside 0..{n_actions - 1}")
    return a
