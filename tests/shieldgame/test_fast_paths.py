"""The fast paths give the same answers as the straightforward full-mask code they replace.

Equality only, never timing (timings live in ``scripts/bench/``). Each
reference below is the previous implementation, kept here verbatim in spirit:
world-sized boolean masks pushed forward by ``post``.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shieldgame import SafetyController, arenas
from shieldgame.model import SafetyModel
from shieldgame.window import reach_window
from tests.helpers.strategies import grid_controller, grid_maps, transition_systems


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


def verified_safe_full(
    ctrl: SafetyController, policy, state: int, t: int, horizon: int, calls: list | None = None
) -> bool:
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
        data.draw(
            st.lists(
                st.booleans(), min_size=model.n_states * model.n_actions, max_size=model.n_states * model.n_actions
            )
        ),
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
    table = np.asarray(
        data.draw(st.lists(st.integers(0, ctrl.n_actions - 1), min_size=ctrl.n_states, max_size=ctrl.n_states))
    )
    enab = np.asarray(
        data.draw(
            st.lists(st.booleans(), min_size=ctrl.n_states * ctrl.n_actions, max_size=ctrl.n_states * ctrl.n_actions)
        ),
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


# ---------------------------------------------------------------------------
# the predictive shield's verified-safe fast path: one compiled loop over a Q-table
# ---------------------------------------------------------------------------
def _greedy_callable(values: np.ndarray, state: int, proposed: int):
    return lambda s: proposed if s == state else int(np.argmax(values[s]))


def _value_tables(draw, n_states: int, n_actions: int) -> np.ndarray:
    """Small integers (many ties) and, sometimes, NaNs (np.argmax takes the first NaN)."""
    cells = n_states * n_actions
    values = np.asarray(draw(st.lists(st.integers(-2, 2), min_size=cells, max_size=cells)), dtype=np.float64)
    nans = np.asarray(draw(st.lists(st.booleans(), min_size=cells, max_size=cells)), dtype=bool)
    if draw(st.booleans()):
        values[nans & (np.arange(cells) % 3 == 0)] = np.nan
    return values.reshape(n_states, n_actions)


@settings(max_examples=120, deadline=None)
@given(system=transition_systems(), data=st.data())
def test_verified_safe_greedy_matches_the_callable_policy(system, data):
    ctrl = system.controller()
    t = data.draw(st.integers(0, ctrl.horizon + 2))
    dom = np.flatnonzero(ctrl.domain(t))
    if len(dom) == 0:
        return
    s = int(data.draw(st.sampled_from(dom.tolist())))
    a = data.draw(st.integers(0, ctrl.n_actions - 1))
    n = data.draw(st.integers(0, 5))
    values = _value_tables(data.draw, ctrl.n_states, ctrl.n_actions)
    expected = ctrl.is_verified_safe(_greedy_callable(values, s, a), s, t, n)
    assert ctrl.is_verified_safe_greedy(values, s, a, t, n) == expected
    assert expected == verified_safe_full(ctrl, _greedy_callable(values, s, a), s, t, n)


def test_verified_safe_greedy_on_paper_arenas_both_answers():
    answers = {True: 0, False: 0}
    rng = np.random.default_rng(0)
    for name in ("paper-obstacle", "paper-gate"):
        ctrl = SafetyController.for_arena(arenas.make(name, phase="test"))
        for _ in range(3):
            values = rng.integers(-1, 2, size=(ctrl.n_states, ctrl.n_actions)).astype(np.float64)
            for t in range(ctrl.horizon + 2):
                for s in np.flatnonzero(ctrl.domain(t)):
                    for a in range(5):
                        for n in range(5):
                            expected = ctrl.is_verified_safe(_greedy_callable(values, int(s), a), int(s), t, n)
                            assert ctrl.is_verified_safe_greedy(values, int(s), a, t, n) == expected
                            answers[expected] += 1
    assert min(answers.values()) > 500, answers  # both verdicts are exercised


def test_verified_safe_greedy_refuses_what_the_callable_path_refuses():
    from shieldgame.controller import PreconditionError

    arena = arenas.make("paper-obstacle", phase="test")
    ctrl = SafetyController.for_arena(arena)
    values = np.zeros((ctrl.n_states, ctrl.n_actions))
    hazard = int(np.flatnonzero(~ctrl.domain(0))[0])
    for call in (lambda f: f(hazard, 0, 0, 1),):  # outside dom(C_t)
        with pytest.raises(PreconditionError):
            call(lambda s, a, t, n: ctrl.is_verified_safe_greedy(values, s, a, t, n))
        with pytest.raises(PreconditionError):
            call(lambda s, a, t, n: ctrl.is_verified_safe(_greedy_callable(values, s, a), s, t, n))
    for bad in (dict(a=5), dict(a=-1), dict(n=-1), dict(t=-1)):
        args = {"s": 0, "a": 0, "t": 0, "n": 1, **bad}
        with pytest.raises(ValueError):
            ctrl.is_verified_safe_greedy(values, args["s"], args["a"], args["t"], args["n"])
        with pytest.raises(ValueError):
            ctrl.is_verified_safe(_greedy_callable(values, args["s"], args["a"]), args["s"], args["t"], args["n"])
    with pytest.raises(ValueError, match="float64 table"):
        ctrl.is_verified_safe_greedy(values[:-1], 0, 0, 0, 1)
    with pytest.raises(ValueError, match="float64 table"):
        ctrl.is_verified_safe_greedy(values.astype(np.float32), 0, 0, 0, 1)


class _ValuesOnly:
    """A learner that only answers q_values(states) (no Q-table in view): the shield's state-by-state path."""

    def __init__(self, learner):
        self.inner = learner
        self.model = learner.model

    def q_values(self, states):
        return self.inner.q_values(states)


