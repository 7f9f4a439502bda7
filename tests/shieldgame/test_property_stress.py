"""Safety properties under stress: random labelled maps, random automata, hostile learners, zero violations.

A CI-sized run of :func:`shieldgame.scripts.property_soak.run_property_soak`
(the 100,000-step run is ``python -m shieldgame.scripts.property_soak``):
every executed step is checked against the map text and the automaton's own
table, independently of the product code.
"""

from __future__ import annotations

import numpy as np
import pytest

from shieldgame.scripts import property_soak


def test_random_properties_on_random_maps_are_never_violated() -> None:
    summary = property_soak.run_property_soak(12_000, seed=20240611, steps_per_map=400)
    assert summary["steps"] >= 12_000
    assert summary["violations"] == 0, "\n".join(summary["problems"])
    pairs = summary["per_pair"]
    assert all(c["steps"] > 0 for c in pairs.values()), pairs
    # the run exercised what it claims: the adversary is corrected, the predictive shield plans
    assert pairs["adversarial/fallback"]["interventions"] > 100
    assert pairs["adversarial/predictive"]["planned"] > 50
    assert summary["maps"] >= 30


def test_the_check_catches_an_unshielded_adversary(monkeypatch: pytest.MonkeyPatch) -> None:
    """Mutation check: with the fallback shield replaced by a pass-through, the adversary's violations are found."""
    import shieldgame.agents.shields as shields_module
    from shieldgame.agents.shields import PassThroughShield

    monkeypatch.setattr(shields_module, "FallbackShield", lambda controller: PassThroughShield())
    rng = np.random.default_rng(5)
    found = 0
    for _ in range(20):
        result = property_soak.soak_property_map(
            property_soak.labelled_map(rng),
            property_soak.random_property(rng),
            "adversarial",
            "fallback",
            rng,
            steps=200,
        )
        found += result["violations"]
    assert found > 0


def test_the_random_properties_are_safety_automata_over_the_map_labels() -> None:
    rng = np.random.default_rng(0)
    for _ in range(50):
        automaton = property_soak.random_property(rng)
        assert set(automaton.atoms) <= {"a", "b", "hazard", "gate", "start", "goal"}
        assert not automaton.rejecting[automaton.initial]
        grid = property_soak.labelled_map(rng)
        assert set("".join(grid.rows)) <= set(".SGX#Dabc")
