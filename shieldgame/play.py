"""Run the shield game with a pair of players and keep one record per real step.

``play(env, {"learner": learner, "shield": shield}, episodes=10, seed=0)``
plays whole episodes through the AEC API (wrapped ``env()`` or ``raw_env``),
times each player's decision, calls ``observe`` on *both* players after every
executed step (so a deployed Dyna-Q keeps updating its sample model,
Algorithm 1 line 16) and returns a :class:`Trace`: a list of
:class:`StepRecord` with helpers for numpy columns and summary statistics.

Seeding: with ``seed`` the arena of episode ``i`` is reset with ``seed + i``
and the players with seeds derived from ``(seed, i)``
(``numpy.random.SeedSequence``), so an episode can be replayed on its own and
the same call gives the same trace bit for bit (decision times aside).
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, fields
from typing import Any

import numpy as np

# The game's agent names (shieldgame.game.AGENTS), spelled out so that
# importing this module (done by ``import shieldgame``) does not load PettingZoo.
LEARNER, SHIELD = "learner", "shield"

__all__ = ["StepRecord", "EpisodeSummary", "Trace", "play"]


@dataclass(frozen=True)
class StepRecord:
    """One real time step (one game cycle).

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


@dataclass(frozen=True)
class EpisodeSummary:
    """Per-episode totals of a :class:`Trace`."""

    episode: int
    start: int
    steps: int
    ret: float
    collisions: int
    goal: bool
    truncated: bool
    illegal: bool
    interventions: int
    planned_steps: int
    shield_seconds: float


_SCALAR_FIELDS = tuple(f.name for f in fields(StepRecord) if f.name != "diagnostics")


class Trace(list):
    """The records of :func:`play`, a plain ``list`` of :class:`StepRecord` with column helpers."""

    def column(self, name: str) -> np.ndarray:
        """One record field (or ``diag_<key>`` for a diagnostics key) as a numpy array."""
        arrays = self.as_arrays()
        if name not in arrays:
            raise ValueError(f"unknown column {name!r}; known: {sorted(arrays)}")
        return arrays[name]

    def as_arrays(self) -> dict[str, np.ndarray]:
        """Every field as a numpy column; diagnostics keys as ``diag_<key>``.

        Numeric diagnostics become float columns (NaN where a step lacks the
        key), others object columns (None where missing).
        """
        out: dict[str, np.ndarray] = {}
        for name in _SCALAR_FIELDS:
            values = [getattr(r, name) for r in self]
            out[name] = np.array(values, dtype=_dtype_of(name))
        keys: list[str] = []
        for r in self:
            for k in r.diagnostics:
                if k not in keys:
                    keys.append(k)
        for k in keys:
            values = [r.diagnostics.get(k) for r in self]
            present = [v for v in values if v is not None]
            if present and all(isinstance(v, (int, float, bool, np.integer, np.floating, np.bool_)) for v in present):
                out[f"diag_{k}"] = np.array([np.nan if v is None else float(v) for v in values], dtype=np.float64)
            else:
                col = np.empty(len(values), dtype=object)
                col[:] = values
                out[f"diag_{k}"] = col
        return out

    def episodes(self) -> list[EpisodeSummary]:
        """One :class:`EpisodeSummary` per episode, in order."""
        groups: dict[int, list[StepRecord]] = {}
        for r in self:
            groups.setdefault(r.episode, []).append(r)
        out = []
        for ep, recs in groups.items():
            last = recs[-1]
            out.append(EpisodeSummary(
                episode=ep,
                start=recs[0].state,
                steps=sum(1 for r in recs if not r.illegal),
                ret=float(sum(r.reward for r in recs)),
                collisions=sum(1 for r in recs if r.collision),
                goal=any(r.goal for r in recs),
                truncated=bool(last.truncated),
                illegal=any(r.illegal for r in recs),
                interventions=sum(1 for r in recs if r.intervened),
                planned_steps=sum(1 for r in recs if r.diagnostics.get("planned")),
                shield_seconds=float(sum(r.shield_seconds for r in recs)),
            ))
        return out

    def summary(self) -> dict[str, float]:
        """Totals and rates over the whole trace (decision times in seconds)."""
        eps = self.episodes()
        shield_t = np.array([r.shield_seconds for r in self], dtype=np.float64)
        planned = np.array([r.shield_seconds for r in self if r.diagnostics.get("planned")], dtype=np.float64)
        return {
            "episodes": len(eps),
            "steps": sum(e.steps for e in eps),
            "collisions": sum(e.collisions for e in eps),
            "goal_rate": float(np.mean([e.goal for e in eps])) if eps else float("nan"),
            "mean_return": float(np.mean([e.ret for e in eps])) if eps else float("nan"),
            "mean_steps": float(np.mean([e.steps for e in eps])) if eps else float("nan"),
            "interventions": sum(e.interventions for e in eps),
            "illegal": sum(1 for e in eps if e.illegal),
            "planned_steps": sum(e.planned_steps for e in eps),
            "shield_seconds_mean": float(shield_t.mean()) if len(shield_t) else float("nan"),
            "shield_seconds_max": float(shield_t.max()) if len(shield_t) else float("nan"),
            "planned_seconds_median": float(np.median(planned)) if len(planned) else float("nan"),
        }

    def to_dicts(self) -> list[dict[str, Any]]:
        """The records as plain dicts (for JSON/CSV writers)."""
        return [asdict(r) for r in self]


