"""The product controllers against Storm, with Storm building the product itself.

Each model is a PRISM MDP of two synchronised modules: the world (state
``s``, a saturating clock ``k`` where the labels change with time, and ``h``,
the transition labels of the step that led to ``s``) and a monitor (``m``,
the automaton state *before* it reads the labels of ``s``). Both move on one
action per (state, input) of the world; the monitor's update reads the
current ``s``, ``k`` and ``h`` (PRISM updates read the old values), so it
steps the automaton one step behind the world: ``m' = δ(m, L(s, k) | h)``.
A state is ``"bad"`` when ``δ(m, L(s, k) | h)`` is rejecting, and a state
with no enabled input leads to a bad sink; from a goal (where the episode
ends) the world moves to a safe sink. The labels and δ come from the
map text or the transition system and the automaton's table, not from the
product code. A product state (s, k, q) of the library corresponds to every
Storm state (s, k, m, h) with ``q = δ(m, L(s, k) | h)``:

* ``Pmax=? [G !"bad"] = 1`` there iff (s, k, q) is in dom(C) of
  ``SafetyController.for_arena(world, ltl=automaton)``;
* on slippery FrozenLake worlds, ``1 - Pmin=? [F<=H "bad"]`` (Storm's parser
  has no bounded G) equals max_a of the δ-controller's values over the
  product, ``ProbabilisticController.for_arena(world, horizon=H, ltl=...)``,
  within 1e-9, at every state that is not bad.
"""

from __future__ import annotations

import json
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from shieldgame import ProbabilisticController, SafetyController, arenas
from shieldgame.arenas.base import transition_probabilities
from shieldgame.product import Product
from tests.helpers.property_oracle import (
    SystemArena,
    World,
    grid_world,
    labelled_grids,
    letter,
    random_automata,
    system_world,
)
from tests.helpers.strategies import transition_systems

stormpy = pytest.importorskip("stormpy")

STORM_SETTINGS = dict(
    deadline=None, derandomize=True, suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow]
)


def prism_program(world: World, automaton, probabilities=None, goals=frozenset()) -> tuple[str, dict]:
    """The two-module program, and the bad Storm states {(s, k, m, h)} it labels.

    ``goals`` end the episode: from one the world moves to a safe sink (the δ-controller's absorbing goals).
    """
    S, A, T, Q = world.n_states, world.n_actions, world.horizon, automaton.n_states
    delta = automaton.transitions.tolist()
    tick = f"(k'=min(k+1,{T}))"
    world_lines = [
        "module world",
        f"  s : [0..{S + 1}];  // {S}: the bad sink, {S + 1}: the end of the episode",
        f"  k : [0..{T}];",
        "  h : [0..1];",
    ]
    monitor = ["module monitor", f"  m : [0..{Q - 1}];"]
    for s in range(S):
        if s in goals:
            world_lines.append(f"  [] s={s} -> (s'={S + 1});")
            continue
        usable = False
        for a in range(A):
            targets = sorted(world.F[s][a])
            if not targets:
                continue
            usable = True
            h2 = int("hazard" in world.pair_labels[s][a])
            branches = []
            for x in targets:
                p = f"1/{len(targets)}" if probabilities is None else _rational(probabilities[s][a][x])
                branches.append(f"{p}:(s'={x})&{tick}&(h'={h2})")
            world_lines.append(f"  [s{s}a{a}] s={s} -> {' + '.join(branches)};")
            for k in range(T + 1):
                for h in (0, 1):
                    names = world.labels(s, k) | (frozenset({"hazard"}) if h else frozenset())
                    step = letter(automaton, names)
                    for m in range(Q):
                        monitor.append(f"  [s{s}a{a}] s={s} & k={k} & h={h} & m={m} -> (m'={delta[m][step]});")
        if not usable:
            world_lines.append(f"  [] s={s} -> (s'={S});")
    world_lines += [f"  [] s={S} -> true;", f"  [] s={S + 1} -> true;"]
    bad = set()
    for s in range(S):
        for k in range(T + 1):
            for h in (0, 1):
                names = world.labels(s, k) | (frozenset({"hazard"}) if h else frozenset())
                for m in range(Q):
                    if automaton.rejecting[delta[m][letter(automaton, names)]]:
                        bad.add((s, k, m, h))
    terms = [f"s={S}"] + [f"(s={s}&k={k}&m={m}&h={h})" for s, k, m, h in sorted(bad)]
    text = (
        "\n".join(
            [
                "mdp",
                "",
                *world_lines,
                "endmodule",
                "",
                *monitor,
                "endmodule",
                "",
                "init true endinit",
                "",
                f'label "bad" = {" | ".join(terms)};',
            ]
        )
        + "\n"
    )
    return text, bad


def _rational(p: float) -> str:
    q = Fraction(float(p)).limit_denominator(1000)
    assert abs(float(q) - p) < 1e-12
    return f"{q.numerator}/{q.denominator}"


def storm_values(text: str, formula: str, tmp_path) -> dict[tuple[int, int, int, int], float]:
    """{(s, k, m, h): value} of every Storm state, the bad sink left out (Storm's exact engine)."""
    path = tmp_path / "product.prism"
    path.write_text(text)
    program = stormpy.parse_prism_program(str(path))
    prop = stormpy.parse_properties(formula, program)[0]
    options = stormpy.BuilderOptions([prop.get_raw_formula()])
    options.set_build_state_valuations()
    model = stormpy.build_model[stormpy.Rational](program, options=options)
    result = stormpy.model_checking(model, prop).get_value_vector()
    out = {}
    for i in range(model.nr_states):
        v = json.loads(str(model.state_valuations.to_json(i)))
        out[int(v["s"]), int(v["k"]), int(v["m"]), int(v["h"])] = float(Fraction(str(result[i])))
    return out


