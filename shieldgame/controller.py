"""The maximal safety controller C_t, a_safe and the N-step verified-safe check.

Synthesis (Definition 3 of the paper, made maximal): dom(C_t) is the set of
states from which some sequence of inputs keeps every possible successor safe
forever. For t >= T (the specification's constant tail) that is the greatest
fixed point D = S_T ∩ Pre(D); before T it is D_t = S_t ∩ Pre(D_{t+1}), computed
backward. ``Pre(D)`` holds the states with an input all of whose successors
lie in D. ``C_t(s)`` is the set of such inputs for D = dom(C_{t+1}).
"""

from __future__ import annotations

from typing import Callable, Union

import numba
import numpy as np

from shieldgame.arenas.base import STOP, SafetyRelevant, fallback_action_of, time_step
from shieldgame.arenas.budget import check_time_tables
from shieldgame.arenas.fingerprint import safety_fingerprint
from shieldgame.model import SafetyModel
from shieldgame.spec import SafetySpec

Fallback = Union[int, None, Callable[[int, int, np.ndarray], int]]
Policy = Union[np.ndarray, Callable[[int], int]]


@numba.njit(cache=True)
def _first_argmax(values: np.ndarray, s: int) -> int:
    """``np.argmax(values[s])``: the first maximum (ties: up, down, left, right, stop), a NaN counting as the largest."""
    best = values[s, 0]
    if np.isnan(best):
        return 0
    arg = 0
    for c in range(1, values.shape[1]):
        v = values[s, c]
        if np.isnan(v):
            return c
        if v > best:
            best = v
            arg = c
    return arg


@numba.njit(cache=True)
def _verified_safe_greedy(
    successors: np.ndarray, allowed: np.ndarray, t: int, horizon: int, state: int, proposed: int, values: np.ndarray
) -> bool:
    """isVerifiedSafe of "``proposed`` at ``state``, argmax of ``values`` elsewhere" (see the method)."""
    last = allowed.shape[0] - 1
    branching = successors.shape[2]
    rows = np.empty(1, dtype=np.int64)
    rows[0] = state
    for i in range(t, t + horizon + 1):
        layer = min(i, last)
        nxt = np.empty(rows.shape[0] * branching, dtype=np.int64)
        m = 0
        for r in range(rows.shape[0]):
            s = rows[r]
            a = proposed if s == state else _first_argmax(values, s)
            if not allowed[layer, s, a]:
                return False
            for k in range(branching):
                s2 = successors[s, a, k]
                if s2 >= 0:
                    nxt[m] = s2
                    m += 1
        rows = np.unique(nxt[:m])
    return True


class PreconditionError(ValueError):
    """The safety guarantee's precondition does not hold (the state is outside dom(C_t))."""


def model_fingerprint(model: SafetyModel, spec: SafetySpec) -> str:
    """The fingerprint of (F, hazard schedule, transition hazards) of a model and specification.

    The same hash as :func:`shieldgame.arenas.fingerprint.arena_fingerprint`
    of an arena with that F, those hazards (the complements of S_t) and
    those transition hazards.
    """
    return safety_fingerprint(
        model.successors, (~spec.safe(t) for t in range(spec.constant_from + 1)), model.hazard_transitions,
        model.n_states, model.n_actions,
    )


