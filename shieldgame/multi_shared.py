"""The k-learner game's shared observation: one ``Box`` for every seat.

Multi-agent libraries that build their networks from one interface
(Tianshou's ``PettingZooEnv``, SuperSuit's padding and ``Box`` wrappers,
PettingZoo's ``bombardment_test``) need every seat to have the same
observation space. ``raw_multi_env(..., shared_observation=True)`` gives each
seat this vector (float32), the two-player game's shared observation
(:mod:`shieldgame.game`) extended to k learners:

| part        | length       | value                                                                 |
|-------------|--------------|-----------------------------------------------------------------------|
| seat        | 2k (k > 1)   | one-hot of the observing seat: ``learner_0 .. learner_{k-1}``, then ``shield_0 ..`` |
| joint state | k (E + 1) (k > 1), E (k = 1) | per learner its cell's encoding (E values, ``encoding=``), then 1 while it is in the world (k > 1; all zeros once it has left) |
| proposals   | k A          | one-hot of each learner's proposal, shown on the shields' turns (when every learner has proposed); zeros before |
| answers     | k A (k > 1)  | one-hot of each answer given so far this cycle                        |
| clock       | 1            | ``min(t / max_steps, 1)`` (the controller's horizon for a world without ``max_steps``) |

For k = 1 it is exactly the two-player game's vector (state, proposal on the
shield's turn, clock).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium import spaces

from shieldgame.arenas.base import boolean
from shieldgame.encoding import StateEncoder
from shieldgame.seats import DEPARTED

__all__ = ["SharedObservation", "check_shared_options"]

#: Where ``shared_observation=True`` puts each seat's action mask (the two-player game's ``MASK_PLACES``).
MASK_PLACES: tuple[str, ...] = ("observation", "info")


def check_shared_options(shared_observation: Any, encoding: Any, mask_in: Any) -> bool:
    """``shared_observation`` as a bool; ``encoding`` and ``mask_in`` only with it, ``mask_in`` one of MASK_PLACES."""
    shared = boolean(shared_observation, "shared_observation")
    if mask_in not in MASK_PLACES:
        raise ValueError(f"mask_in must be one of {list(MASK_PLACES)}, got {mask_in!r}")
    if not shared and (mask_in != "observation" or encoding != "onehot"):
        raise ValueError("encoding and mask_in apply to shared_observation=True only")
    return shared


class SharedObservation:
    """The shared vector of a k-learner game (see the module docstring) and its ``Box``.

    Args:
        world: the joint world (``learner_arena(0)`` gives the encoder's grid).
        n_actions: A.
        time_scale: the clock's divisor (the world's ``max_steps``, else the controller's horizon).
        encoding: one of :data:`shieldgame.encoding.ENCODINGS`.
        mask_in: ``"observation"`` (``{"observation": Box, "action_mask"}``) or ``"info"`` (the ``Box`` itself).
    """

    def __init__(self, world: Any, n_actions: int, time_scale: float, encoding: str, mask_in: str) -> None:
        k = int(world.n_learners)
        self.k, self.n_actions, self.mask_in = k, int(n_actions), mask_in
        self.encoder = StateEncoder.for_arena(world.learner_arena(0), encoding)
        self.time_scale = float(max(time_scale, 1.0))
        size = self.encoder.size
        self._cell_width = size + (k > 1)  # the presence bit for k > 1
        self._seat_at = 0
        self._joint_at = 2 * k if k > 1 else 0
        self._proposals_at = self._joint_at + k * self._cell_width
        self._answers_at = self._proposals_at + k * self.n_actions
        self.size = self._answers_at + (k * self.n_actions if k > 1 else 0) + 1
        low = np.zeros(self.size, dtype=np.float32)
        high = np.ones(self.size, dtype=np.float32)
        for i in range(k):
            at = self._joint_at + i * self._cell_width
            low[at : at + size], high[at : at + size] = self.encoder.low, self.encoder.high
        box = spaces.Box(low, high, dtype=np.float32)
        mask_space = spaces.Box(0, 1, shape=(self.n_actions,), dtype=np.int8)
        #: every seat's observation space
        self.space: spaces.Space = (
            box if mask_in == "info" else spaces.Dict({"observation": box, "action_mask": mask_space})
        )

    def vector(
        self, seat: int, cells: Sequence[int], proposals: Sequence[int] | None, answers: Sequence[int], t: int
    ) -> np.ndarray:
        """The vector seen by seat number ``seat`` (learners 0..k-1, shields k..2k-1).

        ``cells``: every learner's cell (DEPARTED: left); ``proposals``: the
        cycle's proposals when they are shown (the shields' turns), else None;
        ``answers``: the answers so far (DEPARTED: none).
        """
        k, width, n_actions = self.k, self._cell_width, self.n_actions
        out = np.zeros(self.size, dtype=np.float32)
        size = self.encoder.size
        if k > 1:
            out[self._seat_at + seat] = 1.0
        for i, cell in enumerate(cells):
            if cell != DEPARTED:
                at = self._joint_at + i * width
                self.encoder.write(cell, out[at : at + size])
                if k > 1:
                    out[at + size] = 1.0
        for i, a in enumerate(proposals or ()):
            if a != DEPARTED:
                out[self._proposals_at + i * n_actions + a] = 1.0
        if k > 1:
            for i, a in enumerate(answers):
                if a != DEPARTED:
                    out[self._answers_at + i * n_actions + a] = 1.0
        out[-1] = min(t / self.time_scale, 1.0)
        return out

    def observation(self, vector: np.ndarray, mask: np.ndarray) -> Any:
        """The seat's observation: the vector, with its action mask unless the mask goes into the info."""
        return vector if self.mask_in == "info" else {"observation": vector, "action_mask": mask}
