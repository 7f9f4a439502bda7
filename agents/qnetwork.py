"""A DQN-style Q-network learner (torch, CPU), in the spirit of CleanRL's ``dqn.py``.

A small MLP maps an encoded state (one-hot, or normalised (row, col)) to the
Q-values of all actions. It learns from a replay buffer with a periodically
synchronised target network and a linearly decaying exploration rate.
The replay buffer also keeps a :class:`shieldgame.sample_model.SampleModel` of the last
outcome of every (state, action) pair it was pushed, so a predictive shield can
plan with this learner exactly as with tabular Dyna-Q.

Like :class:`~shieldgame.agents.DynaQ`, there is one learning path: :meth:`QNetwork.train`
is a loop over the arena that calls :meth:`QNetwork.act` and :meth:`QNetwork.observe`, the same
methods the shield game calls. This module imports torch; ``import shieldgame.agents``
does not import this module until ``shieldgame.agents.QNetwork`` is asked for.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from os import PathLike
from typing import Any, Callable, ClassVar, Mapping

import numpy as np
import torch
from torch import nn

from shieldgame.agents.base import greedy_action, parse_observation
from shieldgame.agents.config import Config, Rules, count, custom, number, one_of
from shieldgame.agents.replay_buffer import ReplayBuffer
from shieldgame.agents.training import TrainingResult, episode_count, fit_arena, progress_bar, step_limit
from shieldgame.arenas.base import MAX_COUNT, arena_name_of, integer, sizes_of
from shieldgame.arenas.budget import check_fits
from shieldgame.arenas.dynamics import tabular_step
from shieldgame.credit import DEFAULT_CREDIT, DEFAULT_PROPOSAL_PENALTY, credit_rule, credited_transitions
from shieldgame.credit import proposal_penalty as _penalty
from shieldgame.protocol import Outcome
from shieldgame.sample_model import SampleModel

__all__ = ["QNetworkConfig", "QNetwork", "ReplayBuffer", "linear_schedule"]

ENCODINGS = ("onehot", "rowcol")
#: what a training step gives: (next state, reward, terminated, truncated)
_Step = tuple[int, float, bool, bool]


@dataclass(frozen=True)
class QNetworkConfig(Config):
    """Hyperparameters of the Q-network learner (defaults solve the paper's 6x6 and 7x7 arenas).

    Attributes:
      encoding: "onehot" (a unit vector per cell) or "rowcol" ((row, col)
        scaled to [0, 1]; needs ``shape``).
      shape: (rows, cols) of the grid, for "rowcol".
      hidden: widths of the hidden layers.
      learning_rate: Adam step size.
      gamma: discount factor, in [0, 1).
      buffer_size: replay capacity (transitions); oldest are overwritten.
      batch_size: transitions per gradient step.
      learning_starts: real steps before the first gradient step.
      train_frequency: real steps per gradient step.
      target_network_frequency: real steps between target-network updates.
      tau: target update rate (1.0: hard copy).
      start_e, end_e, exploration_steps: epsilon decays linearly from
        ``start_e`` to ``end_e`` over the first ``exploration_steps`` real steps.
      episodes, max_steps: training episodes and their step limit.
      num_threads: torch CPU threads (kept small: the nets are tiny).
      reward_scale: the network learns Q * reward_scale (targets of order 1
        train faster than the raw +-50); ``q_values`` undoes the scaling.
      credit: which transitions a real step of the shield game pushes to the
        replay buffer when the shield replaced the proposal: ``"applied"``,
        ``"proposed"`` or ``"both"`` (:mod:`shieldgame.credit`). The sample
        model records the applied transition under every rule.
      proposal_penalty: under ``"both"``, subtracted from the reward of the
        replaced proposal's transition (>= 0).
    """

    RULES: ClassVar[Rules] = {
        "encoding": one_of(ENCODINGS),
        "shape": custom(lambda value, config: _grid_shape(value, config.encoding)),
        "hidden": custom(
            lambda value, config: tuple(
                integer(w, "hidden layer width", minimum=1, maximum=MAX_COUNT) for w in tuple(value)
            )
        ),
        "learning_rate": number(low=0, low_open=True),
        "gamma": number(low=0, high=1, high_open=True, what="gamma (discount factor)"),
        "buffer_size": count(minimum=1),
        "batch_size": count(minimum=1),
        "learning_starts": count(),
        "train_frequency": count(minimum=1),
        "target_network_frequency": count(minimum=1),
        "tau": number(low=0, high=1, low_open=True),
        "start_e": number(low=0, high=1),
        "end_e": number(low=0, high=1),
        "exploration_steps": count(),
        "episodes": count(),
        "max_steps": count(minimum=1),
        "num_threads": count(minimum=1),
        "reward_scale": number(low=0, low_open=True),
        "credit": custom(lambda value, config: credit_rule(value)),
        "proposal_penalty": custom(lambda value, config: _penalty(value)),
    }

    encoding: str = "onehot"
    shape: tuple[int, int] | None = None
    hidden: tuple[int, ...] = (64, 64)
    learning_rate: float = 1e-3
    gamma: float = 0.99
    buffer_size: int = 10_000
    batch_size: int = 64
    learning_starts: int = 256
    train_frequency: int = 1
    target_network_frequency: int = 100
    tau: float = 1.0
    start_e: float = 1.0
    end_e: float = 0.05
    exploration_steps: int = 2000
    episodes: int = 300
    max_steps: int = 100
    num_threads: int = 1
    reward_scale: float = 0.1
    credit: str = DEFAULT_CREDIT
    proposal_penalty: float = DEFAULT_PROPOSAL_PENALTY


def _grid_shape(value: Any, encoding: str) -> tuple[int, int] | None:
    """The config's ``shape`` as (rows, cols) of positive ints; None only where the encoding needs no grid."""
    if value is None:
        if encoding == "rowcol":
            raise ValueError("encoding 'rowcol' needs shape=(rows, cols) of the grid")
        return None
    shape = tuple(value)
    if len(shape) != 2:
        raise ValueError(f"shape must be (rows, cols), got {value!r}")
    rows, cols = (integer(v, "shape entry", minimum=1) for v in shape)
    return rows, cols


def linear_schedule(start_e: float, end_e: float, duration: int, step: int) -> float:
    """Epsilon at ``step``: linear from ``start_e`` to ``end_e`` over ``duration`` steps, then flat."""
    if duration <= 0:
        return end_e
    return (
        max(end_e, start_e + (end_e - start_e) * step / duration)
        if end_e <= start_e
        else min(end_e, start_e + (end_e - start_e) * step / duration)
    )


def _mlp(n_in: int, hidden: tuple[int, ...], n_out: int) -> nn.Sequential:
    layers: list[nn.Module] = []
    width = n_in
    for h in hidden:
        layers += [nn.Linear(width, h), nn.ReLU()]
        width = h
    layers.append(nn.Linear(width, n_out))
    return nn.Sequential(*layers)


_BUFFER_ARRAYS = ("states", "actions", "rewards", "next_states", "terminated")
#: bytes per replay transition: three int64 and two float32 entries
_TRANSITION_BYTES = 3 * 8 + 2 * 4


def _learner_bytes(n_states: int, n_actions: int, config: QNetworkConfig) -> int:
    """About what a learner allocates up front: the replay buffer, and two networks plus Adam's two moments (float32)."""
    widths = (n_states, *config.hidden, n_actions)  # the one-hot input is the widest encoding
    weights = sum((a + 1) * b for a, b in zip(widths, widths[1:]))
    return config.buffer_size * _TRANSITION_BYTES + 4 * weights * 4


class QNetwork:
    """DQN learner over a discrete arena (a :class:`~shieldgame.protocol.ValueLearner`).

    Args:
      n_states, n_actions: sizes of the arena.
      config: :class:`QNetworkConfig`.
      seed: seeds torch (network initialisation) and the learner's numpy
        Generator (exploration, replay sampling, start cells).
      arena_name: recorded in checkpoints and checked on load.

    ``training`` True: epsilon-greedy ``act``, ``observe`` pushes to the replay
    buffer and takes gradient steps; False: greedy ``act`` and ``observe``
    only updates the sample model.
    """

    kind = "qnetwork"

    def __init__(
        self,
        n_states: int,
        n_actions: int = 5,
        config: QNetworkConfig | None = None,
        *,
        seed: int | None = None,
        arena_name: str | None = None,
    ) -> None:
        integer(n_states, "n_states", minimum=1)
        integer(n_actions, "n_actions", minimum=1)
        config = QNetworkConfig() if config is None else config
        if not isinstance(config, QNetworkConfig):
            raise TypeError(f"config must be a QNetworkConfig, got {type(config).__name__}")
        if config.shape is not None and config.shape[0] * config.shape[1] != n_states:
            raise ValueError(
                f"config.shape {config.shape} has {config.shape[0] * config.shape[1]} cells, not n_states={n_states}"
            )
        self.n_states, self.n_actions = int(n_states), int(n_actions)
        check_fits(
            f"the Q-network learner's replay buffer ({config.buffer_size:,} transitions) and networks",
            _learner_bytes(self.n_states, self.n_actions, config),
        )
        self.config = config
        self.arena_name = arena_name
        self.training = True
        self.global_step = 0
        self.updates = 0
        #: set by :meth:`load`: ``{"progress": ..., "curves": ...}`` from a resumable checkpoint, else None
        self.resume_state: dict[str, Any] | None = None
        torch.set_num_threads(config.num_threads)
        self.seed(seed)
        self._features = self._encoding_table()
        self.q_network = _mlp(self._features.shape[1], config.hidden, self.n_actions)
        self.target_network = _mlp(self._features.shape[1], config.hidden, self.n_actions)
        self.target_network.load_state_dict(self.q_network.state_dict())
        self.optimizer = torch.optim.Adam(self.q_network.parameters(), lr=config.learning_rate)
        self.buffer = ReplayBuffer(config.buffer_size, self.n_states, self.n_actions)

    @classmethod
    def for_arena(
        cls, arena: Any, config: QNetworkConfig | None = None, *, seed: int | None = None, **overrides: Any
    ) -> "QNetwork":
        """A learner sized for ``arena``; "rowcol" takes the grid shape from the arena if not given."""
        base = getattr(arena, "unwrapped", arena)
        values = (config or QNetworkConfig()).to_dict() | overrides
        if values.get("shape") is None and hasattr(base, "rows") and hasattr(base, "cols"):
            values["shape"] = (int(base.rows), int(base.cols))
        n_states, n_actions = sizes_of(arena)
        return cls(n_states, n_actions, QNetworkConfig.from_dict(values), seed=seed, arena_name=arena_name_of(arena))

    def seed(self, seed: int | None) -> None:
        """Reseed the numpy Generator and torch's generator (the same seed, the same run)."""
        self.rng = np.random.default_rng(seed)
        torch.manual_seed(int(self.rng.integers(2**31 - 1)))

    def _encoding_table(self) -> torch.Tensor:
        """(S, d) float32 features of every state."""
        if self.config.encoding == "onehot":
            return torch.eye(self.n_states, dtype=torch.float32)
        rows, cols = self.config.shape  # validated in the config
        cells = np.arange(self.n_states)
        r, c = np.divmod(cells, cols)
        feats = np.stack([r / max(rows - 1, 1), c / max(cols - 1, 1)], axis=1)
        return torch.as_tensor(feats, dtype=torch.float32)

    # -- ValueLearner ------------------------------------------------------
    @property
    def model(self) -> SampleModel:
        """The sample model M kept by the replay buffer."""
        return self.buffer.model

    @property
    def q_table(self) -> None:
        """None: the values come from the network (``q_values``), there is no table."""
        return None

    @property
    def epsilon(self) -> float:
        c = self.config
        return linear_schedule(c.start_e, c.end_e, c.exploration_steps, self.global_step)

    def q_values(self, states: int | np.ndarray) -> np.ndarray:
        """Q(s, .) as float64: (A,) for one state, (n, A) for n states (one batched forward pass)."""
        scalar = np.ndim(states) == 0
        idx = np.atleast_1d(np.asarray(states, dtype=np.int64))
        if idx.size and (idx.min() < 0 or idx.max() >= self.n_states):
            raise ValueError(f"states must lie in 0..{self.n_states - 1}, got {states!r}")
        with torch.no_grad():
            q = self.q_network(self._features[torch.as_tensor(idx)]).double().numpy() / self.config.reward_scale
        return q[0] if scalar else q

    def greedy_policy(self) -> np.ndarray:
        """(S,) int64 greedy action of every state (ties: up, down, left, right, stop)."""
        return np.argmax(self.q_values(np.arange(self.n_states)), axis=1).astype(np.int64)

    # -- Agent protocol ----------------------------------------------------
    def reset(self, *, seed: int | None = None) -> None:
        if seed is not None:
            self.seed(seed)

    def act(self, observation: Mapping[str, Any] | int) -> int:
        state, mask = parse_observation(observation, self.n_actions, self.n_states)
        if self.training and self.rng.random() < self.epsilon:
            return int(self.rng.choice(np.flatnonzero(mask)))
        return greedy_action(self.q_values(state), mask)

    def observe(self, outcome: Any, *, credit: str | None = None, proposal_penalty: float | None = None) -> None:
        """Record the applied transition in M; while training, push the credited ones and learn.

        ``credit`` and ``proposal_penalty`` (default: the config's) choose the
        transitions pushed to the replay buffer (:mod:`shieldgame.credit`);
        one real step is one step of the schedules whatever they push.
        """
        s, a, s2 = int(outcome.state), int(outcome.applied), int(outcome.next_state)
        p = int(outcome.proposed)
        if not (
            0 <= s < self.n_states and 0 <= s2 < self.n_states and 0 <= a < self.n_actions and 0 <= p < self.n_actions
        ):
            raise ValueError(
                f"transition ({s}, {a}) -> {s2} (proposed {p}) is outside {self.n_states} states and "
                f"{self.n_actions} actions"
            )
        rule = self.config.credit if credit is None else credit_rule(credit)
        penalty = self.config.proposal_penalty if proposal_penalty is None else _penalty(proposal_penalty)
        self.model.update(s, a, float(outcome.reward), s2, bool(outcome.terminated))
        if not self.training:
            return
        for step in credited_transitions(outcome, rule, penalty):
            self.buffer.add(*step)
        self.global_step += 1
        c = self.config
        if self.global_step > c.learning_starts and self.global_step % c.train_frequency == 0:
            self._gradient_step()
        if self.global_step % c.target_network_frequency == 0:
            self._update_target()

    def _arena_state(self, obs: Any) -> int:
        state = integer(obs.item() if isinstance(obs, np.ndarray) else obs, "the arena's state")
        if not 0 <= state < self.n_states:
            raise ValueError(f"the arena's state {state} is outside 0..{self.n_states - 1}")
        return state

    def _gradient_step(self) -> None:
        s, a, r, s2, done = self.buffer.sample(self.config.batch_size, self.rng)
        features = self._features
        with torch.no_grad():
            next_max = self.target_network(features[torch.as_tensor(s2)]).max(dim=1).values
            target = torch.as_tensor(r) * self.config.reward_scale + self.config.gamma * next_max * (
                1.0 - torch.as_tensor(done)
            )
        q = self.q_network(features[torch.as_tensor(s)]).gather(1, torch.as_tensor(a)[:, None]).squeeze(1)
        loss = nn.functional.mse_loss(q, target)
        self.optimizer.zero_grad()
        loss.backward()
        self.optimizer.step()
        self.updates += 1

    def _update_target(self) -> None:
        tau = self.config.tau
        with torch.no_grad():
            for target, online in zip(self.target_network.parameters(), self.q_network.parameters()):
                target.copy_(tau * online + (1.0 - tau) * target)

    # -- training ------------------------------------------------------------
    def train(
        self,
        arena: Any,
        *,
        seed: int | None = None,
        episodes: int | None = None,
        progress: bool = False,
        callback: Callable[[int, np.ndarray, np.ndarray], None] | None = None,
    ) -> TrainingResult:
        """Train in ``arena`` through :meth:`act`/:meth:`observe` (the game's own path).

        In an arena with tabular dynamics episodes start from a uniformly
        drawn start cell and follow its step rule (time-varying hazards
        count); any other discrete arena is reset (seeded from the learner's
        generator) and stepped itself. Episodes last at most
        ``min(config.max_steps, arena max_steps)`` steps.
        ``callback(episodes_done, returns, steps)`` runs after every episode.
        """
        dyn = fit_arena(self, arena)
        if seed is not None:
            self.seed(seed)
        n_episodes = episode_count(self.config.episodes, episodes)
        max_steps = step_limit(self.config.max_steps, dyn, arena)
        begin, step = self._episode_source(arena, dyn)
        returns = np.zeros(n_episodes)
        steps = np.zeros(n_episodes, dtype=np.int64)
        env_steps0, updates0 = self.global_step, self.updates
        was_training, self.training = self.training, True
        start_time = time.perf_counter()
        try:
            with progress_bar(progress, n_episodes, "qnetwork training") as bar:
                for episode in range(n_episodes):
                    total, t = self._episode(begin, step, max_steps)
                    returns[episode], steps[episode] = total, t
                    if bar is not None:
                        bar.update(1)
                        bar.set_postfix(ret=f"{total:.0f}", steps=t, eps=f"{self.epsilon:.2f}")
                    if callback is not None:
                        callback(episode + 1, returns[: episode + 1], steps[: episode + 1])
        finally:
            self.training = was_training
        return TrainingResult(
            returns, steps, self.global_step - env_steps0, self.updates - updates0, time.perf_counter() - start_time
        )

    def _episode_source(self, arena: Any, dyn: Any) -> tuple[Callable[[], int], Callable[[int, int, int], _Step]]:
        """``(begin, step)`` of a training episode: the tabular step rule where the arena has one, else the arena.

        ``begin()`` gives the start state; ``step(s, a, t)`` gives
        ``(s', reward, terminated, truncated)``.
        """
        if dyn is not None:
            kernel_args = dyn.kernel_args()
            starts = np.asarray(dyn.start_cells, dtype=np.int64)

            def begin() -> int:
                return int(starts[self.rng.integers(len(starts))])

            def step(s: int, a: int, t: int) -> _Step:
                s2, r, collision, reached = tabular_step(*kernel_args, s, a, t)
                return int(s2), float(r), bool(collision or reached), False

            return begin, step

        def begin_arena() -> int:  # no tabular dynamics: the arena itself, seeded from the learner's generator
            return self._arena_state(arena.reset(seed=int(self.rng.integers(2**31)))[0])

        def step_arena(s: int, a: int, t: int) -> _Step:
            obs, r, terminated, truncated, _ = arena.step(a)
            return self._arena_state(obs), float(r), bool(terminated), bool(truncated)

        return begin_arena, step_arena

    def _episode(
        self, begin: Callable[[], int], step: Callable[[int, int, int], _Step], max_steps: int
    ) -> tuple[float, int]:
        """One training episode through :meth:`act` and :meth:`observe`; returns (return, length)."""
        s = begin()
        total, t = 0.0, 0
        while t < max_steps:
            a = self.act(s)
            s2, r, terminated, truncated = step(s, a, t)
            t += 1
            self.observe(Outcome(s, a, a, r, s2, terminated, truncated or t >= max_steps, t))
            total += r
            s = s2
            if terminated or truncated:
                break
        return total, t

    # -- checkpoints -----------------------------------------------------------
    def save(
        self,
        path: str | PathLike[str],
        *,
        progress: Mapping[str, Any] | None = None,
        curves: Mapping[str, np.ndarray] | None = None,
    ) -> None:
        """State dict (network, sample model) + config + format version, written atomically.

        The file also carries the training state (target network, Adam state,
        replay buffer, the numpy generator's state), so a learner loaded from
        it trains on exactly as if it had never stopped; ``progress`` and
        ``curves`` are the training script's bookkeeping (see
        :meth:`shieldgame.agents.DynaQ.save`), returned by :meth:`load` in
        :attr:`resume_state`.
        """
        from shieldgame.agents import checkpoint

        state = {f"q_network.{k}": v for k, v in self.q_network.state_dict().items()}
        state |= {f"sample_model.{k}": torch.as_tensor(v) for k, v in self.model.to_arrays().items()}
        state |= {f"target_network.{k}": v for k, v in self.target_network.state_dict().items()}
        state |= {f"buffer.{k}": torch.as_tensor(getattr(self.buffer, k)) for k in _BUFFER_ARRAYS}
        state |= {f"curve.{k}": torch.as_tensor(np.asarray(v)) for k, v in (curves or {}).items()}
        state["optimizer"] = self.optimizer.state_dict()
        extra = {
            "n_states": self.n_states,
            "n_actions": self.n_actions,
            "global_step": self.global_step,
            "updates": self.updates,
            "buffer_next": self.buffer._next,
            "buffer_size": self.buffer._size,
            "rng_state": self.rng.bit_generator.state,
        }
        if progress is not None:
            extra["progress"] = dict(progress)
        checkpoint.save_torch(
            path,
            kind=self.kind,
            arena_name=self.arena_name,
            config=self.config.to_dict(),
            state_dict=state,
            extra=extra,
        )

    @classmethod
    def load(cls, path: str | PathLike[str], *, arena: Any = None, arena_name: str | None = None) -> "QNetwork":
        """Read a checkpoint from :meth:`save`; checks version, kind, arena name and sizes.

        The loaded learner has ``training = False``. A file with the training
        state restores the target network, the optimizer, the replay buffer and
        the generator (``resume_state`` is then set); an older one restores the
        network and the sample model only (empty replay buffer, ``resume_state`` None).
        """
        from shieldgame.agents import checkpoint

        if arena is not None:
            arena_name = arena_name or arena_name_of(arena)
        meta, state = checkpoint.load_torch(path, kind=cls.kind, arena_name=arena_name)
        extra = meta.get("extra", {})
        try:
            n_states, n_actions = int(extra["n_states"]), int(extra["n_actions"])
            config = QNetworkConfig.from_dict(checkpoint.config_of_file(meta["config"]))
        except (KeyError, TypeError, ValueError) as err:
            raise checkpoint.CheckpointError(f"{path}: invalid checkpoint metadata: {err}") from err
        if arena is not None:
            checkpoint.check_shape(path, "(states, actions)", (n_states, n_actions), sizes_of(arena))
        learner = cls(n_states, n_actions, config, arena_name=meta.get("arena_name"))
        net = {k[len("q_network.") :]: v for k, v in state.items() if k.startswith("q_network.")}
        try:
            learner.q_network.load_state_dict(net)
            learner.target_network.load_state_dict(net)
            arrays = {k[len("sample_model.") :]: v.numpy() for k, v in state.items() if k.startswith("sample_model.")}
            learner.buffer.model = SampleModel.from_arrays(
                arrays["model_next_state"], arrays["model_reward"], arrays["model_terminal"]
            )
            learner.resume_state = None
            if "optimizer" in state:
                learner._restore_training_state(state, extra)
        except (KeyError, RuntimeError, ValueError, TypeError) as err:
            raise checkpoint.CheckpointError(
                f"{path}: checkpoint does not fit a Q-network of this config: {err}"
            ) from err
        learner.global_step = int(extra.get("global_step", 0))
        learner.updates = int(extra.get("updates", 0))
        learner.training = False
        return learner

    def _restore_training_state(self, state: Mapping[str, Any], extra: Mapping[str, Any]) -> None:
        target = {k[len("target_network.") :]: v for k, v in state.items() if k.startswith("target_network.")}
        self.target_network.load_state_dict(target)
        self.optimizer.load_state_dict(state["optimizer"])
        buffer = self.buffer
        for name in _BUFFER_ARRAYS:
            values = state[f"buffer.{name}"].numpy()
            if values.shape != getattr(buffer, name).shape:
                raise ValueError(
                    f"replay buffer {name} has shape {values.shape}, expected {getattr(buffer, name).shape}"
                )
            getattr(buffer, name)[:] = values
        buffer._next, buffer._size = int(extra["buffer_next"]), int(extra["buffer_size"])
        if not (0 <= buffer._next < buffer.capacity and 0 <= buffer._size <= buffer.capacity):
            raise ValueError(
                f"replay buffer position {buffer._next}/{buffer._size} outside its capacity {buffer.capacity}"
            )
        self.rng.bit_generator.state = extra["rng_state"]
        curves = {k[len("curve.") :]: v.numpy() for k, v in state.items() if k.startswith("curve.")}
        self.resume_state = {"progress": extra.get("progress"), "curves": curves}

    def __repr__(self) -> str:
        return f"QNetwork(n_states={self.n_states}, n_actions={self.n_actions}, config={self.config})"
