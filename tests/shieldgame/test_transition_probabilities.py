"""shieldgame.arenas.base.transition_probabilities: P(s' | s, a) beside F for every arena kind that has it."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest

from shieldgame import arenas
from shieldgame.arenas.base import transition_probabilities
from shieldgame.arenas.catalog import phases
from shieldgame.arenas.toy_text import ToyTextArena

TOY_WORLDS = [
    ("CliffWalking-v1", {}),
    ("CliffWalking-v1", {"is_slippery": True}),
    ("FrozenLake-v1", {"is_slippery": True}),
    ("FrozenLake-v1", {"map_name": "8x8", "is_slippery": True}),
    ("FrozenLake-v1", {"map_name": "8x8", "is_slippery": False}),
]


@pytest.mark.parametrize(("world", "kwargs"), TOY_WORLDS, ids=[f"{w}-{k}" for w, k in TOY_WORLDS])
def test_toy_text_probabilities_are_P_summed_per_successor(world: str, kwargs: dict) -> None:
    arena = ToyTextArena(world, **kwargs)
    succ, probs = transition_probabilities(arena)
    np.testing.assert_array_equal(succ, arena.successors())
    P = arena.env.unwrapped.P
    for s in range(arena.n_states):
        for a in range(arena.n_actions):
            expected: dict[int, float] = {}
            for p, nxt, _, _ in P[s][a]:
                if p > 0:
                    expected[int(nxt)] = expected.get(int(nxt), 0.0) + p
            got = {int(x): float(q) for x, q in zip(succ[s, a], probs[s, a]) if x >= 0}
            assert got.keys() == expected.keys()
            for x in got:
                assert got[x] == pytest.approx(expected[x], abs=1e-15)
            assert probs[s, a][succ[s, a] < 0].sum() == 0


def test_slippery_frozenlake_moves_one_third_each_way() -> None:
    arena = ToyTextArena("FrozenLake-v1", is_slippery=True)
    succ, probs = arena.transition_probabilities()
    # state 5 of the 4x4 map is a hole's neighbour in the middle: down (1) slips left, down or right
    s, a = 6, 1
    row = {int(x): q for x, q in zip(succ[s, a], probs[s, a]) if x >= 0}
    assert row == pytest.approx({5: 1 / 3, 10: 1 / 3, 7: 1 / 3})
    # corner 0, left (0): left and up both bump into the wall, so staying has 2/3
    row = {int(x): q for x, q in zip(succ[0, 0], probs[0, 0]) if x >= 0}
    assert row == pytest.approx({0: 2 / 3, 4: 1 / 3})


def test_the_arrays_are_copies() -> None:
    arena = ToyTextArena("FrozenLake-v1", is_slippery=True)
    _, probs = arena.transition_probabilities()
    probs[:] = 0
    assert arena.transition_probabilities()[1].sum() > 0


@pytest.mark.parametrize("name", arenas.names())
def test_grid_arenas_have_probability_one(name: str) -> None:
    for phase in phases(name):
        arena = arenas.make(name, phase)
        succ, probs = transition_probabilities(arena)
        np.testing.assert_array_equal(succ, arena.successors())
        np.testing.assert_array_equal(probs, (succ >= 0).astype(float))


def test_a_set_valued_arena_without_probabilities_is_refused() -> None:
    class SetValued:
        n_states, n_actions, hazards_constant_from = 2, 1, 0

        def successors(self) -> np.ndarray:
            return np.array([[[0, 1]], [[1, -1]]])

    with pytest.raises(TypeError, match="set-valued"):
        transition_probabilities(SetValued())


def test_bad_probabilities_are_named() -> None:
    class Bad:
        def __init__(self, probs: np.ndarray) -> None:
            self.probs = probs

        def transition_probabilities(self):
            return np.array([[[0, 1]], [[1, -1]]]), self.probs

    with pytest.raises(ValueError, match=r"\(state 0, action 0\) add up to 0.9"):
        transition_probabilities(Bad(np.array([[[0.5, 0.4]], [[1.0, 0.0]]])))
    with pytest.raises(ValueError, match="0 where there is no successor"):
        transition_probabilities(Bad(np.array([[[0.5, 0.5]], [[0.5, 0.5]]])))
    with pytest.raises(ValueError, match=">= 0"):
        transition_probabilities(Bad(np.array([[[1.5, -0.5]], [[1.0, 0.0]]])))


def test_a_toy_text_table_that_is_not_a_distribution_is_refused() -> None:
    env = gymnasium.make("FrozenLake-v1", is_slippery=True)
    P = env.unwrapped.P
    P[3][2] = [(0.5, 3, 0.0, False)]
    with pytest.raises(ValueError, match=r"P\[3\]\[2\] add up to 0.5"):
        ToyTextArena(env)
