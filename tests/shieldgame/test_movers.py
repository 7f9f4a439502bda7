"""Movers as components: the contact rule, the product they make, and the exact controller of their game.

The controller is checked against a brute-force oracle written from the
rules (tests/helpers/mover_reference.py) and against the generic
SafetyController over the explicit product; the compiled worklist against
both. Storm's check is tests/external/test_movers_storm.py.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shieldgame import arenas, movers
from shieldgame.arenas.mover_maps import Mover, parse_mover_map, random_mover_map
from shieldgame.controller import SafetyController
from shieldgame.mover_synthesis import synthesize
from shieldgame.movers import mover_tables
from tests.helpers.mover_reference import Reference

UP, DOWN, LEFT, RIGHT, STOP = range(5)


def _reference_state(world: movers.MoverArena, p: int) -> tuple[int, ...] | None:
    """The reference's state of product state ``p`` (None: a contact state)."""
    xs = []
    for component, value in zip(world.components, world.values(p)):
        cell = component.cell(value)
        if cell is None:
            return None
        xs.append(value if component.mover.kind == "patrol" else cell)
    return (world.world_state(p), *xs)


@st.composite
def mover_maps(draw, max_side: int = 4, max_movers: int = 2) -> str:
    seed = draw(st.integers(0, 2**32 - 1))
    rows, cols = draw(st.integers(1, max_side)), draw(st.integers(2, max_side))
    n_patrols = draw(st.integers(0, max_movers))
    n_chasers = draw(st.integers(0 if n_patrols else 1, max_movers - n_patrols))
    rng = np.random.default_rng(seed)
    text = random_mover_map(
        rng,
        rows,
        cols,
        n_patrols=n_patrols,
        n_chasers=n_chasers,
        wall_p=draw(st.sampled_from([0.0, 0.2])),
        route_length=draw(st.integers(0, 3)),
    )
    if draw(st.booleans()):  # a hazard on some free cell
        grid, found = parse_mover_map(text)
        lines = text.splitlines()
        row = next(i for i, line in enumerate(lines) if not line.startswith("@"))
        flat = list("".join(lines[row:]))
        free = [i for i, ch in enumerate(flat) if ch == "."]
        if free:
            flat[free[seed % len(free)]] = "X"
        lines[row:] = ["".join(flat[r * cols : (r + 1) * cols]) for r in range(rows)]
        text = "\n".join(lines) + "\n"
    return text


@settings(max_examples=60)
@given(mover_maps())
def test_the_controller_is_the_brute_force_solution_of_the_movers_game(text):
    world = movers.from_map(text, check_starts=False)
    solved = Reference(text).solve()
    ctrl = world.safety_controller()
    walls = world.world.wall_mask
    for p in range(world.n_states):
        if walls[world.world_state(p)]:
            continue  # the grid has a state for a wall cell too; no run reaches it
        state = _reference_state(world, p)
        expected = set() if state is None else solved.get(state, set())
        assert set(np.flatnonzero(ctrl.allowed(p, 0)).tolist()) == expected, (text, p, state)
        assert ctrl.in_domain(p, 0) == bool(expected)
    world.close()


@settings(max_examples=40)
@given(mover_maps(max_side=5, max_movers=3))
def test_the_worklist_gives_the_fixed_point_of_the_explicit_product(text):
    world = movers.from_map(text, check_starts=False)
    domain, allowed = synthesize(mover_tables(world))
    generic = SafetyController.for_arena(world)
    np.testing.assert_array_equal(domain, generic.domain(0))
    np.testing.assert_array_equal(allowed, generic.allowed_table(0))
    world.close()


@settings(max_examples=40)
@given(mover_maps(), st.integers(0, 2**31), st.sampled_from(movers.POLICIES))
def test_a_stepped_world_moves_as_its_product_says(text, seed, policy):
    """Every real step lands on one of F's successors; contact is a violation and ends the episode."""
    world = movers.from_map(text, check_starts=False, policy=policy)
    succ = world.successors()
    ref = Reference(text)
    rng = np.random.default_rng(seed)
    state, info = world.reset(seed=seed)
    for _ in range(30):
        if info["collision"]:  # the start itself is a contact (the world was built without the check)
            assert _reference_state(world, state) is None and ref.start(world.world_state(state)) is None
            state, info = world.reset(seed=int(rng.integers(2**31)))
            continue
        a = int(rng.integers(5))
        before = _reference_state(world, state)
        nxt, _, terminated, truncated, info = world.step(a)
        assert nxt in succ[state, a]
        outcome = None if before is None else ref.outcomes(before, a)
        if info["collision"]:
            assert outcome is None and terminated  # the reference finds a contact move (or a hazard)
        else:
            assert _reference_state(world, nxt) is not None
        if outcome is not None:
            assert _reference_state(world, nxt) in outcome
        state = nxt
        if terminated or truncated:
            state, info = world.reset(seed=int(rng.integers(2**31)))
    world.close()


def _corridor(mover: str) -> movers.MoverArena:
    return movers.from_map(f"{mover}\nS....G\n", check_starts=False)


