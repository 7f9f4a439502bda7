"""The planning phase of Algorithm 1 (lines 7-15), compiled and by the book: one import for its parts.

At a state s_t whose proposal is not verified safe, the predictive shield
copies the learner's Q over the window Reach-bar(s_t, N+1) into Q_W (line 8),
then makes K planning backups on pairs drawn uniformly from the sample model's
observed pairs with state in Reach-bar(s_t, N) (lines 9-14), each corrected by
a_safe at the frozen time t, and chooses ε-greedily on Q_W (line 14); a_safe
corrects the choice (line 15). The parts, one idea a module:

* :mod:`shieldgame.window`: the window (:func:`~shieldgame.window.window_parts`, :class:`~shieldgame.window.Window`);
* :mod:`shieldgame.planners`: the compiled planners (:func:`~shieldgame.planners.plan_compiled`,
  :func:`~shieldgame.planners.plan_converged`) and a phase's result (:class:`~shieldgame.planners.PlanResult`);
* :mod:`shieldgame.compiled_decision`: the whole decision in one compiled
  call (:func:`~shieldgame.compiled_decision.one_call_decision` with its
  :class:`~shieldgame.compiled_decision.OneCallWorkspace`,
  :func:`~shieldgame.compiled_planning.plan_and_choose`), and :mod:`shieldgame.warm_up` that compiles it;
* :mod:`shieldgame.reference_planning`: the reference, by the book
  (:func:`~shieldgame.reference_planning.window_by_masks`,
  :func:`~shieldgame.reference_planning.plan_by_game`), the tests' oracle.

Fed the same sample indices, the compiled and the reference planning produce
bit-identical Q_W; a planning phase's outcome is a :class:`~shieldgame.planners.PlanResult` either way.
"""

from __future__ import annotations

from shieldgame.compiled_decision import (
    GROW,
    NOT_FAST,
    PLANNED,
    VERIFIED,
    DecisionOutcome,
    OneCallWorkspace,
    one_call_decision,
    planned_result,
)
from shieldgame.compiled_decision import _one_call_kernel as one_call_kernel
from shieldgame.compiled_planning import PlannedChoice, PlanningSettings, plan_and_choose
from shieldgame.kernel_args import model_arrays
from shieldgame.planners import Convergence, LocalQ, PlanResult, convergence_of, plan_compiled, plan_converged
from shieldgame.reference_planning import pairs_by_mask, plan_by_game, sweep_by_game, window_by_masks
from shieldgame.warm_up import warm_up, warm_up_one_call
from shieldgame.window import Window, WindowParts, reach_window, window, window_parts

# The compiled loops (reach_window, one_call_kernel), the status codes (VERIFIED, PLANNED, GROW,
# NOT_FAST) and model_arrays stay importable from here, outside the public names.
__all__ = [
    "Window",
    "WindowParts",
    "window",
    "window_parts",
    "window_by_masks",
    "plan_compiled",
    "plan_converged",
    "Convergence",
    "PlanResult",
    "PlannedChoice",
    "PlanningSettings",
    "LocalQ",
    "plan_and_choose",
    "plan_by_game",
    "sweep_by_game",
    "pairs_by_mask",
    "warm_up",
    "warm_up_one_call",
    "OneCallWorkspace",
    "DecisionOutcome",
    "one_call_decision",
    "planned_result",
    "convergence_of",
]

_INTERNAL = (GROW, NOT_FAST, PLANNED, VERIFIED, model_arrays, one_call_kernel, reach_window)
