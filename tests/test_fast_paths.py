"""The fast paths give the same answers as the straightforward full-mask code they replace.

Equality only, never timing (timings live in ``scripts/bench.py``). Each
reference below is the previous implementation, kept here verbatim in spirit:
world-sized boolean masks pushed forward by ``post``.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import arenas
from shieldgame import SafetyController
from shieldgame.model import SafetyModel
from shieldgame.planning import reach_window
from tests.strategies import grid_controller, grid_maps, transition_systems


# ---------------------------------------------------------------------------
# the references: full-size masks, as in the paper's pseudo-code
# ---------------------------------------------------------------------------
def post_full(model: SafetyModel, states: np.ndarray, actions: np.ndarray | None = None) -> np.ndarray:
    rows = model.successors[states]
    if actions is not None:
        rows = np.where(actions[states][:, :, None], rows, -1)
    out = np.zeros(model.n_states, dtype=bool)
    flat = rows.ravel()
    out[flat[flat >= 0]] = True
    return out


def reach_full(model: SafetyModel, state: int, steps: int) -> np.ndarray:
    current = np.zeros(model.n_states, dtype=bool)
    current[state] = True
    for _ in range(steps):
        current = post_full(model, current)
    return current


def reach_bar_full(model: SafetyModel, state: int, steps: int) -> np.ndarray:
    frontier = np.zeros(model.n_states, dtype=bool)
    frontier[state] = True
    seen = frontier.copy()
    for _ in range(steps):
        frontier = post_full(model, frontier) & ~seen
        if not frontier.any():
            break
        seen |= frontier
    return seen


def verified_safe_full(ctrl: SafetyController, policy, state: int, t: int, horizon: int, calls: list | None = None) -> bool:
    """isVerifiedSafe with world-sized masks (the implementation before the local frontier)."""
    current = np.zeros(ctrl.n_states, dtype=bool)
    current[state] = True
    for i in range(t, t + horizon + 1):
        rows = np.flatnonzero(current)
        if calls is not None:
            calls.append(rows.tolist())
        enab = ctrl._policy_mask(policy, rows)
        if not ctrl.allowed_table(i)[rows][enab].all():
            return False
        full = np.zeros((ctrl.n_states, ctrl.n_actions), dtype=bool)
        full[rows] = enab
        current = post_full(ctrl.model, current, full)
    return True


def safe_action_table_loop(ctrl: SafetyController, t: int) -> np.ndarray:
    """a_safe for every pair, one call at a time."""
    table = np.full((ctrl.n_states, ctrl.n_actions), -1, dtype=np.int64)
    for s in np.flatnonzero(ctrl.domain(t)):
        for a in range(ctrl.n_actions):
            table[s, a] = ctrl.a_safe(int(s), a, t)
    return table


# ---------------------------------------------------------------------------
# Reach operators
# ---------------------------------------------------------------------------
@settings(max_examples=60, deadline=None)
@given(system=transition_systems(), data=st.data())
def test_reach_operators_match_full_masks(system, data):
    model = system.model()
    s = data.draw(st.integers(0, model.n_states - 1))
    n = data.draw(st.integers(0, 5))
    assert np.array_equal(model.reach_bar(s, n), reach_bar_full(model, s, n))
    assert np.array_equal(model.reach(s, n), reach_full(model, s, n))
    mask = np.asarray(data.draw(st.lists(st.booleans(), min_size=model.n_states, max_size=model.n_states)), dtype=bool)
    acts = np.asarray(
        data.draw(st.lists(st.booleans(), min_size=model.n_states * model.n_actions, max_size=model.n_states * model.n_actions)),
        dtype=bool,
    ).reshape(model.n_states, model.n_actions)
    assert np.array_equal(model.post(mask), post_full(model, mask))
    assert np.array_equal(model.post(mask, acts), post_full(model, mask, acts))


@settings(max_examples=40, deadline=None)
@given(system=transition_systems(), data=st.data())
def test_compiled_window_matches_reach_bar(system, data):
    model = system.model()
    s = data.draw(st.integers(0, model.n_states - 1))
    n = data.draw(st.integers(0, 5))
    states, dist = reach_window(model.successors, s, n)
    assert states.tolist() == np.flatnonzero(reach_bar_full(model, s, n)).tolist()
    for k in range(n + 1):
        assert set(states[dist <= k].tolist()) == set(np.flatnonzero(reach_bar_full(model, s, k)).tolist())


# ---------------------------------------------------------------------------
# isVerifiedSafe: local frontier == full masks, and the policy is asked the same questions
# ---------------------------------------------------------------------------
@settings(max_examples=80, deadline=None)
@given(system=transition_systems(), data=st.data())
def test_verified_safe_local_matches_full_masks(system, data):
    ctrl = system.controller()
    dom0 = np.flatnonzero(ctrl.domain(0))
    if len(dom0) == 0:
        return
    t = data.draw(st.integers(0, ctrl.horizon + 2))
    dom = np.flatnonzero(ctrl.domain(t))
    if len(dom) == 0:
        return
    s = int(data.draw(st.sampled_from(dom.tolist())))
    n = data.draw(st.integers(0, 4))
    table = np.asarray(data.draw(st.lists(st.integers(0, ctrl.n_actions - 1), min_size=ctrl.n_states, max_size=ctrl.n_states)))
    enab = np.asarray(
        data.draw(st.lists(st.booleans(), min_size=ctrl.n_states * ctrl.n_actions, max_size=ctrl.n_states * ctrl.n_actions)),
        dtype=bool,
    ).reshape(ctrl.n_states, ctrl.n_actions)
    for policy in (table, enab):
        assert ctrl.is_verified_safe(policy, s, t, n) == verified_safe_full(ctrl, policy, s, t, n)
    asked_fast: list[int] = []
    asked_full: list[int] = []

    def recording(into):
        def policy(q: int) -> int:
            into.append(q)
            return int(table[q])
        return policy

    full_calls: list = []
    fast = ctrl.is_verified_safe(recording(asked_fast), s, t, n)
    full = verified_safe_full(ctrl, recording(asked_full), s, t, n, full_calls)
    assert fast == full
    assert asked_fast == asked_full  # same states, same order


@settings(max_examples=30, deadline=None)
@given(grid=grid_maps(), data=st.data())
def test_verified_safe_local_on_grids(grid, data):
    ctrl = grid_controller(grid)
    dom = np.flatnonzero(ctrl.domain(0))
    if len(dom) == 0:
        return
    s = int(data.draw(st.sampled_from(dom.tolist())))
    n = data.draw(st.integers(0, 6))
    table = np.asarray(data.draw(st.lists(st.integers(0, 4), min_size=ctrl.n_states, max_size=ctrl.n_states)))
    assert ctrl.is_verified_safe(table, s, 0, n) == verified_safe_full(ctrl, table, s, 0, n)


# ---------------------------------------------------------------------------
# the a_safe table: vectorised == one a_safe call per pair
# ---------------------------------------------------------------------------
@settings(max_examples=60, deadline=None)
@given(system=transition_systems(), data=st.data())
def test_safe_action_table_matches_a_safe(system, data):
    fallback = data.draw(st.integers(0, system.n_actions - 1))
    ctrl = system.controller(fallback=fallback)
    for t in range(ctrl.horizon + 2):
        assert np.array_equal(ctrl.safe_action_table(t), safe_action_table_loop(ctrl, t))


def test_safe_action_table_with_callable_fallback_matches_a_safe():
    arena = arenas.make("paper-gate", phase="test")
    last_allowed = lambda s, t, allowed: int(np.flatnonzero(allowed)[-1])  # noqa: E731
    ctrl = SafetyController.for_arena(arena, fallback=last_allowed)
    for t in range(ctrl.horizon + 2):
        assert np.array_equal(ctrl.safe_action_table(t), safe_action_table_loop(ctrl, t))


@pytest.mark.parametrize("name", ["paper-obstacle", "paper-gate"])
def test_paper_arenas_fast_paths(name):
    arena = arenas.make(name, phase="test")
    ctrl = SafetyController.for_arena(arena)
    rng = np.random.default_rng(0)
    for t in range(ctrl.horizon + 2):
        assert np.array_equal(ctrl.safe_action_table(t), safe_action_table_loop(ctrl, t))
        for s in np.flatnonzero(ctrl.domain(t)):
            for n in range(5):
                assert np.array_equal(ctrl.model.reach_bar(int(s), n), reach_bar_full(ctrl.model, int(s), n))
                table = rng.integers(0, 5, size=ctrl.n_states)
                assert ctrl.is_verified_safe(table, int(s), t, n) == verified_safe_full(ctrl, table, int(s), t, n)
