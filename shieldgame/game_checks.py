"""The shield game's checks: the options both games take, reset's options, a controller's or shield's arena.

:func:`game_options` checks the options the one-learner game
(:class:`shieldgame.game.raw_env`) and the k-learner game
(:class:`shieldgame.multi_game.raw_multi_env`) share, before either builds
anything; bad input raises ``ValueError`` or ``TypeError`` naming it.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any, NamedTuple

from shieldgame.arenas.base import MAX_COUNT, boolean, integer, real
from shieldgame.arenas.fingerprint import arena_fingerprint, has_safety_model

__all__ = [
    "GameOptions",
    "game_options",
    "reset_options",
    "check_controller_for_arena",
    "check_shield_for_game",
    "arena_collision_reward",
    "DEFAULT_COLLISION_PENALTY",
]

#: A shield's reward for a collision when the arena names no collision reward (the paper's Table I value).
DEFAULT_COLLISION_PENALTY = -50.0


class GameOptions(NamedTuple):
    """The checked options every shield game takes."""

    enforce_safety: bool
    intervention_cost: float
    collision_penalty: float
    render_mode: str | None
    max_cycles: int | None


def game_options(
    *,
    enforce_safety: Any,
    intervention_cost: Any,
    collision_penalty: Any,
    render_mode: Any,
    max_cycles: Any,
    render_modes: Sequence[str],
    collision_default: Callable[[], Any],
) -> GameOptions:
    """The options shared by both shield games, checked (ValueError or TypeError naming the bad one).

    ``collision_penalty=None`` is ``collision_default()`` (the arena's own
    collision reward), or :data:`DEFAULT_COLLISION_PENALTY` when that is
    None too; ``render_modes`` are the game's own.
    """
    enforce_safety = boolean(enforce_safety, "enforce_safety")
    if max_cycles is not None:
        max_cycles = integer(max_cycles, "max_cycles", minimum=1, maximum=MAX_COUNT)
    cost = real(intervention_cost, "intervention_cost", low=0.0)
    if collision_penalty is None:
        collision_penalty = collision_default()
        if collision_penalty is None:
            collision_penalty = DEFAULT_COLLISION_PENALTY
    penalty = real(collision_penalty, "collision_penalty")
    if render_mode is not None and render_mode not in render_modes:
        raise ValueError(f"render_mode must be None or one of {list(render_modes)}, got {render_mode!r}")
    return GameOptions(enforce_safety, cost, penalty, render_mode, max_cycles)


def arena_collision_reward(base: Any) -> float | None:
    """The collision reward a one-learner arena names (its own, else its tabular dynamics'), or None."""
    for source in (base, getattr(base, "tabular_dynamics", lambda: None)()):
        value = getattr(source, "collision_reward", None)
        if value is not None:
            return float(value)
    return None


def reset_options(options: Any) -> dict[str, Any]:
    """A copy of ``reset``'s ``options`` (None: no options); anything but a mapping raises ``TypeError`` naming it."""
    if options is None:
        return {}
    if not isinstance(options, Mapping):
        raise TypeError(
            f"options must be a dict of reset options (e.g. {{'start': 9}}) or None, got {options!r} "
            f"({type(options).__name__})"
        )
    return dict(options)


def check_controller_for_arena(controller: Any, arena: Any) -> None:
    """Raise ValueError unless ``controller`` was synthesised for ``arena`` (same fingerprint).

    The fingerprint (:mod:`shieldgame.arenas.fingerprint`) covers F, the
    hazard schedule and the transition hazards, so a controller of another
    phase of the same-sized world is refused. An arena that does not describe
    its safety model (a model arena, a plain gymnasium env) has nothing to
    compare with; the controller given for it is taken as it is.
    """
    base = getattr(arena, "unwrapped", arena)
    if not has_safety_model(base):
        return
    own = getattr(controller, "fingerprint", None)
    if not isinstance(own, str):
        raise ValueError(
            f"{type(controller).__name__} has no fingerprint, so it cannot be checked against the arena {base!r}; "
            "give it a ``fingerprint`` attribute (shieldgame.arenas.fingerprint.arena_fingerprint of its arena)"
        )
    expected = arena_fingerprint(base)
    if own != expected:
        raise ValueError(
            f"the controller was not synthesised for the arena {base!r}: its fingerprint {own[:12]}... differs from "
            f"the arena's {expected[:12]}... (F, the hazard schedule or the transition hazards differ, for example a "
            "controller of another phase); build it for this arena, e.g. SafetyController.for_arena(arena)"
        )


def check_shield_for_game(game: Any, shield: Any) -> None:
    """Raise ValueError if ``shield`` decides with a controller that was not synthesised for the game's arena.

    A shield without a ``controller`` (the pass-through one, a third-party
    player) is not checked: the game's own mask refuses what it must.
    """
    raw = getattr(game, "unwrapped", game)
    theirs = getattr(shield, "controller", None)
    ours = getattr(raw, "controller", None)
    if theirs is None or theirs is ours or ours is None or not has_safety_model(raw.arena):
        return
    # The game's controller was built for its arena or checked against it: compare with that.
    own, expected = getattr(theirs, "fingerprint", None), ours.fingerprint
    if own != expected:
        base = getattr(raw.arena, "unwrapped", raw.arena)
        raise ValueError(
            f"the shield's controller was not synthesised for the arena {base!r}: its fingerprint "
            f"{str(own)[:12]}... differs from the arena's {expected[:12]}... (F, the hazard schedule or the transition "
            "hazards differ, for example a controller of another phase); build the shield over this arena's controller"
        )
