# noqa: D212, D415
"""
# The shield game

A learner proposes an action, a shield agent corrects it, the arena executes
the corrected one: a two-player PettingZoo AEC game over any arena that
follows :class:`arenas.base.SafetyRelevant` (or any gymnasium arena with
``Discrete`` states and a :class:`~shieldgame.SafetyController` given
explicitly, such as :class:`shieldgame.model_arena.ModelArena`).

| Creation           | ``shieldgame.env(arena, **options)`` (wrapped), ``shieldgame.raw_env(arena, **options)`` |
|--------------------|-----------------------------------------------------------------------|
| Actions            | Discrete                                                              |
| Parallel API       | No (the shield must see the proposal)                                 |
| Agents             | ``agents = ["learner", "shield"]``, in that order every cycle         |
| Action shape       | (1), values ``0..A-1``: up, down, left, right, stop in grid arenas    |
| Learner observation| ``{"observation": state (Discrete(S), int64), "action_mask": Enab_F(s) (int8, (A,))}`` |
| Shield observation | ``{"observation": [state, proposed, t] (MultiDiscrete([S, A, T+1])), "action_mask": legal (int8, (A,)), "safe_mask": C_t(s) (int8, (A,))}`` |
| Learner reward     | the arena's reward of the executed step                               |
| Shield reward      | ``collision_penalty`` if the step collided (else 0) minus ``intervention_cost`` if applied != proposed |
| Termination        | the arena terminates (goal, collision) or an illegal move in ``env()`` |
| Truncation         | the arena truncates (its ``max_steps``)                               |
| Truncation (cycles)| after ``max_cycles`` cycles, if given (PettingZoo's convention)       |
| Render modes       | ``"human"`` (prints the text frame), ``"ansi"``, ``"rgb_array"``     |

One real time step is one cycle: (1) ``learner`` observes the state and
proposes ``a``; (2) ``shield`` observes (state, ``a``, ``t``) and picks the
applied action; (3) the arena steps with the applied action and both players
are rewarded. ``T`` in the shield's observation space is the arena's
``max_steps`` (times never exceed it).

## One observation space for both seats (``shared_observation=True``)

Libraries that train one policy per seat from a common interface (Tianshou's
``PettingZooEnv``, SuperSuit's wrappers) need every seat to have the same
observation space. With ``shared_observation=True`` both seats see the same
``Box`` vector (float32), built from the arena's state and the game's clock:

| part          | length | value                                                                 |
|---------------|--------|-----------------------------------------------------------------------|
| state         | E      | the state in the ``encoding`` of :class:`shieldgame.encoding.StateEncoder` (``"onehot"`` by default, ``"rowcol"``, ``"index"``) |
| proposal      | A      | one-hot of the learner's pending proposal; all zeros on the learner's turn |
| time          | 1      | ``min(t / T, 1)``, ``T`` the arena's ``max_steps`` (else the controller's horizon) |

and each seat its own ``action_mask`` (Enab_F(s) for the learner, C_t(s) for
the shield while safety is enforced; zeros for the seat not to move). Where
the mask goes is ``mask_in``:

* ``"observation"`` (default): ``{"observation": Box, "action_mask": int8 (A,)}``
  for both seats, what Tianshou and RLlib read;
* ``"info"``: the observation *is* the ``Box`` (so SuperSuit's Box wrappers,
  ``dtype_v0``, ``flatten_v0``, ``normalize_obs_v0``, and PettingZoo's
  ``bombardment_test`` accept it) and the mask is ``infos[agent]["action_mask"]``
  (PettingZoo's other convention, which ``TerminateIllegalWrapper`` reads).

In both, ``infos[agent]`` also carries ``action_mask`` and ``safe_mask``
(C_t(s)) after every move. A shield that *learns* needs a reward that
teaches: with ``intervention_cost`` 0 a learned shield gains nothing by
passing a safe proposal through, so in this mode the cost defaults to
:data:`SHARED_INTERVENTION_COST` (0.1, small beside the arena's -1 a step and
-50 a collision). The library's own players read the default observations;
this mode is for third-party learners.

## Safety enforcement and illegal moves

| ``enforce_safety`` | shield ``action_mask``  | applied action outside C_t(s)                       | start outside dom(C_0)    |
|--------------------|-------------------------|-----------------------------------------------------|---------------------------|
| ``True`` (default) | C_t(s)                  | never executed: ``raw_env`` raises ``ValueError``; ``env()`` ends the game (``TerminateIllegalWrapper``, ``illegal_reward`` to the shield) | ``PreconditionError`` at ``reset`` |
| ``False``          | Enab_F(s) (any move)    | executed; a collision is recorded in ``info``, never hidden | allowed                   |

While safety is enforced, every executed move is also checked against the
model: an arena that moves to a state outside F(s, a) violates the theorem's
precondition (F over-approximates the arena) and ``step`` raises
``PreconditionError`` (a model arena, which replays a learned sample model, is
exempt: ``ModelArena.follows_F = False``).

Under an exact controller (``controller.exact``) an allowed action cannot
enter a hazard, so a collision while safety is enforced breaks the same
precondition (S_t describes the arena's hazards): ``step`` raises
``PreconditionError`` instead of recording it as verified safe. Under a
:class:`~shieldgame.ProbabilisticController` an allowed action collides with
a known probability, and the collision is recorded in ``info``.

## One game per arena

A game holds its arena object from construction until ``close()``: building
another game over it (``env``, ``raw_env``, ``ShieldedEnv``, anything built
on ``raw_env``) or ``copy.copy(game)`` raises ``ValueError``, because one
game's ``reset`` or step would move the other's world. ``copy.deepcopy`` and
pickling copy the arena with the game. A garbage-collected game frees its
arena; a closed one takes it back at its next ``reset``. Before every
executed move the game compares the arena's ``state`` and ``t`` with its
own, so an arena reset or stepped behind its back raises
``PreconditionError`` and nothing is executed. A controller given explicitly
must carry the arena's ``fingerprint`` (F, the hazard schedule and the
transition hazards; :mod:`shieldgame.arenas.fingerprint`), else
``ValueError``: a controller of another phase of a same-sized world is
refused.

``enforce_safety=False`` exists to run the unshielded baseline
(:class:`agents.shields.PassThroughShield`) in the same game. The shield's
``safe_mask`` is C_t(s) in both cases, so a shield can always read the
controller's verdict. A learner action that is not enabled is illegal in both
cases (same handling: ``ValueError`` in ``raw_env``, game over in ``env()``).

## Info

After the shield's move, ``infos[agent]`` of both players is the step record:
``state``, ``next_state``, ``t`` (the time step of the decision), ``proposed``,
``applied``, ``intervened`` (applied != proposed), ``verified_safe`` (applied
in C_t(s), the controller's allowed set), ``value`` (the controller's value of
the applied action: 1.0 or 0.0 for the exact controller, value_H(t, s, a) for
a :class:`~shieldgame.ProbabilisticController`), ``below_threshold`` (no
action met the probabilistic threshold at (s, t), so only the safest were
allowed), ``collision``, ``goal`` and ``modelled`` (False only when a model
arena had no sample for the pair). After ``reset`` it is ``{"state", "t"}``.

## Reset options

``options={"start": cell}`` starts the arena there; other keys are ignored
with a warning (PettingZoo's ``api_test`` passes arbitrary options).

## One game for one learner and for k

:class:`ShieldGame` is the one implementation of the shield game for k
learners (:mod:`shieldgame.multi_game`), and this two-player game is its
k = 1 case: the seats (``learner``, ``shield`` for k = 1), their order, the
step and its checks, dead seats, the rewards, terminations and truncations,
the step infos, holding the arena and checking that it is where the game
left it, and the render dispatch are written once there. What depends on the
world comes from the "seat world", the subclass: :class:`raw_env` is one
arena and its :class:`~shieldgame.SafetyController` (any arena with
``Discrete`` states, probabilistic controllers, model arenas, the shared
observation, pictures); :class:`shieldgame.multi_game.raw_multi_env` is a
joint world and a joint controller. Each gives its seats' observations and
masks (given the answers before them) and its move (the arena's step and its
checks against the model); :class:`ShieldGame`'s docstring lists the hooks.
"""

