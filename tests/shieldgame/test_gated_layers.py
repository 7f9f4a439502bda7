"""Gated worlds: the controller's and the game's per-time tables are stored once per distinct layer.

A gate that opens at T makes T + 1 time steps but only a few different
tables (dom(C_t), C_t, a_safe): every t >= T reads the tail's, the stretch
long before the opening reads one, and the steps just before it their own.
These tests pin that sharing (how many layers a gated map stores) and that
it changes no answer: every table and every predictive-shield decision is
the same as with one table per time step, the storage the controller had
before (rebuilt here by a subclass that stores every t).

DynaQ's planning list is checked against the whole model only when
something may have changed it; the list must stay exactly what checking at
every step gives.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import shieldgame
from shieldgame import ProbabilisticController, SafetyController, arenas
from shieldgame.agents import DynaQ, DynaQConfig
from shieldgame.agents.base import Outcome
from shieldgame.agents.shields import PredictiveConfig, PredictiveShield
from shieldgame.controller import time_layers
from tests.helpers.strategies import grid_controller, grid_maps, transition_systems


class PerTimeController(SafetyController):
    """The controller with one stored table per time step t = 0..T (no sharing), by the plain recursion."""

    def _synthesize(self):
        model, spec, T = self.model, self.spec, self.horizon
        domain = spec.safe(T).copy()
        while True:
            keep = domain & model.successors_within(domain).any(axis=1)
            if np.array_equal(keep, domain):
                break
            domain = keep
        domains = np.empty((T + 1, self.n_states), dtype=bool)
        allowed = np.empty((T + 1, self.n_states, self.n_actions), dtype=bool)
        domains[T] = domain
        allowed[T] = model.successors_within(domain) & domain[:, None]
        for t in range(T - 1, -1, -1):
            within = model.successors_within(domains[t + 1])
            domains[t] = spec.safe(t) & within.any(axis=1)
            allowed[t] = within & domains[t][:, None]
        layer_of = np.arange(T + 1, dtype=np.int64)
        for table in (domains, allowed, layer_of):
            table.setflags(write=False)
        return domains, allowed, layer_of


def gated_map(side: int, gate_open: int) -> str:
    """An open ``side`` x ``side`` map with one gate in the middle, closed for t < ``gate_open``."""
    rows = [["."] * side for _ in range(side)]
    rows[0][0], rows[-1][-1], rows[side // 2][side // 2] = "S", "G", "D"
    return f"@gate_open: {gate_open}\n" + "\n".join("".join(row) for row in rows)


def distinct_layers(ctrl: SafetyController) -> int:
    """How many different (dom(C_t), C_t) pairs the times 0..T have, counted from the tables themselves."""
    return len({(ctrl.domain(t).tobytes(), ctrl.allowed_table(t).tobytes()) for t in range(ctrl.horizon + 1)})


# ---------------------------------------------------------------------------
# how much is stored
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("side", [8, 60])
def test_a_gate_opening_at_100_stores_three_layers_whatever_the_map_size(side):
    ctrl = SafetyController.for_arena(arenas.from_map(gated_map(side, 100), name="gated"))
    assert ctrl.horizon == 100
    # t <= 98 (the gate can be neither entered nor reached in time), t = 99 (it may be entered: it is
    # open on arrival), t >= 100 (open): three layers, not 101.
    assert ctrl.n_layers == 3 == distinct_layers(ctrl)
    assert {ctrl.layer(t) for t in range(99)} == {ctrl.layer(0)}
    assert len({ctrl.layer(0), ctrl.layer(99), ctrl.layer(100)}) == 3
    assert ctrl.layer(100) == ctrl.layer(10**9)
    # the very same read-only arrays for every time of a layer (nothing is built per t)
    assert ctrl.safe_action_table(0) is ctrl.safe_action_table(98)
    assert ctrl.safe_action_table(100) is ctrl.safe_action_table(10**9)
    assert ctrl.action_values(3) is ctrl.action_values(97)
    assert np.shares_memory(ctrl.allowed_table(0), ctrl.allowed_table(98))
    game = shieldgame.raw_env(arenas.from_map(gated_map(side, 100), name="gated"), controller=ctrl)
    assert game._safe.shape == (3, side * side, 5) and len(game._values) == len(game._unmet) == 3


def test_a_world_without_gates_stores_one_layer():
    ctrl = SafetyController.for_arena(arenas.make("paper-obstacle", phase="test"))
    assert ctrl.horizon == 0 and ctrl.n_layers == 1


@settings(max_examples=40, deadline=None)
@given(grid=grid_maps(max_size=7, max_open_time=12))
def test_identical_layers_are_stored_once_on_random_gated_maps(grid):
    ctrl = grid_controller(grid)
    assert ctrl.n_layers == distinct_layers(ctrl)


# ---------------------------------------------------------------------------
# the same answers as one table per time step
# ---------------------------------------------------------------------------
def _same_tables(shared: SafetyController, per_time: SafetyController) -> None:
    for t in range(shared.horizon + 3):
        assert np.array_equal(shared.domain(t), per_time.domain(t)), t
        assert np.array_equal(shared.allowed_table(t), per_time.allowed_table(t)), t
        assert np.array_equal(shared.safe_action_table(t), per_time.safe_action_table(t)), t
        assert np.array_equal(shared.action_values(t), per_time.action_values(t)), t
        for table in (shared.allowed_table(t), shared.safe_action_table(t), shared.action_values(t)):
            assert not table.flags.writeable


def _learner_for(ctrl: SafetyController, seed: int) -> DynaQ:
    """A deployed learner with random Q and a model that knows each enabled pair's first successor."""
    rng = np.random.default_rng(seed)
    learner = DynaQ(ctrl.n_states, ctrl.n_actions, seed=seed)
    learner.q[:] = rng.normal(size=learner.q.shape)
    first = ctrl.model.successors[:, :, 0]
    learner.model.next_state[:] = np.where(first >= 0, first, -1)
    learner.model.reward[:] = rng.normal(size=first.shape)
    learner.training = False
    return learner


