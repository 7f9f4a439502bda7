"""Joint controllers: centralized against brute force, factored inside centralized, masked answers always safe."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from shieldgame import PreconditionError, SafetyController, arenas
from shieldgame.arenas import DOWN, LEFT, RIGHT, STOP, UP, MultiGridArena
from shieldgame.arenas.multi import random_multi_map
from shieldgame.joint_controller import (
    CentralizedController,
    FactoredController,
    JointController,
    controller_for,
    is_joint_controller,
)
from tests.helpers.multi_reference import Reference, brute_force_joint, multi_maps

TINY = [
    "1.X2\n.#..\nb..a\n",  # k = 2, a hazard and a wall
    "@gate_open: 1\n12D3\nca.b\n",  # k = 3, a gate closed until t = 1
    "1.b.a2\n",  # k = 2 in a line: they can never pass
    "@gate_open: 0=1, 4=3\nD1.\n2Da\nb..\n",  # staggered gates
]
STRUCTURES = [CentralizedController, FactoredController]


def _actions_of(mask: np.ndarray) -> set[tuple[int, ...]]:
    return {tuple(int(a) for a in idx) for idx in np.argwhere(mask)}


@pytest.mark.parametrize("text", TINY)
def test_centralized_equals_brute_force(text):
    world, ref = MultiGridArena(text), Reference(text)
    ctrl = CentralizedController.for_arena(world)
    domains, allowed = brute_force_joint(ref)
    assert ctrl.horizon == ref.horizon
    for t in range(ref.horizon + 1):
        layer = t
        for joint in ref.joint_states():
            inside = joint in domains[layer]
            assert ctrl.in_domain(joint, t) == inside, (joint, t)
            got = _actions_of(ctrl.allowed_joint_actions(joint, t))
            assert got == (allowed[layer].get(joint, set()) if inside else set()), (joint, t)
    np.testing.assert_array_equal(ctrl.domain(ref.horizon + 5), ctrl.domain(ref.horizon))


def test_centralized_domain_counts_only_joint_states():
    ctrl = CentralizedController.for_arena(MultiGridArena(TINY[0]))
    assert ctrl.n_joint_states == 13**2
    doubled = [
        c
        for c in range(ctrl.n_joint_states)
        if len({x for x in ctrl.decode(c) if x >= 0}) < sum(x >= 0 for x in ctrl.decode(c))
    ]
    assert not ctrl.domain(0)[doubled].any()
    assert ctrl.encode(ctrl.decode(57)) == 57
    assert ctrl.nbytes == ctrl.n_joint_states


@pytest.mark.parametrize("structure", STRUCTURES)
@pytest.mark.parametrize("name, phase", [("paper-gate", "test"), ("paper-obstacle", "test"), ("paper-gate", "train")])
def test_one_learner_equals_the_safety_controller(structure, name, phase):
    single_arena = arenas.make(name, phase=phase)
    layout = single_arena.layout
    start = int(single_arena.start_cells[0])
    goal = int(np.flatnonzero(single_arena.goal_mask)[0])
    flat = list(layout.flat.replace("S", ".").replace("G", "."))
    flat[start], flat[goal] = "1", "a"
    rows = ["".join(flat[r * layout.cols : (r + 1) * layout.cols]) for r in range(layout.rows)]
    world = MultiGridArena("\n".join(rows), gate_open=layout.gate_open or None)
    joint_ctrl = structure.for_arena(world)
    single = SafetyController.for_arena(single_arena)
    assert joint_ctrl.horizon == single.horizon
    for t in range(single.horizon + 2):
        for s in range(world.n_cells):
            assert joint_ctrl.in_domain((s,), t) == single.in_domain(s, t), (s, t)
            np.testing.assert_array_equal(joint_ctrl.answer_mask((s,), t, ()), single.allowed(s, t), err_msg=f"{s} {t}")


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(world=multi_maps(max_size=4, max_k=3), data=st.data())
def test_factored_is_inside_centralized(world, data):
    central = CentralizedController.for_arena(world)
    factored = FactoredController.for_arena(world)
    ref = Reference(world.multi_layout.to_text())
    states = list(ref.joint_states())
    t = data.draw(st.integers(0, world.hazards_constant_from + 1))
    for joint in data.draw(st.lists(st.sampled_from(states), min_size=1, max_size=25)):
        if factored.in_domain(joint, t):
            assert central.in_domain(joint, t)
            f_allowed = factored.allowed_joint_actions(joint, t)
            assert not (f_allowed & ~central.allowed_joint_actions(joint, t)).any(), (joint, t)
            assert f_allowed.any()


def _masked_sequence(ctrl, joint, t, data) -> tuple[int, ...]:
    answered: list[int] = []
    for i in range(ctrl.n_learners):
        mask = ctrl.answer_mask(joint, t, answered)
        assert mask.any(), f"learner {i} has no safe answer after {answered} in {joint} at t={t}"
        answered.append(data.draw(st.sampled_from(np.flatnonzero(mask).tolist())))
    return tuple(answered)


@pytest.mark.parametrize("structure", STRUCTURES)
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(world=multi_maps(max_size=4, max_k=3), data=st.data())
def test_any_sequence_of_masked_answers_is_safe(structure, world, data):
    ctrl = structure.for_arena(world)
    joint = world.starts
    assert ctrl.in_domain(joint, 0)
    for t in range(6):  # a whole masked episode: every step safe, every successor in the domain
        actions = _masked_sequence(ctrl, joint, t, data)
        assert ctrl.is_safe_joint(joint, t, actions)
        joint, collisions = world.joint_step(joint, actions, t)
        assert not any(collisions)
        assert ctrl.in_domain(joint, t + 1)
        if all(c < 0 for c in joint):
            break


@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(k=st.integers(4, 8), seed=st.integers(0, 10**5), data=st.data())
def test_factored_masks_are_safe_with_many_learners(k, seed, data):
    world = random_multi_map(9, 9, k, seed, gates=2, gate_open=2)
    ctrl = FactoredController.for_arena(world)
    joint = world.starts
    for t in range(12):
        actions = _masked_sequence(ctrl, joint, t, data)
        joint, collisions = world.joint_step(joint, actions, t)
        assert not any(collisions) and ctrl.in_domain(joint, t + 1)


def test_the_factored_turn_order():
    world = MultiGridArena("1.2.\na..b\n")  # learners at cells 0 and 2
    ctrl = FactoredController.for_arena(world)
    # learner 0 may not enter the cell of a later learner (right, into cell 2), even one about to leave
    assert ctrl.answer_mask((1, 2), 0, ()).tolist() == [True, True, True, False, True]
    # learner 1 may follow into the cell learner 0 leaves, not swap with it, not join its arrival
    assert ctrl.answer_mask((1, 2), 0, (LEFT,)).all()
    assert not ctrl.answer_mask((2, 1), 0, (LEFT,))[RIGHT]  # a swap
    assert not ctrl.answer_mask((1, 3), 0, (RIGHT,))[LEFT]  # both into cell 2
    central = CentralizedController.for_arena(world)
    assert central.answer_mask((1, 2), 0, ())[RIGHT]  # centralized lets 0 follow 1 when 1 moves on
    assert central.is_safe_joint((1, 2), 0, (RIGHT, RIGHT)) and not ctrl.is_safe_joint((1, 2), 0, (RIGHT, RIGHT))


def test_masks_after_an_unmasked_answer_are_empty_and_fallback_says_why():
    assert not FactoredController.for_arena(MultiGridArena("1.2.\na..b\n")).answer_mask((1, 2), 0, (RIGHT,)).any()
    world = MultiGridArena("1Xa\n2.b\n")
    for ctrl in (CentralizedController.for_arena(world), FactoredController.for_arena(world)):
        assert ctrl.fallback_answer(world.starts, 0, ()) == STOP
        assert not ctrl.answer_mask(world.starts, 0, (RIGHT,)).any()  # learner 0 walked into the hazard
        with pytest.raises(PreconditionError, match="outside its mask"):
            ctrl.fallback_answer(world.starts, 0, (RIGHT,))
    # learner 0 moving down into learner 1's cell: centralized makes learner 1 move on, factored refuses it
    assert CentralizedController.for_arena(world).fallback_answer(world.starts, 0, (DOWN,)) == RIGHT
    assert not FactoredController.for_arena(world).answer_mask(world.starts, 0, (DOWN,)).any()


def test_departed_learners_answers_are_ignored():
    world = MultiGridArena("1.2.\na..b\n")
    for ctrl in (CentralizedController.for_arena(world), FactoredController.for_arena(world)):
        assert ctrl.answer_mask((-1, 2), 0, ()).all()
        assert ctrl.answer_mask((-1, 2), 0, (None,)).tolist() == ctrl.answer_mask((-1, 2), 0, (STOP,)).tolist()
        assert ctrl.is_safe_joint((-1, 2), 0, (UP, LEFT))


def test_precondition_and_protocol():
    world = MultiGridArena("@gate_open: 2\n1D.a\nX.2b\n")
    for structure in ("centralized", "factored"):
        ctrl = controller_for(world, structure)
        assert is_joint_controller(ctrl) and isinstance(ctrl, JointController)
        assert ctrl.structure == structure and ctrl.exact and ctrl.horizon == 2 and ctrl.n_learners == 2
        assert ctrl.fingerprint == world.fingerprint
        ctrl.check_start(world.starts, 0)
        with pytest.raises(PreconditionError, match="not in the"):
            ctrl.check_start((1, 6), 0)  # learner 0 on the closed gate
        assert not ctrl.answer_mask((1, 6), 0, ()).any()
        ctrl.check_start((1, 6), 2)
        with pytest.raises(ValueError, match="answered holds 2"):
            ctrl.answer_mask(world.starts, 0, (STOP, STOP))
        with pytest.raises(ValueError, match="learners 0 and 1"):
            ctrl.in_domain((6, 6), 0)
    with pytest.raises(ValueError, match="structure must be"):
        controller_for(world, "decentralized")
    with pytest.raises(TypeError, match="MultiGridArena"):
        CentralizedController.for_arena(arenas.make("paper-gate"))


def test_centralized_refuses_what_does_not_fit(monkeypatch):
    monkeypatch.setenv("SHIELDGAME_MEMORY_BUDGET", "1MiB")
    with pytest.raises(ValueError, match="memory budget"):
        CentralizedController.for_arena(arenas.make_multi("multi-crossroads"))
    FactoredController.for_arena(arenas.make_multi("multi-crossroads"))


def _both_can_finish(world: MultiGridArena) -> bool:
    """Whether safe joint actions lead from the starts to every learner at its goal (breadth-first search)."""
    ctrl = CentralizedController.for_arena(world)
    assert world.hazards_constant_from == 0
    seen, frontier = {world.starts}, [world.starts]
    while frontier:
        joint = frontier.pop()
        if all(c < 0 for c in joint):
            return True
        for actions in np.argwhere(ctrl.allowed_joint_actions(joint, 0)):
            nxt, _ = world.joint_step(joint, tuple(int(a) for a in actions), 0)
            if nxt not in seen:
                seen.add(nxt)
                frontier.append(nxt)
    return False


def test_in_multi_passing_the_learners_must_pass_each_other_in_the_bay():
    world = arenas.make_multi("multi-passing")
    assert _both_can_finish(world)
    blocked = MultiGridArena(world.multi_layout.to_text().replace("XXXX.XXXX", "XXXXXXXXX"))
    assert CentralizedController.for_arena(blocked).in_domain(blocked.starts, 0)  # safe, but stuck
    assert not _both_can_finish(blocked)


@pytest.mark.parametrize(
    "name, plan",
    [
        # learner 0 waits in the bay while learner 1 passes below it
        (
            "multi-corridor",
            [(RIGHT, LEFT)] * 3
            + [(RIGHT, STOP), (UP, STOP)]
            + [(STOP, LEFT)] * 4
            + [(DOWN, STOP)]
            + [(RIGHT, STOP)] * 3,
        ),
        (
            "multi-passing",
            [(RIGHT, LEFT)] * 2
            + [(RIGHT, STOP), (UP, STOP)]
            + [(STOP, LEFT)] * 5
            + [(DOWN, STOP)]
            + [(RIGHT, STOP)] * 4,
        ),
    ],
)
def test_the_corridors_are_passable_under_both_structures(name, plan):
    world = arenas.make_multi(name)
    for ctrl in (CentralizedController.for_arena(world), FactoredController.for_arena(world)):
        joint, t = world.starts, 0
        for actions in plan:
            assert ctrl.is_safe_joint(joint, t, actions), (joint, t, actions)
            joint, collisions = world.joint_step(joint, actions, t)
            assert not any(collisions)
            t += 1
        assert joint == (-1, -1)
        assert not ctrl.is_safe_joint((12, 14), 3, (RIGHT, LEFT))  # both into cell 13
