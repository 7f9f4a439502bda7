"""Safety controllers for several learners in one world: centralized and factored.

A joint controller answers, for the joint state ``joint`` (one cell per
learner, -1 for a learner that has left) at time ``t``, which action each
learner may take, one learner after another: :meth:`JointController.answer_mask`
for learner ``i`` holds the actions for which a safe completion of the joint
action still exists given the answers of learners ``0 .. i-1``. So any
sequence of masked answers is a safe joint action: no collision at this step,
and the successor joint state is again in the controller's domain, from which
the same holds at the next step (the induction that makes the guarantee hold
forever). The world's rule is :meth:`shieldgame.arenas.MultiGridArena.joint_step`.

Two structures:

* :class:`CentralizedController`: the maximal safe controller of the product
  world. Its domain at ``t`` is the set of joint states from which some joint
  strategy never collides (the greatest fixed point of the one-step
  controllable predecessor on the constant tail ``t >= T``, then backward to
  ``t = 0``, as :class:`shieldgame.SafetyController` does for one learner);
  a joint action is allowed iff it does not collide and leads into the domain
  at ``t + 1``. Exact and maximal, and exponential in the number of learners
  ((cells + 1) ** k joint states, 5 ** k joint actions).
* :class:`FactoredController`: one single-learner controller per learner (its
  world alone, the others' cells treated as moving hazards) and the turn order
  resolving conflicts. Linear in the number of learners; sound (every joint
  action it allows is one the centralized controller allows), more
  conservative. Its soundness argument is in its docstring.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Protocol, runtime_checkable

import numpy as np

from shieldgame.arenas.base import STOP, integer, time_step
from shieldgame.arenas.budget import check_fits
from shieldgame.arenas.multi import MultiGridArena
from shieldgame.controller import PreconditionError, SafetyController
from shieldgame.joint_synthesis import centralized_mask, centralized_table, synthesize_joint

__all__ = [
    "JointController",
    "CentralizedController",
    "FactoredController",
    "is_joint_controller",
    "controller_for",
    "STRUCTURES",
]

STRUCTURES: tuple[str, ...] = ("centralized", "factored")


@runtime_checkable
class JointController(Protocol):
    """What the k-learner game and its shields need of a joint safety controller.

    Attributes:
        n_learners, n_actions: k and the actions of one learner.
        exact: True: an allowed joint action surely keeps every learner safe.
        structure: ``"centralized"`` or ``"factored"``.
        horizon: T, the time from which the tables no longer change.
        fingerprint: the fingerprint of the world it was synthesized for
            (``MultiGridArena.fingerprint``).
    """

    n_learners: int
    n_actions: int
    exact: bool
    structure: str
    horizon: int
    fingerprint: str

    def answer_mask(self, joint: Sequence[int], t: int, answered: Sequence[int]) -> np.ndarray:
        """bool (n_actions,): learner ``len(answered)``'s actions that still have a safe completion."""
        ...

    def is_safe_joint(self, joint: Sequence[int], t: int, joint_action: Sequence[int]) -> bool: ...

    def in_domain(self, joint: Sequence[int], t: int) -> bool: ...

    def check_start(self, joint: Sequence[int], t: int = 0) -> None: ...

    def fallback_answer(self, joint: Sequence[int], t: int, answered: Sequence[int]) -> int: ...


def is_joint_controller(value: Any) -> bool:
    """Whether ``value`` implements :class:`JointController`."""
    return isinstance(value, JointController)


