"""Start states, and why an exact shield cannot start there: the least achievable risk and what would work.

An arena that says where its episodes start (``start_cells``: grid maps,
toy_text worlds) lets a game refuse at construction instead of at ``reset``:
when no start state is in dom(C_0), the exact shield has nothing to promise
from any of them. :func:`unwinnable_message` names each such start with its
least achievable risk of ever entering a hazard (rounded up, from the sound
H = ∞ lower bound of :mod:`shieldgame.risk_values`) and what would work
there: a risk budget at least that large, or a δ-shield with δ at most the
safest action's value. Worlds whose every enabled pair has one successor
have a least risk of 1 outside dom(C_0); a set-valued world without
probabilities has none to name.
"""

from __future__ import annotations

import math
from decimal import ROUND_CEILING, ROUND_FLOOR, Decimal
from typing import Any, Sequence

import numpy as np

from shieldgame.arenas.base import transition_probabilities

__all__ = ["known_starts", "shown", "unwinnable_message", "least_risks_at"]


def known_starts(base: Any) -> tuple[int, ...] | None:
    """The arena's start states (its ``start_cells``), or None when it does not say."""
    cells = getattr(base, "start_cells", None)
    if cells is None:
        return None
    starts = tuple(int(s) for s in np.asarray(cells).reshape(-1))
    return starts or None


def shown(x: float, up: bool) -> str:
    """``x`` with 6 significant digits, rounded up (or down): a bound read from it stays on its side of ``x``."""
    if x == 0.0 or not math.isfinite(x):
        return repr(float(x))
    exact = Decimal(x)
    step = Decimal(1).scaleb(exact.adjusted() - 5)
    value = exact.quantize(step, rounding=ROUND_CEILING if up else ROUND_FLOOR)
    return format(value.normalize(), "f") if -7 < value.adjusted() < 7 else format(value.normalize(), "e")


def least_risks_at(controller: Any, base: Any, states: Sequence[int], t: int = 0) -> tuple[dict[int, float], str]:
    """Each state's least achievable risk (rounded up) and a note on it; empty when the arena has no P.

    The note says when the H = ∞ iteration stopped before certifying its
    gap (the risks are then upper bounds that may be loose by at most it).
    """
    from shieldgame.risk_values import ceil_complement, risk_tables
    from shieldgame.safety_values import DEFAULT_MAX_SWEEPS, DEFAULT_TOLERANCE

    model, spec = controller.model, controller.spec
    try:
        succ, probs = transition_probabilities(base)
    except (TypeError, ValueError):
        return {}, " (the arena gives no transition probabilities, so no least risk can be named)"
    if not np.array_equal(succ, model.successors):
        return {}, " (the arena's probabilities do not match the controller's F, so no least risk can be named)"
    horizon = spec.constant_from
    hazards = np.stack([~spec.safe(k) for k in range(horizon + 1)])
    goal = getattr(base, "goal_mask", None)
    goal = np.zeros(model.n_states, dtype=bool) if goal is None else np.asarray(goal, dtype=bool)
    tables = risk_tables(
        succ,
        probs,
        model.enabled_table & ~model.hazard_transitions,
        hazards,
        goal,
        math.inf,
        DEFAULT_TOLERANCE,
        DEFAULT_MAX_SWEEPS,
    )
    row = tables.w[0, min(t, horizon)]
    note = "" if tables.certified else f" (upper bounds: the H = inf iteration stopped with a gap of {tables.gap:.3g})"
    return {int(s): float(ceil_complement(row[int(s)])) for s in states}, note


def unwinnable_message(
    controller: Any, base: Any, states: Sequence[int], t: int = 0, *, reset: int | None = None
) -> str:
    """Why the exact shield refuses ``states`` at ``t`` (none in dom(C_t)); ``reset``: the state a reset landed on."""
    risks, note = least_risks_at(controller, base, states, t)
    parts = []
    for s in states:
        r = risks.get(int(s))
        if r is None:
            parts.append(f"state {s}")
        elif r >= 1.0:
            parts.append(f"state {s}: least achievable risk 1 (every strategy meets a hazard surely)")
        else:
            parts.append(
                f"state {s}: least achievable risk {shown(r, True)} (a risk budget >= {shown(r, True)}, "
                f"e.g. ShieldedEnv(arena, risk_budget={shown(r, True)}), or a delta-shield with "
                f"delta <= {shown(1.0 - r, False)} would work there)"
            )
    if reset is not None:
        head = (
            f"the reset put the episode in state {reset} at t={t}, which is not in dom(C_{t}): no strategy "
            "surely avoids every hazard from there"
        )
    else:
        head = f"no start state of {base!r} is in dom(C_{t}): no strategy surely avoids every hazard from any of them"
    return (
        f"{head}, so the exact shield has nothing to promise. Starts without a sure strategy: {'; '.join(parts)}{note}."
    )
