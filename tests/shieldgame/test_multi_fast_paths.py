"""The k-learner fast paths give the answers of the checked, straightforward code they replace.

Equality only, never timing (timings live in ``scripts/bench/``). The
references are the previous implementations: the factored mask as a loop over
the actions with the other learners' cells in a set, every earlier answer
re-checked from scratch; the generic per-element validators.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shieldgame import arenas
from shieldgame.agents.multi_shields import parse_seat
from shieldgame.arenas import STOP
from shieldgame.arenas.base import integer
from shieldgame.joint_controller import CentralizedController, FactoredController
from tests.helpers.multi_reference import multi_maps


# ---------------------------------------------------------------------------
# the references
# ---------------------------------------------------------------------------
def reference_factored_mask(ctrl: FactoredController, cells: tuple, layer: int, prefix: tuple) -> list[bool]:
    """Learner len(prefix)'s factored mask, the prefix assumed masked (the loop over actions)."""
    i = len(prefix)
    s = cells[i]
    if s < 0:
        return [True] * ctrl.n_actions
    moves = ctrl.entering[layer][s].tolist()
    nxt = ctrl.learner_controller.model.successors[:, :, 0]
    earlier = [(cells[m], int(nxt[cells[m], prefix[m]])) for m in range(i) if cells[m] >= 0]
    later = {cells[j] for j in range(i + 1, ctrl.n_learners) if cells[j] >= 0}
    out = []
    for a in range(ctrl.n_actions):
        ok = moves[a]
        arrive = int(nxt[s, a])
        if ok and arrive in later:
            ok = False
        for s_m, arrive_m in earlier:
            if arrive == arrive_m or (arrive == s_m and arrive_m == s):
                ok = False
        out.append(bool(ok))
    return out


def reference_answer_mask(ctrl: FactoredController, cells: tuple, t: int, prefix: tuple) -> list[bool]:
    """No memo: the domain and every earlier answer checked from scratch."""
    layer = min(t, ctrl.horizon)
    if not all(c < 0 or ctrl.parking[layer][c] for c in cells):
        return [False] * ctrl.n_actions
    for m in range(len(prefix)):
        if not reference_factored_mask(ctrl, cells, layer, prefix[:m])[prefix[m]]:
            return [False] * ctrl.n_actions
    return reference_factored_mask(ctrl, cells, layer, prefix)


def reference_answers(ctrl, cells: tuple, answered) -> tuple:
    """The generic validator: every element through ``integer``, stop for learners that left."""
    return tuple(
        STOP if cells[m] < 0 else integer(a, f"answer of learner {m}", minimum=0, maximum=ctrl.n_actions - 1)
        for m, a in enumerate(answered)
    )


@st.composite
def joint_states(draw, world):
    """A joint state of ``world``: distinct free cells (walls and hazards too: the masks must say no), some left."""
    k = world.n_learners
    cells = draw(st.lists(st.integers(0, world.n_cells - 1), min_size=k, max_size=k, unique=True))
    gone = draw(st.lists(st.booleans(), min_size=k, max_size=k))
    return tuple(-1 if g else c for c, g in zip(cells, gone))


# ---------------------------------------------------------------------------
# the factored masks
# ---------------------------------------------------------------------------
@settings(max_examples=60, deadline=None)
@given(world=multi_maps(max_size=5, max_k=4), data=st.data())
def test_factored_masks_equal_the_reference_in_any_order_of_questions(world, data):
    ctrl = FactoredController.for_arena(world)
    joint = data.draw(joint_states(world))
    for _ in range(6):  # a run of questions: the memo may only ever repeat what the reference says
        t = data.draw(st.integers(0, ctrl.horizon + 2))
        n = data.draw(st.integers(0, world.n_learners - 1))
        prefix = tuple(data.draw(st.lists(st.integers(0, 4), min_size=n, max_size=n)))
        expected = reference_answer_mask(ctrl, joint, t, prefix)
        assert ctrl.answer_mask(joint, t, prefix).tolist() == expected, (joint, t, prefix)
        assert ctrl.answer_mask_trusted(world.check_joint(joint), t, prefix).tolist() == expected
        assert ctrl._mask_of(world.check_joint(joint), min(t, ctrl.horizon), prefix) == reference_factored_mask(
            ctrl, joint, min(t, ctrl.horizon), prefix
        )


