"""A planning decision in one compiled call makes the step-by-step decisions, bit for bit.

With a learner's Q-table the predictive shield plans, chooses and corrects in
one compiled call (:func:`shieldgame.planning.plan_and_choose`) that draws
from the shield's generator through numpy's own C entry points
(:mod:`shieldgame.bitgen`). These tests compare it with the step-by-step path
(the window, ``q_values`` over it, the backups, ε-greedy in Python), which a
learner without a Q-table takes, and the draws with numpy's.
"""

from __future__ import annotations

import numba
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shieldgame import SafetyController, arenas
from shieldgame.agents import PredictiveConfig, PredictiveShield
from shieldgame.bitgen import MAX_BOUND, bounded, generator_handle, uniform
from shieldgame.planning import LocalQ, PlanResult, Window, window_by_masks, window_parts
from shieldgame.sample_model import SampleModel
from tests.helpers.strategies import grid_controller, grid_maps
from tests.shieldgame.test_fast_paths import _random_model, planning_case

BIT_GENERATORS = (np.random.PCG64, np.random.PCG64DXSM, np.random.MT19937, np.random.Philox, np.random.SFC64)


@numba.njit(cache=True)
def _draw_many(state: int, next_uint32: int, n: int, count: int) -> np.ndarray:
    out = np.empty(count, dtype=np.int64)
    for k in range(count):
        out[k] = bounded(state, next_uint32, n)
    return out


@numba.njit(cache=True)
def _uniform(state: int, next_double: int) -> float:
    return uniform(state, next_double)


@settings(max_examples=80, deadline=None)
@given(
    seed=st.integers(0, 2**63),
    kind=st.sampled_from(BIT_GENERATORS),
    count=st.integers(1, 300),
    n=st.one_of(
        st.integers(1, 70), st.integers(1, MAX_BOUND), st.sampled_from([2**31, 2**31 + 1, MAX_BOUND - 1, MAX_BOUND])
    ),
)
def test_compiled_draws_are_numpys_and_leave_the_same_state(seed, kind, count, n):
    ours, numpys = np.random.Generator(kind(seed)), np.random.Generator(kind(seed))
    handle = generator_handle(ours)
    assert np.array_equal(
        _draw_many(handle.state, handle.next_uint32, n, count), numpys.integers(n, size=count, dtype=np.int64)
    )
    assert _draw_many(handle.state, handle.next_uint32, n, 1)[0] == numpys.integers(n)
    assert _uniform(handle.state, handle.next_double) == numpys.random()
    assert np.array_equal(ours.bit_generator.random_raw(8), numpys.bit_generator.random_raw(8))  # the same state after


def test_bounds_outside_the_32_bit_path_are_refused():
    handle = generator_handle(np.random.default_rng(0))
    for n in (0, -3, MAX_BOUND + 1):
        with pytest.raises(ValueError, match="1 <= n <= 2"):
            _draw_many(handle.state, handle.next_uint32, n, 1)
    assert generator_handle(np.random.RandomState(0)) is None  # not a Generator: the shield plans step by step


@settings(max_examples=60, deadline=None)
@given(grid=grid_maps(), data=st.data())
def test_the_reference_window_is_the_compiled_one(grid, data):
    case = planning_case(grid, data)
    if case is None:
        return
    ctrl, rng, model, s, t, n = case
    compiled, by_masks = window_parts(ctrl, model, s, t, n), window_by_masks(ctrl, model, s, t, n)
    for name in Window._fields:
        assert np.array_equal(getattr(compiled.window, name), getattr(by_masks.window, name)), name
    for name in ("extra", "rows_n1", "rows_extra"):
        assert np.array_equal(getattr(compiled, name), getattr(by_masks, name)), name


class TableLearner:
    """A value learner with a Q-table: the shield decides in one compiled call."""

    def __init__(self, q: np.ndarray, model: SampleModel) -> None:
        self.q, self.model = q, model

    @property
    def q_table(self) -> np.ndarray:
        return self.q

    def q_values(self, states):
        return self.q[states].copy()


