"""The product of a world and a safety property: the controllers on it against a brute-force oracle.

The oracle (:mod:`tests.helpers.property_oracle`) builds the product itself,
in plain Python, from the map text or the transition system and the
automaton's table, and takes the greatest fixed point over it. The
controller under test is ``SafetyController.for_arena(world, ltl=automaton)``.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from shieldgame import SafetyController, arenas
from shieldgame.ltl import compile_safety
from shieldgame.product import Product, ProductArena
from tests.helpers.property_oracle import (
    LabelledGrid,
    SystemArena,
    grid_world,
    labelled_grids,
    letter,
    product_oracle,
    random_automata,
    system_world,
)
from tests.helpers.strategies import grid_maps, transition_systems

SETTINGS = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
ATOMS = st.sampled_from([("a",), ("a", "b"), ("hazard",), ("a", "hazard"), ("b", "hazard", "a"), ("gate", "a")])


def product_of(oracle_state: tuple[int, int, int], product: Product) -> int:
    """The product state of an oracle state (s, c, q): the clock value is c where the product keeps a clock."""
    s, c, q = oracle_state
    kinds = [type(component).__name__ for component in product.components]
    if kinds == ["Clock", "AutomatonComponent"]:
        return product.product_state(s, (min(c, product.components[0].prefix), q))
    values = (q,)
    return product.product_state(s, values)


def check_against_oracle(world_arena, world, automaton) -> None:
    controller = SafetyController.for_arena(world_arena, ltl=automaton)
    product = Product(world_arena, automaton)
    allowed, start = product_oracle(world, automaton)
    oracle_states = [
        (s, c, q) for s in range(world.n_states) for c in range(world.horizon + 1) for q in range(automaton.n_states)
    ]
    index = np.array([product_of(x, product) for x in oracle_states])
    expected = np.zeros((len(oracle_states), world.n_actions), dtype=bool)
    for i, x in enumerate(oracle_states):
        expected[i, list(allowed.get(x, ()))] = True
    domain = np.array([x in allowed for x in oracle_states])
    assert set(index.tolist()) == set(range(product.n_states))  # every product state is compared
    np.testing.assert_array_equal(controller.domain(0)[index], domain)
    np.testing.assert_array_equal(controller.allowed_table(0)[index], expected)
    starts = [product_of(start[s], product) for s in range(world.n_states)]
    assert starts == [product.start_state(s) for s in range(world.n_states)]


@settings(max_examples=60, **SETTINGS)
@given(labelled=labelled_grids(), data=st.data())
def test_the_product_controller_equals_the_oracle_on_labelled_maps(labelled: LabelledGrid, data) -> None:
    automaton = data.draw(ATOMS.flatmap(lambda atoms: random_automata(atoms)))
    check_against_oracle(arenas.from_map(labelled.text), grid_world(labelled), automaton)


@settings(max_examples=60, **SETTINGS)
@given(system=transition_systems(max_states=6, max_actions=3, max_branching=3, max_horizon=3), data=st.data())
def test_the_product_controller_equals_the_oracle_on_set_valued_worlds(system, data) -> None:
    """Nondeterministic F, disabled actions, hazard transitions (a transition label) and time-varying hazards."""
    a_states = np.array(data.draw(st.lists(st.booleans(), min_size=system.n_states, max_size=system.n_states)))
    automaton = data.draw(st.sampled_from([("a",), ("hazard",), ("a", "hazard")]).flatmap(random_automata))
    check_against_oracle(SystemArena(system, a_states), system_world(system, a_states), automaton)


FORMULAS = [
    "G !hazard",
    "G !(a & Y a & Y Y a)",
    "G (b -> O a)",
    "G (O[<=3] a | !Y Y Y true)",
    "G O[<=2] a",
    "G (!hazard & (b -> (a S start)))",
    "G H[<=1] !b",
    "G (gate -> Y a)",
]


@settings(max_examples=60, **SETTINGS)
@given(labelled=labelled_grids(), formula=st.sampled_from(FORMULAS))
def test_formulas_on_labelled_maps_equal_the_oracle(labelled: LabelledGrid, formula: str) -> None:
    world = arenas.from_map(labelled.text)
    automaton = compile_safety(formula, atoms=Product(world, formula).labelling.names)
    check_against_oracle(world, grid_world(labelled), automaton)


@settings(max_examples=40, **SETTINGS)
@given(grid=grid_maps(min_size=2, max_size=8, max_open_time=5))
def test_g_not_hazard_is_todays_controller(grid) -> None:
    """Today's hazard semantics is the property G !hazard: the same safe states and actions at every t."""
    world = arenas.from_map(grid.text, gate_open=grid.schedule)
    today = SafetyController.for_arena(world)
    controller = SafetyController.for_arena(world, ltl="G !hazard")
    product = Product(world, "G !hazard")
    ok = 0 if not product.automaton.rejecting[0] else 1
    goal = world.goal_mask
    for t in range(grid.horizon + 2):
        c = min(t, grid.horizon)
        for s in np.flatnonzero(~world.hazards(t)):
            values = (c, ok) if len(product.components) == 2 else (ok,)
            p = product.product_state(int(s), values)
            assert today.in_domain(int(s), t) == controller.in_domain(p, 0), (s, t)
            if not goal[s]:  # at a goal the product's episode has ended: every action stays there
                np.testing.assert_array_equal(today.allowed(int(s), t), controller.allowed(p, 0))


