# noqa: D212, D415
"""
# The shield game for k learners

Several learners share one world (:class:`shieldgame.arenas.multi.MultiGridArena`);
each has its own shield seat, and a joint controller
(:mod:`shieldgame.joint_controller`) decides which answers keep the joint
state safe. A PettingZoo AEC game:

| Creation           | ``shieldgame.multi_env(arena, structure="centralized" | "factored", **options)`` (wrapped), ``shieldgame.multi_game.raw_multi_env(...)`` |
|--------------------|-----------------------------------------------------------------------|
| Actions            | Discrete(A): up, down, left, right, stop                              |
| Parallel API       | No (each shield must see every proposal and the answers before it)    |
| Agents             | ``learner_0 .. learner_{k-1}``, then ``shield_0 .. shield_{k-1}``, every cycle; ``learner`` and ``shield`` for k = 1 |
| Learner observation| ``{"observation": own cell (Discrete(S)), "joint": every learner's cell (-1: left), "action_mask": Enab_F(cell)}`` |
| Shield observation | ``{"observation": [own cell, own proposal, t], "joint", "proposals", "answers" (-1: not yet, or left), "action_mask", "safe_mask"}`` |
| Learner reward     | the arena's reward of that learner in the executed step               |
| Shield reward      | ``collision_penalty`` if its learner collided (else 0) minus ``intervention_cost`` if it changed its learner's proposal |
| Termination        | a learner reaches its goal or collides: it leaves, and its shield with it |
| Truncation         | the arena truncates (its ``max_steps``), or after ``max_cycles`` cycles |
| Render modes       | ``"human"`` (prints the text frame), ``"ansi"``                        |

One cycle is one real time step: every learner still in the game proposes
(in index order), then every shield answers in turn, each seeing the joint
state, all proposals and the answers already given this cycle; then the
world moves all learners at once with the answers. For k = 1 the spaces and
names are those of the two-player game (:mod:`shieldgame.game`).

The game loop is :class:`shieldgame.game_engine.ShieldGame`'s, the same code as
the two-player game's (which is its k = 1 case over one arena); this module
is the joint world's part of it: the seats' observations, the masks given
the answers before them, and the joint move with its checks.

## Masks

``safe_mask`` of ``shield_i`` is ``controller.answer_mask(joint, t,
answers so far)``: the actions for which a safe completion of the joint
action still exists, given the answers before it. So any sequence of masked
answers is a joint action whose successor stays in the controller's winning
domain. While safety is enforced (the default) that is the shield's
``action_mask`` too, and an answer outside it is never executed (``raw``
raises ``ValueError``; ``multi_env()`` ends the game). With
``enforce_safety=False`` any enabled move may be answered (the unshielded
baseline: :class:`shieldgame.agents.PassThroughShield` reads only the
proposal), collisions are recorded, never hidden.

While safety is enforced every executed step is also checked: the arena must
be where the game left it (joint state and time), it must move as the one
step rule (``arena.joint_step``) says, and no learner may collide; each
violation raises :class:`shieldgame.PreconditionError` naming it.

A game holds its world until ``close()`` (as :mod:`shieldgame.game` holds its
arena): a second game over the same world object, or ``copy.copy(game)``,
raises ``ValueError``.

## Info

After the world moves, ``infos`` of ``learner_i`` and ``shield_i`` hold the
step record of learner i: ``state`` and ``next_state`` (its cells; the goal
cell when it arrived there), ``t``, ``proposed``, ``applied``,
``intervened``, ``collision``, ``goal``, ``verified_safe`` (the applied joint
action is in the controller's safe set) and the joint view ``joint``,
``next_joint`` (-1 for learners that have left), ``joint_proposed``,
``joint_applied``. After ``reset`` it is ``{"state", "t", "joint"}``.

## Reset options

``options={"starts": (cell_0, ..., cell_{k-1})}`` starts the learners there
(``"start"`` for k = 1 is read the same way); other keys are ignored with a
warning.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import AECEnv

from shieldgame.arenas.base import STOP
from shieldgame.controller import PreconditionError
from shieldgame.deprecation import deprecated_aliases
from shieldgame.game_checks import game_options
from shieldgame.game_engine import ShieldGame
from shieldgame.joint_controller import STRUCTURES, CentralizedController, FactoredController, controller_for
from shieldgame.seats import DEPARTED, learner_seats, shield_seats
from shieldgame.wrappers import DEFAULT_ILLEGAL_REWARD, wrap

__all__ = ["multi_env", "raw_multi_env"]

# The names this module re-exported for the seat helpers and the departed sentinel (shieldgame.seats),
# for one release.
__getattr__ = deprecated_aliases(__name__, {
    "LEFT": ("shieldgame.seats.DEPARTED", DEPARTED),
    "learner_names": ("shieldgame.seats.learner_seats", learner_seats),
    "shield_names": ("shieldgame.seats.shield_seats", shield_seats),
})


def multi_env(arena: Any, *, illegal_reward: float = DEFAULT_ILLEGAL_REWARD, **options: Any) -> AECEnv:
    """The k-learner shield game wrapped as PettingZoo wraps its own games (:func:`shieldgame.wrappers.wrap`).

    ``raw_multi_env`` inside ``TerminateIllegalWrapper`` (an illegal move ends
    the game, the mover gets ``illegal_reward``, nothing is executed),
    ``AssertOutOfBoundsWrapper`` and ``OrderEnforcingWrapper``; ``options``
    are those of :class:`~shieldgame.multi_game.raw_multi_env`.
    """
    return wrap(raw_multi_env, arena, illegal_reward=illegal_reward, **options)


class raw_multi_env(ShieldGame):
    """The unwrapped k-learner shield game.

    Args:
        arena: a joint world such as :class:`shieldgame.arenas.multi.MultiGridArena`
            (``n_learners``, ``n_cells``, ``n_actions``, ``reset``, ``step``,
            ``joint_step``, ``state`` and ``t``).
        structure: ``"centralized"`` or ``"factored"``: which joint controller
            gives the masks (ignored when ``controller`` is given, except that
            it must then name the controller's own structure or be left out).
        controller: a :class:`shieldgame.joint_controller.JointController`
            built for this arena (default: the one ``structure`` names).
        enforce_safety: the shields' masks are the safe answers (True) or
            every enabled move (False, the unshielded baseline).
        intervention_cost: subtracted from a shield's reward when it changes
            its learner's proposal (>= 0, default 0).
        collision_penalty: a shield's reward when its learner collides
            (default: the arena's ``collision_reward``, else -50).
        render_mode: ``None``, ``"human"`` or ``"ansi"``.
        max_cycles: truncate the game after this many cycles, or ``None``.
    """

    metadata = {
        "render_modes": ["human", "ansi"],
        "name": "shieldgame_multi_v0",
        "is_parallelizable": False,
        "render_fps": 4,
    }

    def __init__(
        self,
        arena: Any,
        *,
        structure: str | None = None,
        controller: Any = None,
        enforce_safety: bool = True,
        intervention_cost: float = 0.0,
        collision_penalty: float | None = None,
        render_mode: str | None = None,
        max_cycles: int | None = None,
    ) -> None:
        super().__init__()
        base = getattr(arena, "unwrapped", arena)
        for attribute in ("n_learners", "n_cells", "n_actions", "joint_step", "reset", "step"):
            if not hasattr(base, attribute):
                raise TypeError(
                    f"the k-learner game needs a joint world (n_learners, n_cells, n_actions, joint_step, reset, step), "
                    f"such as shieldgame.arenas.multi.MultiGridArena; {type(base).__name__} has no {attribute!r}"
                )
        if structure is not None and structure not in STRUCTURES:
            raise ValueError(f"structure must be one of {list(STRUCTURES)}, got {structure!r}")
        if controller is None:
            controller = controller_for(base, structure or "centralized")
        elif structure is not None and getattr(controller, "structure", None) != structure:
            raise ValueError(
                f"structure={structure!r} but the controller given is {getattr(controller, 'structure', None)!r}; "
                "leave structure out when passing a controller"
            )
        k, n_cells, n_actions = int(base.n_learners), int(base.n_cells), int(base.n_actions)
        if (int(controller.n_learners), int(controller.n_actions)) != (k, n_actions):
            raise ValueError(
                f"the controller is for {controller.n_learners} learners and {controller.n_actions} actions, "
                f"the arena has {k} and {n_actions}"
            )
        _check_binding(controller, base)
        options = game_options(enforce_safety=enforce_safety, intervention_cost=intervention_cost,
                               collision_penalty=collision_penalty, render_mode=render_mode, max_cycles=max_cycles,
                               render_modes=self.metadata["render_modes"],
                               collision_default=lambda: getattr(base, "collision_reward", None))

        self.arena = arena
        self._world = base
        self.controller = controller
        self.structure = getattr(controller, "structure", structure)
        self.n_cells = n_cells
        self.action_names = tuple(getattr(base, "action_names", ())) or tuple(str(a) for a in range(n_actions))
        max_steps = getattr(base, "max_steps", None)
        self.time_bound = int(max_steps) + 1 if max_steps else 2**31 - 1
        # One learner's moves (every learner moves on the same grid): F(cell, a) and Enab_F(cell).
        self._moves = _single_moves(base, n_cells, n_actions)
        self._enabled = (self._moves >= 0).astype(np.int8)
        self._move_rows = self._moves.tolist()  # plain lists: the step reads a handful of entries
        self._enabled_rows = self._enabled.tolist()
        # Each seat's observation carries its cell as a numpy scalar: immutable, so made once per cell.
        self._cell_scalars = [np.int64(c) for c in range(n_cells)]
        self._no_moves = np.full(k, DEPARTED, dtype=np.int64)
        self._zero_mask = np.zeros(n_actions, dtype=np.int8)
        self._goals = tuple(int(g) for g in getattr(base, "goals", (DEPARTED,) * k))
        mask_space = spaces.Box(0, 1, shape=(n_actions,), dtype=np.int8)

        def space_of(shield: bool) -> spaces.Space:
            cells_space = spaces.Box(DEPARTED, n_cells - 1, shape=(k,), dtype=np.int64)
            actions_space = spaces.Box(DEPARTED, n_actions - 1, shape=(k,), dtype=np.int64)
            if not shield:
                seat: dict[str, spaces.Space] = {"observation": spaces.Discrete(n_cells), "action_mask": mask_space}
                if k > 1:  # k = 1 keeps the two-player game's spaces exactly
                    seat["joint"] = cells_space
                return spaces.Dict(seat)
            seat = {
                "observation": spaces.MultiDiscrete([n_cells, n_actions, self.time_bound]),
                "action_mask": mask_space,
                "safe_mask": mask_space,
            }
            if k > 1:
                seat.update(joint=cells_space, proposals=actions_space, answers=actions_space)
            return spaces.Dict(seat)

        #: every learner's cell (DEPARTED once it has left), None before reset
        self.joint: tuple[int, ...] | None = None
        self._joint_array = np.full(k, DEPARTED, dtype=np.int64)  # the joint state as the observations carry it
        self.t = 0
        #: where each learner was last (its goal cell after it arrived), for its last observation
        self.last_cells = [0] * k
        self._proposals_array = self._no_moves.copy()
        self._answers_array = self._no_moves.copy()
        # The cycle's safe answers, one int8 mask per seat, computed at most once per answer given
        # (a seat's mask depends on the answers before it only): observe and step share them.
        self._masks: list[np.ndarray | None] = [None] * k
        # The first seat of this cycle whose answer was outside its safe mask (k: none): every later
        # seat then has no safe completion left.
        self._first_unsafe = k
        self._outside_domain = False
        # The library's controllers answer without re-checking the joint state and the answers: the game
        # checks the joint state once per cycle (it is the arena's own, checked after each move) and each
        # answer against its seat's mask. Any other controller is asked through answer_mask.
        self._trusted_mask = (controller.answer_mask_trusted
                              if type(controller) in (CentralizedController, FactoredController) else None)
        # Last: the seats, and the game holds its world from here until close().
        self._init_seats(k, base, space_of, n_actions, options)

    # -- masks -------------------------------------------------------------
    def answered(self, i: int) -> list[int]:
        """The answers before learner i, as the controller reads them (stop for learners that have left)."""
        return [STOP if a == DEPARTED else a for a in self.answers[:i]]

    def safe_mask(self, i: int) -> np.ndarray:
        """int8 mask of shield i's safe answers now: a safe completion of the joint action exists for each.

        All zeros when the joint state is outside the controller's domain
        (only possible with ``enforce_safety=False``) or learner i has left.
        """
        return self._safe_answers(i).copy()

    def _safe_answers(self, i: int) -> np.ndarray:
        """:meth:`safe_mask` itself, computed once per seat and answer given (callers must not change it)."""
        mask = self._masks[i]
        if mask is not None:
            return mask
        joint = self.joint
        if joint is None or joint[i] == DEPARTED or self._first_unsafe < i or self._outside_domain:
            # No safe completion: an earlier answer of this cycle was outside its own mask, or the
            # joint state is outside the controller's domain.
            mask = self._zero_mask.copy()
        elif self._trusted_mask is not None:
            # A fresh bool array of 0/1 bytes: read as int8 without another copy.
            prefix = tuple(STOP if a == DEPARTED else a for a in self.answers[:i])
            mask = self._trusted_mask(joint, self.t, prefix).view(np.int8)
        else:
            mask = np.asarray(self.controller.answer_mask(joint, self.t, self.answered(i))).astype(np.int8)
        self._masks[i] = mask
        return mask

    def _new_cycle(self) -> None:
        """Once per cycle: no moves yet, the joint state's domain membership and time layer, no stale masks."""
        joint, t = self.joint, self.t
        k = self.n_learners
        self._proposals_array = self._no_moves.copy()
        self._answers_array = self._no_moves.copy()
        self._masks = [None] * k
        self._first_unsafe = k
        # Without the shields' masks enforced the joint state may leave the domain, where no answer is safe
        # (the library's controllers say so themselves).
        self._outside_domain = (not self.enforce_safety and self._trusted_mask is None
                                and not self.controller.in_domain(joint, t))

    def legal_mask(self, agent: str) -> np.ndarray:
        """The moves ``agent`` may make now (int8): Enab_F(cell) for a learner, the safe answers for a shield."""
        i = self._index[agent]
        if not self._is_shield[agent] or not self.enforce_safety:
            return self._enabled[self._cell(i)].copy()
        return self.safe_mask(i)

    def _cell(self, i: int) -> int:
        cell = self.joint[i] if self.joint is not None else DEPARTED
        return self.last_cells[i] if cell == DEPARTED else cell

    # -- the seat world: k learners in one joint world ----------------------------
    def _legal_row(self, i: int, shield: bool) -> Any:
        if shield and self.enforce_safety:
            return self._safe_answers(i)
        return self._enabled_rows[self._cell(i)]

    def _live(self, j: int) -> bool:
        return self.joint[j] != DEPARTED

    def _next_live(self, seats: list[str], after: int) -> str | None:
        joint = self.joint
        for j in range(after + 1, self.n_learners):
            if joint[j] != DEPARTED:
                return seats[j]
        return None

    def _propose(self, i: int, a: int) -> None:
        self.proposals[i] = a
        self._proposals_array[i] = a

    def _answer(self, i: int, a: int) -> None:
        if i < self._first_unsafe and not self._safe_answers(i)[a]:
            self._first_unsafe = i  # possible only with enforce_safety=False: no later seat has a safe completion
        self.answers[i] = a
        self._answers_array[i] = a
        masks = self._masks  # only the seats after this one depend on its answer
        for j in range(i + 1, self.n_learners):
            masks[j] = None

    def _illegal(self, agent: str, a: int, mask: np.ndarray) -> ValueError:
        what = ("the safe answers given the answers before it" if self._is_shield[agent] and self.enforce_safety
                else "Enab_F(cell), the enabled actions")
        return ValueError(
            f"illegal move by {agent}: action {a} at joint state {self.joint}, t={self.t}, answers so far "
            f"{self.answers[:self._index[agent]]} is not in {what} (action_mask {mask.tolist()}); it was not executed"
        )

    def _learner_observation(self, i: int, to_move: bool) -> Any:
        agent = self.learners[i]
        to_move = to_move and not (self.terminations.get(agent, True) or self.truncations[agent])
        cell = self.joint[i]
        if cell == DEPARTED:
            cell = self.last_cells[i]
        obs: dict[str, Any] = {
            "observation": self._cell_scalars[cell],
            "action_mask": self._enabled[cell].copy() if to_move else self._zero_mask.copy(),
        }
        if self.n_learners > 1:
            obs["joint"] = self._joint_array.copy()
        return obs

    def _shield_observation(self, i: int, to_move: bool) -> Any:
        agent = self.shields[i]
        to_move = to_move and not (self.terminations.get(agent, True) or self.truncations[agent])
        cell = self.joint[i]
        if cell == DEPARTED:
            cell = self.last_cells[i]
        safe = self._safe_answers(i).copy()
        if not to_move:
            mask = self._zero_mask.copy()
        else:
            mask = safe.copy() if self.enforce_safety else self._enabled[cell].copy()
        proposed = self.proposals[i]
        own = np.array((cell, 0 if proposed == DEPARTED else proposed, min(self.t, self.time_bound - 1)), dtype=np.int64)
        obs = {"observation": own, "action_mask": mask, "safe_mask": safe}
        if self.n_learners > 1:
            obs["joint"] = self._joint_array.copy()
            obs["proposals"] = self._proposals_array.copy()
            obs["answers"] = self._answers_array.copy()
        return obs

    def _start(self, seed: int | None, options: dict[str, Any]) -> dict[str, dict[str, Any]]:
        starts = options.pop("starts", None)
        if "start" in options and self.n_learners == 1:
            single = options.pop("start")
            starts = starts if single is None else (single,)
        if options:
            warnings.warn(f"k-learner shield game: ignoring unknown reset options {sorted(options)}; only 'starts' is read",
                          stacklevel=3)
        joint, info = self.arena.reset(seed=seed, options=None if starts is None else {"starts": tuple(starts)})
        # Checked once here, and after every move: the masks read the joint state unchecked.
        joint = self._world.check_joint(joint) if hasattr(self._world, "check_joint") else tuple(int(c) for c in joint)
        t = int(info.get("t", 0))
        if self.enforce_safety:
            self.controller.check_start(joint, t)  # the guarantee is for runs that start in the winning domain
        self.joint, self.t = joint, t
        self._joint_array = np.array(joint, dtype=np.int64)
        self.last_cells = list(joint)
        self._new_cycle()
        return {name: {"state": joint[self._index[name]], "t": t, "joint": joint} for name in self.possible_agents}

    def _move(self) -> tuple[list[float], list[dict[str, Any] | None], list[bool], bool, dict[str, Any]]:
        joint, t = self.joint, self.t
        k = self.n_learners
        answers = self.answers
        applied = tuple(STOP if joint[i] == DEPARTED else answers[i] for i in range(k))
        proposed = tuple(self.proposals)
        world = self._world
        enforce = self.enforce_safety
        if enforce:
            w_state, w_t = getattr(world, "state", joint), getattr(world, "t", t)
            if w_state is not None and (w_state != joint or w_t != t) and (tuple(w_state) != joint or int(w_t) != t):
                self._check_in_sync(tuple(w_state), w_t, joint, t, "joint state", applied)
        # Every answer was in its safe mask given the answers before it: that is the joint action being safe.
        verified = self._first_unsafe == k
        if enforce:
            self._check_before_moving(joint, applied, t, verified)
        next_joint, rewards, terminated, truncated, world_info = self.arena.step(applied)
        if next_joint.__class__ is not tuple or not all(c.__class__ is int for c in next_joint):
            next_joint = tuple(int(c) for c in next_joint)
        collisions = world_info.get("collisions", (False,) * k)
        if collisions.__class__ is not tuple or not all(c.__class__ is bool for c in collisions):
            collisions = tuple(bool(c) for c in collisions)
        goals = world_info.get("goals", (False,) * k)
        if goals.__class__ is not tuple or not all(g.__class__ is bool for g in goals):
            goals = tuple(bool(g) for g in goals)
        if enforce:
            if True in collisions:
                raise PreconditionError(
                    f"learners {[i for i in range(k) if collisions[i]]} collided at t={t} after the safe joint action "
                    f"{applied} from {joint}: the controller's precondition (its model of the world) is broken"
                )
            live = [c for c in next_joint if c != DEPARTED]
            if len(next_joint) != k or len(set(live)) != len(live):  # the masks exclude it: the model is broken
                raise PreconditionError(
                    f"the arena moved from {joint} with {applied} at t={t} to {next_joint}: two learners in one cell "
                    "without a collision, or not one cell per learner; the controllers' model does not describe it"
                )
        elif hasattr(world, "check_joint"):
            next_joint = world.check_joint(next_joint)  # the next cycle's masks read it unchecked
        moves, goal_cells, last_cells = self._move_rows, self._goals, self.last_cells
        infos: list[dict[str, Any] | None] = []
        rewards_out: list[float] = []
        left: list[bool] = []
        for i in range(k):
            cell = joint[i]
            if cell == DEPARTED:
                infos.append(None)
                rewards_out.append(0.0)
                left.append(True)
                continue
            arrival = moves[cell][applied[i]]
            now = next_joint[i]
            # Without collisions the one step rule moves each learner by F or takes it off at its goal.
            if enforce and now != arrival and not (now == DEPARTED and arrival == goal_cells[i]):
                expected, _ = world.joint_step(joint, applied, t)
                raise PreconditionError(
                    f"the arena moved from {joint} with {applied} at t={t} to {next_joint}, but the one step rule "
                    f"gives {tuple(expected)}: the controllers' model does not describe this arena, so the safety "
                    "guarantee does not hold for it"
                )
            after = now if now != DEPARTED else arrival
            infos.append({
                "state": cell, "next_state": after, "t": t, "proposed": proposed[i], "applied": applied[i],
                "intervened": applied[i] != proposed[i], "verified_safe": verified, "collision": collisions[i],
                "goal": goals[i], "joint": joint, "next_joint": next_joint, "joint_proposed": proposed,
                "joint_applied": applied,
            })
            rewards_out.append(float(rewards[i]))
            left.append(now == DEPARTED or bool(terminated[i]))
            last_cells[i] = after
        record = {
            "t": t, "joint": joint, "next_joint": next_joint, "joint_proposed": proposed, "joint_applied": applied,
            "collisions": collisions, "goals": goals, "verified_safe": verified,
        }
        self.joint = next_joint
        self._joint_array = np.array(next_joint, dtype=np.int64)
        self.t = int(world_info.get("t", t + 1))
        return rewards_out, infos, left, bool(truncated), record

    def _check_before_moving(self, joint: tuple[int, ...], applied: tuple[int, ...], t: int, verified: bool) -> None:
        """Refuse, before the world moves, a joint action the controller does not allow or the step rule says collides.

        Each answer was in its seat's mask (the controller's safe answers given
        the answers before it), and the world's own one step rule
        (``joint_step``, pure) predicts the move: a controller whose model is
        not this world's (the precondition broken) is caught here, with the
        world where it was.
        """
        if not verified:
            raise PreconditionError(
                f"the joint action {applied} from {joint} at t={t} is not safe by the controller; it was not executed"
            )
        _, collisions = self._world.joint_step(joint, applied, t)
        if True in collisions:
            raise PreconditionError(
                f"learners {[i for i, c in enumerate(collisions) if c]} would collide at t={t} with the joint action "
                f"{applied} from {joint}, which the controller allows: its model is not this world's (the safety "
                "guarantee's precondition is broken); it was not executed"
            )

    # -- rendering -----------------------------------------------------------
    def render_ansi(self) -> str:
        """Text frame: the arena's map (when it draws one), then this cycle's moves or the last step's."""
        world = self._world
        if hasattr(world, "render_ansi"):
            try:
                text = world.render_ansi(self.joint, self.t)
            except TypeError:
                text = world.render_ansi()
        else:
            text = f"joint={self.joint}  t={self.t}\n"
        names = self.action_names
        if any(p != DEPARTED for p in self.proposals):
            text += f"t={self.t}: proposed {_names(names, self.proposals)}, answered {_names(names, self.answers)}\n"
        elif self.last_step is not None:
            step = self.last_step
            text += (f"t={step['t']} at {step['joint']}: proposed {_names(names, step['joint_proposed'])}, applied "
                     f"{_names(names, step['joint_applied'])}{'' if step['verified_safe'] else ' (NOT safe)'}"
                     f"{' COLLISION ' + str([i for i, c in enumerate(step['collisions']) if c]) if any(step['collisions']) else ''}\n")
        return text


def _names(names: tuple[str, ...], actions: Sequence[int]) -> str:
    return "(" + ", ".join("-" if a == DEPARTED else (names[a] if 0 <= a < len(names) else str(a)) for a in actions) + ")"


def _single_moves(world: Any, n_cells: int, n_actions: int) -> np.ndarray:
    """F(cell, a) of one learner (int64 (cells, actions), -1 where disabled), from learner 0's own world."""
    single = world.learner_arena(0)
    successors = np.asarray(getattr(single, "unwrapped", single).successors())
    if successors.shape[:2] != (n_cells, n_actions):
        raise ValueError(
            f"learner 0's world has successors of shape {successors.shape}, expected ({n_cells}, {n_actions}, ...)"
        )
    if successors.ndim == 3:
        successors = successors[:, :, 0]
    return np.ascontiguousarray(successors, dtype=np.int64)


def _check_binding(controller: Any, world: Any) -> None:
    """A controller synthesised for another world is refused when the arena can say which one it is.

    A world with a fingerprint binds its controller: one without a fingerprint
    (None, missing, not a string) cannot be checked and is refused, as
    :func:`shieldgame.game.check_controller_for_arena` refuses it for one learner.
    """
    mine = getattr(world, "fingerprint", None)
    theirs = getattr(controller, "fingerprint", None)
    if callable(mine):
        mine = mine()
    if mine is None:
        return  # the world does not describe itself: nothing to compare with
    if not isinstance(theirs, str):
        raise ValueError(
            f"{type(controller).__name__} has no fingerprint (got {theirs!r}), so it cannot be checked against the "
            "joint world; build it with for_arena(arena) on this arena"
        )
    if mine != theirs:
        raise ValueError(
            "the joint controller was synthesised for another world (its fingerprint differs from the arena's): "
            "build it with for_arena(arena) on this arena"
        )