class RowsLearner(TableLearner):
    """The same values through ``q_values`` only: the shield decides step by step."""

    q_table = None


def _values(rng: np.random.Generator, n_states: int, n_actions: int, poison: bool) -> np.ndarray:
    # few distinct values, so exact ties (the converged planner's random tie-break) are common
    q = rng.integers(-3, 3, size=(n_states, n_actions)).astype(np.float64)
    if poison:
        q[rng.random(q.shape) < 0.1] = rng.choice([np.nan, np.inf, -np.inf])
    return q


def _decide(shield: PredictiveShield, cases, t: int):
    out = []
    for state, proposed in cases:
        applied, diag = shield.decide(state, proposed, t)
        q_w = {s: shield.last_q_w[s].tolist() for s in shield.last_q_w} if diag["planned"] else None
        out.append((applied, diag, q_w))
    return out, shield.rng.bit_generator.state


@settings(max_examples=60, deadline=None)
@given(grid=grid_maps(max_open_time=4), data=st.data())
def test_one_call_decisions_are_the_step_by_step_decisions(grid, data):
    ctrl = grid_controller(grid)
    rng = np.random.default_rng(data.draw(st.integers(0, 2**31 - 1)))
    model = _random_model(rng, ctrl.n_states, ctrl.n_actions, ctrl.model.successors)
    q = _values(rng, ctrl.n_states, ctrl.n_actions, poison=data.draw(st.booleans()))
    t = data.draw(st.integers(0, ctrl.horizon + 1))
    dom = np.flatnonzero(ctrl.domain(t))
    if len(dom) == 0:
        return
    config = PredictiveConfig(
        horizon=data.draw(st.integers(0, 3)),
        planning_steps=data.draw(st.sampled_from([0, 1, 7, 300])),
        epsilon=data.draw(st.sampled_from([0.0, 0.3, 1.0])),
        planner=data.draw(st.sampled_from(["sampler", "converged"])),
        window_margin=data.draw(st.integers(0, 1)),
        max_sweeps=data.draw(st.sampled_from([1, 10_000])),
        seed=data.draw(st.integers(0, 2**31 - 1)),
    )
    cases = [(int(rng.choice(dom)), int(rng.integers(ctrl.n_actions))) for _ in range(12)]
    one_call = PredictiveShield(ctrl, TableLearner(q, model), config)
    steps = PredictiveShield(ctrl, RowsLearner(q, model), config)
    with np.errstate(all="ignore"):
        (fast, fast_state), (slow, slow_state) = _decide(one_call, cases, t), _decide(steps, cases, t)
    # applied actions, diagnostics, every Q_W value; repr: exact for floats, and a NaN there equals a NaN
    assert repr(fast) == repr(slow)
    assert fast_state == slow_state  # the same draws were made
    assert all(ctrl.allowed(s, t)[applied] for (s, _), (applied, _, _) in zip(cases, fast))


def _obstacle():
    arena = arenas.make("paper-obstacle", phase="test")
    ctrl = SafetyController.for_arena(arena)
    model = SampleModel(ctrl.n_states, ctrl.n_actions)
    model.next_state[:] = ctrl.model.successors[:, :, 0]
    q = np.random.default_rng(0).normal(size=(ctrl.n_states, ctrl.n_actions))
    return ctrl, model, q


def _planning_case(shield: PredictiveShield, ctrl: SafetyController) -> tuple[int, int]:
    return next(
        (int(s), a) for s in np.flatnonzero(ctrl.domain(0)) for a in range(5) if not shield.verified_safe(int(s), a, 0)
    )


