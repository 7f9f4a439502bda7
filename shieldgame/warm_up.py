"""Compile a shield's loops when it is built, on scratch data, so no decision it times pays for compilation.

numba compiles a loop at its first call (about 15 s for all of them on a
fresh install, a fraction of a second when its on-disk cache is warm).
:func:`warm_up` compiles the verified-safe check, the window and the
shield's planner (and, for a shield that decides in two calls,
:func:`~shieldgame.compiled_planning.plan_and_choose`);
:func:`warm_up_one_call` compiles
:func:`~shieldgame.compiled_decision.one_call_decision`. Neither changes
the controller or the model, nor draws from a shield's generator.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from shieldgame.bitgen import MAX_BOUND, generator_handle
from shieldgame.compiled_decision import OneCallWorkspace, one_call_decision
from shieldgame.compiled_planning import PlanningSettings, plan_and_choose
from shieldgame.kernel_args import model_arrays
from shieldgame.planners import plan_compiled, plan_converged
from shieldgame.window import Window, window

__all__ = ["warm_up", "warm_up_one_call"]


def warm_up(controller: Any, model: Any, horizon: int, planner: str = "sampler", two_calls: bool = True) -> None:
    """Compile the loops a planning decision runs, for these arrays' types, on scratch data.

    numba compiles a loop at its first call (about 15 s for all of them on a
    fresh install, a fraction of a second when its on-disk cache is warm); a
    shield calls this when it is built, so no decision it times pays for
    compilation. ``planner`` is the shield's (``"sampler"``: :func:`~shieldgame.planners.plan_compiled`,
    ``"converged"``: :func:`~shieldgame.planners.plan_converged`); ``two_calls`` compiles the
    verified-safe check followed by :func:`~shieldgame.compiled_planning.plan_and_choose` too (a shield
    that decides in :func:`~shieldgame.compiled_decision.one_call_decision` compiles that with
    :func:`warm_up_one_call`). Nothing of
    ``controller`` or ``model`` is changed.
    """
    domain = np.flatnonzero(controller.allowed_table(0).any(axis=1))
    if len(domain) == 0:  # nothing is safe: the shield will refuse every start, and never plan
        return
    state = int(domain[0])
    values = np.zeros((controller.n_states, controller.n_actions), dtype=np.float64)
    controller.is_verified_safe_greedy(values, state, 0, 0, int(horizon))
    win = window(controller, model, state, 0, int(horizon))
    # One pair, one draw: enough for the kernel to be compiled (an unobserved pair is skipped).
    scratch = Window(
        state,
        0,
        int(horizon),
        win.reach_n,
        win.reach_n1,
        win.local_states,
        win.local_states[:1].copy(),
        np.zeros(1, dtype=np.int64),
    )
    q_w = np.zeros((len(win.local_states), controller.n_actions), dtype=np.float64)
    if planner == "converged":
        plan_converged(q_w, scratch, controller, model, 0.99, 1.0, 1)
    else:
        plan_compiled(q_w, scratch, np.zeros(1, dtype=np.int64), controller, model, 0.1, 0.99)
    if two_calls and controller.n_states * controller.n_actions <= MAX_BOUND:  # check, then plan_and_choose
        scratch_rng = np.random.default_rng(0)  # its own generator: the shield's draws are not touched
        settings = PlanningSettings(int(horizon), planner, 1, 0.1, 0.99, 0.0, 1.0, 1)
        plan_and_choose(values, controller, model, state, 0, settings, scratch_rng, generator_handle(scratch_rng))


def warm_up_one_call(controller: Any, model: Any, settings: PlanningSettings, verify_horizon: int) -> None:
    """Compile :func:`~shieldgame.compiled_decision.one_call_decision` for these arrays' types.

    It runs on scratch values and a scratch generator. ``controller`` is the
    exact one (a :class:`~shieldgame.SafetyController` whose
    ``verification_tables()`` hold a_safe layers); nothing of it or of
    ``model`` is changed, and no shield's generator is drawn from.
    """
    domain = np.flatnonzero(controller.allowed_table(0).any(axis=1))
    if len(domain) == 0:
        return
    arrays = model_arrays(model, controller.n_states, controller.n_actions)
    scratch = OneCallWorkspace(settings, verify_horizon)
    scratch.use(np.random.default_rng(0))  # its own generator: the shield's draws are not touched
    tables = controller.verification_tables()
    values = np.zeros((controller.n_states, controller.n_actions), dtype=np.float64)
    one_call_decision(
        values,
        controller.model.successors,
        tables.safe_actions,
        tables.layer_of,
        tuple(arrays),
        scratch,
        int(domain[0]),
        0,
        0,
    )
