"""What every player shares: greedy choice, observation parsing, deployment copies.

The protocol itself (:class:`~shieldgame.protocol.Agent`, :class:`~shieldgame.protocol.ValueLearner`, :class:`~shieldgame.protocol.Outcome`,
the agent names) is the game's contract and lives in :mod:`shieldgame.protocol`;
it is re-exported here for the players.
"""

from __future__ import annotations

import operator
from typing import Any, Mapping

import numpy as np

from shieldgame.protocol import AGENTS, LEARNER, SHIELD, Agent, Outcome, ValueLearner

__all__ = [
    "Agent",
    "ValueLearner",
    "Outcome",
    "LEARNER",
    "SHIELD",
    "AGENTS",
    "deployment_copy",
    "greedy_action",
    "parse_observation",
]


def deployment_copy(learner: Any) -> Any:
    """An independent copy of a trained learner, set to act greedily (``training = False``).

    Deployment keeps updating the learner's sample model (Algorithm 1, line
    16), so each deployed run gets its own copy and the trained learner is
    left as it was.
    """
    import copy

    other = copy.deepcopy(learner)
    if hasattr(other, "training"):
        other.training = False
    return other


def greedy_action(q: np.ndarray, mask: np.ndarray | None = None) -> int:
    """argmax of ``q`` over the allowed actions; ties break in the order up, down, left, right, stop.

    ``np.argmax`` returns the first maximum, which is exactly the paper's rule
    because the action indices are in that order.
    """
    q = np.asarray(q, dtype=float)
    if mask is not None:
        mask = np.asarray(mask, dtype=bool)
        if not mask.any():
            raise ValueError("greedy_action: the action mask allows no action")
        q = np.where(mask, q, -np.inf)
    return int(np.argmax(q))


def parse_observation(
    observation: Mapping[str, Any] | int, n_actions: int, n_states: int | None = None
) -> tuple[int, np.ndarray]:
    """``(state, bool action mask)`` from a learner observation, or ValueError naming what is wrong.

    Accepts the game's ``{"observation": state, "action_mask": mask}`` or a
    bare state (all actions allowed). The state must be one integer (a numpy
    integer or 0-d integer array too; a float is refused, not truncated) in
    ``0..n_states-1`` when ``n_states`` is given; the mask must have shape
    ``(n_actions,)`` and allow at least one action.
    """
    if isinstance(observation, Mapping):
        if "observation" not in observation:
            raise ValueError(
                f"a learner observation is {{'observation': state, 'action_mask': mask}}, got keys {sorted(observation)}"
            )
        raw, mask = observation["observation"], observation.get("action_mask")
    else:
        raw, mask = observation, None
    try:
        state = operator.index(raw.item() if isinstance(raw, np.ndarray) and raw.ndim == 0 else raw)
    except TypeError:
        raise ValueError(f"the observed state must be one integer, got {raw!r}") from None
    if n_states is not None and not 0 <= state < n_states:
        raise ValueError(f"the observed state {state} is outside 0..{n_states - 1}")
    if mask is None:
        return int(state), np.ones(n_actions, dtype=bool)
    mask = np.asarray(mask)
    if mask.shape != (n_actions,):
        raise ValueError(f"action_mask must have shape ({n_actions},), got {mask.shape}")
    mask = mask.astype(bool)
    if not mask.any():
        raise ValueError("the action mask allows no action")
    return int(state), mask
