"""Labelled worlds: the map's @labels and @property directives, the adapters' labels, the user's labels=."""

from __future__ import annotations

import numpy as np
import pytest

from shieldgame import arenas
from shieldgame.arenas.labels import HAZARD, labelling_of
from shieldgame.arenas.map_format import parse_map

BOMBS = "@labels: b=bomb, c=bomb+hot, S=charger\n@property: G !(bomb & Y bomb)\nSb.\n.cG\n#X.\n"


def test_label_symbols_are_free_cells_and_legend_symbols_keep_their_meaning() -> None:
    world = arenas.from_map(BOMBS)
    labelling = labelling_of(world)
    assert labelling.labels(0) == {"start", "charger"}
    assert labelling.labels(1) == {"bomb"} and labelling.labels(4) == {"bomb", "hot"}
    assert labelling.labels(5) == {"goal"} and labelling.labels(7) == {HAZARD}
    assert labelling.labels(2) == frozenset()
    # a label cell is walked on like a free cell; the start cells stay starts
    assert world.successors()[0, arenas.RIGHT, 0] == 1 and world.start_cells.tolist() == [0]
    assert not world.hazards(0)[[1, 4]].any()
    assert world.safety_property == "G !(bomb & Y bomb)"
    again = parse_map(world.layout.to_text())
    assert again.labels == world.layout.labels and again.safety_property == world.safety_property


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("Sb\n.G\n", r"unknown map symbol 'b' .* \(declare a label symbol with '@labels: b=name'\)"),
        ("@labels: #=stone\nS#G\n", r"the wall symbol '#' cannot carry labels"),
        ("@labels: b=bomb, b=hot\nSbG\n", r"declares symbol 'b' twice"),
        ("@labels: b=2bomb\nSbG\n", r"label name '2bomb' of symbol 'b' must start with a letter"),
        ("@labels: bomb\nSG\n", r"bad labels directive 'bomb'; expected 'symbol=name, \.\.\.' pairs"),
        ("@labels: ;=x\nSG\n", r"bad labels directive|a label symbol must be one printable ASCII character"),
    ],
)
def test_bad_label_directives_are_refused_by_name(text: str, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        parse_map(text)


def test_hazard_is_the_hazard_schedule_over_time() -> None:
    gate = arenas.make("paper-gate", phase="test")
    labelling = labelling_of(gate)
    assert labelling.constant_from == 3 and labelling.time_dependent
    for t in range(6):
        np.testing.assert_array_equal(labelling.mask(HAZARD, t), gate.hazards(t))
    assert labelling.labels(15, 0) == {HAZARD, "gate"} and labelling.labels(15, 3) == {"gate"}


def test_the_users_labels_add_to_and_override_the_worlds() -> None:
    world = arenas.from_map(BOMBS)
    by_function = labelling_of(world, labels=lambda state: {"bomb"} if state == 2 else set())
    assert by_function.mask("bomb").tolist() == [False, False, True, False, False, False, False, False, False]
    assert by_function.labels(4) == {"hot"}  # the map's bomb is replaced, its other labels stay
    timed = labelling_of(
        arenas.make("paper-gate", phase="test"), labels=lambda s, t=None: {"late"} if t >= 2 else set()
    )
    assert not timed.mask("late", 1).any() and timed.mask("late", 2).all() and timed.mask("late", 9).all()
    mapping = labelling_of(world, labels={"wet": [2, 5], "cold": np.arange(9) == 8, "push": np.ones((9, 5), bool)})
    assert mapping.labels(5) == {"goal", "wet"} and mapping.labels(8) == {"cold"}
    assert mapping.transition(0, 3) == {"push"} and mapping.step_labels(0, 3, 1, 1) == {"bomb", "push"}
    hazard_free = labelling_of(world, labels={HAZARD: []})
    assert not hazard_free.mask(HAZARD).any()


def test_labels_that_keep_changing_or_are_not_sets_are_refused() -> None:
    world = arenas.make("paper-gate", phase="test")
    with pytest.raises(ValueError, match=r"labels\(0, 4\) differs from labels\(0, 3\)"):
        labelling_of(world, labels=lambda s, t: {"tick"} if t % 2 else set())
    with pytest.raises(TypeError, match="must return a set of label names"):
        labelling_of(world, labels=lambda s: "bomb")
    with pytest.raises(TypeError, match="labels must be a function"):
        labelling_of(world, labels=3)
    with pytest.raises(ValueError, match="must be <= 35"):
        labelling_of(world, labels={"x": [36]})


def test_the_toy_text_adapters_label_holes_goals_and_cliff_falls() -> None:
    from shieldgame.arenas.toy_text import ToyTextArena

    lake = ToyTextArena("FrozenLake-v1", is_slippery=True)
    labelling = labelling_of(lake)
    np.testing.assert_array_equal(labelling.mask("hole"), lake.hazards(0))
    assert labelling.labels(0) == {"start"} and labelling.labels(15) == {"goal"}
    cliff = ToyTextArena("CliffWalking-v1")
    pairs = labelling_of(cliff).transition_masks
    np.testing.assert_array_equal(pairs != 0, cliff.hazard_transitions())


def test_the_minigrid_adapter_labels_lava_and_goal() -> None:
    pytest.importorskip("minigrid")
    from shieldgame.arenas.minigrid import MiniGridArena

    world = MiniGridArena("MiniGrid-LavaGapS5-v0")
    labelling = labelling_of(world)
    np.testing.assert_array_equal(labelling.mask("lava"), world.hazards(0))
    np.testing.assert_array_equal(labelling.mask("goal"), world.goal_mask)


def test_label_cells_are_drawn() -> None:
    world = arenas.from_map("@labels: b=bomb\nSbG\n", cell_px=16)
    frame = world.render_rgb(0, 0)
    free = arenas.from_map("S.G\n", cell_px=16).render_rgb(0, 0)
    assert frame.shape == free.shape and not np.array_equal(frame[:, 16:32], free[:, 16:32])
    assert "SbG" in world.render_ansi(None, 0)
