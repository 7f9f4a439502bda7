"""MiniGrid's Dynamic-Obstacles rooms, shielded and unshielded, with a Dyna-Q learner and a random one.

    shieldgame movers minigrid                   # 5 seeds, written to runs/movers-minigrid/
    shieldgame movers minigrid --smoke           # a minute: 1 seed, few episodes
    shieldgame movers minigrid --seeds 5 --out results/movers-minigrid
    shieldgame movers minigrid --soak 100000     # the stress run: zero collisions behind the occupancy shield

In ``MiniGrid-Dynamic-Obstacles-8x8-v0`` (4 balls) and ``-16x16-v0`` (8 balls),
through :class:`shieldgame.arenas.minigrid_dynamic.DynamicObstaclesArena`
(MiniGrid's own step; its reward: 1 - 0.9 t / max_steps at the goal, -1 and
the end on a collision; its step limit, 4 size²), each seed runs:

* ``unshielded``: every proposal is applied;
* ``occupancy``: :class:`shieldgame.agents.occupancy.OccupancyShield`, the
  balls re-observed at every step;
* ``delta``: the δ-shield (:class:`shieldgame.probabilistic.ProbabilisticController`,
  δ = 0.99, H = 20) over the exact product of the agent and the balls
  (:class:`shieldgame.ball_product.BallProduct`), only where it can be built:
  the 5x5 room with 2 balls (the 8x8 room's product has about 10^8 states,
  the 16x16 room's about 10^21).

with two learners: ``dyna-q`` (Dyna-Q over the agent's own state, the
paper's Table I hyperparameters, trained in the room behind the method's
shield (``--train-steps`` cuts its episodes short), then deployed greedily
behind it) and ``random`` (uniform
proposals). Per row: success (the goal), collisions, stuck (the step limit
ran out), steps to the goal, the collisions during Dyna-Q's training, and
the shield's interventions. The result set holds ``movers-minigrid.json``
(every episode) and ``movers-minigrid.md`` (the table).
"""

from __future__ import annotations

import statistics
import time
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["ENVS", "METHODS", "LEARNERS", "run_seed", "table", "main"]

#: the rooms and the methods run in each
ENVS = {
    "MiniGrid-Dynamic-Obstacles-5x5-v0": ("unshielded", "occupancy", "delta"),
    "MiniGrid-Dynamic-Obstacles-8x8-v0": ("unshielded", "occupancy"),
    "MiniGrid-Dynamic-Obstacles-16x16-v0": ("unshielded", "occupancy"),
}
METHODS = ("unshielded", "occupancy", "delta")
LEARNERS = ("dyna-q", "random")
DELTA, DELTA_HORIZON = 0.99, 20


def _seed(*keys: int) -> int:
    return int(np.random.SeedSequence([20261226, *keys]).generate_state(1)[0])


def _shield(method: str, arena: Any, product: dict[str, Any]) -> Any:
    """The shield player of ``method`` (None: unshielded); the δ-controller is built once per room."""
    from shieldgame.agents.occupancy import OccupancyShield

    if method == "unshielded":
        return None
    if method == "occupancy":
        return OccupancyShield(arena)
    if "shield" not in product:
        from shieldgame.ball_product import BallProduct, ProductShield
        from shieldgame.probabilistic import ProbabilisticController

        built = BallProduct(arena)
        controller = ProbabilisticController.for_arena(built, delta=DELTA, horizon=DELTA_HORIZON)
        product["shield"] = ProductShield(built, controller)
    return product["shield"]


def episode(
    arena: Any, shield: Any, propose: Any, rng: np.random.Generator, learn: Any = None, limit: int | None = None
) -> dict[str, Any]:
    """One episode: ``propose(state, rng)`` proposes, the shield (None: none) answers, ``learn(outcome)`` learns;
    ``limit`` truncates it earlier than the room's own step limit."""
    from shieldgame.protocol import Outcome

    state, info = arena.reset(seed=int(rng.integers(2**31)))
    steps = interventions = 0
    while True:
        proposed = int(propose(state, rng))
        applied = proposed if shield is None else shield.act_on(state, proposed, info["t"])
        nxt, reward, terminated, truncated, info = arena.step(applied)
        steps += 1
        truncated = truncated or steps == limit
        interventions += applied != proposed
        if learn is not None:
            learn(Outcome(state, proposed, applied, reward, nxt, terminated, truncated, steps - 1, info))
        state = nxt
        if terminated or truncated:
            return {
                "steps": steps,
                "goal": bool(info["goal"]),
                "collision": bool(info["collision"]),
                "stuck": bool(truncated and not terminated),
                "interventions": interventions,
            }