@settings(max_examples=40, deadline=None)
@given(world=multi_maps(max_size=5, max_k=4), data=st.data())
def test_factored_masks_of_one_cycle_asked_in_turn_equal_the_reference(world, data):
    # The game's order: every seat in turn with one more answer, each seat asked twice (observe, fallback).
    ctrl = FactoredController.for_arena(world)
    joint, t = data.draw(joint_states(world)), data.draw(st.integers(0, 4))
    answered: list[int] = []
    for _ in range(world.n_learners):
        for _ in range(2):
            assert ctrl.answer_mask(joint, t, answered).tolist() == reference_answer_mask(
                ctrl, joint, t, tuple(answered)
            )
        answered.append(data.draw(st.integers(0, 4)))  # masked or not: an unmasked one empties the later masks


# ---------------------------------------------------------------------------
# the checked arguments
# ---------------------------------------------------------------------------
ANSWER = st.one_of(
    st.integers(-2, 6), st.booleans(), st.none(), st.integers(0, 4).map(np.int64), st.sampled_from([1.0, "1"])
)


@pytest.mark.parametrize("structure", [CentralizedController, FactoredController])
@settings(max_examples=40, deadline=None)
@given(data=st.data())
def test_answers_are_checked_as_the_generic_validator_checks_them(structure, data):
    world = arenas.MultiGridArena("1.2.\n..3.\na.bc\n")
    ctrl = structure.for_arena(world)
    joint = data.draw(st.sampled_from([(0, 2, 6), (-1, 2, 6), (0, -1, 6), (-1, -1, 6)]))
    n = data.draw(st.integers(0, 2))
    answered = data.draw(st.lists(ANSWER, min_size=n, max_size=n))
    container = data.draw(st.sampled_from([list, tuple]))
    try:
        expected = reference_answers(ctrl, joint, answered)
    except ValueError as err:
        with pytest.raises(ValueError, match=str(err).split(",")[0]):
            ctrl.answer_mask(joint, 0, container(answered))
        return
    got = ctrl._answered(world.check_joint(joint), container(answered))
    assert got == expected and all(a.__class__ is int for a in got)
    assert (
        ctrl.answer_mask(joint, 0, container(answered)).tolist()
        == ctrl.answer_mask_trusted(world.check_joint(joint), 0, expected).tolist()
    )


@pytest.mark.parametrize(
    "structure, name", [(CentralizedController, "multi-corridor"), (FactoredController, "multi-crossroads")]
)
def test_the_trusted_masks_equal_the_checked_ones(structure, name):
    world = arenas.make_multi(name)
    ctrl = structure.for_arena(world)
    rng = np.random.default_rng(0)
    joint, t = world.starts, 0
    for _ in range(30):
        answered: list[int] = []
        for _ in range(world.n_learners):
            mask = ctrl.answer_mask(joint, t, answered)
            assert mask.tolist() == ctrl.answer_mask_trusted(world.check_joint(joint), t, tuple(answered)).tolist()
            answered.append(int(rng.choice(np.flatnonzero(mask))))
        joint, collisions = world.joint_step(joint, answered, t)
        assert not any(collisions)
        t += 1
        if all(c < 0 for c in joint):
            break


