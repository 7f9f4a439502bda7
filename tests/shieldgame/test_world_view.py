"""The world view lifts a world learner's table and model once and keeps them in step with every change.

The oracle is a plain-Python lift (each product state's row of the learner's
table; each (p, a)'s product successor with the recorded world state) and a
Dyna-Q over the product's states handed those arrays before each decision:
a predictive shield over the world view must decide as it does, step for
step, while the learner learns and while its arrays are written, replaced
or filled with NaN between decisions.
"""

from __future__ import annotations

import numpy as np

from shieldgame import SafetyController, arenas
from shieldgame.agents import DynaQ, PredictiveConfig, PredictiveShield
from shieldgame.product import Product
from shieldgame.protocol import Outcome


def _oracle_model(product: Product, inner: DynaQ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    succ = product.successors()
    nxt = np.full((product.n_states, product.n_actions), -1, dtype=np.int64)
    for p in range(product.n_states):
        s = product.world_state(p)
        for a in range(product.n_actions):
            recorded = int(inner.model.next_state[s, a])
            for p2 in succ[p, a]:
                if recorded >= 0 and p2 >= 0 and product.world_state(int(p2)) == recorded:
                    nxt[p, a] = p2
                    break
    world_of = product.world_of
    return nxt, inner.model.reward[world_of].copy(), inner.model.terminal[world_of].copy()


def _mutate(rng: np.random.Generator, inner: DynaQ, product: Product, learner) -> bool:
    """One change of the learner's: an outcome learned, or a write, NaN or new array between decisions.

    Returns whether the model may have changed.
    """
    kind = rng.integers(6)
    s, a = int(rng.integers(inner.n_states)), int(rng.integers(inner.n_actions))
    if kind <= 1:
        p = int(rng.integers(product.n_states))
        succ = product.successors()[p, a]
        p2 = int(succ[succ >= 0][0]) if (succ >= 0).any() else p
        learner.observe(Outcome(p, a, a, float(rng.normal()), p2, bool(rng.random() < 0.1), False, 0))
        return True
    if kind == 2:
        inner.q[s, a] = rng.choice([rng.normal(), np.nan, -0.0, inner.q[s, a]])
    elif kind == 3:
        inner.q = np.ascontiguousarray(inner.q + rng.normal(size=inner.q.shape))  # a new table object
    if kind < 4:
        return False
    if kind == 4:
        inner.model.next_state[s, a] = rng.integers(-1, inner.n_states)
        inner.model.reward[s, a] = rng.choice([rng.normal(), np.nan])
    else:
        inner.model.terminal[s, a] = not inner.model.terminal[s, a]
    return True


def test_the_world_views_decisions_equal_a_product_learners_given_the_lift_each_time() -> None:
    for name, ltl in (("paper-obstacle", "G !hazard"), ("paper-gate", "G (!hazard & !(start & Y start))")):
        world = arenas.make(name, phase="test")
        product = Product(world, ltl)
        controller = SafetyController.for_arena(product)
        inner = DynaQ(world.n_states, world.n_actions, seed=0)
        inner.q[:] = np.random.default_rng(1).normal(size=inner.q.shape)
        learner = product.world_learner(inner)
        own = DynaQ(product.n_states, product.n_actions, seed=0)
        own.training = False  # the world learner trains: observe changes its table too
        config = PredictiveConfig(horizon=2, seed=3, planning_steps=50)
        over, direct = PredictiveShield(controller, learner, config), PredictiveShield(controller, own, config)
        rng = np.random.default_rng(2)
        domain = np.flatnonzero(controller.domain(0))
        verified = planned = 0
        model = _oracle_model(product, inner)
        for _ in range(100):
            if _mutate(rng, inner, product, learner):
                model = _oracle_model(product, inner)
            own.q[:] = inner.q[product.world_of]
            own.model.next_state[:], own.model.reward[:], own.model.terminal[:] = model
            np.testing.assert_array_equal(learner.q_table, own.q)
            for mine, oracle in zip(learner.model, model):
                np.testing.assert_array_equal(mine, oracle)
            p, a = int(rng.choice(domain)), int(rng.integers(product.n_actions))
            t = int(rng.integers(6))
            (applied, diag), (expected, oracle_diag) = over.decide(p, a, t), direct.decide(p, a, t)
            assert applied == expected and diag["planned"] == oracle_diag["planned"]
            planned += bool(diag["planned"])
            verified += not diag["planned"]
        assert verified > 20 and planned > 10  # both kinds of decision were compared


def test_the_lifted_arrays_stay_the_same_objects_and_follow_a_resized_table() -> None:
    world = arenas.make("paper-obstacle", phase="test")
    product = Product(world, "G !hazard")
    inner = DynaQ(world.n_states, world.n_actions, seed=0)
    learner = product.world_learner(inner)
    q, model = learner.q_table, learner.model
    succ = np.asarray(world.successors()).reshape(world.n_states, world.n_actions, -1)[:, 1, 0]
    s = int(np.flatnonzero(succ >= 0)[0])
    inner.q[s, 1] = 7.0
    inner.model.next_state[s, 1] = succ[s]
    assert learner.q_table is q and learner.model is model  # refilled in place
    assert (q[product.world_of == s, 1] == 7.0).all() and (q[product.world_of != s] == 0.0).all()
    assert (model.next_state[product.world_of == s, 1] >= 0).all()
    inner.q = np.zeros((world.n_states, 2))  # another shape: another lifted table, never a stale one
    assert learner.q_table.shape == (product.n_states, 2) and not learner.q_table.any()
