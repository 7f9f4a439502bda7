"""The shields: configuration, Algorithm 1's pinned semantics, safety on random maps, compiled == reference."""

from __future__ import annotations

import functools

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from shieldgame import SafetyController, arenas
from shieldgame.agents import make_shield
from shieldgame.agents.dyna_q import DynaQ, DynaQConfig
from shieldgame.agents.registry import shield_names
from shieldgame.agents.shields import FallbackShield, PassThroughShield, PredictiveConfig, PredictiveShield
from shieldgame.agents.simple import AdversarialAgent, RandomAgent
from shieldgame.episode_loop import play
from shieldgame.game import env
from shieldgame.sample_model import SampleModel
from shieldgame.window import reach_window, window
from tests.helpers.strategies import GridMap, grid_maps

UP, DOWN, LEFT, RIGHT, STOP = range(5)
SETTINGS = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


@functools.lru_cache(maxsize=None)
def _trained(name: str) -> DynaQ:
    """Dyna-Q trained in the training arena (the paper's set-up), deployed greedily."""
    train = arenas.make(name, phase="train")
    learner = DynaQ.for_arena(train, seed=0)
    learner.train(train, seed=0)
    learner.training = False
    return learner


def _copy(learner: DynaQ) -> DynaQ:
    other = DynaQ(learner.n_states, learner.n_actions, learner.config)
    other.q[:] = learner.q
    other._model = learner.model.copy()
    other.training = False
    return other


def _obs(state: int, proposed: int, t: int) -> dict:
    return {"observation": np.array([state, proposed, t], dtype=np.int64)}


# ---------------------------------------------------------------------------
# configuration and registry
# ---------------------------------------------------------------------------
def test_predictive_config_defaults_and_validation():
    cfg = PredictiveConfig()
    assert (cfg.horizon, cfg.planning_steps, cfg.alpha, cfg.gamma, cfg.epsilon, cfg.planning) == (
        1,
        3000,
        0.1,
        0.99,
        0.1,
        "compiled",
    )
    with pytest.raises(AttributeError):
        cfg.horizon = 2  # frozen
    for bad, err in [
        (dict(horizon=-1), ValueError),
        (dict(horizon=1.5), TypeError),
        (dict(planning_steps=-3), ValueError),
        (dict(alpha=0.0), ValueError),
        (dict(gamma=1.0), ValueError),
        (dict(epsilon=1.5), ValueError),
        (dict(planning="fast"), ValueError),
        (dict(seed=-1), ValueError),
        (dict(alpha="0.1"), TypeError),
    ]:
        with pytest.raises(err):
            PredictiveConfig(**bad)


def test_registry_builds_every_shield():
    arena = arenas.make("paper-gate", phase="test")
    ctrl = SafetyController.for_arena(arena)
    assert shield_names() == ["pass-through", "fallback", "predictive"]
    assert isinstance(make_shield("pass-through"), PassThroughShield)
    assert isinstance(make_shield("fallback", ctrl), FallbackShield)
    shield = make_shield("predictive", ctrl, _trained("paper-gate"), horizon=2, planning_steps=100)
    assert isinstance(shield, PredictiveShield) and shield.config.horizon == 2
    with pytest.raises(ValueError, match="learner"):
        make_shield("predictive", ctrl)
    with pytest.raises(ValueError, match="unknown shield"):
        make_shield("magic", ctrl)
    with pytest.raises(TypeError, match="q_values"):
        PredictiveShield(ctrl, RandomAgent(5))
    with pytest.raises(ValueError, match="sample model"):
        PredictiveShield(ctrl, _trained("paper-obstacle"))  # 49 states, the gate arena has 36


# ---------------------------------------------------------------------------
# the simple shields
# ---------------------------------------------------------------------------
def test_pass_through_and_fallback():
    arena = arenas.make("paper-gate", phase="test")
    ctrl = SafetyController.for_arena(arena)
    assert PassThroughShield().act(_obs(9, DOWN, 0)) == DOWN
    shield = FallbackShield(ctrl)
    assert shield.act(_obs(9, DOWN, 0)) == STOP and shield.last_diagnostics["reason"] == "replaced: unsafe"
    assert shield.act(_obs(9, DOWN, 2)) == DOWN and shield.last_diagnostics["reason"] == "safe"  # opens at 3
    with pytest.raises(ValueError, match="shield observation"):
        shield.act({"observation": 9})


