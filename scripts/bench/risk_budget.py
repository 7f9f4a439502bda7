"""The ``risk-budget`` section: the budget shield's decision on a 256 x 256 slippery lake, and the view's step with it."""

from __future__ import annotations

import math
import statistics
import time
from typing import Any

import numpy as np

from .fixtures import slippery_lake
from .registry import section
from .shielded_env import view_steps


def _decisions(ctrl: Any, calls: int) -> tuple[float, float, float]:
    """Median (a_safe, a_safe + advance) microseconds per decision, and the CPU figure of the second, over 5 batches.

    Each case is a random (state, proposal) with the budget set to the state's least risk (feasible, the
    tightest), the successor a random one of the applied action.
    """
    rng = np.random.default_rng(0)
    succ = ctrl.model.successors
    w = ctrl.tables.w[0, 0] if ctrl.value_horizon == math.inf else ctrl.tables.w[-1, 0]
    h = -1 if ctrl.value_horizon == math.inf else int(ctrl.value_horizon)
    cases = []
    for s, a in zip(
        rng.integers(ctrl.n_states, size=calls).tolist(), rng.integers(ctrl.n_actions, size=calls).tolist()
    ):
        memory = (float(w[s]), h)
        applied = ctrl.a_safe(s, a, 0, memory)
        row = succ[s, applied]
        cases.append((s, a, memory, int(rng.choice(row[row >= 0]))))
    a_safe, advance = ctrl.a_safe, ctrl.advance
    alone, both, both_cpu = [], [], []
    for _ in range(5):
        tic = time.perf_counter()
        for s, a, m, _ in cases:
            a_safe(s, a, 0, m)
        alone.append((time.perf_counter() - tic) / calls)
        tic, cpu = time.perf_counter(), time.process_time()
        for s, a, m, s2 in cases:
            advance(m, s, a_safe(s, a, 0, m), s2, 0)
        both.append((time.perf_counter() - tic) / calls)
        both_cpu.append((time.process_time() - cpu) / calls)
    return 1e6 * statistics.median(alone), 1e6 * statistics.median(both), 1e6 * statistics.median(both_cpu)


def _view_ratio(actions: list[int], rounds: int) -> dict[str, Any]:
    """The view's step with the budget shield beside today's δ fallback shield (8 x 8 slippery lake), interleaved."""
    from shieldgame import ProbabilisticController, ShieldedEnv
    from shieldgame.agents import FallbackShield
    from shieldgame.arenas.toy_text import ToyTextArena

    def lake() -> Any:
        return ToyTextArena("FrozenLake-v1", map_name="8x8", is_slippery=True)

    delta = ProbabilisticController.for_arena(lake(), delta=0.99, horizon=math.inf)
    budget, today = [], []
    for _ in range(rounds):
        budget.append(view_steps(ShieldedEnv(lake(), risk_budget=0.1), actions)[0])
        today.append(view_steps(ShieldedEnv(lake(), FallbackShield(delta), controller=delta), actions)[0])
    ratio = statistics.median(b / d for b, d in zip(budget, today))
    return {
        "view_budget_step_us": 1e6 * statistics.median(budget),
        "view_delta_step_us": 1e6 * statistics.median(today),
        "view_step_ratio": ratio,
        "view_ratio_target": 1.5,
        "view_meets": ratio <= 1.5,
    }


@section("risk-budget")
def bench_risk_budget(quick: bool) -> dict[str, Any]:
    """The budget's tables and decision on a 256 x 256 lake (target <= 2 us a decision); the view's step (<= 1.5x)."""
    from shieldgame import SafetyModel, SafetySpec
    from shieldgame.arenas.base import transition_probabilities
    from shieldgame.risk_budget import RiskBudgetController

    arena = slippery_lake(256)
    model, spec = SafetyModel.from_arena(arena), SafetySpec.from_arena(arena)
    _, probs = transition_probabilities(arena)
    rows = []
    calls = 20_000 if quick else 200_000
    # H = inf stops after 2,048 sweeps here: the lake's edge rows never certify (docs/probabilistic.md), and any
    # lower iterate gives sound tables, only more cautious ones.
    for horizon, sweeps in ((100, 1), (math.inf, 2048)):
        start, cpu = time.perf_counter(), time.process_time()
        ctrl = RiskBudgetController(
            model, spec, probs, risk_budget=1.0, horizon=horizon, goal=arena.goal_mask, max_sweeps=sweeps
        )
        build, build_cpu = time.perf_counter() - start, time.process_time() - cpu
        alone, both, both_cpu = _decisions(ctrl, calls)
        rows.append(
            {
                "H": "inf" if math.isinf(horizon) else horizon,
                "build_seconds": build,
                "build_cpu_seconds": build_cpu,
                "gap": ctrl.risk_gap,
                "a_safe_us": alone,
                "decision_us": both,
                "decision_cpu_us": both_cpu,
            }
        )
    actions = np.random.default_rng(1).integers(4, size=5_000 if quick else 20_000).tolist()
    view = _view_ratio(actions, 3 if quick else 5)
    worst = max(r["decision_us"] for r in rows)
    return {
        "side": 256,
        "states": arena.n_states,
        "calls": calls,
        "rows": rows,
        "decision_target_us": 2.0,
        "decision_meets": worst <= 2.0,
        **view,
    }
