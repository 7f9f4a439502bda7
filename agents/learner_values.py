"""The learner as the predictive shield reads it: untrusted input, checked where it is read.

A learner hands the shield its values (``q_values``, or ``q_table`` read in
place when ``q_values`` is the table's own) and its sample model's arrays.
Rows of the wrong shape are refused by name; NaN, inf or huge values are
accepted (a_safe makes any choice safe); a model whose arrays are replaced
in the middle of a decision is refused. :func:`one_call_arrays` says which
arrays the shield's one compiled call may read in place.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np

from shieldgame.kernel_args import ModelArrays, kernel_array, model_arrays

__all__: list[str] = []  # internal to shieldgame.agents.predictive

#: numpy's own dtype objects: the one compiled call's arrays are recognised by them, by identity
FLOAT64, INT64, BOOL = np.dtype(np.float64), np.dtype(np.int64), np.dtype(np.bool_)


def learner_row(learner: Any, state: int, n_actions: int) -> np.ndarray:
    """``learner.q_values(state)``, refused by name unless its shape is (n_actions,)."""
    row = np.asarray(learner.q_values(state))
    if row.shape != (n_actions,):
        raise ValueError(
            f"{type(learner).__name__}.q_values({state}) returned shape {row.shape}, expected ({n_actions},)"
        )
    return row


def learner_rows(learner: Any, n_actions: int, states: np.ndarray) -> np.ndarray:
    """A float64 copy of ``learner.q_values(states)``, refused by name unless its shape is (len(states), n_actions)."""
    if len(states) == 0:
        return np.empty((0, n_actions), dtype=np.float64)
    rows = np.array(learner.q_values(np.asarray(states, dtype=np.int64)), dtype=np.float64, copy=True)
    if rows.shape != (len(states), n_actions):
        raise ValueError(
            f"{type(learner).__name__}.q_values(<{len(states)} states>) returned shape {rows.shape}, "
            f"expected ({len(states)}, {n_actions})"
        )
    return rows


def values_are_the_table(learner: Any) -> bool:
    """Whether ``q_values`` is the one written beside ``q_table``, so the protocol's promise holds.

    The class that defines both promises that ``q_values(s)`` is row ``s`` of
    the table, and the shield then reads the table in place. A subclass or an
    instance that replaces ``q_values`` may compute something else, or do
    something whenever it is asked; the shield then asks it, as it asks a
    learner without a table.
    """
    if "q_values" in getattr(learner, "__dict__", ()):
        return False
    cls = type(learner)
    return _defined_by(cls, "q_values") is _defined_by(cls, "q_table")


@functools.lru_cache(maxsize=256)
def _defined_by(cls: type, name: str) -> type | None:
    """The class of ``cls``'s method resolution order whose body defines ``name``."""
    return next((klass for klass in cls.__mro__ if name in vars(klass)), None)


def same_model(learner: Any, arrays: ModelArrays) -> None:
    """Refuse a learner whose sample model arrays were replaced while the shield read its Q-values.

    The planning loop reads ``arrays`` (what the window was built from, and
    checked again right before the loop) either way; a learner that swaps
    its model in the middle of a decision is broken, and is told so.
    """
    model = learner.model
    for name, before in zip(ModelArrays._fields, arrays):
        if getattr(model, name, None) is not before:
            raise ValueError(
                f"{type(learner).__name__}.model.{name} was replaced during the planning phase "
                f"(while the shield read q_values); a learner's sample model must not change within a decision"
            )


class OneCallArrays:
    """The arrays last checked for the one compiled call, recognised by identity at each decision."""

    __slots__ = (
        "values",
        "next_state",
        "reward",
        "terminal",
        "successors",
        "controller",
        "safe_actions",
        "layer_of",
        "learner_type",
        "model",
    )

    def __init__(
        self,
        values: np.ndarray,
        next_state: np.ndarray,
        reward: np.ndarray,
        terminal: np.ndarray,
        successors: np.ndarray,
        controller: Any,
        safe_actions: np.ndarray,
        layer_of: np.ndarray,
        learner_type: type,
    ) -> None:
        self.values, self.next_state, self.reward, self.terminal = values, next_state, reward, terminal
        self.successors, self.controller, self.learner_type = successors, controller, learner_type
        self.safe_actions, self.layer_of = safe_actions, layer_of
        self.model = (next_state, reward, terminal)  # as one_call_decision takes them


def one_call_arrays(
    learner: Any, controller: Any, values: Any, nxt: Any, reward: Any, terminal: Any, successors: Any
) -> OneCallArrays | None:
    """The arrays for the one compiled call, checked (shape, dtype, layout), or None if it cannot take them.

    ``values`` is the learner's ``q_table``, read in place only where
    ``q_values`` is the table's own; ``nxt``, ``reward``, ``terminal`` its
    model's arrays, ``successors`` the controller's F. The controller's a_safe
    layers must be a fixed stack (an action-index fallback).
    """
    shape = (controller.n_states, controller.n_actions)
    if not (
        isinstance(values, np.ndarray)
        and values.dtype is FLOAT64
        and values.shape == shape
        and values.flags.c_contiguous
        and values.flags.aligned
        and values_are_the_table(learner)
    ):
        return None
    try:
        model_arrays(ModelArrays(nxt, reward, terminal), *shape)
        kernel_array(successors, "controller.model.successors", (*shape, successors.shape[-1]), np.int64)
    except (ValueError, AttributeError, IndexError):
        return None
    if not (nxt.dtype is INT64 and reward.dtype is FLOAT64 and terminal.dtype is BOOL):
        return None  # equal dtypes that are not numpy's own objects: the per-decision recheck would always miss
    tables = controller.verification_tables()
    if tables.safe_actions is None:
        return None
    return OneCallArrays(
        values, nxt, reward, terminal, successors, controller, tables.safe_actions, tables.layer_of, type(learner)
    )