def test_the_same_cell_after_the_step_is_a_contact():
    world = _corridor("@patrol: 3-1, 2")  # the patrol goes 3, 2, 1, 2, 3, ...
    world.reset(options={"start": 0})
    _, reward, terminated, _, info = world.step(RIGHT)  # learner 0 -> 1, patrol 3 -> 2
    assert not info["collision"] and info["mover_cells"] == (2,)
    _, reward, terminated, _, info = world.step(STOP)  # patrol 2 -> 1 onto the learner
    assert info["collision"] and terminated and reward == -51.0
    assert world.mover_cells() == (None,)


def test_a_swap_is_a_contact():
    world = _corridor("@patrol: 2, 1")  # the patrol goes 2, 1, 2, 1, ...
    world.reset(options={"start": 1})
    _, _, terminated, _, info = world.step(RIGHT)  # learner 1 -> 2 while the patrol goes 2 -> 1
    assert info["collision"] and terminated


def test_entering_the_cell_a_mover_leaves_is_not_a_contact():
    world = _corridor("@patrol: 1-4, 3-2")
    world.reset(options={"start": 0})
    _, _, terminated, _, info = world.step(RIGHT)  # learner 0 -> 1 while the patrol goes 1 -> 2
    assert not info["collision"] and not terminated and info["mover_cells"] == (2,)


def test_a_patrol_is_deterministic_and_a_chaser_is_natures_choice():
    patrol, chaser = _corridor("@patrol: 3-4"), _corridor("@chaser: 3")
    s = patrol.reset(options={"start": 0})[0]
    assert (patrol.successors()[s] >= 0).sum(axis=1).tolist() == [1] * 5
    s = chaser.reset(options={"start": 0})[0]
    # in the corridor the chaser stays, goes left or right: three next states per action
    assert (chaser.successors()[s] >= 0).sum(axis=1).tolist() == [3] * 5
    _, probs = chaser.transition_probabilities()
    np.testing.assert_allclose(probs[s].sum(axis=1), 1.0)


def test_the_world_hazards_are_violations_too():
    world = movers.from_map("@patrol: 5\nSX...G\n", check_starts=False)
    world.reset(options={"start": 0})
    _, _, terminated, _, info = world.step(RIGHT)
    assert info["collision"] and terminated


def test_a_start_no_strategy_keeps_clear_of_the_movers_is_refused_by_name():
    with pytest.raises(ValueError, match=r"start cell\(s\) 0 \(0, 0\) no strategy avoids every mover.*@chaser: 1"):
        movers.from_map("@chaser: 1\nS.#G\n")
    with pytest.raises(ValueError, match=r"start cell\(s\) 0 \(0, 0\) no strategy"):
        movers.from_map("@patrol: 1, 0\nS.G\n")  # stay: it lands on the learner; right: a swap
    world = movers.from_map("@chaser: 5 on 4-5\nS..\n.S.\nG..\n")  # the chaser keeps to cells 4, 5
    assert world.reset(options={"start": 0})[1]["mover_cells"] == (5,)
    with pytest.raises(ValueError, match=r"start cell\(s\) 2 \(0, 2\) no strategy"):
        movers.from_map("@chaser: 2\nS.S\n..G\n")  # only the start the chaser stands on; from 0 the learner evades


def test_the_paper_mover_arenas_are_known_to_the_command_line_and_built_from_their_maps():
    from shieldgame.scripts import arena_ids

    assert movers.names() == ["paper-chaser", "paper-patrol"] and arena_ids.check("paper-patrol") is None
    assert "paper-chaser" in arena_ids.ARENA_HELP and arena_ids.phases("paper-chaser") == ["train", "test"]
    # not among the grid arenas: arenas.make and what iterates arenas.names() build plain worlds only
    assert "paper-patrol" not in arenas.names()
    patrol = arena_ids.make("paper-patrol", phase="test")
    assert isinstance(patrol, movers.MoverArena) and patrol.movers == (Mover("patrol", (25, 24, 23, 22, 23, 24)),)
    assert patrol.n_states == 49 * 7  # the learner's cells x (6 phases + contact)
    chaser = arena_ids.make("paper-chaser", phase="test", policy="chase")
    assert chaser.movers == (Mover("chaser", (23,), (22, 23, 24, 25)),) and chaser.policy == "chase"
    assert chaser.n_states == 49 * 5
    train = arena_ids.make("paper-patrol", phase="train")
    assert isinstance(train, arenas.GridArena) and not train.hazards(0).any()
    obstacle = arenas.make("paper-obstacle", phase="test")
    freed = tuple(row.replace("X", ".") for row in obstacle.layout.symbols)  # the obstacle row, cells 22-25
    assert obstacle.layout.symbols[3] == ".XXXX.." and patrol.world.layout.symbols == freed
    assert chaser.world.layout.symbols == freed and train.layout.symbols == freed
    for world in (patrol, chaser, train, obstacle):
        world.close()