# ---------------------------------------------------------------------------
# Algorithm 1 semantics
# ---------------------------------------------------------------------------
def test_verified_safe_proposal_is_applied_unchanged():
    ctrl = SafetyController.for_arena(arenas.make("paper-obstacle", phase="test"))
    learner = _trained("paper-obstacle")
    shield = PredictiveShield(ctrl, learner, PredictiveConfig(horizon=1, seed=0))
    assert shield.act(_obs(0, DOWN, 0)) == DOWN  # 0 -> 7 -> 14: far from cells 23-26
    d = shield.last_diagnostics
    assert d["reason"] == "verified safe" and not d["planned"] and d["updates"] == 0 and d["seconds"] > 0


def test_horizon_decides_what_is_verified():
    """Cell 9 (0-based 8): down reaches 15, whose greedy move (down) enters the obstacle 22."""
    ctrl = SafetyController.for_arena(arenas.make("paper-obstacle", phase="test"))
    learner = _trained("paper-obstacle")
    assert np.argmax(learner.q_values(15)) == DOWN
    n0 = PredictiveShield(ctrl, learner, PredictiveConfig(horizon=0, seed=0))
    assert n0.act(_obs(8, DOWN, 0)) == DOWN and n0.last_diagnostics["reason"] == "verified safe"
    n1 = PredictiveShield(ctrl, learner, PredictiveConfig(horizon=1, seed=0))
    applied = n1.act(_obs(8, DOWN, 0))
    d = n1.last_diagnostics
    assert d["planned"] and d["reason"].startswith("planned over 5 states")
    assert (d["reach_n"], d["reach_n1"]) == (
        5,
        11,
    )  # (1, 1): the top and left edges clip the diamond and 0 < d["updates"] <= 3000
    assert ctrl.allowed(8, 0)[applied]


def test_planning_updates_proposed_pair_with_corrected_outcome():
    """Q_W(s', a') moves toward the outcome of M(s', a_safe(s', a')), not of M(s', a')."""
    arena = arenas.make("paper-gate", phase="test")
    ctrl = SafetyController.for_arena(arena)

    class Learner:
        def __init__(self):
            self.q = np.zeros((36, 5))
            self.q[9] = [0, 10, 0, 0, 0]  # wants down, into the closed gate
            self.q[15] = [0, 0, 0, 0, 100.0]
            self.model = SampleModel(36, 5)
            self.model.update(9, DOWN, -1.0, 15)

        def q_values(self, s):
            return self.q[s].copy()

    learner = Learner()
    for mode in ("compiled", "reference"):
        cfg = PredictiveConfig(horizon=0, planning_steps=5, epsilon=0, planning=mode, seed=0)
        # M(9, down) is known but a_safe(9, down) = stop, and M(9, stop) is not: every sample is skipped
        shield = PredictiveShield(ctrl, learner, cfg)
        assert shield.act(_obs(9, DOWN, 0)) == STOP
        assert shield.last_diagnostics["updates"] == 0
    learner.model.update(9, STOP, -2.0, 9)
    target = -2.0 + 0.99 * 10  # the corrected pair's outcome: stop, back in 9
    # The pairs are (9, down), (9, stop); one backup each, on a seed whose single draw picks it.
    for pair, row_after in ((0, [0, 10 + 0.1 * (target - 10), 0, 0, 0]), (1, [0, 10, 0, 0, 0.1 * target])):
        seed = _seed_drawing(pair, n_pairs=2)
        for mode in ("compiled", "reference"):
            cfg = PredictiveConfig(horizon=0, planning_steps=1, epsilon=0, planning=mode, seed=seed)
            shield = PredictiveShield(ctrl, learner, cfg)
            shield.act(_obs(9, DOWN, 0))
            assert shield.last_diagnostics["updates"] == 1
            # pair 0: the proposed pair (9, down), whose correction is stop, takes the value of
            # stopping; the corrected pair (9, stop) itself is left alone
            assert shield.last_q_w[9].tolist() == row_after, (pair, mode)
            assert shield.last_q_w[15][STOP] == 100.0  # in Reach-bar(9, 1) but not in Reach-bar(9, 0): not updated
    assert learner.q[9].tolist() == [0, 10, 0, 0, 0]  # the learner's Q is never touched


def _seed_drawing(index: int, n_pairs: int) -> int:
    """The first shield seed whose first planning draw (K = 1) is pair ``index``."""
    return next(
        s for s in range(1000) if np.random.default_rng(s).integers(n_pairs, size=1, dtype=np.int64)[0] == index
    )