class _Base:
    """Argument checks and the queries both structures derive from ``answer_mask``."""

    exact = True
    structure = ""

    def __init__(self, arena: MultiGridArena) -> None:
        arena = getattr(arena, "unwrapped", arena)
        if not isinstance(arena, MultiGridArena):
            raise TypeError(f"a joint controller needs a MultiGridArena, got {type(arena).__name__}")
        self.arena = arena
        self.n_learners = arena.n_learners
        self.n_actions = arena.n_actions
        self.n_cells = arena.n_cells
        self.horizon = arena.hazards_constant_from
        self.fingerprint = arena.fingerprint
        self._last_cells: tuple[int, ...] | None = None
        self._last_joint: tuple[Any, ...] | None = None  # the tuple object that was checked into _last_cells

    @staticmethod
    def _time(t: int) -> int:
        """``t`` checked as a time step (a Python int >= 0 passes without the generic validator)."""
        return t if t.__class__ is int and t >= 0 else time_step(t)

    def _layer(self, t: int) -> int:
        return min(self._time(t), self.horizon)

    def _cells(self, joint: Sequence[int]) -> tuple[int, ...]:
        """The checked joint state; the shields of one cycle ask about the same one, checked once."""
        last = self._last_cells
        if last is not None and (joint is last or joint is self._last_joint):
            return last  # the same tuple object (immutable) as the last one checked, or what it was checked into
        if joint.__class__ is tuple and joint == last:
            for c in joint:
                if c.__class__ is not int:
                    break
            else:
                self._last_joint = joint
                return last
        cells = self.arena.check_joint(joint)
        self._last_cells = cells
        self._last_joint = joint if joint.__class__ is tuple else cells  # a list may change: never kept
        return cells

    def _answered(self, joint: tuple[int, ...], answered: Sequence[int]) -> tuple[int, ...]:
        """The answers before the learner asked about, checked: ints in range, stop for learners that left."""
        n_actions = self.n_actions
        if (answered.__class__ is tuple or answered.__class__ is list) and len(answered) < self.n_learners:
            # The common case, Python ints (a game's answers), without the generic validator.
            out = tuple(answered)
            if -1 in joint[: len(out)]:
                out = tuple(STOP if joint[m] < 0 else a for m, a in enumerate(out))
            for a in out:
                if a.__class__ is not int or a < 0 or a >= n_actions:
                    break
            else:
                return out
        return self._answered_checked(joint, answered)

    def _answered_checked(self, joint: tuple[int, ...], answered: Any) -> tuple[int, ...]:
        """:meth:`_answered` of any input, through the generic validator."""
        n_actions = self.n_actions
        if isinstance(answered, (str, bytes)) or not isinstance(answered, (Sequence, np.ndarray)):
            raise ValueError(f"answered must be a sequence of the actions already answered, got {answered!r}")
        if len(answered) >= self.n_learners:
            raise ValueError(
                f"answered holds {len(answered)} actions; with {self.n_learners} learners at most "
                f"{self.n_learners - 1} are answered before the one asked about"
            )
        checked = []
        for m, a in enumerate(answered):
            if joint[m] < 0:
                checked.append(STOP)  # a learner that left: its answer is ignored
            else:
                checked.append(integer(a, f"answer of learner {m}", minimum=0, maximum=n_actions - 1))
        return tuple(checked)

    def answer_mask(self, joint: Sequence[int], t: int, answered: Sequence[int]) -> np.ndarray:
        """bool (n_actions,): learner ``len(answered)``'s actions that still have a safe completion.

        Every argument is checked (a learner's or a shield's input is
        untrusted): ``joint`` by the arena's :meth:`~shieldgame.arenas.MultiGridArena.check_joint`,
        ``t`` as a time step, ``answered`` as actions in range (stop for
        learners that have left). Empty when ``joint`` is outside the domain
        or an earlier answer was outside its own mask.
        """
        cells = self._cells(joint)
        if t.__class__ is not int or t < 0:
            t = time_step(t)
        return self.answer_mask_trusted(cells, t, self._answered(cells, answered))

    def answer_mask_trusted(self, cells: tuple[int, ...], t: int, prefix: tuple[int, ...]) -> np.ndarray:
        """:meth:`~JointController.answer_mask` of arguments the caller has already checked, without checking them again.

        For internal callers only (the game, whose joint state comes from the
        arena and whose answers it has checked): ``cells`` a tuple returned by
        the arena's :meth:`~shieldgame.arenas.MultiGridArena.check_joint` (or the state its
        ``step`` returned), ``t`` a Python int >= 0, ``prefix`` a tuple of
        Python ints in ``0 .. n_actions - 1`` with stop for learners that have
        left, shorter than ``n_learners``. Input from learners or shields must
        go through :meth:`~JointController.answer_mask`: a wrong argument here gives a wrong
        mask, not an error. The array is a fresh one, the caller's to keep or
        view (the game reads it as int8 in place).
        """
        raise NotImplementedError  # each structure's own

    def check_start(self, joint: Sequence[int], t: int = 0) -> None:
        """Raise :class:`shieldgame.PreconditionError` unless ``joint`` is in the domain at ``t``."""
        if not self.in_domain(joint, t):
            raise PreconditionError(
                f"joint state {tuple(joint)!r} is not in the {self.structure} controller's domain at t={t}: the "
                "safety guarantee holds only for episodes that start where some joint strategy stays safe forever"
            )

    def fallback_answer(self, joint: Sequence[int], t: int, answered: Sequence[int]) -> int:
        """An action in :meth:`~JointController.answer_mask`: stop where it is allowed, else the first allowed action."""
        mask = self.answer_mask(joint, t, answered)
        if mask[STOP]:
            return STOP
        if not mask.any():
            self.check_start(joint, t)
            raise PreconditionError(
                f"no action of learner {len(answered)} completes answers {tuple(answered)!r} safely in joint state "
                f"{tuple(joint)!r} at t={t}: an earlier answer was outside its mask"
            )
        return int(np.argmax(mask))

    def is_safe_joint(self, joint: Sequence[int], t: int, joint_action: Sequence[int]) -> bool:
        """Whether the controller allows ``joint_action``: every answer in its mask given the ones before it."""
        cells = self._cells(joint)
        actions = self.arena.check_joint_action(joint_action, cells)
        t = self._time(t)
        return all(self.answer_mask_trusted(cells, t, actions[:i])[actions[i]] for i in range(self.n_learners))

    def allowed_joint_actions(self, joint: Sequence[int], t: int) -> np.ndarray:
        """bool array of shape ``(n_actions,) * k``: ``[a_0, ..., a_{k-1}]`` is :meth:`is_safe_joint`.

        Built from the masks, one learner after another (learners that left
        have every entry of their axis alike).
        """
        cells = self._cells(joint)
        out = np.zeros((self.n_actions,) * self.n_learners, dtype=bool)

        def fill(prefix: tuple[int, ...]) -> None:
            if len(prefix) == self.n_learners:
                out[prefix] = True
                return
            mask = self.answer_mask(cells, t, prefix)
            for a in np.flatnonzero(mask):
                fill((*prefix, int(a)))

        fill(())
        return out


