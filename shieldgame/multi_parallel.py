"""The k-learner game as the learners see it: a PettingZoo Parallel API view with the shields inside.

:func:`multi_parallel_env` is to :func:`shieldgame.multi_env` what
:class:`shieldgame.ShieldedEnv` is to the two-player game: the learners'
side of the game. The agents are the learner seats (``learner_0 ..
learner_{k-1}``; ``learner`` for k = 1) and they act at once; inside one
``step`` the view plays one cycle of the AEC game
(:class:`shieldgame.multi_game.raw_multi_env`): the proposals in index
order, then every shield seat's answer in turn order, each shield seeing the
proposals and the answers before it, then the world's move. Every answer
goes through the game's own checks (its seat's safe mask, the checks of the
executed step), so the guarantee is the game's: no joint action outside the
controller's safe set is ever executed, whatever the learners propose.

The shields are, by default, the structure's fallback shields (the proposal
when it is a safe answer, else the controller's ``fallback_answer``: the rule
of :class:`shieldgame.agents.multi_shields.JointFallbackShield`); any
players for the shield seats can be given instead (``shields=``, e.g.
``shieldgame.agents.multi_shields.predictive_shields(...)``). A shield's
answer outside its safe mask is refused with ``ValueError`` and nothing of
that cycle is executed (the learners may act again).

Observations are the learner seats' own (``{"observation": cell, "joint",
"action_mask"}``, or the shared ``Box`` with ``shared_observation=True``),
each with its mask since every learner is to move; ``infos`` of a learner
are its step record (the game's, once per step), with ``action_mask`` too
when ``mask_in="info"``. A proposal outside Enab_F(cell) raises
``ValueError`` before anything is played.
"""

from __future__ import annotations

import operator
from collections.abc import Mapping
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from shieldgame.arenas.base import MAX_COUNT, STOP, integer
from shieldgame.game_render import multi_text_frame
from shieldgame.multi_game import raw_multi_env
from shieldgame.multi_shared import SharedObservation, check_shared_options
from shieldgame.seats import DEPARTED

__all__ = ["multi_parallel_env", "MultiParallelEnv"]


def multi_parallel_env(world: Any, **options: Any) -> "MultiParallelEnv":
    """The learners' Parallel API view of the k-learner game over ``world`` (see :class:`~shieldgame.multi_parallel.MultiParallelEnv`)."""
    return MultiParallelEnv(world, **options)