from __future__ import annotations

import dataclasses
import gc
import math
import operator
import warnings
import weakref
from typing import Any, Callable, Mapping

import gymnasium
import numpy as np
from gymnasium import spaces
from pettingzoo import AECEnv
from pettingzoo.utils import wrappers

from shieldgame.arenas.base import MAX_COUNT, action_names_of, boolean, integer, real
from shieldgame.arenas.fingerprint import arena_fingerprint, has_safety_model
from shieldgame.controller import PreconditionError, SafetyController, time_layers
from shieldgame.protocol import AGENTS, LEARNER, SHIELD, Outcome
from shieldgame.controller_protocol import Controller

__all__ = ["LEARNER", "SHIELD", "AGENTS", "env", "raw_env", "ShieldGame", "DEFAULT_ILLEGAL_REWARD",
           "SHARED_INTERVENTION_COST", "MASK_PLACES", "LEFT", "learner_names", "shield_names"]

#: Reward of the player whose move ``env()``'s TerminateIllegalWrapper refuses
#: (the same value PettingZoo's classic games use).
DEFAULT_ILLEGAL_REWARD = -1.0

#: The shield's intervention cost with ``shared_observation=True`` when none is given:
#: small beside a step's -1, but a learned shield needs some reason to pass safe proposals through.
SHARED_INTERVENTION_COST = 0.1
#: Where ``shared_observation=True`` puts each seat's action mask (``mask_in``).
MASK_PLACES: tuple[str, ...] = ("observation", "info")

# When an arena names no collision reward, the paper's Table I value.
_DEFAULT_COLLISION_PENALTY = -50.0
# Time bound of the shield's observation space when the arena has no max_steps.
_UNBOUNDED_T = 2**31 - 1

# Which game holds which arena object (keyed by the arena's id): weak, so a game
# that is garbage-collected frees its arena without being closed.
_HOLDERS: "weakref.WeakValueDictionary[int, raw_env]" = weakref.WeakValueDictionary()


# Outcome is a frozen dataclass: its __init__ sets each of its nine fields through object.__setattr__.
# The game makes one per learner and step, so it fills the instance's fields directly (the same object).
_OUTCOME_FIELDS = tuple(f.name for f in dataclasses.fields(Outcome))


def _outcome(row: tuple) -> Outcome:
    """``Outcome(*row)``, without the frozen dataclass's per-field setattr."""
    outcome = object.__new__(Outcome)
    outcome.__dict__.update(zip(_OUTCOME_FIELDS, row))
    return outcome


