"""The learned sample model M of Dyna-Q (Sutton & Barto, ch. 8).

``M(s, a)`` returns the last observed ``(r, s')`` for a state-action pair or
``None`` when the pair was never seen. The predictive shield plans with it
(Algorithm 1, lines 10-12) and updates it with every real transition
(line 16). Stored as dense arrays so planning loops can read it without
Python objects in the way.
"""

from __future__ import annotations

import math

import numpy as np


class SampleModel:
    """Deterministic last-outcome sample model over ``n_states`` x ``n_actions``.

    Attributes (read-only views for compiled loops):
      next_state: int64 (S, A), -1 where the pair was never observed.
      reward:     float64 (S, A).
      terminal:   bool (S, A), whether the observed transition ended the episode
                  (a goal or a collision), so planning does not bootstrap past it.
      revision:   how many times :meth:`update` has run, so a learner that keeps
                  its own list of the observed pairs can tell, without scanning
                  the arrays, that someone else recorded a transition.
    """

    def __init__(self, n_states: int, n_actions: int) -> None:
        if n_states <= 0 or n_actions <= 0:
            raise ValueError(f"SampleModel needs positive sizes, got n_states={n_states}, n_actions={n_actions}")
        self.n_states = int(n_states)
        self.n_actions = int(n_actions)
        self.next_state = np.full((n_states, n_actions), -1, dtype=np.int64)
        self.reward = np.zeros((n_states, n_actions), dtype=np.float64)
        self.terminal = np.zeros((n_states, n_actions), dtype=bool)
        self.revision = 0

    # -- queries -----------------------------------------------------------
    def __call__(self, state: int, action: int) -> tuple[float, int] | None:
        """``(r, s')`` for the pair, or ``None`` if it was never observed."""
        self._check(state, action)
        nxt = self.next_state[state, action]
        if nxt < 0:
            return None
        return float(self.reward[state, action]), int(nxt)

    @property
    def known(self) -> np.ndarray:
        """Boolean (S, A): which pairs have been observed."""
        return self.next_state >= 0

    def __len__(self) -> int:
        return int(np.count_nonzero(self.next_state >= 0))

    def observed_pairs(self, states: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The observed pairs ``(states, actions)``, restricted to a boolean state mask if given."""
        known = self.known
        if states is not None:
            states = np.asarray(states, dtype=bool)
            if states.shape != (self.n_states,):
                raise ValueError(f"state mask must have shape ({self.n_states},), got {states.shape}")
            known = known & states[:, None]
        s, a = np.nonzero(known)
        return s.astype(np.int64), a.astype(np.int64)

    def sample(self, rng: np.random.Generator, states: np.ndarray | None = None) -> tuple[int, int] | None:
        """A uniformly drawn observed pair (optionally with its state in ``states``), or ``None``."""
        s, a = self.observed_pairs(states)
        if len(s) == 0:
            return None
        i = int(rng.integers(len(s)))
        return int(s[i]), int(a[i])

    # -- updates -----------------------------------------------------------
    def update(self, state: int, action: int, reward: float, next_state: int, terminal: bool = False) -> None:
        """Record the outcome of one real transition (Algorithm 1, line 16)."""
        self._check(state, action)
        if not 0 <= next_state < self.n_states:
            raise ValueError(f"next_state {next_state} is outside 0..{self.n_states - 1}")
        if not math.isfinite(reward):  # math's test: numpy's costs a microsecond per real step
            raise ValueError(f"reward must be finite, got {reward!r} for ({state}, {action})")
        self.next_state[state, action] = next_state
        self.reward[state, action] = reward
        self.terminal[state, action] = bool(terminal)
        self.revision += 1

    def copy(self) -> "SampleModel":
        other = SampleModel(self.n_states, self.n_actions)
        other.next_state[:] = self.next_state
        other.reward[:] = self.reward
        other.terminal[:] = self.terminal
        return other

    def to_arrays(self) -> dict[str, np.ndarray]:
        """Arrays for a checkpoint (see the learners' save/load)."""
        return {"model_next_state": self.next_state, "model_reward": self.reward, "model_terminal": self.terminal}

    @classmethod
    def from_arrays(cls, next_state: np.ndarray, reward: np.ndarray, terminal: np.ndarray) -> "SampleModel":
        next_state = np.asarray(next_state, dtype=np.int64)
        if next_state.ndim != 2 or np.shape(reward) != next_state.shape or np.shape(terminal) != next_state.shape:
            raise ValueError(
                "sample model arrays must share one (n_states, n_actions) shape, got "
                f"{np.shape(next_state)}, {np.shape(reward)}, {np.shape(terminal)}"
            )
        model = cls(*next_state.shape)
        if next_state.min(initial=-1) < -1 or next_state.max(initial=-1) >= model.n_states:
            raise ValueError("sample model next_state entries must be -1 or a valid state index")
        model.next_state[:] = next_state
        model.reward[:] = reward
        model.terminal[:] = terminal
        return model

    def _check(self, state: int, action: int) -> None:
        if not 0 <= state < self.n_states:
            raise ValueError(f"state {state} is outside 0..{self.n_states - 1}")
        if not 0 <= action < self.n_actions:
            raise ValueError(f"action {action} is outside 0..{self.n_actions - 1}")
