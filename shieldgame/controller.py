"""The maximal safety controller C_t, a_safe and the N-step verified-safe check.

Synthesis (Definition 3 of the paper, made maximal): dom(C_t) is the set of
states from which some sequence of inputs keeps every possible successor safe
forever. For t >= T (the specification's constant tail) that is the greatest
fixed point D = S_T ∩ Pre(D); before T it is D_t = S_t ∩ Pre(D_{t+1}), computed
backward. ``Pre(D)`` holds the states with an input all of whose successors
lie in D. ``C_t(s)`` is the set of such inputs for D = dom(C_{t+1}).

Storage: the tables of t and t' are one *layer* when dom(C_t), C_t (and so
a_safe) are the same. A gate that opens at T gives a handful of layers, not
T + 1: every t >= T shares the tail's, and the long stretch before the
opening shares one. Each distinct layer is stored once and ``t -> layer`` is a
small index array, so the controller's memory follows the number of
different layers, and a decision at time t reads rows of its layer only.
"""

from __future__ import annotations

from collections import OrderedDict
from typing import Any, Callable, NamedTuple, Union

import numpy as np

from shieldgame.arenas.base import MAX_HORIZON, STOP, SafetyRelevant, fallback_action_of, time_step
from shieldgame.arenas.budget import check_fits, check_time_tables
from shieldgame.arenas.fingerprint import safety_fingerprint
from shieldgame.model import SafetyModel
from shieldgame.spec import SafetySpec
from shieldgame.verified_safe import verified_safe_greedy_kernel

Fallback = Union[int, None, Callable[[int, int, np.ndarray], int]]
Policy = Union[np.ndarray, Callable[[int], int]]


#: How many a_safe tables of a callable fallback (one per time step) are kept.
_CALLABLE_TABLES_KEPT = 4


class PreconditionError(ValueError):
    """The safety guarantee's precondition does not hold (the state is outside dom(C_t))."""


