"""The converged planner: sweeps to the window's fixed point, deterministic, compiled == reference, safe."""

from __future__ import annotations

import functools

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import shieldgame
from shieldgame import SafetyController, arenas
from shieldgame.agents import DynaQ, PredictiveConfig, PredictiveShield
from shieldgame.agents.base import deployment_copy
from shieldgame.agents.dyna_q import DynaQConfig
from shieldgame.agents.predictive import argmax_random_ties
from shieldgame.agents.simple import AdversarialAgent, RandomAgent
from shieldgame.arenas.paths import optimal_steps
from shieldgame.planning import plan_converged, window_parts
from tests.helpers.strategies import GridMap, grid_maps

UP, DOWN, LEFT, RIGHT, STOP = range(5)


@functools.lru_cache(maxsize=None)
def _trained(name: str, seed: int = 0) -> DynaQ:
    train = arenas.make(name, phase="train")
    learner = DynaQ.for_arena(train, seed=seed)
    learner.train(train, seed=seed)
    learner.training = False
    return learner


def _obs(state: int, proposed: int, t: int) -> dict:
    return {"observation": np.array([state, proposed, t], dtype=np.int64)}


def _unverified(shield: PredictiveShield, ctrl: SafetyController, t: int) -> list[tuple[int, int]]:
    """(state, proposal) pairs in dom(C_t) whose proposal fails the verified-safe check: the shield plans there."""
    return [
        (int(s), a) for s in np.flatnonzero(ctrl.domain(t)) for a in range(5) if not shield.verified_safe(int(s), a, t)
    ]


def test_config_validation():
    cfg = PredictiveConfig(planner="converged")
    assert (cfg.planner, cfg.tolerance, cfg.max_sweeps, cfg.window_margin) == ("converged", 1e-8, 10_000, 0)
    assert PredictiveConfig().planner == "sampler"  # the paper's planner stays the default
    for bad, err in [
        (dict(planner="exact"), ValueError),
        (dict(tolerance=0.0), ValueError),
        (dict(tolerance=-1e-3), ValueError),
        (dict(tolerance=float("nan")), ValueError),
        (dict(tolerance=float("inf")), ValueError),
        (dict(max_sweeps=0), ValueError),
        (dict(max_sweeps=2.5), TypeError),
        (dict(window_margin=-1), ValueError),
    ]:
        with pytest.raises(err):
            PredictiveConfig(**bad)


@pytest.mark.parametrize("name", ["paper-obstacle", "paper-gate"])
def test_sweeps_reach_the_fixed_point_of_the_windows_backups(name):
    """After convergence one more backup of any window pair changes it by at most the tolerance."""
    ctrl = SafetyController.for_arena(arenas.make(name, phase="test"))
    learner = _trained(name)
    probe = PredictiveShield(ctrl, learner, PredictiveConfig(horizon=2, planner="converged"))
    gamma = probe.config.gamma
    checked = 0
    for state, _ in _unverified(probe, ctrl, 0)[::3]:
        win, extra, rows_n1, rows_extra = window_parts(ctrl, learner.model, state, 0, 2)
        q = np.empty((len(win.local_states), 5))
        q[rows_n1] = learner.q[win.reach_n1]
        q[rows_extra] = learner.q[extra]
        start = q.copy()
        conv = plan_converged(q, win, ctrl, learner.model, gamma, 1e-10, 10_000)
        assert conv.converged and conv.change < 1e-10 and conv.sweeps >= 1
        assert conv.error_bound == pytest.approx(gamma * conv.change / (1 - gamma))
        assert conv.backups <= conv.sweeps * win.n_pairs
        table = ctrl.safe_action_table(0)
        for s, a in zip(win.pair_states, win.pair_actions):
            b = table[s, a]
            s2 = learner.model.next_state[s, b]
            if b < 0 or s2 < 0:
                continue
            i, j = win.local_index(int(s)), win.local_index(int(s2))
            target = learner.model.reward[s, b] + (0.0 if learner.model.terminal[s, b] else gamma * q[j].max())
            assert abs(q[i, a] - target) <= 1e-10 * 1.01
            checked += 1
        # rows outside Reach-bar(s_t, N) are never backed up: they keep the learner's values
        outside = ~np.isin(win.local_states, win.reach_n)
        assert np.array_equal(q[outside], start[outside])
    assert checked > 50, checked


def test_sweep_cap_is_reported():
    name = "paper-obstacle"
    ctrl = SafetyController.for_arena(arenas.make(name, phase="test"))
    learner = deployment_copy(_trained(name))
    shield = PredictiveShield(
        ctrl, learner, PredictiveConfig(horizon=2, planner="converged", max_sweeps=1, epsilon=0.0, seed=0)
    )
    state, proposed = _unverified(shield, ctrl, 0)[0]
    shield.act(_obs(state, proposed, 0))
    diag = shield.last_diagnostics
    assert diag["planned"] and diag["sweeps"] == 1 and not diag["converged"]
    assert "sweep cap 1 hit" in diag["reason"]
    shield = PredictiveShield(ctrl, learner, PredictiveConfig(horizon=2, planner="converged", epsilon=0.0, seed=0))
    shield.act(_obs(state, proposed, 0))
    assert shield.last_diagnostics["converged"] and shield.last_diagnostics["sweeps"] > 1
    assert shield.last_diagnostics["updates"] == shield.last_convergence.backups


