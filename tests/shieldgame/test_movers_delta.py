"""The δ-shields on a mover world whose chasers move at random: the values against a brute force and Storm, and the
promises (the δ-controller's per decision, the risk budget's per episode) checked by simulation, binomial intervals.

Two chasers roaming a 3x3 grid catch the learner with positive probability
from its start (the exact game refuses it), so the values lie strictly
between 0 and 1. The brute force is written from the map's rules in plain
Python (tests/helpers/mover_reference.py: the learner's and the chasers'
moves, contact as the same cell or a swap), with each chaser moving
uniformly over its distinct next cells, as ``policy="random"`` says.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from shieldgame import movers
from shieldgame.metrics import clopper_pearson
from shieldgame.probabilistic import ProbabilisticController
from shieldgame.risk_budget import RiskBudgetController
from tests.helpers.mover_reference import Reference
from tests.helpers.strategies import MOVES

MAP = "@chaser: 2\n@chaser: 6\nS..\n...\n..G\n"
H = 8


def _distribution(ref: Reference, state: tuple[int, ...], action: int) -> tuple[dict[tuple[int, ...], float], float]:
    """({next state: probability} without contact, the probability of contact) from the rules."""
    l, xs = state[0], state[1:]
    if ref.flat[l] == "G":
        return {state: 1.0}, 0.0
    l2 = ref.step(l, MOVES[action])
    nexts = [sorted(ref.mover_next(i, x)) for i, x in enumerate(xs)]
    p = 1.0 / float(np.prod([len(n) for n in nexts]))
    out: dict[tuple[int, ...], float] = {}
    contact = 0.0
    for xs2 in itertools.product(*nexts):
        if any(l2 == m2 or (l2 == m and m2 == l) for m, m2 in zip(xs, xs2)):
            contact += p
        else:
            out[(l2, *xs2)] = out.get((l2, *xs2), 0.0) + p
    return out, contact


def brute_force(ref: Reference, horizon: int) -> list[dict[tuple[int, ...], np.ndarray]]:
    """Q_h(s, a) for h = 0 .. horizon: the largest probability of no contact in the next h steps, the first a."""
    states = [s for s in ref.states() if all(ref.mover_cell(i, x) != s[0] for i, x in enumerate(s[1:]))]
    table = {s: [_distribution(ref, s, a) for a in range(len(MOVES))] for s in states}
    value = {s: 1.0 for s in states}
    out = [{s: np.ones(len(MOVES)) for s in states}]
    for _ in range(horizon):
        q = {s: np.array([sum(p * value[s2] for s2, p in d.items()) for d, _ in table[s]]) for s in states}
        value = {s: 1.0 if ref.flat[s[0]] == "G" else float(q[s].max()) for s in states}
        out.append(q)
    return out


@pytest.fixture(scope="module")
def world():
    w = movers.from_map(MAP, policy="random", check_starts=False)
    yield w
    w.close()


@pytest.fixture(scope="module")
def controller(world):
    return ProbabilisticController.for_arena(world, delta=0.9, horizon=H)


@pytest.fixture(scope="module")
def oracle():
    return brute_force(Reference(MAP), H)


def _index(world, state: tuple[int, ...]) -> int:
    values = [int(np.flatnonzero(c.cells == x)[0]) for c, x in zip(world.components, state[1:])]
    return world.product_state(state[0], values)


def test_the_delta_values_are_the_brute_force_values(world, controller, oracle) -> None:
    assert not world.safety_controller().in_domain(world.start_state(0), 0)  # the exact game refuses the start
    compared = 0
    for state, q in oracle[H].items():
        if Reference(MAP).flat[state[0]] == "G":
            continue
        np.testing.assert_allclose(controller.values[0][_index(world, state)], q, atol=1e-9, err_msg=str(state))
        compared += 1
    start = controller.values[0][world.start_state(0)]
    assert compared > 300 and 0.5 < start.max() < 1.0


def test_one_value_against_storm(world, controller, oracle, tmp_path) -> None:
    """Storm's Pmin=? [F<=H "unsafe"] of the start, on the MDP written from the brute force's distributions."""
    stormpy = pytest.importorskip("stormpy")
    ref = Reference(MAP)
    states = list(oracle[0])
    index = {s: i for i, s in enumerate(states)}
    sink = len(states)
    body = []
    for s in states:
        body.append(f"state {index[s]}")
        for a in range(len(MOVES)):
            nxt, contact = _distribution(ref, s, a)
            body.append(f"\taction {a}")
            body += [f"\t\t{index[s2]} : {p!r}" for s2, p in nxt.items()]
            body += [f"\t\t{sink} : {contact!r}"] if contact > 0 else []
    body += [f"state {sink} unsafe", "\taction 0", f"\t\t{sink} : 1"]
    start = ref.start(0)
    body[body.index(f"state {index[start]}")] += " init"
    head = ["@type: MDP", "@parameters", "", "@reward_models", "", "@nr_states", str(sink + 1)]
    head += ["@nr_choices", str(len(states) * len(MOVES) + 1), "@model"]
    path = tmp_path / "chasers.drn"
    path.write_text("\n".join(head + body) + "\n")
    model = stormpy.build_model_from_drn(str(path))
    prop = stormpy.parse_properties(f'Pmin=? [F<={H} "unsafe"]')[0]
    result = stormpy.model_checking(model, prop)
    storm = 1.0 - result.get_value_vector()[model.initial_states[0]]
    assert abs(controller.values[0][world.start_state(0)].max() - storm) < 1e-6
    assert 0.5 < storm < 1.0


def test_the_delta_promise_holds_by_simulation(world, controller, oracle) -> None:
    """From the start, the allowed action of the largest value, then the brute force's safest continuation:
    the world's own random chasers keep the learner clear for H steps as often as the value says."""
    start = world.start_state(0)
    first = int(np.argmax(controller.values[0][start]))
    assert controller.allowed(start, 0)[first]
    back = {_index(world, s): s for s in oracle[0]}
    runs, clear = 200, 0
    for k in range(runs):
        state, info = world.reset(seed=k, options={"start": 0})
        ok = True
        for step in range(H):
            action = first if step == 0 else int(np.argmax(oracle[H - step][back[state]]))
            state, _, terminated, _, info = world.step(action)
            if info["collision"]:
                ok = False
                break
            if terminated:
                break
        clear += ok
    lo, hi = clopper_pearson(clear, runs, 0.999)
    value = float(controller.values[0][start, first])
    assert lo <= value <= hi, f"simulated {clear}/{runs} clear, value {value:.4f}"


