"""The safety-relevant model Σ = (S, U_A, F) of the paper (Definition 2).

F is stored as a padded successor table ``successors[s, a, :]`` (-1 where
there is no further successor), so set-valued transitions (slippery worlds)
and deterministic ones share one vectorised code path: nothing here assumes a
single successor.
"""

from __future__ import annotations

import numpy as np

from shieldgame.arenas.base import MAX_HORIZON, SafetyRelevant


class SafetyModel:
    """Transition relation F over ``n_states`` states and ``n_actions`` inputs.

    Args:
        successors: int array (S, A, B); entry ``[s, a, k]`` is the k-th possible
            successor of (s, a) or -1. A row of only -1 means ``a`` is not enabled.
        hazard_transitions: optional bool (S, A), actions unsafe in themselves
            (a transition hazard such as a cliff fall), whatever they lead to.
    """

    def __init__(self, successors: np.ndarray, hazard_transitions: np.ndarray | None = None) -> None:
        succ = np.asarray(successors)
        if succ.ndim == 2:
            succ = succ[:, :, None]
        if succ.ndim != 3 or succ.shape[0] == 0 or succ.shape[1] == 0 or succ.shape[2] == 0:
            raise ValueError(f"successors must have shape (S, A, B) with positive sizes, got {np.shape(successors)}")
        if not np.issubdtype(succ.dtype, np.integer):
            raise ValueError(f"successors must be integers, got dtype {succ.dtype}")
        n_states = succ.shape[0]
        if succ.min() < -1 or succ.max() >= n_states:
            raise ValueError(f"successor entries must be -1 or a state in 0..{n_states - 1}")
        self.successors = succ.astype(np.int64)
        self.successors.setflags(write=False)
        self.n_states, self.n_actions, self.branching = self.successors.shape
        if hazard_transitions is None:
            hazard_transitions = np.zeros((self.n_states, self.n_actions), dtype=bool)
        hazard_transitions = np.asarray(hazard_transitions, dtype=bool)
        if hazard_transitions.shape != (self.n_states, self.n_actions):
            raise ValueError(
                f"hazard_transitions must have shape ({self.n_states}, {self.n_actions}), got {hazard_transitions.shape}"
            )
        self.hazard_transitions = hazard_transitions.copy()
        self.hazard_transitions.setflags(write=False)
        self.enabled_table = (self.successors >= 0).any(axis=2)
        self.enabled_table.setflags(write=False)

    @classmethod
    def from_arena(cls, arena: SafetyRelevant) -> "SafetyModel":
        """Σ of an arena that follows :class:`~shieldgame.arenas.SafetyRelevant`."""
        arena = getattr(arena, "unwrapped", arena)
        if not callable(getattr(arena, "successors", None)) or not callable(getattr(arena, "hazard_transitions", None)):
            raise TypeError(
                f"{type(arena).__name__} is not a SafetyRelevant arena (it needs successors() and hazard_transitions()); "
                "pass the safety controller explicitly for other environments"
            )
        return cls(arena.successors(), arena.hazard_transitions())

    # -- the paper's operators ---------------------------------------------
    def F(self, state: int, action: int) -> np.ndarray:
        """F(s, a): the sorted array of possible successors (empty if not enabled)."""
        self._check_state(state)
        self._check_action(action)
        row = self.successors[state, action]
        return np.unique(row[row >= 0])

    def enabled(self, state: int) -> np.ndarray:
        """Enab_F(s) as a boolean mask over the actions."""
        self._check_state(state)
        return self.enabled_table[state].copy()

    def post(self, states: np.ndarray, actions: np.ndarray | None = None) -> np.ndarray:
        """One-step image: all successors of ``states`` (bool mask (S,)) under ``actions``.

        ``actions`` is a bool (S, A) mask of the inputs allowed in each state
        (default: every input), so the same operator serves Reach_F and the
        image under a policy's enabled actions Enab_π.
        """
        states = self._state_mask(states)
        idx = np.flatnonzero(states)
        rows = self.successors[idx]
        if actions is not None:
            actions = np.asarray(actions, dtype=bool)
            if actions.shape != (self.n_states, self.n_actions):
                raise ValueError(
                    f"actions must be a bool mask of shape ({self.n_states}, {self.n_actions}), got {actions.shape}"
                )
            rows = rows[actions[idx]]
        out = np.zeros(self.n_states, dtype=bool)
        flat = rows.ravel()
        out[flat[flat >= 0]] = True
        return out

    def reach(self, state: int, steps: int) -> np.ndarray:
        """Reach_F(s, N): the states reachable in exactly N steps (bool mask)."""
        self._check_horizon(steps)
        self._check_state(state)
        # The frontier is an index array: the cost is that of the states
        # visited, plus one mask for the answer.
        current = np.array([state], dtype=np.int64)
        for _ in range(steps):
            nxt = self.successors[current].ravel()
            current = np.unique(nxt[nxt >= 0])
        out = np.zeros(self.n_states, dtype=bool)
        out[current] = True
        return out

    def reach_bar(self, state: int, steps: int) -> np.ndarray:
        """Reach-bar_F(s, N): all states within N steps, ``s`` itself included."""
        self._check_horizon(steps)
        seen = self._single(state)
        frontier = np.array([state], dtype=np.int64)
        for _ in range(steps):  # breadth-first over successor indices
            nxt = self.successors[frontier].ravel()
            nxt = np.unique(nxt[nxt >= 0])
            frontier = nxt[~seen[nxt]]
            if frontier.size == 0:
                break
            seen[frontier] = True
        return seen

    def successors_within(self, target: np.ndarray) -> np.ndarray:
        """Bool (S, A): enabled, not a hazard transition, and every successor in ``target``.

        This is the one-step controllable predecessor used by the controller
        synthesis and by a_safe: F(s, a) ⊆ target.
        """
        target = self._state_mask(target)
        padded = np.append(target, True)  # index -1 (no successor) counts as inside
        return padded[self.successors].all(axis=2) & self.enabled_table & ~self.hazard_transitions

    # -- validation helpers --------------------------------------------------
    def _single(self, state: int) -> np.ndarray:
        self._check_state(state)
        mask = np.zeros(self.n_states, dtype=bool)
        mask[state] = True
        return mask

    def _state_mask(self, states: np.ndarray) -> np.ndarray:
        states = np.asarray(states)
        if states.shape != (self.n_states,) or states.dtype != bool:
            raise ValueError(
                f"expected a boolean state mask of shape ({self.n_states},), got {states.dtype} {states.shape}"
            )
        return states

    def _check_state(self, state: int) -> None:
        if not (isinstance(state, (int, np.integer)) and 0 <= state < self.n_states):
            raise ValueError(f"state {state!r} is not a state index in 0..{self.n_states - 1}")

    def _check_action(self, action: int) -> None:
        if not (isinstance(action, (int, np.integer)) and 0 <= action < self.n_actions):
            raise ValueError(f"action {action!r} is not an action index in 0..{self.n_actions - 1}")

    @staticmethod
    def _check_horizon(steps: int, maximum: int = MAX_HORIZON + 1) -> None:
        """Refuse a step count that is not an integer in 0..``maximum`` (a planning window looks one step past N)."""
        if not isinstance(steps, (int, np.integer)) or steps < 0:
            raise ValueError(f"horizon must be a non-negative integer, got {steps!r}")
        if steps > maximum:
            raise ValueError(f"horizon must be <= {maximum} (MAX_HORIZON of shieldgame.arenas.base), got {steps!r}")