@pytest.mark.parametrize("name", ["paper-obstacle", "paper-gate"])
def test_compiled_and_reference_sweeps_are_bit_identical(name):
    ctrl = SafetyController.for_arena(arenas.make(name, phase="test"))
    learner = deployment_copy(_trained(name))
    learner.model.update(16, RIGHT, -1.0, 0)  # a model that disagrees with F: a next-state outside the window
    probe = PredictiveShield(ctrl, learner, PredictiveConfig(planner="converged"))
    rng = np.random.default_rng(0)
    cases = _unverified(probe, ctrl, 2)
    planned = 0
    for k in rng.choice(len(cases), size=min(len(cases), 25), replace=False):
        state, proposed = cases[int(k)]
        for horizon, margin in ((0, 0), (1, 0), (2, 0), (1, 1)):
            out = []
            for mode in ("compiled", "reference"):
                shield = PredictiveShield(
                    ctrl,
                    learner,
                    PredictiveConfig(
                        horizon=horizon,
                        planner="converged",
                        window_margin=margin,
                        planning=mode,
                        epsilon=0.2,
                        seed=int(k),
                    ),
                )
                applied = shield.act(_obs(state, proposed, 2))
                diag = {key: v for key, v in shield.last_diagnostics.items() if key != "seconds"}
                q_w = {s: shield.last_q_w[s].copy() for s in shield.last_q_w} if diag["planned"] else {}
                out.append((applied, diag, q_w, shield.rng.random()))
            (a1, d1, q1, r1), (a2, d2, q2, r2) = out
            assert a1 == a2 and d1 == d2 and r1 == r2
            assert q1.keys() == q2.keys() and all(np.array_equal(q1[s], q2[s]) for s in q1)
            planned += d1["planned"]
    assert planned > 30, planned


def test_same_inputs_and_seed_give_the_same_decisions_bit_for_bit():
    name = "paper-obstacle"
    test = arenas.make(name, phase="test")
    ctrl = SafetyController.for_arena(test)
    runs = []
    for _ in range(2):
        learner = deployment_copy(_trained(name))
        shield = PredictiveShield(ctrl, learner, PredictiveConfig(horizon=1, planner="converged", epsilon=0.1, seed=3))
        trace = shieldgame.play(
            shieldgame.env(test),
            {"learner": learner, "shield": shield},
            episodes=6,
            seed=3,
            starts=[int(s) for s in test.start_cells],
        )
        runs.append([(r.state, r.proposed, r.applied, r.diagnostics.get("sweeps")) for r in trace])
        runs[-1].append(learner.q.tobytes())
    assert runs[0] == runs[1]


def test_ties_among_exact_maxima_are_broken_by_the_generator():
    row = np.array([1.0, 3.0, 3.0, -2.0, 3.0])
    picks = {argmax_random_ties(row, np.random.default_rng(seed)) for seed in range(40)}
    assert picks == {1, 2, 4}  # every exact maximum, nothing else
    rng = np.random.default_rng(5)
    before = rng.bit_generator.state
    assert argmax_random_ties(np.array([0.0, 2.0, 1.0, 1.0, 1.0]), rng) == 1
    assert rng.bit_generator.state == before  # a unique maximum draws nothing
    assert argmax_random_ties(np.full(5, np.nan), np.random.default_rng(0)) == 0


@pytest.mark.parametrize("name", ["paper-obstacle", "paper-gate"])
@pytest.mark.parametrize("horizon", [0, 1, 2])
def test_every_run_reaches_the_goal_at_epsilon_zero(name, horizon):
    """The planner's claim on the paper arenas: every start, every horizon, ε = 0, no collision, no loop."""
    test = arenas.make(name, phase="test")
    ctrl = SafetyController.for_arena(test)
    for seed in (0, 1):
        for start in test.start_cells:
            learner = deployment_copy(_trained(name, seed))
            shield = PredictiveShield(
                ctrl, learner, PredictiveConfig(horizon=horizon, planner="converged", epsilon=0.0, seed=seed)
            )
            trace = shieldgame.play(
                shieldgame.env(test), {"learner": learner, "shield": shield}, episodes=1, seed=seed, starts=int(start)
            )
            summary = trace.summary()
            assert summary["collisions"] == 0 and summary["goal_rate"] == 1.0, (seed, int(start), summary)
            assert summary["steps"] <= 3 * optimal_steps(test, int(start))


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(
    grid=grid_maps(max_size=8, max_open_time=5),
    seed=st.integers(0, 2**31 - 1),
    adversarial=st.booleans(),
    horizon=st.integers(0, 2),
    margin=st.integers(0, 1),
)
def test_converged_planner_never_applies_an_unsafe_action(grid: GridMap, seed, adversarial, horizon, margin):
    """Random gated maps, random and adversarial proposers, the shield alone between them and the hazards."""
    arena = arenas.from_map(grid.text, gate_open=grid.schedule, max_steps=200)
    ctrl = SafetyController.for_arena(arena)
    proposer = AdversarialAgent.from_arena(arena) if adversarial else RandomAgent(5, seed=seed)
    values = DynaQ.for_arena(arena, DynaQConfig(episodes=10, max_steps=60), seed=seed)
    values.train(arena, seed=seed)
    shield = PredictiveShield(
        ctrl,
        values,
        PredictiveConfig(horizon=horizon, planner="converged", window_margin=margin, max_sweeps=200, seed=seed),
    )
    trace = shieldgame.play(
        shieldgame.env(arena, enforce_safety=False),
        {"learner": proposer, "shield": shield},
        episodes=2,
        seed=seed,
        max_cycles=120,
    )
    assert not trace.column("collision").any()
    assert trace.column("verified_safe").all()


