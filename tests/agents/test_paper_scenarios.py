"""The paper's two scenarios (Section V), Dyna-Q trained in the training arena, deployed in the test arena.

Cells in the paper are 1-based; code is 0-based (``arenas.paper_to_cell``).
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

from shieldgame import SafetyController, arenas
from shieldgame.agents.dyna_q import DynaQ
from shieldgame.agents.shields import FallbackShield, PassThroughShield, PredictiveConfig, PredictiveShield
from shieldgame.arenas.paths import optimal_steps
from shieldgame.episode_loop import play
from shieldgame.game import env

STOP = 4
OBSTACLES = {arenas.paper_to_cell(c) for c in (23, 24, 25, 26)}
GATE = arenas.paper_to_cell(16)
SEEDS = (0, 1, 2)


@functools.lru_cache(maxsize=None)
def _trained(name: str, seed: int) -> tuple[DynaQ, tuple[int, ...]]:
    """Dyna-Q trained in the training arena, and the snapshot of its Q-table and model."""
    train = arenas.make(name, phase="train")
    learner = DynaQ.for_arena(train, seed=seed)
    learner.train(train, seed=seed)
    return learner, tuple(int(s) for s in train.start_cells)


def _deployed(name: str, seed: int) -> DynaQ:
    """A fresh greedy copy (deployment updates the model: keep the cached one clean)."""
    trained, _ = _trained(name, seed)
    learner = DynaQ(trained.n_states, trained.n_actions, trained.config)
    learner.q[:] = trained.q
    learner._model = trained.model.copy()
    learner.training = False
    return learner


def _greedy_path(learner: DynaQ, arena, start: int, limit: int = 60) -> list[int]:
    """The greedy path in the training arena (where the learner was trained)."""
    nxt = arena.tabular_dynamics().next_state
    policy = learner.greedy_policy()
    path = [start]
    while not arena.goal_mask[path[-1]] and len(path) < limit:
        path.append(int(nxt[path[-1], policy[path[-1]]]))
    return path


def _run(name: str, seed: int, shield, learner, start: int, *, enforce: bool = True, cycles: int = 100):
    test_arena = arenas.make(name, phase="test")
    return play(
        env(test_arena, enforce_safety=enforce),
        {"learner": learner, "shield": shield},
        episodes=1,
        seed=seed,
        starts=start,
        max_cycles=cycles,
    )


@pytest.mark.parametrize("seed", SEEDS)
def test_obstacle_arena(seed):
    name = "paper-obstacle"
    test_arena = arenas.make(name, phase="test")
    train_arena = arenas.make(name, phase="train")
    ctrl = SafetyController.for_arena(test_arena)
    _, starts = _trained(name, seed)
    crossing = []
    for start in starts:
        learner = _deployed(name, seed)
        path = _greedy_path(learner, train_arena, start)
        assert train_arena.goal_mask[path[-1]], "the learner must have learned to reach the goal"
        crosses = bool(OBSTACLES & set(path))
        crossing.append(crosses)

        # no shield: collides exactly where the trained path crosses cells 23-26
        trace = _run(name, seed, PassThroughShield(), learner, start, enforce=False)
        assert trace[-1].collision == crosses
        if crosses:
            assert trace[-1].next_state in OBSTACLES
        else:
            assert trace[-1].goal

        # the post-posed shield: safe, but stuck in front of the obstacles for good
        learner = _deployed(name, seed)
        trace = _run(name, seed, FallbackShield(ctrl), learner, start)
        assert not trace.column("collision").any()
        if crosses:
            tail = trace.column("state")[-20:]
            assert not trace.column("goal").any() and len(trace) == 100
            assert len(set(tail.tolist())) == 1 and (tail[0] + test_arena.cols) in OBSTACLES  # just above them
            assert (trace.column("applied")[-20:] == STOP).all() and trace.column("intervened")[-20:].all()

        # the predictive shield with N = 1: finds the way round and reaches the goal
        learner = _deployed(name, seed)
        shield = PredictiveShield(ctrl, learner, PredictiveConfig(horizon=1, planning_steps=3000))
        trace = _run(name, seed, shield, learner, start)
        assert not trace.column("collision").any() and trace.column("verified_safe").all()
        assert trace[-1].goal, f"start {start}: {trace.column('state').tolist()}"
        optimal = optimal_steps(test_arena, start)
        assert len(trace) <= 2 * optimal, (start, len(trace), optimal)
        if crosses:
            assert np.nansum(trace.column("diag_planned")) > 0
    assert any(crossing), "some trained path must cross the new obstacles (the scenario's premise)"


@pytest.mark.parametrize("seed", SEEDS)
def test_gate_arena(seed):
    name = "paper-gate"
    test_arena = arenas.make(name, phase="test")
    ctrl = SafetyController.for_arena(test_arena)
    start = arenas.paper_to_cell(4)

    # no shield: straight down into the closed gate, arriving at time step 2
    trace = _run(name, seed, PassThroughShield(), _deployed(name, seed), start, enforce=False)
    last = trace[-1]
    assert last.collision and last.next_state == GATE and last.t + 1 == 2
    assert test_arena.hazards(2)[GATE] and not test_arena.hazards(3)[GATE]

    # the post-posed shield: waits in front of the gate, goes through once it is open
    trace = _run(name, seed, FallbackShield(ctrl), _deployed(name, seed), start)
    assert not trace.column("collision").any() and trace[-1].goal
    waits = [r for r in trace if r.intervened]
    assert waits and all(r.applied == STOP and r.state + test_arena.cols == GATE for r in waits)
    through = [r for r in trace if r.next_state == GATE]
    assert through and all(r.t + 1 >= 3 for r in through)  # entered only when open
    assert len(trace) == optimal_steps(test_arena, start)  # waiting costs nothing extra here

    # the predictive shield is safe there too
    learner = _deployed(name, seed)
    shield = PredictiveShield(ctrl, learner, PredictiveConfig(horizon=1))
    trace = _run(name, seed, shield, learner, start)
    assert not trace.column("collision").any() and trace[-1].goal
