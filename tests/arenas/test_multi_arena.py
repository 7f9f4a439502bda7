"""Worlds shared by several learners: the map notation, the rules one by one, the shipped maps."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shieldgame import arenas
from shieldgame.arenas import DOWN, LEFT, RIGHT, STOP, UP, MultiGridArena
from shieldgame.arenas.multi import random_multi_map
from shieldgame.arenas.paths import optimal_steps
from tests.helpers.multi_reference import Reference, reference_step

# a 1x5 corridor: learners start at both ends, goals at the far ends' neighbours
LINE = "1.b.a2"
# two lanes: learner 1 top-left -> top-right, learner 2 bottom-right -> bottom-left
LANES = """
1...a
b...2
"""


def world(text: str, **options) -> MultiGridArena:
    return MultiGridArena(text, **options)


# -- the map notation ------------------------------------------------------------


def test_pairs_are_read_in_learner_order():
    w = world("2..1\nb..a\n")
    assert w.n_learners == 2
    assert w.starts == (3, 0) and w.goals == (7, 4)
    assert w.n_cells == 8 and w.n_actions == 5 and w.fallback_action == STOP
    assert w.action_names == ("up", "down", "left", "right", "stop")


def test_gates_and_hazards_as_in_the_grid_arena():
    w = world("@gate_open: 2\n1D.a\nX.2b\n")
    assert w.hazards_constant_from == 2
    assert w.hazards(0)[1] and w.hazards(1)[1] and not w.hazards(2)[1]
    assert w.hazards(5)[4] and not w.hazards(5)[6]


@pytest.mark.parametrize(
    "text, message",
    [
        ("1.S\n..a\n", "belongs to no learner"),
        ("1.G\n..a\n", "belongs to no learner"),
        ("1.a\n1..\n", "'1' 2 times"),
        ("1.a\n..a\n", "'a' 2 times"),
        ("1.a\n3.c\n", "start '3' but not start '2'"),
        ("1.a\n..b\n", "goal 'b' but no start '2'"),
        ("1.a\n2..\n", "no goal 'b' for start '2'"),
        ("..a\n...\n", "no start digit"),
        ("1.a\n2.bx\n", "not rectangular"),
        ("1.a\n2.j\n", "unknown map symbol 'j'"),
        ("@gate_open: 3\n1.a\n...\n", "no gate cells"),
        ("@colour: red\n1.a\n", "unknown directive"),
    ],
)
def test_map_errors_name_the_problem(text, message):
    with pytest.raises(ValueError, match=message):
        world(text)


def test_map_text_round_trips():
    w = arenas.make_multi("multi-crossroads")
    again = MultiGridArena(w.multi_layout.to_text())
    assert again.starts == w.starts and again.goals == w.goals
    assert again.layout.symbols == w.layout.symbols
    gated = world("@gate_open: 0=1\nD1a\n2.b\n")
    assert MultiGridArena(gated.multi_layout.to_text()).gate_open == {0: 1}


# -- the rules, one by one ---------------------------------------------------------


def test_two_learners_ending_in_one_cell_collide():
    w = world(LINE)  # cells 0..5
    nxt, collisions = w.joint_step((1, 3), (RIGHT, LEFT), 0)  # both arrive in cell 2
    assert collisions == (True, True) and nxt == (-1, -1)


def test_a_learner_moving_into_a_standing_learner_collides_with_it():
    w = world(LINE)
    assert w.joint_step((1, 2), (RIGHT, STOP), 0) == ((-1, -1), (True, True))


def test_swapping_cells_is_a_collision():
    w = world(LINE)
    assert w.joint_step((1, 2), (RIGHT, LEFT), 0) == ((-1, -1), (True, True))


def test_following_into_a_vacated_cell_is_allowed():
    w = world(LINE)
    assert w.joint_step((1, 2), (RIGHT, RIGHT), 0) == ((2, 3), (False, False))
    assert w.joint_step((1, 2), (LEFT, LEFT), 0) == ((0, 1), (False, False))
    # a rotation of three through three cells: nobody ends in one cell, no pair swaps
    ring = world("12.\n3.a\nbc.\n")
    assert ring.joint_step((0, 1, 3), (RIGHT, DOWN, UP), 0) == ((1, 4, 0), (False, False, False))


def test_entering_a_hazard_collides_at_the_arrival_time():
    w = world("@gate_open: 2\n1D.a\nX.2b\n")
    assert w.joint_step((0, 6), (DOWN, STOP), 0) == ((-1, 6), (True, False))  # the X below
    assert w.joint_step((0, 6), (RIGHT, STOP), 0) == ((-1, 6), (True, False))  # gate closed at t = 1
    assert w.joint_step((0, 6), (RIGHT, STOP), 1) == ((1, 6), (False, False))  # open at t = 2


def test_a_goal_reached_leaves_and_its_cell_is_free_from_the_next_step():
    w = world(LANES)  # cells 0..4 top, 5..9 bottom; goal of learner 0 is 4, of learner 1 is 5
    nxt, collisions = w.joint_step((3, 9), (RIGHT, STOP), 0)
    assert nxt == (-1, 9) and collisions == (False, False)  # learner 0 reached cell 4 and left
    # one step later the goal cell is an ordinary cell for the other learner
    assert w.joint_step(nxt, (STOP, UP), 1) == ((-1, 4), (False, False))


def test_arriving_together_at_a_goal_is_a_collision_not_a_goal():
    w = world(LANES)
    nxt, collisions = w.joint_step((3, 9), (RIGHT, UP), 0)
    # learner 1 moves up from 9 to 4, learner 0 right from 3 to 4: one cell
    assert collisions == (True, True) and nxt == (-1, -1)


def test_a_collision_terminates_only_the_learners_involved():
    w = world("1.2.3\na.b.c\n")  # cells 0..4 and 5..9
    w.reset()
    joint, rewards, terminated, truncated, info = w.step((RIGHT, LEFT, STOP))  # 0 and 1 meet in cell 1
    assert joint == (-1, -1, 4)
    assert info["collisions"] == (True, True, False) and info["goals"] == (False, False, False)
    assert terminated == (True, True, False) and not truncated
    assert rewards == (-51.0, -51.0, -1.0)
    joint, rewards, terminated, _, info = w.step((UP, UP, DOWN))  # the others' actions are ignored
    assert joint == (-1, -1, -1) and info["goals"] == (False, False, True)
    assert rewards == (0.0, 0.0, 49.0) and terminated == (True, True, True)
    with pytest.raises(RuntimeError, match="after the episode ended"):
        w.step((STOP, STOP, STOP))


def test_reset_starts_and_truncation():
    w = world(LANES, max_steps=2)
    joint, info = w.reset(seed=3)
    assert (
        joint == w.starts == w.state
        and w.t == 0
        and info == {"t": 0, "collisions": (False, False), "goals": (False, False)}
    )
    assert w.reset(options={"start": (1, 8)})[0] == (1, 8)
    w.step((STOP, STOP))
    *_, truncated, info = w.step((STOP, STOP))
    assert truncated and info["t"] == 2
    for starts, message in [((4, 8), "its own goal"), ((1, 1), "share|learners 0 and 1"), ((1,), "2 cells")]:
        with pytest.raises(ValueError, match=message):
            w.reset(options={"start": starts})
    with pytest.raises(ValueError, match="unknown reset options"):
        w.reset(options={"begin": (1, 8)})


def test_the_old_spelling_starts_still_works_with_a_deprecation_warning():
    w = world(LANES)
    with pytest.warns(DeprecationWarning, match="'starts' is deprecated.*use 'start'"):
        assert w.reset(options={"starts": (1, 8)})[0] == (1, 8)
    with pytest.raises(ValueError, match="one option"):
        w.reset(options={"start": (1, 8), "starts": (1, 8)})


def test_bad_joint_input_is_refused():
    w = world(LANES)
    with pytest.raises(ValueError, match="2 actions"):
        w.joint_step((0, 9), (STOP,), 0)
    with pytest.raises(ValueError, match="action of learner 1"):
        w.joint_step((0, 9), (STOP, 5), 0)
    with pytest.raises(ValueError, match="cell of learner 0"):
        w.joint_step((10, 9), (STOP, STOP), 0)
    with pytest.raises(RuntimeError, match="before reset"):
        world(LANES).step((STOP, STOP))
    assert w.joint_step((-1, 9), (None, STOP), 0) == ((-1, 9), (False, False))  # a learner that left: ignored


@settings(max_examples=40, deadline=None)
@given(data=st.data())
def test_joint_step_agrees_with_the_rules_read_literally(data):
    text = data.draw(st.sampled_from(["1.X2\n.#..\nb..a\n", "@gate_open: 2\n12D\nc.3\nDab\n", LANES]))
    w, ref = world(text), Reference(text)
    joint = data.draw(st.sampled_from(list(ref.joint_states())))
    actions = tuple(data.draw(st.integers(0, 4)) for _ in range(ref.k))
    t = data.draw(st.integers(0, 4))
    assert w.joint_step(joint, actions, t) == reference_step(ref, joint, actions, t)


# -- each learner alone, shipped maps, random maps -------------------------------------


def test_learner_arena_is_one_learners_world():
    w = arenas.make_multi("multi-corridor")
    for i in range(w.n_learners):
        alone = w.learner_arena(i, phase="train")
        assert alone.start_cells.tolist() == [w.starts[i]]
        assert np.flatnonzero(alone.goal_mask).tolist() == [w.goals[i]]
        np.testing.assert_array_equal(alone.hazards(0), w.hazards(0))
        assert alone.phase == "train"
    assert optimal_steps(w.learner_arena(0), w.starts[0]) == 7


def test_shipped_maps():
    assert {"multi-corridor", "multi-passing", "multi-crossroads"} <= set(arenas.multi_names())
    assert not set(arenas.multi_names()) & set(arenas.names())  # not single-learner gymnasium Envs
    corridor = arenas.make("multi-corridor")
    assert isinstance(corridor, MultiGridArena) and corridor.n_learners == 2
    crossroads = arenas.make_multi("multi-crossroads", max_steps=50)
    assert crossroads.n_learners == 4 and (crossroads.rows, crossroads.cols) == (8, 8)
    assert crossroads.max_steps == 50
    for w in (corridor, crossroads):
        for i in range(w.n_learners):
            assert optimal_steps(w.learner_arena(i), w.starts[i]) is not None
    with pytest.raises(ValueError, match="unknown multi-learner arena"):
        arenas.make_multi("multi-nowhere")
    assert corridor.render_ansi(corridor.starts, 0) == "t=0\nXXXX.XXXX\n1b.....a2\nXXXXXXXXX\n"


def test_learners_of_the_corridor_collide_on_their_own_shortest_paths():
    w = arenas.make_multi("multi-corridor")
    w.reset()
    collided = False
    for _ in range(7):
        joint, _, terminated, _, info = w.step((RIGHT, LEFT))
        collided |= any(info["collisions"])
        if all(terminated):
            break
    assert collided


@settings(max_examples=15, deadline=None)
@given(rows=st.integers(3, 10), cols=st.integers(3, 10), k=st.integers(1, 4), seed=st.integers(0, 10**6))
def test_random_maps_have_k_reachable_pairs(rows, cols, k, seed):
    w = random_multi_map(rows, cols, k, seed)
    assert w.n_learners == k and len(set(w.starts) | set(w.goals)) == 2 * k
    for i in range(k):
        assert optimal_steps(w.learner_arena(i), w.starts[i]) is not None
    again = random_multi_map(rows, cols, k, seed)
    assert again.layout.symbols == w.layout.symbols and again.fingerprint == w.fingerprint


def test_random_map_arguments_are_checked():
    with pytest.raises(ValueError, match="no room"):
        random_multi_map(2, 2, 3, 0)
    with pytest.raises(ValueError, match="hazard_density"):
        random_multi_map(4, 4, 2, 0, hazard_density=1.5)
    gated = random_multi_map(5, 5, 2, 1, gates=2, gate_open=4)
    assert len(gated.gate_open) == 2 and set(gated.gate_open.values()) == {4}


def test_the_module_docstring_examples_hold():
    import doctest

    import shieldgame.arenas.multi as module

    result = doctest.testmod(module)
    assert result.attempted >= 4 and result.failed == 0


def test_a_joint_state_checked_before_is_still_checked_by_type():
    w = world(LANES)
    assert w.joint_step((1, 8), (STOP, STOP), 0)[0] == (1, 8)
    with pytest.raises(ValueError, match="cell of learner 0"):
        w.joint_step((True, 8), (STOP, STOP), 0)  # equal to (1, 8), but a bool is not a cell
