"""The reference for the training section: a straightforward dict-based Dyna-Q in pure Python."""

from __future__ import annotations

import random
from typing import Any

from shieldgame.agents import DynaQConfig


def python_dyna_q(dynamics: Any, config: DynaQConfig, seed: int) -> tuple[dict, int, int]:
    """Tabular Dyna-Q as a textbook would write it: dicts for Q and the model, ``random`` for choices.

    Same algorithm and episode rules as the compiled trainer (different random
    stream, so not the same numbers). Returns (Q, env steps, updates).
    """
    rng = random.Random(seed)
    nxt = dynamics.next_state.tolist()
    hazards = dynamics.hazard_schedule.tolist()
    goal = dynamics.goal.tolist()
    starts = dynamics.start_cells.tolist()
    last_row = len(hazards) - 1
    n_actions = len(nxt[0])
    actions = list(range(n_actions))
    q: dict[tuple[int, int], float] = {}
    model: dict[tuple[int, int], tuple[float, int, bool]] = {}
    seen: list[tuple[int, int]] = []
    alpha, gamma, eps = config.alpha, config.gamma, config.epsilon
    max_steps = min(config.max_steps, dynamics.max_steps)
    env_steps = updates = 0

    def update(s: int, a: int, r: float, s2: int, done: bool) -> None:
        target = r if done else r + gamma * max(q.get((s2, b), 0.0) for b in actions)
        old = q.get((s, a), 0.0)
        q[(s, a)] = old + alpha * (target - old)

    for _ in range(config.episodes):
        s = rng.choice(starts)
        for t in range(max_steps):
            if rng.random() < eps:
                a = rng.randrange(n_actions)
            else:
                values = [q.get((s, b), 0.0) for b in actions]
                a = values.index(max(values))
            s2 = nxt[s][a]
            r = dynamics.step_reward
            if hazards[min(t + 1, last_row)][s2]:
                r, done = r + dynamics.collision_reward, True
            elif goal[s2]:
                r, done = r + dynamics.goal_reward, True
            else:
                done = False
            update(s, a, r, s2, done)
            if (s, a) not in model:
                seen.append((s, a))
            model[(s, a)] = (r, s2, done)
            for _ in range(config.planning_steps):
                ps, pa = rng.choice(seen)
                pr, ps2, pdone = model[(ps, pa)]
                update(ps, pa, pr, ps2, pdone)
            updates += 1 + config.planning_steps
            env_steps += 1
            s = s2
            if done:
                break
    return q, env_steps, updates