def test_plan_returns_a_named_result_and_the_decision_reports_it():
    ctrl, model, q = _obstacle()
    shield = PredictiveShield(ctrl, TableLearner(q, model), PredictiveConfig(horizon=2, seed=0))
    state, proposed = _planning_case(shield, ctrl)
    plan = shield.plan(state, 0)
    assert isinstance(plan, PlanResult) and shield.last_plan is plan and shield.last_q_w is plan.q_w
    assert isinstance(plan.q_w, LocalQ) and plan.convergence is None
    assert plan.window.state == state and plan.reach_n == len(plan.window.reach_n) < plan.reach_n1
    assert plan.q_w_states == len(plan.q_w) and plan.pairs == plan.window.n_pairs > 0
    _, diag = shield.decide(state, proposed, 0)
    decided = shield.last_plan
    assert decided is not plan  # the decision planned again, in one call
    assert (diag["reach_n"], diag["reach_n1"], diag["q_w_states"], diag["pairs"], diag["updates"]) == (
        decided.reach_n,
        decided.reach_n1,
        decided.q_w_states,
        decided.pairs,
        decided.updates,
    )
    converged = PredictiveShield(ctrl, TableLearner(q, model), PredictiveConfig(horizon=2, planner="converged", seed=0))
    _, diag = converged.decide(state, proposed, 0)
    c = converged.last_plan.convergence
    assert c is converged.last_convergence and (diag["sweeps"], diag["updates"]) == (c.sweeps, c.backups)


def test_a_non_contiguous_table_or_another_generator_decides_the_same():
    ctrl, model, q = _obstacle()
    config = PredictiveConfig(horizon=1, epsilon=0.5, seed=3)
    fortran = np.asfortranarray(q)  # a table the compiled call cannot take: the step-by-step path
    shields = [PredictiveShield(ctrl, TableLearner(table, model), config) for table in (q, fortran)]
    state, proposed = _planning_case(shields[0], ctrl)
    for kind in (np.random.MT19937, np.random.PCG64):
        decided = []
        for shield in shields:
            shield.rng = np.random.Generator(kind(11))
            decided.append([shield.decide(state, proposed, 0)[0] for _ in range(20)] + [shield.rng.random()])
        assert decided[0] == decided[1]


def test_the_one_call_refuses_a_model_corrupted_in_place():
    ctrl, model, q = _obstacle()
    shield = PredictiveShield(ctrl, TableLearner(q, model), PredictiveConfig(horizon=1, seed=0))
    state, proposed = _planning_case(shield, ctrl)
    model.next_state[state, :] = 10**6  # the same array object, values outside the states
    with pytest.raises(ValueError, match=r"claims successor state 1000000, outside 0\.\.48"):
        shield.decide(state, proposed, 0)
    model.next_state[state, :] = ctrl.model.successors[state, :, 0]
    model.reward = np.zeros((3, 5))  # replaced by an array of the wrong shape
    with pytest.raises(ValueError, match=r"model\.reward is shape \(3, 5\)"):
        shield.decide(state, proposed, 0)


def test_a_q_values_replaced_beside_the_table_is_asked():
    """A subclass (or an instance) with its own q_values may not be its table: the shield asks it."""
    ctrl, model, q = _obstacle()

    class Counting(TableLearner):
        calls = 0

        def q_values(self, states):
            Counting.calls += 1
            return super().q_values(states)

    config = PredictiveConfig(horizon=1, seed=0)
    base = PredictiveShield(ctrl, TableLearner(q, model), config)
    state, proposed = _planning_case(base, ctrl)
    overriding = PredictiveShield(ctrl, Counting(q, model), config)
    instance = TableLearner(q, model)
    asked = []
    instance.q_values = lambda states: asked.append(states) or q[states].copy()
    patched = PredictiveShield(ctrl, instance, config)
    decisions = [shield.decide(state, proposed, 0) for shield in (base, overriding, patched)]
    assert Counting.calls == 1 and len(asked) == 1  # the window's rows (the model agrees with F: no extra rows)
    assert decisions[0] == decisions[1] == decisions[2]


