"""The episode loop of the k-learner shield game and its records.

``play_multi(game, players, episodes=10, seed=0)`` plays whole episodes of
:func:`shieldgame.multi_env` (wrapped or raw) through the AEC API: every
seat's player acts on its observation (timed), and after every executed
joint step learner i and shield i are both told learner i's
:class:`~shieldgame.protocol.Outcome` (so deployed Dyna-Q learners keep
updating their own sample models). It returns a :class:`JointTrace`, one
:class:`JointStepRecord` per joint step.

Seeding as :func:`shieldgame.play`: with an int ``seed`` the arena of episode
``e`` is reset with ``seed + e`` and every player with a seed derived from
``(seed, e, seat)``, so the same call gives the same trace bit for bit.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from shieldgame.arenas.base import MAX_COUNT, integer
from shieldgame.credit import with_credit

__all__ = ["JointStepRecord", "JointTrace", "play_multi"]


@dataclass(frozen=True)
class JointStepRecord:
    """One joint step (one cycle of the k-learner game); tuples are per learner, -1 for learners that had left.

    ``illegal`` marks a cycle the wrapped game ended because a move was refused
    (nothing was executed; ``applied`` then holds the answers given so far).
    """

    episode: int
    t: int
    joint: tuple[int, ...]
    next_joint: tuple[int, ...]
    proposed: tuple[int, ...]
    applied: tuple[int, ...]
    rewards: tuple[float, ...]
    intervened: tuple[bool, ...]
    collisions: tuple[bool, ...]
    goals: tuple[bool, ...]
    verified_safe: bool
    illegal: bool
    learner_seconds: tuple[float, ...]
    shield_seconds: tuple[float, ...]


class JointTrace(list):
    """The records of :func:`play_multi` (a plain list) with summary statistics."""

    def episodes(self) -> list[dict[str, Any]]:
        """Per episode: steps, collisions, which learners reached their goals, each learner's steps, interventions."""
        out: dict[int, dict[str, Any]] = {}
        for r in self:
            e = out.setdefault(
                r.episode,
                {
                    "episode": r.episode,
                    "start": r.joint,
                    "steps": 0,
                    "collisions": 0,
                    "goals": [False] * len(r.joint),
                    "learner_steps": [0] * len(r.joint),
                    "interventions": 0,
                    "illegal": False,
                },
            )
            e["steps"] += 1
            e["collisions"] += sum(r.collisions)
            e["interventions"] += sum(r.intervened)
            e["illegal"] = e["illegal"] or r.illegal
            for i, cell in enumerate(r.joint):
                if cell >= 0:
                    e["learner_steps"][i] += 1
                if r.goals[i]:
                    e["goals"][i] = True
        for e in out.values():
            e["success"] = all(e["goals"]) and e["collisions"] == 0
        return [out[k] for k in sorted(out)]

    def summary(self) -> dict[str, float]:
        """Totals over the trace: episodes, joint steps, collisions, success rate, interventions, decision times."""
        eps = self.episodes()
        shield = [s for r in self for s, c in zip(r.shield_seconds, r.joint) if c >= 0]
        learner = [s for r in self for s, c in zip(r.learner_seconds, r.joint) if c >= 0]
        return {
            "episodes": len(eps),
            "steps": len(self),
            "collisions": int(sum(e["collisions"] for e in eps)),
            "success_rate": float(np.mean([e["success"] for e in eps])) if eps else 0.0,
            "goal_rate": float(np.mean([g for e in eps for g in e["goals"]])) if eps else 0.0,
            "interventions": int(sum(e["interventions"] for e in eps)),
            "shield_seconds_mean": float(np.mean(shield)) if shield else 0.0,
            "shield_seconds_max": float(np.max(shield)) if shield else 0.0,
            "learner_seconds_mean": float(np.mean(learner)) if learner else 0.0,
        }


def _seeds(seed: int | None, episode: int, n: int) -> tuple[int | None, list[int | None]]:
    if seed is None:
        return None, [None] * n
    children = np.random.SeedSequence([seed, episode]).spawn(n)
    return seed + episode, [int(c.generate_state(1)[0]) for c in children]