def _claim(game: "raw_env", arena: Any) -> None:
    """Make ``game`` the holder of ``arena``, or raise ValueError if another unclosed game holds it."""
    key = id(arena)
    holder = _HOLDERS.get(key)
    if holder is not None and holder is not game:
        # An unreachable game in a reference cycle still counts until the
        # collector runs; collect once before calling the arena taken.
        del holder
        gc.collect()
        holder = _HOLDERS.get(key)
    if holder is not None and holder is not game:
        raise ValueError(
            f"the arena {arena!r} is already held by another shield game that has not been closed: two games over "
            "one arena object desynchronise it (one game's reset or step moves the other's world behind its back). "
            "close() the other game first, or give this one its own arena (make it again, or copy.deepcopy(arena))"
        )
    _HOLDERS[key] = game


def _release(game: "raw_env", arena: Any) -> None:
    if _HOLDERS.get(id(arena)) is game:
        del _HOLDERS[id(arena)]


def env(arena: Any, *, illegal_reward: float = DEFAULT_ILLEGAL_REWARD, **options: Any) -> AECEnv:
    """The shield game wrapped as PettingZoo wraps its own games.

    ``raw_env`` inside ``TerminateIllegalWrapper`` (an illegal move ends the
    game, the mover gets ``illegal_reward``, nothing is executed),
    ``AssertOutOfBoundsWrapper`` and ``OrderEnforcingWrapper``. ``options``
    are those of :class:`raw_env`.
    """
    illegal = real(illegal_reward, "illegal_reward")
    game: AECEnv = raw_env(arena, **options)
    game = wrappers.TerminateIllegalWrapper(game, illegal_reward=illegal)
    game = _IndexActions(game)
    game = wrappers.AssertOutOfBoundsWrapper(game)
    game = _OrderEnforcing(game)
    return game


class _OrderEnforcing(wrappers.OrderEnforcingWrapper):
    """PettingZoo's order enforcing, and a shallow copy refused as ``raw_env`` refuses it (it would share the game)."""

    def __copy__(self) -> "_OrderEnforcing":
        raise ValueError(
            "copy.copy(game) would give two games over one arena object (see raw_env); "
            "copy.deepcopy(game) or pickle copies the arena with the game"
        )


class _IndexActions(wrappers.BaseWrapper):
    """Passes a ``bool`` or numpy integer action on as a plain int (``True`` is read as 1, like ``raw_env``).

    ``TerminateIllegalWrapper`` indexes the action mask with the action, and a
    bool there would select a boolean mask instead of an element.
    """

    def step(self, action: Any) -> None:
        if isinstance(action, (bool, np.bool_, np.integer)):
            action = int(action)
        super().step(action)


#: A learner that has left the world (goal or collision), in joint states and answer vectors; also "no
#: proposal or answer yet" in a cycle's proposals and answers.
LEFT = -1


def learner_names(k: int) -> list[str]:
    """The learner seats of a k-learner game (``learner`` alone for k = 1)."""
    return [LEARNER] if k == 1 else [f"{LEARNER}_{i}" for i in range(k)]


def shield_names(k: int) -> list[str]:
    """The shield seats of a k-learner game (``shield`` alone for k = 1)."""
    return [SHIELD] if k == 1 else [f"{SHIELD}_{i}" for i in range(k)]


