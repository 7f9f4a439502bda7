"""A learner over the world's states in a seat of a product arena: it sees, and learns, the world state only.

The shield of a product arena (:class:`shieldgame.product.ProductArena`)
observes the product state (world state and automaton state); a learner
such as the paper's Dyna-Q keeps its Q-table and sample model over the
world's states. :class:`WorldLearner` sits between them: it hands the
learner the world state of every observation and outcome, and shows the
shield the learner's values and model lifted to the product, so a predictive
shield verifies and plans over the product with the learner's own values:

* ``q_table[p] = learner.q_table[world_of[p]]`` (one array);
* the sample model's ``next_state[p, a]`` is the product successor of
  (p, a) whose world state is the one the learner recorded for
  (world_of[p], a), or -1 (unknown) where F has none such; reward and
  terminal flag are the learner's.

The lift is made once and kept in step: each read compares the learner's
arrays with what they held at the last lift (the same objects, shapes,
dtypes and bytes: a copy and a comparison, far cheaper than the lift and
its compiled call) and lifts again only where they differ, into the same
lifted arrays, so a shield that recognises them by identity keeps doing so.
A deployed learner whose table and model stand still costs a decision that
comparison only.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import numba
import numpy as np

from shieldgame.kernel_args import ModelArrays

_FLOAT64 = np.dtype(np.float64)
#: Stands for learner arrays that are not numpy arrays: no array is it, so they are lifted anew at every read.
_NONE = (object(), object(), object())


@numba.njit(cache=True)
def _lift_rows(values: np.ndarray, world_of: np.ndarray, out: np.ndarray) -> None:
    """``out[p] = values[world_of[p]]`` (the caller checked the shapes)."""
    for p in range(out.shape[0]):
        s = world_of[p]
        for a in range(out.shape[1]):
            out[p, a] = values[s, a]


__all__ = ["WorldLearner"]


def _held(array: np.ndarray) -> tuple[Any, ...]:
    """What ``array`` holds: its shape, dtype and bytes (bytes, so a NaN equals itself)."""
    return array.shape, array.dtype, array.tobytes()


def _arrays(*objects: Any) -> bool:
    """Whether every object is a numpy array (numpy's own type)."""
    return all(type(o) is np.ndarray for o in objects)


class WorldLearner:
    """``learner`` (over the world's states) playing in a seat of ``product`` (see the module docstring).

    Other attributes (``training``, ``config``, ``save``, ...) are the learner's own.
    """

    def __init__(self, learner: Any, product: Any) -> None:
        world_of = np.asarray(getattr(product, "world_of", None))
        if world_of.ndim != 1 or not callable(getattr(product, "successors", None)):
            raise TypeError(f"product must be a ProductArena, got {type(product).__name__}")
        for name in ("act", "observe", "reset"):
            if not callable(getattr(learner, name, None)):
                raise TypeError(f"learner must be a player with reset, act and observe, got {type(learner).__name__}")
        n_world = int(world_of.max()) + 1
        own = getattr(learner, "n_states", n_world)
        if own != n_world:
            raise ValueError(f"the learner has {own} states, the product's world {n_world}")
        object.__setattr__(self, "learner", learner)
        object.__setattr__(self, "product", product)
        object.__setattr__(self, "world_of", world_of)
        object.__setattr__(self, "n_states", int(world_of.shape[0]))
        object.__setattr__(self, "n_actions", int(product.n_actions))
        object.__setattr__(self, "_top", n_world - 1)
        object.__setattr__(self, "_lifted", None)
        object.__setattr__(self, "_q_seen", None)
        object.__setattr__(self, "_q_buffer", None)

    # -- the player protocol ------------------------------------------------
    def reset(self, *, seed: int | None = None) -> None:
        self.learner.reset(seed=seed)

    def act(self, observation: Mapping[str, Any] | int) -> int:
        """The learner's action for the world state of the observation."""
        if isinstance(observation, Mapping):
            seen = dict(observation)
            seen["observation"] = self._world(seen["observation"])
            return self.learner.act(seen)
        return self.learner.act(self._world(observation))

    def observe(self, outcome: Any) -> None:
        """The learner learns the outcome with world states in place of the product's."""
        self.learner.observe(
            dataclasses.replace(outcome, state=self._world(outcome.state), next_state=self._world(outcome.next_state))
        )

    # -- values and model, lifted to the product ---------------------------
    @property
    def q_table(self) -> np.ndarray | None:
        """The learner's Q-table lifted to the product's states, or None when it keeps none.

        One array, so a shield that recognises the table by identity keeps
        recognising it. It is refilled when the learner's table is not what
        it was at the last refill (another object, shape, dtype or byte), and
        so always equals ``learner.q_table[world_of]`` when read.
        """
        q = getattr(self.learner, "q_table", None)
        seen = self._q_seen  # (the learner's table, what it held) at the last refill
        if seen is not None and q is seen[0] and (q.shape, q.dtype, q.tobytes()) == seen[1]:
            return self._q_buffer  # the common case, at every decision: the table is unchanged
        if not isinstance(q, np.ndarray) or q.ndim != 2 or q.shape[0] <= self._top:
            return None
        buffer = self._q_buffer
        if buffer is None or buffer.shape != (self.n_states, q.shape[1]) or buffer.dtype != q.dtype:
            buffer = np.empty((self.n_states, q.shape[1]), dtype=q.dtype)
            object.__setattr__(self, "_q_buffer", buffer)
        if _arrays(q) and q.dtype == _FLOAT64 and q.flags.c_contiguous:
            _lift_rows(q, self.world_of, buffer)
        else:
            np.take(q, self.world_of, axis=0, out=buffer)
        object.__setattr__(self, "_q_seen", (q, _held(q)) if _arrays(q) else None)
        return buffer

    def q_values(self, states: int | np.ndarray) -> np.ndarray:
        """The learner's Q(world state of s, .)."""
        if np.ndim(states) == 0:
            return self.learner.q_values(self._world(states))
        return self.learner.q_values(self.world_of[np.asarray(states, dtype=np.int64)])

    @property
    def model(self) -> ModelArrays:
        """The learner's sample model lifted to the product: the same arrays, refilled when the learner's change."""
        inner = self.learner.model
        nxt, reward, terminal = inner.next_state, inner.reward, inner.terminal
        cached = self._lifted  # (the learner's arrays, what they held, the lifted arrays) at the last lift
        if (
            cached is not None
            and nxt is cached[0][0]
            and reward is cached[0][1]
            and terminal is cached[0][2]
            and (nxt.shape, nxt.dtype, nxt.tobytes(), reward.shape, reward.dtype, reward.tobytes())
            + (terminal.shape, terminal.dtype, terminal.tobytes())
            == cached[1]
        ):
            return cached[2]  # the common case, at every decision: the model is unchanged
        lifted = None if cached is None else cached[2]
        arrays = (np.asarray(nxt), np.asarray(reward), np.asarray(terminal))
        fresh = self._lift(*arrays)
        if lifted is not None and all(a.shape == b.shape and a.dtype == b.dtype for a, b in zip(fresh, lifted)):
            for old, new in zip(lifted, fresh):
                old[...] = new  # in place: the lifted arrays stay the same objects
            fresh = lifted
        if _arrays(nxt, reward, terminal):
            held = _held(nxt) + _held(reward) + _held(terminal)
            object.__setattr__(self, "_lifted", ((nxt, reward, terminal), held, fresh))
        else:  # not numpy's own arrays: lifted anew at every read
            object.__setattr__(self, "_lifted", (_NONE, (), fresh))
        return fresh

    def _lift(self, next_state: np.ndarray, reward: np.ndarray, terminal: np.ndarray) -> ModelArrays:
        succ = self.product.layers[-1].successors  # (N, A, B) product successors
        world_next = np.where(succ >= 0, self.world_of[np.maximum(succ, 0)], -2)
        recorded = next_state[self.world_of]  # (N, A): the world state the learner recorded, -1 unknown
        match = (world_next == recorded[:, :, None]) & (recorded[:, :, None] >= 0)
        first = np.argmax(match, axis=2)
        lifted = np.where(match.any(axis=2), np.take_along_axis(succ, first[:, :, None], axis=2)[:, :, 0], -1)
        return ModelArrays(
            np.ascontiguousarray(lifted, dtype=np.int64),
            np.ascontiguousarray(reward[self.world_of], dtype=np.float64),
            np.ascontiguousarray(terminal[self.world_of], dtype=bool),
        )

    def _world(self, state: Any) -> int:
        s = int(state.item() if isinstance(state, np.ndarray) else state)
        if not 0 <= s < self.n_states:
            raise ValueError(f"state {state!r} is not a product state in 0..{self.n_states - 1}")
        return int(self.world_of[s])

    # -- everything else is the learner's -------------------------------------
    def __getattr__(self, name: str) -> Any:
        learner = self.__dict__.get("learner")
        if learner is None or name.startswith("__"):
            raise AttributeError(name)
        return getattr(learner, name)

    def __setattr__(self, name: str, value: Any) -> None:
        setattr(self.learner, name, value)

    def __getstate__(self) -> dict[str, Any]:
        return dict(self.__dict__)

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)

    def __repr__(self) -> str:
        return f"WorldLearner({self.learner!r}, product states={self.n_states})"
