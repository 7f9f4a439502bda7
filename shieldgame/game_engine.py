"""The shield game's engine for k learners: :class:`ShieldGame`, the one AEC implementation of the game.

The two-player game (:class:`shieldgame.game.raw_env`, one arena) and the
k-learner game (:class:`shieldgame.multi_game.raw_multi_env`, a joint world)
are its "seat worlds": each gives its seats' observations, masks and move;
the cycle, the checks on every move, rewards, terminations, truncations,
infos, holding the arena and the render dispatch are written once here.
"""

from __future__ import annotations

import dataclasses
import operator
from typing import Any, Callable, Mapping

import gymnasium
import numpy as np
from gymnasium import spaces
from pettingzoo import AECEnv

from shieldgame.arenas.base import integer
from shieldgame.controller import PreconditionError
from shieldgame.game_checks import GameOptions, reset_options
from shieldgame.ownership import claim, release
from shieldgame.protocol import Outcome
from shieldgame.seats import DEPARTED, learner_seats, shield_seats

__all__ = ["ShieldGame"]

# Outcome is a frozen dataclass: its __init__ sets each of its nine fields through object.__setattr__.
# The game makes one per learner and step, so it fills the instance's fields directly (the same object).
_OUTCOME_FIELDS = tuple(f.name for f in dataclasses.fields(Outcome))


def outcome_from_row(row: tuple) -> Outcome:
    """``Outcome(*row)``, without the frozen dataclass's per-field setattr."""
    outcome = object.__new__(Outcome)
    outcome.__dict__.update(zip(_OUTCOME_FIELDS, row))
    return outcome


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
    world": a single arena and its :class:`~shieldgame.SafetyController` for one learner
    (:class:`~shieldgame.raw_env`, k = 1), or a joint world and a joint controller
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
    #: added to a learner's reward when its shield changed its proposal (0: off)
    intervention_reward: float = 0.0

    def _init_seats(
        self,
        k: int,
        arena_owner: Any,
        space_of: Callable[[bool], spaces.Space],
        n_actions: int,
        options: GameOptions,
        *,
        after_move: bool = False,
    ) -> None:
        """The seats, spaces and bookkeeping of a game of k learners (``options`` checked by ``game_options``).

        ``after_move``: the world's ``_after_move`` has work to do after every move (it is called in
        the human render mode anyway, for the frame).
        """
        self.n_learners = k
        self._single = k == 1
        self.n_actions = n_actions
        self.enforce_safety = bool(options.enforce_safety)
        self.intervention_cost = options.intervention_cost
        self.collision_penalty = options.collision_penalty
        self.render_mode = options.render_mode
        self.max_cycles = None if options.max_cycles is None else int(options.max_cycles)
        self._watch_moves = bool(after_move)
        self.learners = learner_seats(k)
        self.shields = shield_seats(k)
        self._index = {name: i for i, name in enumerate(self.learners)} | {
            name: i for i, name in enumerate(self.shields)
        }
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
        #: this cycle's proposals and answers (DEPARTED: not given yet, or the learner has left)
        self.proposals = [DEPARTED] * k
        self.answers = [DEPARTED] * k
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
        claim(self, arena_owner)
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
            self._outcomes = tuple(None if row is None else outcome_from_row(row) for row in self._outcome_rows)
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
            claim(self, self._owned)
            self._holds_arena = True
        infos = self._start(seed, options)
        self._started = True
        self.proposals = [DEPARTED] * self.n_learners
        self.answers = [DEPARTED] * self.n_learners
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
            self._record_read(i)
            # One learner (still playing, since it moves): its shield follows it.
            self.agent_selection = (
                self.shields[0]
                if self._single
                else (self._next_live(self.learners, i) or self._next_live(self.shields, -1))
            )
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

    def _idle_info(self, i: int) -> dict[str, Any]:
        """Learner i's seats' info between its step records: the form ``reset`` gives.

        This is the one-arena world's (its state, clock and a memory controller's memory); the joint
        world adds the joint state.
        """
        info = {"state": self.state_index, "t": self.t}
        if getattr(self, "_with_memory", False):
            info.update(self.controller.memory_info(self.memory))
        return info

    def _record_read(self, i: int) -> None:
        """Learner i has moved on from the last step: its seats' infos drop that step's record.

        The learner read the record in ``last()`` before its move, so a loop that reads ``last()`` before
        every move (PettingZoo's ``agent_iter``, Tianshou's collector) sees each record once.
        """
        info = self._idle_info(i)
        self.infos[self.learners[i]] = info
        self.infos[self.shields[i]] = info.copy()

    def _was_dead_step(self, action: Any) -> None:
        """A finished seat steps out; a learner's shield then forgets the learner's last record too (read once)."""
        agent = self.agent_selection
        super()._was_dead_step(action)
        if self._is_shield[agent]:
            return
        i = self._index[agent]
        old = self.infos.get(self.shields[i])
        if old is not None:
            info = self._idle_info(i)
            info.update({key: old[key] for key in ("action_mask", "safe_mask") if key in old})
            self.infos[self.shields[i]] = info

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
            rewards_now[shield] = (penalty if info["collision"] else 0.0) - (cost if info["intervened"] else 0.0)
            # Each seat's info is its own dict (the shared observation adds its masks to them); the
            # learner keeps the one the world made unless that is also the step record.
            seat_infos[learner] = info.copy() if info is record else info
            seat_infos[shield] = info.copy()
            rewards_now[learner] = reward + self._intervention_term(seat_infos[learner], info, reward)
            if gone:
                self.terminations[learner] = self.terminations[shield] = ended = True
            elif truncated:
                self.truncations[learner] = self.truncations[shield] = ended = True
            rows.append(
                (
                    info["state"],
                    info["proposed"],
                    info["applied"],
                    reward,
                    info["next_state"],
                    gone,
                    truncated and not gone,
                    info["t"],
                    info,
                )
            )
        self.rewards = rewards_now
        self._rewards_set = True
        self.last_step = record
        self._outcome_rows, self._outcomes = rows, None
        k = self.n_learners
        self.proposals = [DEPARTED] * k
        self.answers = [DEPARTED] * k
        self._new_cycle()
        first = None if self._single else self._next_live(self.learners, -1)
        self.agent_selection = first if first is not None else self.learners[0]
        if ended:  # earlier finished seats have all stepped out before this cycle could be played
            self._deads_step_first()

    def _intervention_term(self, learner_info: dict[str, Any], info: Mapping[str, Any], world_reward: float) -> float:
        """The learner's ``intervention_reward`` for this step (0 unless its proposal was replaced).

        When the option is set the learner's info tells it apart from the world's reward
        (``intervention_reward``, ``world_reward``), as :class:`shieldgame.ShieldedEnv`'s info does; the
        learner's reward is their sum, its ``Outcome`` keeps the world's.
        """
        term = self.intervention_reward if info["intervened"] else 0.0
        if self.intervention_reward:
            learner_info["intervention_reward"] = term
            learner_info["world_reward"] = world_reward
        return term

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
            release(self, self._owned)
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
            claim(self, self._owned)

    def __str__(self) -> str:
        return self.metadata["name"]
