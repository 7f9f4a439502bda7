"""Periodic labels from a user function: ``PeriodicLabels(labels, period, prefix)`` over an unbounded episode.

The oracle builds the product itself in plain Python, state (s, c, q) with c
the time folded to max(T, prefix) + period values by hand, reads the user's
function and the map text at c, and takes the greatest fixed point; the
controller under test is ``SafetyController.for_arena(world, ltl=automaton,
labels=PeriodicLabels(...))``. Then long shielded runs, many periods past
the prefix, are monitored with the automaton's table over the labels at the
real time step.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from shieldgame import SafetyController, arenas
from shieldgame.arenas.labels import PeriodicLabels, labelling_of
from shieldgame.product import Product, ProductArena
from tests.helpers.property_oracle import LabelledGrid, World, grid_world, labelled_grids, letter, random_automata

SETTINGS = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
ATOMS = st.sampled_from([("p",), ("p", "hazard"), ("a", "p"), ("hazard", "p", "a")])


def pattern_labels(pattern: list[list[bool]], prefix: int, period: int):
    """labels(s, t): ``p`` where row t of ``pattern`` says so, rows repeating with ``period`` from ``prefix``."""

    def labels(s: int, t: int) -> set[str]:
        row = t if t < prefix + period else prefix + (t - prefix) % period
        return {"p"} if pattern[row][s] else set()

    return labels


def periodic_oracle(world: World, user, prefix: int, period: int, automaton) -> tuple[dict, dict, int]:
    """(allowed at (s, c, q) in the domain, start of s, the number of folded times)."""
    table, rejecting = automaton.transitions.tolist(), automaton.rejecting.tolist()
    start_of_tail = max(world.horizon, prefix)
    times = start_of_tail + period

    def labels(s: int, c: int) -> frozenset[str]:
        return world.labels(s, c) | frozenset(user(s, c))

    def successors(x, a):
        s, c, q = x
        if s in world.goals:
            return {x} if world.F[s][a] else set()
        c2 = c + 1 if c + 1 < times else start_of_tail
        return {(s2, c2, table[q][letter(automaton, labels(s2, c2) | world.pair_labels[s][a])]) for s2 in world.F[s][a]}

    states = [(s, c, q) for s in range(world.n_states) for c in range(times) for q in range(automaton.n_states)]
    succ = {(x, a): successors(x, a) for x in states for a in range(world.n_actions)}
    domain = {x for x in states if not rejecting[x[2]]}
    while True:
        keep = {x for x in domain if any(succ[x, a] and succ[x, a] <= domain for a in range(world.n_actions))}
        if keep == domain:
            break
        domain = keep
    allowed = {x: {a for a in range(world.n_actions) if succ[x, a] and succ[x, a] <= domain} for x in domain}
    start = {s: (s, 0, table[automaton.initial][letter(automaton, labels(s, 0))]) for s in range(world.n_states)}
    return allowed, start, times


def product_state(product: Product, s: int, c: int, q: int) -> int:
    """The product state of oracle state (s, c, q): the product's clock (if any) at time c."""
    values = []
    for component in product.components:
        if type(component).__name__ == "Clock":
            values.append(c if c < component.n_values else component.prefix + (c - component.prefix) % component.period)
        else:
            values.append(q)
    return product.product_state(s, values)


