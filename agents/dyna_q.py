"""Tabular Dyna-Q and Q-learning (Sutton & Barto, ch. 8) with the paper's Table I defaults.

One algorithm, two ways to drive it:

* **training**: :meth:`DynaQ.train` runs whole episodes inside one numba
  function over the arena's :class:`~shieldgame.arenas.dynamics.TabularDynamics`
  with its one step rule (the paper's 2000 episodes x 10 planning steps take
  milliseconds, not seconds) where the arena has deterministic tabular
  dynamics, and steps the arena itself everywhere else (stochastic toy_text
  worlds, MiniGrid with its time-dependent reward): slower, and faithful to
  the world;
* **protocol**: :meth:`DynaQ.act` / :meth:`DynaQ.observe` let the learner play
  the shield game step by step and learn from the action that was actually
  applied (shielded learning), or, with ``training = False``, act greedily with
  a fixed Q-table while its sample model keeps learning (Algorithm 1, line 16).

Both paths call the same compiled kernels (:func:`_epsilon_greedy`,
:func:`_q_update`, :func:`_dyna_observe`) and draw from the same small
counter-based PRNG (splitmix64) whose state lives in the learner. So the update
rule exists exactly once, and an identical sequence of transitions gives an
identical Q-table bit for bit, whichever path fed it.

Q-learning is Dyna-Q with ``planning_steps = 0``: :class:`QLearning` is the
same class with that one setting enforced. It still records its sample model,
so a predictive shield can plan with a Q-learning agent too.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from dataclasses import dataclass
from os import PathLike
from typing import Any, Callable, Mapping

import numba
import numpy as np

from shieldgame.agents.base import greedy_action, parse_observation
from shieldgame.arenas.base import ACTION_NAMES, MAX_COUNT, arena_name_of, arena_phase_of, integer, real, sizes_of
from shieldgame.arenas.budget import check_fits
from shieldgame.arenas.dynamics import tabular_dynamics_of, tabular_step
from shieldgame.kernel_args import ModelArrays, kernel_array, model_arrays
from shieldgame.sample_model import SampleModel

__all__ = ["DynaQConfig", "DynaQ", "QLearning", "TrainingResult"]

N_ACTIONS = len(ACTION_NAMES)  # the grid worlds' up, down, left, right, stop


# ---------------------------------------------------------------------------
# hyperparameters
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class DynaQConfig:
    """Dyna-Q hyperparameters; the defaults are the paper's Table I.

    Attributes:
      alpha: learning rate, in (0, 1].
      gamma: discount factor, in [0, 1).
      epsilon: exploration rate of the epsilon-greedy behaviour policy, in [0, 1].
      planning_steps: model backups after each real step (0 gives Q-learning).
      episodes: training episodes of :meth:`DynaQ.train`.
      max_steps: step limit per training episode (an episode that reaches it
        is truncated: its last update still bootstraps).
    """

    alpha: float = 0.1
    gamma: float = 0.99
    epsilon: float = 0.5
    planning_steps: int = 10
    episodes: int = 2000
    max_steps: int = 1000

    def __post_init__(self) -> None:
        # Store plain Python numbers so configs compare, hash and serialise cleanly.
        object.__setattr__(self, "alpha", real(self.alpha, "alpha (learning rate)", low=0, high=1, low_open=True))
        object.__setattr__(self, "gamma", real(self.gamma, "gamma (discount factor)", low=0, high=1, high_open=True))
        object.__setattr__(self, "epsilon", real(self.epsilon, "epsilon (exploration rate)", low=0, high=1))
        object.__setattr__(self, "planning_steps", integer(self.planning_steps, "planning_steps", minimum=0, maximum=MAX_COUNT))
        object.__setattr__(self, "episodes", integer(self.episodes, "episodes", minimum=0, maximum=MAX_COUNT))
        object.__setattr__(self, "max_steps", integer(self.max_steps, "max_steps", minimum=1, maximum=MAX_COUNT))

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> "DynaQConfig":
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = set(values) - known
        if unknown:
            raise ValueError(f"unknown DynaQConfig fields {sorted(unknown)}; known: {sorted(known)}")
        return cls(**values)


@dataclass(frozen=True)
class TrainingResult:
    """What a training run did: the learning curve and the work counts.

    ``returns[i]`` and ``steps[i]`` are episode i's undiscounted return and
    length; ``updates`` counts Q backups (real plus planning).
    """

    returns: np.ndarray
    steps: np.ndarray
    env_steps: int
    updates: int
    seconds: float

    @property
    def episodes(self) -> int:
        return int(len(self.returns))


# ---------------------------------------------------------------------------
# compiled kernels: the one implementation of the algorithm
# ---------------------------------------------------------------------------
# splitmix64 (Steele, Lea & Flood 2014): a tiny PRNG whose whole state is one
# uint64, so it can live in a length-1 array owned by the learner and be shared
# by the compiled training loop and the step-by-step protocol path. Constants
# are typed uint64 explicitly: numba would otherwise mix int64 and uint64 into
# float64.
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31, _S11 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11)
_INV_2_53 = 1.0 / 9007199254740992.0


@numba.njit(cache=True, inline="always")
def _next_u64(rng: np.ndarray) -> np.uint64:
    rng[0] += _GOLDEN
    z = rng[0]
    z = (z ^ (z >> _S30)) * _MIX1
    z = (z ^ (z >> _S27)) * _MIX2
    return z ^ (z >> _S31)


@numba.njit(cache=True, inline="always")
def _uniform(rng: np.ndarray) -> float:
    """A float in [0, 1) with 53 random bits."""
    return float(_next_u64(rng) >> _S11) * _INV_2_53


@numba.njit(cache=True, inline="always")
def _rand_below(rng: np.ndarray, n: int) -> int:
    """An integer in [0, n) (n >= 1); the bias of the float method is < 2**-40 here."""
    i = int(_uniform(rng) * n)
    return i if i < n else n - 1


@numba.njit(cache=True)
def _greedy(q_row: np.ndarray, mask: np.ndarray) -> int:
    """argmax over the allowed actions, first maximum wins (up, down, left, right, stop)."""
    best = -1
    best_value = -np.inf
    for a in range(q_row.shape[0]):
        if mask[a] and (best < 0 or q_row[a] > best_value):
            best = a
            best_value = q_row[a]
    return best


@numba.njit(cache=True)
def _epsilon_greedy(q_row: np.ndarray, mask: np.ndarray, epsilon: float, rng: np.ndarray) -> int:
    """With probability epsilon a uniformly random allowed action, else the greedy one.

    Exactly one uniform draw decides explore/exploit, and exploring draws one
    more: the protocol path and the compiled loop therefore consume the PRNG
    identically.
    """
    if _uniform(rng) < epsilon:
        n_allowed = 0
        for a in range(mask.shape[0]):
            if mask[a]:
                n_allowed += 1
        k = _rand_below(rng, n_allowed)
        for a in range(mask.shape[0]):
            if mask[a]:
                if k == 0:
                    return a
                k -= 1
    return _greedy(q_row, mask)


@numba.njit(cache=True, inline="always")
def _q_update(q: np.ndarray, s: int, a: int, r: float, s2: int, terminal: bool, alpha: float, gamma: float) -> None:
    """Q(s,a) += alpha * (target - Q(s,a)); target = r (+ gamma max Q(s') unless terminal)."""
    target = r
    if not terminal:
        best = q[s2, 0]
        for b in range(1, q.shape[1]):
            if q[s2, b] > best:
                best = q[s2, b]
        target += gamma * best
    q[s, a] += alpha * (target - q[s, a])


@numba.njit(cache=True)
def _model_record(
    model_next: np.ndarray, model_reward: np.ndarray, model_terminal: np.ndarray,
    pairs: np.ndarray, n_pairs: np.ndarray,
    s: int, a: int, r: float, s2: int, terminal: bool,
) -> None:
    """M(s, a) <- (r, s'); a first-seen pair joins the list planning samples from."""
    if model_next[s, a] < 0:
        n = n_pairs[0]
        if n < 0 or n >= pairs.shape[0]:
            raise ValueError("the planning list's length " + str(n) + " is outside 0.." + str(pairs.shape[0] - 1)
                             + " with a new pair to add")
        pairs[n] = s * model_next.shape[1] + a
        n_pairs[0] = n + 1
    model_next[s, a] = s2
    model_reward[s, a] = r
    model_terminal[s, a] = terminal


@numba.njit(cache=True)
def _plan(
    q: np.ndarray, model_next: np.ndarray, model_reward: np.ndarray, model_terminal: np.ndarray,
    pairs: np.ndarray, n_pairs: int, planning_steps: int, alpha: float, gamma: float, rng: np.ndarray,
) -> int:
    """``planning_steps`` backups on uniformly sampled observed pairs; returns the count done.

    The pair codes and the model's successors are range-checked where they
    are read (a corrupt planning list or model raises, never indexes out of
    bounds); the caller checks the arrays' shapes.
    """
    if n_pairs == 0:
        return 0
    if n_pairs < 0 or n_pairs > pairs.shape[0]:
        raise ValueError("the planning list's length " + str(n_pairs) + " is outside 0.." + str(pairs.shape[0]))
    n_states, n_actions = model_next.shape
    for _ in range(planning_steps):
        code = pairs[_rand_below(rng, n_pairs)]
        if code < 0 or code >= n_states * n_actions:
            raise ValueError("planning pair code " + str(code) + " is outside 0.." + str(n_states * n_actions - 1))
        s = code // n_actions
        a = code - s * n_actions
        s2 = model_next[s, a]
        if s2 < 0 or s2 >= n_states:
            raise ValueError("the sample model's successor of the planning pair (" + str(s) + ", " + str(a) + ") is "
                             + str(s2) + ", not a state in 0.." + str(n_states - 1))
        _q_update(q, s, a, model_reward[s, a], s2, model_terminal[s, a], alpha, gamma)
    return planning_steps


@numba.njit(cache=True)
def _dyna_observe(
    q: np.ndarray, model_next: np.ndarray, model_reward: np.ndarray, model_terminal: np.ndarray,
    pairs: np.ndarray, n_pairs: np.ndarray,
    s: int, a: int, r: float, s2: int, terminated: bool,
    alpha: float, gamma: float, planning_steps: int, learn_q: bool, rng: np.ndarray,
) -> int:
    """Dyna-Q steps (d)-(f) for one real transition; returns the number of Q backups.

    ``learn_q = False`` is deployment (Algorithm 1, line 16): only the model learns.
    """
    _model_record(model_next, model_reward, model_terminal, pairs, n_pairs, s, a, r, s2, terminated)
    if not learn_q:
        return 0
    _q_update(q, s, a, r, s2, terminated, alpha, gamma)
    return 1 + _plan(q, model_next, model_reward, model_terminal, pairs, n_pairs[0], planning_steps, alpha, gamma, rng)


@numba.njit(cache=True)
def _train_episodes(
    q: np.ndarray, model_next: np.ndarray, model_reward: np.ndarray, model_terminal: np.ndarray,
    pairs: np.ndarray, n_pairs: np.ndarray,
    dyn_next: np.ndarray, hazard_schedule: np.ndarray, goal: np.ndarray, start_cells: np.ndarray,
    step_reward: float, goal_reward: float, collision_reward: float,
    alpha: float, gamma: float, epsilon: float, planning_steps: int, max_steps: int,
    returns: np.ndarray, steps: np.ndarray, counts: np.ndarray, rng: np.ndarray,
) -> None:
    """Train for ``len(returns)`` episodes; fills ``returns``/``steps``, adds to counts = [env steps, updates]."""
    all_enabled = np.ones(q.shape[1], dtype=np.bool_)
    for episode in range(returns.shape[0]):
        s = start_cells[_rand_below(rng, start_cells.shape[0])]
        total = 0.0
        t = 0
        while t < max_steps:
            a = _epsilon_greedy(q[s], all_enabled, epsilon, rng)
            s2, r, collision, reached = tabular_step(
                dyn_next, hazard_schedule, goal, step_reward, goal_reward, collision_reward, s, a, t
            )
            terminated = collision or reached
            counts[1] += _dyna_observe(
                q, model_next, model_reward, model_terminal, pairs, n_pairs,
                s, a, r, s2, terminated, alpha, gamma, planning_steps, True, rng,
            )
            total += r
            t += 1
            s = s2
            if terminated:
                break
        counts[0] += t
        returns[episode] = total
        steps[episode] = t


@numba.njit(cache=True)
def _draw_seed(rng: np.ndarray) -> int:
    """A seed in [0, 2**31) from the learner's stream (for an arena's reset)."""
    return int(_next_u64(rng) >> np.uint64(33))


# ---------------------------------------------------------------------------
# the learner
# ---------------------------------------------------------------------------
class DynaQ:
    """Tabular Dyna-Q learner (a :class:`agents.base.ValueLearner`).

    Args:
      n_states: number of states (cells) of the arena.
      n_actions: number of actions (5: up, down, left, right, stop).
      config: hyperparameters (:class:`DynaQConfig`, paper defaults).
      seed: seeds the learner's PRNG (exploration, start cells, planning samples).
      arena_name: recorded in checkpoints and checked on load.

    Attributes:
      q: float64 (S, A) Q-table, initialised to zeros.
      training: True (default) learns in ``observe`` and explores in ``act``;
        False acts greedily and only updates the sample model.
      env_steps, updates: work counters over the learner's whole life.
    """

    kind = "dyna-q"

    def __init__(
        self, n_states: int, n_actions: int = N_ACTIONS, config: DynaQConfig | None = None, *,
        seed: int | None = None, arena_name: str | None = None,
    ) -> None:
        integer(n_states, "n_states", minimum=1)
        integer(n_actions, "n_actions", minimum=1)
        config = DynaQConfig() if config is None else config
        if not isinstance(config, DynaQConfig):
            raise TypeError(f"config must be a DynaQConfig, got {type(config).__name__}")
        self.n_states = int(n_states)
        self.n_actions = int(n_actions)
        self.config = config
        self.arena_name = arena_name
        self.trained_phase: str | None = None  # informative only: "train" / "test"
        self.q = np.zeros((self.n_states, self.n_actions), dtype=np.float64)
        self._model = SampleModel(self.n_states, self.n_actions)
        # Observed pairs as codes s * A + a in first-seen order: planning draws
        # an index into this list, O(1) per sample.
        self._pairs = np.zeros(self.n_states * self.n_actions, dtype=np.int64)
        self._n_pairs = np.zeros(1, dtype=np.int64)
        # What the planning list was last known to agree with (see _sync_pairs); None: check it.
        self._pairs_agree_with: tuple[Any, ...] | None = None
        self.training = True
        self.env_steps = 0
        self.updates = 0
        #: set by :meth:`load`: ``{"progress": ..., "curves": ...}`` from a resumable checkpoint, else None
        self.resume_state: dict[str, Any] | None = None
        self.seed(seed)

    # -- construction helpers --------------------------------------------
    @classmethod
    def for_arena(cls, arena: Any, config: DynaQConfig | None = None, *, seed: int | None = None) -> "DynaQ":
        """A fresh learner sized for ``arena`` (and named after it for checkpoints)."""
        n_states, n_actions = sizes_of(arena)
        return cls(n_states, n_actions, config, seed=seed, arena_name=arena_name_of(arena))

    def seed(self, seed: int | None) -> None:
        """Reseed the learner's PRNG from ``numpy.random.default_rng(seed)`` (None: fresh entropy)."""
        # A new state array, not a write into the old one: reseeding also
        # repairs a state array that was replaced by one of the wrong shape.
        self._rng = np.array([np.random.default_rng(seed).integers(0, 2**63, dtype=np.int64)], dtype=np.uint64)

    # -- ValueLearner ------------------------------------------------------
    @property
    def model(self) -> SampleModel:
        """The learned sample model M (updated by training and by every ``observe``)."""
        return self._model

    @property
    def q_table(self) -> np.ndarray:
        """The float64 (S, A) Q-table itself (``q_values(s)`` is its row ``s``); read it, do not resize it."""
        return self.q

    def q_values(self, states: int | np.ndarray) -> np.ndarray:
        """Q(s, .): shape (A,) for one state, (n, A) for an array of n states (copies)."""
        q = kernel_array(self.q, f"{type(self).__name__}.q", (self.n_states, self.n_actions), np.float64)
        if np.ndim(states) == 0:
            s = int(states)
            if not 0 <= s < self.n_states:
                raise ValueError(f"state {states!r} is outside 0..{self.n_states - 1}")
            return q[s].copy()
        idx = np.asarray(states, dtype=np.int64)
        if idx.size and (idx.min() < 0 or idx.max() >= self.n_states):
            raise ValueError(f"states must lie in 0..{self.n_states - 1}, got {states!r}")
        return q[idx]


    def greedy_policy(self) -> np.ndarray:
        """(S,) int64: the greedy action of every state (ties: up, down, left, right, stop)."""
        return np.argmax(self.q, axis=1).astype(np.int64)

    # -- Agent protocol ----------------------------------------------------
    def reset(self, *, seed: int | None = None) -> None:
        """New episode; reseeds the PRNG when ``seed`` is given (the Q-table is kept)."""
        if seed is not None:
            self.seed(seed)

    def act(self, observation: Mapping[str, Any] | int) -> int:
        """Epsilon-greedy over the enabled actions while training, greedy otherwise."""
        state, mask = parse_observation(observation, self.n_actions, self.n_states)
        epsilon = float(self.config.epsilon)
        if self.training:
            q, _, _, _, rng = self._kernel_arrays()
            return int(_epsilon_greedy(q[state], kernel_array(mask, "action_mask", (self.n_actions,), np.bool_),
                                       epsilon, rng))
        q = self._checked_q()
        return greedy_action(q[state], mask)

    def observe(self, outcome: Any) -> None:
        """Learn from the applied action's transition: Q backup, model update, planning.

        When ``training`` is False only the model is updated (Algorithm 1, line 16).
        A truncated (time-limit) step still bootstraps; a terminated one does not.
        """
        s, a, s2 = int(outcome.state), int(outcome.applied), int(outcome.next_state)
        self._check_transition(s, a, s2)
        reward = float(outcome.reward)
        if not np.isfinite(reward):
            raise ValueError(f"reward must be finite, got {outcome.reward!r} for the transition ({s}, {a}) -> {s2}")
        terminated, learn_q = bool(outcome.terminated), bool(self.training)
        alpha, gamma, planning_steps = float(self.config.alpha), float(self.config.gamma), int(self.config.planning_steps)
        q, model, pairs, n_pairs, rng = self._sync_pairs()  # last, right before the kernel
        self.updates += int(_dyna_observe(
            q, model.next_state, model.reward, model.terminal, pairs, n_pairs,
            s, a, reward, s2, terminated, alpha, gamma, planning_steps, learn_q, rng,
        ))
        self._note_pairs_agree(model, pairs, n_pairs)  # the kernel listed the pair it recorded, if new
        self.env_steps += 1

    # -- training ----------------------------------------------------------
    def train(
        self, arena: Any, *, seed: int | None = None, episodes: int | None = None, progress: bool = False,
        callback: Callable[[int, np.ndarray, np.ndarray], None] | None = None,
    ) -> TrainingResult:
        """Train in ``arena``: compiled over its tabular dynamics, or by stepping it.

        Args:
          arena: a GridArena (or its TabularDynamics): the compiled loop, from
            a start cell drawn uniformly, time-varying hazards counted; any
            other discrete arena (ToyTextArena, MiniGridArena, ...): the
            arena's own ``reset`` (seeded from the learner's stream) and
            ``step``, so its own dynamics and rewards decide.
          seed: reseeds the PRNG first (None: continue the current stream).
          episodes: overrides ``config.episodes``.
          progress: show a tqdm bar (episode, return, steps), updated per chunk.
          callback: called after every chunk as ``callback(episodes_done, returns, steps)``
            with the curves so far.

        Episodes last at most ``min(config.max_steps, arena max_steps)`` steps
        (or end when the arena ends them).
        """
        dyn = tabular_dynamics_of(arena)
        sizes = (dyn.n_states, dyn.n_actions) if dyn is not None else sizes_of(arena)
        if sizes != (self.n_states, self.n_actions):
            raise ValueError(f"arena has {sizes} (states, actions), this learner {(self.n_states, self.n_actions)}")
        if self.arena_name is None:
            self.arena_name = arena_name_of(arena)
        self.trained_phase = arena_phase_of(arena) or self.trained_phase
        if seed is not None:
            self.seed(seed)
        n_episodes = integer(self.config.episodes if episodes is None else episodes, "episodes", minimum=0,
                             maximum=MAX_COUNT)
        max_steps = self.config.max_steps
        arena_limit = dyn.max_steps if dyn is not None else getattr(getattr(arena, "unwrapped", arena), "max_steps", None)
        if arena_limit:
            max_steps = min(max_steps, int(arena_limit))
        if dyn is not None:
            run = self._compiled_episodes(dyn, max_steps)
        else:
            run = functools.partial(self._stepped_episodes, arena, max_steps)
        self._kernel_arrays()  # refuse a broken learner before any work
        check_fits(f"the learning curve of {n_episodes:,} episodes (return and length of each)", 16 * n_episodes)
        returns = np.zeros(n_episodes, dtype=np.float64)
        steps = np.zeros(n_episodes, dtype=np.int64)
        counts = np.zeros(2, dtype=np.int64)
        # Chunks let the bar and the callback see progress; a few hundred
        # microseconds per chunk is far above the call overhead.
        chunk = max(1, n_episodes // 50) if (progress or callback) else max(1, n_episodes)
        bar = None
        if progress:
            from tqdm.auto import tqdm

            bar = tqdm(total=n_episodes, desc=f"{self.kind} training", unit="ep")
        start_time = time.perf_counter()
        try:
            for lo in range(0, n_episodes, chunk):
                hi = min(n_episodes, lo + chunk)
                run(returns[lo:hi], steps[lo:hi], counts)
                if bar is not None:
                    bar.update(hi - lo)
                    bar.set_postfix(episode=hi, ret=f"{returns[hi - 1]:.0f}", steps=int(steps[hi - 1]))
                if callback is not None:
                    callback(hi, returns[:hi], steps[:hi])
        finally:
            if bar is not None:
                bar.close()
        seconds = time.perf_counter() - start_time
        self.env_steps += int(counts[0])
        self.updates += int(counts[1])
        return TrainingResult(returns, steps, int(counts[0]), int(counts[1]), seconds)

    def _compiled_episodes(self, dyn: Any, max_steps: int) -> Callable[[np.ndarray, np.ndarray, np.ndarray], None]:
        """The compiled loop over tabular dynamics, as ``run(returns, steps, counts)``."""
        arrays = (
            np.ascontiguousarray(dyn.next_state, dtype=np.int64),
            np.ascontiguousarray(dyn.hazard_schedule, dtype=np.bool_),
            np.ascontiguousarray(dyn.goal, dtype=np.bool_),
            np.ascontiguousarray(dyn.start_cells, dtype=np.int64),
        )
        if len(arrays[3]) == 0:
            raise ValueError("the arena has no start cells to train from")
        rewards = (float(dyn.step_reward), float(dyn.goal_reward), float(dyn.collision_reward))
        if not np.isfinite(rewards).all():
            raise ValueError(f"the arena's rewards (step, goal, collision) must be finite, got {rewards}")

        alpha, gamma, epsilon = float(self.config.alpha), float(self.config.gamma), float(self.config.epsilon)
        planning_steps = int(self.config.planning_steps)

        def run(returns: np.ndarray, steps: np.ndarray, counts: np.ndarray) -> None:
            # Fetched and checked for every chunk: the callback (or the bar)
            # runs between chunks and may have replaced them.
            q, model, pairs, n_pairs, rng = self._sync_pairs()
            _train_episodes(
                q, model.next_state, model.reward, model.terminal, pairs, n_pairs,
                *arrays, *rewards, alpha, gamma, epsilon, planning_steps, max_steps, returns, steps, counts, rng,
            )
            self._note_pairs_agree(model, pairs, n_pairs)

        return run

    def _stepped_episodes(self, arena: Any, max_steps: int, returns: np.ndarray, steps: np.ndarray, counts: np.ndarray) -> None:
        """Episodes in the arena itself: its reset and step, the same kernels and PRNG as the compiled loop."""
        c = self.config
        alpha, gamma, epsilon, planning_steps = float(c.alpha), float(c.gamma), float(c.epsilon), int(c.planning_steps)
        all_enabled = np.ones(self.n_actions, dtype=np.bool_)
        self._sync_pairs()
        for episode in range(returns.shape[0]):
            _, _, _, _, rng = self._kernel_arrays()
            s = self._arena_state(arena.reset(seed=int(_draw_seed(rng)))[0])
            total, t = 0.0, 0
            while t < max_steps:
                q, _, _, _, rng = self._kernel_arrays()  # after the arena's code, right before the kernel
                a = int(_epsilon_greedy(q[s], all_enabled, epsilon, rng))
                obs, reward, terminated, truncated, _ = arena.step(a)
                s2, r = self._arena_state(obs), float(reward)
                if not np.isfinite(r):
                    raise ValueError(f"the arena returned a non-finite reward {reward!r} for ({s}, {a}) -> {s2}")
                terminated = bool(terminated)
                q, model, pairs, n_pairs, rng = self._kernel_arrays()
                counts[1] += _dyna_observe(
                    q, model.next_state, model.reward, model.terminal, pairs, n_pairs,
                    s, a, r, s2, terminated, alpha, gamma, planning_steps, True, rng,
                )
                total += r
                t += 1
                s = s2
                if terminated or truncated:
                    break
            counts[0] += t
            returns[episode] = total
            steps[episode] = t

    def _arena_state(self, obs: Any) -> int:
        state = integer(obs.item() if isinstance(obs, np.ndarray) else obs, "the arena's state")
        if not 0 <= state < self.n_states:
            raise ValueError(f"the arena's state {state} is outside 0..{self.n_states - 1}")
        return state

    # -- checkpoints -------------------------------------------------------
    def save(self, path: str | PathLike[str], *, progress: Mapping[str, Any] | None = None,
             curves: Mapping[str, np.ndarray] | None = None) -> None:
        """Write Q, the sample model, config, counters and the training state to ``path`` (.npz) atomically.

        The training state (the planning list's first-seen order and the PRNG
        state) makes the file resumable: a learner loaded from it continues
        the same random stream, so training on gives the same Q-table bit for
        bit as if it had never stopped. ``progress`` (JSON-able, e.g. the
        episodes done) and ``curves`` (1-d arrays, e.g. the returns so far) are
        the training script's own bookkeeping, returned by :meth:`load` in
        :attr:`resume_state`.
        """
        from shieldgame.agents import checkpoint

        arrays = {
            "q": self.q, **self._model.to_arrays(),
            "planning_pairs": self._pairs[: int(self._n_pairs[0])].copy(), "rng_state": self._rng.copy(),
        }
        for name, values in (curves or {}).items():
            arrays[f"curve_{name}"] = np.asarray(values)
        extra = {"env_steps": self.env_steps, "updates": self.updates, "trained_phase": self.trained_phase}
        if progress is not None:
            extra["progress"] = dict(progress)
        checkpoint.save_npz(path, kind=self.kind, arena_name=self.arena_name, config=self.config.to_dict(),
                            arrays=arrays, extra=extra)

    @classmethod
    def load(cls, path: str | PathLike[str], *, arena: Any = None, arena_name: str | None = None) -> "DynaQ":
        """Read a checkpoint written by :meth:`save`.

        Raises :class:`agents.checkpoint.CheckpointError` (a ValueError) when the
        file is truncated or corrupt, has another format version or learner kind,
        or does not fit ``arena`` (its state/action counts and name) or ``arena_name``.

        A file with the training state (written since it was added; format
        version 1 either way) restores the planning order and the PRNG, and
        :attr:`resume_state` is ``{"progress": ..., "curves": ...}``. An older
        file without it loads for deployment (the planning list is rebuilt in
        (state, action) order, the PRNG is unseeded) and ``resume_state`` is None.
        """
        from shieldgame.agents import checkpoint

        expected_shape = None
        if arena is not None:
            expected_shape = sizes_of(arena)
            arena_name = arena_name or arena_name_of(arena)
        def check_shapes(shapes: Mapping[str, tuple[int, ...]]) -> None:
            # the declared shapes, before anything is decompressed: a small file may declare huge arrays
            q_shape = shapes["q"]
            checkpoint.check_shape(path, "q", q_shape, expected_shape)
            for key in ("model_next_state", "model_reward", "model_terminal"):
                checkpoint.check_shape(path, key, shapes[key], q_shape)
            for key, shape in shapes.items():
                if key == "rng_state":
                    checkpoint.check_shape(path, key, shape, (1,))
                elif key == "planning_pairs" and (len(shape) != 1 or shape[0] > math.prod(q_shape)):
                    raise checkpoint.CheckpointError(
                        f"{path}: planning_pairs has shape {shape}, expected at most {math.prod(q_shape)} pair codes")
                elif key.startswith("curve_") and len(shape) != 1:
                    raise checkpoint.CheckpointError(f"{path}: {key} has shape {shape}, expected a 1-d learning curve")

        meta, arrays = checkpoint.load_npz(
            path, kind=cls.kind, arena_name=arena_name,
            required=("q", "model_next_state", "model_reward", "model_terminal"), check_shapes=check_shapes,
        )
        q = arrays["q"]
        checkpoint.check_shape(path, "q", q.shape, expected_shape)
        for key in ("model_next_state", "model_reward", "model_terminal"):
            checkpoint.check_shape(path, key, arrays[key].shape, q.shape)
        extra = meta.get("extra", {})
        try:
            config = DynaQConfig.from_dict(meta["config"])
            learner = cls(q.shape[0], q.shape[1], config, arena_name=meta.get("arena_name"))
            model = SampleModel.from_arrays(arrays["model_next_state"], arrays["model_reward"], arrays["model_terminal"])
            if not isinstance(extra, Mapping):
                raise ValueError(f"metadata 'extra' must be a mapping, got {type(extra).__name__}")
        except (KeyError, TypeError, ValueError) as err:
            raise checkpoint.CheckpointError(f"{path}: invalid checkpoint contents: {err}") from err
        learner.q[:] = q
        learner._model = model
        learner.env_steps = int(extra.get("env_steps", 0))
        learner.updates = int(extra.get("updates", 0))
        learner.trained_phase = extra.get("trained_phase")
        learner.resume_state = None
        if "planning_pairs" in arrays or "rng_state" in arrays:
            learner._restore_training_state(path, arrays.get("planning_pairs"), arrays.get("rng_state"))
            curves = {k[len("curve_"):]: v for k, v in arrays.items() if k.startswith("curve_")}
            learner.resume_state = {"progress": extra.get("progress"), "curves": curves}
        else:
            learner._sync_pairs()
        return learner

    def _restore_training_state(self, path: Any, pairs: np.ndarray | None, rng_state: np.ndarray | None) -> None:
        from shieldgame.agents.checkpoint import CheckpointError

        if pairs is None or rng_state is None:
            raise CheckpointError(f"{path}: checkpoint has only part of the training state (planning_pairs and rng_state)")
        if rng_state.shape != (1,) or rng_state.dtype != np.uint64:
            raise CheckpointError(f"{path}: rng_state must be one uint64, got {rng_state.dtype} {rng_state.shape}")
        n_codes = self.n_states * self.n_actions
        codes = np.asarray(pairs)
        known = np.flatnonzero((self._model.next_state >= 0).ravel())
        if (codes.ndim != 1 or not np.issubdtype(codes.dtype, np.integer) or len(codes) > n_codes
                or not np.array_equal(np.sort(codes), known)):
            raise CheckpointError(
                f"{path}: planning_pairs must list each observed (state, action) pair of the model once "
                f"({len(known)} pairs), got {codes.dtype} {codes.shape}"
            )
        self._pairs[:] = 0
        self._pairs[: len(codes)] = codes
        self._n_pairs[0] = len(codes)
        self._rng[:] = rng_state

    # -- internals ---------------------------------------------------------
    def _checked_q(self) -> np.ndarray:
        """``q``, read once and refused unless the compiled kernels can index it (they do not bounds-check)."""
        return kernel_array(self.q, f"{type(self).__name__}.q", (self.n_states, self.n_actions), np.float64, writable=True)

    def _kernel_arrays(self) -> tuple[np.ndarray, ModelArrays, np.ndarray, np.ndarray, np.ndarray]:
        """Everything the compiled kernels read or write: (q, model arrays, pairs, n_pairs, rng).

        Each attribute is read once and checked (shape, dtype, layout,
        writable); callers fetch them after their last call into code they
        do not control and hand exactly these objects to the kernel. Index
        values inside them (pair codes, model successors) are checked by the
        kernels where they read them.
        """
        name, n, a = type(self).__name__, self.n_states, self.n_actions
        q = self._checked_q()
        model = model_arrays(self._model, n, a, owner=f"{name}'s sample model", writable=True)
        pairs = kernel_array(self._pairs, f"{name}._pairs", (n * a,), np.int64, writable=True)
        n_pairs = kernel_array(self._n_pairs, f"{name}._n_pairs", (1,), np.int64, writable=True)
        rng = kernel_array(self._rng, f"{name}._rng", (1,), np.uint64, writable=True)
        return q, model, pairs, n_pairs, rng

    def _check_transition(self, s: int, a: int, s2: int) -> None:
        if not (0 <= s < self.n_states and 0 <= s2 < self.n_states):
            raise ValueError(f"transition states ({s}, {s2}) outside 0..{self.n_states - 1}")
        if not 0 <= a < self.n_actions:
            raise ValueError(f"applied action {a} outside 0..{self.n_actions - 1}")

    def _sync_pairs(self) -> tuple[np.ndarray, ModelArrays, np.ndarray, np.ndarray, np.ndarray]:
        """Rebuild the planning list if someone updated the model behind our back; returns :meth:`_kernel_arrays`.

        Other code may call ``learner.model.update(...)`` (or replace the model
        or its arrays); then the list lacks those pairs. Appending the missing
        ones keeps the existing order, so a learner nobody touched is unaffected.

        The whole-model comparison runs only when something may have changed
        since the list was last known to agree with the model: another model
        object or array, a ``SampleModel.update`` (its ``revision``), another
        list or list length. The learner's own kernels keep the list in step
        with what they record, so a step of the game loop costs O(1) here, not
        a scan of every (state, action) pair. Values written straight into the
        model's arrays are not watched (the kernels range-check what they read).
        """
        arrays = q, model, pairs, n_pairs, rng = self._kernel_arrays()
        agreed = getattr(self, "_pairs_agree_with", None)  # absent in a learner pickled before it existed
        if agreed is not None and agreed == self._agreement(model, pairs, n_pairs):
            return arrays
        self._match_pairs_to_model(model, pairs, n_pairs)
        self._note_pairs_agree(model, pairs, n_pairs)
        return arrays

    def _match_pairs_to_model(self, model: ModelArrays, pairs: np.ndarray, n_pairs: np.ndarray) -> None:
        """The whole-model comparison of :meth:`_sync_pairs`: append the model's pairs the list lacks."""
        known = model.next_state >= 0
        n_known = int(np.count_nonzero(known))
        n_listed = int(n_pairs[0])
        if n_known == n_listed:
            return
        if not 0 <= n_listed <= len(pairs):
            raise ValueError(f"{type(self).__name__}._n_pairs is {n_listed}, outside 0..{len(pairs)}")
        listed_codes = pairs[:n_listed]
        if n_listed and (listed_codes.min() < 0 or listed_codes.max() >= len(pairs)):
            raise ValueError(f"{type(self).__name__}._pairs holds codes outside 0..{len(pairs) - 1}")
        listed = np.zeros(len(pairs), dtype=bool)
        listed[listed_codes] = True
        listed &= known.ravel()  # a pair can only disappear if the model was replaced
        kept = [code for code in listed_codes if listed[code]]
        missing = np.flatnonzero(known.ravel() & ~listed)
        codes = np.concatenate([np.asarray(kept, dtype=np.int64), missing.astype(np.int64)])
        pairs[:] = 0
        pairs[: len(codes)] = codes
        n_pairs[0] = len(codes)

    def _agreement(self, model: ModelArrays, pairs: np.ndarray, n_pairs: np.ndarray) -> tuple[Any, ...] | None:
        """What the planning list's agreement with the model depends on (objects compared by identity).

        None for a model without an integer ``revision``: its updates cannot
        be seen without a scan, so every sync compares the whole model.
        """
        owner = self._model
        revision = getattr(owner, "revision", None)
        if type(revision) is not int:
            return None
        return (_Same(owner), revision, _Same(model.next_state), _Same(pairs), _Same(n_pairs), int(n_pairs[0]))

    def _note_pairs_agree(self, model: ModelArrays, pairs: np.ndarray, n_pairs: np.ndarray) -> None:
        """Record that the planning list lists exactly the model's observed pairs now."""
        self._pairs_agree_with = self._agreement(model, pairs, n_pairs)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(n_states={self.n_states}, n_actions={self.n_actions}, config={self.config})"


class _Same:
    """An object compared by identity (a numpy array's ``==`` compares elements)."""

    __slots__ = ("value",)

    def __init__(self, value: Any) -> None:
        self.value = value

    def __eq__(self, other: object) -> bool:
        return isinstance(other, _Same) and other.value is self.value

    __hash__ = None  # type: ignore[assignment]


class QLearning(DynaQ):
    """Plain Q-learning: Dyna-Q with ``planning_steps = 0`` (the model is still recorded).

    Pass a config only to change the other hyperparameters; one with planning
    steps is refused rather than silently changed.
    """

    kind = "q-learning"

    def __init__(
        self, n_states: int, n_actions: int = N_ACTIONS, config: DynaQConfig | None = None, *,
        seed: int | None = None, arena_name: str | None = None,
    ) -> None:
        if config is None:
            config = DynaQConfig(planning_steps=0)
        elif isinstance(config, DynaQConfig) and config.planning_steps != 0:
            raise ValueError(
                f"QLearning is Dyna-Q without planning: config.planning_steps must be 0, got {config.planning_steps}"
            )
        super().__init__(n_states, n_actions, config, seed=seed, arena_name=arena_name)
