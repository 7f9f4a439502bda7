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
| Parallel API       | No: each shield must see every proposal and the answers before it; the learners' Parallel API view is :func:`shieldgame.multi_parallel_env` |
| Agents             | ``learner_0 .. learner_{k-1}``, then ``shield_0 .. shield_{k-1}``, every cycle; ``learner`` and ``shield`` for k = 1 |
| Learner observation| ``{"observation": own cell (Discrete(S)), "joint": every learner's cell (-1: left), "action_mask": Enab_F(cell)}`` |
| Shield observation | ``{"observation": [own cell, own proposal, t], "joint", "proposals", "answers" (-1: not yet, or left), "action_mask", "safe_mask"}`` |
| Shared observation | ``shared_observation=True``: one ``Box`` for every seat (:mod:`shieldgame.multi_shared`), the mask beside it or in the info (``mask_in``) |
| Learner reward     | the arena's reward of that learner in the executed step, plus ``intervention_reward`` (off by default) when its shield replaced its proposal |
| Shield reward      | ``collision_penalty`` if its learner collided (else 0) minus ``intervention_cost`` if it changed its learner's proposal |
| Termination        | a learner reaches its goal or collides: it leaves, and its shield with it |
| Truncation         | the arena truncates (its ``max_steps``), or after ``max_cycles`` cycles |
| Render modes       | ``"human"`` (prints the text frame), ``"ansi"``                        |

One cycle is one real time step: every learner still in the game proposes
(in index order), then every shield answers in turn, each seeing the joint
state, all proposals and the answers already given this cycle; then the
world moves all learners at once with the answers. For k = 1 the spaces and
names are those of the two-player game (:mod:`shieldgame.game`). The loop is
:class:`shieldgame.game_engine.ShieldGame`'s, the two-player game's own; this
module is the joint world's part of it. The user's page is
``docs/multi-agent.md``.

``safe_mask`` of ``shield_i`` is ``controller.answer_mask(joint, t, answers
so far)``, so any sequence of masked answers is a safe joint action. While
safety is enforced (the default) it is the shield's ``action_mask``, an
answer outside it is never executed, and every executed step is checked
against the world (:mod:`shieldgame.multi_checks`); ``enforce_safety=False``
is the unshielded baseline (collisions recorded, never hidden).

## Info

After the world moves, ``infos`` of ``learner_i`` and ``shield_i`` hold the
step record of learner i (``state``, ``next_state``, ``t``, ``proposed``,
``applied``, ``intervened``, ``collision``, ``goal``, ``verified_safe`` and
the joint view ``joint``, ``next_joint``, ``joint_proposed``,
``joint_applied``) until learner i's next move (its proposal, or its step
out when it has left); from then on both seats hold ``{"state", "t",
"joint"}``, the form ``reset`` gives. So a loop that reads ``last()`` before
every move sees each record once. With ``shared_observation=True`` every
seat's info also carries its ``action_mask`` and ``safe_mask`` (shield i's
safe answers now), refreshed after every move.

``reset(options={"start": (cell_0, ..., cell_{k-1})})`` starts the learners
there (for k = 1 also one cell, as in the two-player game); ``"starts"`` is
read the same way with a ``DeprecationWarning``.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import AECEnv

from shieldgame.arenas.base import STOP, real
from shieldgame.deprecation import deprecated_aliases, deprecated_option
from shieldgame.game_checks import game_options
from shieldgame.game_engine import ShieldGame
from shieldgame.game_render import multi_text_frame
from shieldgame.joint_controller import CentralizedController, FactoredController
from shieldgame.multi_checks import (
    check_before_moving,
    check_moved,
    checked_controller,
    joint_world,
    plain,
    single_moves,
)
from shieldgame.multi_shared import SharedObservation, check_shared_options
from shieldgame.seats import DEPARTED, learner_seats, shield_seats
from shieldgame.wrappers import DEFAULT_ILLEGAL_REWARD, wrap

__all__ = ["multi_env", "raw_multi_env", "SHARED_INTERVENTION_COST"]

#: The shields' intervention cost with ``shared_observation=True`` when none is given (the two-player game's).
SHARED_INTERVENTION_COST = 0.1

