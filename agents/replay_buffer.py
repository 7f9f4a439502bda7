"""The Q-network learner's replay buffer: a ring of transitions that also records a sample model."""

from __future__ import annotations

import numpy as np

from shieldgame.arenas.base import integer
from shieldgame.sample_model import SampleModel

__all__ = ["ReplayBuffer"]


class ReplayBuffer:
    """A ring buffer of transitions that is also a sample model.

    Every :meth:`push` records the transition in ``model`` (a
    :class:`~shieldgame.sample_model.SampleModel`), so the model knows every pair ever pushed even after
    the ring has overwritten it; :meth:`add` fills the ring alone, for the
    transitions a credit rule adds beside what happened.
    """

    def __init__(self, capacity: int, n_states: int, n_actions: int) -> None:
        integer(capacity, "capacity", minimum=1)
        self.capacity = int(capacity)
        self.states = np.zeros(capacity, dtype=np.int64)
        self.actions = np.zeros(capacity, dtype=np.int64)
        self.rewards = np.zeros(capacity, dtype=np.float32)
        self.next_states = np.zeros(capacity, dtype=np.int64)
        self.terminated = np.zeros(capacity, dtype=np.float32)
        self.model = SampleModel(n_states, n_actions)
        self._next = 0
        self._size = 0

    def __len__(self) -> int:
        return self._size

    def push(self, state: int, action: int, reward: float, next_state: int, terminated: bool) -> None:
        """Record a real transition in ``model`` and add it to the ring."""
        self.model.update(state, action, reward, next_state, terminated)
        self.add(state, action, reward, next_state, terminated)

    def add(self, state: int, action: int, reward: float, next_state: int, terminated: bool) -> None:
        """Add a transition to the ring only (a credited one: the model keeps what happened)."""
        i = self._next
        self.states[i], self.actions[i], self.rewards[i] = state, action, reward
        self.next_states[i], self.terminated[i] = next_state, float(terminated)
        self._next = (i + 1) % self.capacity
        self._size = min(self._size + 1, self.capacity)

    def sample(self, batch_size: int, rng: np.random.Generator) -> tuple[np.ndarray, ...]:
        """``batch_size`` transitions drawn uniformly with replacement: (s, a, r, s', terminated)."""
        if self._size == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        idx = rng.integers(self._size, size=batch_size)
        return self.states[idx], self.actions[idx], self.rewards[idx], self.next_states[idx], self.terminated[idx]