# --------------------------------------------------------------------------
# centralized


class CentralizedController(_Base):
    """The maximal safe controller of the product world of k learners (exact, exponential in k).

    Joint states are numbered in mixed radix, ``sum_i (cell_i + 1) * (S + 1) ** i``
    (0 for a learner that has left), so the domain at each time is one bool
    array of ``(S + 1) ** k`` entries; the masks enumerate the completions of
    the joint action on the fly (5 ** (k - i - 1) joint steps for learner i).
    Synthesis is compiled (:mod:`shieldgame.joint_synthesis`); its tables are ``(T + 1) * (S + 1) ** k`` bytes.
    A k = 1 instance equals :class:`shieldgame.SafetyController` on the
    learner's world (a goal reached is a learner that has left, always safe).
    """

    structure = "centralized"

    def __init__(self, arena: MultiGridArena) -> None:
        super().__init__(arena)
        self.base = self.n_cells + 1
        self.n_joint_states = self.base**self.n_learners
        check_fits(
            f"the centralized controller's domains ({self.n_learners} learners, "
            f"{self.n_joint_states:,} joint states x {self.horizon + 1} time steps)",
            (self.horizon + 1) * self.n_joint_states,
        )
        self._args = self.arena.kernel_args()
        self._domains = np.zeros((self.horizon + 1, self.n_joint_states), dtype=np.bool_)
        self.fixed_point_iterations = int(synthesize_joint(*self._args, self.base, self._domains))
        self._domains.setflags(write=False)

    @classmethod
    def for_arena(cls, arena: MultiGridArena) -> "CentralizedController":
        """The maximal controller of ``arena``'s joint world."""
        return cls(arena)

    @property
    def nbytes(self) -> int:
        """Bytes of the synthesized tables."""
        return int(self._domains.nbytes)

    def encode(self, joint: Sequence[int]) -> int:
        """The index of joint state ``joint`` in :meth:`domain`."""
        return self._code(self._cells(joint))

    def decode(self, code: int) -> tuple[int, ...]:
        """The joint state of index ``code`` (learners may share a cell: such codes are never in the domain)."""
        code = integer(code, "joint state index", minimum=0, maximum=self.n_joint_states - 1)
        out = []
        for _ in range(self.n_learners):
            out.append(code % self.base - 1)
            code //= self.base
        return tuple(out)

    def domain(self, t: int) -> np.ndarray:
        """bool ((S + 1) ** k,), read-only: the domain at ``t`` over joint state indices (:meth:`encode`)."""
        return self._domains[self._layer(t)]

    def in_domain(self, joint: Sequence[int], t: int) -> bool:
        return bool(self._domains[self._layer(t), self.encode(joint)])

    def _code(self, cells: tuple[int, ...]) -> int:
        code, scale, base = 0, 1, self.base
        for c in cells:
            code += (c + 1) * scale
            scale *= base
        return code

    def answer_mask_trusted(self, cells: tuple[int, ...], t: int, prefix: tuple[int, ...]) -> np.ndarray:
        out = np.zeros(self.n_actions, dtype=bool)
        layer = t if t < self.horizon else self.horizon
        if not self._domains[layer, self._code(cells)]:
            return out
        centralized_mask(
            *self._args,
            np.array(cells, dtype=np.int64),
            np.array(prefix, dtype=np.int64),
            t,
            self.base,
            self._domains[min(layer + 1, self.horizon)],
            out,
        )
        return out

    def allowed_joint_actions(self, joint: Sequence[int], t: int) -> np.ndarray:
        """bool ``(n_actions,) * k``: every joint action's :meth:`is_safe_joint`, in one compiled pass."""
        cells = self._cells(joint)
        out = np.zeros(self.n_actions**self.n_learners, dtype=bool)
        layer = self._layer(t)
        if self._domains[layer, self.encode(cells)]:
            centralized_table(
                *self._args,
                np.array(cells, dtype=np.int64),
                int(t),
                self.base,
                self._domains[min(layer + 1, self.horizon)],
                out,
            )
        return out.reshape((self.n_actions,) * self.n_learners)

    def is_safe_joint(self, joint: Sequence[int], t: int, joint_action: Sequence[int]) -> bool:
        """Collision-free, and the successor is in the domain at ``t + 1`` (from a state in the domain at ``t``)."""
        cells = self._cells(joint)
        if not self.in_domain(cells, t):
            return False
        nxt, collisions = self.arena.joint_step(cells, joint_action, t)
        return not any(collisions) and self.in_domain(nxt, time_step(t) + 1)

    def __repr__(self) -> str:
        return (
            f"CentralizedController({self.n_learners} learners, {self.n_joint_states:,} joint states, "
            f"T={self.horizon}, |domain_0|={int(self._domains[0].sum()):,})"
        )


