"""The k-learner game's checks: the world it needs, the controller it takes, every move against the model.

:class:`shieldgame.multi_game.raw_multi_env` builds on a joint world and a
joint controller checked here (:func:`joint_world`, :func:`checked_controller`),
and while safety is enforced every move is checked here before and after
the world moves (:func:`check_before_moving`, :func:`check_moved`): a
violation raises :class:`shieldgame.PreconditionError` naming it, so a world
that the controller's model does not describe is never reported as safe.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from shieldgame.controller import PreconditionError
from shieldgame.joint_controller import STRUCTURES, controller_for
from shieldgame.seats import DEPARTED

__all__ = ["joint_world", "checked_controller", "single_moves", "plain", "check_before_moving", "check_moved"]

_JOINT_WORLD = ("n_learners", "n_cells", "n_actions", "joint_step", "reset", "step")


def joint_world(arena: Any) -> Any:
    """The arena's unwrapped joint world, or TypeError naming what it lacks."""
    base = getattr(arena, "unwrapped", arena)
    for attribute in _JOINT_WORLD:
        if not hasattr(base, attribute):
            raise TypeError(
                f"the k-learner game needs a joint world ({', '.join(_JOINT_WORLD)}), "
                f"such as shieldgame.arenas.multi.MultiGridArena; {type(base).__name__} has no {attribute!r}"
            )
    return base


def checked_controller(world: Any, structure: str | None, controller: Any) -> Any:
    """The controller ``structure`` names for ``world`` (centralized by default), or the one given, checked against it."""
    if structure is not None and structure not in STRUCTURES:
        raise ValueError(f"structure must be one of {list(STRUCTURES)}, got {structure!r}")
    if controller is None:
        controller = controller_for(world, structure or "centralized")
    elif structure is not None and getattr(controller, "structure", None) != structure:
        raise ValueError(
            f"structure={structure!r} but the controller given is {getattr(controller, 'structure', None)!r}; "
            "leave structure out when passing a controller"
        )
    k, n_actions = int(world.n_learners), int(world.n_actions)
    if (int(controller.n_learners), int(controller.n_actions)) != (k, n_actions):
        raise ValueError(
            f"the controller is for {controller.n_learners} learners and {controller.n_actions} actions, "
            f"the arena has {k} and {n_actions}"
        )
    _check_binding(controller, world)
    return controller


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


def single_moves(world: Any, n_cells: int, n_actions: int) -> np.ndarray:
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


def plain(values: Any, kind: type) -> tuple:
    """``values`` as a tuple of plain ``kind`` (int or bool); a tuple of them already is returned as it is."""
    if values.__class__ is tuple and all(v.__class__ is kind for v in values):
        return values
    return tuple(kind(v) for v in values)


def check_before_moving(world: Any, joint: tuple[int, ...], applied: tuple[int, ...], t: int, verified: bool) -> None:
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
    _, collisions = world.joint_step(joint, applied, t)
    if True in collisions:
        raise PreconditionError(
            f"learners {[i for i, c in enumerate(collisions) if c]} would collide at t={t} with the joint action "
            f"{applied} from {joint}, which the controller allows: its model is not this world's (the safety "
            "guarantee's precondition is broken); it was not executed"
        )


def check_moved(
    world: Any,
    joint: tuple[int, ...],
    applied: tuple[int, ...],
    t: int,
    next_joint: tuple[int, ...],
    collisions: tuple[bool, ...],
    moves: list[list[int]],
    goals: tuple[int, ...],
) -> None:
    """After a safe joint action: no collision, one cell per learner, each learner moved by F (or left at its goal)."""
    k = len(joint)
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
    for i, cell in enumerate(joint):
        if cell == DEPARTED:
            continue
        arrival, now = moves[cell][applied[i]], next_joint[i]
        # Without collisions the one step rule moves each learner by F or takes it off at its goal.
        if now != arrival and not (now == DEPARTED and arrival == goals[i]):
            expected, _ = world.joint_step(joint, applied, t)
            raise PreconditionError(
                f"the arena moved from {joint} with {applied} at t={t} to {next_joint}, but the one step rule "
                f"gives {tuple(expected)}: the controllers' model does not describe this arena, so the safety "
                "guarantee does not hold for it"
            )