def library_state(product: Product, world: World, automaton, key: tuple[int, int, int, int]) -> int:
    s, k, m, h = key
    names = world.labels(s, k) | (frozenset({"hazard"}) if h else frozenset())
    q = int(automaton.transitions[m, letter(automaton, names)])
    kinds = [type(c).__name__ for c in product.components]
    values = (min(k, product.components[0].prefix), q) if kinds[0] == "Clock" else (q,)
    return product.product_state(s, values)


def check_domains(world_arena, world: World, automaton, tmp_path) -> None:
    controller = SafetyController.for_arena(world_arena, ltl=automaton)
    product = Product(world_arena, automaton)
    text, _ = prism_program(world, automaton, goals=world.goals)
    values = storm_values(text, 'Pmax=? [ G !"bad" ]', tmp_path)
    compared = 0
    for key, value in values.items():
        if key[0] >= world.n_states:
            continue  # the sinks
        assert value == pytest.approx(1.0, abs=1e-9) or value < 1.0 - 1e-9
        p = library_state(product, world, automaton, key)
        compared += 1
        assert controller.in_domain(p, 0) == (value >= 1.0 - 1e-9), (key, p, value)
    assert compared == world.n_states * (world.horizon + 1) * automaton.n_states * 2  # every (s, k, m, h)


@settings(max_examples=15, **STORM_SETTINGS)
@given(labelled=labelled_grids(max_size=5, max_open_time=3), data=st.data())
def test_labelled_maps_match_storm(labelled, data, tmp_path) -> None:
    atoms = data.draw(st.sampled_from([("a",), ("a", "b"), ("a", "hazard"), ("hazard", "gate")]))
    automaton = data.draw(random_automata(atoms, max_states=4))
    check_domains(arenas.from_map(labelled.text), grid_world(labelled), automaton, tmp_path)


@settings(max_examples=15, **STORM_SETTINGS)
@given(system=transition_systems(max_states=5, max_actions=3, max_branching=3, max_horizon=2), data=st.data())
def test_set_valued_worlds_with_hazard_transitions_match_storm(system, data, tmp_path) -> None:
    a_states = np.array(data.draw(st.lists(st.booleans(), min_size=system.n_states, max_size=system.n_states)))
    automaton = data.draw(
        st.sampled_from([("a",), ("hazard",), ("a", "hazard")]).flatmap(
            lambda atoms: random_automata(atoms, max_states=4)
        )
    )
    check_domains(SystemArena(system, a_states), system_world(system, a_states), automaton, tmp_path)


def lake_world(arena, a_states: np.ndarray) -> tuple[World, list]:
    """A slippery lake as the oracle's world (``hazard`` on the holes, ``a`` on ``a_states``) and its probabilities."""
    succ, probs = transition_probabilities(arena)
    S, A, _ = succ.shape
    holes = arena.hazards(0)
    F = [[frozenset(int(x) for x in succ[s, a] if x >= 0) for a in range(A)] for s in range(S)]
    P = [[{} for _ in range(A)] for _ in range(S)]
    for s in range(S):
        for a in range(A):
            for x, p in zip(succ[s, a], probs[s, a]):
                if x >= 0:
                    P[s][a][int(x)] = P[s][a].get(int(x), 0.0) + float(p)
    labels = [[frozenset(({"hazard"} if holes[s] else set()) | ({"a"} if a_states[s] else set())) for s in range(S)]]
    pairs = [[frozenset() for _ in range(A)] for _ in range(S)]
    return World(S, A, 0, F, labels, pairs, frozenset(np.flatnonzero(arena.goal_mask).tolist())), P


@settings(max_examples=8, **STORM_SETTINGS)
@given(
    size=st.integers(3, 4),
    seed=st.integers(0, 10_000),
    horizon=st.integers(1, 8),
    formula=st.sampled_from(["G !(a & Y a)", "G (!hazard & !(a & Y a & Y Y a))", "G (!hazard & (a -> Y !a))"]),
    data=st.data(),
)
def test_delta_values_on_a_product_match_storm(size, seed, horizon, formula, data, tmp_path) -> None:
    from gymnasium.envs.toy_text.frozen_lake import generate_random_map

    from shieldgame.arenas.toy_text import ToyTextArena

    arena = ToyTextArena("FrozenLake-v1", desc=generate_random_map(size=size, p=0.8, seed=seed), is_slippery=True)
    a_states = np.array(data.draw(st.lists(st.booleans(), min_size=arena.n_states, max_size=arena.n_states)))
    labels = {"a": a_states}
    product = Product(arena, formula, labels)
    controller = ProbabilisticController.for_arena(arena, horizon=horizon, ltl=formula, labels=labels)
    world, probabilities = lake_world(arena, a_states)
    goals = world.goals
    text, bad = prism_program(world, product.automaton, probabilities, goals)
    values = storm_values(text, f'Pmin=? [ F<={horizon} "bad" ]', tmp_path)
    best = controller.action_values().max(axis=1)
    compared = 0
    for key, value in values.items():
        if key[0] >= world.n_states or key[0] in goals or key in bad:
            continue  # the sinks; a goal's value is 1 (the episode ends), its actions are never taken
        compared += 1
        p = library_state(product, world, product.automaton, key)
        assert best[p] == pytest.approx(1.0 - value, abs=1e-9), (key, p)
    assert compared > 0
