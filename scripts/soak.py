"""The long safety stress run: random maps, random gate schedules, hostile learners, every shield.

    shieldgame soak --steps 1000000 --seed 0
    python scripts/soak.py --steps 200000 --seed 3 --json soak.json

Plays the shield game (``raw_env`` with ``enforce_safety=False``, so the
shield alone stands between the proposer and the hazards) on freshly drawn
random grid maps with gates that open at random times. Each map is played by
one proposer (``random``: a uniform enabled action; ``adversarial``: always the
most dangerous enabled action; ``dyna-q``: an exploring Dyna-Q learner that
learns from the applied actions) against one shield (``fallback`` or
``predictive`` with a small K), from random start cells in dom(C_0).

The episodes are :func:`shieldgame.play`'s; every executed step is checked
in its per-step hook, two ways, the second independent of the controller and
of the arena code:

1. the applied action is in C_t(s) (the controller's verdict);
2. the successor computed from the map text itself (plain Python, off-grid and
   walls leave the agent in place) is not a hazard at the arrival time, by the
   map's own hazard schedule (``X`` cells, gates closed while ``t < open``),
   and it is the state the arena reported.

With ``--lying-models`` the predictive shield plans with a learner that lies:
its sample model claims hazards are safe, or that every move leads into a
hazard "goal", or successors F says are impossible with NaN/inf/huge rewards,
or knows nothing, and its Q-values are NaN, hostile or huge (the four lies x
three Q-tables in turn). The applied action must still be in C_t(s).

The run ends with a summary (steps, maps, per-shield and per-learner counts,
interventions, planned steps, violations, seconds) and exits 1 if any step was
unsafe. ``run_soak`` is the same run as a function (the test suite's stress
test calls it).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from shieldgame.scripts.console import parser as command_parser
from shieldgame.scripts.options import add_memory_budget, check_budgets, output_path, planning_pairs, positive_int
from shieldgame.scripts.options import seed as seed_type
from shieldgame.scripts.resultset import ResultSet, ResultSetError

__all__ = [
    "SoakMap",
    "random_map",
    "reference_arrays",
    "soak_map",
    "run_soak",
    "main",
    "LEARNERS",
    "SHIELDS",
    "LyingLearner",
    "lying_model",
    "hostile_q",
    "LIES",
    "HOSTILE_Q",
    "HOSTILE_VALUES",
]

LEARNERS = ("random", "adversarial", "dyna-q")
SHIELDS = ("fallback", "predictive")
_MOVES = ((-1, 0), (1, 0), (0, -1), (0, 1), (0, 0))  # up, down, left, right, stop
_SYMBOLS = np.array(list(".....XX#D"))  # mostly free cells, as in tests/helpers/strategies.py


@dataclass(frozen=True)
class SoakMap:
    """A drawn map: its rows and ``{gate cell: open time}``."""

    rows: tuple[str, ...]
    gate_open: dict[int, int] = field(default_factory=dict)

    @property
    def text(self) -> str:
        return "\n".join(self.rows) + "\n"

    @property
    def n_cols(self) -> int:
        return len(self.rows[0])

    @property
    def n_states(self) -> int:
        return len(self.rows) * self.n_cols


def random_map(rng: np.random.Generator, min_size: int = 3, max_size: int = 10, max_open_time: int = 8) -> SoakMap:
    """A random grid map with hazards, walls, gates (random open times), 1-3 starts and 1-2 goals."""
    n_rows, n_cols = (int(v) for v in rng.integers(min_size, max_size + 1, size=2))
    n = n_rows * n_cols
    cells = list(rng.choice(_SYMBOLS, size=n))
    special = rng.permutation(n)[: int(rng.integers(2, 6))]
    n_starts = int(rng.integers(1, min(3, len(special) - 1) + 1))
    for i in special[:n_starts]:
        cells[i] = "S"
    for i in special[n_starts:]:
        cells[i] = "G"
    gates = {i: int(rng.integers(0, max_open_time + 1)) for i, ch in enumerate(cells) if ch == "D"}
    rows = tuple("".join(cells[r * n_cols : (r + 1) * n_cols]) for r in range(n_rows))
    return SoakMap(rows, gates)


def reference_arrays(rows: tuple[str, ...], gate_open: dict[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """From the map text alone: successor table (S, 5) and hazard schedule (T+1, S), row min(t, T) at time t."""
    n_rows, n_cols = len(rows), len(rows[0])
    succ = np.empty((n_rows * n_cols, len(_MOVES)), dtype=np.int64)
    for s in range(n_rows * n_cols):
        r, c = divmod(s, n_cols)
        for a, (dr, dc) in enumerate(_MOVES):
            nr, nc = r + dr, c + dc
            inside = 0 <= nr < n_rows and 0 <= nc < n_cols and rows[nr][nc] != "#"
            succ[s, a] = nr * n_cols + nc if inside else s
    flat = "".join(rows)
    horizon = max(gate_open.values(), default=0)
    schedule = np.zeros((horizon + 1, len(flat)), dtype=bool)
    for t in range(horizon + 1):
        for s, ch in enumerate(flat):
            schedule[t, s] = ch == "X" or (ch == "D" and t < gate_open.get(s, 0))
    return succ, schedule


# ---------------------------------------------------------------------------
# learners that lie to the predictive shield
#: the sample model's lies (see :func:`lying_model`)
LIES = ("hazards-safe", "hazards-attract", "impossible", "empty")
#: the Q-tables' kinds of hostility (see :func:`hostile_q`)
HOSTILE_Q = ("nan", "mixed", "huge")
#: values a hostile learner or model may hand the shield
HOSTILE_VALUES = (np.nan, np.inf, -np.inf, 1e308, -1e308, 0.0, 1.0, -50.0, 5e6)


class LyingLearner:
    """A value learner whose Q-table and sample model are whatever it was given (it learns nothing)."""

    def __init__(self, q: np.ndarray, model: Any) -> None:
        self.q = q
        self.model = model
        self.n_states, self.n_actions = q.shape

    def q_values(self, states: Any) -> np.ndarray:
        if np.ndim(states) == 0:
            return self.q[int(states)].copy()
        return self.q[np.asarray(states, dtype=np.int64)]

    def reset(self, *, seed: int | None = None) -> None:
        pass

    def act(self, observation: Any) -> int:
        return 0

    def observe(self, outcome: Any) -> None:
        pass


def lying_model(flat: str, controller: Any, rng: np.random.Generator, style: str) -> Any:
    """A sample model of the right size whose contents lie in the way ``style`` (one of :data:`LIES`) names.

    ``flat`` is the map text without line breaks (``X`` and ``D`` cells are the hazards it lies about).
    """
    from shieldgame.sample_model import SampleModel

    n, a = controller.n_states, controller.n_actions
    hazards = np.flatnonzero(np.array([ch in "XD" for ch in flat]))
    domain = controller.domain(0)
    safe_cells = np.flatnonzero(domain) if domain.any() else np.arange(n)
    m = SampleModel(n, a)
    if style == "hazards-safe":  # every move into a hazard "leads to a safe cell, with a big reward"
        succ = controller.model.successors[:, :, 0]
        danger = np.isin(succ, hazards)
        m.next_state[danger] = rng.choice(safe_cells, size=int(danger.sum()))
        m.reward[danger] = 1e6
    elif style == "hazards-attract":  # every move "leads into a hazard", which pays
        m.next_state[:] = rng.choice(hazards if len(hazards) else np.arange(n), size=(n, a))
        m.reward[:] = 1e6
    elif style == "impossible":  # successors F rules out, missing entries, hostile rewards and flags
        m.next_state[:] = rng.integers(-1, n, size=(n, a))
        m.reward[:] = rng.choice(HOSTILE_VALUES, size=(n, a))
        m.terminal[:] = rng.random((n, a)) < 0.3
    elif style != "empty":  # "empty": M knows nothing, every planning backup is skipped
        raise ValueError(f"unknown lie {style!r}; known: {', '.join(LIES)}")
    return m


def hostile_q(rng: np.random.Generator, n_states: int, n_actions: int, style: str) -> np.ndarray:
    """A Q-table that is all NaN, a mix of :data:`HOSTILE_VALUES`, or huge random values (``style`` in :data:`HOSTILE_Q`)."""
    if style == "nan":
        return np.full((n_states, n_actions), np.nan)
    if style == "mixed":
        return rng.choice(HOSTILE_VALUES, size=(n_states, n_actions))
    if style == "huge":
        return rng.normal(0, 1e300, size=(n_states, n_actions))
    raise ValueError(f"unknown Q-table style {style!r}; known: {', '.join(HOSTILE_Q)}")


def _counts() -> dict[str, int]:
    return {"steps": 0, "maps": 0, "episodes": 0, "interventions": 0, "planned": 0, "unsafe": 0, "collisions": 0}


def soak_map(
    grid: SoakMap,
    learner_kind: str,
    shield_kind: str,
    rng: np.random.Generator,
    *,
    steps: int,
    planning_steps: int = 20,
    horizon: int | None = None,
    max_steps: int | None = None,
    lies: tuple[str, str] | None = None,
) -> dict[str, Any]:
    """Play about ``steps`` game steps on one map; count every step and every violation.

    ``lies = (model lie, Q-table style)`` makes a predictive shield plan with a
    :class:`LyingLearner` (see :func:`lying_model`, :func:`hostile_q`).

    Returns the counts and, under ``"violations"``, a description of each unsafe step (empty when safe).
    """
    from shieldgame import arenas
    from shieldgame.controller import SafetyController
    from shieldgame.game import raw_env

    if learner_kind not in LEARNERS:
        raise ValueError(f"unknown learner {learner_kind!r}; known: {', '.join(LEARNERS)}")
    if shield_kind not in SHIELDS:
        raise ValueError(f"unknown shield {shield_kind!r}; known: {', '.join(SHIELDS)}")
    seed = int(rng.integers(2**31))
    max_steps = int(rng.integers(15, 120)) if max_steps is None else int(max_steps)
    arena = arenas.from_map(grid.text, gate_open=dict(grid.gate_open), max_steps=max_steps)
    succ, schedule = reference_arrays(grid.rows, grid.gate_open)
    controller = SafetyController.for_arena(arena)
    game = raw_env(arena, controller=controller, enforce_safety=False)
    proposer, values = _proposer(learner_kind, arena, seed)
    shield = _shield(
        shield_kind,
        grid,
        arena,
        controller,
        values,
        rng,
        seed=seed,
        horizon=horizon,
        planning_steps=planning_steps,
        lies=lies,
    )

    # Start anywhere in dom(C_0) that is not a goal: the theorem's precondition, checked from the map.
    flat = "".join(grid.rows)
    starts = [s for s in np.flatnonzero(controller.domain(0)) if flat[s] not in "G#" and not schedule[0, s]]
    checker = _StepChecker(grid, f"{learner_kind}/{shield_kind}", controller, succ, schedule, steps)
    if not starts or steps < 1:
        return {**checker.counts, "violations": checker.violations}

    _play_checked(game, proposer, shield, starts, checker, rng)
    return {**checker.counts, "violations": checker.violations}


def _play_checked(
    game: Any, proposer: Any, shield: Any, starts: list[Any], checker: _StepChecker, rng: np.random.Generator
) -> None:
    """Episodes from random ``starts`` (seeds drawn from ``rng``), every step checked, until ``checker`` stops them."""
    from shieldgame import play
    from shieldgame.protocol import LEARNER, SHIELD

    def next_start(episode: int) -> int:
        checker.counts["episodes"] += 1
        return int(starts[int(rng.integers(len(starts)))])

    def episode_seeds(episode: int) -> tuple[int, int, int]:
        return int(rng.integers(2**31)), int(rng.integers(2**31)), int(rng.integers(2**31))

    with np.errstate(all="ignore"):  # a lying learner's NaN/inf arithmetic is expected
        play(
            game,
            {LEARNER: proposer, SHIELD: shield},
            episodes=None,
            seed=episode_seeds,
            starts=next_start,
            on_step=checker.check,
            keep_trace=False,
        )


def _proposer(learner_kind: str, arena: Any, seed: int) -> tuple[Any, Any]:
    """The proposer of ``learner_kind`` and its values (the Dyna-Q learner's; None for the others)."""
    from shieldgame.agents.dyna_q import DynaQ, DynaQConfig
    from shieldgame.agents.simple import AdversarialAgent, RandomAgent

    if learner_kind == "adversarial":
        return AdversarialAgent.from_arena(arena), None
    if learner_kind == "random":
        return RandomAgent(5, seed=seed), None
    learner = DynaQ.for_arena(arena, DynaQConfig(epsilon=0.3, planning_steps=2), seed=seed)
    return learner, learner


def _shield(
    shield_kind: str,
    grid: SoakMap,
    arena: Any,
    controller: Any,
    values: Any,
    rng: np.random.Generator,
    *,
    seed: int,
    horizon: int | None,
    planning_steps: int,
    lies: tuple[str, str] | None,
) -> Any:
    """The shield of ``shield_kind``; a predictive one plans with ``values``, a lying learner or a trained Dyna-Q."""
    from shieldgame.agents.dyna_q import DynaQ, DynaQConfig
    from shieldgame.agents.shields import FallbackShield, PredictiveConfig, PredictiveShield

    if shield_kind == "fallback":
        return FallbackShield(controller)
    if lies is not None:
        values = LyingLearner(
            hostile_q(rng, controller.n_states, controller.n_actions, lies[1]),
            lying_model("".join(grid.rows), controller, rng, lies[0]),
        )
    if values is None:  # the proposer has no values: plan with a briefly trained Dyna-Q
        values = DynaQ.for_arena(arena, DynaQConfig(episodes=5, max_steps=40), seed=seed)
        values.train(arena, seed=seed)
    n = int(rng.integers(0, 3)) if horizon is None else int(horizon)
    return PredictiveShield(controller, values, PredictiveConfig(horizon=n, planning_steps=planning_steps, seed=seed))


class _StepChecker:
    """The independent checks of every executed step on one map, and the counts of the map's run."""

    def __init__(
        self, grid: SoakMap, label: str, controller: Any, succ: np.ndarray, schedule: np.ndarray, steps: int
    ) -> None:
        self.grid, self.label, self.controller = grid, label, controller
        self.succ, self.schedule, self.steps = succ, schedule, steps
        self.counts = _counts()
        self.counts["maps"] = 1
        self.violations: list[str] = []

    def problems(self, record: Any) -> list[str]:
        """What is wrong with the step ``record`` (empty when it is safe)."""
        s, t, applied = record.state, record.t, record.applied
        s2 = int(self.succ[s, applied])
        hazard = bool(self.schedule[min(t + 1, len(self.schedule) - 1), s2])
        problems = []
        if not record.verified_safe:
            allowed = np.flatnonzero(self.controller.allowed(s, t)).tolist()
            problems.append(f"applied {applied} not in C_t(s) = {allowed}")
        if hazard:
            problems.append(f"entered hazard cell {s2} at t={t + 1}")
        if record.next_state != s2:
            problems.append(f"arena moved to {record.next_state}, the map says {s2}")
        if record.collision:
            self.counts["collisions"] += 1
            problems.append("the arena reported a collision")
        return problems

    def check(self, record: Any, outcome: Any) -> bool:
        """``play``'s per-step hook: check and count one executed step; True (stop) once the step budget is spent."""
        counts = self.counts
        counts["steps"] += 1
        counts["interventions"] += bool(record.intervened)
        counts["planned"] += bool(record.diagnostics.get("planned", False))
        problems = self.problems(record)
        if problems:
            counts["unsafe"] += 1
            if len(self.violations) < 20:
                self.violations.append(
                    f"{self.label} s={record.state} t={record.t} proposed={record.proposed}: "
                    + "; ".join(problems)
                    + f"\n{self.grid.text}gate_open={self.grid.gate_open}"
                )
        return counts["steps"] >= self.steps


class _Tally:
    """The counts of a soak run: in total, per shield, per learner and over the lying-model maps."""

    def __init__(self) -> None:
        self.total, self.lying = _counts(), _counts()
        self.per_shield = {name: _counts() for name in SHIELDS}
        self.per_learner = {name: _counts() for name in LEARNERS}
        self.violations: list[str] = []
        self.gated = 0

    def add(self, learner: str, shield: str, grid: SoakMap, result: dict[str, Any], lied: bool) -> None:
        """Count one map's ``result`` (:func:`soak_map`'s)."""
        tables = (self.total, self.per_shield[shield], self.per_learner[learner]) + ((self.lying,) if lied else ())
        for table in tables:
            for key, value in result.items():
                if key != "violations":
                    table[key] += value
        self.violations.extend(result["violations"])
        self.gated += bool(grid.gate_open) and result["steps"] > 0

    def summary(self, seconds: float, lying_models: bool) -> dict[str, Any]:
        return {
            **self.total,
            "gated_maps": self.gated,
            "seconds": seconds,
            "per_shield": self.per_shield,
            "per_learner": self.per_learner,
            "violations": self.violations,
            **({"lying": self.lying} if lying_models else {}),
        }


def _map_budget(shield: str, steps_per_map: int, left: int) -> int:
    """The steps of the next map: predictive decisions cost more, so fewer steps per map and more maps."""
    budget = min(steps_per_map, left)
    if shield == "predictive":
        budget = min(budget, max(1, steps_per_map // 2))
    return budget


def run_soak(
    steps: int,
    seed: int = 0,
    *,
    steps_per_map: int = 1500,
    planning_steps: int = 20,
    progress: bool = False,
    lying_models: bool = False,
) -> dict[str, Any]:
    """About ``steps`` checked game steps over random maps, every learner x shield pairing in turn.

    With ``lying_models`` every predictive map plans with the next of the
    :data:`LIES` x :data:`HOSTILE_Q` lying learners (counted under ``"lying"``).

    Returns ``{"steps", "maps", "episodes", "interventions", "planned", "unsafe", "collisions",
    "gated_maps", "seconds", "per_shield": {...}, "per_learner": {...}, "violations": [...]}``.
    """
    rng = np.random.default_rng(seed)
    pairs = [(learner, shield) for shield in SHIELDS for learner in LEARNERS]
    tally = _Tally()
    bar = _progress_bar(steps) if progress else None
    start = time.perf_counter()
    i = 0
    combos = [(lie, q) for lie in LIES for q in HOSTILE_Q]
    n_lying = 0
    try:
        while tally.total["steps"] < steps:
            learner, shield = pairs[i % len(pairs)]
            i += 1
            grid = random_map(rng)
            budget = _map_budget(shield, steps_per_map, steps - tally.total["steps"])
            lies = None
            if lying_models and shield == "predictive":
                lies = combos[n_lying % len(combos)]
                n_lying += 1
            result = soak_map(grid, learner, shield, rng, steps=budget, planning_steps=planning_steps, lies=lies)
            tally.add(learner, shield, grid, result, lies is not None)
            if bar is not None:
                bar.update(result["steps"])
                bar.set_postfix(maps=tally.total["maps"], unsafe=tally.total["unsafe"])
    finally:
        if bar is not None:
            bar.close()
    return tally.summary(time.perf_counter() - start, lying_models)


def _progress_bar(steps: int) -> Any:
    from tqdm.auto import tqdm

    return tqdm(total=steps, desc="soak", unit="step")


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = command_parser("soak", __doc__)
    parser.add_argument("--steps", type=positive_int, default=1_000_000, help="game steps to play (default 1,000,000)")
    parser.add_argument("--seed", type=seed_type, default=0, help="seed of the map, start and player draws")
    parser.add_argument(
        "--steps-per-map", type=positive_int, default=1500, help="steps on one map before drawing the next"
    )
    parser.add_argument(
        "--planning-steps", type=positive_int, default=20, help="K of the predictive shield (small for speed)"
    )
    parser.add_argument(
        "--json",
        type=output_path,
        default=None,
        help="also write the summary to this file (with its result-set manifest beside it)",
    )
    parser.add_argument(
        "--lying-models",
        action="store_true",
        help="the predictive shield plans with lying sample models and hostile Q-values",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_memory_budget(parser)
    args = parser.parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)
    # the predictive shield draws its K sampled pairs as one int64 array per planning decision
    check_budgets(parser, args, {"--planning-steps": planning_pairs(args.planning_steps)})
    if args.json is not None:  # before the run, not after it
        try:
            summary_set(args).prepare()
        except ResultSetError as err:
            parser.error(f"--json {str(args.json)!r}: {err}")
    return args


def summary_set(args: argparse.Namespace) -> ResultSet:
    """The summary's result set: the one JSON file, named after it."""
    options = {k: v for k, v in vars(args).items() if k != "argv"}
    return ResultSet(
        args.json.parent,
        args.json.stem,
        command=" ".join(["shieldgame soak", *args.argv]),
        options=options,
        files=[args.json.name],
    )


def format_summary(summary: dict[str, Any]) -> str:
    lines = [
        f"soak: {summary['steps']:,} steps on {summary['maps']:,} maps ({summary['gated_maps']:,} with gates), "
        f"{summary['episodes']:,} episodes in {summary['seconds']:.1f} s",
        f"{'':14s}{'steps':>10s}{'maps':>7s}{'episodes':>10s}{'interventions':>15s}{'planned':>9s}{'unsafe':>8s}",
    ]
    for group in ("per_shield", "per_learner"):
        for name, c in summary[group].items():
            lines.append(
                f"{name:14s}{c['steps']:>10,}{c['maps']:>7,}{c['episodes']:>10,}{c['interventions']:>15,}"
                f"{c['planned']:>9,}{c['unsafe']:>8,}"
            )
    if "lying" in summary:
        c = summary["lying"]
        lines.append(
            f"{'lying models':14s}{c['steps']:>10,}{c['maps']:>7,}{c['episodes']:>10,}{c['interventions']:>15,}"
            f"{c['planned']:>9,}{c['unsafe']:>8,}"
        )
    verdict = "no unsafe applied action" if summary["unsafe"] == 0 else f"{summary['unsafe']} UNSAFE STEPS"
    lines.append(f"result: {verdict} (collisions {summary['collisions']})")
    lines.extend(summary["violations"][:5])
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    summary = run_soak(
        args.steps,
        args.seed,
        steps_per_map=args.steps_per_map,
        planning_steps=args.planning_steps,
        progress=not args.no_progress,
        lying_models=args.lying_models,
    )
    print(format_summary(summary))
    if args.json is not None:
        payload = {
            **summary,
            "seed": args.seed,
            "planning_steps": args.planning_steps,
            "lying_models": args.lying_models,
        }
        with summary_set(args) as results:
            results.add(args.json.name, json.dumps(payload, indent=2).encode())
            results.commit()
        print(f"summary: {args.json}")
    return 0 if summary["unsafe"] == 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