def test_planning_corrects_with_c_t_at_the_decision_time_not_c_0():
    """The gate (cell 15) is closed until t = 3: a_safe(9, down) is stop at t = 0 and down at t = 2.

    Planning at t = 2 must back up the proposal (9, down) with M(9, down), the
    move C_2 allows; with C_0 it would take M(9, stop)'s value instead.
    """
    arena = arenas.make("paper-gate", phase="test")
    ctrl = SafetyController.for_arena(arena)
    assert ctrl.a_safe(9, DOWN, 0) == STOP and ctrl.a_safe(9, DOWN, 2) == DOWN  # C_0 and C_2 differ on the window

    class Learner:
        def __init__(self):
            self.q = np.zeros((36, 5))
            self.q[9] = [0, 10, 0, 0, 0]
            self.q[15] = [0, 0, 0, 0, 100.0]
            self.model = SampleModel(36, 5)
            self.model.update(9, DOWN, -1.0, 15)
            self.model.update(9, STOP, -2.0, 9)

        def q_values(self, s):
            return self.q[s].copy()

    through_gate = 10 + 0.1 * ((-1.0 + 0.99 * 100.0) - 10)  # M(9, down): into the open gate, Q(15) = 100
    stopping = 10 + 0.1 * ((-2.0 + 0.99 * 10.0) - 10)  # M(9, stop): stay in 9
    seed = _seed_drawing(0, n_pairs=2)  # the one backup is on (9, down)
    for mode in ("compiled", "reference"):
        for t, expected in ((2, through_gate), (0, stopping), (3, through_gate), (7, through_gate)):
            shield = PredictiveShield(
                ctrl, Learner(), PredictiveConfig(horizon=0, planning_steps=1, planning=mode, seed=seed)
            )
            plan = shield.plan(9, t)
            assert plan.updates == 1 and plan.window.t == t
            assert plan.q_w[9].tolist() == [0, expected, 0, 0, 0], (mode, t)


def test_the_verified_safe_check_honours_n():
    """Obstacle arena, column 1: cells 1, 8, 15 free, 22 a hazard; the learner's greedy action is down everywhere.

    "down at 1, then greedy" is safe for N = 0 and 1 and reaches the hazard
    at N = 2; from 8 it is safe for N = 0 only. Each N gives its own answer,
    for a tabular learner (the compiled table path) and any other learner
    (state-by-state q_values), and the shield plans exactly when the check fails.
    """
    arena = arenas.make("paper-obstacle", phase="test")
    ctrl = SafetyController.for_arena(arena)
    assert arena.unwrapped.hazards(0)[22] and not arena.unwrapped.hazards(0)[[1, 8, 15]].any()
    table = DynaQ.for_arena(arena, seed=0)
    table.q[:, DOWN] = 1.0
    table.training = False

    class Other:
        model = table.model

        def q_values(self, s):
            return table.q[s].copy()

    expected = {(1, 0): True, (1, 1): True, (1, 2): False, (1, 3): False, (8, 0): True, (8, 1): False, (8, 2): False}
    for learner in (table, Other()):
        for (state, n), safe in expected.items():
            shield = PredictiveShield(ctrl, learner, PredictiveConfig(horizon=n, planning_steps=10, seed=0))
            assert shield.verified_safe(state, DOWN, 0) is safe, (type(learner).__name__, state, n)
            _, diag = shield.decide(state, DOWN, 0)
            assert diag["planned"] is not safe and (diag["reason"] == "verified safe") is safe


def test_epsilon_one_explores_and_zero_planning_keeps_learner_values():
    ctrl = SafetyController.for_arena(arenas.make("paper-obstacle", phase="test"))
    learner = _trained("paper-obstacle")
    explore = PredictiveShield(ctrl, learner, PredictiveConfig(horizon=1, planning_steps=10, epsilon=1.0, seed=3))
    for _ in range(5):
        explore.act(_obs(15, DOWN, 0))
        assert explore.last_diagnostics["explored"]
    frozen = PredictiveShield(ctrl, learner, PredictiveConfig(horizon=1, planning_steps=0, epsilon=0.0, seed=3))
    applied = frozen.act(_obs(15, DOWN, 0))
    assert frozen.last_diagnostics["updates"] == 0
    assert applied == ctrl.a_safe(15, int(np.argmax(learner.q_values(15))), 0)  # the post-posed answer