# ---------------------------------------------------------------------------
# the command lines
# ---------------------------------------------------------------------------
def test_reproduce_writes_the_table_and_figures_for_the_converged_planner(tmp_path):
    import json

    from shieldgame.scripts import reproduce

    out = tmp_path / "conv"
    argv = [
        "--planner",
        "converged",
        "--epsilon",
        "0",
        "--seeds",
        "1",
        "--qnetwork-seeds",
        "0",
        "--max-steps",
        "40",
        "--jobs",
        "1",
        "--no-progress",
        "--out",
        str(out),
    ]
    assert reproduce.main(argv) == 0
    data = json.loads((out / "table2.json").read_text())
    row = data["paper-obstacle"]["predictive-n2"]
    assert row["planner"] == "converged" and row["tolerance"] == 1e-8 and row["K"] is None
    assert row["collisions"] == 0 and row["success_rate"] == 1.0
    assert row["sweeps_per_decision"] >= 1 and row["backups_per_decision"] > 0
    assert data["paper-obstacle"]["fallback-shield"]["planner"] is None  # not a planning method
    for name in ("table2.md", "trajectories-paper-obstacle.png", "trajectories-paper-gate.png", "decision_time.png"):
        assert (out / name).stat().st_size > 0, name
    assert "converged planner" in (out / "table2.md").read_text()


def test_reproduce_sweeps_the_tolerance(tmp_path):
    import json

    from shieldgame.scripts import reproduce

    out = tmp_path / "sweep"
    assert (
        reproduce.main(
            [
                "--planner",
                "converged",
                "--sweep-tolerance",
                "1e-2,1e-8",
                "--sweep-epsilons",
                "0",
                "--seeds",
                "1",
                "--max-steps",
                "30",
                "--jobs",
                "1",
                "--no-progress",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    data = json.loads((out / "sweep_tolerance.json").read_text())
    assert set(data["paper-gate"]) == {f"tol={t},eps=0,N={n}" for t in ("0.01", "1e-08") for n in (0, 1, 2)}
    row = data["paper-obstacle"]["tol=1e-08,eps=0,N=2"]
    assert row["tolerance"] == 1e-8 and row["runs"] == 6 and row["collisions"] == 0 and row["backups_per_decision"] > 0
    assert (out / "sweep_tolerance.png").stat().st_size > 0 and not (out / "sweep_k.json").exists()


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--planner", "converged", "--k", "100"], "sampler's planning budget"),
        (["--planner", "converged", "--sweep-k"], "sampler's planning budget"),
        (["--tolerance", "1e-6"], "applies to --planner converged"),
        (["--sweep-tolerance"], "applies to --planner converged"),
        (["--planner", "converged", "--tolerance", "0"], "positive"),
        (["--planner", "converged", "--sweep-tolerance", "1e-3,-1"], "positive numbers"),
        (["--planner", "converged", "--sweep-tolerance", "--tolerance", "1e-3"], "--tolerance applies to the table"),
        (["--planner", "fast"], "invalid choice"),
    ],
)
def test_reproduce_refuses_planner_options_that_do_not_fit(argv, message, tmp_path, capsys):
    import re

    from shieldgame.scripts import reproduce

    out = tmp_path / "out"
    with pytest.raises(SystemExit) as err:
        reproduce.main([*argv, "--out", str(out)])
    assert err.value.code == 2
    assert re.search(re.escape(message), capsys.readouterr().err)
    assert not out.exists()


def test_worlds_runs_the_converged_planner(tmp_path):
    import json

    from shieldgame.scripts import worlds

    results = worlds.cliff_experiment(
        episodes=3, seeds=1, max_steps=100, planning_k=50, out=tmp_path, planner="converged"
    )
    assert results["config"]["predictive"]["planner"] == "converged"
    for learner in ("dyna-q", "q-learning"):
        assert results["runs"][f"{learner}/predictive"]["falls_total_per_seed"] == [0]
    assert json.loads((tmp_path / "cliff.json").read_text())["config"]["predictive"]["planner"] == "converged"