def _same_decisions(shared: SafetyController, per_time: SafetyController, data) -> None:
    seed = data.draw(st.integers(0, 2**16), label="seed")
    learner = _learner_for(shared, seed)
    horizon = data.draw(st.integers(0, 3), label="N")
    config = PredictiveConfig(horizon=horizon, planning_steps=data.draw(st.integers(1, 200), label="K"), seed=seed)
    shields = [PredictiveShield(ctrl, learner, config) for ctrl in (shared, per_time)]
    rng = np.random.default_rng(seed)
    for _ in range(12):
        t = int(rng.integers(0, shared.horizon + 3))
        domain = np.flatnonzero(shared.domain(t))
        if len(domain) == 0:
            continue
        state, proposed = int(rng.choice(domain)), int(rng.integers(shared.n_actions))
        answers = [shield.decide(state, proposed, t) for shield in shields]
        assert answers[0] == answers[1], (state, proposed, t)
        assert shared.allowed(state, t)[answers[0][0]]
        values = rng.normal(size=(shared.n_states, shared.n_actions))
        assert shared.is_verified_safe_greedy(values, state, proposed, t, horizon) == per_time.is_verified_safe_greedy(
            values, state, proposed, t, horizon
        )


@settings(max_examples=30, deadline=None)
@given(grid=grid_maps(max_size=7, max_open_time=12), data=st.data())
def test_shared_layers_decide_as_per_time_tables_on_random_gated_maps(grid, data):
    shared, per_time = grid_controller(grid), grid_controller(grid)
    per_time = PerTimeController(per_time.model, per_time.spec)
    _same_tables(shared, per_time)
    _same_decisions(shared, per_time, data)