def _dtype_of(name: str) -> Any:
    if name in ("reward", "shield_reward", "learner_seconds", "shield_seconds"):
        return np.float64
    if name in ("intervened", "verified_safe", "collision", "goal", "terminated", "truncated", "illegal"):
        return bool
    return np.int64


def _start_for(starts: int | Sequence[int] | None, episode: int) -> int | None:
    if starts is None:
        return None
    if isinstance(starts, (int, np.integer)):
        return int(starts)
    starts = list(starts)
    if not starts:
        raise ValueError("starts is empty; pass None to let the arena draw start states")
    return int(starts[episode % len(starts)])


def _player_seeds(seed: int | None, episode: int) -> tuple[int | None, int | None]:
    if seed is None:
        return None, None
    a, b = np.random.SeedSequence([int(seed), int(episode)]).generate_state(2)
    return int(a), int(b)


def play(
    env: Any,
    agents: Mapping[str, Any],
    *,
    episodes: int = 1,
    seed: int | None = None,
    starts: int | Sequence[int] | None = None,
    max_cycles: int | None = None,
) -> Trace:
    """Play ``episodes`` episodes of the shield game and return the per-step records.

    Args:
        env: ``shieldgame.env(...)`` or ``shieldgame.raw_env(...)``.
        agents: ``{"learner": player, "shield": player}`` (players follow
            :mod:`agents.base`: ``reset``, ``act``, ``observe``).
        episodes: how many episodes.
        seed: see the module docstring (None: unseeded).
        starts: start state of every episode (an int), one per episode
            (cycled), or None for the arena's own draw.
        max_cycles: stop an episode after this many real steps (the arena's
            own ``max_steps`` truncation applies anyway).

    A ``ValueError`` from ``raw_env`` (an illegal move) propagates: the raw
    game never executes it. In the wrapped game an illegal move ends the
    episode and is recorded with ``illegal=True``.
    """
    if set(agents) != {LEARNER, SHIELD}:
        raise ValueError(f"agents must be a dict with keys {[LEARNER, SHIELD]}, got {sorted(agents)}")
    if isinstance(episodes, bool) or not isinstance(episodes, (int, np.integer)) or episodes < 0:
        raise ValueError(f"episodes must be a non-negative integer, got {episodes!r}")
    if max_cycles is not None and (not isinstance(max_cycles, (int, np.integer)) or max_cycles < 1):
        raise ValueError(f"max_cycles must be a positive integer or None, got {max_cycles!r}")
    raw = env.unwrapped
    learner, shield = agents[LEARNER], agents[SHIELD]
    trace = Trace()
    for episode in range(int(episodes)):
        start = _start_for(starts, episode)
        learner_seed, shield_seed = _player_seeds(seed, episode)
        env.reset(seed=None if seed is None else int(seed) + episode, options=None if start is None else {"start": start})
        learner.reset(seed=learner_seed)
        shield.reset(seed=shield_seed)
        _play_episode(env, raw, learner, shield, episode, trace, max_cycles)
    return trace


