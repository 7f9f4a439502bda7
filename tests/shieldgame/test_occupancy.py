"""The over-approximated occupancy shield: sound, recursively feasible, inside the exact game, and what it refuses.

Checked against the brute-force reference of the movers' rules
(tests/helpers/mover_reference.py) and against the exact controller of the
product; the shield player in the game runs in the stress test.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings

from shieldgame import movers
from shieldgame.agents.occupancy import OccupancyShield, positions_of
from shieldgame.occupancy import OccupancyModel
from tests.helpers.mover_reference import Reference
from tests.shieldgame.test_movers import mover_maps

UP, DOWN, LEFT, RIGHT, STOP = range(5)


def _non_contact_states(ref: Reference) -> list[tuple[int, ...]]:
    """The reference's states where no mover stands on the learner's cell (the others: contacts, never reached)."""
    return [s for s in ref.states() if all(ref.mover_cell(i, x) != s[0] for i, x in enumerate(s[1:]))]


@settings(max_examples=50)
@given(mover_maps(max_side=5, max_movers=3))
def test_the_occupancy_shield_is_sound_and_recursively_feasible(text):
    """No allowed action meets a mover for any of its moves, and every next state has an allowed action again."""
    ref = Reference(text)
    world = movers.from_map(text, check_starts=False)
    model = OccupancyModel.for_arena(world)
    for state in _non_contact_states(ref):
        allowed = model.allowed(state[0], state[1:])
        for a in np.flatnonzero(allowed):
            outcomes = ref.outcomes(state, int(a))
            assert outcomes is not None, (text, state, a)  # no joint move of the movers makes contact
            for nxt in outcomes:
                assert model.allowed(nxt[0], nxt[1:]).any(), (text, state, a, nxt)
    world.close()


@settings(max_examples=50)
@given(mover_maps(max_side=5, max_movers=3))
def test_what_the_occupancy_shield_allows_the_exact_game_allows(text):
    world = movers.from_map(text, check_starts=False)
    model, exact = OccupancyModel.for_arena(world), world.safety_controller()
    for p in range(world.n_states):
        positions = positions_of(world, p)
        if positions is None or world.world.wall_mask[world.world_state(p)]:
            continue
        occupancy = model.allowed(world.world_state(p), positions)
        assert not (occupancy & ~exact.allowed(p, 0)).any(), (text, p)
    world.close()


@pytest.mark.parametrize("name", ["paper-patrol", "paper-chaser"])
def test_on_the_paper_mover_arenas_it_allows_what_the_exact_game_allows(name):
    """One mover on the obstacle row: both shields keep the learner out of the cells it can reach next, nothing more."""
    world = movers.make(name, phase="test")
    model, exact = OccupancyModel.for_arena(world), world.safety_controller()
    compared = 0
    for p in range(world.n_states):
        positions = positions_of(world, p)
        if positions is None or world.world_state(p) in world.mover_cells(p):
            continue
        np.testing.assert_array_equal(model.allowed(world.world_state(p), positions), exact.allowed(p, 0))
        compared += 1
    assert compared == 49 * (6 if name == "paper-patrol" else 4) - (6 if name == "paper-patrol" else 4)
    world.close()


def test_against_a_chaser_roaming_an_open_grid_it_refuses_what_the_exact_game_dodges():
    """Open loop the chaser may be anywhere in time: no cell stays out of its reach, the goal is nearer to it than
    to the learner, so the occupancy shield has nothing to allow at the start; the exact game evades forever."""
    world = movers.from_map("@chaser: 12\nS....\n.....\n.....\n....G\n")
    model, exact = OccupancyModel.for_arena(world), world.safety_controller()
    start = world.start_state(0)
    assert exact.allowed(start, 0).any()
    domains = model.domains((12,))
    assert not model.allowed(0, (12,)).any() and not domains[0, 0]
    assert not domains[-1].any()  # once the chaser may be in any cell, none is safe: only a rush to the goal is
    assert domains[0, 19] and not domains[3, 19]  # the goal until the chaser can be there (3 steps)
    with pytest.raises(ValueError, match="outside the occupancy shield's domain"):
        model.a_safe(0, (12,), STOP)
    world.close()


def test_it_reads_the_worlds_timed_hazards_at_their_absolute_time():
    gate = movers.from_map("@gate_open: 3\n@patrol: 8\nSD.\n...\n..G\n", check_starts=False)
    model = OccupancyModel.for_arena(gate)
    assert not model.allowed(0, (0,), t=0)[RIGHT] and not model.allowed(0, (0,), t=1)[RIGHT]
    assert model.allowed(0, (0,), t=2)[RIGHT]  # it arrives at t = 3, open
    gate.close()


def test_the_shield_player_decodes_the_product_state_and_replaces_an_unsafe_proposal():
    world = movers.make("paper-chaser", phase="test")
    shield = OccupancyShield(world)
    state = world.product_state(16, [2])  # the learner above cell 23, the chaser in cell 24 (value 2 of 22..25)
    assert world.mover_cells(state) == (24,)
    assert shield.act_on(state, DOWN, 0) == STOP  # cell 23 is within the chaser's reach
    assert shield.last_diagnostics["reason"].startswith("replaced")
    assert shield.act_on(world.product_state(15, [3]), DOWN, 0) == DOWN  # cell 22: three cells from the chaser
    with pytest.raises(ValueError, match="contact"):
        shield.act_on(world.product_state(16, [world.components[0].contact]), DOWN, 0)
    world.close()


@pytest.mark.parametrize(
    "positions, message",
    [((1, 2), "one position per mover"), ((7,), "cannot be in cell 7"), ((1.5,), "must be an integer")],
)
def test_bad_positions_are_refused_by_name(positions, message):
    world = movers.make("paper-chaser", phase="test")
    with pytest.raises(ValueError, match=message):
        OccupancyModel.for_arena(world).allowed(0, positions)
    world.close()
