"""The game's contract: the agent names, the player protocol, the outcome of a step and its record.

Everything the shield game (:mod:`shieldgame.game`), its episode loop
(:func:`shieldgame.play`, in :mod:`shieldgame.episode_loop`) and the players (:mod:`shieldgame.agents`) agree
on lives here, on the floor that defines the game:

* :data:`LEARNER`, :data:`SHIELD`, :data:`AGENTS`: the two agent names, in
  the order they move every cycle.
* :class:`Agent`: a player is asked to ``act`` on an observation dict
  (PettingZoo convention: ``{"observation": ..., "action_mask": ...}``), is
  told what happened with ``observe`` and is ``reset`` between episodes.
  Learners and shields are both players; what they see differs (see
  :mod:`shieldgame.game`), the protocol does not.
* :class:`ValueLearner`: a learner a predictive shield can plan with.
* :class:`Outcome`: what one real time step did, built once by the game
  (``raw_env.last_outcome``) and told to both players.
* :class:`StepRecord`: one row of a :class:`shieldgame.episode_loop.Trace`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

__all__ = ["LEARNER", "SHIELD", "AGENTS", "Agent", "ValueLearner", "Outcome", "StepRecord"]

#: The learner's agent name in the two-player game.
LEARNER = "learner"
#: The shield's agent name in the two-player game.
SHIELD = "shield"
#: The two agent names in turn order: the learner proposes, then the shield answers.
AGENTS: tuple[str, str] = (LEARNER, SHIELD)


@dataclass(frozen=True)
class Outcome:
    """What one real time step did, as told to every player after it.

    ``proposed`` is the learner's action, ``applied`` the one the shield let
    through (and the arena executed). Learners learn from ``applied``: that is
    the transition that actually happened. ``t`` is the time of the decision;
    ``info`` is the game's step info (``intervened``, ``verified_safe``,
    ``collision``, ``goal``, ...).
    """

    state: int
    proposed: int
    applied: int
    reward: float
    next_state: int
    terminated: bool
    truncated: bool
    t: int
    info: Mapping[str, Any] = field(default_factory=dict)


@runtime_checkable
class Agent(Protocol):
    """A player: learner, shield, random walker or a person at a keyboard."""

    def reset(self, *, seed: int | None = None) -> None:
        """Start a new episode (and reseed the player's own generator if given)."""

    def act(self, observation: Mapping[str, Any]) -> int:
        """Choose an action for ``observation`` (a dict with an ``action_mask``)."""

    def observe(self, outcome: Outcome) -> None:
        """Learn from (or just record) the outcome of the last time step."""


@runtime_checkable
class ValueLearner(Agent, Protocol):
    """A learner a predictive shield can plan with: Q-values and a sample model.

    ``q_table`` is the learner's float64 (n_states, n_actions) Q-table when it
    keeps one, such that ``q_values(s)`` is exactly row ``s`` of it (tabular
    Dyna-Q, Q-learning); ``None`` otherwise (a network). A shield may read the
    table in place instead of asking ``q_values`` state by state.
    """

    n_states: int
    n_actions: int

    def q_values(self, states: int | np.ndarray) -> np.ndarray:
        """Q(s, .) as shape (n_actions,) for one state, (len(states), n_actions) for many."""

    @property
    def q_table(self) -> np.ndarray | None:
        """The (S, A) float64 Q-table ``q_values`` reads, or None when there is none."""

    @property
    def model(self) -> Any:
        """The learned sample model M (a :class:`shieldgame.sample_model.SampleModel`-like object)."""


@dataclass(frozen=True)
class StepRecord:
    """One real time step (one game cycle) as :func:`shieldgame.play` records it.

    ``illegal`` marks a move the wrapped game refused (nothing was executed:
    ``applied`` is the refused action, or -1 when the learner's proposal was
    refused; ``next_state`` equals ``state``). ``diagnostics`` is a copy of the
    shield's ``last_diagnostics`` for this step (empty if it keeps none).
    """

    episode: int
    t: int
    state: int
    proposed: int
    applied: int
    next_state: int
    reward: float
    shield_reward: float
    intervened: bool
    verified_safe: bool
    collision: bool
    goal: bool
    terminated: bool
    truncated: bool
    illegal: bool
    learner_seconds: float
    shield_seconds: float
    diagnostics: Mapping[str, Any] = field(default_factory=dict)
