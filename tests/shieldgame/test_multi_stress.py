"""Stress: random maps, random and adversarial proposers, both structures, 100,000 joint steps, zero collisions.

Every answer comes from a shield seat's own mask (the fallback shield, or a
random pick among the safe answers), every proposal from a proposer that
ignores safety (uniform, or adversarial: it proposes an action that would
collide whenever one exists). The game's own checks raise on any collision
while safety is enforced; the test also checks every step record.
"""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from shieldgame.agents.multi_shields import JointFallbackShield
from shieldgame.arenas.multi import random_multi_map
from shieldgame.joint_controller import controller_for
from shieldgame.multi_game import raw_multi_env
from shieldgame.seats import DEPARTED

TOTAL_JOINT_STEPS = 100_000
EXAMPLES = 50
STEPS_PER_EXAMPLE = TOTAL_JOINT_STEPS // EXAMPLES


def _colliding_actions(world, joint, t):
    """Per learner, the actions that would make it collide alone (hazard) or meet a standing learner."""
    moves = world.kernel_args()[0]
    hazards = world.hazards(t + 1)
    occupied = {c for c in joint if c != DEPARTED}
    bad = []
    for c in joint:
        if c == DEPARTED:
            bad.append([])
            continue
        bad.append(
            [
                a
                for a in range(world.n_actions)
                if hazards[moves[c, a]] or (moves[c, a] != c and moves[c, a] in occupied)
            ]
        )
    return bad


def _run(seed: int, structure: str, k: int, proposer: str, answerer: str) -> int:
    rng = np.random.default_rng(seed)
    world = random_multi_map(5, 5, k, seed, hazard_density=0.15, wall_density=0.1, gates=seed % 2, max_steps=60)
    controller = controller_for(world, structure)
    game = raw_multi_env(world, controller=controller)
    shields = [JointFallbackShield(controller, i) for i in range(k)]
    game.reset(seed=seed)
    steps = 0
    bad = None
    while steps < STEPS_PER_EXAMPLE:
        if not game.agents:
            game.reset(seed=int(rng.integers(2**31)))
            continue
        agent = game.agent_selection
        if game.terminations[agent] or game.truncations[agent]:
            game.step(None)
            continue
        obs = game.observe(agent)
        i = game._index[agent]
        if agent.startswith("learner"):
            if bad is None:
                bad = _colliding_actions(world, game.joint, game.t)
            if proposer == "adversarial" and bad[i]:
                action = int(rng.choice(bad[i]))
            else:
                action = int(rng.integers(world.n_actions))
        elif answerer == "fallback":
            action = shields[i].act(obs)
        else:
            action = int(rng.choice(np.flatnonzero(obs["action_mask"])))
        cycles = game.cycles
        game.step(action)
        if game.cycles != cycles:
            step = game.last_step
            assert not any(step["collisions"]) and step["verified_safe"], step
            steps += 1
            bad = None
    return steps


def test_no_collision_in_100000_joint_steps():
    done: list[int] = []

    @settings(max_examples=EXAMPLES)
    @given(
        seed=st.integers(0, 2**20),
        structure=st.sampled_from(["centralized", "factored"]),
        k=st.integers(2, 3),
        proposer=st.sampled_from(["random", "adversarial"]),
        answerer=st.sampled_from(["fallback", "random-masked"]),
    )
    def run(seed, structure, k, proposer, answerer):
        done.append(_run(seed, structure, k, proposer, answerer))

    run()
    assert sum(done) >= TOTAL_JOINT_STEPS, f"only {sum(done)} joint steps were played"
