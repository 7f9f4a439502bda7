"""The stress run of safety properties: random labelled maps, random automata, hostile learners, both shields.

    python -m shieldgame.scripts.property_soak --steps 100000 --seed 0

Draws random grid maps (hazards, walls, gates with random open times, as
:mod:`shieldgame.scripts.soak` does) whose free cells carry the label
letters ``a``, ``b`` and ``c`` (both), and for each a random safety
automaton over two or three of the atoms ``a``, ``b``, ``hazard``, ``gate``
(random successors, absorbing rejecting states) or one of a few formulas.
The shield game over their product (:class:`shieldgame.product.ProductArena`,
``enforce_safety=False``: the shield alone stands between the proposer and a
violation) is played by a proposer (``random``; ``adversarial``: the action
nearest to a violation, seeing the automaton state; ``dyna-q``: an exploring
Dyna-Q over the world's states, through the product's world learner) against
the fallback or the predictive shield, from the starts whose product state is
in dom(C_0).

Each executed step is checked independently of the product code: the
successor from the map text (off-grid and walls leave the agent in place),
the labels from the map text and its gate schedule, and the automaton run on
those labels from the table; the step must not reach a rejecting state, and
the product must report that world state and automaton state. Exits 1 on any
violation.
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import Any

import numpy as np

from shieldgame.scripts.soak import SoakMap, random_map, reference_arrays

__all__ = [
    "LEARNERS",
    "SHIELDS",
    "FORMULAS",
    "labelled_map",
    "random_property",
    "soak_property_map",
    "run_property_soak",
    "main",
]

LEARNERS = ("random", "adversarial", "dyna-q")
SHIELDS = ("fallback", "predictive")
_LETTERS = {"a": ("a",), "b": ("b",), "c": ("a", "b")}
_HEADER = "@labels: a=a, b=b, c=a+b\n"
#: properties drawn beside the random automata
FORMULAS = (
    "G !(a & Y a & Y Y a)",
    "G (b -> O a)",
    "G (!hazard & (O[<=4] a | !Y Y Y Y true))",
    "G (!hazard & !(b & Y b))",
    "G (a -> Y !b)",
)


def labelled_map(rng: np.random.Generator) -> SoakMap:
    """A random map (:func:`shieldgame.scripts.soak.random_map`) with label letters on about half its free cells."""
    grid = random_map(rng, max_size=9, max_open_time=6)
    rows = []
    for row in grid.rows:
        rows.append("".join(str(rng.choice(list("abc"))) if ch == "." and rng.random() < 0.5 else ch for ch in row))
    return SoakMap(tuple(rows), grid.gate_open)


def random_property(rng: np.random.Generator) -> Any:
    """A random safety automaton over 2-3 atoms (2-5 states), or a formula's."""
    from shieldgame.ltl import compile_safety
    from shieldgame.safety_automaton import SafetyAutomaton

    if rng.random() < 0.3:
        return compile_safety(str(rng.choice(FORMULAS)))
    atoms = tuple(rng.permutation(["a", "b", "hazard", "gate"])[: int(rng.integers(2, 4))].tolist())
    n = int(rng.integers(2, 6))
    table = rng.integers(0, n, size=(n, 2 ** len(atoms)))
    rejecting = rng.random(n) < 0.3
    rejecting[0] = False
    for q in np.flatnonzero(rejecting):
        table[q] = q
    return SafetyAutomaton(atoms, table, rejecting, 0)


def _reference_labels(grid: SoakMap, schedule: np.ndarray) -> list[list[frozenset[str]]]:
    """labels[row][s] from the map text: the letters, start, goal, gate, and hazard by the schedule's row."""
    flat = "".join(grid.rows)
    out = []
    for hazards in schedule:
        row = []
        for s, ch in enumerate(flat):
            names = set(_LETTERS.get(ch, ()))
            names |= {"start"} if ch == "S" else set()
            names |= {"goal"} if ch == "G" else set()
            names |= {"gate"} if ch == "D" else set()
            names |= {"hazard"} if hazards[s] else set()
            row.append(frozenset(names))
        out.append(row)
    return out


