"""Property tests of the safety core: shielded runs never visit an
unsafe state, the controller is the maximal one, Reach/Reach-bar agree with
breadth-first search, and is_verified_safe agrees with the paper's pseudo-code.

Random worlds come from :mod:`tests.helpers.strategies`: grid maps with hazards, walls
and gates on random schedules, and set-valued transition systems with
time-varying safe sets where the environment picks any successor.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from shieldgame.controller import PreconditionError, SafetyController
from tests.helpers.strategies import (
    GridMap,
    TransitionSystem,
    bfs_reach,
    bfs_reach_bar,
    brute_force_allowed,
    brute_force_domains,
    grid_arrays,
    grid_as_system,
    grid_controller,
    grid_maps,
    transition_systems,
    verified_safe_reference,
)

SETTINGS = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

EPISODES = 4
EPISODE_STEPS = 60


def _shielded_run(ctrl: SafetyController, system: TransitionSystem, rng: np.random.Generator, adversarial: bool) -> int:
    """Episodes from random starts in dom(C_0), every action through a_safe; returns the steps taken.

    The proposal is random (half the time deliberately one outside C_t(s));
    the environment picks a successor at random or, when ``adversarial``, the
    one with the fewest safe actions left (or any outside dom, were there one).
    Safety is checked against the system's own safe sets, not the controller's.
    """
    starts = np.flatnonzero(ctrl.domain(0))
    steps = 0
    for _ in range(EPISODES if starts.size else 0):
        s, t = int(rng.choice(starts)), 0
        for _ in range(EPISODE_STEPS):
            allowed = ctrl.allowed(s, t)
            assert allowed.any(), f"state {s} at t={t} reached with an empty C_t(s)"
            unsafe_props = np.flatnonzero(~allowed)
            if unsafe_props.size and rng.random() < 0.5:
                proposal = int(rng.choice(unsafe_props))
            else:
                proposal = int(rng.integers(system.n_actions))
            a = ctrl.a_safe(s, proposal, t)
            assert allowed[a], f"a_safe({s}, {proposal}, {t}) = {a} is not in C_t(s) = {np.flatnonzero(allowed)}"
            if allowed[proposal]:
                assert a == proposal, "a_safe replaced a safe proposal"
            assert not system.is_hazard(s, a), f"a_safe applied the hazard transition ({s}, {a})"
            succ = sorted(system.F(s, a))
            assert succ, f"a_safe applied the disabled action {a} in state {s}"
            if adversarial:
                nxt_dom = ctrl.domain(t + 1)
                key = [(bool(nxt_dom[x]), int(ctrl.allowed(x, t + 1).sum()) if nxt_dom[x] else 0) for x in succ]
                s = succ[int(np.argmin([k[0] * 100 + k[1] for k in key]))]
            else:
                s = int(rng.choice(succ))
            t += 1
            steps += 1
            assert system.safe_at(t)[s], f"visited unsafe state {s} at t={t}"
            assert ctrl.in_domain(s, t), f"left dom(C_t): state {s} at t={t}"
    return steps


def test_shield_keeps_random_grid_maps_safe():
    """Random maps, random proposals through a_safe: zero unsafe visits in >= 10,000 steps."""
    count = {"steps": 0, "examples": 0, "gated": 0}

    @settings(max_examples=70, **SETTINGS)
    @given(grid=grid_maps(), seed=st.integers(0, 2**32 - 1))
    def run(grid: GridMap, seed: int) -> None:
        system = grid_as_system(grid)
        ctrl = grid_controller(grid)
        # every S cell is free and "stop" keeps it there: all starts are in dom(C_0)
        for s in grid.starts:
            assert ctrl.in_domain(s, 0)
        count["steps"] += _shielded_run(ctrl, system, np.random.default_rng(seed), adversarial=False)
        count["examples"] += 1
        count["gated"] += bool(grid.gate_open)

    run()
    print(f"shielded steps: {count}")
    assert count["steps"] >= 10_000, count
    assert count["gated"] > 0, count


def test_shield_keeps_random_set_valued_systems_safe():
    """Set-valued F, environment random or adversarial: zero unsafe visits in >= 10,000 steps."""
    count = {"steps": 0, "examples": 0}

    @settings(max_examples=120, **SETTINGS)
    @given(system=transition_systems(), seed=st.integers(0, 2**32 - 1), adversarial=st.booleans())
    def run(system: TransitionSystem, seed: int, adversarial: bool) -> None:
        ctrl = system.controller()
        count["steps"] += _shielded_run(ctrl, system, np.random.default_rng(seed), adversarial)
        count["examples"] += 1

    run()
    print(f"shielded steps: {count}")
    assert count["steps"] >= 10_000, count


@settings(max_examples=150, **SETTINGS)
@given(system=transition_systems())
def test_fallback_in_controller_and_starts_outside_domain_rejected(system: TransitionSystem):
    ctrl = system.controller()
    for t in range(system.horizon + 2):
        dom = ctrl.domain(t)
        for s in range(system.n_states):
            allowed = ctrl.allowed(s, t)
            if dom[s]:
                fb = ctrl.fallback_action(s, t)
                assert allowed[fb]
                # an index fallback (stop where it exists) where safe, else the first safe action
                preferred = system.default_fallback
                expected = preferred if allowed[preferred] else int(np.flatnonzero(allowed)[0])
                assert fb == expected
                table = ctrl.safe_action_table(t)
                for a in range(system.n_actions):
                    assert table[s, a] == ctrl.a_safe(s, a, t)
                    assert allowed[ctrl.a_safe(s, a, t)]
            else:
                assert not allowed.any()
                with pytest.raises(PreconditionError):
                    ctrl.a_safe(s, 0, t)
                with pytest.raises(PreconditionError):
                    ctrl.fallback_action(s, t)
                with pytest.raises(PreconditionError):
                    ctrl.check_start(s, t)
                with pytest.raises(PreconditionError):
                    ctrl.is_verified_safe(np.zeros(system.n_states, dtype=np.int64), s, t, 1)
                assert (ctrl.safe_action_table(t)[s] == -1).all()


@settings(max_examples=60, **SETTINGS)
@given(system=transition_systems(), data=st.data())
def test_custom_fallback_strategy_is_used_and_stays_in_controller(system: TransitionSystem, data):
    choice = data.draw(st.integers(0, 10**6))

    def fallback(state, t, allowed):
        safe = np.flatnonzero(allowed)
        return int(safe[(choice + state + t) % len(safe)])

    ctrl = system.controller(fallback=fallback)
    for t in range(system.horizon + 1):
        for s in np.flatnonzero(ctrl.domain(t)):
            allowed = ctrl.allowed(int(s), t)
            safe = np.flatnonzero(allowed)
            assert ctrl.fallback_action(int(s), t) == safe[(choice + int(s) + t) % len(safe)]
            for a in range(system.n_actions):
                if not allowed[a]:
                    assert ctrl.a_safe(int(s), a, t) == ctrl.fallback_action(int(s), t)


# ---------------------------------------------------------------------------
# maximality and soundness against brute force


def _check_against_brute_force(system: TransitionSystem) -> None:
    ctrl = system.controller()
    T = system.horizon
    domains = brute_force_domains(system)
    allowed = brute_force_allowed(system, domains)
    for t in range(T + 3):
        i = min(t, T)
        np.testing.assert_array_equal(
            ctrl.domain(t), domains[i], err_msg=f"dom(C_{t}) differs from the brute-force winning region"
        )
        np.testing.assert_array_equal(ctrl.allowed_table(t), allowed[i], err_msg=f"C_{t} is not maximal")
        nxt = ctrl.domain(t + 1)
        for s in range(system.n_states):
            acts = np.flatnonzero(ctrl.allowed(s, t))
            # soundness (Definition 3): dom(C_t) ⊆ S_t; every u in C_t(s) keeps F(s, u) in dom(C_{t+1})
            assert bool(ctrl.domain(t)[s]) == bool(acts.size)
            if acts.size:
                assert system.safe_at(t)[s]
            for a in acts:
                assert system.F(s, int(a)), "C_t(s) holds a disabled action"
                assert not system.is_hazard(s, int(a))
                assert all(nxt[x] for x in system.F(s, int(a)))


@settings(max_examples=250, **SETTINGS)
@given(system=transition_systems(max_states=6, max_actions=3, max_branching=3, max_horizon=5))
def test_controller_is_maximal_on_set_valued_systems(system: TransitionSystem):
    _check_against_brute_force(system)


@settings(max_examples=40, **SETTINGS)
@given(grid=grid_maps(max_size=5, max_open_time=5))
def test_controller_is_maximal_on_small_time_varying_grids(grid: GridMap):
    _check_against_brute_force(grid_as_system(grid))


def test_brute_force_depth_bound_is_enough():
    """The oracle itself: a chain that fails only after |S| steps is caught at depth T + |S| + 1."""
    n = 6  # s -> s+1, the last state unsafe: every state is doomed, after up to n-1 steps
    succ = np.array([[[min(s + 1, n - 1)]] for s in range(n)], dtype=np.int64)
    safe = np.ones((1, n), dtype=bool)
    safe[0, n - 1] = False
    system = TransitionSystem(succ, safe)
    assert not brute_force_domains(system).any()
    assert brute_force_domains(system, depth=n - 2)[0, 0]  # a too-short search would be fooled
    assert not system.controller().domain(0).any()


# ---------------------------------------------------------------------------
# Reach and Reach-bar against breadth-first search


@settings(max_examples=200, **SETTINGS)
@given(system=transition_systems(max_states=10, max_branching=3), data=st.data())
def test_reach_and_reach_bar_match_bfs(system: TransitionSystem, data):
    model = system.model()
    s = data.draw(st.integers(0, system.n_states - 1))
    n = data.draw(st.integers(0, 12))
    reach = model.reach(s, n)
    bar = model.reach_bar(s, n)
    assert set(np.flatnonzero(reach).tolist()) == bfs_reach(system.successors, s, n)
    assert set(np.flatnonzero(bar).tolist()) == bfs_reach_bar(system.successors, s, n)
    assert bar[s]
    union = np.zeros(system.n_states, dtype=bool)
    for i in range(n + 1):
        union |= model.reach(s, i)
    np.testing.assert_array_equal(bar, union)
    # F and Enab agree with the table
    for a in range(system.n_actions):
        assert set(model.F(s, a).tolist()) == system.F(s, a)
        assert model.enabled(s)[a] == bool(system.F(s, a))


@settings(max_examples=40, **SETTINGS)
@given(grid=grid_maps(), data=st.data())
def test_reach_bar_on_grids_matches_bfs(grid: GridMap, data):
    succ, _ = grid_arrays(grid)
    model = grid_controller(grid).model
    s = data.draw(st.integers(0, grid.n_states - 1))
    n = data.draw(st.integers(0, 8))
    assert set(np.flatnonzero(model.reach_bar(s, n)).tolist()) == bfs_reach_bar(succ, s, n)
    assert set(np.flatnonzero(model.reach(s, n)).tolist()) == bfs_reach(succ, s, n)


# ---------------------------------------------------------------------------
# isVerifiedSafe against the pseudo-code


def _enabled_policy_mask(system: TransitionSystem, data) -> np.ndarray:
    """A random Enab_π ⊆ Enab_F(s) (the paper's Enab_π only holds actions of A(s))."""
    enab_f = (system.successors >= 0).any(axis=2)
    bits = data.draw(
        st.lists(st.booleans(), min_size=enab_f.size, max_size=enab_f.size).map(
            lambda b: np.array(b, dtype=bool).reshape(enab_f.shape)
        )
    )
    return bits & enab_f


@settings(max_examples=250, **SETTINGS)
@given(system=transition_systems(), data=st.data())
def test_is_verified_safe_matches_pseudo_code(system: TransitionSystem, data):
    ctrl = system.controller()
    domains = brute_force_domains(system)
    t = data.draw(st.integers(0, system.horizon + 2))
    starts = np.flatnonzero(ctrl.domain(t))
    if not starts.size:
        return
    s = int(data.draw(st.sampled_from(starts.tolist())))
    N = data.draw(st.integers(0, 6))
    enab = _enabled_policy_mask(system, data)
    assert ctrl.is_verified_safe(enab, s, t, N) == verified_safe_reference(system, domains, enab, s, t, N)
    # a deterministic table (one enabled action, or any action if none) and a callable
    enab_f = (system.successors >= 0).any(axis=2)
    picks = data.draw(
        st.lists(st.integers(0, system.n_actions - 1), min_size=system.n_states, max_size=system.n_states)
    )
    table = np.array(
        [p if enab_f[q, p] or not enab_f[q].any() else int(np.flatnonzero(enab_f[q])[0]) for q, p in enumerate(picks)],
        dtype=np.int64,
    )
    onehot = np.zeros_like(enab)
    onehot[np.arange(system.n_states), table] = True
    onehot &= enab_f
    expected = verified_safe_reference(system, domains, onehot, s, t, N)
    # (a state without enabled actions is never in a domain, so it is never expanded)
    assert ctrl.is_verified_safe(table, s, t, N) == expected
    assert ctrl.is_verified_safe(lambda q: int(table[q]), s, t, N) == expected


@settings(max_examples=40, **SETTINGS)
@given(grid=grid_maps(max_size=8), data=st.data())
def test_is_verified_safe_on_grids_matches_reachable_state_enumeration(grid: GridMap, data):
    """Deterministic policy on a grid: verified safe iff its N+1 next states are each in dom(C_{t+i})."""
    ctrl = grid_controller(grid)
    succ, schedule = grid_arrays(grid)
    policy = np.array(data.draw(st.lists(st.integers(0, 4), min_size=grid.n_states, max_size=grid.n_states)))
    t = data.draw(st.integers(0, grid.horizon + 1))
    s = int(data.draw(st.sampled_from(np.flatnonzero(ctrl.domain(t)).tolist())))
    N = data.draw(st.integers(0, 10))
    # enumerate the single trajectory; brute-force domains as the reference
    domains = brute_force_domains(grid_as_system(grid))
    T = grid.horizon
    expected, q = True, s
    for i in range(t, t + N + 1):
        q = int(succ[q, policy[q], 0])
        if not domains[min(i + 1, T), q]:
            expected = False
            break
    assert ctrl.is_verified_safe(policy, s, t, N) == expected