class MultiParallelEnv(ParallelEnv):
    """The k-learner shield game as a PettingZoo ``ParallelEnv`` of its learners, the shields inside.

    Args:
        world: a joint world such as :class:`shieldgame.arenas.multi.MultiGridArena`.
        structure: ``"centralized"`` or ``"factored"``, the joint controller
            (as :class:`~shieldgame.multi_game.raw_multi_env`).
        controller: a joint controller built for ``world`` (default: the one ``structure`` names).
        shields: shield seat name -> player (``act``, ``observe``, ``reset``) for
            every shield seat; default: the controller's fallback shields.
        shared_observation, encoding, mask_in: the game's shared observation
            (:mod:`shieldgame.multi_shared`) for the learner seats.
        render_mode: ``None``, ``"human"`` (prints each frame) or ``"ansi"``.
        max_cycles: truncate after this many steps, or ``None`` (an attribute too).
        intervention_reward: added to a learner's reward when its shield
            replaced its proposal (default 0.0: off), reported in its info
            beside ``world_reward`` (as :class:`~shieldgame.multi_game.raw_multi_env`).

    The view holds its own game (``game``), which holds the world until ``close()``.
    """

    metadata = {  # noqa: RUF012 (PettingZoo's class attribute)
        "render_modes": ["human", "ansi"],
        "name": "shieldgame_multi_parallel_v0",
        "is_parallelizable": True,
        "render_fps": 4,
    }

    def __init__(
        self,
        world: Any,
        *,
        structure: str | None = None,
        controller: Any = None,
        shields: Mapping[str, Any] | None = None,
        shared_observation: bool = False,
        encoding: str = "onehot",
        mask_in: str = "observation",
        render_mode: str | None = None,
        max_cycles: int | None = None,
        intervention_reward: float = 0.0,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        # The game inside keeps its own observations: they are what the shield players read.
        self.game = raw_multi_env(
            world,
            structure=structure,
            controller=controller,
            max_cycles=max_cycles,
            intervention_reward=intervention_reward,
        )
        game = self.game
        shared = check_shared_options(shared_observation, encoding, mask_in)
        self._shared = (
            SharedObservation(
                game._world, game.n_actions, game._time_scale(game._world, game.controller), encoding, mask_in
            )
            if shared
            else None
        )
        self._no_answers = [DEPARTED] * game.n_learners
        self.render_mode = render_mode
        self.controller = game.controller
        self.structure = game.structure
        self.possible_agents = list(game.learners)
        self.agents: list[str] = []
        self._index = {name: i for i, name in enumerate(game.learners)}
        self.observation_spaces = {
            name: game.observation_spaces[name] if self._shared is None else self._shared.space
            for name in self.possible_agents
        }
        self.action_spaces = {name: game.action_spaces[name] for name in self.possible_agents}
        self.shields = None if shields is None else _checked_shields(shields, game.shields)
        self._info_masks = shared and mask_in == "info"

    # -- spaces and options --------------------------------------------------
    def observation_space(self, agent: str) -> spaces.Space:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Space:
        return self.action_spaces[agent]

    @property
    def max_cycles(self) -> int | None:
        """Truncate the episode after this many steps (``None``: the world's own truncation only)."""
        return self.game.max_cycles

    @max_cycles.setter
    def max_cycles(self, value: int | None) -> None:
        self.game.max_cycles = None if value is None else integer(value, "max_cycles", minimum=1, maximum=MAX_COUNT)

    # -- Parallel API -----------------------------------------------------------
    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, Any], dict[str, dict[str, Any]]]:
        game = self.game
        game.reset(seed=seed, options=options)
        if self.shields is not None:
            seeds = (
                [None] * game.n_learners
                if seed is None
                else [int(s.generate_state(1)[0]) for s in np.random.SeedSequence(seed).spawn(game.n_learners)]
            )
            for name, player_seed in zip(game.shields, seeds):
                self.shields[name].reset(seed=player_seed)
        self.agents = list(game.learners)
        observations = {name: self._observation(i) for i, name in enumerate(game.learners)}
        infos = {name: self._info(i, game.infos[name]) for i, name in enumerate(game.learners)}
        self._after_move()
        return observations, infos

    def step(
        self, actions: Mapping[str, Any]
    ) -> tuple[dict[str, Any], dict[str, float], dict[str, bool], dict[str, bool], dict[str, dict[str, Any]]]:
        game = self.game
        if not game._started:
            raise ValueError("step() before reset(): the view has no state yet; call reset() first")
        if not self.agents:
            raise ValueError(
                "step() after the episode ended (every learner has left or it was truncated); call reset()"
            )
        proposals = self._proposals(actions)
        acting = [self._index[name] for name in self.agents]
        try:
            _play_cycle(game, acting, proposals, self._answer)
        except BaseException:
            _abandon_cycle(game)  # a refused or failed answer: nothing of this cycle was executed
            raise
        if self.shields is not None:
            for i, outcome in enumerate(game.last_outcomes):
                if outcome is not None:
                    self.shields[game.shields[i]].observe(outcome)
        results = self._results(acting)
        while game.agents and (game.terminations[game.agent_selection] or game.truncations[game.agent_selection]):
            game.step(None)  # the seats of learners that left step out, as PettingZoo's AEC loop does
        _, _, terminations, truncations, _ = results
        self.agents = [name for name in terminations if not (terminations[name] or truncations[name])]
        self._after_move()
        return results

    def _results(
        self, acting: list[int]
    ) -> tuple[dict[str, Any], dict[str, float], dict[str, bool], dict[str, bool], dict[str, dict[str, Any]]]:
        """The step's observations, rewards, terminations, truncations and infos of the learners that acted."""
        game = self.game
        names = [game.learners[i] for i in acting]
        return (
            {name: self._observation(i) for i, name in zip(acting, names)},
            {name: game.rewards[name] for name in names},
            {name: game.terminations[name] for name in names},
            {name: game.truncations[name] for name in names},
            {name: self._info(i, game.infos[name]) for i, name in zip(acting, names)},
        )

    def _proposals(self, actions: Mapping[str, Any]) -> list[int]:
        """Every acting learner's proposal, in index order, checked before anything is played."""
        if not isinstance(actions, Mapping):
            raise TypeError(f"actions must be a dict of learner -> action, got {type(actions).__name__}")
        if len(actions) != len(self.agents) or not all(name in actions for name in self.agents):
            unknown = sorted(set(actions) - set(self.agents), key=str)
            if unknown:
                raise ValueError(
                    f"actions for {unknown}, which are not learners in the game now (agents: {self.agents})"
                )
            missing = [name for name in self.agents if name not in actions]
            raise ValueError(f"every learner still in the game acts at once; no action for {missing}")
        # The game's own check: an int in range and in Enab_F(cell), else ValueError naming the learner.
        game = self.game
        enabled, n_actions = game._enabled_rows, game.n_actions
        out = []
        for name in self.agents:
            a = actions[name]
            if not (a.__class__ is int and 0 <= a < n_actions and enabled[game.joint[self._index[name]]][a]):
                a = game._check_action(name, a)
            out.append(a)
        return out

    def _answer(self, i: int) -> int:
        """Shield i's answer, its seat to move: its player's, or the fallback rule."""
        game = self.game
        if self.shields is not None:
            seat = game.shields[i]
            return self.shields[seat].act(game.observe(seat))
        proposed = game.proposals[i]
        mask = game._safe_answers(i)
        if mask[proposed]:
            return proposed
        if game._trusted_mask is not None and mask.any():
            # The library's controllers' fallback_answer, read off the seat's mask the game holds already.
            return STOP if mask[STOP] else int(np.argmax(mask))
        return operator.index(self.controller.fallback_answer(game.joint, game.t, game.answered(i)))

    def _observation(self, i: int) -> Any:
        """Learner i's observation at the start of a cycle (every learner to move): the game's, or the shared one."""
        game = self.game
        if self._shared is None:
            return game._learner_observation(i, True)
        mask = game._learner_observation(i, True)["action_mask"]
        cells = game.joint if game.n_learners > 1 else (game._cell(0),)  # one learner: its cell, also after leaving
        return self._shared.observation(self._shared.vector(i, cells, None, self._no_answers, game.t), mask)

    def _info(self, i: int, info: dict[str, Any]) -> dict[str, Any]:
        """Learner i's info: its step record (the reset form after reset), with its action mask when ``mask_in="info"``.

        The game never changes a record once made, so it is handed out as it is; with the mask it is a copy.
        """
        if not self._info_masks:
            return info
        game = self.game
        live = game.joint[i] != DEPARTED and not game.truncations.get(game.learners[i], True)
        return info | {"action_mask": game._enabled[game._cell(i)].copy() if live else game._zero_mask.copy()}

    # -- rendering and the world -----------------------------------------------
    def _after_move(self) -> None:
        if self.render_mode == "human":
            self.render()

    def render(self) -> str | None:
        """The current frame: the world's map and the last step's proposals and answers."""
        if self.render_mode is None:
            gymnasium.logger.warn("render() called without a render_mode; pass render_mode='ansi'")
            return None
        if not self.game._started:
            raise RuntimeError("render() called before reset()")
        text = multi_text_frame(self.game)
        if self.render_mode == "human":
            print(text, end="")
            return None
        return text

    def close(self) -> None:
        """Release the world (the view's game holds it until then)."""
        self.game.close()

    def __str__(self) -> str:
        return self.metadata["name"]


