"""The seats of a shield game of k learners, and the value that marks a learner that has left.

For k = 1 the seats are the two-player game's ``learner`` and ``shield``
(:data:`shieldgame.protocol.LEARNER`, :data:`~shieldgame.protocol.SHIELD`);
for k > 1 they are numbered, ``learner_0 .. learner_{k-1}`` and
``shield_0 .. shield_{k-1}``.
"""

from __future__ import annotations

from shieldgame.protocol import LEARNER, SHIELD

__all__ = ["DEPARTED", "learner_seats", "shield_seats"]

#: A learner that has left the world (goal or collision), in joint states and answer vectors; also "no
#: proposal or answer yet" in a cycle's proposals and answers.
DEPARTED = -1


def learner_seats(k: int) -> list[str]:
    """The learner seats of a k-learner game (``learner`` alone for k = 1)."""
    return [LEARNER] if k == 1 else [f"{LEARNER}_{i}" for i in range(k)]


def shield_seats(k: int) -> list[str]:
    """The shield seats of a k-learner game (``shield`` alone for k = 1)."""
    return [SHIELD] if k == 1 else [f"{SHIELD}_{i}" for i in range(k)]