def model_fingerprint(model: SafetyModel, spec: SafetySpec) -> str:
    """The fingerprint of (F, hazard schedule, transition hazards) of a model and specification.

    The same hash as :func:`shieldgame.arenas.fingerprint.arena_fingerprint`
    of an arena with that F, those hazards (the complements of S_t) and
    those transition hazards.
    """
    return safety_fingerprint(
        model.successors,
        (~spec.safe(t) for t in range(spec.constant_from + 1)),
        model.hazard_transitions,
        model.n_states,
        model.n_actions,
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

    The tables are stored once per distinct layer (see the module docstring):
    :attr:`n_layers` says how many, :meth:`layer` which one a time step reads.
    With an action-index fallback, a_safe of every layer is built with the
    layer, so no decision builds a world-sized table; a callable fallback may
    depend on t, so its a_safe tables are built per time step when asked for
    and only the last few are kept.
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
        # _domains (L, S) and _allowed (L, S, A) hold the distinct layers, _layer_of (T + 1,) the layer of each t.
        self._domains, self._allowed, self._layer_of = self._synthesize()
        self._values: dict[int, np.ndarray] = {}  # per layer, built when asked for
        self._no_unmet: np.ndarray | None = None
        # a_safe: one table per layer for an action-index fallback (built now), or, for a
        # callable one, per time step on demand, the most recently used few kept.
        self._safe_actions: dict[int, np.ndarray] = {}
        self._safe_actions_by_time: OrderedDict[int, np.ndarray] = OrderedDict()
        if isinstance(self.fallback, (int, np.integer)):
            check_fits(
                f"the safety controller's a_safe tables ({self.n_layers:,} distinct layers x {self.n_states:,} states)",
                self.n_layers * self.n_states * self.n_actions * 8,
            )
            # one (L, S, A) stack, each layer's table a read-only view of it: the compiled
            # decision reads the stack (a_safe(s, a) == a exactly where a is in C_t(s))
            stack = np.empty((self.n_layers, self.n_states, self.n_actions), dtype=np.int64)
            for layer in range(self.n_layers):
                stack[layer] = self._safe_action_layer(layer)
            stack.setflags(write=False)
            self._safe_stack: np.ndarray | None = stack
            for layer in range(self.n_layers):
                self._safe_actions[layer] = stack[layer]
        else:
            self._safe_stack = None

    @classmethod
    def for_arena(
        cls, arena: SafetyRelevant, fallback: Fallback = None, *, ltl: Any = None, labels: Any = None
    ) -> "SafetyController":
        """Σ and S_t from an arena, and the maximal controller for them.

        Without ``fallback`` the arena's own ``fallback_action`` is used (stop
        in grid and MiniGrid arenas, action 0 in toy_text worlds).

        With ``ltl`` (a formula ``G φ`` over the arena's labels or a SafetyAutomaton; ``labels``
        overrides or adds to the arena's) it is the controller of the product, over the states of
        ``ProductArena(arena, ltl, labels)``. Without, the property is ``G !hazard``.
        """
        if ltl is not None or labels is not None:
            from shieldgame.product import with_property

            arena = with_property(arena, ltl, labels)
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
    def _synthesize(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(distinct dom(C_t) layers, distinct C_t layers, the layer of each t = 0..T).

        Backward from T as in the module docstring. ``within`` =
        successors_within(dom(C_{t+1})) is recomputed only when dom(C_{t+1})
        differs from the one it was computed for, and a time whose (dom(C_t),
        C_t) equals a stored layer's maps to that layer; so a stretch of
        identical times costs two state masks per t and stores nothing.
        """
        T = self.horizon
        domain = self.spec.safe(T).copy()
        while True:  # greatest fixed point of the constant tail
            self.fixed_point_iterations += 1
            keep = domain & self.model.successors_within(domain).any(axis=1)
            if np.array_equal(keep, domain):
                break
            domain = keep
        within = self.model.successors_within(domain)
        pre = within.any(axis=1)  # Pre(dom(C_{t+1})) for the domain ``within`` was computed for
        within_for, version = domain, 0
        domains, allowed = [domain], [within & domain[:, None]]
        versions = [version]  # which ``within`` each layer's C_t was cut from
        by_domain: dict[bytes, list[int]] = {domain.tobytes(): [0]}
        layer_of = np.empty(T + 1, dtype=np.int64)
        layer_of[T] = 0
        for t in range(T - 1, -1, -1):
            following = domains[layer_of[t + 1]]
            if following is not within_for and not np.array_equal(following, within_for):
                within = self.model.successors_within(following)
                pre = within.any(axis=1)
                within_for, version = following, version + 1
            domain = self.spec.safe(t) & pre
            key = domain.tobytes()
            candidates = by_domain.setdefault(key, [])
            table = None
            for layer in candidates:
                if versions[layer] == version:  # same domain, cut from the same ``within``: the same C_t
                    break
                if table is None:
                    table = within & domain[:, None]
                if np.array_equal(allowed[layer], table):
                    break
            else:
                layer = len(domains)
                domains.append(domain)
                allowed.append(within & domain[:, None] if table is None else table)
                versions.append(version)
                candidates.append(layer)
            layer_of[t] = layer
        stacked_domains, stacked_allowed = np.stack(domains), np.stack(allowed)
        for table in (stacked_domains, stacked_allowed, layer_of):
            table.setflags(write=False)
        return stacked_domains, stacked_allowed, layer_of

    # -- layers ---------------------------------------------------------------
    @property
    def n_layers(self) -> int:
        """How many distinct (dom(C_t), C_t) layers are stored (at most T + 1)."""
        return int(len(self._allowed))

    def layer(self, t: int) -> int:
        """The stored layer time step ``t`` reads (every t >= T reads the tail's)."""
        return self._index(t)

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
        """C_t as values: read-only float64 (S, A), 1.0 for the safe actions, 0.0 for the others.

        One table per layer, built the first time one of its times asks.
        """
        layer = self._index(t)
        table = self._values.get(layer)
        if table is None:
            table = self._allowed[layer].astype(np.float64)
            table.setflags(write=False)
            self._values[layer] = table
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
        With an action-index fallback it is the layer's table, built with the
        controller (a lookup here); a callable fallback's table is built for
        ``min(t, T)`` on first use, and only the last few of those are kept.
        """
        layer = self._index(t)
        table = self._safe_actions.get(layer)
        if table is not None:
            return table
        time = min(time_step(t), self.horizon)
        table = self._safe_actions_by_time.get(time)
        if table is None:
            table = self._safe_action_layer(layer, time)
            self._safe_actions_by_time[time] = table
            while len(self._safe_actions_by_time) > _CALLABLE_TABLES_KEPT:
                self._safe_actions_by_time.popitem(last=False)
        else:
            self._safe_actions_by_time.move_to_end(time)
        return table

    def _safe_action_layer(self, layer: int, t: int | None = None) -> np.ndarray:
        """a_safe of every pair over a stored layer (``t``: the time a callable fallback is asked at)."""
        allowed = self._allowed[layer]
        domain = self._domains[layer]
        table = np.full((self.n_states, self.n_actions), -1, dtype=np.int64)
        if isinstance(self.fallback, (int, np.integer)):
            # fallback_action for every state at once: the fixed action where
            # it is allowed, else the first allowed one (argmax of the mask).
            fixed = allowed[:, int(self.fallback)]
            first = np.argmax(allowed, axis=1)
            table[domain] = np.where(fixed, int(self.fallback), first)[domain][:, None]
        else:
            for state in np.flatnonzero(domain):
                table[state] = self.fallback_action(int(state), t)
        table = np.where(allowed, np.arange(self.n_actions)[None, :], table)
        table.setflags(write=False)
        return table

    def is_verified_safe(self, policy: Policy, state: int, t: int, horizon: int) -> bool:
        """The paper's isVerifiedSafe(π, N), as in its pseudo-code.

        From S_t = {s} the set of states the policy can be in is pushed forward
        N + 1 times; each time every input the policy may take (Enab_π) must
        keep all successors in dom(C_{i+1}). ``policy`` is a deterministic
        action table (S,), an Enab_π mask (S, A), or a callable state -> action.
        """
        SafetyModel._check_horizon(horizon, MAX_HORIZON)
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
        # The shield asks this at every step: the common case (Python ints in range, a
        # C-contiguous float64 table) is one expression and one compiled call, which
        # also says whether the state is in dom(C_t); anything else goes through the
        # checks that name what is wrong.
        if (
            type(state) is int
            and type(proposed) is int
            and type(t) is int
            and type(horizon) is int
            and 0 <= state < self.n_states
            and 0 <= proposed < self.n_actions
            and t >= 0
            and 0 <= horizon <= MAX_HORIZON
            and type(values) is np.ndarray
            and values.dtype == np.float64
            and values.shape == (self.n_states, self.n_actions)
            and values.flags.c_contiguous
        ):
            verdict = verified_safe_greedy_kernel(
                self.model.successors, self._allowed, self._layer_of, t, horizon, state, proposed, values
            )
            if verdict >= 0:
                return verdict == 1
        values = self._greedy_inputs(values, state, proposed, t, horizon)  # raises for what is wrong
        return (
            verified_safe_greedy_kernel(
                self.model.successors,
                self._allowed,
                self._layer_of,
                int(t),
                int(horizon),
                int(state),
                int(proposed),
                np.ascontiguousarray(values),
            )
            == 1
        )

    def verification_tables(self) -> "VerificationTables":
        """The read-only tables the compiled checks read: C_t's distinct layers, t's layer, a_safe's layers."""
        return VerificationTables(self._allowed, self._layer_of, self._safe_stack)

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

    def _greedy_inputs(self, values: np.ndarray, state: int, proposed: int, t: int, horizon: int) -> np.ndarray:
        """The checks of :meth:`is_verified_safe_greedy` one by one (raising by name); ``values`` as an array."""
        SafetyModel._check_horizon(horizon, MAX_HORIZON)
        self.check_start(state, t)  # validates the state and t too
        if (
            isinstance(proposed, bool)
            or not isinstance(proposed, (int, np.integer))
            or not 0 <= proposed < self.n_actions
        ):
            raise ValueError(f"policy chose an action outside 0..{self.n_actions - 1}: [{proposed!r}]")
        values = np.asarray(values)
        if values.shape != (self.n_states, self.n_actions) or values.dtype != np.float64:
            raise ValueError(
                f"values must be a float64 table ({self.n_states}, {self.n_actions}), got {values.dtype} {values.shape}"
            )
        return values

    def _index(self, t: int) -> int:
        """The stored layer of time ``t`` (the tables' first index)."""
        return int(self._layer_of[min(time_step(t), self.horizon)])

    def __repr__(self) -> str:
        return (
            f"SafetyController(states={self.n_states}, actions={self.n_actions}, T={self.horizon}, "
            f"layers={self.n_layers}, "
            f"|dom(C_0)|={int(self._domains[0].sum())})"
        )


class VerificationTables(NamedTuple):
    """C_t as the compiled checks read it (all read-only).

    ``allowed`` is (L, S, A) bool, one row per distinct layer; ``layer_of``
    (T + 1,) holds the layer of time t at ``layer_of[min(t, T)]``;
    ``safe_actions`` is a_safe of every layer, (L, S, A) int64 (-1 outside
    dom(C_t)), or None for a callable fallback (its tables are per time step).
    """

    allowed: np.ndarray
    layer_of: np.ndarray
    safe_actions: np.ndarray | None


class TimeLayers(NamedTuple):
    """Any controller's per-time tables for t = 0..T, each distinct layer once (see :func:`time_layers`).

    ``layer_of[min(t, T)]`` is the layer of time t; ``allowed`` is C_t as int8
    rows (L, S, A); ``values[layer]`` and ``unmet[layer]`` are the
    controller's own read-only ``action_values`` and ``unmet_states`` arrays.
    """

    layer_of: np.ndarray
    allowed: np.ndarray
    values: tuple[np.ndarray, ...]
    unmet: tuple[np.ndarray, ...]


def time_layers(controller: Any) -> TimeLayers:
    """The tables a game reads at every step, stored once per distinct layer of ``controller``.

    A time step joins a stored layer when its three tables (``allowed_table``,
    ``action_values``, ``unmet_states``) are the very arrays of that layer
    (a :class:`SafetyController` hands out one array per layer, so this
    costs nothing) or equal, element for element, to the previous time's.
    So the exact controller of a gate opening at T = 100 gives its handful of
    layers, and a controller whose tables change with every t gives T + 1.
    """
    layer_of = np.empty(controller.horizon + 1, dtype=np.int64)
    stored: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []  # kept alive, so their memory is not reused
    by_memory: dict[tuple, int] = {}
    for t in range(controller.horizon + 1):
        tables = tuple(
            np.asarray(table)
            for table in (controller.allowed_table(t), controller.action_values(t), controller.unmet_states(t))
        )
        key = tuple(map(_memory_key, tables))
        layer = by_memory.get(key)
        if layer is None and t > 0 and all(map(np.array_equal, tables, stored[layer_of[t - 1]])):
            layer = int(layer_of[t - 1])
        if layer is None:
            layer = len(stored)
            stored.append(tables)
            by_memory[key] = layer
        layer_of[t] = layer
    layer_of.setflags(write=False)
    allowed = np.stack([tables[0] for tables in stored]).astype(np.int8)
    return TimeLayers(layer_of, allowed, tuple(tables[1] for tables in stored), tuple(tables[2] for tables in stored))


def _memory_key(a: np.ndarray) -> tuple:
    """What makes two arrays views of the same elements: memory address, layout and type."""
    return (a.__array_interface__["data"][0], a.shape, a.strides, a.dtype.str)