def _checked_shields(shields: Mapping[str, Any], seats: list[str]) -> dict[str, Any]:
    """A player (``act``, ``observe``, ``reset``) for every shield seat, or ValueError / TypeError naming the gap."""
    if not isinstance(shields, Mapping):
        raise TypeError(f"shields must be a dict of shield seat -> player, got {type(shields).__name__}")
    missing = [seat for seat in seats if seat not in shields]
    extra = sorted(set(shields) - set(seats), key=str)
    if missing or extra:
        raise ValueError(f"shields must name every shield seat {seats}; missing {missing}, unknown {extra}")
    for seat in seats:
        lacking = [m for m in ("act", "observe", "reset") if not callable(getattr(shields[seat], m, None))]
        if lacking:
            raise TypeError(f"the player for {seat} has no {lacking[0]}() (a shield player needs act, observe, reset)")
    return dict(shields)


def _play_cycle(game: raw_multi_env, acting: list[int], proposals: list[int], answer: Any) -> None:
    """One cycle of the AEC game, leaving it as its 2k ``step`` calls would: the proposals, each answer, the move.

    ``proposals`` are checked already (Enab_F); ``answer(i)`` is shield i's
    move, asked with its seat to move (``agent_selection``), and checked
    against its seat's mask as ``step`` checks it: an answer outside it raises
    ``ValueError`` before the world moves. The world moves through the game's
    own ``_execute`` (the checks of the executed step, rewards, records).
    """
    cumulative = game._cumulative_rewards
    if game._rewards_set:  # the last step's rewards were accumulated once; they are not paid again
        game.rewards = dict.fromkeys(game.agents, 0.0)
        game._rewards_set = False
    learners, shields = game.learners, game.shields
    for i, a in zip(acting, proposals):
        cumulative[learners[i]] = 0.0
        game._propose(i, a)
    n_actions = game.n_actions
    for i in acting:
        seat = shields[i]
        game.agent_selection = seat
        a = answer(i)
        if not (a.__class__ is int and 0 <= a < n_actions and game._safe_answers(i)[a]):
            a = game._check_action(seat, a)  # the full check and its error
        cumulative[seat] = 0.0
        game._answer(i, a)
    game._execute()
    game._accumulate_rewards()
    if game._watch_moves:
        game._after_move()


def _abandon_cycle(game: raw_multi_env) -> None:
    """Take back this cycle's proposals and answers (nothing was executed): the learners are to move again."""
    k = game.n_learners
    game.proposals = [DEPARTED] * k
    game.answers = [DEPARTED] * k
    game._new_cycle()
    first = game._next_live(game.learners, -1)
    game.agent_selection = first if first is not None else game.learners[0]