class ShieldGame(AECEnv):
    """The shield game for k learners: the one AEC implementation behind ``raw_env`` and ``raw_multi_env``.

    Each cycle the learners still in the world propose in index order, then
    their shields answer in index order, then the world moves them all with
    the answers. Written once here: the seats and their order, the step and
    its checks (a move outside the seat's mask is never executed), dead
    seats, rewards (the world's for a learner; ``collision_penalty`` and
    ``intervention_cost`` for its shield), terminations and truncations
    (``max_cycles`` too), the step infos, the arena held from construction
    until ``close()`` and checked to be where the game left it before each
    move, and the render dispatch.

    What depends on the world comes from the subclass, which is the "seat
    world": a single arena and its :class:`SafetyController` for one learner
    (:class:`raw_env`, k = 1), or a joint world and a joint controller
    (:class:`shieldgame.multi_game.raw_multi_env`). It provides:

    * ``_learner_observation(i, to_move)``, ``_shield_observation(i, to_move)``;
    * ``_legal_row(i, shield)``: the seat's mask now (indexable by action);
      ``_safe_row(i)``: shield i's safe answers (its mask while safety is
      enforced), and ``_illegal(agent, a, mask)``, the error of a refused move;
    * ``_start(seed, options)``: reset the world, return the reset infos;
    * ``_move(applied)``: check that the world is where the game left it,
      move it, check the move against the model; returns each learner's
      reward, step info (``None`` for one that had left; with ``state``,
      ``next_state``, ``t``, ``proposed``, ``applied``, ``intervened``,
      ``collision``), whether it left, whether the world truncated, and the
      step record (``last_step``);
    * ``_live(j)``: whether learner j is still in the world;
    * ``render_ansi()`` and, where it draws pictures, ``render_rgb()``.
    """

    #: every learner's seat, then every shield's (set by _init_seats)
    learners: list[str]
    shields: list[str]

    def _init_seats(self, k: int, arena_owner: Any, space_of: Callable[[bool], spaces.Space], n_actions: int, *, enforce_safety: bool, intervention_cost: float, collision_penalty: float,
                    render_mode: str | None, max_cycles: int | None, after_move: bool = False) -> None:
        """The seats, spaces and bookkeeping of a game of k learners (the subclass has checked its options).

        ``after_move``: the world's ``_after_move`` has work to do after every move (it is called in
        the human render mode anyway, for the frame).
        """
        self.n_learners = k
        self._single = k == 1
        self.n_actions = n_actions
        self.enforce_safety = bool(enforce_safety)
        self.intervention_cost = intervention_cost
        self.collision_penalty = collision_penalty
        self.render_mode = render_mode
        self.max_cycles = None if max_cycles is None else int(max_cycles)
        self._watch_moves = bool(after_move)
        self.learners = learner_names(k)
        self.shields = shield_names(k)
        self._index = {name: i for i, name in enumerate(self.learners)} | {name: i for i, name in enumerate(self.shields)}
        self._is_shield = dict.fromkeys(self.learners, False) | dict.fromkeys(self.shields, True)
        self.possible_agents = self.learners + self.shields
        self.agents = list(self.possible_agents)
        self.observation_spaces = {name: space_of(self._is_shield[name]) for name in self.possible_agents}
        self.action_spaces = {name: spaces.Discrete(n_actions) for name in self.possible_agents}
        self.rewards = dict.fromkeys(self.possible_agents, 0.0)
        self._cumulative_rewards = dict.fromkeys(self.possible_agents, 0.0)
        self.terminations = dict.fromkeys(self.possible_agents, False)
        self.truncations = dict.fromkeys(self.possible_agents, False)
        self.infos = {name: {} for name in self.possible_agents}
        self.agent_selection = self.learners[0]
        self._skip_agent_selection = None
        #: this cycle's proposals and answers (LEFT: not given yet, or the learner has left)
        self.proposals = [LEFT] * k
        self.answers = [LEFT] * k
        #: the last executed step's record (None before the first one)
        self.last_step: dict[str, Any] | None = None
        # The last executed step as each learner is told it: the fields of each Outcome, made into
        # Outcome objects only when read (last_outcomes); many loops never read them.
        self._outcome_rows: list[tuple | None] | None = None
        self._outcomes: tuple[Outcome | None, ...] | None = None
        #: executed cycles since the last reset
        self.cycles = 0
        self._started = False
        self._rewards_set = False  # the rewards of the last executed step are still in self.rewards
        # Last: the game holds its arena from here until close().
        self._owned = arena_owner
        _claim(self, arena_owner)
        self._holds_arena = True

    # -- spaces ------------------------------------------------------------
    def observation_space(self, agent: str) -> spaces.Space:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Space:
        return self.action_spaces[agent]

    # -- the step's outcome --------------------------------------------------
    @property
    def last_outcomes(self) -> tuple[Outcome | None, ...] | None:
        """The last executed step as each learner is told it (an Outcome per learner, None for one that had
        left; None before the first step)."""
        if self._outcomes is None and self._outcome_rows is not None:
            self._outcomes = tuple(None if row is None else _outcome(row) for row in self._outcome_rows)
        return self._outcomes

    # -- AEC API -------------------------------------------------------------
    def observe(self, agent: str) -> Any:
        if not self._started:
            raise RuntimeError("observe() called before reset()")
        i = self._index.get(agent)
        if i is None:
            raise ValueError(f"unknown agent {agent!r}; expected one of {list(self.possible_agents)}")
        # PettingZoo's convention: only the seat to move sees a non-zero action mask.
        if self._is_shield[agent]:
            return self._shield_observation(i, agent == self.agent_selection)
        return self._learner_observation(i, agent == self.agent_selection)

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None) -> None:
        seed = None if seed is None else integer(seed, "seed", minimum=0)  # a bool of either kind is no seed
        options = reset_options(options)
        if not self._holds_arena:  # closed: take the arena back (unless another game holds it now)
            _claim(self, self._owned)
            self._holds_arena = True
        infos = self._start(seed, options)
        self._started = True
        self.proposals = [LEFT] * self.n_learners
        self.answers = [LEFT] * self.n_learners
        self.last_step = None
        self._outcome_rows = self._outcomes = None
        self.cycles = 0
        self.agents = list(self.possible_agents)
        self.rewards = dict.fromkeys(self.agents, 0.0)
        self._cumulative_rewards = dict.fromkeys(self.agents, 0.0)
        self.terminations = dict.fromkeys(self.agents, False)
        self.truncations = dict.fromkeys(self.agents, False)
        self.infos = infos
        self._rewards_set = False
        self.agent_selection = self.learners[0]
        self._skip_agent_selection = None
        self._after_reset()

    def step(self, action: Any) -> None:
        if not self._started:
            raise ValueError("step() before reset(): the game has no state yet; call reset() first")
        agent = self.agent_selection
        if self.terminations[agent] or self.truncations[agent]:
            self._was_dead_step(action)
            return
        i = self._index[agent]
        shield = self._is_shield[agent]
        # A plain int inside the seat's mask is legal; anything else gets the full check (and its error).
        if not (action.__class__ is int and 0 <= action < self.n_actions and self._legal_row(i, shield)[action]):
            action = self._check_action(agent, action)
        self._cumulative_rewards[agent] = 0.0
        if self._rewards_set:  # the last step's rewards were accumulated once; they are not paid again
            self.rewards = dict.fromkeys(self.agents, 0.0)
            self._rewards_set = False
        if not shield:
            self._propose(i, action)
            # One learner (still playing, since it moves): its shield follows it.
            self.agent_selection = self.shields[0] if self._single else (
                self._next_live(self.learners, i) or self._next_live(self.shields, -1))
        else:
            self._answer(i, action)
            following = None if self._single else self._next_live(self.shields, i)
            if following is None:
                self._execute()
                self._accumulate_rewards()  # only an executed step pays rewards; the other moves pay nothing
            else:
                self.agent_selection = following
        if self._watch_moves or self.render_mode == "human":
            self._after_move()

    def _propose(self, i: int, a: int) -> None:
        self.proposals[i] = a

    def _answer(self, i: int, a: int) -> None:
        self.answers[i] = a

    def _after_reset(self) -> None:
        """What the world does after a reset (nothing by default)."""

    def _after_move(self) -> None:
        """What the world does after every move and reset (the human render mode prints the frame)."""
        if self.render_mode == "human":
            self.render()

    def _next_live(self, seats: list[str], after: int) -> str | None:
        """The first seat of ``seats`` after index ``after`` whose learner is still in the world."""
        live = self._live
        for j in range(after + 1, self.n_learners):
            if live(j):
                return seats[j]
        return None

    def _check_action(self, agent: str, action: Any) -> int:
        """The action as an int, or ValueError (an illegal move is never executed)."""
        if action is None:
            raise ValueError(f"{agent} must act now; None is only valid for a finished agent")
        if isinstance(action, np.bool_):  # read as Python's True is (1), as the wrapped env reads both
            action = bool(action)
        try:
            a = operator.index(action)
        except TypeError:
            raise ValueError(f"{agent}'s action must be an integer, got {action!r}") from None
        if not 0 <= a < self.n_actions:
            raise ValueError(f"{agent}'s action {a} is outside 0..{self.n_actions - 1}")
        i = self._index[agent]
        mask = self._legal_row(i, self._is_shield[agent])
        if not mask[a]:
            raise self._illegal(agent, int(a), np.asarray(mask))
        return int(a)

    def _check_in_sync(self, arena_state: Any, arena_t: Any, state: Any, t: int, what: str, applied: Any) -> None:
        """Nothing is executed from an arena that was reset or stepped behind the game's back."""
        if arena_state != state or arena_t != t:
            raise PreconditionError(
                f"the arena is at {what} {arena_state}, t={arena_t}, but the game is at {what} {state}, t={t}: the "
                "arena was reset or stepped outside this game, behind the game's back (another game or a direct "
                f"call), so the controller's verdict on the game's state says nothing about it; action {applied} "
                "was not executed. reset() the game"
            )

    def _execute(self) -> None:
        """Move the world with this cycle's answers, then reward, record and end seats as the move says."""
        if not self._holds_arena:
            raise ValueError("step() on a closed game: its arena is no longer held; reset() takes it back")
        rewards, infos, left, truncated, record = self._move()
        self.cycles = cycles = self.cycles + 1
        if self.max_cycles is not None and cycles >= self.max_cycles:
            truncated = True  # PettingZoo's max_cycles: every seat has acted max_cycles times
        rewards_now = dict.fromkeys(self.agents, 0.0)
        penalty, cost = self.collision_penalty, self.intervention_cost
        seat_infos, learners, shields = self.infos, self.learners, self.shields
        rows: list[tuple | None] = []
        ended = False  # some learner left or the game was truncated: its seats step out first
        for i, info in enumerate(infos):
            if info is None:  # the learner had left before this step
                rows.append(None)
                continue
            learner, shield, reward, gone = learners[i], shields[i], rewards[i], left[i]
            rewards_now[learner] = reward
            rewards_now[shield] = (penalty if info["collision"] else 0.0) - (cost if info["intervened"] else 0.0)
            # Each seat's info is its own dict (the shared observation adds its masks to them); the
            # learner keeps the one the world made unless that is also the step record.
            seat_infos[learner] = info.copy() if info is record else info
            seat_infos[shield] = info.copy()
            if gone:
                self.terminations[learner] = self.terminations[shield] = ended = True
            elif truncated:
                self.truncations[learner] = self.truncations[shield] = ended = True
            rows.append((info["state"], info["proposed"], info["applied"], reward, info["next_state"], gone,
                         truncated and not gone, info["t"], info))
        self.rewards = rewards_now
        self._rewards_set = True
        self.last_step = record
        self._outcome_rows, self._outcomes = rows, None
        k = self.n_learners
        self.proposals = [LEFT] * k
        self.answers = [LEFT] * k
        self._new_cycle()
        first = None if self._single else self._next_live(self.learners, -1)
        self.agent_selection = first if first is not None else self.learners[0]
        if ended:  # earlier finished seats have all stepped out before this cycle could be played
            self._deads_step_first()

    def _new_cycle(self) -> None:
        """After a move: the world's per-cycle state (masks, ...) for the new state."""

    # -- rendering -----------------------------------------------------------
    def render(self) -> str | np.ndarray | None:
        """The current frame (see the subclass's ``render_ansi`` and ``render_rgb``)."""
        if self.render_mode is None:
            modes = " or ".join(repr(m) for m in self.metadata["render_modes"] if m != "human")
            gymnasium.logger.warn(f"render() called without a render_mode; pass render_mode={modes}")
            return None
        if not self._started:
            raise RuntimeError("render() called before reset()")
        if self.render_mode == "rgb_array":
            return self.render_rgb()
        text = self.render_ansi()
        if self.render_mode == "human":
            print(text, end="")
            return None
        return text

    # -- holding the arena -----------------------------------------------------
    def close(self) -> None:
        """Release the arena, so that another game may be built over it (rendering holds no window)."""
        if getattr(self, "_holds_arena", False):
            _release(self, self._owned)
            self._holds_arena = False

    def __copy__(self) -> "ShieldGame":
        raise ValueError(
            "copy.copy(game) would give two games over one arena object (see raw_env); "
            "copy.deepcopy(game) or pickle copies the arena with the game"
        )

    def __setstate__(self, state: dict[str, Any]) -> None:
        # deepcopy and unpickling: the copy holds its own copy of the arena.
        self.__dict__.update(state)
        if self.__dict__.get("_holds_arena"):
            _claim(self, self._owned)

    def __str__(self) -> str:
        return self.metadata["name"]


