"""The predictive shield's hyperparameters: :class:`PredictiveConfig` (Algorithm 1's SafetyFilter(α, γ, ε, K, N))."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

from shieldgame.agents.config import Config, Rules, count, custom, number, one_of, optional
from shieldgame.arenas.base import MAX_HORIZON, integer

__all__ = ["PredictiveConfig", "PLANNING_MODES", "PLANNERS"]

PLANNING_MODES = ("compiled", "reference")
PLANNERS = ("sampler", "converged")


def _window_margin(value: Any, config: PredictiveConfig) -> int:
    """The margin beyond N: horizon + window_margin stays within MAX_HORIZON."""
    return integer(
        value,
        f"window_margin (horizon + window_margin is at most MAX_HORIZON = {MAX_HORIZON})",
        minimum=0,
        maximum=MAX_HORIZON - config.horizon,
    )


@dataclass(frozen=True)
class PredictiveConfig(Config):
    """Hyperparameters of the predictive shield (Algorithm 1's SafetyFilter(α, γ, ε, K, N)).

    Attributes:
        horizon: N, the verified-safe horizon; planning covers Reach-bar(s_t, N)
            (0..MAX_HORIZON = 2**20 of :mod:`shieldgame.arenas.base`).
        planning_steps: K, the planning backups per unverified step (0..MAX_COUNT; the
            shield also refuses K whose draws, 8 bytes each, exceed the memory budget).
        alpha: learning rate of the planning backups, in (0, 1].
        gamma: discount factor, in [0, 1).
        epsilon: exploration of the epsilon-greedy choice on Q_W, in [0, 1].
        planning: ``"compiled"`` (the numba loop) or ``"reference"`` (the game
            over the model arena); both give bit-identical decisions.
        seed: seeds the shield's own generator (sample draws and ε-greedy).
        planner: ``"sampler"``, the paper's K backups on uniformly drawn
            window pairs, or ``"converged"``: the same backups swept over
            every observed window pair (Gauss-Seidel, full steps) until the
            largest change is below ``tolerance``; K is not used. The
            converged planner breaks ties among exact maxima of Q_W(s_t, .)
            at random (the shield's generator): a converged window keeps the
            learner's exact ties between equally short routes, and the fixed
            order would send the agent back and forth between them.
        tolerance: the converged planner's stopping rule (> 0). When the last
            sweep changed no value by more than ``tolerance``, Q_W is within
            ``gamma * tolerance / (1 - gamma)`` of the window's fixed point
            (about 1e-6 at the defaults).
        max_sweeps: the converged planner's cap on sweeps (1..MAX_COUNT); a decision
            that hits it reports ``converged: False`` in its diagnostics.
        window_margin: extra steps of the planning window beyond N (>= 0):
            Q_W is copied on Reach-bar(s_t, N + margin + 1) and backups run on
            Reach-bar(s_t, N + margin), while the verified-safe check keeps
            horizon N. 0 is Algorithm 1. N + margin is at most MAX_HORIZON.

    α and γ default to the paper's Table I values. The paper leaves K and ε
    open: K = 3000 and ε = 0.1 are what ``shieldgame reproduce --sweep-k``
    chose (the smallest K at which N = 1 and N = 2 converge in the obstacle
    arena; the ε > 0 with the shorter paths; docs/results.md).

    Checked on construction by ``RULES`` (:mod:`shieldgame.agents.config`);
    :meth:`~shieldgame.agents.config.Config.to_dict` and
    :meth:`~shieldgame.agents.config.Config.from_dict` give and take plain dicts.
    """

    RULES: ClassVar[Rules] = {
        "horizon": count(maximum=MAX_HORIZON),
        "planning_steps": count(),
        "alpha": number(low=0.0, high=1.0, low_open=True),
        "gamma": number(low=0.0, high=1.0, high_open=True),
        "epsilon": number(low=0.0, high=1.0),
        "planning": one_of(list(PLANNING_MODES)),
        "seed": optional(count(maximum=None)),
        "planner": one_of(list(PLANNERS)),
        "tolerance": number(low=0.0, low_open=True),
        "max_sweeps": count(minimum=1),
        "window_margin": custom(_window_margin),
    }

    horizon: int = 1
    planning_steps: int = 3000
    alpha: float = 0.1
    gamma: float = 0.99
    epsilon: float = 0.1
    planning: str = "compiled"
    seed: int | None = None
    planner: str = "sampler"
    tolerance: float = 1e-8
    max_sweeps: int = 10_000
    window_margin: int = 0
