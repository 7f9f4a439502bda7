"""The joint controllers against the Storm model checker (k = 2 and 3 learners).

The joint world is written as an explicit MDP in Storm's DRN format (a PRISM
program with one guarded command per state and choice took Storm longer to
parse and build than the whole check; the single-learner check in
``test_storm.py`` writes PRISM), from the rules read literally
(:mod:`tests.helpers.multi_reference`, not the compiled kernel): a state is
a joint state ``s`` (an index into every assignment of a cell or "left" to each
learner with no two in one cell) and a time counter ``k`` in 0..T that
saturates at T. Every joint action is a nondeterministic choice (the
maximising scheduler plays the joint controller): two learners ending in one
cell or swapping lead to a sink; otherwise the learners move (one reaching its
own goal leaves). Entering a hazard is read off the state instead: the label
``"unsafe"`` holds at the sink and wherever a learner stands on a hazard at
time ``k``. Then ``Pmax=? [G !"unsafe"] = 1`` at ``(s, k)`` iff s is in the
joint safe set at k, and a joint action is safe there iff it does not lead to
the sink and its successor has value 1 at ``min(k + 1, T)``.
"""

from __future__ import annotations

import numpy as np
import pytest

from shieldgame import arenas
from shieldgame.arenas import MultiGridArena
from shieldgame.joint_controller import CentralizedController, FactoredController
from tests.helpers.multi_reference import Reference

stormpy = pytest.importorskip("stormpy")


def _successor(ref: Reference, joint: tuple, actions: tuple) -> tuple | None:
    """Where the learners go (None: two of them collide); hazards are the label's business."""
    arrive = [ref.move(c, a) if c >= 0 else -1 for c, a in zip(joint, actions)]
    for i in range(ref.k):
        for j in range(i + 1, ref.k):
            if joint[i] >= 0 and joint[j] >= 0:
                if arrive[i] == arrive[j] or (arrive[i] == joint[j] and arrive[j] == joint[i]):
                    return None
    return tuple(-1 if c < 0 or c == ref.goals[i] else c for i, c in enumerate(arrive))


def storm_joint_values(ref: Reference, successors: list[list], tmp_path) -> np.ndarray:
    """bool (T+1, n) of Pmax = 1 at (joint state, k), computed by Storm.

    ``successors[s]`` lists the outcome of every joint action in joint state
    ``s`` (an index into ``ref.joint_states()``).
    """
    states = list(ref.joint_states())
    index = {j: i for i, j in enumerate(states)}
    n, T = len(states), ref.horizon
    sink = (T + 1) * n  # Storm's state (s, k) is k * n + s
    outcomes = [sorted(set(row), key=lambda x: (x is None, x or ())) for row in successors]
    body, choices = [], 0
    for k in range(T + 1):
        after = min(k + 1, T)
        for s, joint in enumerate(states):
            unsafe = any(c >= 0 and ref.hazard(c, k) for c in joint)
            body.append(f"state {k * n + s} init" + (" unsafe" if unsafe else ""))
            for a, nxt in enumerate(outcomes[s]):  # one choice per distinct outcome of the joint actions
                target = sink if nxt is None else after * n + index[nxt]
                body += [f"\taction {a}", f"\t\t{target} : 1"]
                choices += 1
    body += [f"state {sink} init unsafe", "\taction 0", f"\t\t{sink} : 1"]
    head = [
        "@type: MDP",
        "@parameters",
        "",
        "@reward_models",
        "",
        "@nr_states",
        str(sink + 1),
        "@nr_choices",
        str(choices + 1),
        "@model",
    ]
    path = tmp_path / "joint.drn"
    path.write_text("\n".join(head + body) + "\n")
    model = stormpy.build_model_from_drn(str(path))
    assert model.nr_states == sink + 1
    prop = stormpy.parse_properties('Pmax=? [G !"unsafe"]')[0]
    values = np.array(stormpy.model_checking(model, prop).get_value_vector())
    return (values[:sink] >= 1.0 - 1e-9).reshape(T + 1, n)


MAPS = {
    "k2-gated": "@gate_open: 2\n1.D\nX.a\n2b.\n",
    "k2-corridor": None,  # the shipped multi-corridor
    "k3-gated": "@gate_open: 1\n12D3\nc#ab\n",
    "k3-open": "1.2\n.a.\n3bc\n",
}


@pytest.mark.parametrize("name", list(MAPS))
def test_joint_safe_set_matches_storm(name, tmp_path):
    text = MAPS[name]
    world = arenas.make_multi("multi-corridor") if text is None else MultiGridArena(text)
    ref = Reference(world.multi_layout.to_text())
    states = list(ref.joint_states())
    index = {j: i for i, j in enumerate(states)}
    successors = [[_successor(ref, j, acts) for acts in ref.joint_actions()] for j in states]
    storm = storm_joint_values(ref, successors, tmp_path)
    central = CentralizedController.for_arena(world)
    factored = FactoredController.for_arena(world)
    T = ref.horizon
    assert central.horizon == T and storm[:, [index[world.starts]]].all()
    for t in range(T + 1):
        after = min(t + 1, T)
        for joint in states:
            inside = bool(storm[t, index[joint]])
            assert central.in_domain(joint, t) == inside, (joint, t)
            if factored.in_domain(joint, t):
                assert inside, (joint, t)
            expected = np.zeros((5,) * ref.k, dtype=bool)
            if inside:  # joint actions come in itertools.product order, the C order of the table
                expected = np.array(
                    [nxt is not None and bool(storm[after, index[nxt]]) for nxt in successors[index[joint]]]
                ).reshape((5,) * ref.k)
            np.testing.assert_array_equal(central.allowed_joint_actions(joint, t), expected, err_msg=f"{joint} t={t}")
            assert not (factored.allowed_joint_actions(joint, t) & ~expected).any(), (joint, t)