def _open_grid(side: int):
    """An open ``side`` x ``side`` grid (a few hazards, S and G in the corners) and its controller."""
    rows = ["." * side for _ in range(side)]
    rows[0] = "S" + rows[0][1:]
    rows[-1] = rows[-1][:-1] + "G"
    rows[side // 2] = "X" * (side - 3) + "..."  # a wall of hazards with a way around it
    arena = arenas.from_map("\n".join(rows))
    return SafetyController.for_arena(arena)


def _plans_equal(a: PlanResult, b: PlanResult) -> bool:
    return (
        all(np.array_equal(getattr(a.window, f), getattr(b.window, f)) for f in Window._fields)
        and a.updates == b.updates
        and a.convergence == b.convergence
        and sorted(a.q_w) == sorted(b.q_w)
        and all(a.q_w[s].tolist() == b.q_w[s].tolist() for s in a.q_w)
    )


@pytest.mark.parametrize("planner", ["sampler", "converged"])
def test_a_window_larger_than_the_workspace_grows_it_and_decides_the_same(planner):
    ctrl = _open_grid(21)
    model = SampleModel(ctrl.n_states, ctrl.n_actions)
    model.next_state[:] = ctrl.model.successors[:, :, 0]
    model.reward[:] = -1.0
    q = np.random.default_rng(1).normal(size=(ctrl.n_states, ctrl.n_actions))
    config = PredictiveConfig(horizon=6, planning_steps=500, planner=planner, seed=4)
    one_call, steps = (
        PredictiveShield(ctrl, TableLearner(q, model), config),
        PredictiveShield(ctrl, RowsLearner(q, model), config),
    )
    before = len(one_call._workspace.array)
    cases = [
        (s, a) for s in np.flatnonzero(ctrl.domain(0)).tolist() for a in range(5) if not one_call.verified_safe(s, a, 0)
    ][::23]
    planned = 0
    for state, proposed in cases:
        fast, slow = one_call.decide(state, proposed, 0), steps.decide(state, proposed, 0)
        assert repr(fast) == repr(slow)
        if fast[1]["planned"]:
            planned += 1
            assert _plans_equal(one_call.last_plan, steps.last_plan)
    assert planned and len(one_call._workspace.array) > before  # windows of ~85 states did not fit at first
    assert one_call.rng.bit_generator.state == steps.rng.bit_generator.state


def test_the_plan_result_is_copied_out_and_outlives_the_next_decisions():
    ctrl, model, q = _obstacle()
    config = PredictiveConfig(horizon=2, seed=0)
    one_call, steps = (
        PredictiveShield(ctrl, TableLearner(q, model), config),
        PredictiveShield(ctrl, RowsLearner(q, model), config),
    )
    cases = [
        (int(s), a)
        for s in np.flatnonzero(ctrl.domain(0))
        for a in range(5)
        if not one_call.verified_safe(int(s), a, 0)
    ][:6]
    kept = []
    for state, proposed in cases:
        one_call.decide(state, proposed, 0)
        steps.decide(state, proposed, 0)
        kept.append((one_call.last_plan, steps.last_plan))
        assert one_call.last_plan is kept[-1][0] and one_call.last_q_w is kept[-1][0].q_w  # built once, then kept
    for fast, slow in kept:  # later decisions reused the workspace; the records own their arrays
        assert _plans_equal(fast, slow)
    one_call.decide(
        *next(
            (int(s), a)
            for s in np.flatnonzero(ctrl.domain(0))
            for a in range(5)
            if one_call.verified_safe(int(s), a, 0)
        ),
        0,
    )
    assert one_call.last_plan is kept[-1][0]  # a verified decision plans nothing: the last plan stays


def test_the_controllers_a_safe_layers_are_its_tables():
    ctrl = _open_grid(6)
    tables = ctrl.verification_tables()
    for t in range(ctrl.horizon + 2):
        layer = tables.layer_of[min(t, ctrl.horizon)]
        assert tables.safe_actions[layer] is not None and np.array_equal(
            tables.safe_actions[layer], ctrl.safe_action_table(t)
        )
        # an action is allowed exactly where a_safe keeps it: what the compiled check reads
        assert np.array_equal(tables.safe_actions[layer] == np.arange(ctrl.n_actions), ctrl.allowed_table(t))
    assert not tables.safe_actions.flags.writeable
    callable_fallback = SafetyController(ctrl.model, ctrl.spec, fallback=lambda s, t, mask: int(np.argmax(mask)))
    assert callable_fallback.verification_tables().safe_actions is None  # per time step: decided in two calls


def test_arrays_changed_in_place_are_refused_by_name_not_read():
    """The one call recognises a learner's arrays by identity; what can change in place is read again."""
    ctrl, model, q = _obstacle()
    learner = TableLearner(q, model)
    shield = PredictiveShield(ctrl, learner, PredictiveConfig(horizon=1, seed=0))
    state, proposed = _planning_case(shield, ctrl)
    assert shield.decide(state, proposed, 0)[1]["planned"]
    model.next_state.resize((ctrl.n_states - 9, ctrl.n_actions), refcheck=False)  # the same object, fewer rows
    with pytest.raises(ValueError, match=r"model\.next_state is shape \(40, 5\)"):
        shield.decide(state, proposed, 0)
    model.next_state.resize((ctrl.n_states, ctrl.n_actions), refcheck=False)
    model.next_state[:] = ctrl.model.successors[:, :, 0]
    assert shield.decide(state, proposed, 0)[1]["planned"]
    model.reward.dtype = np.int64  # retyped in place (same item size)
    with pytest.raises(ValueError, match=r"model\.reward must hold rewards as float64, got int64"):
        shield.decide(state, proposed, 0)
    model.reward.dtype = np.float64
    q.shape = (ctrl.n_states * ctrl.n_actions,)  # the same table, another rank: not a table the call can read
    with pytest.raises(ValueError, match=r"returned shape"):
        shield.decide(state, proposed, 0)


def test_a_refused_decision_leaves_the_last_plan_as_it_was():
    ctrl, model, q = _obstacle()
    config = PredictiveConfig(horizon=2, seed=0)
    one_call, steps = (
        PredictiveShield(ctrl, TableLearner(q, model), config),
        PredictiveShield(ctrl, RowsLearner(q, model), config),
    )
    cases = [
        (int(s), a)
        for s in np.flatnonzero(ctrl.domain(0))
        for a in range(5)
        if not one_call.verified_safe(int(s), a, 0)
    ]
    (first, proposed), (other, other_proposed) = cases[0], next(c for c in cases if c[0] != cases[0][0])
    one_call.decide(first, proposed, 0)
    steps.decide(first, proposed, 0)
    model.next_state[other, :] = 10**6  # corrupt in place: the next planning call raises half-way through its window
    with pytest.raises(ValueError, match="claims successor state 1000000"):
        one_call.decide(other, other_proposed, 0)
    model.next_state[other, :] = ctrl.model.successors[other, :, 0]
    assert _plans_equal(one_call.last_plan, steps.last_plan)  # copied out of the workspace only now, intact


def test_a_copied_shield_draws_from_its_own_generator():
    """deepcopy and pickle copy the generator; the copy must not draw through the original's addresses."""
    import copy
    import pickle

    ctrl, model, q = _obstacle()
    shield = PredictiveShield(ctrl, TableLearner(q, model), PredictiveConfig(horizon=2, epsilon=0.5, seed=3))
    state, proposed = _planning_case(shield, ctrl)
    shield.decide(state, proposed, 0)  # the workspace now holds this generator's entry points
    copies = [copy.deepcopy(shield), pickle.loads(pickle.dumps(shield))]
    expected = [shield.decide(state, proposed, 0) for _ in range(10)]
    for twin in copies:
        assert [twin.decide(state, proposed, 0) for _ in range(10)] == expected  # same stream, its own
        assert twin.rng.bit_generator.state == shield.rng.bit_generator.state
