"""The one episode loop of the shield game, with a per-step hook, and its records.

``play(env, {"learner": learner, "shield": shield}, episodes=10, seed=0)``
plays whole episodes through the AEC API (wrapped ``env()`` or ``raw_env``),
times each player's decision, tells *both* players the game's
:class:`~shieldgame.protocol.Outcome` after every executed step (so a deployed
Dyna-Q keeps updating its sample model, Algorithm 1 line 16) and returns a
:class:`Trace`: a list of :class:`~shieldgame.protocol.StepRecord` with
helpers for numpy columns and summary statistics.

Everything that watches or steers a run does it through two hooks instead of
a loop of its own: ``on_episode(episode, game)`` after the resets, before the
first move (print or draw the first frame), and ``on_step(record, outcome)``
after both players observed a step (print a frame, credit the learner with its
proposal, check the step independently); ``on_step`` returning ``True`` stops
the run at once. ``outcome`` is ``None`` for a move the wrapped game refused.

Seeding: with an int ``seed`` the arena of episode ``i`` is reset with
``seed + i`` and the players with seeds derived from ``(seed, i)``
(``numpy.random.SeedSequence``), so an episode can be replayed on its own and
the same call gives the same trace bit for bit (decision times aside). A
callable ``seed(i) -> (arena seed, learner seed, shield seed)`` chooses them
itself (called after ``starts``).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, fields
from typing import Any, Union

import numpy as np
from pettingzoo import AECEnv

from shieldgame.arenas.base import MAX_COUNT, integer
from shieldgame.credit import with_credit
from shieldgame.game_checks import check_shield_for_game
from shieldgame.protocol import LEARNER, SHIELD, Outcome, StepRecord

__all__ = ["StepRecord", "EpisodeSummary", "Trace", "play", "StepHook", "EpisodeHook", "SeedPlan"]

#: ``on_step(record, outcome)``; returning True stops the run (outcome None: a refused move).
StepHook = Callable[[StepRecord, Union[Outcome, None]], Union[bool, None]]
#: ``on_episode(episode, game)``: after the resets of an episode, before its first move.
EpisodeHook = Callable[[int, Any], None]
#: ``seed(episode) -> (arena seed, learner seed, shield seed)``.
SeedPlan = Callable[[int], tuple[Union[int, None], Union[int, None], Union[int, None]]]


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
    """The records of :func:`play`, a plain ``list`` of :class:`~shieldgame.StepRecord` with column helpers."""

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
            out.append(
                EpisodeSummary(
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
                )
            )
        return out

    def summary(self) -> dict[str, float]:
        """Totals and rates over the whole trace (decision times in seconds)."""
        eps = self.episodes()
        shield_t = [r.shield_seconds for r in self]
        planned = [r.shield_seconds for r in self if r.diagnostics.get("planned")]
        return {
            "episodes": len(eps),
            "steps": sum(e.steps for e in eps),
            "collisions": sum(e.collisions for e in eps),
            "goal_rate": _statistic(np.mean, [e.goal for e in eps]),
            "mean_return": _statistic(np.mean, [e.ret for e in eps]),
            "mean_steps": _statistic(np.mean, [e.steps for e in eps]),
            "interventions": sum(e.interventions for e in eps),
            "illegal": sum(1 for e in eps if e.illegal),
            "planned_steps": sum(e.planned_steps for e in eps),
            "shield_seconds_mean": _statistic(np.mean, shield_t),
            "shield_seconds_max": _statistic(np.max, shield_t),
            "planned_seconds_median": _statistic(np.median, planned),
        }

    def to_dicts(self) -> list[dict[str, Any]]:
        """The records as plain dicts (for JSON/CSV writers)."""
        return [asdict(r) for r in self]


def _statistic(reduce: Callable[[np.ndarray], Any], values: Sequence[float]) -> float:
    """``reduce`` of ``values`` as a float, NaN for no values."""
    return float(reduce(np.asarray(values, dtype=np.float64))) if len(values) else float("nan")


def _dtype_of(name: str) -> Any:
    if name in ("reward", "shield_reward", "learner_seconds", "shield_seconds"):
        return np.float64
    if name in ("intervened", "verified_safe", "collision", "goal", "terminated", "truncated", "illegal"):
        return bool
    return np.int64


def _start_for(starts: int | Sequence[int] | Callable[[int], int | None] | None, episode: int) -> int | None:
    if starts is None:
        return None
    if callable(starts):
        start = starts(episode)
        return None if start is None else integer(start, "start state")
    if isinstance(starts, (int, np.integer)):
        return int(starts)
    starts = list(starts)
    if not starts:
        raise ValueError("starts is empty; pass None to let the arena draw start states")
    return int(starts[episode % len(starts)])


def _episode_seeds(seed: int | SeedPlan | None, episode: int) -> tuple[int | None, int | None, int | None]:
    if seed is None:
        return None, None, None
    if callable(seed):
        seeds = tuple(seed(episode))
        if len(seeds) != 3:
            raise ValueError(f"seed({episode}) must return (arena seed, learner seed, shield seed), got {seeds!r}")
        return seeds  # type: ignore[return-value]
    a, b = np.random.SeedSequence([int(seed), int(episode)]).generate_state(2)
    return int(seed) + episode, int(a), int(b)


def play(
    env: Any,
    agents: Mapping[str, Any],
    *,
    episodes: int | None = 1,
    seed: int | SeedPlan | None = None,
    starts: int | Sequence[int] | Callable[[int], int | None] | None = None,
    max_cycles: int | None = None,
    on_step: StepHook | None = None,
    on_episode: EpisodeHook | None = None,
    keep_trace: bool = True,
    credit: str | None = None,
    proposal_penalty: float | None = None,
) -> Trace:
    """Play ``episodes`` episodes of the shield game and return the per-step records.

    Args:
        env: ``shieldgame.env(...)`` or ``shieldgame.raw_env(...)``.
        agents: ``{"learner": player, "shield": player}`` (players follow
            :class:`shieldgame.protocol.Agent`: ``reset``, ``act``, ``observe``).
        episodes: how many episodes; ``None`` plays until ``on_step`` returns True.
        seed: an int, a :data:`~shieldgame.episode_loop.SeedPlan` or None (unseeded); see the module docstring.
        starts: start state of every episode (an int), one per episode
            (cycled), a callable ``episode -> start``, or None for the arena's own draw.
        max_cycles: stop an episode after this many real steps (the arena's
            own ``max_steps`` truncation applies anyway).
        on_step, on_episode: the hooks (module docstring).
        keep_trace: False keeps no records (long runs that only use ``on_step``):
            the returned trace is empty.
        credit, proposal_penalty: the learner's credit rule and penalty for this run (:mod:`shieldgame.credit`;
            None: the learner's own); given, a learner whose ``observe`` takes no credit is refused.

    A ``ValueError`` from ``raw_env`` (an illegal move) propagates: the raw
    game never executes it. In the wrapped game an illegal move ends the
    episode and is recorded with ``illegal=True``.
    """
    _check_play(env, agents, episodes, max_cycles, on_step)
    raw = env.unwrapped
    learner, shield = with_credit(agents[LEARNER], credit, proposal_penalty), agents[SHIELD]
    check_shield_for_game(raw, shield)  # a shield of another arena's controller is refused before any move
    run = _Run(env, raw, learner, shield, Trace(), max_cycles, on_step, keep_trace)
    episode = 0
    while episodes is None or episode < episodes:
        start = _start_for(starts, episode)
        arena_seed, learner_seed, shield_seed = _episode_seeds(seed, episode)
        env.reset(seed=arena_seed, options=None if start is None else {"start": start})
        learner.reset(seed=learner_seed)
        shield.reset(seed=shield_seed)
        if on_episode is not None:
            on_episode(episode, raw)
        if _play_episode(run, episode):
            break
        episode += 1
    return run.trace


def _check_play(env: Any, agents: Any, episodes: int | None, max_cycles: int | None, on_step: StepHook | None) -> None:
    """Refuse what :func:`play` cannot play, with a one-line message, before any reset."""
    if not isinstance(getattr(env, "unwrapped", None), AECEnv) or not hasattr(env.unwrapped, "last_outcome"):
        raise TypeError(f"env must be a shield game (shieldgame.env(...) or shieldgame.raw_env(...)), got {env!r}")
    if not isinstance(agents, Mapping):
        raise TypeError(f"agents must be a dict with keys {[LEARNER, SHIELD]}, got {agents!r}")
    if set(agents) != {LEARNER, SHIELD}:
        raise ValueError(f"agents must be a dict with keys {[LEARNER, SHIELD]}, got {sorted(agents)}")
    if episodes is None:
        if on_step is None:
            raise ValueError("episodes=None plays until on_step returns True; pass on_step, or a number of episodes")
    elif not _is_count(episodes, 0):
        raise ValueError(f"episodes must be an integer in 0..{MAX_COUNT} or None, got {episodes!r}")
    if max_cycles is not None and not _is_count(max_cycles, 1):
        raise ValueError(f"max_cycles must be an integer in 1..{MAX_COUNT} or None, got {max_cycles!r}")


def _is_count(value: Any, least: int) -> bool:
    """Whether ``value`` is an integer (not a bool) in ``least..MAX_COUNT``."""
    return not isinstance(value, bool) and isinstance(value, (int, np.integer)) and least <= value <= MAX_COUNT


@dataclass
class _Run:
    """What every episode of one :func:`play` call shares: the game, the players, the records, the hooks."""

    env: Any
    raw: Any
    learner: Any
    shield: Any
    trace: Trace
    max_cycles: int | None
    on_step: StepHook | None
    keep_trace: bool

    def tell(self, record: StepRecord, outcome: Outcome | None) -> bool:
        """Keep ``record`` (if asked) and pass it to ``on_step``; True when the hook asks to stop."""
        if self.keep_trace:
            self.trace.append(record)
        return bool(self.on_step(record, outcome)) if self.on_step is not None else False


def _play_episode(run: _Run, episode: int) -> bool:
    """One episode; True when ``on_step`` asked to stop."""
    proposal: _Proposal = (None, None, 0.0)
    cycles = 0
    for agent in run.env.agent_iter():
        obs, _, terminated, truncated, _ = run.env.last()
        if terminated or truncated:
            run.env.step(None)
            continue
        if agent == LEARNER:
            proposal, stop = _learner_turn(run, episode, obs)
            if stop:
                return True
            continue
        outcome, stop = _shield_turn(run, episode, obs, proposal)
        if stop:
            return True
        if outcome is None:  # the wrapper refused the shield's move
            continue
        cycles += 1
        if run.max_cycles is not None and cycles >= run.max_cycles and not (outcome.terminated or outcome.truncated):
            return False
    return False


#: The learner's turn as the shield's record needs it: s_t, the proposal, the learner's decision time.
_Proposal = tuple[Union[int, None], Union[int, None], float]


def _learner_turn(run: _Run, episode: int, obs: Any) -> tuple[_Proposal, bool]:
    """The learner proposes; the proposal, and True when a refused proposal's hook asked to stop."""
    raw = run.raw
    tic = time.perf_counter()
    action = run.learner.act(obs)
    dt = time.perf_counter() - tic
    before, t = raw.cycles, raw.t
    proposal = (raw.state_index, int(action), dt)
    run.env.step(action)
    if raw.terminations.get(LEARNER, True) and raw.cycles == before:  # refused by the wrapper
        return proposal, run.tell(_illegal(episode, t, proposal, -1, raw, 0.0, {}), None)
    return proposal, False