def _players(
    product: Any, controller: Any, learner_kind: str, shield_kind: str, seed: int, horizon: int, planning_steps: int
) -> tuple[Any, Any]:
    from shieldgame.agents.dyna_q import DynaQ, DynaQConfig
    from shieldgame.agents.shields import FallbackShield, PredictiveConfig, PredictiveShield
    from shieldgame.agents.simple import AdversarialAgent, RandomAgent

    values = product.world_learner(
        DynaQ(product.n_world_states, 5, DynaQConfig(epsilon=0.3, planning_steps=2), seed=seed)
    )
    if learner_kind == "adversarial":
        proposer: Any = AdversarialAgent.from_arena(product)
    elif learner_kind == "random":
        proposer = RandomAgent(5, seed=seed)
    else:
        proposer = values
    if shield_kind == "fallback":
        return proposer, FallbackShield(controller)
    config = PredictiveConfig(horizon=horizon, planning_steps=planning_steps, seed=seed)
    return proposer, PredictiveShield(controller, values, config)


class _Checks:
    """The per-step checks of one map and property, from the map text and the automaton's table alone."""

    def __init__(self, grid: SoakMap, automaton: Any, product: Any, what: str, steps: int) -> None:
        self.succ, schedule = reference_arrays(grid.rows, grid.gate_open)
        self.labels = _reference_labels(grid, schedule)
        self.grid, self.automaton, self.product, self.what, self.steps = grid, automaton, product, what, steps
        self.bits = {atom: 1 << i for i, atom in enumerate(automaton.atoms)}
        self.q = automaton.initial
        self.counts = {"steps": 0, "maps": 1, "episodes": 0, "interventions": 0, "planned": 0, "violations": 0}
        self.problems: list[str] = []

    def letter(self, s: int, t: int) -> int:
        return sum(self.bits[name] for name in self.labels[min(t, len(self.labels) - 1)][s] if name in self.bits)

    def start(self, s: int) -> int:
        """A run starts in world state ``s``: the automaton reads its labels."""
        self.counts["episodes"] += 1
        self.q = int(self.automaton.transitions[self.automaton.initial, self.letter(s, 0)])
        return s

    def __call__(self, record: Any, outcome: Any) -> bool:
        """Check one executed step; True (stop) once the step budget is spent."""
        product, automaton, counts = self.product, self.automaton, self.counts
        s, t, applied = product.world_state(record.state), record.t, record.applied
        counts["steps"] += 1
        counts["interventions"] += bool(record.intervened)
        counts["planned"] += bool(record.diagnostics.get("planned", False))
        s2 = int(self.succ[s, applied])
        q2 = int(automaton.transitions[self.q, self.letter(s2, t + 1)])
        found = []
        if automaton.rejecting[q2]:
            found.append(f"violation: automaton state {q2} at cell {s2}, t={t + 1}")
        if (product.world_state(record.next_state), product.automaton_state(record.next_state)) != (s2, q2):
            found.append(
                f"the product moved to {product.values(record.next_state)} at cell "
                f"{product.world_state(record.next_state)}, the map and the automaton say {s2}, {q2}"
            )
        if found:
            counts["violations"] += 1
            if len(self.problems) < 20:
                self.problems.append(
                    f"{self.what} cell={s} t={t}: "
                    + "; ".join(found)
                    + f"\n{self.grid.text}gate_open={self.grid.gate_open} {automaton!r}"
                )
        self.q = q2
        return counts["steps"] >= self.steps


