"""Players that do not learn: a random walker, an adversary and a person at a keyboard.

They follow the same protocol as the learners (:class:`shieldgame.Agent`), so
the game can test a shield against them: the random walker explores, the
adversary proposes the most dangerous enabled action every step (a shield
must never let it collide), and the keyboard agent lets a person play.
"""

from __future__ import annotations

import sys
from collections import deque
from typing import Any, Mapping, TextIO

import numpy as np

from shieldgame.agents.base import parse_observation
from shieldgame.arenas.base import ACTION_NAMES, DOWN, LEFT, RIGHT, STOP, UP

__all__ = ["RandomAgent", "AdversarialAgent", "KeyboardAgent", "KeyboardQuit", "KEY_ACTIONS", "KEY_LEGEND"]


def _state_and_mask(
    observation: Mapping[str, Any] | int, n_actions: int, n_states: int | None = None
) -> tuple[int, np.ndarray]:
    """(state, bool mask) from a PettingZoo-style observation dict or a bare state (validated)."""
    return parse_observation(observation, n_actions, n_states)


class RandomAgent:
    """Proposes a uniformly random enabled action (seeded)."""

    def __init__(self, n_actions: int = 5, *, seed: int | None = None) -> None:
        if n_actions < 1:
            raise ValueError(f"n_actions must be >= 1, got {n_actions}")
        self.n_actions = int(n_actions)
        self.rng = np.random.default_rng(seed)

    def reset(self, *, seed: int | None = None) -> None:
        if seed is not None:
            self.rng = np.random.default_rng(seed)

    def act(self, observation: Mapping[str, Any] | int) -> int:
        _, mask = _state_and_mask(observation, self.n_actions)
        return int(self.rng.choice(np.flatnonzero(mask)))

    def observe(self, outcome: Any) -> None:
        """A random walker learns nothing."""


class AdversarialAgent:
    """Always proposes the most dangerous enabled action.

    "Dangerous" is the distance (in steps) from the action's successor to the
    nearest hazard: an action into a hazard (distance 0) first, then one that
    moves closest to one. Ties break in the order up, down, left, right, stop,
    so the agent is deterministic.

    Args:
      next_state: int (S, A) successor table, or (S, A, B) padded with -1 for
        several possible successors (the arena's ``successors()``); for an
        action with several successors the nearest one to a hazard counts.
      hazards: bool (S,) hazard mask, or (T+1, S) schedule whose row
        ``min(t, T)`` is the mask at time ``t`` (a closed gate is a hazard).

    The agent counts time itself (``reset`` -> 0, each ``observe`` +1) unless
    the observation carries a ``"t"`` entry. Use :meth:`from_arena` to build it
    from a GridArena.
    """

    def __init__(self, next_state: np.ndarray, hazards: np.ndarray) -> None:
        succ = np.asarray(next_state, dtype=np.int64)
        if succ.ndim == 2:
            succ = succ[:, :, None]
        if succ.ndim != 3:
            raise ValueError(f"next_state must be (S, A) or (S, A, B), got shape {np.shape(next_state)}")
        n_states = succ.shape[0]
        schedule = np.asarray(hazards, dtype=bool)
        if schedule.ndim == 1:
            schedule = schedule[None, :]
        if schedule.ndim != 2 or schedule.shape[1] != n_states:
            raise ValueError(f"hazards must be bool ({n_states},) or (T+1, {n_states}), got {np.shape(hazards)}")
        if succ.max(initial=-1) >= n_states:
            raise ValueError("next_state entries must be -1 or a valid state index")
        self.successors = succ
        self.schedule = schedule
        self.n_states, self.n_actions = succ.shape[0], succ.shape[1]
        # One distance table per schedule row: dist[row, s] = steps from s to the
        # nearest hazard of that row (n_states + 1 if none can be reached).
        self.distance = np.stack([self._distance_to(row) for row in schedule])
        self.t = 0

    @classmethod
    def from_arena(cls, arena: Any) -> "AdversarialAgent":
        """Build from an arena's ``successors()`` and hazard schedule."""
        base = getattr(arena, "unwrapped", arena)
        horizon = int(base.hazards_constant_from)
        schedule = np.stack([np.asarray(base.hazards(t), dtype=bool) for t in range(horizon + 1)])
        return cls(np.asarray(base.successors()), schedule)

    def _distance_to(self, hazard: np.ndarray) -> np.ndarray:
        """Breadth-first search backwards from the hazard cells."""
        far = self.n_states + 1
        dist = np.full(self.n_states, far, dtype=np.int64)
        predecessors: list[list[int]] = [[] for _ in range(self.n_states)]
        for s, a, b in zip(*np.nonzero(self.successors >= 0)):
            predecessors[self.successors[s, a, b]].append(int(s))
        queue = deque(int(s) for s in np.flatnonzero(hazard))
        dist[list(queue)] = 0
        while queue:
            s = queue.popleft()
            for p in predecessors[s]:
                if dist[p] == far:
                    dist[p] = dist[s] + 1
                    queue.append(p)
        return dist

    def danger(self, state: int, t: int) -> np.ndarray:
        """Per action: distance of its successor (arriving at t + 1) to the nearest hazard; lower is worse."""
        dist = self.distance[min(t + 1, len(self.distance) - 1)]
        succ = self.successors[state]
        scores = np.full(self.n_actions, np.iinfo(np.int64).max, dtype=np.int64)
        for a in range(self.n_actions):
            nxt = succ[a][succ[a] >= 0]
            if len(nxt):
                scores[a] = dist[nxt].min()
        return scores

    def reset(self, *, seed: int | None = None) -> None:
        self.t = 0

    def act(self, observation: Mapping[str, Any] | int) -> int:
        state, mask = _state_and_mask(observation, self.n_actions, self.n_states)
        t = int(observation.get("t", self.t)) if isinstance(observation, Mapping) else self.t
        scores = np.where(mask, self.danger(state, t), np.iinfo(np.int64).max)
        return int(np.argmin(scores))  # first minimum: up, down, left, right, stop

    def observe(self, outcome: Any) -> None:
        self.t += 1


