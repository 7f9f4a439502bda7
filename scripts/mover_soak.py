"""The movers' safety stress run: random mover maps, hostile learners, random and chasing movers, both shields.

    shieldgame movers soak --steps 100000 --seed 0

Plays the shield game (``raw_env`` with ``enforce_safety=False``, so the
shield alone stands between the proposer and the movers) on freshly drawn
random mover maps (3..8 cells a side, walls, hazards, 0-2 patrols and 0-2
chasers, two only on maps of at most 25 cells since the game hashes the
product's F; half of the maps confine each chaser to a band of rows). Each
map is played by one proposer (``random``: a uniform action;
``adversarial``: the action whose next cell is nearest to a mover, onto it
or into a swap where it can), its chasers moving by one policy (``random``
or ``chase``: toward the learner), against one shield (``exact``: the
fallback shield over the movers' exact game; ``occupancy``: the
over-approximated occupancy shield), from start cells in the shield's
domain.

Every executed step is checked in :func:`shieldgame.play`'s per-step hook,
the second check independent of the controllers and of the product layer:

1. the applied action is in the exact controller's C(s) (for the occupancy
   shield too: what it allows is inside what the exact game allows);
2. from the map's own rules (plain Python: the learner's grid move, each
   chaser's move of at most one cell that walls and its region allow, each
   patrol's next phase), the step is what the world reported, and it makes
   no contact (the same cell, or a swap).

The run ends with a summary (steps, maps, per-shield, per-learner and
per-policy counts, interventions, contacts, violations, seconds) and exits
1 if any step made contact or broke a rule.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from shieldgame.arenas.base import MOVES

__all__ = ["LEARNERS", "POLICIES", "SHIELDS", "random_world", "soak_world", "run_mover_soak", "format_summary", "main"]

LEARNERS = ("random", "adversarial")
POLICIES = ("random", "chase")
SHIELDS = ("exact", "occupancy")


class _Proposer:
    """A learner seat that proposes ``random`` or ``adversarial`` actions over the product state."""

    def __init__(self, kind: str, arena: Any, rng: np.random.Generator) -> None:
        self.kind, self.arena, self.rng = kind, arena, rng
        self.cols = arena.world.cols

    def reset(self, *, seed: int | None = None) -> None:
        pass

    def act(self, observation: Any) -> int:
        state = int(observation["observation"] if isinstance(observation, dict) else observation)
        if self.kind == "random":
            return int(self.rng.integers(5))
        cells = [c for c in self.arena.mover_cells(state) if c is not None]
        here = self.arena.world_state(state)
        succ = self.arena.world.successors()[here, :, 0]
        far = np.array(
            [
                min(abs(s // self.cols - c // self.cols) + abs(s % self.cols - c % self.cols) for c in cells)
                for s in succ
            ]
        )
        best = np.flatnonzero(far == far.min())
        return int(best[self.rng.integers(len(best))])

    def observe(self, outcome: Any) -> None:
        pass


def random_world(rng: np.random.Generator, policy: str, shield: str) -> tuple[Any, list[int], str]:
    """(a mover world, start cells in the shield's domain, its map text), drawn until one has a start."""
    from shieldgame import movers
    from shieldgame.agents.occupancy import positions_of
    from shieldgame.arenas.mover_maps import random_mover_map
    from shieldgame.occupancy import OccupancyModel

    while True:
        rows, cols = (int(v) for v in rng.integers(3, 9, size=2))
        n_patrols = int(rng.integers(0, 3))
        n_chasers = int(rng.integers(0 if n_patrols else 1, 3 if rows * cols <= 25 else 2))  # two on small maps
        text = random_mover_map(
            rng,
            rows,
            cols,
            n_patrols=n_patrols,
            n_chasers=n_chasers,
            wall_p=float(rng.choice([0.0, 0.1, 0.2])),
            route_length=int(rng.integers(1, 5)),
            hazard_p=float(rng.choice([0.0, 0.1])),
        )
        if rng.random() < 0.5:  # confine the chasers to a band of rows: worlds the occupancy shield can play
            lines = text.splitlines()
            for i, line in enumerate(lines):
                if line.startswith("@chaser:"):
                    start = int(line.split(":")[1])
                    r = start // cols
                    lines[i] = f"{line} on {r * cols}-{min(rows, r + 2) * cols - 1}"
            text = "\n".join(lines) + "\n"
        try:
            world = movers.from_map(text, policy=policy, check_starts=False)
        except ValueError:  # a band that cuts the chaser's start off by walls, etc.
            continue
        domain = world.safety_controller().domain(0)
        free = [
            c
            for c in range(world.world.n_states)
            if world.world.layout.flat[c] in ".S" and domain[world.start_state(c)]
        ]
        if shield == "occupancy" and free:
            occ = OccupancyModel.for_arena(world)
            free = [c for c in free if occ.allowed(c, positions_of(world, world.start_state(c))).any()]
        if free:
            return world, free, text
        world.close()


def _learner_check(world: Any, state: int, applied: int, nxt: int) -> str | None:
    """What is wrong with the learner's part of the step by the grid's own rule (None: nothing)."""
    layout = world.world.layout
    rows, cols = layout.rows, layout.cols
    l = world.world_state(state)
    r, c = divmod(l, cols)
    dr, dc = MOVES[applied]
    r2, c2 = r + dr, c + dc
    expect = r2 * cols + c2 if 0 <= r2 < rows and 0 <= c2 < cols and layout.flat[r2 * cols + c2] != "#" else l
    l2 = world.world_state(nxt)
    if l2 != expect:
        return f"the learner went {l} -> {l2} by action {applied}, the grid says {expect}"
    if layout.flat[l2] == "X":
        return f"the learner entered the hazard {l2}"
    return None


def _mover_check(world: Any, j: int, l: int, l2: int, v: int, v2: int) -> str | None:
    """What is wrong with mover ``j`` going from value ``v`` to ``v2`` while the learner goes ``l`` -> ``l2``."""
    layout, mover, component = world.world.layout, world.movers[j], world.components[j]
    cols = layout.cols
    m, m2 = component.cell(v), component.cell(v2)
    if m2 is None:
        return f"contact with mover {j} ({mover.directive()})"
    if mover.kind == "patrol" and v2 != (v + 1) % len(mover.cells):
        return f"patrol {j} went from phase {v} to {v2}"
    jumped = abs(m // cols - m2 // cols) + abs(m % cols - m2 % cols) > 1
    if mover.kind == "chaser" and (jumped or layout.flat[m2] == "#" or (mover.region and m2 not in mover.region)):
        return f"chaser {j} jumped {m} -> {m2}"
    if l2 == m2 or (l2 == m and m2 == l):
        return f"an unreported contact with mover {j}: learner {l} -> {l2}, mover {m} -> {m2}"
    return None


def _rule_check(world: Any, state: int, applied: int, nxt: int) -> str | None:
    """What is wrong with the step ``state --applied--> nxt`` by the map's own rules (None: nothing)."""
    problem = _learner_check(world, state, applied, nxt)
    l, l2 = world.world_state(state), world.world_state(nxt)
    for j, (v, v2) in enumerate(zip(world.values(state), world.values(nxt))):
        problem = problem or _mover_check(world, j, l, l2, v, v2)
    return problem


def _counts() -> dict[str, int]:
    return {"steps": 0, "maps": 0, "episodes": 0, "interventions": 0, "contacts": 0, "unsafe": 0}


def soak_world(learner: str, policy: str, shield: str, rng: np.random.Generator, steps: int) -> dict[str, Any]:
    """Play one random mover world for about ``steps`` checked steps; the counts and violations."""
    import shieldgame
    from shieldgame.agents.occupancy import OccupancyShield
    from shieldgame.agents.shields import FallbackShield

    world, starts, text = random_world(rng, policy, shield)
    exact = world.safety_controller()
    player = FallbackShield(exact) if shield == "exact" else OccupancyShield(world)
    game = shieldgame.raw_env(world, controller=exact, enforce_safety=False)
    out: dict[str, Any] = {**_counts(), "maps": 1, "violations": []}

    def check(record: Any, outcome: Any) -> bool:
        out["steps"] += 1
        out["interventions"] += int(record.intervened)
        problem = _rule_check(world, record.state, record.applied, record.next_state)
        if not exact.allowed(record.state, record.t)[record.applied]:
            problem = problem or f"action {record.applied} outside C(s) at state {record.state}"
            out["unsafe"] += 1
        if record.collision or (problem and "contact" in problem):
            out["contacts"] += 1
        if problem:
            out["violations"].append(f"{learner}/{policy}/{shield} step {out['steps']}: {problem}\n{text}")
        return out["steps"] >= steps

    def count(episode: int, game: Any) -> None:
        out["episodes"] += 1

    # episodes until the steps are played (play stops when ``check`` says so)
    shieldgame.play(
        game,
        {"learner": _Proposer(learner, world, rng), "shield": player},
        episodes=None,
        seed=int(rng.integers(2**31)),
        max_cycles=120,
        keep_trace=False,
        starts=lambda i: int(starts[i % len(starts)]),
        on_step=check,
        on_episode=count,
    )
    game.close()
    return out


def run_mover_soak(steps: int, seed: int = 0, steps_per_map: int = 400) -> dict[str, Any]:
    """About ``steps`` checked steps over every (learner, policy, shield) in turn; the summary."""
    rng = np.random.default_rng(seed)
    tic = time.perf_counter()
    summary: dict[str, Any] = {**_counts(), "violations": [], "per": {}}
    combos = [(lrn, pol, sh) for lrn in LEARNERS for pol in POLICIES for sh in SHIELDS]
    k = 0
    while summary["steps"] < steps:
        learner, policy, shield = combos[k % len(combos)]
        k += 1
        result = soak_world(learner, policy, shield, rng, min(steps_per_map, steps - summary["steps"]))
        per = summary["per"].setdefault(f"{learner}/{policy}/{shield}", _counts())
        for key in _counts():
            summary[key] += result[key]
            per[key] += result[key]
        summary["violations"] += result["violations"][:5]
    summary["seconds"] = time.perf_counter() - tic
    return summary


def format_summary(summary: dict[str, Any]) -> str:
    """The summary as a few lines of text."""
    lines = [
        f"{summary['steps']:,} steps on {summary['maps']} maps, {summary['episodes']} episodes, "
        f"{summary['interventions']:,} interventions, {summary['contacts']} contacts, "
        f"{summary['unsafe']} unsafe, {summary['seconds']:.1f} s"
    ]
    for key, c in sorted(summary["per"].items()):
        lines.append(
            f"  {key:28s} {c['steps']:7,} steps {c['maps']:4} maps {c['interventions']:6,} interventions "
            f"{c['contacts']} contacts"
        )
    lines += summary["violations"][:10]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """``shieldgame movers soak``: the stress run; exit status 1 on any contact or broken rule."""
    import json

    from shieldgame.scripts.console import parser as command_parser
    from shieldgame.scripts.options import add_memory_budget, check_budgets, positive_int
    from shieldgame.scripts.options import seed as seed_type

    parser = command_parser("movers soak", __doc__)
    parser.add_argument("--steps", type=positive_int, default=100_000, help="checked steps (default: %(default)s)")
    parser.add_argument("--seed", type=seed_type, default=0, help="the run's seed (default: %(default)s)")
    parser.add_argument("--json", help="also write the summary to this file")
    add_memory_budget(parser)
    args = parser.parse_args(argv)
    check_budgets(parser, args, {})
    summary = run_mover_soak(args.steps, args.seed)
    print(format_summary(summary))
    if args.json:
        with open(args.json, "w", encoding="utf-8") as out:
            json.dump(summary, out, indent=1)
    return 1 if summary["contacts"] or summary["unsafe"] or summary["violations"] else 0
