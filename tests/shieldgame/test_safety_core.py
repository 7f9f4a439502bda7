"""Example-based tests of the safety core (Σ, S_t, C_t, a_safe, isVerifiedSafe)
and its bad-input errors; the random-world properties are in
``test_safety_properties.py``.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from shieldgame import arenas
from shieldgame.controller import PreconditionError, SafetyController
from shieldgame.model import SafetyModel
from shieldgame.spec import SafetySpec
from tests.helpers.strategies import GridMap, arena_from_map, grid_arrays, grid_controller, grid_maps

UP, DOWN, LEFT, RIGHT, STOP = range(5)


def _model(rows, hazard_transitions=None):
    return SafetyModel(np.array(rows, dtype=np.int64), hazard_transitions)


# A small set-valued system: state 0 --a0--> {1, 2} (2 unsafe), --a1--> {0};
# 1 --a0--> {1}; 2 --a0--> {2}; 3 has no enabled action.
SET_VALUED = [[[1, 2], [0, -1]], [[1, -1], [-1, -1]], [[2, -1], [2, -1]], [[-1, -1], [-1, -1]]]


# ---------------------------------------------------------------------------
# the model


def test_model_operators_on_a_set_valued_system():
    m = _model(SET_VALUED)
    assert m.n_states == 4 and m.n_actions == 2 and m.branching == 2
    assert m.F(0, 0).tolist() == [1, 2]
    assert m.F(1, 1).tolist() == []
    assert m.enabled(0).tolist() == [True, True]
    assert m.enabled(1).tolist() == [True, False]
    assert m.enabled(3).tolist() == [False, False]
    assert np.flatnonzero(m.reach(0, 1)).tolist() == [0, 1, 2]
    assert np.flatnonzero(m.reach(3, 1)).tolist() == []
    assert np.flatnonzero(m.reach(1, 0)).tolist() == [1]
    assert np.flatnonzero(m.reach_bar(3, 5)).tolist() == [3]  # s itself included
    assert np.flatnonzero(m.reach_bar(0, 0)).tolist() == [0]
    inside = np.array([True, True, False, True])
    np.testing.assert_array_equal(
        m.successors_within(inside), [[False, True], [True, False], [False, False], [False, False]]
    )
    only = np.zeros((4, 2), dtype=bool)
    only[0, 1] = True
    assert np.flatnonzero(m.post(np.array([True, False, False, False]), only)).tolist() == [0]


def test_model_accepts_a_two_dimensional_deterministic_table():
    m = SafetyModel(np.array([[1, 0], [1, 1]]))
    assert m.branching == 1
    assert m.F(0, 0).tolist() == [1]


def test_maximal_controller_on_a_set_valued_system():
    safe = np.array([True, True, False, True])
    ctrl = SafetyController(_model(SET_VALUED), SafetySpec.static(safe), fallback=0)
    # 0: a0 may reach the unsafe 2, a1 keeps it at 0; 3 is safe but stuck (no input): not in dom
    np.testing.assert_array_equal(ctrl.domain(0), [True, True, False, False])
    assert ctrl.allowed(0, 0).tolist() == [False, True]
    assert ctrl.a_safe(0, 0, 0) == 1  # fallback 0 is unsafe: the first safe action
    assert ctrl.a_safe(0, 1, 0) == 1
    assert ctrl.a_safe(1, 0, 5) == 0
    with pytest.raises(PreconditionError, match=r"dom\(C_0\)"):
        ctrl.check_start(3, 0)
    with pytest.raises(PreconditionError):
        ctrl.a_safe(2, 0, 0)


def test_hazard_transitions_are_never_allowed():
    # one state, two self-loops; the second is a hazard in itself (a cliff fall)
    m = SafetyModel(np.array([[[0], [0]]]), np.array([[False, True]]))
    ctrl = SafetyController(m, SafetySpec.static(np.array([True])), fallback=1)
    assert ctrl.allowed(0, 0).tolist() == [True, False]
    assert ctrl.a_safe(0, 1, 0) == 0  # the configured fallback (1) is unsafe: first safe action
    only_hazard = SafetyModel(np.array([[[0], [0]]]), np.array([[True, True]]))
    assert not SafetyController(only_hazard, SafetySpec.static(np.array([True])), fallback=0).domain(0).any()


def test_time_varying_controller_backward_from_the_constant_tail():
    # a line 0 - 1 - 2 with actions left/right/stay; 2 is unsafe until t = 2
    succ = np.array([[0, 1, 0], [0, 2, 1], [1, 2, 2]])
    masks = [np.array([True, True, False]), np.array([True, True, False]), np.array([True, True, True])]
    ctrl = SafetyController(SafetyModel(succ), SafetySpec.from_sequence(masks), fallback=2)
    assert ctrl.horizon == 2
    assert not ctrl.allowed(1, 0)[1]  # arriving in 2 at t=1: unsafe
    assert ctrl.allowed(1, 1)[1]  # arriving at t=2: open
    assert ctrl.domain(2).all() and ctrl.domain(100).all()
    assert ctrl.a_safe(1, 1, 0) == 2 and ctrl.a_safe(1, 1, 1) == 1
    assert not ctrl.in_domain(2, 1) and ctrl.in_domain(2, 2)


def test_spec_from_a_callable_constant_from_T():
    spec = SafetySpec(lambda t: np.array([True, t >= 3]), 2, constant_from=3)
    assert spec.safe(0).tolist() == [True, False]
    assert spec.safe(3).tolist() == [True, True]
    assert spec.safe(10**6).tolist() == [True, True]
    with pytest.raises(ValueError):
        spec.safe(0)[0] = False  # read-only


def test_default_fallback_is_stop_then_first_safe_action():
    # 1x3 corridor; right end hazard. Stop is safe in 0 and 1.
    grid = GridMap(("S.X",))
    ctrl = grid_controller(grid)
    assert ctrl.a_safe(1, RIGHT, 0) == STOP
    assert ctrl.fallback_action(0, 0) == STOP
    # stop unsafe: a cell next to a gate that closes... instead a gate cell that
    # is free at t=0 is impossible, so use a set-valued model where stop is unsafe
    succ = np.zeros((2, 5, 1), dtype=np.int64)
    succ[0, :, 0] = [1, 0, 1, 1, 1]  # only "down" stays in 0; stop goes to the unsafe 1
    succ[1, :, 0] = 1
    ctrl = SafetyController(SafetyModel(succ), SafetySpec.static(np.array([True, False])))
    assert ctrl.allowed(0, 0).tolist() == [False, True, False, False, False]
    assert ctrl.a_safe(0, UP, 0) == DOWN
    assert ctrl.fallback_action(0, 0) == DOWN


def test_is_verified_safe_examples():
    # line 0 - 1 - 2 - 3, 3 unsafe; actions left, right, stay
    succ = np.array([[0, 1, 0], [0, 2, 1], [1, 3, 2], [2, 3, 3]])
    ctrl = SafetyController(SafetyModel(succ), SafetySpec.static(np.array([True, True, True, False])), fallback=2)
    right = np.ones(4, dtype=np.int64)
    assert ctrl.is_verified_safe(right, 0, 0, 0)  # 0 -> 1
    assert ctrl.is_verified_safe(right, 0, 0, 1)  # 0 -> 1 -> 2
    assert not ctrl.is_verified_safe(right, 0, 0, 2)  # ... -> 3
    assert not ctrl.is_verified_safe(lambda s: 1, 2, 0, 0)
    assert ctrl.is_verified_safe(lambda s: 2, 2, 0, 50)
    enab = np.zeros((4, 3), dtype=bool)
    enab[:, 0] = enab[:, 2] = True  # left or stay: any of them
    assert ctrl.is_verified_safe(enab, 2, 0, 10)
    enab[1, 1] = True  # from 1 also right -> 2: still safe
    assert ctrl.is_verified_safe(enab, 1, 0, 10)
    enab[2, 1] = True  # from 2 also right -> 3: not safe
    assert ctrl.is_verified_safe(enab, 0, 0, 1)  # 0 -> {0} -> {0}: 2 never reached
    assert not ctrl.is_verified_safe(enab, 1, 0, 1)  # 1 -> {0, 1, 2} -> 3


def test_controller_repr_and_queries_are_read_only():
    ctrl = grid_controller(GridMap(("SG",)))
    assert "SafetyController" in repr(ctrl)
    with pytest.raises(ValueError):
        ctrl.domain(0)[0] = False
    with pytest.raises(ValueError):
        ctrl.safe_action_table(0)[0, 0] = 1
    allowed = ctrl.allowed(0, 0)
    allowed[:] = False  # a copy
    assert ctrl.allowed(0, 0).any()


# ---------------------------------------------------------------------------
# the arenas' grids: the paper's gate, and random maps against the reference arrays


def test_paper_gate_arena_controller():
    env = arenas.make("paper-gate", phase="test")
    ctrl = SafetyController.for_arena(env)
    gate, above = arenas.paper_to_cell(16), arenas.paper_to_cell(10)
    assert ctrl.horizon == 3
    for t in range(3):
        assert not ctrl.in_domain(gate, t)
    assert ctrl.in_domain(gate, 3)
    assert not ctrl.allowed(above, 1)[DOWN]  # would arrive at t=2, gate closed
    assert ctrl.allowed(above, 2)[DOWN]  # arrives at t=3, open
    assert ctrl.a_safe(above, DOWN, 0) == STOP
    assert ctrl.a_safe(above, DOWN, 2) == DOWN
    for s in env.unwrapped.start_cells:
        ctrl.check_start(int(s), 0)


_ARENA_SETTINGS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@_ARENA_SETTINGS
@given(grid=grid_maps())
def test_arena_from_map_matches_reference_arrays(grid: GridMap):
    arena = arena_from_map(grid)
    succ, schedule = grid_arrays(grid)
    np.testing.assert_array_equal(SafetyModel.from_arena(arena).successors, succ)
    spec = SafetySpec.from_arena(arena)
    assert spec.constant_from == grid.horizon
    for t in range(grid.horizon + 3):
        np.testing.assert_array_equal(spec.safe(t), ~schedule[min(t, grid.horizon)])
    ctrl, ref = SafetyController.for_arena(arena), grid_controller(grid)
    for t in range(grid.horizon + 2):
        np.testing.assert_array_equal(ctrl.allowed_table(t), ref.allowed_table(t))
    if grid.gate_open:  # the same map as a file with an @gate_open directive
        again = arenas.from_map(grid.text_with_header)
        np.testing.assert_array_equal(SafetySpec.from_arena(again).safe(0), spec.safe(0))


def test_shielded_episodes_in_real_arenas_never_collide():
    """End to end through GridArena.step: random proposals via a_safe, zero collisions."""
    count = {"steps": 0}

    @_ARENA_SETTINGS
    @given(grid=grid_maps(), seed=st.integers(0, 2**32 - 1))
    def run(grid: GridMap, seed: int):
        env = arenas.from_map(grid.text, gate_open=grid.schedule, max_steps=50)
        ctrl = SafetyController.for_arena(env)
        rng = np.random.default_rng(seed)
        for start in grid.starts:
            state, info = env.reset(seed=seed, options={"start": start})
            t = info["t"]
            while True:
                a = ctrl.a_safe(int(state), int(rng.integers(5)), t)
                state, _, terminated, truncated, info = env.step(a)
                t = info["t"]
                count["steps"] += 1
                assert not info["collision"], f"collision at cell {state}, t={t}"
                assert ctrl.in_domain(int(state), t)
                if terminated or truncated:
                    break

    run()
    assert count["steps"] >= 1000, count


# ---------------------------------------------------------------------------
# bad input: ValueError naming the value and what was expected


@pytest.mark.parametrize(
    "table, match",
    [
        (np.zeros((2, 2, 1, 1), dtype=np.int64), r"shape \(S, A, B\).*\(2, 2, 1, 1\)"),
        (np.zeros((0, 2, 1), dtype=np.int64), r"positive sizes.*\(0, 2, 1\)"),
        (np.zeros((2, 0, 1), dtype=np.int64), r"positive sizes"),
        (np.zeros((2, 2, 0), dtype=np.int64), r"positive sizes"),
        (np.zeros((2, 2, 1), dtype=float), r"integers.*float64"),
        (np.zeros((2, 2, 1), dtype=bool), r"integers.*bool"),
        (np.array([[[0], [-2]], [[0], [0]]]), r"-1 or a state in 0\.\.1"),
        (np.array([[[0], [2]], [[0], [0]]]), r"-1 or a state in 0\.\.1"),
        (np.zeros(3, dtype=np.int64), r"shape \(S, A, B\).*\(3,\)"),
    ],
)
def test_malformed_successor_tables(table, match):
    with pytest.raises(ValueError, match=match):
        SafetyModel(table)


def test_model_bad_input():
    m = _model(SET_VALUED)
    with pytest.raises(ValueError, match=r"hazard_transitions must have shape \(4, 2\), got \(4, 3\)"):
        SafetyModel(m.successors, np.zeros((4, 3), dtype=bool))
    for bad in (-1, 4, 1.0, "0"):
        with pytest.raises(ValueError, match=r"state .* is not a state index in 0\.\.3"):
            m.F(bad, 0)
    for bad in (-1, 2):
        with pytest.raises(ValueError, match=rf"action {bad} is not an action index in 0\.\.1"):
            m.F(0, bad)
    for steps in (-1, -10, 1.5, None):
        with pytest.raises(ValueError, match=rf"horizon must be a non-negative integer, got {steps!r}"):
            m.reach(0, steps)
        with pytest.raises(ValueError, match=r"horizon must be a non-negative integer"):
            m.reach_bar(0, steps)
    with pytest.raises(ValueError, match=r"boolean state mask of shape \(4,\), got bool \(3,\)"):
        m.post(np.ones(3, dtype=bool))
    with pytest.raises(ValueError, match=r"boolean state mask of shape \(4,\), got int64"):
        m.post(np.ones(4, dtype=np.int64))
    with pytest.raises(ValueError, match=r"shape \(4, 2\), got \(4, 3\)"):
        m.post(np.ones(4, dtype=bool), np.ones((4, 3), dtype=bool))
    with pytest.raises(ValueError, match=r"boolean state mask of shape \(4,\)"):
        m.successors_within(np.ones(5, dtype=bool))


def test_spec_bad_input():
    with pytest.raises(ValueError, match=r"not constant from T=2: S_3 differs from S_2"):
        SafetySpec(lambda t: np.array([t < 3, True]), 2, constant_from=2)
    with pytest.raises(ValueError, match=r"not constant from T=0"):
        SafetySpec(lambda t: np.array([t % 2 == 0]), 1, constant_from=0)
    with pytest.raises(ValueError, match=r"S_0 must be a mask of shape \(3,\), got shape \(2,\)"):
        SafetySpec(lambda t: np.array([True, True]), 3)
    with pytest.raises(ValueError, match=r"S_1 must be a mask of shape \(2,\), got shape \(3,\)"):
        SafetySpec.from_sequence([np.ones(2, dtype=bool), np.ones(3, dtype=bool)])
    with pytest.raises(ValueError, match=r"S_0 must be boolean, got dtype int64"):
        SafetySpec(lambda t: np.ones(2, dtype=np.int64), 2)
    for T in (-1, 1.5):
        with pytest.raises(ValueError, match=rf"constant_from must be a non-negative integer time step, got {T!r}"):
            SafetySpec(lambda t: np.ones(2, dtype=bool), 2, constant_from=T)
    with pytest.raises(ValueError, match=r"at least one safe set"):
        SafetySpec.from_sequence([])
    spec = SafetySpec.static(np.ones(2, dtype=bool))
    with pytest.raises(ValueError, match=r"time step must be a non-negative integer, got -1"):
        spec.safe(-1)


def test_controller_bad_input():
    m = _model(SET_VALUED)
    spec = SafetySpec.static(np.array([True, True, False, True]))
    with pytest.raises(ValueError, match=r"specification has 3 states, the model 4"):
        SafetyController(m, SafetySpec.static(np.ones(3, dtype=bool)))
    # the default fallback is stop where a world has it, else the first action
    assert SafetyController(m, spec).fallback == 0
    with pytest.raises(ValueError, match=r"fallback action 7 is not an action index"):
        SafetyController(m, spec, fallback=7)
    with pytest.raises(ValueError, match=r"fallback must be an action index or a callable, got 'stop'"):
        SafetyController(m, spec, fallback="stop")
    bad_fb = SafetyController(m, spec, fallback=lambda s, t, allowed: 0)
    with pytest.raises(ValueError, match=r"returned 0 at state 0, t=0, which is not in C_t\(s\) = \[1\]"):
        bad_fb.a_safe(0, 0, 0)
    ctrl = SafetyController(m, spec, fallback=0)
    for t in (-1, 0.5):
        with pytest.raises(ValueError, match=rf"time step must be a non-negative integer, got {t!r}"):
            ctrl.domain(t)
    with pytest.raises(ValueError, match=r"state 9 is not a state index in 0\.\.3"):
        ctrl.allowed(9, 0)
    with pytest.raises(ValueError, match=r"horizon must be a non-negative integer, got -1"):
        ctrl.is_verified_safe(np.zeros(4, dtype=np.int64), 0, 0, -1)
    with pytest.raises(ValueError, match=r"policy must be an action table \(4,\).*got shape \(3,\)"):
        ctrl.is_verified_safe(np.zeros(3, dtype=np.int64), 0, 0, 1)
    with pytest.raises(ValueError, match=r"policy chose an action outside 0\.\.1: \[5\]"):
        ctrl.is_verified_safe(lambda s: 5, 0, 0, 1)


@pytest.mark.parametrize("action", [-1, 2, 99])
def test_a_safe_rejects_out_of_range_actions(action):
    """An out-of-range proposal is bad input (DESIGN: nothing fails silently), not a silent fallback."""
    ctrl = SafetyController(_model(SET_VALUED), SafetySpec.static(np.array([True, True, False, True])), fallback=0)
    with pytest.raises(ValueError, match=rf"action {action} is not an action index in 0\.\.1"):
        ctrl.a_safe(0, action, 0)