def _shield_turn(run: _Run, episode: int, obs: Any, proposal: _Proposal) -> tuple[Outcome | None, bool]:
    """The shield answers and the step executes; its outcome (None: refused) and True when the hook asked to stop."""
    raw = run.raw
    tic = time.perf_counter()
    action = run.shield.act(obs)
    dt = time.perf_counter() - tic
    before, t = raw.cycles, raw.t
    run.env.step(action)
    diagnostics = dict(getattr(run.shield, "last_diagnostics", None) or {})
    if raw.cycles == before:  # the wrapper refused the shield's move: nothing executed
        return None, run.tell(_illegal(episode, t, proposal, int(action), raw, dt, diagnostics), None)
    outcome = raw.last_outcome
    record = _record_of(outcome, raw, episode, proposal[2], dt, diagnostics)
    run.learner.observe(outcome)  # a deployed learner updates its model here (line 16)
    run.shield.observe(outcome)
    return outcome, run.tell(record, outcome)


def _record_of(
    outcome: Outcome, raw: Any, episode: int, learner_dt: float, shield_dt: float, diagnostics: dict[str, Any]
) -> StepRecord:
    """The record of an executed step, from the game's outcome of it."""
    step = outcome.info
    return StepRecord(
        episode=episode,
        t=int(outcome.t),
        state=int(outcome.state),
        proposed=int(outcome.proposed),
        applied=int(outcome.applied),
        next_state=int(outcome.next_state),
        reward=float(outcome.reward),
        shield_reward=float(raw.rewards[SHIELD]),
        intervened=bool(step["intervened"]),
        verified_safe=bool(step["verified_safe"]),
        collision=bool(step["collision"]),
        goal=bool(step["goal"]),
        terminated=outcome.terminated,
        truncated=outcome.truncated,
        illegal=False,
        learner_seconds=learner_dt,
        shield_seconds=shield_dt,
        diagnostics=diagnostics,
    )


def _illegal(
    episode: int, t: int, proposal: _Proposal, applied: int, raw: Any, shield_dt: float, diagnostics: Mapping[str, Any]
) -> StepRecord:
    """The record of a move the wrapped game refused (``proposal``: s_t, the learner's proposal and its time)."""
    state, proposed, learner_dt = proposal
    s = -1 if state is None else int(state)
    return StepRecord(
        episode=episode,
        t=int(t),
        state=s,
        proposed=-1 if proposed is None else int(proposed),
        applied=int(applied),
        next_state=s,
        reward=0.0,
        shield_reward=float(raw.rewards.get(SHIELD, 0.0)) if raw.rewards else 0.0,
        intervened=applied != proposed,
        verified_safe=False,
        collision=False,
        goal=False,
        terminated=True,
        truncated=False,
        illegal=True,
        learner_seconds=float(learner_dt),
        shield_seconds=float(shield_dt),
        diagnostics=dict(diagnostics),
    )
