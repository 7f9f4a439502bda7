"""State encodings a deep learner can read: a discrete arena state as a float vector.

Arenas number their states ``0..S-1``; a neural network learns far better from
a one-hot vector or from normalised coordinates than from the bare index.
One implementation serves both places that encode states:

* :class:`StateEncoder` turns a state index into one of these vectors,
  writing into a caller's buffer, so a game can fill its observation without
  allocating (the state part of the game's ``shared_observation``);
* :class:`Encoding` is the observation of the shielded Gymnasium view
  (:class:`shieldgame.ShieldedEnv`): the state index itself, or a
  :class:`StateEncoder` vector, with the time optionally appended; a plain
  value that the adapters save beside a trained network.

| ``kind``    | size | values                                                   | arenas          |
|-------------|------|----------------------------------------------------------|-----------------|
| ``"onehot"`` | S  | 1 at the state's index, 0 elsewhere                      | every arena     |
| ``"index"``   | 1  | the state index as a float, in ``[0, S-1]``              | every arena     |
| ``"rowcol"``  | 2  | (row / (rows-1), col / (cols-1)), each in ``[0, 1]``     | grids (``rows``, ``cols``) |

(:class:`Encoding`'s ``"index"`` is the integer index itself, a ``Discrete``
observation, not a vector.) ``"rowcol"`` needs an arena whose states are the
cells of a grid in row-major order and that says its shape (``rows`` and
``cols``, as grid arenas do); a heading-based world (MiniGrid: cell and
direction) is not such an arena. Each coordinate is the quotient rounded once
to float32. The one-hot vector is written per state, never tabulated, so a
world of any size can be encoded.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np
from gymnasium import spaces

from shieldgame.arenas.base import boolean

__all__ = ["ENCODINGS", "OBSERVATIONS", "StateEncoder", "Encoding"]

#: the encodings :class:`StateEncoder` knows
ENCODINGS: tuple[str, ...] = ("onehot", "index", "rowcol")
#: the observation kinds of :class:`Encoding` (the shielded view's ``observation``)
OBSERVATIONS: tuple[str, ...] = ("index", "onehot", "rowcol")


def _choice(name: str, value: Any, options: tuple[str, ...]) -> str:
    if not isinstance(value, str) or value not in options:
        raise ValueError(f"{name} must be one of {list(options)}, got {value!r}")
    return value


def _positive_int(name: str, value: Any) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


class StateEncoder:
    """Encode the states of an arena with ``n_states`` states as float32 vectors.

    Args:
        n_states: S, the number of states (>= 1).
        kind: one of :data:`ENCODINGS`.
        shape: ``(rows, cols)`` of the grid, required for ``"rowcol"`` (with
            ``rows * cols == n_states``).

    Attributes:
        size: the length of an encoded vector.
        low, high: float32 arrays of length ``size``, the bounds of every encoding
            (for a ``gymnasium.spaces.Box``).
    """

    def __init__(self, n_states: int, kind: str = "onehot", *, shape: tuple[int, int] | None = None) -> None:
        if isinstance(n_states, bool) or not isinstance(n_states, (int, np.integer)) or n_states < 1:
            raise ValueError(f"n_states must be a positive integer, got {n_states!r}")
        if kind not in ENCODINGS:
            raise ValueError(f"encoding must be one of {list(ENCODINGS)}, got {kind!r}")
        self.n_states = int(n_states)
        self.kind = kind
        if kind == "rowcol":
            if shape is None:
                raise ValueError("the 'rowcol' encoding needs the grid's shape (rows, cols); this arena has none")
            rows, cols = (int(v) for v in shape)
            if rows < 1 or cols < 1 or rows * cols != self.n_states:
                raise ValueError(f"a grid of shape {shape!r} does not have {self.n_states} cells")
            self._cols = cols
            # A 1-wide axis has a single coordinate: 0, not a division by zero.
            self._row_span, self._col_span = max(rows - 1, 1), max(cols - 1, 1)
        self.size = {"onehot": self.n_states, "index": 1, "rowcol": 2}[kind]
        self.low = np.zeros(self.size, dtype=np.float32)
        self.high = np.full(self.size, float(self.n_states - 1) if kind == "index" else 1.0, dtype=np.float32)

    @classmethod
    def for_arena(cls, arena: Any, kind: str = "onehot") -> StateEncoder:
        """The encoder of ``arena`` (its ``Discrete`` observation space; ``rows``/``cols`` for ``"rowcol"``)."""
        base = getattr(arena, "unwrapped", arena)
        n = getattr(getattr(arena, "observation_space", None), "n", None)
        if n is None:
            raise ValueError(f"the arena must have a Discrete observation space (a state index), got {arena!r}")
        rows, cols = getattr(base, "rows", None), getattr(base, "cols", None)
        shape = (int(rows), int(cols)) if rows is not None and cols is not None else None
        return cls(int(n), kind, shape=shape if kind == "rowcol" else None)

    def write(self, state: int, out: np.ndarray) -> None:
        """Write the encoding of ``state`` into ``out`` (a float32 view of length ``size``; every entry is written)."""
        if self.kind == "onehot":
            out[:] = 0.0
            out[state] = 1.0
        elif self.kind == "index":
            out[0] = state
        else:
            row, col = divmod(state, self._cols)
            out[0] = row / self._row_span
            out[1] = col / self._col_span

    def encode_batch(self, states: np.ndarray) -> np.ndarray:
        """The encodings of a 1-d int64 array of valid state indices, as float32 (n, ``size``)."""
        out = np.zeros((len(states), self.size), dtype=np.float32)
        if self.kind == "onehot":
            out[np.arange(len(states)), states] = 1.0
        elif self.kind == "index":
            out[:, 0] = states
        else:
            rows, cols = np.divmod(states, self._cols)
            out[:, 0] = rows / self._row_span
            out[:, 1] = cols / self._col_span
        return out

    def __call__(self, state: int) -> np.ndarray:
        """The encoding of ``state`` as a new float32 array."""
        if (
            isinstance(state, (bool, np.bool_))
            or not isinstance(state, (int, np.integer))
            or not 0 <= state < self.n_states
        ):
            raise ValueError(f"state must be an integer in 0..{self.n_states - 1}, got {state!r}")
        out = np.empty(self.size, dtype=np.float32)
        self.write(int(state), out)
        return out

    def __repr__(self) -> str:
        return f"StateEncoder(n_states={self.n_states}, kind={self.kind!r}, size={self.size})"


@dataclass(frozen=True)
class Encoding:
    """How a state index (and optionally the time) becomes the shielded view's observation.

    Attributes:
        kind: ``"index"`` (the state itself), ``"onehot"`` (a unit vector of
            length ``n_states``) or ``"rowcol"`` ((row, col) scaled to [0, 1];
            needs ``shape``); the vectors are :class:`StateEncoder`'s.
        n_states: the number of states.
        shape: (rows, cols) of a grid (needed by ``"rowcol"``).
        time_bound: ``T`` when the time is appended (``min(t, T)``, scaled by
            ``1 / T`` for the ``Box`` kinds), ``None`` when it is not.

    A plain value (saved with the adapters in :mod:`shieldgame.agents.adapters`
    through :meth:`to_dict`), so a trained network can be asked for Q-values
    on exactly the observations it trained on.
    """

    kind: str
    n_states: int
    shape: tuple[int, int] | None = None
    time_bound: int | None = None
    _vector: StateEncoder | None = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        _choice("observation", self.kind, OBSERVATIONS)
        object.__setattr__(self, "n_states", _positive_int("n_states", self.n_states))
        if self.shape is not None:
            shape = tuple(self.shape)
            if len(shape) != 2:
                raise ValueError(f"shape must be (rows, cols), got {self.shape!r}")
            rows, cols = (_positive_int("shape entry", v) for v in shape)
            if rows * cols != self.n_states:
                raise ValueError(f"shape {shape} has {rows * cols} cells, not n_states={self.n_states}")
            object.__setattr__(self, "shape", (rows, cols))
        elif self.kind == "rowcol":
            raise ValueError("observation 'rowcol' needs a grid: shape=(rows, cols) (the arena has no rows/cols)")
        if self.time_bound is not None:
            object.__setattr__(self, "time_bound", _positive_int("time_bound (the arena's max_steps)", self.time_bound))
        # The index kind is the integer itself; the Box kinds are StateEncoder's vectors.
        vector = (
            None
            if self.kind == "index"
            else StateEncoder(self.n_states, self.kind, shape=self.shape if self.kind == "rowcol" else None)
        )
        object.__setattr__(self, "_vector", vector)

    @property
    def space(self) -> spaces.Space:
        """The observation space of this encoding."""
        if self._vector is None:
            if self.time_bound is None:
                return spaces.Discrete(self.n_states)
            return spaces.MultiDiscrete([self.n_states, self.time_bound + 1])
        width = self._vector.size + (self.time_bound is not None)
        return spaces.Box(0.0, 1.0, shape=(width,), dtype=np.float32)

    def encode(self, state: int, t: int = 0) -> Any:
        """The observation of one state at time ``t`` (a fresh object, safe to keep)."""
        vector, bound = self._vector, self.time_bound
        if vector is None:
            if bound is None:
                return np.int64(state)
            return np.array([state, min(t, bound)], dtype=np.int64)
        if bound is None:
            out = np.empty(vector.size, dtype=np.float32)
            vector.write(state, out)
            return out
        out = np.empty(vector.size + 1, dtype=np.float32)
        vector.write(state, out[:-1])
        out[-1] = min(t, bound) / bound
        return out

    def encode_batch(self, states: Any, t: int = 0) -> np.ndarray:
        """Observations of many states at one time ``t``: shape (n,) for ``"index"`` alone, else (n, d)."""
        idx = np.atleast_1d(np.asarray(states))
        if idx.ndim != 1 or not np.issubdtype(idx.dtype, np.integer):
            raise ValueError(f"states must be a 1-d array of state indices, got {states!r}")
        if idx.size and (idx.min() < 0 or idx.max() >= self.n_states):
            raise ValueError(f"states must lie in 0..{self.n_states - 1}, got {states!r}")
        idx = idx.astype(np.int64)
        if self._vector is None:
            if self.time_bound is None:
                return idx
            return np.stack([idx, np.full_like(idx, min(int(t), self.time_bound))], axis=1)
        rows = self._vector.encode_batch(idx)
        if self.time_bound is None:
            return rows
        column = np.full((len(idx), 1), min(int(t), self.time_bound) / self.time_bound, dtype=np.float32)
        return np.concatenate([rows, column], axis=1)

    def to_dict(self) -> dict[str, Any]:
        """Plain values (JSON) that :meth:`from_dict` turns back into this encoding."""
        return {
            "kind": self.kind,
            "n_states": self.n_states,
            "shape": None if self.shape is None else list(self.shape),
            "time_bound": self.time_bound,
        }

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> "Encoding":
        known = {"kind", "n_states", "shape", "time_bound"}
        if not isinstance(values, Mapping) or set(values) - known or "kind" not in values or "n_states" not in values:
            raise ValueError(f"an encoding is a mapping with keys {sorted(known)}, got {values!r}")
        shape = values.get("shape")
        return cls(
            values["kind"], values["n_states"], None if shape is None else tuple(shape), values.get("time_bound")
        )

    @classmethod
    def for_arena(cls, arena: Any, kind: str = "index", *, time: bool = False) -> "Encoding":
        """The encoding ``kind`` sized for ``arena`` (its grid shape and ``max_steps`` where it has them)."""
        base = getattr(arena, "unwrapped", arena)
        n_states = int(arena.observation_space.n)
        shape = (int(base.rows), int(base.cols)) if hasattr(base, "rows") and hasattr(base, "cols") else None
        if kind == "rowcol" and shape is None:
            raise ValueError(f"observation 'rowcol' needs a grid arena with rows and cols, got {base!r}")
        time = boolean(time, "time")
        bound = None
        if time:
            max_steps = getattr(base, "max_steps", None)
            if not max_steps:
                raise ValueError(f"time=True scales t by the arena's max_steps, and {base!r} has none")
            bound = int(max_steps)
        return cls(kind, n_states, shape if kind == "rowcol" else None, bound)