def test_predictive_shield_fast_check_decides_like_the_state_by_state_check():
    from shieldgame.agents.dyna_q import DynaQ
    from shieldgame.agents.shields import PredictiveConfig, PredictiveShield

    arena = arenas.make("paper-obstacle", phase="test")
    ctrl = SafetyController.for_arena(arena)
    learner = DynaQ.for_arena(arena, seed=0)
    learner.train(arenas.make("paper-obstacle", phase="train"), seed=0)
    learner.training = False
    noisy = DynaQ.for_arena(arena, seed=0)
    noisy.q[:] = np.random.default_rng(2).integers(-1, 2, size=noisy.q.shape)  # ties everywhere
    noisy._model = learner.model.copy()
    planned = 0
    for values in (learner, noisy):
        for n in range(4):
            cfg = PredictiveConfig(horizon=n, planning_steps=50, epsilon=0.3, seed=5)
            fast, slow = PredictiveShield(ctrl, values, cfg), PredictiveShield(ctrl, _ValuesOnly(values), cfg)
            assert fast._value_table() is values.q and slow._value_table() is None
            for t in (0, 3):
                for s in np.flatnonzero(ctrl.domain(t)):
                    for a in range(5):
                        assert fast.verified_safe(int(s), a, t) == slow.verified_safe(int(s), a, t)
                        d1, d2 = fast.decide(int(s), a, t), slow.decide(int(s), a, t)
                        assert d1 == d2
                        planned += d1[1]["planned"]
    assert planned > 200, planned


# ---------------------------------------------------------------------------
# planning: the pair-resolved kernel == the per-sample loop it replaced, bit for bit
# ---------------------------------------------------------------------------
def plan_per_sample(q_w, win, draws, safe_table, model, alpha, gamma) -> int:
    """The previous kernel's loop in Python: look up a_safe, M and both Q_W rows for every sample."""
    updates = 0
    for p in draws:
        s, a = int(win.pair_states[p]), int(win.pair_actions[p])
        b = safe_table[s, a]
        if b < 0:
            continue
        s2 = model.next_state[s, b]
        if s2 < 0:
            continue
        i, j = int(np.searchsorted(win.local_states, s)), int(np.searchsorted(win.local_states, s2))
        target = model.reward[s, b]
        if not model.terminal[s, b]:
            best = q_w[j, 0]
            for c in range(1, q_w.shape[1]):
                if q_w[j, c] > best:
                    best = q_w[j, c]
            target += gamma * best
        q_w[i, a] += alpha * (target - q_w[i, a])
        updates += 1
    return updates