# The names this module re-exported for the seat helpers and the departed sentinel (shieldgame.seats),
# for one release.
__getattr__ = deprecated_aliases(
    __name__,
    {
        "LEFT": ("shieldgame.seats.DEPARTED", DEPARTED),
        "learner_names": ("shieldgame.seats.learner_seats", learner_seats),
        "shield_names": ("shieldgame.seats.shield_seats", shield_seats),
    },
)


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
            its learner's proposal (>= 0; default 0, or
            :data:`SHARED_INTERVENTION_COST` with ``shared_observation=True``).
        intervention_reward: added to a learner's reward when its shield
            changed its proposal (default 0.0: off; a negative one tells a
            learning learner, an SB3 or Tianshou one say, that its proposal was
            replaced); reported in the learner's info as ``intervention_reward``
            beside the world's ``world_reward`` when set. The learner's
            ``Outcome`` keeps the world's reward.
        collision_penalty: a shield's reward when its learner collides
            (default: the arena's ``collision_reward``, else -50).
        render_mode: ``None``, ``"human"`` or ``"ansi"``.
        shared_observation: one ``Box`` observation space for every seat
            (:mod:`shieldgame.multi_shared`), as the two-player game's option.
        encoding: the cells' part of the shared observation, one of
            :data:`shieldgame.encoding.ENCODINGS`.
        mask_in: where the shared observation's action mask goes,
            ``"observation"`` or ``"info"``.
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
        intervention_cost: float | None = None,
        intervention_reward: float = 0.0,
        collision_penalty: float | None = None,
        render_mode: str | None = None,
        shared_observation: bool = False,
        encoding: str = "onehot",
        mask_in: str = "observation",
        max_cycles: int | None = None,
    ) -> None:
        super().__init__()
        base = joint_world(arena)
        controller = checked_controller(base, structure, controller)
        shared = check_shared_options(shared_observation, encoding, mask_in)
        if intervention_cost is None:
            intervention_cost = SHARED_INTERVENTION_COST if shared else 0.0
        options = game_options(
            enforce_safety=enforce_safety,
            intervention_cost=intervention_cost,
            collision_penalty=collision_penalty,
            render_mode=render_mode,
            max_cycles=max_cycles,
            render_modes=self.metadata["render_modes"],
            collision_default=lambda: getattr(base, "collision_reward", None),
        )
        self.intervention_reward = real(intervention_reward, "intervention_reward")
        self.arena = arena
        self._world = base
        self.controller = controller
        self.structure = getattr(controller, "structure", structure)
        self._read_world(base, int(base.n_learners), int(base.n_cells), int(base.n_actions))
        self.shared_observation, self.mask_in = shared, mask_in
        self._shared = (
            SharedObservation(base, self.n_actions, self._time_scale(base, controller), encoding, mask_in)
            if shared
            else None
        )
        # The library's controllers answer without re-checking the joint state and the answers: the game
        # checks the joint state once per cycle (it is the arena's own, checked after each move) and each
        # answer against its seat's mask. Any other controller is asked through answer_mask.
        self._trusted_mask = (
            controller.answer_mask_trusted if type(controller) in (CentralizedController, FactoredController) else None
        )
        # Last: the seats, and the game holds its world from here until close().
        self._init_seats(int(base.n_learners), base, self._seat_space, self.n_actions, options, after_move=shared)

    def _read_world(self, base: Any, k: int, n_cells: int, n_actions: int) -> None:
        """The world's tables as the game reads them every cycle, and the cycle's empty state."""
        self.n_cells = n_cells
        self.n_actions = n_actions
        self.action_names = tuple(getattr(base, "action_names", ())) or tuple(str(a) for a in range(n_actions))
        max_steps = getattr(base, "max_steps", None)
        self.time_bound = int(max_steps) + 1 if max_steps else 2**31 - 1
        # One learner's moves (every learner moves on the same grid): F(cell, a) and Enab_F(cell).
        self._moves = single_moves(base, n_cells, n_actions)
        self._enabled = (self._moves >= 0).astype(np.int8)
        self._move_rows = self._moves.tolist()  # plain lists: the step reads a handful of entries
        self._enabled_rows = self._enabled.tolist()
        # Each seat's observation carries its cell as a numpy scalar: immutable, so made once per cell.
        self._cell_scalars = [np.int64(c) for c in range(n_cells)]
        self._no_moves = np.full(k, DEPARTED, dtype=np.int64)
        self._zero_mask = np.zeros(n_actions, dtype=np.int8)
        self._goals = tuple(int(g) for g in getattr(base, "goals", (DEPARTED,) * k))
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

    @staticmethod
    def _time_scale(base: Any, controller: Any) -> float:
        """The shared observation's clock divisor: the world's max_steps, else the controller's horizon."""
        max_steps = getattr(base, "max_steps", None)
        return float(max_steps) if max_steps else float(max(int(getattr(controller, "horizon", 1)), 1))

    def _seat_space(self, shield: bool) -> spaces.Space:
        """One seat's observation space (every seat gets the same one with ``shared_observation``)."""
        if self._shared is not None:
            return self._shared.space
        k, n_cells, n_actions = self.n_learners, self.n_cells, self.n_actions  # n_learners: set by _init_seats first
        mask_space = spaces.Box(0, 1, shape=(n_actions,), dtype=np.int8)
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
        k = self.n_learners
        self._proposals_array = self._no_moves.copy()
        self._answers_array = self._no_moves.copy()
        self._masks = [None] * k
        self._first_unsafe = k
        # Without the shields' masks enforced the joint state may leave the domain, where no answer is safe
        # (the library's controllers say so themselves).
        self._outside_domain = (
            not self.enforce_safety and self._trusted_mask is None and not self.controller.in_domain(self.joint, self.t)
        )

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

    def _idle_info(self, i: int) -> dict[str, Any]:
        return {"state": self._cell(i), "t": self.t, "joint": self.joint}

    def _was_dead_step(self, action: Any) -> None:
        super()._was_dead_step(action)
        if self._shared is not None:  # the seat to move has changed
            self._refresh_info_masks()

    def _answer(self, i: int, a: int) -> None:
        if i < self._first_unsafe and not self._safe_answers(i)[a]:
            self._first_unsafe = i  # possible only with enforce_safety=False: no later seat has a safe completion
        self.answers[i] = a
        self._answers_array[i] = a
        masks = self._masks  # only the seats after this one depend on its answer
        for j in range(i + 1, self.n_learners):
            masks[j] = None

    def _illegal(self, agent: str, a: int, mask: np.ndarray) -> ValueError:
        what = (
            "the safe answers given the answers before it"
            if self._is_shield[agent] and self.enforce_safety
            else "Enab_F(cell), the enabled actions"
        )
        return ValueError(
            f"illegal move by {agent}: action {a} at joint state {self.joint}, t={self.t}, answers so far "
            f"{self.answers[: self._index[agent]]} is not in {what} (action_mask {mask.tolist()}); it was not executed"
        )

    # -- observations --------------------------------------------------------
    def _to_move(self, agent: str, to_move: bool) -> bool:
        return to_move and not (self.terminations.get(agent, True) or self.truncations[agent])

    def _learner_observation(self, i: int, to_move: bool) -> Any:
        cell = self._cell(i)
        mask = self._enabled[cell].copy() if self._to_move(self.learners[i], to_move) else self._zero_mask.copy()
        if self._shared is not None:
            return self._shared.observation(self.shared_vector(i), mask)
        obs: dict[str, Any] = {"observation": self._cell_scalars[cell], "action_mask": mask}
        if self.n_learners > 1:
            obs["joint"] = self._joint_array.copy()
        return obs

    def _shield_observation(self, i: int, to_move: bool) -> Any:
        cell = self._cell(i)
        safe = self._safe_answers(i).copy()
        if not self._to_move(self.shields[i], to_move):
            mask = self._zero_mask.copy()
        else:
            mask = safe.copy() if self.enforce_safety else self._enabled[cell].copy()
        if self._shared is not None:
            return self._shared.observation(self.shared_vector(self.n_learners + i), mask)
        proposed = self.proposals[i]
        own = np.array(
            (cell, 0 if proposed == DEPARTED else proposed, min(self.t, self.time_bound - 1)), dtype=np.int64
        )
        obs = {"observation": own, "action_mask": mask, "safe_mask": safe}
        if self.n_learners > 1:
            obs["joint"] = self._joint_array.copy()
            obs["proposals"] = self._proposals_array.copy()
            obs["answers"] = self._answers_array.copy()
        return obs

    def shared_vector(self, seat: int) -> np.ndarray:
        """The shared observation's vector seen by seat number ``seat`` (learners 0..k-1, then shields k..2k-1)."""
        k = self.n_learners
        cells = self.joint if k > 1 else (self._cell(0),)  # one learner: its cell, also after it has left
        shown = self.proposals if self._is_shield.get(self.agent_selection, False) else None
        return self._shared.vector(seat, cells, shown, self.answers, self.t)

    def _refresh_info_masks(self) -> None:
        """Shared mode: each seat's info carries its action mask (as ``observe``) and shield i's safe answers."""
        selected = self.agent_selection
        for agent, info in self.infos.items():
            i = self._index[agent]
            live = agent == selected and not (self.terminations.get(agent, True) or self.truncations[agent])
            info["action_mask"] = self.legal_mask(agent) if live else self._zero_mask.copy()
            info["safe_mask"] = self.safe_mask(i)

    def _after_reset(self) -> None:
        if self._shared is not None:
            self._refresh_info_masks()

    def _after_move(self) -> None:
        if self._shared is not None:
            self._refresh_info_masks()
        if self.render_mode == "human":
            self.render()

    # -- reset and move --------------------------------------------------------
    def _start(self, seed: int | None, options: dict[str, Any]) -> dict[str, dict[str, Any]]:
        start = deprecated_option(options, "starts", "start", "the k-learner game's reset", stacklevel=3)
        if options:
            warnings.warn(
                f"k-learner shield game: ignoring unknown reset options {sorted(options)}; only 'start' is read",
                stacklevel=3,
            )
        if start is not None and not isinstance(start, (Sequence, np.ndarray)):
            if self.n_learners > 1:
                raise ValueError(
                    f"reset option 'start' must be one cell per learner ({self.n_learners}), got {start!r}"
                )
            start = (start,)  # one learner: a single cell, as the two-player game takes it
        joint, info = self.arena.reset(seed=seed, options=None if start is None else {"start": tuple(start)})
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
        joint, t, k = self.joint, self.t, self.n_learners
        applied = tuple(STOP if joint[i] == DEPARTED else self.answers[i] for i in range(k))
        proposed = tuple(self.proposals)
        world = self._world
        # Every answer was in its safe mask given the answers before it: that is the joint action being safe.
        verified = self._first_unsafe == k
        if self.enforce_safety:
            self._check_world_at(joint, t, applied)
            check_before_moving(world, joint, applied, t, verified)
        next_joint, rewards, terminated, truncated, world_info = self.arena.step(applied)
        next_joint = plain(next_joint, int)
        collisions = plain(world_info.get("collisions", (False,) * k), bool)
        goals = plain(world_info.get("goals", (False,) * k), bool)
        if self.enforce_safety:
            check_moved(world, joint, applied, t, next_joint, collisions, self._move_rows, self._goals)
        elif hasattr(world, "check_joint"):
            next_joint = world.check_joint(next_joint)  # the next cycle's masks read it unchecked
        record = {
            "t": t,
            "joint": joint,
            "next_joint": next_joint,
            "joint_proposed": proposed,
            "joint_applied": applied,
            "collisions": collisions,
            "goals": goals,
            "verified_safe": verified,
        }
        infos, rewards_out, left = self._step_infos(record, rewards, terminated)
        self.joint = next_joint
        self._joint_array = np.array(next_joint, dtype=np.int64)
        self.t = int(world_info.get("t", t + 1))
        return rewards_out, infos, left, bool(truncated), record

    def _check_world_at(self, joint: tuple[int, ...], t: int, applied: tuple[int, ...]) -> None:
        """The world is where the game left it (joint state and time), or nothing is executed."""
        world = self._world
        w_state, w_t = getattr(world, "state", joint), getattr(world, "t", t)
        if w_state is not None and (w_state != joint or w_t != t) and (tuple(w_state) != joint or int(w_t) != t):
            self._check_in_sync(tuple(w_state), w_t, joint, t, "joint state", applied)

    def _step_infos(
        self, record: dict[str, Any], rewards: Sequence[float], terminated: Sequence[bool]
    ) -> tuple[list[dict[str, Any] | None], list[float], list[bool]]:
        """Each learner's step record, reward and whether it left (None, 0.0, True for one that had left)."""
        joint, next_joint, applied, proposed = (
            record["joint"],
            record["next_joint"],
            record["joint_applied"],
            record["joint_proposed"],
        )
        moves, last_cells = self._move_rows, self.last_cells
        infos: list[dict[str, Any] | None] = []
        rewards_out: list[float] = []
        left: list[bool] = []
        for i, cell in enumerate(joint):
            if cell == DEPARTED:
                infos.append(None)
                rewards_out.append(0.0)
                left.append(True)
                continue
            now = next_joint[i]
            after = now if now != DEPARTED else moves[cell][applied[i]]
            infos.append(
                {
                    "state": cell,
                    "next_state": after,
                    "t": record["t"],
                    "proposed": proposed[i],
                    "applied": applied[i],
                    "intervened": applied[i] != proposed[i],
                    "verified_safe": record["verified_safe"],
                    "collision": record["collisions"][i],
                    "goal": record["goals"][i],
                    "joint": joint,
                    "next_joint": next_joint,
                    "joint_proposed": proposed,
                    "joint_applied": applied,
                }
            )
            rewards_out.append(float(rewards[i]))
            left.append(now == DEPARTED or bool(terminated[i]))
            last_cells[i] = after
        return infos, rewards_out, left

    # -- rendering -----------------------------------------------------------
    def render_ansi(self) -> str:
        """Text frame: the arena's map (when it draws one), then this cycle's moves or the last step's."""
        return multi_text_frame(self)
