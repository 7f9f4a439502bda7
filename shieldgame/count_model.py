"""A count-based sample model over F and its per-pair confidence intervals (an interval MDP).

Where P is not known, the probabilistic controller can be built from
experience: :class:`CountModel` counts, for every (s, a), how often each
successor of F(s, a) followed. :meth:`CountModel.intervals` turns the counts
into a probability interval per successor, and
:meth:`shieldgame.ProbabilisticController.from_counts` computes the worst-case
values over those intervals.

The interval is **Hoeffding's, Bonferroni-corrected over the pair's
successors**: with n visits of (s, a), m = |F(s, a)| successors and
confidence 1 - α, each successor's frequency p̂ gives
[p̂ - ε, p̂ + ε] ∩ [0, 1] with ε = sqrt(ln(2m / α) / (2n)); with probability at
least 1 - α all m true probabilities of that pair lie in their intervals at
once. The statement is per pair (it does not cover every pair together), for a
number of visits fixed in advance.

:meth:`CountModel.simultaneous_intervals` holds **for every pair of F at
once, for any way of collecting the samples**: a union bound over the N pairs
of F with at least two successors (visited or not; a pair with one successor
has p = 1 and nothing to estimate), over each pair's m successors and over the
number of visits n (α_n = 6α / (π² n²), summing to α over n >= 1, so the
bound holds for the n the learner happened to reach, also when it chose where
to go by what it saw), which gives
ε = sqrt(ln(2 m N π² n² / (6 α)) / (2n)). With probability at least 1 - α
every true probability lies in its interval, and then every worst-case value
over the intervals is at most the true value.

An
unvisited pair gets [0, 1] for each successor, which is the adversarial
reading of F: only surely safe actions then have value 1, as in the exact
controller. F itself (the support) is assumed known and right, as everywhere
in the library; a successor outside F is refused.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from shieldgame.arenas.base import MAX_COUNT, integer, real

__all__ = ["CountModel"]


class CountModel:
    """Visit and successor counts per (s, a), aligned with the successor table of F.

    Args:
        successors: int (S, A, B), F padded with -1 (``SafetyModel.successors``).

    ``counts[s, a, k]`` is how often ``successors[s, a, k]`` followed (s, a).
    The intervals check the table first (:meth:`checked_counts`): an int64
    (S, A, B) array of non-negative counts, 0 on the padding, at most
    ``MAX_COUNT`` visits per pair.
    """

    def __init__(self, successors: np.ndarray) -> None:
        succ = np.asarray(successors)
        if succ.ndim != 3 or not np.issubdtype(succ.dtype, np.integer):
            raise ValueError(f"successors must be an integer (S, A, B) table, got {succ.dtype} {succ.shape}")
        self.successors = succ.astype(np.int64)
        self.successors.setflags(write=False)
        self.n_states, self.n_actions, _ = succ.shape
        self.counts = np.zeros(succ.shape, dtype=np.int64)

    @classmethod
    def for_arena(cls, arena: Any) -> "CountModel":
        """An empty count model over the arena's F."""
        base = getattr(arena, "unwrapped", arena)
        return cls(base.successors())

    @property
    def visits(self) -> np.ndarray:
        """int64 (S, A): how often each pair was tried."""
        return self.counts.sum(axis=2)

    def record(self, state: int, action: int, next_state: int) -> None:
        """Count one transition; ``next_state`` must be in F(state, action)."""
        s = integer(state, "state", minimum=0, maximum=self.n_states - 1)
        a = integer(action, "action", minimum=0, maximum=self.n_actions - 1)
        s2 = integer(next_state, "next state", minimum=0, maximum=self.n_states - 1)
        slots = np.flatnonzero(self.successors[s, a] == s2)
        if slots.size == 0:
            row = self.successors[s, a]
            raise ValueError(
                f"transition ({s}, {a}) -> {s2} is not in F(s, a) = {sorted(set(row[row >= 0].tolist()))}; "
                "the count model only estimates probabilities over F"
            )
        self.counts[s, a, slots[0]] += 1

    def observe(self, outcome: Any) -> None:
        """Count the executed transition of a game step (``state``, ``applied``, ``next_state``)."""
        self.record(outcome.state, outcome.applied, outcome.next_state)

    def sample(self, probabilities: np.ndarray, n: int, rng: np.random.Generator) -> None:
        """Add ``n`` draws per pair from ``probabilities`` (S, A, B): a generative model of the world."""
        n = integer(n, "n", minimum=0, maximum=MAX_COUNT)
        probabilities = np.asarray(probabilities, dtype=np.float64)
        if probabilities.shape != self.counts.shape:
            raise ValueError(f"probabilities must be {self.counts.shape}, got {probabilities.shape}")
        if n == 0:
            return
        enabled = (self.successors >= 0).any(axis=2)
        for s, a in zip(*np.nonzero(enabled)):
            p = probabilities[s, a]
            self.counts[s, a] += rng.multinomial(n, p / p.sum())

    def checked_counts(self) -> np.ndarray:
        """``counts`` as an int64 copy after checking it (it is a public attribute; a caller may have replaced it).

        Raises ``ValueError`` naming what is wrong: not an integer array of the
        successor table's shape, a negative count, a count on the padding, or
        more than ``MAX_COUNT`` visits of one pair (the sums stay far from overflow).
        """
        counts = self.counts
        shape = self.successors.shape
        if not isinstance(counts, np.ndarray) or counts.shape != shape or counts.dtype.kind not in "iu":
            what = f"{counts.dtype} {counts.shape}" if isinstance(counts, np.ndarray) else type(counts).__name__
            raise ValueError(f"counts must be an integer array of shape {shape}, got {what}")
        if counts.size and counts.min() < 0:
            s, a, k = np.argwhere(counts < 0)[0]
            raise ValueError(f"counts must be >= 0, got {int(counts[s, a, k])} at (state {s}, action {a}, slot {k})")
        if counts.size and counts.max() > MAX_COUNT:
            s, a, k = np.argwhere(counts > MAX_COUNT)[0]
            raise ValueError(
                f"counts must be <= {MAX_COUNT}, got {int(counts[s, a, k])} at (state {s}, action {a}, slot {k})"
            )
        counts = counts.astype(np.int64)
        if (counts[self.successors < 0] != 0).any():
            raise ValueError("counts must be 0 where the successor table has no successor (-1)")
        visits = counts.sum(axis=2)
        if (visits > MAX_COUNT).any():
            s, a = np.argwhere(visits > MAX_COUNT)[0]
            raise ValueError(f"pair (state {s}, action {a}) has {int(visits[s, a])} visits, more than {MAX_COUNT}")
        return counts

    def intervals(self, confidence: float = 0.95) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper), float64 (S, A, B): the per-pair Hoeffding intervals of the module docstring."""
        confidence = real(confidence, "confidence", low=0.0, high=1.0, low_open=True, high_open=True)
        counts = self.checked_counts()
        m = (self.successors >= 0).sum(axis=2, keepdims=True)
        return self._hoeffding(counts, np.log(2.0 * np.maximum(m, 1) / (1.0 - confidence)))

    def simultaneous_intervals(self, confidence: float = 0.95) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper), float64 (S, A, B): intervals that hold for every pair at once (module docstring)."""
        confidence = real(confidence, "confidence", low=0.0, high=1.0, low_open=True, high_open=True)
        counts = self.checked_counts()
        m = (self.successors >= 0).sum(axis=2, keepdims=True)
        pairs = max(int((m >= 2).sum()), 1)
        n = np.maximum(counts.sum(axis=2, keepdims=True), 1).astype(np.float64)
        log_term = np.log(2.0 * np.maximum(m, 1) * pairs * math.pi**2 * n**2 / (6.0 * (1.0 - confidence)))
        return self._hoeffding(counts, log_term)

    def _hoeffding(self, counts: np.ndarray, log_term: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """[p̂ - ε, p̂ + ε] ∩ [0, 1] with ε = sqrt(log_term / 2n); [0, 1] for an unvisited pair."""
        present = self.successors >= 0
        n = counts.sum(axis=2, keepdims=True)
        with np.errstate(divide="ignore", invalid="ignore"):
            p_hat = np.where(n > 0, counts / np.maximum(n, 1), 0.0)
            eps = np.where(n > 0, np.sqrt(log_term / (2.0 * np.maximum(n, 1))), 1.0)
        lower = np.where(present, np.clip(p_hat - eps, 0.0, 1.0), 0.0)
        upper = np.where(present, np.clip(p_hat + eps, 0.0, 1.0), 0.0)
        # a pair seen n times but with some successor never seen still has its
        # interval; an unvisited pair is [0, 1] everywhere (eps = 1)
        return lower, upper

    def __repr__(self) -> str:
        visited = int((self.visits > 0).sum())
        return f"CountModel(states={self.n_states}, actions={self.n_actions}, visited pairs={visited}, samples={int(self.counts.sum())})"