@settings(max_examples=30, deadline=None)
@given(system=transition_systems(max_horizon=8), data=st.data())
def test_shared_layers_decide_as_per_time_tables_on_random_systems(system, data):
    fallback = data.draw(st.integers(0, system.n_actions - 1), label="fallback")
    shared = system.controller(fallback=fallback)
    per_time = PerTimeController(shared.model, shared.spec, fallback=fallback)
    _same_tables(shared, per_time)
    if shared.domain(0).any():
        _same_decisions(shared, per_time, data)


def test_a_callable_fallback_is_asked_at_each_time_and_only_a_few_tables_are_kept():
    arena = arenas.from_map(gated_map(6, 12), name="gated")
    asked: list[int] = []

    def by_time(state, t, allowed):  # depends on t: a layer's table cannot serve another time
        asked.append(t)
        safe = np.flatnonzero(allowed)
        return int(safe[t % len(safe)])

    shared = SafetyController.for_arena(arena, fallback=by_time)
    per_time = PerTimeController(shared.model, shared.spec, fallback=by_time)
    for t in list(range(shared.horizon + 3)) + [5, 0, 14]:
        asked.clear()
        table = shared.safe_action_table(t)
        assert np.array_equal(table, per_time.safe_action_table(t))
        assert set(asked) <= {min(t, shared.horizon)}
    assert len(shared._safe_actions_by_time) <= 4


# ---------------------------------------------------------------------------
# the game's tables
# ---------------------------------------------------------------------------
class FreshTables:
    """A controller handing out a new copy of each table at every call (no shared arrays to recognise)."""

    def __init__(self, inner) -> None:
        self.inner = inner

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def allowed_table(self, t):
        return self.inner.allowed_table(t).copy()

    def action_values(self, t=0):
        return self.inner.action_values(t).copy()

    def unmet_states(self, t=0):
        return self.inner.unmet_states(t).copy()


@pytest.mark.parametrize("kind", ["exact", "fresh copies", "probabilistic"])
def test_the_game_tables_are_the_controller_tables_of_each_time(kind):
    arena = arenas.from_map(gated_map(6, 9), name="gated")
    if kind == "probabilistic":
        ctrl = ProbabilisticController.for_arena(arena, delta=0.9, horizon=6)
    else:
        ctrl = SafetyController.for_arena(arena)
    source = FreshTables(ctrl) if kind == "fresh copies" else ctrl
    layers = time_layers(source)
    for t in range(ctrl.horizon + 1):
        layer = layers.layer_of[t]
        assert np.array_equal(layers.allowed[layer], ctrl.allowed_table(t).astype(np.int8))
        assert np.array_equal(layers.values[layer], ctrl.action_values(t))
        assert np.array_equal(layers.unmet[layer], ctrl.unmet_states(t))
    if kind != "probabilistic":
        assert len(layers.values) == ctrl.n_layers  # equal neighbours are found by content too
    game = shieldgame.raw_env(arena, controller=ctrl)
    game.reset(options={"start": 0})
    for _ in range(ctrl.horizon + 3):
        expected = ctrl.allowed(game.state_index, game.t).astype(np.int8)
        assert np.array_equal(game.safe_mask(), expected)
        action = int(np.flatnonzero(expected)[-1])
        state, t = game.state_index, game.t
        game.step(action)
        game.step(action)
        assert game.last_step["value"] == ctrl.action_values(t)[state, action]
        assert game.last_step["below_threshold"] == bool(ctrl.unmet_states(t)[state])
        if game.terminations["learner"] or game.truncations["learner"]:
            break


# ---------------------------------------------------------------------------
# DynaQ's planning list
# ---------------------------------------------------------------------------
_pair_event = st.tuples(st.integers(0, 5), st.integers(0, 2), st.integers(0, 5), st.booleans())
operations = st.lists(
    st.one_of(
        st.tuples(st.just("observe"), _pair_event),
        st.tuples(st.just("observe"), _pair_event),
        st.tuples(st.just("update"), _pair_event),
        st.tuples(st.just("update"), _pair_event),
        st.tuples(st.just("training"), st.booleans()),
        st.tuples(st.just("replace model"), st.none()),
    ),
    max_size=60,
)


