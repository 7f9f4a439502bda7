"""The mover worlds' exact controller against the Storm model checker.

The game is written as an explicit MDP in Storm's DRN format from the rules
read literally (tests/helpers/mover_reference.py, not the product layers or
the compiled worklist): a state is (learner cell, each mover's phase or
cell); each learner action is a nondeterministic choice (the maximising
scheduler plays the controller); the movers' joint moves are a uniform
distribution over the next states, so probability 1 of never meeting the
unsafe sink means *every* play of the movers is survived, the adversarial
reading; an action with some joint move that makes contact (the same cell,
a swap) or enters a hazard leads to the sink. Then
``Pmax=? [G !"unsafe"] = 1`` exactly on dom(C), and an action is in C(s)
iff it does not lead to the sink and all its next states have value 1.
"""

from __future__ import annotations

import numpy as np
import pytest

from shieldgame import movers
from shieldgame.arenas.mover_maps import mover_map_text, random_mover_map
from shieldgame.controller import SafetyController
from tests.helpers.mover_reference import Reference

stormpy = pytest.importorskip("stormpy")


def storm_values(ref: Reference, tmp_path) -> tuple[list, dict, np.ndarray]:
    """(the reference's states, {state: [outcomes per action]}, bool Pmax = 1 per state) computed by Storm."""
    states = ref.states()
    index = {s: i for i, s in enumerate(states)}
    sink = len(states)
    outcomes = {s: [ref.outcomes(s, a) for a in range(5)] for s in states}
    body, choices = [], 0
    for s in states:
        body.append(f"state {index[s]} init")
        for a, nxt in enumerate(outcomes[s]):
            body.append(f"\taction {a}")
            if nxt is None:
                body.append(f"\t\t{sink} : 1")
            else:
                targets = sorted(index[x] for x in nxt)
                body += [f"\t\t{x} : 1/{len(targets)}" for x in targets]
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
    path = tmp_path / "movers.drn"
    path.write_text("\n".join(head + body) + "\n")
    model = stormpy.build_model_from_drn(str(path))
    assert model.nr_states == sink + 1
    prop = stormpy.parse_properties('Pmax=? [G !"unsafe"]')[0]
    values = np.array(stormpy.model_checking(model, prop).get_value_vector())
    return states, outcomes, values[:sink] >= 1.0 - 1e-9


def _maps() -> dict[str, str]:
    out = {name: mover_map_text(name, "test") for name in ("paper-patrol", "paper-chaser")}
    rng = np.random.default_rng(26)
    for i, (side, patrols, chasers) in enumerate([(3, 0, 2), (4, 1, 1), (3, 2, 1), (5, 0, 1), (4, 2, 0)]):
        out[f"random-{i}-{patrols}p{chasers}c"] = random_mover_map(
            rng, side, side, n_patrols=patrols, n_chasers=chasers, wall_p=0.15, route_length=2
        )
    out["hazard-and-chaser"] = "@chaser: 7\nS.X\n...\n..G\n"
    return out


MAPS = _maps()


@pytest.mark.parametrize("name", list(MAPS))
def test_the_mover_controller_matches_storm(name, tmp_path):
    text = MAPS[name]
    ref = Reference(text)
    states, outcomes, storm = storm_values(ref, tmp_path)
    world = movers.from_map(text, check_starts=False)
    worklist, generic = world.safety_controller(), SafetyController.for_arena(world)
    xs_of = [c.cells for c in world.components]
    good = {x for x, ok in zip(states, storm) if ok}
    for s, inside in zip(states, storm):
        values = [
            x if c.mover.kind == "patrol" else int(np.flatnonzero(cells == x)[0])
            for c, cells, x in zip(world.components, xs_of, s[1:])
        ]
        p = world.product_state(s[0], values)
        expected = np.zeros(5, dtype=bool)
        if inside:
            expected = np.array([o is not None and o <= good for o in outcomes[s]])
        for ctrl in (worklist, generic):
            assert ctrl.in_domain(p, 0) == bool(inside), (name, s)
            np.testing.assert_array_equal(ctrl.allowed(p, 0), expected, err_msg=f"{name} {s}")
    world.close()
