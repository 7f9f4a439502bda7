"""Tabular Dyna-Q (the paper's Table I defaults) and Q-learning (its own: ``QLEARNING_DEFAULTS``), Sutton & Barto ch. 8.

One algorithm, two ways to drive it:

* **training**: :meth:`DynaQ.train` runs whole episodes inside one numba
  function over the arena's :class:`~shieldgame.arenas.dynamics.TabularDynamics`
  with its one step rule (the paper's 2000 episodes x 10 planning steps take
  milliseconds, not seconds) where the arena has deterministic tabular
  dynamics, and steps the arena itself everywhere else (stochastic toy_text
  worlds, MiniGrid with its time-dependent reward): slower, and faithful to
  the world;
* **protocol**: :meth:`DynaQ.act` / :meth:`DynaQ.observe` let the learner play
  the shield game step by step and learn by its credit rule (the applied
  move, the proposal, or both: :mod:`shieldgame.credit`), or, with
  ``training = False``, act greedily with a fixed Q-table while its sample
  model keeps learning (Algorithm 1, line 16).

Both paths call the same compiled kernels (``shieldgame.agents._dyna_q_kernels``:
``_epsilon_greedy``, ``_q_update``, ``_dyna_observe``) and draw from the same small
counter-based PRNG (splitmix64) whose state lives in the learner. So the update
rule exists exactly once, and an identical sequence of transitions gives an
identical Q-table bit for bit, whichever path fed it.

Q-learning is Dyna-Q with ``planning_steps = 0``: :class:`QLearning` is the
same class with that setting enforced and, unless given a config, alpha 0.5 and
epsilon 0.1 (Dyna-Q's 10 planning backups make up for Table I's slow alpha;
plain Q-learning has none). It still records its sample model,
so a predictive shield can plan with a Q-learning agent too.
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass
from os import PathLike
from typing import Any, Callable, ClassVar, Mapping

import numpy as np

from shieldgame.agents._dyna_q_kernels import _credited_observe, _epsilon_greedy
from shieldgame.agents._dyna_q_training import compiled_episodes, report_chunk, stepped_episodes
from shieldgame.agents._planning_list import Same, append_missing_pairs
from shieldgame.agents.base import greedy_action, parse_observation
from shieldgame.agents.config import Config, Rules, count, custom, number
from shieldgame.agents.training import TrainingResult, episode_count, fit_arena, progress_bar, step_limit
from shieldgame.arenas.base import ACTION_NAMES, arena_name_of, arena_phase_of, integer, sizes_of
from shieldgame.arenas.budget import check_fits
from shieldgame.credit import CREDITS, DEFAULT_CREDIT, DEFAULT_PROPOSAL_PENALTY, credit_rule
from shieldgame.credit import proposal_penalty as _penalty
from shieldgame.kernel_args import ModelArrays, kernel_array, model_arrays
from shieldgame.sample_model import SampleModel

__all__ = ["DynaQConfig", "DynaQ", "QLearning", "TrainingResult"]

N_ACTIONS = len(ACTION_NAMES)  # the grid worlds' up, down, left, right, stop


# ---------------------------------------------------------------------------
# hyperparameters
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class DynaQConfig(Config):
    """Dyna-Q hyperparameters; the defaults are the paper's Table I.

    Attributes:
      alpha: learning rate, in (0, 1].
      gamma: discount factor, in [0, 1).
      epsilon: exploration rate of the epsilon-greedy behaviour policy, in [0, 1].
      planning_steps: model backups after each real step (0 gives Q-learning).
      episodes: training episodes of :meth:`DynaQ.train`.
      max_steps: step limit per training episode (an episode that reaches it
        is truncated: its last update still bootstraps).
      credit: what a real step of the shield game updates when the shield
        replaced the proposal: ``"applied"``, ``"proposed"`` or ``"both"``
        (:mod:`shieldgame.credit`). The sample model records the applied
        transition under every rule, and planning replays the model, so
        under ``"proposed"`` and ``"both"`` the proposal's backup happens on
        the real step only: planning never replays a replaced proposal (its
        pair has no model entry unless the action was applied there once).
        Without a shield (training, unshielded play) the rules coincide.
      proposal_penalty: under ``"both"``, subtracted from the reward of the
        replaced proposal's backup (>= 0).
    """

    RULES: ClassVar[Rules] = {
        "alpha": number(low=0, high=1, low_open=True, what="alpha (learning rate)"),
        "gamma": number(low=0, high=1, high_open=True, what="gamma (discount factor)"),
        "epsilon": number(low=0, high=1, what="epsilon (exploration rate)"),
        "planning_steps": count(),
        "episodes": count(),
        "max_steps": count(minimum=1),
        "credit": custom(lambda value, config: credit_rule(value)),
        "proposal_penalty": custom(lambda value, config: _penalty(value)),
    }

    alpha: float = 0.1
    gamma: float = 0.99
    epsilon: float = 0.5
    planning_steps: int = 10
    episodes: int = 2000
    max_steps: int = 1000
    credit: str = DEFAULT_CREDIT
    proposal_penalty: float = DEFAULT_PROPOSAL_PENALTY


# ---------------------------------------------------------------------------
# the learner
# ---------------------------------------------------------------------------
class DynaQ:
    """Tabular Dyna-Q learner (a :class:`~shieldgame.protocol.ValueLearner`).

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
        self,
        n_states: int,
        n_actions: int = N_ACTIONS,
        config: DynaQConfig | None = None,
        *,
        seed: int | None = None,
        arena_name: str | None = None,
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
            return int(
                _epsilon_greedy(q[state], kernel_array(mask, "action_mask", (self.n_actions,), np.bool_), epsilon, rng)
            )
        q = self._checked_q()
        return greedy_action(q[state], mask)

    def observe(self, outcome: Any, *, credit: str | None = None, proposal_penalty: float | None = None) -> None:
        """Learn from one real step: model update, the credit rule's Q backups, planning.

        The model records the applied transition; ``credit`` and
        ``proposal_penalty`` (default: the config's) choose the backups
        (:mod:`shieldgame.credit`; the config's docstring says what planning
        replays). When ``training`` is False only the model is updated
        (Algorithm 1, line 16). A truncated (time-limit) step still
        bootstraps; a terminated one does not.
        """
        s, a, s2 = int(outcome.state), int(outcome.applied), int(outcome.next_state)
        self._check_transition(s, a, s2)
        proposed = integer(outcome.proposed, "the proposed action")
        if not 0 <= proposed < self.n_actions:
            raise ValueError(f"proposed action {proposed} outside 0..{self.n_actions - 1}")
        reward = float(outcome.reward)
        if not np.isfinite(reward):
            raise ValueError(f"reward must be finite, got {outcome.reward!r} for the transition ({s}, {a}) -> {s2}")
        rule = CREDITS.index(self.config.credit if credit is None else credit_rule(credit))
        penalty = float(self.config.proposal_penalty if proposal_penalty is None else _penalty(proposal_penalty))
        terminated, learn_q = bool(outcome.terminated), bool(self.training)
        alpha, gamma, planning_steps = (
            float(self.config.alpha),
            float(self.config.gamma),
            int(self.config.planning_steps),
        )
        q, model, pairs, n_pairs, rng = self._sync_pairs()  # last, right before the kernel
        self.updates += int(
            _credited_observe(
                q,
                model.next_state,
                model.reward,
                model.terminal,
                pairs,
                n_pairs,
                s,
                a,
                proposed,
                reward,
                s2,
                terminated,
                rule,
                penalty,
                alpha,
                gamma,
                planning_steps,
                learn_q,
                rng,
            )
        )
        self._note_pairs_agree(model, pairs, n_pairs)  # the kernel listed the pair it recorded, if new
        self.env_steps += 1

    # -- training ----------------------------------------------------------
    def train(
        self,
        arena: Any,
        *,
        seed: int | None = None,
        episodes: int | None = None,
        progress: bool = False,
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
        dyn = fit_arena(self, arena)
        self.trained_phase = arena_phase_of(arena) or self.trained_phase
        if seed is not None:
            self.seed(seed)
        n_episodes = episode_count(self.config.episodes, episodes)
        max_steps = step_limit(self.config.max_steps, dyn, arena)
        if dyn is not None:
            run = compiled_episodes(self, dyn, max_steps)
        else:
            run = functools.partial(stepped_episodes, self, arena, max_steps)
        self._kernel_arrays()  # refuse a broken learner before any work
        check_fits(f"the learning curve of {n_episodes:,} episodes (return and length of each)", 16 * n_episodes)
        returns = np.zeros(n_episodes, dtype=np.float64)
        steps = np.zeros(n_episodes, dtype=np.int64)
        counts = np.zeros(2, dtype=np.int64)
        # Chunks let the bar and the callback see progress; a few hundred
        # microseconds per chunk is far above the call overhead.
        chunk = max(1, n_episodes // 50) if (progress or callback) else max(1, n_episodes)
        start_time = time.perf_counter()
        with progress_bar(progress, n_episodes, f"{self.kind} training") as bar:
            for lo in range(0, n_episodes, chunk):
                hi = min(n_episodes, lo + chunk)
                run(returns[lo:hi], steps[lo:hi], counts)
                report_chunk(bar, callback, returns, steps, hi - lo, hi)
        seconds = time.perf_counter() - start_time
        self.env_steps += int(counts[0])
        self.updates += int(counts[1])
        return TrainingResult(returns, steps, int(counts[0]), int(counts[1]), seconds)

    def _arena_state(self, obs: Any) -> int:
        state = integer(obs.item() if isinstance(obs, np.ndarray) else obs, "the arena's state")
        if not 0 <= state < self.n_states:
            raise ValueError(f"the arena's state {state} is outside 0..{self.n_states - 1}")
        return state

    # -- checkpoints -------------------------------------------------------
    def save(
        self,
        path: str | PathLike[str],
        *,
        progress: Mapping[str, Any] | None = None,
        curves: Mapping[str, np.ndarray] | None = None,
    ) -> None:
        """Write Q, the sample model, config, counters and the training state to ``path`` (.npz) atomically.

        The training state (the planning list's first-seen order and the PRNG
        state) makes the file resumable: a learner loaded from it continues
        the same random stream, so training on gives the same Q-table bit for
        bit as if it had never stopped. ``progress`` (JSON-able, e.g. the
        episodes done) and ``curves`` (1-d arrays, e.g. the returns so far) are
        the training script's own bookkeeping, returned by :meth:`load` in
        :attr:`resume_state`.
        """
        from shieldgame.agents import _dyna_q_checkpoint

        _dyna_q_checkpoint.save(self, path, progress=progress, curves=curves)

    @classmethod
    def load(cls, path: str | PathLike[str], *, arena: Any = None, arena_name: str | None = None) -> "DynaQ":
        """Read a checkpoint written by :meth:`save`.

        Raises :class:`~shieldgame.agents.checkpoint.CheckpointError` (a ValueError) when the
        file is truncated or corrupt, has another format version or learner kind,
        or does not fit ``arena`` (its state/action counts and name) or ``arena_name``.

        A file with the training state (written since it was added; format
        version 1 either way) restores the planning order and the PRNG, and
        :attr:`resume_state` is ``{"progress": ..., "curves": ...}``. An older
        file without it loads for deployment (the planning list is rebuilt in
        (state, action) order, the PRNG is unseeded) and ``resume_state`` is None.
        """
        from shieldgame.agents import _dyna_q_checkpoint

        return _dyna_q_checkpoint.load(cls, DynaQConfig, path, arena=arena, arena_name=arena_name)

    # -- internals ---------------------------------------------------------
    def _checked_q(self) -> np.ndarray:
        """``q``, read once and refused unless the compiled kernels can index it (they do not bounds-check)."""
        return kernel_array(
            self.q, f"{type(self).__name__}.q", (self.n_states, self.n_actions), np.float64, writable=True
        )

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
        append_missing_pairs(model.next_state, pairs, n_pairs, type(self).__name__)
        self._note_pairs_agree(model, pairs, n_pairs)
        return arrays

    def _agreement(self, model: ModelArrays, pairs: np.ndarray, n_pairs: np.ndarray) -> tuple[Any, ...] | None:
        """What the planning list's agreement with the model depends on (objects compared by identity).

        None for a model without an integer ``revision``: its updates cannot
        be seen without a scan, so every sync compares the whole model.
        """
        owner = self._model
        revision = getattr(owner, "revision", None)
        if type(revision) is not int:
            return None
        return (Same(owner), revision, Same(model.next_state), Same(pairs), Same(n_pairs), int(n_pairs[0]))

    def _note_pairs_agree(self, model: ModelArrays, pairs: np.ndarray, n_pairs: np.ndarray) -> None:
        """Record that the planning list lists exactly the model's observed pairs now."""
        self._pairs_agree_with = self._agreement(model, pairs, n_pairs)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(n_states={self.n_states}, n_actions={self.n_actions}, config={self.config})"


#: Q-learning's own defaults (Sutton and Barto's Example 6.6; docs/training.md); DynaQConfig keeps Table I
QLEARNING_DEFAULTS = {"alpha": 0.5, "epsilon": 0.1, "planning_steps": 0}

_Same = Same  # the name a learner pickled with its planning-list record refers to


class QLearning(DynaQ):
    """Plain Q-learning: Dyna-Q with ``planning_steps = 0`` (the model is still recorded).

    Without a config it learns with :data:`shieldgame.agents.dyna_q.QLEARNING_DEFAULTS`.
    Pass a config only to change the other hyperparameters; one with planning
    steps is refused rather than silently changed.
    """

    kind = "q-learning"

    def __init__(
        self,
        n_states: int,
        n_actions: int = N_ACTIONS,
        config: DynaQConfig | None = None,
        *,
        seed: int | None = None,
        arena_name: str | None = None,
    ) -> None:
        if config is None:
            config = DynaQConfig(**QLEARNING_DEFAULTS)
        elif isinstance(config, DynaQConfig) and config.planning_steps != 0:
            raise ValueError(
                f"QLearning is Dyna-Q without planning: config.planning_steps must be 0, got {config.planning_steps}"
            )
        super().__init__(n_states, n_actions, config, seed=seed, arena_name=arena_name)