@settings(max_examples=30, **SETTINGS)
@given(labelled=labelled_grids(max_size=4, max_open_time=3), data=st.data())
def test_periodic_labels_equal_the_oracle(labelled: LabelledGrid, data) -> None:
    world_arena = arenas.from_map(labelled.text)
    n = world_arena.n_states
    prefix, period = data.draw(st.integers(0, 3)), data.draw(st.integers(1, 4))
    pattern = data.draw(st.lists(st.lists(st.booleans(), min_size=n, max_size=n), min_size=prefix + period))
    pattern[-1][-1] = True  # p is a label of the world (a property may not read a label no state has)
    user = pattern_labels(pattern, prefix, period)
    automaton = data.draw(ATOMS.flatmap(lambda atoms: random_automata(atoms)))
    declared = PeriodicLabels(user, period, prefix)
    controller = SafetyController.for_arena(world_arena, ltl=automaton, labels=declared)
    product = Product(world_arena, automaton, declared)
    allowed, start, times = periodic_oracle(grid_world(labelled), user, prefix, period, automaton)
    oracle_states = [(s, c, q) for s in range(n) for c in range(times) for q in range(automaton.n_states)]
    index = np.array([product_state(product, *x) for x in oracle_states])
    assert set(index.tolist()) == set(range(product.n_states))  # every product state is compared
    expected = np.zeros((len(oracle_states), world_arena.n_actions), dtype=bool)
    for i, x in enumerate(oracle_states):
        expected[i, list(allowed.get(x, ()))] = True
    np.testing.assert_array_equal(controller.domain(0)[index], [x in allowed for x in oracle_states])
    np.testing.assert_array_equal(controller.allowed_table(0)[index], expected)
    assert [product.start_state(s) for s in range(n)] == [product_state(product, *start[s]) for s in range(n)]


ROOM = "@labels: a=a\nS.....\n..X...\n...a..\n.X....\n....X.\n.....G\n"


def test_a_shielded_run_many_periods_long_never_violates_and_tracks_the_real_time() -> None:
    """200-step episodes with a period of 5 after a prefix of 3: the labels the product reads are those at real t."""

    def user(s: int, t: int) -> set[str]:
        phase = t if t < 3 else 3 + (t - 3) % 5
        return {"p"} if (s + phase) % 4 == 0 else set()

    declared = PeriodicLabels(user, 5, prefix=3)
    rule = "G (!hazard & !(p & Y p) & !(a & Y a))"
    product = ProductArena(arenas.from_map(ROOM, max_steps=200), rule, declared)
    controller = SafetyController.for_arena(arenas.from_map(ROOM), ltl=rule, labels=declared)
    automaton, world = product.automaton, arenas.from_map(ROOM)
    allowed = controller.allowed_table(0)
    rng = np.random.default_rng(0)
    longest = 0
    for episode in range(3):
        state, info = product.reset(seed=episode, options={"start": 0})
        q = automaton.step(automaton.initial, _labels(world, 0, 0, user))
        for t in range(1, 201):
            assert not automaton.rejecting[q] and product.values(state)[-1] == q
            state, _, terminated, truncated, info = product.step(int(rng.choice(np.flatnonzero(allowed[state]))))
            s = product.world_state(state)
            q = automaton.step(q, _labels(world, s, t, user))  # the monitor: labels at the real time step
            assert not info["collision"] and not world.hazards(t)[s]
            longest = max(longest, t)
            if terminated or truncated:
                break
        assert not automaton.rejecting[q] and product.values(state)[-1] == q
    assert longest > 3 + 5 * 10  # runs reach far past the prefix: many periods


def _labels(world, s: int, t: int, user) -> set[str]:
    own = {name for name, mask in world.state_labels(t).items() if mask[s]}
    return own | ({"hazard"} if world.hazards(t)[s] else set()) | user(s, t)


def test_labels_that_keep_changing_must_be_declared_periodic_and_keep_their_period() -> None:
    world = arenas.make("paper-obstacle", phase="test")
    moving = lambda s, t: {"p"} if (s + t) % 3 == 0 else set()  # noqa: E731
    with pytest.raises(ValueError, match=r"must stop changing by the time the world's do .*\(PeriodicLabels\)"):
        labelling_of(world, moving)
    with pytest.raises(ValueError, match=r"labels\(0, 2\) differs from labels\(0, 0\): .*period 2 from t = 0"):
        labelling_of(world, PeriodicLabels(moving, 2))
    labelling = labelling_of(world, PeriodicLabels(moving, 6))  # a multiple of the true period: folded to it
    assert (labelling.constant_from, labelling.period) == (0, 3)
    assert (
        SafetyController.for_arena(world, ltl="G !(p & Y p)", labels=PeriodicLabels(moving, 3)).n_states == 49 * 3 * 3
    )
    with pytest.raises(TypeError, match=r"PeriodicLabels needs a function labels\(state, t\)"):
        PeriodicLabels(lambda s: set(), 2)
    with pytest.raises(ValueError, match="period"):
        PeriodicLabels(moving, 0)