def test_reset_seed_reproduces_decisions():
    ctrl = SafetyController.for_arena(arenas.make("paper-obstacle", phase="test"))
    shield = PredictiveShield(
        ctrl, _trained("paper-obstacle"), PredictiveConfig(horizon=1, planning_steps=200, epsilon=0.5)
    )
    runs = []
    for _ in range(2):
        shield.reset(seed=42)
        runs.append([shield.act(_obs(s, DOWN, 0)) for s in (14, 15, 16, 17)])
    assert runs[0] == runs[1]


class _CountingLearner:
    """A Dyna-Q stand-in that records how many states each q_values call asked for."""

    def __init__(self, learner):
        self.inner = learner
        self.model = learner.model
        self.sizes = []

    def q_values(self, states):
        self.sizes.append(int(np.size(states)))
        return self.inner.q_values(states)


def test_decision_is_local_in_a_large_world():
    rows = ["S" + "." * 59] + ["." * 60] * 58 + ["." * 59 + "G"]
    arena = arenas.from_map("\n".join(rows), max_steps=50)
    ctrl = SafetyController.for_arena(arena)
    dyna = DynaQ.for_arena(arena, DynaQConfig(episodes=3, max_steps=50), seed=0)
    dyna.train(arena, seed=0)
    learner = _CountingLearner(dyna)
    win = window(ctrl, dyna.model, 30 * 60 + 30, 0, 2)
    assert (len(win.reach_n), len(win.reach_n1)) == (13, 25)
    states, dist = reach_window(ctrl.model.successors, 30 * 60 + 30, 3)
    assert len(states) == 25 and dist.max() == 3 and np.all(np.diff(states) > 0)
    shield = PredictiveShield(ctrl, learner, PredictiveConfig(horizon=2, planning_steps=500, seed=0))
    shield._plan_compiled(30 * 60 + 30, 0)
    assert max(learner.sizes) <= 25  # the copy is the window's, never the whole Q-table (3600 states)


# ---------------------------------------------------------------------------
# compiled == reference, bit for bit
# ---------------------------------------------------------------------------
def _decide_both(ctrl, learner, state, proposed, t, horizon, seed, k):
    out = []
    for mode in ("compiled", "reference"):
        shield = PredictiveShield(
            ctrl, learner, PredictiveConfig(horizon=horizon, planning_steps=k, epsilon=0.3, planning=mode, seed=seed)
        )
        applied = shield.act(_obs(state, proposed, t))
        diag = {k_: v for k_, v in shield.last_diagnostics.items() if k_ != "seconds"}
        q_w = None if shield.last_q_w is None else {s: shield.last_q_w[s].copy() for s in shield.last_q_w}
        out.append((applied, diag, q_w, shield.rng.random()))
    return out


@pytest.mark.parametrize("name", ["paper-obstacle", "paper-gate"])
def test_compiled_and_reference_planning_are_bit_identical(name):
    test_arena = arenas.make(name, phase="test")
    ctrl = SafetyController.for_arena(test_arena)
    trained = _copy(_trained(name))
    # a model that disagrees with F (a teleport) puts a next-state outside the window
    trained.model.update(16, RIGHT, -1.0, 0)
    noisy = _copy(trained)  # random values: varied greedy policies and ties broken by value
    noisy.q[:] = np.random.default_rng(1).normal(size=noisy.q.shape)
    rng = np.random.default_rng(0)
    planned = 0
    for learner in (trained, noisy):
        probe = PredictiveShield(ctrl, learner, PredictiveConfig(horizon=1))
        for t in (0, 2, 5):
            dom = np.flatnonzero(ctrl.domain(t))
            for state in rng.choice(dom, size=min(len(dom), 12), replace=False):
                for horizon in (0, 1, 2):
                    seed = int(rng.integers(1000))
                    # mostly a proposal that fails the check, so that the shield plans
                    unverified = [a for a in range(5) if not probe.verified_safe(int(state), a, t)]
                    proposed = unverified[0] if unverified and rng.random() < 0.8 else int(rng.integers(5))
                    (a1, d1, q1, r1), (a2, d2, q2, r2) = _decide_both(
                        ctrl, learner, int(state), proposed, t, horizon, seed, 150
                    )
                    assert a1 == a2 and d1 == d2 and r1 == r2  # same decision, same generator state afterwards
                    if d1["planned"]:
                        planned += 1
                        assert q1.keys() == q2.keys()
                        for s in q1:
                            assert np.array_equal(q1[s], q2[s]), (state, horizon, s)
    assert planned > 40, planned