def _learner_runs(
    arena: Any, shield: Any, learner: str, seed: int, train: int, deploy: int, train_steps: int = 0
) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """(training episodes, deployed episodes) of one learner behind one shield."""
    from shieldgame.agents.dyna_q import DynaQ

    rng = np.random.default_rng(seed)
    if learner == "random":
        return [], [episode(arena, shield, lambda s, r: r.integers(3), rng) for _ in range(deploy)]
    agent = DynaQ(arena.n_states, 3, seed=seed)
    cap = train_steps or None  # None: the room's own limit
    trained = [episode(arena, shield, lambda s, r: agent.act(s), rng, agent.observe, cap) for _ in range(train)]
    agent.training = False
    return trained, [episode(arena, shield, lambda s, r: agent.act(s), rng) for _ in range(deploy)]


def run_seed(env_id: str, seed: int, *, train: int, deploy: int, train_steps: int = 0) -> list[dict[str, Any]]:
    """Every method and learner of ``env_id`` for one seed: one record per episode."""
    from shieldgame.arenas.minigrid_dynamic import DynamicObstaclesArena

    arena = DynamicObstaclesArena(env_id)
    arena.reset(seed=_seed(seed))
    product: dict[str, Any] = {}
    out = []
    for method in ENVS[env_id]:
        shield = _shield(method, arena, product)
        for k, learner in enumerate(LEARNERS):
            # one stream per (seed, learner) for every method: the rooms draw the same balls wherever the play allows
            trained, deployed = _learner_runs(arena, shield, learner, _seed(seed, k), train, deploy, train_steps)
            for phase, runs in (("train", trained), ("deploy", deployed)):
                out.extend({"method": method, "learner": learner, "seed": seed, "phase": phase, **r} for r in runs)
    arena.close()
    return out


def _row(runs: list[dict[str, Any]], trained: list[dict[str, Any]]) -> dict[str, Any]:
    n = len(runs)
    wins = [r for r in runs if r["goal"]]
    return {
        "episodes": n,
        "success": len(wins) / n,
        "collisions": sum(r["collision"] for r in runs) / n,
        "stuck": sum(r["stuck"] for r in runs) / n,
        "steps_to_goal": statistics.mean(r["steps"] for r in wins) if wins else None,
        "steps": sum(r["steps"] for r in runs),
        "interventions": sum(r["interventions"] for r in runs),
        "training_episodes": len(trained),
        "training_collisions": sum(r["collision"] for r in trained),
    }