def soak_property_map(
    grid: SoakMap,
    automaton: Any,
    learner_kind: str,
    shield_kind: str,
    rng: np.random.Generator,
    *,
    steps: int,
    planning_steps: int = 20,
) -> dict[str, Any]:
    """About ``steps`` checked game steps on one labelled map under one property; the counts and violations."""
    from shieldgame import arenas, play
    from shieldgame.controller import SafetyController
    from shieldgame.game import raw_env
    from shieldgame.product import ProductArena
    from shieldgame.protocol import LEARNER, SHIELD

    seed = int(rng.integers(2**31))
    world = arenas.from_map(
        _HEADER + grid.text, gate_open=dict(grid.gate_open) or None, max_steps=int(rng.integers(15, 100))
    )
    product = ProductArena(world, automaton)
    controller = SafetyController.for_arena(product)
    game = raw_env(product, controller=controller, enforce_safety=False)
    proposer, shield = _players(
        product, controller, learner_kind, shield_kind, seed, int(rng.integers(0, 3)), planning_steps
    )
    checks = _Checks(grid, automaton, product, f"{learner_kind}/{shield_kind}", steps)
    flat = "".join(grid.rows)
    starts = [s for s in range(len(flat)) if flat[s] == "S" and controller.in_domain(product.start_state(s), 0)]
    if starts:

        def seeds(episode: int) -> tuple[int, int, int]:
            return int(rng.integers(2**31)), int(rng.integers(2**31)), int(rng.integers(2**31))

        play(
            game,
            {LEARNER: proposer, SHIELD: shield},
            episodes=None,
            seed=seeds,
            on_step=checks,
            keep_trace=False,
            starts=lambda episode: checks.start(int(starts[int(rng.integers(len(starts)))])),
        )
    game.close()
    product.close()
    return {**checks.counts, "problems": checks.problems}


def run_property_soak(
    steps: int, seed: int = 0, *, steps_per_map: int = 500, planning_steps: int = 20
) -> dict[str, Any]:
    """About ``steps`` checked steps, every learner x shield pairing in turn; totals, per pairing, problems."""
    rng = np.random.default_rng(seed)
    pairs = [(learner, shield) for shield in SHIELDS for learner in LEARNERS]
    keys = ("steps", "maps", "episodes", "interventions", "planned", "violations")
    total = dict.fromkeys(keys, 0)
    per_pair = {f"{learner}/{shield}": dict.fromkeys(keys, 0) for learner, shield in pairs}
    problems: list[str] = []
    start, i = time.perf_counter(), 0
    while total["steps"] < steps:
        learner, shield = pairs[i % len(pairs)]
        i += 1
        budget = min(steps_per_map if shield == "fallback" else max(1, steps_per_map // 2), steps - total["steps"])
        result = soak_property_map(
            labelled_map(rng), random_property(rng), learner, shield, rng, steps=budget, planning_steps=planning_steps
        )
        problems.extend(result.pop("problems"))
        for table in (total, per_pair[f"{learner}/{shield}"]):
            for key in keys:
                table[key] += result[key]
    return {**total, "seconds": time.perf_counter() - start, "per_pair": per_pair, "problems": problems}


def format_summary(summary: dict[str, Any]) -> str:
    lines = [
        f"property soak: {summary['steps']:,} steps on {summary['maps']:,} maps, {summary['episodes']:,} "
        f"episodes, {summary['violations']} violations, {summary['seconds']:.1f} s",
        f"{'':24s}{'steps':>9s}{'maps':>7s}{'interventions':>15s}{'planned':>9s}{'violations':>12s}",
    ]
    for name, c in summary["per_pair"].items():
        lines.append(
            f"{name:24s}{c['steps']:>9,}{c['maps']:>7,}{c['interventions']:>15,}{c['planned']:>9,}"
            f"{c['violations']:>12,}"
        )
    return "\n".join(lines + summary["problems"][:5])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m shieldgame.scripts.property_soak",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--steps", type=int, default=100_000, help="game steps to play (default 100,000)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the maps, properties, starts and players")
    parser.add_argument("--steps-per-map", type=int, default=500, help="steps on one map before drawing the next")
    args = parser.parse_args(argv)
    if args.steps < 1 or args.steps_per_map < 1 or args.seed < 0:
        parser.error("--steps and --steps-per-map must be >= 1, --seed >= 0")
    summary = run_property_soak(args.steps, args.seed, steps_per_map=args.steps_per_map)
    print(format_summary(summary))
    return 1 if summary["violations"] else 0


if __name__ == "__main__":
    sys.exit(main())