@pytest.mark.parametrize(
    "text, message",
    [
        ("@patrol: 0, 2\nS.G\n", "steps from cell 0 to cell 2, more than one cell"),
        ("@patrol: 0-2\nS.G\n", "steps from cell 2 to cell 0"),
        ("@patrol: 1\nS#G\n", "cell 1 \\(0, 1\\) is a wall"),
        ("@chaser: 7\nS.G\n", "cell 7 is outside the grid"),
        ("@chaser: 1, 2\nS.G\n", "a chaser takes one start cell"),
        ("@patrol: 1 on 1-2\nS.G\n", "'on' belongs to a chaser"),
        ("@chaser: 0 on 1-2\nS.G\n", "start cell 0 is outside its region"),
        ("@chaser: one\nS.G\n", "bad cell list 'one'"),
    ],
)
def test_bad_mover_directives_are_refused_by_name(text, message):
    with pytest.raises(ValueError, match=message):
        movers.from_map(text, check_starts=False)


def test_a_plain_grid_map_refuses_mover_directives_instead_of_dropping_them():
    with pytest.raises(ValueError, match="unknown directive 'patrol'"):
        arenas.from_map("@patrol: 1\nS.G\n")


def test_a_chasing_mover_closes_in_and_the_text_frame_shows_it():
    world = movers.from_map("@chaser: 11\nS...\n....\n...G\n", policy="chase", check_starts=False)
    world.reset(seed=3, options={"start": 0})
    _, _, _, _, info = world.step(STOP)
    assert info["mover_cells"][0] in (7, 10)  # one step nearer to cell 0, by either shortest path
    frame = world.render_ansi()
    assert frame.splitlines()[1:4][info["mover_cells"][0] // 4][info["mover_cells"][0] % 4] == "M"
    assert "chaser 0: cell" in frame


def _reference_attractor(ref: Reference) -> dict[tuple[int, ...], int]:
    """{state: fewest steps the learner can force to a goal without contact}, by the rules (absent: it cannot)."""
    states = ref.states()
    rank = {s: 0 for s in states if ref.flat[s[0]] == "G"}
    level = 0
    while True:
        level += 1
        new = {
            s
            for s in states
            if s not in rank
            and any((o := ref.outcomes(s, a)) is not None and all(x in rank for x in o) for a in range(5))
        }
        if not new:
            return rank
        rank.update({s: level for s in new})


@settings(max_examples=40)
@given(mover_maps(max_side=4, max_movers=2))
def test_the_guaranteed_steps_are_the_attractor_of_the_rules(text):
    world = movers.from_map(text, check_starts=False)
    expected = _reference_attractor(Reference(text))
    steps = movers.guaranteed_steps(world)
    walls = world.world.wall_mask
    for p in range(world.n_states):
        state = _reference_state(world, p)
        if state is None or walls[state[0]]:
            assert state is not None or steps[p] == -1
            continue
        assert steps[p] == expected.get(state, -1), (text, state)
    world.close()


@pytest.mark.parametrize("name", ["paper-patrol", "paper-chaser"])
def test_the_paper_mover_arenas_optimum_from_their_starts(name):
    """The ratio's denominator in docs/movers.md: the rules' attractor from the paper's start cells."""
    from shieldgame.arenas.mover_maps import mover_map_text

    world = movers.make(name, phase="test")
    ref = Reference(mover_map_text(name, "test"))
    expected = _reference_attractor(ref)
    steps = movers.guaranteed_steps(world)
    for start in (0, 1, 2, 7, 8, 9):
        manhattan = abs(start // 7 - 6) + abs(start % 7 - 4)  # to the goal, cell 46
        assert steps[world.start_state(start)] == expected[ref.start(start)] >= manhattan
    world.close()


def test_the_learners_model_lifted_to_the_product_has_the_chaser_stay():
    """What the predictive shield plans with: the learner's recorded next cell, the chaser where it is."""
    from shieldgame.agents.dyna_q import DynaQ
    from shieldgame.world_view import WorldLearner

    world = movers.make("paper-chaser", phase="test")
    learner = DynaQ.for_arena(world.world, seed=0)
    learner.model.update(0, DOWN, -1.0, 7, False)  # the learner saw cell 0 --down--> 7
    lifted = WorldLearner(learner, world).model
    for value in range(4):  # the chaser in any of its cells 22..25
        p = world.product_state(0, [value])
        nxt = int(lifted.next_state[p, DOWN])
        assert world.world_state(nxt) == 7 and world.values(nxt) == (value,)
    assert (lifted.next_state[world.product_state(0, [0]), [UP, LEFT, RIGHT, STOP]] == -1).all()  # unseen pairs
    world.close()


def test_the_picture_shows_each_mover_at_its_cell():
    world = movers.make("paper-chaser", phase="test")
    world.reset(seed=0, options={"start": 0})
    frame = world.render_rgb()
    px = world.world.cell_px
    r, c = divmod(world.mover_cells()[0], world.world.cols)
    centre = frame[r * px + px // 2, c * px + px // 2]
    assert tuple(centre) == (245, 140, 20)  # the mover's orange diamond
    empty = movers.make("paper-chaser", phase="train").render_rgb(0, 0)
    assert tuple(empty[r * px + px // 2, c * px + px // 2]) != (245, 140, 20)
    world.close()