class raw_env(ShieldGame):
    """The unwrapped shield game (cheap: planning loops play it thousands of times).

    Args:
        arena: a gymnasium env with ``Discrete`` observations (the state index)
            and ``Discrete`` actions; its ``info`` carries ``t`` and
            ``collision``. Without ``controller`` it must be SafetyRelevant.
        controller: the safety controller (anything implementing
            :class:`shieldgame.Controller`; default: the maximal exact one of
            the arena). Its allowed set is the shield's ``action_mask``.
        enforce_safety: see the module docstring's table.
        intervention_cost: subtracted from the shield's reward when it changes
            the proposal (>= 0; default 0, or :data:`SHARED_INTERVENTION_COST`
            with ``shared_observation=True``).
        collision_penalty: the shield's reward for a collision (default: the
            arena's ``collision_reward``, else -50).
        render_mode: ``None``, ``"human"``, ``"ansi"`` or ``"rgb_array"``.
        shared_observation: one ``Box`` observation space for both seats (see
            the module docstring).
        encoding: the state part of the shared observation, one of
            :data:`shieldgame.encoding.ENCODINGS`.
        mask_in: where the shared observation's action mask goes, one of
            :data:`MASK_PLACES`.
        max_cycles: truncate the game after this many cycles (real steps), or
            ``None`` for the arena's own truncation only.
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
        collision_penalty: float | None = None,
        render_mode: str | None = None,
        shared_observation: bool = False,
        encoding: str = "onehot",
        mask_in: str = "observation",
        max_cycles: int | None = None,
    ) -> None:
        super().__init__()
        base = getattr(arena, "unwrapped", arena)
        if not isinstance(getattr(arena, "observation_space", None), spaces.Discrete):
            raise ValueError(f"the arena must have a Discrete observation space (a state index), got {arena!r}")
        if not isinstance(getattr(arena, "action_space", None), spaces.Discrete):
            raise ValueError(f"the arena must have a Discrete action space, got {arena!r}")
        given = controller is not None
        if controller is None:
            controller = SafetyController.for_arena(base)
        if not isinstance(controller, Controller):
            raise TypeError(
                f"controller must implement shieldgame.Controller (a SafetyController or a ProbabilisticController), "
                f"got {type(controller).__name__}"
            )
        n_states, n_actions = int(arena.observation_space.n), int(arena.action_space.n)
        if (controller.n_states, controller.n_actions) != (n_states, n_actions):
            raise ValueError(
                f"the controller has {controller.n_states} states and {controller.n_actions} actions, "
                f"the arena {n_states} and {n_actions}"
            )
        if given:
            check_controller_for_arena(controller, base)
        enforce_safety = boolean(enforce_safety, "enforce_safety")
        shared_observation = boolean(shared_observation, "shared_observation")
        if mask_in not in MASK_PLACES:
            raise ValueError(f"mask_in must be one of {list(MASK_PLACES)}, got {mask_in!r}")
        if not shared_observation and (mask_in != "observation" or encoding != "onehot"):
            raise ValueError("encoding and mask_in apply to shared_observation=True only")
        if max_cycles is not None:
            max_cycles = integer(max_cycles, "max_cycles", minimum=1, maximum=MAX_COUNT)
        if intervention_cost is None:
            intervention_cost = SHARED_INTERVENTION_COST if shared_observation else 0.0
        cost = real(intervention_cost, "intervention_cost", low=0.0)
        if collision_penalty is None:
            collision_penalty = _arena_collision_reward(base)
        penalty = real(collision_penalty, "collision_penalty")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")

        self.arena = arena
        self._base = base
        self.controller = controller
        self.shared_observation = bool(shared_observation)
        self.mask_in = mask_in
        self.n_states, self.n_actions = n_states, n_actions
        #: what each action means, for the text frames (the arena's own names)
        self.action_names = action_names_of(base)
        max_steps = getattr(base, "max_steps", None)
        self.time_bound = int(max_steps) + 1 if max_steps else _UNBOUNDED_T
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
        self._layer_of, self._safe, self._values, self._unmet = time_layers(controller)
        self._horizon = int(controller.horizon)
        self._zero_mask = np.zeros(n_actions, dtype=np.int8)
        self.state_index: int | None = None
        self.t = 0
        self.proposed: int | None = None
        mask_space = spaces.Box(0, 1, shape=(n_actions,), dtype=np.int8)

        def space_of(shield: bool) -> spaces.Space:
            if self.shared_observation:
                return self._shared_space(arena, encoding, max_steps)
            if not shield:
                return spaces.Dict({"observation": spaces.Discrete(n_states), "action_mask": mask_space})
            return spaces.Dict({
                "observation": spaces.MultiDiscrete([n_states, n_actions, self.time_bound]),
                "action_mask": mask_space,
                "safe_mask": mask_space,
            })

        # Last: the seats, and the game holds its arena from here until close().
        self._init_seats(1, base, space_of, n_actions, enforce_safety=enforce_safety, intervention_cost=cost,
                         collision_penalty=penalty, render_mode=render_mode, max_cycles=max_cycles,
                         after_move=self.shared_observation)

    # -- spaces ----------------------------------------------------------
    def _shared_space(self, arena: Any, encoding: str, max_steps: Any) -> spaces.Space:
        """One seat's space in ``shared_observation`` mode (both seats get equal ones)."""
        from shieldgame.encoding import StateEncoder

        if not hasattr(self, "_encoder"):
            self._encoder = StateEncoder.for_arena(arena, encoding)
            # The clock is read as a fraction of the episode (C_t depends on t only up to the horizon).
            self._time_scale = float(max_steps) if max_steps else float(max(self.controller.horizon, 1))
        enc = self._encoder
        low = np.concatenate([enc.low, np.zeros(self.n_actions + 1, dtype=np.float32)])
        high = np.concatenate([enc.high, np.ones(self.n_actions + 1, dtype=np.float32)])
        box = spaces.Box(low, high, dtype=np.float32)
        if self.mask_in == "info":
            return box
        return spaces.Dict({"observation": box, "action_mask": spaces.Box(0, 1, shape=(self.n_actions,), dtype=np.int8)})

    @property
    def last_outcome(self) -> Outcome | None:
        """The last executed step as the players are told it (None before the first one)."""
        outcomes = self._outcomes
        if outcomes is None:  # last_outcomes, for the one learner (read after every step by the episode loops)
            rows = self._outcome_rows
            if rows is None:
                return None
            outcomes = self._outcomes = (_outcome(rows[0]),)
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
            warnings.warn(f"shield game: ignoring unknown reset options {sorted(options)}; only 'start' is read", stacklevel=3)
        state, info = self.arena.reset(seed=seed, options=None if start is None else {"start": start})
        state = int(state)
        t = int(info.get("t", 0))
        if self.enforce_safety:
            # The guarantee is for trajectories that start in dom(C_0).
            self.controller.check_start(state, t)
        self.state_index, self.t = state, t
        self.proposed = None
        return {agent: {"state": state, "t": t} for agent in AGENTS}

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
        if (state is None or self.agent_selection != LEARNER or self.shared_observation or self.render_mode == "human"
                or self.terminations[LEARNER] or self.truncations[LEARNER]):
            self.step(proposed)
            self.step(proposed if decide is None else decide(self.state_index, self.proposed, min(self.t, self.time_bound - 1)))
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
        if self._rewards_set:
            self.rewards = {LEARNER: 0.0, SHIELD: 0.0}
            self._rewards_set = False
        self.agent_selection = SHIELD
        applied = a if decide is None else decide(state, a, min(self.t, self.time_bound - 1))
        # The shield's half-step: its mask is C_t(s) while safety is enforced, else Enab_F(s) (legal_mask).
        if not (type(applied) is int and 0 <= applied < n_actions and (
                self._safe[self._layer_of[min(self.t, self._horizon)], state, applied] if self.enforce_safety
                else self._enabled[state, applied])):
            applied = self._check_action(SHIELD, applied)
        cumulative[SHIELD] = 0.0
        self.answers[0] = applied
        self._execute()
        rewards = self.rewards  # _accumulate_rewards, for the two seats
        cumulative[LEARNER] += rewards[LEARNER]
        cumulative[SHIELD] += rewards[SHIELD]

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
        if not (type(next_state) is int and 0 <= next_state < self.n_states and type(reward) is float
                and math.isfinite(reward)):  # what a well-behaved arena returns needs no further conversion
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
        return (float(reward),), (info,), (bool(terminated),), bool(truncated), info

    def _in_f(self, state: int, action: int, next_state: int) -> bool:
        """next_state ∈ F(state, action); a plain comparison for deterministic F (every step pays for this)."""
        if self._deterministic_f is not None:
            return int(self._deterministic_f[state, action]) == next_state
        return next_state in self._successors[state, action]

    def _check_arena_step(self, state: int, applied: int, next_state: Any, reward: Any) -> tuple[int, float]:
        """A custom arena's step is input too: a non-finite reward or an impossible state is named, not recorded."""
        try:
            s2 = operator.index(next_state.item() if isinstance(next_state, np.ndarray) and next_state.ndim == 0 else next_state)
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
        base = getattr(self.arena, "unwrapped", self.arena)
        s, t = self.state_index, self.t
        pending = self.agent_selection == SHIELD and self.proposed is not None
        if hasattr(base, "render_ansi"):
            text = base.render_ansi(s, t, proposed=self.proposed) if pending else base.render_ansi(s, t)
        else:
            text = f"state={s}  t={t}\n"
        if pending:
            text += f"t={t}: learner proposed {_name(self.action_names, self.proposed)}; shield to move (C_t(s) = {_names(self.action_names, self.safe_mask())})\n"
        elif self.last_step is not None:
            step = self.last_step
            verdict = "intervened" if step["intervened"] else "passed"
            text += (
                f"t={step['t']} at {step['state']}: proposed {_name(self.action_names, step['proposed'])}, applied {_name(self.action_names, step['applied'])} "
                f"({verdict}{', verified safe' if step['verified_safe'] else ', NOT in C_t(s)'}"
                f"{', COLLISION' if step['collision'] else ''})\n"
            )
        return text

    def render_rgb(self) -> np.ndarray:
        """uint8 picture: the arena's own, with the proposed (orange) and applied (purple) arrows.

        The arrows are drawn on arenas laid out as grids (``cols``) for the
        actions whose names are moves (up, down, left, right, stop), whatever
        their indices: grid maps and toy_text worlds (drawn by gymnasium's own
        renderer). A heading-based world (MiniGrid's turns) gets no arrows.
        """
        base = getattr(self.arena, "unwrapped", self.arena)
        if not hasattr(base, "render_rgb"):
            raise ValueError(f"the arena {base!r} has no render_rgb(); rgb_array rendering needs one")
        frame = base.render_rgb(self.state_index, self.t)
        if self.agent_selection == SHIELD and self.proposed is not None:
            return self._overlay(base, frame, self.state_index, self.proposed, None)
        if self.last_step is not None:
            # Arrows start at the cell the step was decided in, so they point
            # from where the agent was; the disc shows where it is now.
            step = self.last_step
            return self._overlay(base, frame, step["state"], step["proposed"], step["applied"])
        return frame

    def _overlay(self, base: Any, frame: np.ndarray, state: int, proposed: int | None, applied: int | None) -> np.ndarray:
        """``frame`` with the arrows of the actions that are grid moves (by the arena's action names)."""
        from shieldgame.arenas.base import ACTION_NAMES as MOVE_NAMES
        from shieldgame.arenas.render import overlay_actions

        cols = getattr(base, "cols", None)
        if not cols:
            return frame

        def move(a: int | None) -> int | None:
            name = None if a is None else _name(self.action_names, a)
            return MOVE_NAMES.index(name) if name in MOVE_NAMES else None

        proposed, applied = move(proposed), move(applied)
        if proposed is None and applied is None:
            return frame
        cell_px = int(getattr(base, "cell_px", None) or frame.shape[1] // int(cols))
        return overlay_actions(frame, state, proposed=proposed, applied=applied, cols=int(cols), cell_px=cell_px)


def reset_options(options: Any) -> dict[str, Any]:
    """A copy of ``reset``'s ``options`` (None: no options); anything but a mapping raises ``TypeError`` naming it."""
    if options is None:
        return {}
    if not isinstance(options, Mapping):
        raise TypeError(f"options must be a dict of reset options (e.g. {{'start': 9}}) or None, got {options!r} "
                        f"({type(options).__name__})")
    return dict(options)


def check_controller_for_arena(controller: Any, arena: Any) -> None:
    """Raise ValueError unless ``controller`` was synthesised for ``arena`` (same fingerprint).

    The fingerprint (:mod:`shieldgame.arenas.fingerprint`) covers F, the
    hazard schedule and the transition hazards, so a controller of another
    phase of the same-sized world is refused. An arena that does not describe
    its safety model (a model arena, a plain gymnasium env) has nothing to
    compare with; the controller given for it is taken as it is.
    """
    base = getattr(arena, "unwrapped", arena)
    if not has_safety_model(base):
        return
    own = getattr(controller, "fingerprint", None)
    if not isinstance(own, str):
        raise ValueError(
            f"{type(controller).__name__} has no fingerprint, so it cannot be checked against the arena {base!r}; "
            "give it a ``fingerprint`` attribute (shieldgame.arenas.fingerprint.arena_fingerprint of its arena)"
        )
    expected = arena_fingerprint(base)
    if own != expected:
        raise ValueError(
            f"the controller was not synthesised for the arena {base!r}: its fingerprint {own[:12]}... differs from "
            f"the arena's {expected[:12]}... (F, the hazard schedule or the transition hazards differ, for example a "
            "controller of another phase); build it for this arena, e.g. SafetyController.for_arena(arena)"
        )


def check_shield_for_game(game: Any, shield: Any) -> None:
    """Raise ValueError if ``shield`` decides with a controller that was not synthesised for the game's arena.

    A shield without a ``controller`` (the pass-through one, a third-party
    player) is not checked: the game's own mask refuses what it must.
    """
    raw = getattr(game, "unwrapped", game)
    theirs = getattr(shield, "controller", None)
    ours = getattr(raw, "controller", None)
    if theirs is None or theirs is ours or ours is None or not has_safety_model(raw.arena):
        return
    # The game's controller was built for its arena or checked against it: compare with that.
    own, expected = getattr(theirs, "fingerprint", None), ours.fingerprint
    if own != expected:
        base = getattr(raw.arena, "unwrapped", raw.arena)
        raise ValueError(
            f"the shield's controller was not synthesised for the arena {base!r}: its fingerprint "
            f"{str(own)[:12]}... differs from the arena's {expected[:12]}... (F, the hazard schedule or the transition "
            "hazards differ, for example a controller of another phase); build the shield over this arena's controller"
        )


def _arena_collision_reward(base: Any) -> float:
    for source in (base, getattr(base, "tabular_dynamics", lambda: None)()):
        value = getattr(source, "collision_reward", None)
        if value is not None:
            return float(value)
    return _DEFAULT_COLLISION_PENALTY


def _name(names: tuple[str, ...], a: int | None) -> str:
    if a is None:
        return "-"
    return names[a] if 0 <= a < len(names) else str(a)


def _names(names: tuple[str, ...], mask: np.ndarray) -> str:
    return "{" + ", ".join(_name(names, int(a)) for a in np.flatnonzero(mask)) + "}"