def _random_model(rng, n_states: int, n_actions: int, successors: np.ndarray):
    """A sample model that mostly agrees with F, sometimes teleports, misses pairs and ends episodes."""
    from shieldgame.sample_model import SampleModel

    model = SampleModel(n_states, n_actions)
    nxt = successors[:, :, 0].copy()
    teleport = rng.random(nxt.shape) < 0.1
    nxt[teleport] = rng.integers(n_states, size=int(teleport.sum()))
    nxt[rng.random(nxt.shape) < 0.2] = -1
    model.next_state[:] = nxt
    model.reward[:] = rng.normal(size=nxt.shape)
    model.terminal[:] = rng.random(nxt.shape) < 0.15
    return model


def planning_case(grid, data):
    """(controller, rng, model, s, t, N) for a planning window at a state of dom(C_t); None if dom(C_t) is empty."""
    ctrl = grid_controller(grid)
    rng = np.random.default_rng(data.draw(st.integers(0, 2**31 - 1)))
    model = _random_model(rng, ctrl.n_states, ctrl.n_actions, ctrl.model.successors)
    t = data.draw(st.integers(0, ctrl.horizon + 1))
    dom = np.flatnonzero(ctrl.domain(t))
    if len(dom) == 0:
        return None
    s = int(data.draw(st.sampled_from(dom.tolist())))
    return ctrl, rng, model, s, t, data.draw(st.integers(0, 4))


@settings(max_examples=60, deadline=None)
@given(grid=grid_maps(), data=st.data())
def test_plan_kernel_matches_the_per_sample_loop(grid, data):
    from shieldgame.planning import plan_compiled, window

    case = planning_case(grid, data)
    if case is None:
        return
    ctrl, rng, model, s, t, n = case
    win = window(ctrl, model, s, t, n)
    if win.n_pairs == 0:
        return
    draws = rng.integers(win.n_pairs, size=data.draw(st.integers(1, 400)))
    start = rng.normal(size=(len(win.local_states), ctrl.n_actions))
    fast, slow = start.copy(), start.copy()
    made = plan_compiled(fast, win, draws, ctrl, model, 0.1, 0.99)
    assert made == plan_per_sample(slow, win, draws, ctrl.safe_action_table(t), model, 0.1, 0.99)
    assert np.array_equal(fast, slow)  # bit for bit


@settings(max_examples=60, deadline=None)
@given(grid=grid_maps(), data=st.data())
def test_window_parts_match_full_masks(grid, data):
    from shieldgame.planning import window_parts

    case = planning_case(grid, data)
    if case is None:
        return
    ctrl, rng, model, s, t, n = case
    win, extra, rows_n1, rows_extra = window_parts(ctrl, model, s, t, n)
    reach_n = reach_bar_full(ctrl.model, s, n)
    reach_n1 = np.flatnonzero(reach_bar_full(ctrl.model, s, n + 1))
    ps, pa = model.observed_pairs(reach_n)
    nexts = {
        int(model.next_state[p, ctrl.a_safe(int(p), int(a), t)]) for p, a in zip(ps, pa) if ctrl.in_domain(int(p), t)
    }
    outside = sorted(v for v in nexts - set(reach_n1.tolist()) if v >= 0)
    assert win.reach_n.tolist() == np.flatnonzero(reach_n).tolist()
    assert win.reach_n1.tolist() == reach_n1.tolist()
    assert win.pair_states.tolist() == ps.tolist() and win.pair_actions.tolist() == pa.tolist()
    assert extra.tolist() == outside
    assert win.local_states.tolist() == sorted(set(reach_n1.tolist()) | set(outside))
    assert win.local_states[rows_n1].tolist() == reach_n1.tolist()
    assert win.local_states[rows_extra].tolist() == outside
