"""The worlds and learners measured: open, gated and multi-learner grids, slippery lakes, Dyna-Q learners."""

from __future__ import annotations

from typing import Any

import numpy as np

from shieldgame import arenas
from shieldgame.agents import DynaQ
from shieldgame.arenas.multi import random_multi_map

GRID_SIDES = (8, 16, 32, 64, 128, 256)
SYNTHESIS_SIDES = (8, 16, 32, 64, 128, 256, 512)
HAZARD_FRACTION = 0.10
GATE_FRACTION = 0.01
GATE_OPEN = 3
#: When the gates of the gated-world maps open.
GATED_OPEN = 100


def open_grid_text(side: int, seed: int = 0) -> str:
    """An open ``side`` x ``side`` grid map: ~10% hazards, ~1% gates closed for t < 3, S top-left, G bottom-right."""
    rng = np.random.default_rng(seed)
    u = rng.random((side, side))
    grid = np.full((side, side), ".", dtype="<U1")
    grid[u < HAZARD_FRACTION] = "X"
    grid[(u >= HAZARD_FRACTION) & (u < HAZARD_FRACTION + GATE_FRACTION)] = "D"
    if not (grid == "D").any():  # small grids: one gate, so that every grid has a time-varying S_t
        grid[side // 2, side // 2] = "D"
    grid[0, 0], grid[-1, -1] = "S", "G"
    return f"@gate_open: {GATE_OPEN}\n" + "\n".join("".join(row) for row in grid)


def open_grid(side: int, seed: int = 0) -> Any:
    """The arena of :func:`open_grid_text`, named ``grid-<side>``."""
    return arenas.from_map(open_grid_text(side, seed), name=f"grid-{side}")


def gated_grid_text(side: int, gate_open: int = GATED_OPEN, seed: int = 0) -> str:
    """A ``side`` x ``side`` map, built in code: ~10% hazards, ~1% gates (at least one) closed for t < ``gate_open``."""
    return open_grid_text(side, seed).replace(f"@gate_open: {GATE_OPEN}", f"@gate_open: {int(gate_open)}", 1)


def multi_world(side: int, k: int, seed: int = 0) -> Any:
    """A random side x side map with k start/goal pairs, a tenth of its cells hazards, one gate opening at t = 3."""
    return random_multi_map(side, side, k, seed, hazard_density=0.1, wall_density=0.05, gates=1, gate_open=3)


def slippery_lake(side: int, hole_fraction: float = 0.1, seed: int = 0) -> Any:
    """A side x side slippery FrozenLake (gymnasium's own P) with holes at random cells: 3 successors per move."""
    from shieldgame.arenas.toy_text import ToyTextArena

    rng = np.random.default_rng(seed)
    cells = np.where(rng.random((side, side)) < hole_fraction, "H", "F")
    cells[0, 0], cells[-1, -1] = "S", "G"
    return ToyTextArena("FrozenLake-v1", desc=["".join(row) for row in cells], is_slippery=True)


def synthetic_learner(arena: Any, seed: int = 0) -> Any:
    """A Dyna-Q learner sized for ``arena`` with seeded random Q and every pair in its model.

    Training a learner on a 256 x 256 grid is not what this benchmark is
    about; a model that knows every pair is the largest planning window the
    world can give, and random values make the verified-safe check fail often
    enough to time planning decisions.
    """
    dyn = arena.tabular_dynamics()
    learner = DynaQ.for_arena(arena, seed=seed)
    learner.q[:] = np.random.default_rng(seed).normal(size=learner.q.shape)
    model = learner.model
    nxt = np.asarray(dyn.next_state, dtype=np.int64)
    hazard = dyn.hazard_schedule[0][nxt]
    goal = dyn.goal[nxt]
    model.next_state[:] = nxt
    model.reward[:] = (
        dyn.step_reward + np.where(hazard, dyn.collision_reward, 0.0) + np.where(goal, dyn.goal_reward, 0.0)
    )
    model.terminal[:] = hazard | goal
    learner.training = False
    return learner


def trained_learner(name: str) -> Any:
    """Dyna-Q trained in the paper arena's training phase (Table I defaults, seed 0), deployed greedily."""
    train = arenas.make(name, phase="train")
    learner = DynaQ.for_arena(train, seed=0)
    learner.train(train, seed=0)
    learner.training = False
    return learner


def decision_cases(controller: Any, count: int, seed: int, t: int = 0) -> list[tuple[int, int]]:
    """``count`` (state, proposal) pairs: states drawn from dom(C_t), proposals uniform."""
    rng = np.random.default_rng(seed)
    dom = np.flatnonzero(controller.domain(t))
    states = rng.choice(dom, size=count)
    proposals = rng.integers(controller.n_actions, size=count)
    return [(int(s), int(a)) for s, a in zip(states, proposals)]


def split_cases(shield: Any, cases: list[tuple[int, int]], t: int, each: int) -> tuple[list, list]:
    """Up to ``each`` cases whose proposal fails the N-step check (planning) and ``each`` that pass it.

    ``verified_safe`` is deterministic and draws nothing, so asking it first
    changes none of the decisions timed afterwards.
    """
    plan, safe = [], []
    for case in cases:
        (safe if shield.verified_safe(*case, t) else plan).append(case)
    return plan[:each], safe[:each]