def play_multi(
    game: Any,
    players: Mapping[str, Any],
    *,
    episodes: int = 1,
    seed: int | None = None,
    starts: Sequence[int] | Callable[[int], Sequence[int] | None] | None = None,
    on_step: Callable[[JointStepRecord], bool | None] | None = None,
    credit: str | None = None,
    proposal_penalty: float | None = None,
) -> JointTrace:
    """Play ``episodes`` episodes of a k-learner game with one player per seat.

    Args:
        game: ``shieldgame.multi_env(...)`` or ``raw_multi_env(...)``.
        players: seat name -> player (``act``, ``observe``, ``reset``), for every seat.
        episodes: how many (>= 1).
        seed: seeds the arena and the players (see the module docstring).
        starts: the learners' start cells for every episode, or ``starts(e)``.
        on_step: called with each record; returning True stops the run.
        credit, proposal_penalty: every learner's credit rule for this run and
            the penalty of a replaced proposal under ``"both"``, as in
            :func:`shieldgame.play` (None: each learner's own config).
    """
    episodes = integer(episodes, "episodes", minimum=1, maximum=MAX_COUNT)
    raw = game.unwrapped
    missing = [name for name in raw.possible_agents if name not in players]
    if missing:
        raise ValueError(f"play_multi needs a player for every seat; missing {missing}")
    seats = list(raw.possible_agents)
    players = {
        name: with_credit(player, credit, proposal_penalty, "play_multi") if name in raw.learners else player
        for name, player in players.items()
    }
    trace = JointTrace()
    for e in range(episodes):
        arena_seed, player_seeds = _seeds(seed, e, len(seats))
        start = starts(e) if callable(starts) else starts
        game.reset(seed=arena_seed, options=None if start is None else {"start": tuple(start)})
        for name, s in zip(seats, player_seeds):
            players[name].reset(seed=s)
        if _play_episode(game, raw, players, e, trace, on_step):
            break
    return trace


def _play_episode(
    game: Any,
    raw: Any,
    players: Mapping[str, Any],
    episode: int,
    trace: JointTrace,
    on_step: Callable[[JointStepRecord], bool | None] | None,
) -> bool:
    k = raw.n_learners
    seconds = ([0.0] * k, [0.0] * k)  # each learner's, each shield's decision time this cycle
    cycles = raw.cycles
    index = {name: i for i, name in enumerate(raw.learners)} | {name: i for i, name in enumerate(raw.shields)}
    shields = set(raw.shields)
    for agent in game.agent_iter():
        obs, _, terminated, truncated, _ = game.last()
        if terminated or truncated:
            game.step(None)
            continue
        tic = time.perf_counter()
        action = players[agent].act(obs)
        seconds[agent in shields][index[agent]] = time.perf_counter() - tic
        before = (raw.joint, raw.t, list(raw.proposals), list(raw.answers))
        game.step(action)
        if raw.cycles != cycles:  # the world moved
            cycles = raw.cycles
            record = _executed(raw, players, episode, seconds)
            seconds = ([0.0] * k, [0.0] * k)
        elif game.agents and all(game.terminations.get(a, False) for a in game.agents):
            # The wrapped game refused the move (TerminateIllegalWrapper): game over, nothing executed.
            record = _refused(episode, before, index[agent] if agent in shields else None, action, seconds)
        else:
            continue
        trace.append(record)
        if on_step is not None and on_step(record):
            return True
    return False


def _executed(
    raw: Any, players: Mapping[str, Any], episode: int, seconds: tuple[list[float], list[float]]
) -> JointStepRecord:
    """The record of the joint step just executed, after telling learner i and shield i learner i's outcome."""
    step, outcomes = raw.last_step, raw.last_outcomes
    for i, outcome in enumerate(outcomes):
        if outcome is not None:
            players[raw.learners[i]].observe(outcome)
            players[raw.shields[i]].observe(outcome)
    return JointStepRecord(
        episode,
        step["t"],
        step["joint"],
        step["next_joint"],
        step["joint_proposed"],
        step["joint_applied"],
        tuple(0.0 if o is None else o.reward for o in outcomes),
        tuple(a != p and c >= 0 for a, p, c in zip(step["joint_applied"], step["joint_proposed"], step["joint"])),
        step["collisions"],
        step["goals"],
        step["verified_safe"],
        False,
        tuple(seconds[0]),
        tuple(seconds[1]),
    )


def _refused(
    episode: int, before: tuple, shield: int | None, action: Any, seconds: tuple[list[float], list[float]]
) -> JointStepRecord:
    """The record of a cycle the wrapped game ended on a refused move (``shield``: the refused shield's index)."""
    joint, t, proposals, answers = before
    k = len(joint)
    if shield is not None:
        answers[shield] = int(action)
    return JointStepRecord(
        episode,
        t,
        joint,
        joint,
        tuple(proposals),
        tuple(answers),
        (0.0,) * k,
        (False,) * k,
        (False,) * k,
        (False,) * k,
        False,
        True,
        tuple(seconds[0]),
        tuple(seconds[1]),
    )