def test_a_joint_state_is_recognised_by_its_object_only_when_it_cannot_change():
    world = arenas.MultiGridArena("1.2.\na..b\n")
    ctrl = FactoredController.for_arena(world)
    cells = [1, 2]
    assert ctrl.answer_mask(cells, 0, ()).any()
    cells[0] = 9  # the same list object, changed: checked again, refused by name
    with pytest.raises(ValueError, match="cell of learner 0"):
        ctrl.answer_mask(cells, 0, ())
    same = (True, 2)  # equal to (1, 2) as checked before, but a bool is not a cell
    assert ctrl.answer_mask((1, 2), 0, ()).any()
    with pytest.raises(ValueError, match="cell of learner 0"):
        ctrl.answer_mask(same, 0, ())
    with pytest.raises(ValueError, match="time step"):
        ctrl.answer_mask((1, 2), True, ())


# ---------------------------------------------------------------------------
# the arena
# ---------------------------------------------------------------------------
ACTION = st.one_of(st.integers(-1, 6), st.booleans(), st.none(), st.integers(0, 4).map(np.int64))


@settings(max_examples=60, deadline=None)
@given(data=st.data())
def test_joint_actions_are_checked_as_the_generic_validator_checks_them(data):
    world = arenas.MultiGridArena("1.2.\n..3.\na.bc\n")
    joint = data.draw(st.sampled_from([None, (0, 2, 6), (-1, 2, 6), (0, -1, -1)]))
    actions = data.draw(st.lists(ACTION, min_size=3, max_size=3))
    container = data.draw(st.sampled_from([list, tuple]))
    try:
        expected = tuple(
            STOP if joint is not None and joint[i] < 0 else integer(a, f"action of learner {i}", minimum=0, maximum=4)
            for i, a in enumerate(actions)
        )
    except ValueError as err:
        with pytest.raises(ValueError, match=str(err).split(",")[0]):
            world.check_joint_action(container(actions), joint)
        return
    got = world.check_joint_action(container(actions), joint)
    assert got == expected and all(a.__class__ is int for a in got)
    assert world.check_joint_action(np.array([0 if a is None else int(a) for a in actions]), joint) == expected


@settings(max_examples=30, deadline=None)
@given(world=multi_maps(max_size=5, max_k=4), data=st.data())
def test_the_arena_steps_as_its_pure_rule_and_its_states_pass_as_checked(world, data):
    joint, _ = world.reset()
    for t in range(8):
        actions = tuple(data.draw(st.integers(0, 4)) for _ in range(world.n_learners))
        expected = world.joint_step(joint, actions, t)
        joint, rewards, terminated, truncated, info = world.step(actions)
        assert (joint, info["collisions"]) == expected
        assert all(isinstance(c, int) for c in joint) and all(isinstance(r, float) for r in rewards)
        assert world.check_joint(joint) is joint  # the state the step produced is a joint state
        assert world.check_joint(list(joint)) == joint
        if all(terminated) or truncated:
            break


# ---------------------------------------------------------------------------
# the shield seats
# ---------------------------------------------------------------------------
def test_a_seat_reads_the_games_arrays_and_plain_sequences_alike():
    arrays = {
        "observation": np.array([3, 1, 7]),
        "safe_mask": np.array([1, 1, 0, 0, 1], dtype=np.int8),
        "joint": np.array([5, 3, -1]),
        "answers": np.array([2, -1, -1]),
    }
    plain = {key: value.tolist() for key, value in arrays.items()}
    for observation in (arrays, plain):
        joint, cell, proposed, t, answers, mask = parse_seat(observation, 2)
        assert (joint, cell, proposed, t, answers, mask.tolist()) == ((5, 3, -1), 3, 1, 7, [2, STOP], [1, 1, 0, 0, 1])
        assert all(type(v) is int for v in (*joint, cell, proposed, t, *answers))
    with pytest.raises(ValueError, match="k-learner shield observation"):
        parse_seat({"observation": np.array([3, 1]), "safe_mask": arrays["safe_mask"]}, 0)
    with pytest.raises(ValueError, match="k-learner shield observation"):
        parse_seat({"observation": np.array([[3, 1, 7]])[0][:2], "safe_mask": arrays["safe_mask"]}, 0)
