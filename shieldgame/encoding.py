"""State encodings a deep learner can read: a discrete arena state as a float vector.

Arenas number their states ``0..S-1``; a neural network learns far better from
a one-hot vector or from normalised coordinates than from the bare index.
:class:`StateEncoder` turns a state index into one of these vectors, writing
into a caller's buffer so a game can fill its observation without allocating:

| ``kind``    | size | values                                                   | arenas          |
|-------------|------|----------------------------------------------------------|-----------------|
| ``"onehot"`` | S  | 1 at the state's index, 0 elsewhere                      | every arena     |
| ``"index"``   | 1  | the state index as a float, in ``[0, S-1]``              | every arena     |
| ``"rowcol"``  | 2  | (row / (rows-1), col / (cols-1)), each in ``[0, 1]``     | grids (``rows``, ``cols``) |

``"rowcol"`` needs an arena whose states are the cells of a grid in row-major
order and that says its shape (``rows`` and ``cols``, as grid arenas do); a
heading-based world (MiniGrid: cell and direction) is not such an arena.
The kind names are those of :class:`shieldgame.shielded_env.ShieldedEnv`'s
``observation``; the one-hot vector is written per state, never tabulated,
so a world of any size can be encoded.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["ENCODINGS", "StateEncoder"]

#: the encodings :class:`StateEncoder` knows
ENCODINGS: tuple[str, ...] = ("onehot", "index", "rowcol")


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
            self._scale = np.array([1.0 / max(rows - 1, 1), 1.0 / max(cols - 1, 1)], dtype=np.float32)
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
        """Write the encoding of ``state`` into ``out`` (a float32 view of length ``size``)."""
        if self.kind == "onehot":
            out[:] = 0.0
            out[state] = 1.0
        elif self.kind == "index":
            out[0] = state
        else:
            row, col = divmod(state, self._cols)
            out[0] = row * self._scale[0]
            out[1] = col * self._scale[1]

    def __call__(self, state: int) -> np.ndarray:
        """The encoding of ``state`` as a new float32 array."""
        if isinstance(state, (bool, np.bool_)) or not isinstance(state, (int, np.integer)) or not 0 <= state < self.n_states:
            raise ValueError(f"state must be an integer in 0..{self.n_states - 1}, got {state!r}")
        out = np.empty(self.size, dtype=np.float32)
        self.write(int(state), out)
        return out

    def __repr__(self) -> str:
        return f"StateEncoder(n_states={self.n_states}, kind={self.kind!r}, size={self.size})"