class SafetyController:
    """The maximal safety controller of a model Σ and a specification S_t.

    Args:
        model: the safety-relevant model Σ.
        spec: the safety specification (safe sets S_t, constant from T on).
        fallback: the replacement for an unsafe proposal. An action index (the
            default ``None`` means stop, action 4, in worlds that have it, else
            the first action) is used where it is safe, otherwise the first safe
            action in the order up, down, left, right, stop. A callable
            ``fallback(state, t, allowed_mask) -> action`` must return an
            action in C_t(s); anything else raises.

    It implements :class:`shieldgame.Controller` with ``exact = True``: its
    action values are 1.0 on C_t(s) and 0.0 elsewhere.
    """

    #: An allowed action is surely safe (see :class:`shieldgame.Controller`).
    exact = True

    def __init__(self, model: SafetyModel, spec: SafetySpec, fallback: Fallback = None) -> None:
        if fallback is None:
            fallback = STOP if model.n_actions > STOP else 0
        if spec.n_states != model.n_states:
            raise ValueError(f"the specification has {spec.n_states} states, the model {model.n_states}")
        if isinstance(fallback, (int, np.integer)) and not 0 <= fallback < model.n_actions:
            raise ValueError(f"fallback action {fallback!r} is not an action index in 0..{model.n_actions - 1}")
        if not isinstance(fallback, (int, np.integer)) and not callable(fallback):
            raise ValueError(f"fallback must be an action index or a callable, got {fallback!r}")
        self.model = model
        self.spec = spec
        self.fallback = fallback
        self.n_states = model.n_states
        self.n_actions = model.n_actions
        self.horizon = spec.constant_from
        self.fixed_point_iterations = 0
        check_time_tables("the safety controller's tables", self.horizon, self.n_states, self.n_actions)
        self._domains, self._allowed = self._synthesize()
        self._safe_actions: dict[int, np.ndarray] = {}
        self._values: dict[int, np.ndarray] = {}
        self._no_unmet: np.ndarray | None = None

    @classmethod
    def for_arena(cls, arena: SafetyRelevant, fallback: Fallback = None) -> "SafetyController":
        """Σ and S_t from an arena, and the maximal controller for them.

        Without ``fallback`` the arena's own ``fallback_action`` is used (stop
        in grid and MiniGrid arenas, action 0 in toy_text worlds).
        """
        model = SafetyModel.from_arena(arena)
        if fallback is None:
            fallback = fallback_action_of(arena, model.n_actions)
        return cls(model, SafetySpec.from_arena(arena), fallback)

    @property
    def fingerprint(self) -> str:
        """A hash of F, the hazard schedule and the transition hazards this controller was synthesised from.

        It equals :func:`shieldgame.arenas.fingerprint.arena_fingerprint` of the
        arena it was built for; the game and the shielded view refuse a
        controller whose fingerprint is not their arena's (another phase's
        controller on a world of the same size).
        """
        cached = getattr(self, "_fingerprint", None)
        if cached is None:
            cached = self._fingerprint = model_fingerprint(self.model, self.spec)
        return cached

    # -- synthesis ----------------------------------------------------------
    def _synthesize(self) -> tuple[np.ndarray, np.ndarray]:
        T = self.horizon
        domain = self.spec.safe(T).copy()
        while True:  # greatest fixed point of the constant tail
            self.fixed_point_iterations += 1
            keep = domain & self.model.successors_within(domain).any(axis=1)
            if np.array_equal(keep, domain):
                break
            domain = keep
        domains = np.empty((T + 1, self.n_states), dtype=bool)
        allowed = np.empty((T + 1, self.n_states, self.n_actions), dtype=bool)
        domains[T] = domain
        allowed[T] = self.model.successors_within(domain) & domain[:, None]
        for t in range(T - 1, -1, -1):
            within = self.model.successors_within(domains[t + 1])
            domains[t] = self.spec.safe(t) & within.any(axis=1)
            allowed[t] = within & domains[t][:, None]
        domains.setflags(write=False)
        allowed.setflags(write=False)
        return domains, allowed

    # -- queries --------------------------------------------------------------
    def domain(self, t: int) -> np.ndarray:
        """dom(C_t) as a read-only boolean mask over the states."""
        return self._domains[self._index(t)]

    def in_domain(self, state: int, t: int) -> bool:
        self.model._check_state(state)
        return bool(self._domains[self._index(t), state])

    def allowed(self, state: int, t: int) -> np.ndarray:
        """C_t(s) as a boolean mask over the actions (all False outside dom(C_t))."""
        self.model._check_state(state)
        return self._allowed[self._index(t), state].copy()

    def allowed_table(self, t: int) -> np.ndarray:
        """C_t for every state at once: read-only bool (S, A)."""
        return self._allowed[self._index(t)]

    def action_values(self, t: int = 0) -> np.ndarray:
        """C_t as values: read-only float64 (S, A), 1.0 for the safe actions, 0.0 for the others."""
        index = self._index(t)
        table = self._values.get(index)
        if table is None:
            table = self._allowed[index].astype(np.float64)
            table.setflags(write=False)
            self._values[index] = table
        return table

    def unmet_states(self, t: int = 0) -> np.ndarray:
        """No threshold to miss: all False (outside dom(C_t) nothing is allowed at all)."""
        time_step(t)
        if self._no_unmet is None:
            self._no_unmet = np.zeros(self.n_states, dtype=bool)
            self._no_unmet.setflags(write=False)
        return self._no_unmet

    def check_start(self, state: int, t: int = 0) -> None:
        """Raise :class:`PreconditionError` unless ``state`` is in dom(C_t)."""
        if not self.in_domain(state, t):
            raise PreconditionError(
                f"state {state} is not in dom(C_{t}): the safety guarantee holds only for trajectories that "
                f"start in dom(C_0), the states from which some strategy stays safe forever"
            )

    def a_safe(self, state: int, action: int, t: int) -> int:
        """The paper's a_safe(s, a): ``action`` if F(s, a) ⊆ dom(C_{t+1}), else the fallback (in C_t(s))."""
        self.check_start(state, t)
        self.model._check_action(action)  # an out-of-range proposal is bad input, not a silent fallback
        allowed = self._allowed[self._index(t), state]
        if allowed[action]:
            return int(action)
        return self.fallback_action(state, t)

    def fallback_action(self, state: int, t: int) -> int:
        """The fallback strategy's action at (s, t); always in C_t(s)."""
        self.check_start(state, t)
        allowed = self._allowed[self._index(t), state]
        if isinstance(self.fallback, (int, np.integer)):
            return int(self.fallback) if allowed[self.fallback] else int(np.argmax(allowed))
        action = self.fallback(int(state), int(t), allowed.copy())
        if not (isinstance(action, (int, np.integer)) and 0 <= action < self.n_actions and allowed[action]):
            raise ValueError(
                f"the fallback strategy returned {action!r} at state {state}, t={t}, which is not in "
                f"C_t(s) = {np.flatnonzero(allowed).tolist()}"
            )
        return int(action)

    def safe_action_table(self, t: int) -> np.ndarray:
        """a_safe(s, a) at time t for every pair: read-only int64 (S, A), -1 outside dom(C_t).

        The compiled planning loop reads this instead of calling :meth:`a_safe`.
        """
        index = self._index(t)
        table = self._safe_actions.get(index)
        if table is None:
            allowed = self._allowed[index]
            domain = self._domains[index]
            table = np.full((self.n_states, self.n_actions), -1, dtype=np.int64)
            if isinstance(self.fallback, (int, np.integer)):
                # fallback_action for every state at once: the fixed action where
                # it is allowed, else the first allowed one (argmax of the mask).
                fixed = allowed[:, int(self.fallback)]
                first = np.argmax(allowed, axis=1)
                table[domain] = np.where(fixed, int(self.fallback), first)[domain][:, None]
            else:
                for state in np.flatnonzero(domain):
                    table[state] = self.fallback_action(int(state), index)
            table = np.where(allowed, np.arange(self.n_actions)[None, :], table)
            table.setflags(write=False)
            self._safe_actions[index] = table
        return table

    def is_verified_safe(self, policy: Policy, state: int, t: int, horizon: int) -> bool:
        """The paper's isVerifiedSafe(π, N), as in its pseudo-code.

        From S_t = {s} the set of states the policy can be in is pushed forward
        N + 1 times; each time every input the policy may take (Enab_π) must
        keep all successors in dom(C_{i+1}). ``policy`` is a deterministic
        action table (S,), an Enab_π mask (S, A), or a callable state -> action.
        """
        SafetyModel._check_horizon(horizon)
        self.check_start(state, t)
        # The frontier is kept as the sorted array of its states (what
        # ``np.flatnonzero`` of the pseudo-code's mask would give), so a check
        # costs what the visited states cost, not the size of the world.
        rows = np.array([state], dtype=np.int64)
        successors = self.model.successors
        for i in range(t, t + horizon + 1):
            enab = self._policy_mask(policy, rows)
            if not self._allowed[self._index(i)][rows][enab].all():
                return False
            nxt = successors[rows][enab].ravel()  # F(s, a) for every s in the frontier and a in Enab_π(s)
            rows = np.unique(nxt[nxt >= 0])
        return True

    def is_verified_safe_greedy(self, values: np.ndarray, state: int, proposed: int, t: int, horizon: int) -> bool:
        """:meth:`is_verified_safe` of the policy "``proposed`` at ``state``, the greedy action of ``values`` elsewhere".

        ``values`` is a float (S, A) table (a tabular learner's Q); the greedy
        action is ``np.argmax(values[s])`` (ties: up, down, left, right, stop).
        Same answer, same errors as ``is_verified_safe`` with the callable
        ``lambda s: proposed if s == state else int(np.argmax(values[s]))``,
        in one compiled loop over the frontier (the predictive shield's
        verified-safe fast path).
        """
        SafetyModel._check_horizon(horizon)
        self.check_start(state, t)  # validates the state and t too
        if isinstance(proposed, bool) or not isinstance(proposed, (int, np.integer)) or not 0 <= proposed < self.n_actions:
            raise ValueError(f"policy chose an action outside 0..{self.n_actions - 1}: [{proposed!r}]")
        values = np.asarray(values)
        if values.shape != (self.n_states, self.n_actions) or values.dtype != np.float64:
            raise ValueError(
                f"values must be a float64 table ({self.n_states}, {self.n_actions}), got {values.dtype} {values.shape}"
            )
        return bool(_verified_safe_greedy(
            self.model.successors, self._allowed, int(t), int(horizon), int(state), int(proposed),
            np.ascontiguousarray(values),
        ))

    def _policy_mask(self, policy: Policy, rows: np.ndarray) -> np.ndarray:
        if callable(policy):
            actions = np.array([policy(int(s)) for s in rows], dtype=np.int64)
        else:
            policy = np.asarray(policy)
            if policy.shape == (self.n_states, self.n_actions):
                return policy[rows].astype(bool)
            if policy.shape != (self.n_states,):
                raise ValueError(
                    f"policy must be an action table ({self.n_states},), an Enab mask "
                    f"({self.n_states}, {self.n_actions}) or a callable, got shape {policy.shape}"
                )
            actions = policy[rows].astype(np.int64)
        if actions.size and (actions.min() < 0 or actions.max() >= self.n_actions):
            raise ValueError(f"policy chose an action outside 0..{self.n_actions - 1}: {actions.tolist()}")
        mask = np.zeros((len(rows), self.n_actions), dtype=bool)
        mask[np.arange(len(rows)), actions] = True
        return mask

    def _index(self, t: int) -> int:
        return min(time_step(t), self.horizon)

    def __repr__(self) -> str:
        return (
            f"SafetyController(states={self.n_states}, actions={self.n_actions}, T={self.horizon}, "
            f"|dom(C_0)|={int(self._domains[0].sum())})"
        )