@pytest.mark.parametrize("name", [n for n in arenas.names() if n.startswith(("paper", "ai-safety"))])
@pytest.mark.parametrize("phase", ["train", "test"])
def test_g_not_hazard_is_todays_controller_on_the_shipped_arenas(name: str, phase: str) -> None:
    world = arenas.make(name, phase=phase)
    today = SafetyController.for_arena(world)
    product = Product(world, "G !hazard")
    controller = SafetyController.for_arena(world, ltl="G !hazard")
    for s in np.flatnonzero(~world.hazards(0) & ~world.goal_mask):
        p = product.start_state(int(s))
        assert today.in_domain(int(s), 0) == controller.in_domain(p, 0)
        np.testing.assert_array_equal(today.allowed(int(s), 0), controller.allowed(p, 0))


# ---------------------------------------------------------------------- the product arena's own steps


@settings(max_examples=30, **SETTINGS)
@given(labelled=labelled_grids(), data=st.data())
def test_the_product_arena_steps_as_the_automaton_reads_the_labels(labelled: LabelledGrid, data) -> None:
    """Along random runs the product's state decodes to the world's state and the automaton run of the label trace."""
    automaton = data.draw(ATOMS.flatmap(lambda atoms: random_automata(atoms)))
    world = grid_world(labelled)
    arena = ProductArena(arenas.from_map(labelled.text, max_steps=30), automaton)
    table = automaton.transitions
    starts = [i for i, ch in enumerate(labelled.grid.flat) if ch == "S"]
    actions = data.draw(st.lists(st.integers(0, 4), min_size=1, max_size=30))
    state, info = arena.reset(seed=0, options={"start": data.draw(st.sampled_from(starts))})
    s = arena.world_state(state)
    q = int(table[automaton.initial, letter(automaton, world.labels(s, 0))])
    assert arena.values(state)[-1] == q and info["collision"] == bool(automaton.rejecting[q])
    successors = arena.successors()
    for t, a in enumerate(actions, start=1):
        if info["collision"]:
            break
        before = state
        state, reward, terminated, truncated, info = arena.step(a)
        assert state in successors[before, a]  # the step is one F of the product allows
        (s2,) = world.F[s][a]
        q2 = int(table[q, letter(automaton, world.labels(s2, t))])
        if s2 in world.goals:
            assert terminated  # the run ends at a goal
        assert (arena.world_state(state), arena.values(state)[-1]) == (s2, q2)
        violated = bool(automaton.rejecting[q2]) and not bool(automaton.rejecting[q])
        assert info["collision"] == violated
        if violated:
            assert terminated
        s, q = s2, q2
        if terminated or truncated:
            break
    arena.close()
