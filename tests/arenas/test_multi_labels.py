"""Labels on k-learner maps: ``@labels`` and ``@property`` apply to each learner in its own world.

The reference for learner i is the single-learner map written by hand (its
start ``S``, its goal ``G``, the other pairs free cells): the property's
controller on ``world.learner_arena(i)`` must equal the one on that map.
The joint world keeps its meaning (labels change no hazard: the same fingerprint), and a property
on the joint world is refused by name.
"""

from __future__ import annotations

import numpy as np
import pytest

from shieldgame import SafetyController, arenas
from shieldgame.arenas.multi import MultiGridArena, parse_multi_map

HEADER = "@labels: z=bomb, k=key+lit\n@property: G !(bomb & Y bomb)\n"
ROWS = ["1.zz.b", ".Xzz..", "2.zzka"]
ALONE = [  # learner 0 (start 1, goal a) and learner 1 (start 2, goal b) alone, by hand
    ["S.zz..", ".Xzz..", "..zzkG"],
    ["..zz.G", ".Xzz..", "S.zzk."],
]


def test_each_learner_reads_the_maps_labels_and_property_in_its_own_world() -> None:
    world = MultiGridArena(HEADER + "\n".join(ROWS) + "\n")
    assert world.safety_property == "G !(bomb & Y bomb)"
    bombs = np.array([ch == "z" for ch in "".join(ROWS)])
    np.testing.assert_array_equal(world.state_labels(0)["bomb"], bombs)
    assert set(world.state_labels(5)) == {"gate", "bomb", "key", "lit"}  # start and goal are each learner's
    for i, rows in enumerate(ALONE):
        alone = arenas.from_map(HEADER + "\n".join(rows) + "\n")
        mine = world.learner_arena(i)
        assert mine.layout.safety_property == world.safety_property
        for rule in (world.safety_property, "G (!hazard & !(key & Y lit))"):
            ours, reference = SafetyController.for_arena(mine, ltl=rule), SafetyController.for_arena(alone, ltl=rule)
            np.testing.assert_array_equal(ours.domain(0), reference.domain(0))
            np.testing.assert_array_equal(ours.allowed_table(0), reference.allowed_table(0))
        plain = SafetyController.for_arena(mine)
        bomb_rule = SafetyController.for_arena(mine, ltl="G (!hazard & !(bomb & Y bomb))")
        assert bomb_rule.n_states > plain.n_states  # the property is read: the automaton is in the product


def test_labels_change_nothing_of_the_joint_world_and_round_trip() -> None:
    labelled = MultiGridArena(HEADER + "\n".join(ROWS) + "\n")
    plain = MultiGridArena("\n".join(row.replace("z", ".").replace("k", ".") for row in ROWS) + "\n")
    assert labelled.fingerprint == plain.fingerprint  # the same joint world: what the joint controllers read
    again = parse_multi_map(labelled.multi_layout.to_text())
    assert again.grid.labels == labelled.layout.labels and again.grid.safety_property == labelled.safety_property


def test_what_a_k_learner_world_cannot_say_is_refused_by_name() -> None:
    with pytest.raises(ValueError, match=r"label symbols \['a'\] are learners' starts or goals"):
        MultiGridArena("@labels: a=bomb\n1.b\n2.a\n")
    world = MultiGridArena(HEADER + "\n".join(ROWS) + "\n")
    with pytest.raises(ValueError, match=r"is a k-learner world: a safety property applies to one learner's world"):
        SafetyController.for_arena(world, ltl="G !bomb")