def table(runs: dict[str, list[dict[str, Any]]]) -> tuple[dict[str, Any], str]:
    """(the rows by room, method and learner, the Markdown table)."""
    rows: dict[str, Any] = {}
    lines = [
        "| room | shield | learner | success | collisions | stuck | steps to goal | steps | interventions | "
        "training collisions |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for env_id, env_runs in runs.items():
        for method in ENVS[env_id]:
            for learner in LEARNERS:
                mine = [r for r in env_runs if r["method"] == method and r["learner"] == learner]
                row = _row([r for r in mine if r["phase"] == "deploy"], [r for r in mine if r["phase"] == "train"])
                rows[f"{env_id}/{method}/{learner}"] = row
                goal = "-" if row["steps_to_goal"] is None else f"{row['steps_to_goal']:.1f}"
                trained = (
                    f"{row['training_collisions']} of {row['training_episodes']}" if row["training_episodes"] else "-"
                )
                lines.append(
                    f"| {env_id.removeprefix('MiniGrid-Dynamic-Obstacles-').removesuffix('-v0')} | {method} | "
                    f"{learner} | {row['success']:.0%} | {row['collisions']:.0%} | {row['stuck']:.0%} | {goal} | "
                    f"{row['steps']:,} | {row['interventions']:,} | {trained} |"
                )
    return rows, "\n".join(lines) + "\n"


def _parser() -> Any:
    from shieldgame.scripts.console import parser as command_parser
    from shieldgame.scripts.options import output_path, positive_int

    parser = command_parser("movers minigrid", __doc__)
    parser.add_argument("--seeds", type=positive_int, default=5, help="seeds per room (default: %(default)s)")
    parser.add_argument(
        "--train", type=positive_int, default=200, help="Dyna-Q training episodes (default: %(default)s)"
    )
    parser.add_argument(
        "--deploy", type=positive_int, default=20, help="deployed episodes a row and seed (default: %(default)s)"
    )
    parser.add_argument(
        "--rooms", default="5x5,8x8,16x16", help="the rooms, comma-separated sizes (default: %(default)s)"
    )
    parser.add_argument(
        "--train-steps",
        type=positive_int,
        help="cut each training episode at this many steps (default: the room's own limit, 4 size²)",
    )
    parser.add_argument("--smoke", action="store_true", help="1 seed, 5 training and 3 deployed episodes")
    parser.add_argument(
        "--soak",
        type=positive_int,
        metavar="STEPS",
        help="instead: the stress run, STEPS steps a room of random and hostile proposers behind the occupancy shield",
    )
    parser.add_argument(
        "--out", type=output_path, default=Path("runs") / "movers-minigrid", help="output folder (default: %(default)s)"
    )
    return parser


def main(argv: list[str] | None = None) -> int:
    """``shieldgame movers minigrid``: run the rooms, write the result set, print the table (or the stress run)."""
    import json

    from shieldgame.scripts.options import add_memory_budget, check_budgets
    from shieldgame.scripts.resultset import ResultSet, ResultSetError

    parser = _parser()
    add_memory_budget(parser)
    args = parser.parse_args(argv)
    check_budgets(parser, args, {})
    seeds, train, deploy = (1, 5, 3) if args.smoke else (args.seeds, args.train, args.deploy)
    rooms = [f"MiniGrid-Dynamic-Obstacles-{size.strip()}-v0" for size in args.rooms.split(",")]
    unknown = [r for r in rooms if r not in ENVS]
    if unknown:
        parser.error(f"--rooms: unknown {unknown}; choose among {sorted(ENVS)}")
    if args.soak:
        for room in rooms:
            print(room, stress(room, args.soak, seed=26), flush=True)
        return 0
    train_steps = args.train_steps or 0
    options = {"rooms": rooms, "seeds": seeds, "train": train, "deploy": deploy, "train_steps": train_steps or None}
    options.update({"delta": DELTA, "delta_horizon": DELTA_HORIZON})
    command = " ".join(["shieldgame movers minigrid", *(argv or [])])
    files = ["movers-minigrid.json", "movers-minigrid.md"]
    result = ResultSet(args.out, "movers-minigrid", command=command, options=options, files=files)
    try:
        result.prepare()
    except ResultSetError as err:
        parser.error(f"--out {str(args.out)!r}: {err}")
    tic = time.perf_counter()
    runs = {
        env_id: [
            r
            for seed in range(seeds)
            for r in run_seed(env_id, seed, train=train, deploy=deploy, train_steps=train_steps)
        ]
        for env_id in rooms
    }
    rows, text = table(runs)
    seconds = time.perf_counter() - tic
    with result:
        payload = {"options": options, "rows": rows, "runs": runs, "seconds": seconds}
        result.add("movers-minigrid.json", json.dumps(payload, indent=1).encode())
        result.add("movers-minigrid.md", text.encode())
        result.commit()
    print(text)
    print(f"{seconds:.0f} s; wrote {args.out}")
    return 0


def adversary(arena: Any) -> Any:
    """A hostile proposer: forward into a ball or a wall where it faces one, else toward the nearest ball."""
    W = arena.width
    walls = arena.hazard_transitions()[:, 2]

    def propose(state: int, rng: np.random.Generator) -> int:
        ahead, here = int(arena.ahead[state]), state // 4
        balls = arena.ball_cells
        if ahead in balls or walls[state]:
            return 2
        near = lambda cell: min(max(abs(cell % W - b % W), abs(cell // W - b // W)) for b in balls)  # noqa: E731
        return 2 if ahead >= 0 and near(ahead) < near(here) else int(rng.integers(2))

    return propose


def stress(env_id: str, steps: int, seed: int, *, shielded: bool = True) -> dict[str, int]:
    """Random and hostile proposers behind the occupancy shield (or none) for ``steps`` steps in all.

    Returns the steps, episodes, interventions and collisions (MiniGrid's own
    verdict: -1 and the end) of each proposer.
    """
    from shieldgame.agents.occupancy import OccupancyShield
    from shieldgame.arenas.minigrid_dynamic import DynamicObstaclesArena

    arena = DynamicObstaclesArena(env_id)
    rng = np.random.default_rng(seed)
    shield = OccupancyShield(arena) if shielded else None
    out: dict[str, int] = {}
    for name, propose in (("random", lambda s, r: r.integers(3)), ("adversarial", adversary(arena))):
        done = {"steps": 0, "episodes": 0, "interventions": 0, "collisions": 0}
        while done["steps"] < steps // 2:
            run = episode(arena, shield, propose, rng, limit=steps // 2 - done["steps"])
            done["steps"] += run["steps"]
            done["episodes"] += 1
            done["interventions"] += run["interventions"]
            done["collisions"] += run["collision"]
        out.update({f"{name} {key}": value for key, value in done.items()})
    arena.close()
    return out
