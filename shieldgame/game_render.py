"""The games' frames: the arena's own text or picture, with what the learners proposed and the shields applied.

The two-player game (:class:`shieldgame.game.raw_env`) renders through
:func:`text_frame` and :func:`picture_frame`, the k-learner game
(:class:`shieldgame.multi_game.raw_multi_env`) through
:func:`multi_text_frame`; they read the game's state and its last step only.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from shieldgame.protocol import SHIELD
from shieldgame.seats import DEPARTED

__all__ = ["text_frame", "picture_frame", "multi_text_frame"]


def text_frame(game: Any) -> str:
    """Text frame: the arena's map, then what the learner proposed and the shield applied."""
    base = getattr(game.arena, "unwrapped", game.arena)
    s, t, names = game.state_index, game.t, game.action_names
    pending = game.agent_selection == SHIELD and game.proposed is not None
    if hasattr(base, "render_ansi"):
        text = base.render_ansi(s, t, proposed=game.proposed) if pending else base.render_ansi(s, t)
    else:
        text = f"state={s}  t={t}\n"
    if pending:
        text += (
            f"t={t}: learner proposed {_name(names, game.proposed)}; shield to move "
            f"(C_t(s) = {_names(names, game.safe_mask())})\n"
        )
    elif game.last_step is not None:
        step = game.last_step
        verdict = "intervened" if step["intervened"] else "passed"
        text += (
            f"t={step['t']} at {step['state']}: proposed {_name(names, step['proposed'])}, applied "
            f"{_name(names, step['applied'])} "
            f"({verdict}{', verified safe' if step['verified_safe'] else ', NOT in C_t(s)'}"
            f"{', COLLISION' if step['collision'] else ''})\n"
        )
    return text


def picture_frame(game: Any) -> np.ndarray:
    """uint8 picture: the arena's own, with the proposed (orange) and applied (purple) arrows.

    The arrows are drawn on arenas laid out as grids (``cols``) for the
    actions whose names are moves (up, down, left, right, stop), whatever
    their indices: grid maps and toy_text worlds (drawn by gymnasium's own
    renderer). A heading-based world (MiniGrid's turns) gets no arrows.
    """
    base = getattr(game.arena, "unwrapped", game.arena)
    if not hasattr(base, "render_rgb"):
        raise ValueError(f"the arena {base!r} has no render_rgb(); rgb_array rendering needs one")
    frame = base.render_rgb(game.state_index, game.t)
    if game.agent_selection == SHIELD and game.proposed is not None:
        return _overlay(base, game.action_names, frame, game.state_index, game.proposed, None)
    if game.last_step is not None:
        # Arrows start at the cell the step was decided in, so they point
        # from where the agent was; the disc shows where it is now.
        step = game.last_step
        return _overlay(base, game.action_names, frame, step["state"], step["proposed"], step["applied"])
    return frame


def _overlay(
    base: Any, names: tuple[str, ...], frame: np.ndarray, state: int, proposed: int | None, applied: int | None
) -> np.ndarray:
    """``frame`` with the arrows of the actions that are grid moves (by the arena's action names)."""
    from shieldgame.arenas.base import ACTION_NAMES as MOVE_NAMES
    from shieldgame.arenas.render import overlay_actions

    cols = getattr(base, "cols", None)
    if not cols:
        return frame

    def move(a: int | None) -> int | None:
        name = None if a is None else _name(names, a)
        return MOVE_NAMES.index(name) if name in MOVE_NAMES else None

    proposed, applied = move(proposed), move(applied)
    if proposed is None and applied is None:
        return frame
    cell_px = int(getattr(base, "cell_px", None) or frame.shape[1] // int(cols))
    return overlay_actions(frame, state, proposed=proposed, applied=applied, cols=int(cols), cell_px=cell_px)


def _name(names: tuple[str, ...], a: int | None) -> str:
    if a is None:
        return "-"
    return names[a] if 0 <= a < len(names) else str(a)


def _names(names: tuple[str, ...], mask: np.ndarray) -> str:
    return "{" + ", ".join(_name(names, int(a)) for a in np.flatnonzero(mask)) + "}"


def multi_text_frame(game: Any) -> str:
    """The k-learner game's text frame: the world's map (when it draws one), then this cycle's moves or the last step's."""
    world = game._world
    if hasattr(world, "render_ansi"):
        try:
            text = world.render_ansi(game.joint, game.t)
        except TypeError:
            text = world.render_ansi()
    else:
        text = f"joint={game.joint}  t={game.t}\n"
    names = game.action_names
    if any(p != DEPARTED for p in game.proposals):
        return text + (
            f"t={game.t}: proposed {_joint_names(names, game.proposals)}, "
            f"answered {_joint_names(names, game.answers)}\n"
        )
    step = game.last_step
    if step is None:
        return text
    collided = [i for i, c in enumerate(step["collisions"]) if c]
    return text + (
        f"t={step['t']} at {step['joint']}: proposed {_joint_names(names, step['joint_proposed'])}, applied "
        f"{_joint_names(names, step['joint_applied'])}{'' if step['verified_safe'] else ' (NOT safe)'}"
        f"{' COLLISION ' + str(collided) if collided else ''}\n"
    )


def _joint_names(names: tuple[str, ...], actions: Any) -> str:
    return (
        "(" + ", ".join("-" if a == DEPARTED else (names[a] if 0 <= a < len(names) else str(a)) for a in actions) + ")"
    )