def test_compiled_and_reference_give_the_same_deployment_trace():
    test_arena = arenas.make("paper-obstacle", phase="test")
    ctrl = SafetyController.for_arena(test_arena)
    traces = []
    for mode in ("compiled", "reference"):
        learner = _copy(_trained("paper-obstacle"))
        shield = PredictiveShield(ctrl, learner, PredictiveConfig(horizon=1, planning_steps=300, planning=mode))
        trace = play(
            env(test_arena), {"learner": learner, "shield": shield}, episodes=2, seed=1, starts=[1, 8], max_cycles=40
        )
        traces.append([(r.state, r.proposed, r.applied, r.diagnostics["reason"]) for r in trace])
    assert traces[0] == traces[1]


def test_works_with_the_torch_q_network():
    pytest.importorskip("torch")
    from shieldgame.agents.qnetwork import QNetwork

    train, test_arena = arenas.make("paper-gate", phase="train"), arenas.make("paper-gate", phase="test")
    ctrl = SafetyController.for_arena(test_arena)
    qnet = QNetwork.for_arena(train, seed=0)
    qnet.training = False
    dyna = _trained("paper-gate")
    qnet.model.next_state[:] = dyna.model.next_state  # a filled-in sample model, as after training
    qnet.model.reward[:] = dyna.model.reward
    qnet.model.terminal[:] = dyna.model.terminal
    results = []
    for mode in ("compiled", "reference"):
        shield = PredictiveShield(ctrl, qnet, PredictiveConfig(horizon=1, planning_steps=200, planning=mode, seed=0))
        trace = play(
            env(test_arena, enforce_safety=False),
            {"learner": RandomAgent(5), "shield": shield},
            episodes=3,
            seed=0,
            max_cycles=30,
        )
        assert not trace.column("collision").any() and trace.column("verified_safe").all()
        results.append([(r.state, r.applied) for r in trace])
    assert results[0] == results[1]


# ---------------------------------------------------------------------------
# zero collisions on random maps with gates, for any proposer
# ---------------------------------------------------------------------------
STEPS_PER_MAP = 200


def test_shields_never_collide_on_random_maps():
    """Random maps with gates, random and adversarial proposers: 200 shielded steps on each of 60 maps, none unsafe.

    The game runs with ``enforce_safety=False`` so the shield alone stands
    between the proposer and the hazards. Every map plays episodes until it
    has exactly ``STEPS_PER_MAP`` steps, so the total is fixed by the example
    count, not by how soon random episodes happen to end.
    """
    count = {"steps": 0, "examples": 0, "gated": 0, "planned": 0}

    @settings(max_examples=60, **SETTINGS)
    @given(
        grid=grid_maps(max_size=9, max_open_time=5),
        seed=st.integers(0, 2**31 - 1),
        adversarial=st.booleans(),
        predictive=st.booleans(),
        horizon=st.integers(0, 2),
    )
    def run(grid: GridMap, seed: int, adversarial: bool, predictive: bool, horizon: int) -> None:
        arena = arenas.from_map(grid.text, gate_open=grid.schedule, max_steps=400)
        ctrl = SafetyController.for_arena(arena)
        proposer = AdversarialAgent.from_arena(arena) if adversarial else RandomAgent(5, seed=seed)
        if predictive:
            values = DynaQ.for_arena(arena, DynaQConfig(episodes=10, max_steps=60), seed=seed)
            values.train(arena, seed=seed)
            shield = PredictiveShield(ctrl, values, PredictiveConfig(horizon=horizon, planning_steps=50, seed=seed))
        else:
            shield = FallbackShield(ctrl)
        game = env(arena, enforce_safety=False)
        steps = 0
        for episode in range(STEPS_PER_MAP):  # each episode has at least one step
            trace = play(
                game,
                {"learner": proposer, "shield": shield},
                episodes=1,
                seed=seed + episode,
                max_cycles=min(250, STEPS_PER_MAP - steps),
            )
            assert not trace.column("collision").any()
            assert trace.column("verified_safe").all()  # every applied action was in C_t(s)
            steps += len(trace)
            count["planned"] += int(np.nansum(trace.column("diag_planned"))) if predictive and len(trace) else 0
            if steps >= STEPS_PER_MAP:
                break
        assert steps == STEPS_PER_MAP
        count["steps"] += steps
        count["examples"] += 1
        count["gated"] += bool(grid.gate_open)

    run()
    print(f"shielded game steps: {count}")
    # Hypothesis runs max_examples examples (nothing here is filtered), so the
    # total is 60 x 200 = 12,000 in every run, under any profile.
    assert count["steps"] == STEPS_PER_MAP * count["examples"] >= 10_000, count
    assert count["gated"] > 0 and count["planned"] > 0, count
