"""dom(C_t) against the Storm model checker.

Each model is written as a PRISM MDP: the state ``s`` and a time counter
``k`` in 0..T that saturates at T (the product with the specification's
time), so S_t is the label at ``k = min(t, T)``. Every input of F is one
nondeterministic choice (the maximising scheduler plays the controller); the
set of successors F(s, a) becomes a uniform distribution, so probability 1
of staying safe means *every* successor is fine, the adversarial reading of
F. A hazard transition, and a state without any enabled input, lead to an
unsafe sink. Then ``Pmax=? [G !"unsafe"] = 1`` at (s, k) iff s ∈ dom(C_k).
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings

from tests.helpers.strategies import GridMap, TransitionSystem, grid_as_system, transition_systems

stormpy = pytest.importorskip("stormpy")


def prism_program(system: TransitionSystem) -> str:
    S, A, T = system.n_states, system.n_actions, system.horizon
    tick = f"(k'=min(k+1,{T}))"
    lines = ["mdp", "", "module sigma", f"  s : [0..{S}];  // {S} is the unsafe sink", f"  k : [0..{T}];"]
    for s in range(S):
        usable = False
        for a in range(A):
            succ = sorted(system.F(s, a))
            if not succ:
                continue  # not enabled: no choice
            usable = True
            if system.is_hazard(s, a):
                lines.append(f"  [] s={s} -> (s'={S});  // hazard transition a={a}")
                continue
            branches = " + ".join(f"1/{len(succ)}:(s'={x})&{tick}" for x in succ)
            lines.append(f"  [] s={s} -> {branches};  // a={a}")
        if not usable:
            lines.append(f"  [] s={s} -> (s'={S});  // no enabled input")
    lines += [f"  [] s={S} -> true;", "endmodule", "", "init true endinit", ""]
    terms = [f"s={S}"]
    for k in range(T + 1):
        bad = np.flatnonzero(~system.safe[k])
        if bad.size:
            terms.append(f"(k={k} & (" + " | ".join(f"s={x}" for x in bad) + "))")
    lines.append(f'label "unsafe" = {" | ".join(terms)};')
    return "\n".join(lines) + "\n"


def storm_domains(system: TransitionSystem, tmp_path) -> np.ndarray:
    """bool (T+1, S): Pmax=? [G !"unsafe"] == 1 at (s, k), computed by Storm."""
    path = tmp_path / "sigma.prism"
    path.write_text(prism_program(system))
    program = stormpy.parse_prism_program(str(path))
    prop = stormpy.parse_property('Pmax=? [G !"unsafe"]', program)
    options = stormpy.BuilderOptions([prop])
    options.set_build_state_valuations()
    model = stormpy.build_model(program, options=options)
    values = stormpy.model_checking(model, prop).get_value_vector()
    out = np.zeros((system.horizon + 1, system.n_states), dtype=bool)
    seen = set()
    for state in range(model.nr_states):
        val = json.loads(str(model.state_valuations.to_json(state)))
        s, k = int(val["s"]), int(val["k"])
        seen.add((s, k))
        if s < system.n_states:
            assert values[state] == pytest.approx(1.0, abs=1e-9) or values[state] < 1.0 - 1e-9
            out[k, s] = values[state] >= 1.0 - 1e-9
    assert len(seen) == (system.n_states + 1) * (system.horizon + 1), "every (s, k) is an initial state"
    return out


def _check(system: TransitionSystem, tmp_path) -> None:
    ctrl = system.controller()
    expected = storm_domains(system, tmp_path)
    for t in range(system.horizon + 2):
        np.testing.assert_array_equal(
            ctrl.domain(t), expected[min(t, system.horizon)], err_msg=f"dom(C_{t}) differs from Storm's Pmax = 1 states"
        )


GATE_TEST = GridMap(("..SSS.", "..SSS.", ".XXDXX", "......", "......", "...G.."), ((15, 3),))
OBSTACLE_TEST = GridMap(("SSS....", "SSS....", ".......", ".XXXX..", ".......", ".......", "....G.."))
# a corridor whose gates open one after another; waiting in a pocket is needed
STAGGERED = GridMap(("S.DD.G", "#.#..#", "X.X#XX"), ((2, 2), (3, 5)))
DEAD_ENDS = GridMap(("SXG", "D#X", "..D"), ((3, 4), (8, 1)))


@pytest.mark.parametrize(
    "grid", [GATE_TEST, OBSTACLE_TEST, STAGGERED, DEAD_ENDS], ids=["gate", "obstacle", "staggered", "dead-ends"]
)
def test_grid_domains_match_storm(grid: GridMap, tmp_path):
    _check(grid_as_system(grid), tmp_path)


def test_paper_gate_arena_matches_storm(tmp_path):
    from shieldgame import arenas

    env = arenas.make("paper-gate", phase="test").unwrapped
    system = TransitionSystem(
        env.successors(), np.stack([~env.hazards(t) for t in range(env.hazards_constant_from + 1)])
    )
    assert system.horizon == 3
    _check(system, tmp_path)


def test_set_valued_example_matches_storm(tmp_path):
    # 0 --a0--> {1, 2}, --a1--> {0}; 1 --a0--> {1} (hazard transition); 2 --a0--> {3}; 3 stuck
    succ = np.array([[[1, 2], [0, -1]], [[1, -1], [-1, -1]], [[3, -1], [2, 2]], [[-1, -1], [-1, -1]]])
    hz = np.zeros((4, 2), dtype=bool)
    hz[1, 0] = True
    safe = np.array([[True, True, False, True], [True, True, True, True]])
    _check(TransitionSystem(succ, safe, hz), tmp_path)


@settings(
    max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow]
)
@given(system=transition_systems(max_states=6, max_actions=3, max_branching=3, max_horizon=4))
def test_random_set_valued_domains_match_storm(system: TransitionSystem, tmp_path):
    _check(system, tmp_path)