@settings(max_examples=80, deadline=None)
@given(ops=operations, seed=st.integers(0, 2**16))
def test_the_planning_list_is_what_checking_the_whole_model_every_step_gives(ops, seed):
    learners = [DynaQ(6, 3, DynaQConfig(planning_steps=5), seed=seed) for _ in range(2)]
    for op in ops:
        for i, learner in enumerate(learners):
            if i == 1:
                learner._pairs_agree_with = None  # the reference: compare the whole model every time
            kind, event = op
            if kind == "observe":
                s, a, s2, done = event
                learner.observe(Outcome(s, a, a, -1.0, s2, done, False, 0))
            elif kind == "update":
                s, a, s2, done = event
                learner.model.update(s, a, 2.0, s2, done)
            elif kind == "training":
                learner.training = event
            else:
                learner._model = learner.model.copy()
        first, second = learners
        n = int(first._n_pairs[0])
        assert n == int(second._n_pairs[0])
        assert first._pairs[:n].tolist() == second._pairs[:n].tolist()
        assert first.q.tobytes() == second.q.tobytes() and first._rng.tobytes() == second._rng.tobytes()


def test_a_deployed_step_compares_the_model_only_after_it_was_changed_from_outside(monkeypatch):
    import shieldgame.agents.dyna_q as dyna_q_module

    calls = []
    original = dyna_q_module.append_missing_pairs
    monkeypatch.setattr(dyna_q_module, "append_missing_pairs", lambda *args: calls.append(1) or original(*args))
    learner = DynaQ(50, 5, seed=0)
    learner.training = False
    step = Outcome(3, 1, 1, -1.0, 8, False, False, 0)
    for _ in range(20):
        learner.observe(step)
    assert len(calls) == 1  # the first step: nothing known about the list yet
    learner.training = True
    for _ in range(20):
        learner.observe(Outcome(8, 2, 2, -1.0, 7, False, False, 0))
    assert len(calls) == 1
    learner.model.update(40, 0, 1.0, 41)  # recorded by someone else: the next step looks at the whole model
    learner.observe(step)
    learner.observe(step)
    assert len(calls) == 2
    assert 40 * 5 + 0 in learner._pairs[: learner._n_pairs[0]].tolist()


@pytest.mark.parametrize("field", ["planning_steps", "episodes", "max_steps"])
def test_config_counts_are_capped_as_on_the_command_line(field):
    assert getattr(DynaQConfig(**{field: 2**31 - 1}), field) == 2**31 - 1
    with pytest.raises(ValueError, match=rf"{field} must be <= 2147483647, got {2**63}"):
        DynaQConfig(**{field: 2**63})


def test_the_shielded_view_stores_its_masks_once_per_layer_and_reads_each_times_mask():
    from shieldgame import ShieldedEnv
    from shieldgame.agents import FallbackShield

    arena = arenas.from_map(gated_map(6, 9), name="gated")
    ctrl = SafetyController.for_arena(arena)
    view = ShieldedEnv(arena, shield=FallbackShield(ctrl), mode="mask")
    assert view._masks.shape == (ctrl.n_layers, 36, 5)  # not T + 1 = 10 copies of C_t
    view.reset(seed=0, options={"start": 0})
    for _ in range(ctrl.horizon + 3):
        game = view.game
        assert np.array_equal(view.action_masks(), ctrl.allowed(game.state_index, game.t))
        _, _, terminated, truncated, _ = view.step(int(np.flatnonzero(view.action_masks())[-1]))
        if terminated or truncated:
            break
    view.close()


@pytest.mark.parametrize("field", ["planning_steps", "max_sweeps"])
def test_predictive_config_counts_are_capped_as_on_the_command_line(field):
    assert getattr(PredictiveConfig(**{field: 2**31 - 1}), field) == 2**31 - 1
    with pytest.raises(ValueError, match=rf"{field} must be <= 2147483647, got {2**63}"):
        PredictiveConfig(**{field: 2**63})