# --------------------------------------------------------------------------
# factored


class FactoredController(_Base):
    """One single-learner controller per learner, the turn order resolving conflicts (sound, linear in k).

    Each learner's controller is :class:`shieldgame.SafetyController` of its
    world alone (:meth:`~shieldgame.arenas.MultiGridArena.learner_arena`); goals play no part in
    safety, so in one map these are the same tables and are synthesized once.
    From it come the *parking* sets ``P_t``: cells from which stopping is
    allowed now and at every later time (``P_T`` = the cells of dom(C_T) where
    stop is in C_T; ``P_t = dom(C_t) ∩ {stop ∈ C_t} ∩ P_{t+1}``). In a grid map
    hazards only disappear (gates open), so ``P_t = dom(C_t)``.

    The factored domain at ``t``: every learner still in the world is in
    ``P_t`` (and no two share a cell). Learner ``i``'s mask, given the answers
    of learners ``0 .. i-1``: the actions ``a`` in ``C_t(s_i)`` whose arrival
    cell ``s'`` is in ``P_{t+1}``, is not the arrival cell of an earlier
    learner, is not a swap with an earlier learner, and is not the current
    cell of a later learner (the others' cells as moving hazards: earlier
    learners where they are going, later ones where they are).

    Soundness. (1) Completion: after any masked answers of learners ``0 .. i``,
    letting every later learner stop is safe: a stopping learner ``j`` stays in
    ``s_j ∈ P_t``, so stop is in ``C_t(s_j)`` and ``s_j ∈ P_{t+1}``; no
    earlier learner arrives in ``s_j`` (their masks excluded later learners'
    cells), so no earlier learner ends in ``s_j`` or swaps with ``j``; stopping
    learners keep their distinct cells. Hence stop is always in a later
    learner's mask and every mask in the domain is non-empty. (2) Safety: when
    all k answers are masked, no learner enters a hazard (each arrival is in
    ``C_t``'s successors, ``P_{t+1} ⊆ dom(C_{t+1}) ⊆ S_{t+1}``), no two arrive
    in one cell and none swap (for every pair ``m < i`` learner i's mask
    excluded both), so the step collides with nothing and every learner still
    in the world is in ``P_{t+1}``: the successor is in the factored domain at
    ``t + 1``. (3) Inclusion: from a factored state every learner may stop
    forever without colliding, so the factored domain lies inside the
    centralized (maximal) domain; so by (2) every joint action the factored
    masks allow is collision-free and leads into the centralized domain, i.e.
    the centralized controller allows it too.

    It is more conservative than centralized: learner ``i`` may not enter the
    cell a *later* learner is leaving in the same step (an earlier one's, it
    may), and a move whose only continuation is to keep moving (never a grid
    map's case) is refused. A k = 1 instance equals
    :class:`shieldgame.SafetyController` wherever ``P_t = dom(C_t)``.
    """

    structure = "factored"

    def __init__(self, arena: MultiGridArena) -> None:
        super().__init__(arena)
        self.learner_controller = SafetyController.for_arena(self.arena.learner_arena(0))
        single = self.learner_controller
        T = self.horizon
        next_state = np.asarray(single.model.successors[:, :, 0])
        parking = np.empty((T + 1, self.n_cells), dtype=bool)
        parking[T] = single.domain(T) & single.allowed_table(T)[:, STOP]
        for t in range(T - 1, -1, -1):
            parking[t] = single.domain(t) & single.allowed_table(t)[:, STOP] & parking[t + 1]
        entering = np.empty((T + 1, self.n_cells, self.n_actions), dtype=bool)
        for t in range(T + 1):
            entering[t] = single.allowed_table(t) & parking[min(t + 1, T)][next_state]
        parking.setflags(write=False)
        entering.setflags(write=False)
        self.parking = parking
        self.entering = entering
        # The masks run once per learner per step, from Python: plain lists index faster than numpy,
        # and a mask is a bit set (bit a: action a) of each (time, cell)'s entering actions less the
        # actions that arrive where the other learners forbid (each cell's arrivals as bit sets).
        self._next = next_state.tolist()
        self._parking = parking.tolist()
        self._entering = entering.tolist()
        self._enter_bits = [
            [sum(1 << a for a, ok in enumerate(row) if ok) for row in layer] for layer in self._entering
        ]
        self._arrive_bits: list[dict[int, int]] = []
        for moves in self._next:
            arrivals: dict[int, int] = {}
            for a, cell in enumerate(moves):
                arrivals[cell] = arrivals.get(cell, 0) | (1 << a)
            self._arrive_bits.append(arrivals)
        self._all_bits = (1 << self.n_actions) - 1
        self._mask_rows = [[bool(bits >> a & 1) for a in range(self.n_actions)] for bits in range(self._all_bits + 1)]
        self._mask_arrays = [np.array(row, dtype=bool) for row in self._mask_rows]  # [bits]: that bit set as a mask
        self._memo: tuple | None = None  # (cells, layer, prefix, bits of that prefix's mask)

    @classmethod
    def for_arena(cls, arena: MultiGridArena) -> "FactoredController":
        """The factored controller of ``arena``'s joint world."""
        return cls(arena)

    @property
    def nbytes(self) -> int:
        """Bytes of the synthesized tables (the learners' controller, the parking and entering sets)."""
        single = self.learner_controller
        return int(single._domains.nbytes + single._allowed.nbytes + self.parking.nbytes + self.entering.nbytes)

    def in_domain(self, joint: Sequence[int], t: int) -> bool:
        cells = self._cells(joint)
        parking = self._parking[self._layer(t)]
        return all(c < 0 or parking[c] for c in cells)

    def _mask_of(self, cells: tuple[int, ...], layer: int, prefix: tuple[int, ...]) -> list[bool]:
        """Learner ``len(prefix)``'s mask (the prefix assumed masked)."""
        return list(self._mask_rows[self._mask_bits(cells, layer, prefix)])

    def _mask_bits(self, cells: tuple[int, ...], layer: int, prefix: tuple[int, ...]) -> int:
        """:meth:`_mask_of` as a bit set: the entering actions less those arriving in a forbidden cell.

        Forbidden: a later learner's current cell, an earlier learner's
        arrival cell, and an earlier learner's current cell when it arrives
        in this learner's cell (a swap).
        """
        i = len(prefix)
        s = cells[i]
        if s < 0:
            return self._all_bits
        bits = self._enter_bits[layer][s]
        if not bits:
            return 0
        arrive = self._arrive_bits[s]  # only a handful of cells: s and its neighbours
        for c in cells[i + 1 :]:
            if c >= 0 and c in arrive:
                bits &= ~arrive[c]
        moves = self._next
        for c, a in zip(cells, prefix):
            if c >= 0:
                to = moves[c][a]
                if to in arrive:
                    bits &= ~arrive[to]
                if to == s and c in arrive:
                    bits &= ~arrive[c]
        return bits

    def _answer_bits(self, cells: tuple[int, ...], t: int, prefix: tuple[int, ...]) -> int:
        """The bits of :meth:`answer_mask_trusted`; 0 outside the domain or after an answer outside its mask."""
        layer = t if t < self.horizon else self.horizon
        # The shields of one cycle ask in turn, each with one more answer: the previous call's mask
        # decides the new answer (and a seat asking twice, as fallback_answer does, gets the same bits).
        memo = self._memo
        if memo is not None and memo[0] is cells and memo[1] == layer:
            if memo[2] == prefix:
                return memo[3]
            if prefix and memo[2] == prefix[:-1]:
                bits = self._mask_bits(cells, layer, prefix) if memo[3] >> prefix[-1] & 1 else 0
                self._memo = (cells, layer, prefix, bits)
                return bits
        parking = self._parking[layer]
        ok = all(c < 0 or parking[c] for c in cells) and all(
            self._mask_bits(cells, layer, prefix[:m]) >> prefix[m] & 1 for m in range(len(prefix))
        )
        bits = self._mask_bits(cells, layer, prefix) if ok else 0
        self._memo = (cells, layer, prefix, bits)
        return bits

    def answer_mask_trusted(self, cells: tuple[int, ...], t: int, prefix: tuple[int, ...]) -> np.ndarray:
        return self._mask_arrays[self._answer_bits(cells, t, prefix)].copy()

    def __repr__(self) -> str:
        return f"FactoredController({self.n_learners} learners, {self.n_cells} cells, T={self.horizon})"


def controller_for(arena: MultiGridArena, structure: str) -> _Base:
    """The joint controller of ``structure`` (``"centralized"`` or ``"factored"``) for ``arena``."""
    if structure == "centralized":
        return CentralizedController.for_arena(arena)
    if structure == "factored":
        return FactoredController.for_arena(arena)
    raise ValueError(f"structure must be one of {list(STRUCTURES)}, got {structure!r}")