@pytest.mark.parametrize("hostile", [False, True])
def test_the_risk_budget_holds_by_simulation_whatever_the_learner_proposes(world, hostile: bool) -> None:
    """P(contact within H steps) <= p from the start behind the budget; without it the hostile proposer exceeds p."""
    p = 0.3
    budget = RiskBudgetController.for_arena(world, p, horizon=H)
    start = world.start_state(0)
    assert budget.least_risk(start) < p
    rng = np.random.default_rng(25)
    cols = world._base.cols

    def propose(state: int) -> int:
        if not hostile:
            return int(rng.integers(5))
        here, target = divmod(world.world_state(state), cols), divmod(world.mover_cells(state)[0], cols)
        return 1 if target[0] > here[0] else 0 if target[0] < here[0] else 3 if target[1] > here[1] else 2

    def contact_rate(shielded: bool, runs: int) -> tuple[int, int]:
        hits = 0
        for k in range(runs):
            state, info = world.reset(seed=10_000 + k, options={"start": 0})
            memory = budget.initial_memory(state, 0)
            for t in range(H):
                proposed = propose(state)
                applied = budget.a_safe(state, proposed, t, memory) if shielded else proposed
                nxt, _, terminated, _, info = world.step(applied)
                memory = budget.advance(memory, state, applied, nxt, t) if shielded else memory
                state = nxt
                if info["collision"] or terminated:
                    break
            hits += bool(info["collision"])
        return hits, runs

    lo, _ = clopper_pearson(*contact_rate(True, 200), 0.999)
    assert lo <= p
    if hostile:
        lo_unshielded, _ = clopper_pearson(*contact_rate(False, 100), 0.999)
        assert lo_unshielded > p  # the check can fail: unshielded, the hostile proposer is caught more often