#: Keys of the keyboard agent (WASD and space to wait).
KEY_ACTIONS: dict[str, int] = {"w": UP, "s": DOWN, "a": LEFT, "d": RIGHT, " ": STOP}
#: what the keys do, said once before the first prompt
KEY_LEGEND = (
    "keys: w up, a left, s down, d right, space stop, q quit (then Enter; several keys on one line are read in turn)"
)


class KeyboardQuit(KeyboardInterrupt):
    """The person pressed ``q``: a wish to stop, told apart from Ctrl-C (a plain ``KeyboardInterrupt``)."""


class KeyboardAgent:
    """A person choosing actions with w/a/s/d (up/left/down/right) and space (stop).

    Reads one character at a time from ``stream`` (default ``sys.stdin``;
    tests pass an ``io.StringIO``), skipping newlines and unknown keys.
    ``q`` quits (raises :class:`KeyboardQuit`, a ``KeyboardInterrupt``), an
    exhausted stream raises ``EOFError``. A key for an action the mask
    disables is refused with a message and the next key is read. Prompts go
    to ``prompt_stream`` (default: none), the first one after the key legend
    (:data:`KEY_LEGEND`).
    """

    def __init__(
        self, stream: TextIO | None = None, *, prompt_stream: TextIO | None = None, n_actions: int = 5
    ) -> None:
        self.stream = stream if stream is not None else sys.stdin
        self.prompt_stream = prompt_stream
        self.n_actions = int(n_actions)
        self.t = 0
        self._legend_said = False

    def reset(self, *, seed: int | None = None) -> None:
        self.t = 0

    def _say(self, text: str) -> None:
        if self.prompt_stream is not None:
            self.prompt_stream.write(text)
            self.prompt_stream.flush()

    def act(self, observation: Mapping[str, Any] | int) -> int:
        state, mask = _state_and_mask(observation, self.n_actions)
        allowed = "/".join(k if k != " " else "space" for k, a in KEY_ACTIONS.items() if mask[a])
        if not self._legend_said:
            self._say(KEY_LEGEND + "\n")
            self._legend_said = True
        self._say(f"t={self.t} state={state} [{allowed}, q quits]: ")
        while True:
            key = self.stream.read(1)
            if key == "":
                raise EOFError("keyboard input ended before an action was chosen")
            key = key.lower()
            if key == "q":
                raise KeyboardQuit("quit from the keyboard")
            if key not in KEY_ACTIONS:
                continue  # newlines and stray keys
            action = KEY_ACTIONS[key]
            if not mask[action]:
                self._say(f"\n'{ACTION_NAMES[action]}' is not enabled here, choose again: ")
                continue
            return action

    def observe(self, outcome: Any) -> None:
        self.t += 1
        self._say(f"-> {ACTION_NAMES[outcome.applied]} applied, reward {outcome.reward:g}\n")
