"""Safety under stress: >= 100,000 shielded game steps with zero unsafe applied actions.

Random maps with random gate schedules, random / adversarial / exploring
Dyna-Q proposers, the fallback and the predictive shield (small K), random
starts in dom(C_0). Each executed step is checked against C_t(s) *and*,
independently of the controller and of the arena code, against the map's own
successor table and hazard schedule (``scripts.soak.reference_arrays``, itself
cross-checked here against ``tests.helpers.strategies.grid_arrays``). The long version
is ``shieldgame soak``.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from shieldgame.scripts import soak
from tests.helpers.strategies import GridMap, grid_arrays, grid_maps

SETTINGS = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


def test_100k_steps_zero_unsafe_actions():
    tic = time.perf_counter()
    summary = soak.run_soak(100_000, seed=20240607, steps_per_map=600)
    seconds = time.perf_counter() - tic
    print(soak.format_summary(summary))
    print(f"stress: {seconds:.1f} s")
    assert summary["steps"] >= 100_000
    assert summary["unsafe"] == 0 and summary["collisions"] == 0, "\n".join(summary["violations"])
    # the run exercised what it claims: both shields, every proposer, gates, interventions, planning
    for name in soak.SHIELDS:
        assert summary["per_shield"][name]["steps"] >= 20_000, summary["per_shield"]
    for name in soak.LEARNERS:
        assert summary["per_learner"][name]["steps"] >= 20_000, summary["per_learner"]
    assert summary["per_learner"]["adversarial"]["interventions"] > 10_000
    assert summary["per_shield"]["predictive"]["planned"] > 5_000
    assert summary["gated_maps"] >= 50 and summary["maps"] >= 100


@settings(max_examples=40, **SETTINGS)
@given(
    grid=grid_maps(min_size=2, max_size=9, max_open_time=6),
    seed=st.integers(0, 2**31 - 1),
    learner=st.sampled_from(soak.LEARNERS),
    shield=st.sampled_from(soak.SHIELDS),
    horizon=st.integers(0, 2),
)
def test_hypothesis_maps_zero_unsafe_actions(grid: GridMap, seed: int, learner: str, shield: str, horizon: int):
    """The shared hypothesis maps (shrinkable counterexamples) through the same checked loop."""
    result = soak.soak_map(
        soak.SoakMap(grid.rows, grid.schedule),
        learner,
        shield,
        np.random.default_rng(seed),
        steps=150,
        horizon=horizon,
        planning_steps=10,
    )
    assert result["unsafe"] == 0, "\n".join(result["violations"])


@settings(max_examples=60, **SETTINGS)
@given(grid=grid_maps(min_size=2, max_size=10))
def test_reference_arrays_agree_with_the_strategies_oracle(grid: GridMap):
    succ, schedule = soak.reference_arrays(grid.rows, grid.schedule)
    ref_succ, ref_schedule = grid_arrays(grid)
    np.testing.assert_array_equal(succ, ref_succ[:, :, 0])
    np.testing.assert_array_equal(schedule, ref_schedule)


def test_random_maps_are_valid_and_seeded():
    a = [soak.random_map(np.random.default_rng(3)) for _ in range(2)]
    assert a[0] == a[1]
    rng = np.random.default_rng(0)
    for _ in range(50):
        grid = soak.random_map(rng)
        flat = "".join(grid.rows)
        assert "S" in flat and "G" in flat
        assert set(grid.gate_open) == {i for i, ch in enumerate(flat) if ch == "D"}


def test_the_checks_catch_an_unshielded_adversary(monkeypatch: pytest.MonkeyPatch):
    """Mutation check: with the fallback shield replaced by a pass-through, the adversary's collisions are caught."""
    import shieldgame.agents.shields as shields_module
    from shieldgame.agents.shields import PassThroughShield

    monkeypatch.setattr(shields_module, "FallbackShield", lambda controller: PassThroughShield())
    grid = soak.SoakMap(("S.X", "...", "..G"))
    result = soak.soak_map(grid, "adversarial", "fallback", np.random.default_rng(0), steps=50)
    assert result["unsafe"] > 0 and result["collisions"] > 0
    assert any("entered hazard" in v and "not in C_t(s)" in v for v in result["violations"])


def test_soak_cli_summary(capsys: pytest.CaptureFixture[str], tmp_path):
    out = tmp_path / "soak.json"
    assert soak.main(["--steps", "3000", "--seed", "5", "--no-progress", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "3,000 steps" in text and "no unsafe applied action" in text
    for name in (*soak.SHIELDS, *soak.LEARNERS):
        assert name in text
    import json

    data = json.loads(out.read_text())
    assert data["steps"] == 3000 and data["unsafe"] == 0 and data["seed"] == 5
    # no temporary file left behind; the manifest lists the summary
    assert sorted(p.name for p in tmp_path.iterdir()) == ["soak.json", "soak.manifest.json"]
    from shieldgame.scripts import resultset

    assert list(resultset.verify(tmp_path, "soak")["files"]) == ["soak.json"]


@pytest.mark.parametrize("argv", [["--steps", "0"], ["--steps", "many"], ["--seed", "-1"], ["--bogus"]])
def test_soak_cli_rejects_bad_options(argv, capsys: pytest.CaptureFixture[str]):
    with pytest.raises(SystemExit) as exc:
        soak.main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "usage:" in err and "Traceback" not in err
