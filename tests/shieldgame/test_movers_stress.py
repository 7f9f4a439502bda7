"""Safety under stress with movers: random and adversarial learners, random and chasing movers, both shields.

The CI-sized run of ``shieldgame movers soak`` (the long one, 100,000 steps,
is docs/movers.md's): every step is checked against the exact controller and,
independently of the controllers and the product layer, against the map's
own rules (scripts/mover_soak.py).
"""

from __future__ import annotations

import pytest

from shieldgame.scripts import mover_soak


def test_random_and_adversarial_learners_never_meet_a_mover_under_either_shield():
    summary = mover_soak.run_mover_soak(2_400, seed=20261222, steps_per_map=150)
    assert summary["steps"] >= 2_400
    assert summary["contacts"] == 0 and summary["unsafe"] == 0, "\n".join(summary["violations"])
    assert not summary["violations"]
    combos = {
        f"{lrn}/{pol}/{sh}" for lrn in mover_soak.LEARNERS for pol in mover_soak.POLICIES for sh in mover_soak.SHIELDS
    }
    assert set(summary["per"]) == combos  # the run exercised every learner, mover policy and shield
    for key in combos:
        assert summary["per"][key]["steps"] >= 150, summary["per"]
    adversarial = sum(c["interventions"] for k, c in summary["per"].items() if k.startswith("adversarial"))
    assert adversarial > 100  # the adversary keeps the shields busy


def test_the_checks_catch_an_unshielded_adversary(monkeypatch: pytest.MonkeyPatch):
    """Mutation check: with the exact shield replaced by a pass-through, the contacts are counted and named."""
    import shieldgame.agents.shields as shields_module
    from shieldgame.agents.shields import PassThroughShield

    monkeypatch.setattr(shields_module, "FallbackShield", lambda controller: PassThroughShield())
    summary = mover_soak.run_mover_soak(800, seed=3, steps_per_map=100)
    exact = [c for k, c in summary["per"].items() if k.endswith("/exact")]
    assert sum(c["contacts"] for c in exact) > 0
    assert any("contact with mover" in v for v in summary["violations"])