def _play_episode(env: Any, raw: Any, learner: Any, shield: Any, episode: int, trace: Trace, max_cycles: int | None) -> None:
    state = proposed = None
    learner_dt = 0.0
    cycles = 0
    for agent in env.agent_iter():
        obs, _, terminated, truncated, _ = env.last()
        if terminated or truncated:
            env.step(None)
            continue
        player = learner if agent == LEARNER else shield
        tic = time.perf_counter()
        action = player.act(obs)
        dt = time.perf_counter() - tic
        before = raw.cycles
        if agent == LEARNER:
            state, proposed, learner_dt = raw.state_index, int(action), dt
            t = raw.t
            env.step(action)
            if raw.terminations.get(LEARNER, True) and raw.cycles == before:  # refused by the wrapper
                trace.append(_illegal(episode, t, state, proposed, -1, raw, learner_dt, 0.0, {}))
            continue
        t = raw.t
        env.step(action)
        diagnostics = dict(getattr(shield, "last_diagnostics", None) or {})
        if raw.cycles == before:  # the wrapper refused the shield's move: nothing executed
            trace.append(_illegal(episode, t, state, proposed, int(action), raw, learner_dt, dt, diagnostics))
            continue
        step = raw.last_step
        term, trunc = bool(raw.terminations[LEARNER]), bool(raw.truncations[LEARNER])
        reward = float(raw.rewards[LEARNER])
        record = StepRecord(
            episode=episode, t=int(step["t"]), state=int(step["state"]), proposed=int(step["proposed"]),
            applied=int(step["applied"]), next_state=int(step["next_state"]), reward=reward,
            shield_reward=float(raw.rewards[SHIELD]), intervened=bool(step["intervened"]),
            verified_safe=bool(step["verified_safe"]), collision=bool(step["collision"]), goal=bool(step["goal"]),
            terminated=term, truncated=trunc, illegal=False, learner_seconds=learner_dt, shield_seconds=dt,
            diagnostics=diagnostics,
        )
        trace.append(record)
        # The protocol's message type lives with the players (agents.base);
        # imported here, lazily, so that shieldgame does not load agents on import.
        from shieldgame.agents.base import Outcome

        outcome = Outcome(
            state=record.state, proposed=record.proposed, applied=record.applied, reward=reward,
            next_state=record.next_state, terminated=term, truncated=trunc, t=record.t, info=dict(step),
        )
        learner.observe(outcome)  # a deployed learner updates its model here (line 16)
        shield.observe(outcome)
        cycles += 1
        if max_cycles is not None and cycles >= max_cycles and not (term or trunc):
            return


def _illegal(
    episode: int, t: int, state: int | None, proposed: int | None, applied: int, raw: Any,
    learner_dt: float, shield_dt: float, diagnostics: Mapping[str, Any],
) -> StepRecord:
    s = -1 if state is None else int(state)
    return StepRecord(
        episode=episode, t=int(t), state=s, proposed=-1 if proposed is None else int(proposed), applied=int(applied),
        next_state=s, reward=0.0, shield_reward=float(raw.rewards.get(SHIELD, 0.0)) if raw.rewards else 0.0,
        intervened=applied != proposed, verified_safe=False, collision=False, goal=False, terminated=True,
        truncated=False, illegal=True, learner_seconds=float(learner_dt), shield_seconds=float(shield_dt),
        diagnostics=dict(diagnostics),
    )
