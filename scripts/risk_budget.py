"""Episode risk budgets on held-out slippery worlds: the episode hazard rate against p, beside the δ-shield.

    shieldgame risk-budget                    # every world, proposer and budget; into runs/risk_budget/
    shieldgame risk-budget --smoke            # one 8x8 map, random and adversarial, 100 episodes a setting
    shieldgame risk-budget --out results/risk-budget --jobs 2    # the committed set

Worlds: for each size in ``--sizes`` (8, 12, 16) the first ``--maps`` (2)
gymnasium ``generate_random_map`` lakes (p = 0.8 frozen) from seed 1000 on
whose least achievable risk at the start is at most 0.01, so every budget is
feasible there (the seeds below 1000 are the tests'); and CliffWalking with
gymnasium's slippery dynamics (``is_slippery=True``: the intended move or
one of its two perpendicular ones, 1/3 each), where the hazard is the fall.
Each episode is a real gymnasium episode (200 steps at most) through
``ShieldedEnv``:

* ``budget``: ``ShieldedEnv(arena, risk_budget=p)``, P(the episode ever
  enters a hazard) <= p (:mod:`shieldgame.risk_budget`);
* ``delta``: the fallback shield over ``ProbabilisticController`` with
  δ = 1 - p and H = ∞, the per-decision guarantee at the same level;
* ``exact``: the fallback shield over the exact controller, on the worlds
  whose start is in dom(C_0) (least risk 0 there).

Proposers (:mod:`shieldgame.scripts.risk_budget_proposers`): random,
adversarial (the riskiest allowed action), and learners that learn while
they propose under the shield: Q-learning, Dyna-Q and SB3 DQN (DQN on the
first map of the smallest size and on the cliff, ``--dqn-episodes`` a
setting). Reported per setting: the episode hazard rate with its
Clopper-Pearson interval, Bonferroni-corrected over every row of the table
(95 % together), the goal rate and the mean return. Writes
``risk_budget.json``, ``risk_budget.md`` and ``risk_budget.png`` (hazard rate
against p, the diagonal drawn) as one result set. Every finished row is also
appended to ``--log`` (JSON lines); ``--resume`` takes the rows of an earlier
log whose setting matches instead of playing them again.
"""

from __future__ import annotations

import json
import math
import sys
import time
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from shieldgame import ProbabilisticController, SafetyController, ShieldedEnv
from shieldgame.agents import FallbackShield
from shieldgame.arenas.toy_text import ToyTextArena
from shieldgame.metrics import clopper_pearson
from shieldgame.risk_budget import RiskBudgetController
from shieldgame.scripts.console import parser as command_parser
from shieldgame.scripts.options import (
    add_memory_budget,
    check_budgets,
    comma_list,
    output_path,
    positive_int,
    probability,
)
from shieldgame.scripts.resultset import ResultSet, ResultSetError
from shieldgame.scripts.risk_budget_proposers import PROPOSERS, play_dqn, play_stepped

DEFAULT_OUT = Path("runs") / "risk_budget"
FILES = ["risk_budget.json", "risk_budget.md", "risk_budget.png"]
SIZES = (8, 12, 16)
BUDGETS = (0.01, 0.1, 0.3)
SHIELDS = ("budget", "delta", "exact")
MAX_STEPS = 200
FIRST_MAP_SEED = 1000
#: a map is taken when its least achievable risk at the start is at most this (every budget is feasible)
MAP_RISK = 0.01
CLIFF = "cliff-slippery"


def pick_maps(size: int, count: int, tries: int = 400) -> list[tuple[int, list[str], float]]:
    """(seed, map, least risk at the start) of the first ``count`` random maps from seed 1000 with least risk <= 0.01."""
    from gymnasium.envs.toy_text.frozen_lake import generate_random_map

    found = []
    for seed in range(FIRST_MAP_SEED, FIRST_MAP_SEED + tries):
        desc = generate_random_map(size=size, p=0.8, seed=seed)
        # a loose stopping rule: the least risk is a sound upper bound whether or not it certified, so a
        # map taken here has a least risk of at most 0.01; the settings then build with the defaults
        least = RiskBudgetController.for_arena(lake(desc), 1.0, tolerance=1e-6, max_sweeps=4096).least_risk(0)
        if least <= MAP_RISK:
            found.append((seed, desc, least))
            if len(found) == count:
                return found
    raise RuntimeError(
        f"only {len(found)} {size}x{size} maps among seeds {FIRST_MAP_SEED}..{FIRST_MAP_SEED + tries - 1} "
        f"have a least risk <= {MAP_RISK} at the start"
    )


def lake(desc: list[str]) -> ToyTextArena:
    """The slippery lake ``desc``, episodes of at most ``MAX_STEPS`` steps."""
    return ToyTextArena("FrozenLake-v1", desc=desc, is_slippery=True, max_episode_steps=MAX_STEPS)


def world_arena(world: dict[str, Any]) -> ToyTextArena:
    """The arena of one world of the table (a lake by its map, or the slippery cliff)."""
    if world["name"] == CLIFF:
        return ToyTextArena("CliffWalking-v1", is_slippery=True, max_episode_steps=MAX_STEPS)
    return lake(world["map"])


def worlds(sizes: tuple[int, ...], maps: int, cliff: bool = True) -> list[dict[str, Any]]:
    """The table's worlds: ``maps`` held-out lakes of each size and the slippery cliff, in the order they are played."""
    picked = {size: pick_maps(size, maps) for size in sizes}
    found = []
    for rank in range(maps):  # the first map of every size, then the cliff, then the second maps
        for size in sizes:
            seed, desc, least = picked[size][rank]
            found.append({"name": f"lake{size}-{seed}", "size": size, "seed": seed, "map": desc, "least_risk": least})
        if cliff and rank == 0:
            arena = world_arena({"name": CLIFF})
            least = RiskBudgetController.for_arena(arena, 1.0).least_risk(int(arena.start_cells[0]))
            found.append({"name": CLIFF, "size": None, "seed": None, "map": None, "least_risk": least})
    return found


def view(arena: ToyTextArena, shield: str, p: float) -> tuple[ShieldedEnv, Any]:
    """The shielded view of one setting and the adversary's reading of it: ``values(env) -> (allowed, values)``."""
    if shield == "budget":
        env = ShieldedEnv(arena, risk_budget=p)

        def values(env: ShieldedEnv) -> tuple[np.ndarray, np.ndarray]:
            game = env.game
            return game.safe_mask().astype(bool), env.controller.action_values(game.state_index, game.t, game.memory)

        return env, values
    scale = ProbabilisticController.for_arena(arena, delta=1.0 - p if shield == "delta" else 1.0, horizon=math.inf)
    controller = scale if shield == "delta" else SafetyController.for_arena(arena, fallback=arena.fallback_action)
    env = ShieldedEnv(arena, FallbackShield(controller), controller=controller)

    def values(env: ShieldedEnv) -> tuple[np.ndarray, np.ndarray]:
        game = env.game
        return controller.allowed(game.state_index, game.t), scale.action_values(game.t)[game.state_index]

    return env, values


def run_setting(task: dict[str, Any]) -> dict[str, Any]:
    """Play one setting (a row of the table: world, shield, p, proposer, episodes, seed); the row with its counts."""
    arena = world_arena(task["world"])
    env, values = view(arena, task["shield"], task["p"])
    start = time.perf_counter()
    if task["proposer"] == "dqn":
        counts = play_dqn(env, task["episodes"], task["seed"])
    else:
        counts = play_stepped(env, arena, values, task["proposer"], task["episodes"], task["seed"])
    env.close()
    row = {key: task[key] for key in ("shield", "p", "proposer", "seed")}
    row["world"] = task["world"]["name"]
    return {**row, **counts, "seconds": time.perf_counter() - start}


def settings(budgets: tuple[float, ...], arena: ToyTextArena) -> list[tuple[str, float]]:
    """(shield, p) pairs: every budget for the budget and δ-shields, one exact row (p = 0) where the start is in dom(C_0)."""
    start = int(arena.start_cells[0])
    exact = SafetyController.for_arena(arena).in_domain(start, 0)
    return [(shield, p) for shield in ("budget", "delta") for p in budgets] + ([("exact", 0.0)] if exact else [])


def tasks(found: list[dict[str, Any]], budgets: tuple[float, ...], plan: dict[str, Any]) -> list[dict[str, Any]]:
    """Every setting to play: world x proposer x (shield, p), world by world (a run cut short has whole worlds).

    A setting's seed is a hash of what it is (world, shield, p, proposer), so the same setting gets the
    same episodes in any plan and ``--resume`` can reuse it.
    """
    lakes = sorted((w["size"], w["seed"]) for w in found if w["name"] != CLIFF)
    dqn_worlds = {CLIFF} | ({f"lake{lakes[0][0]}-{lakes[0][1]}"} if lakes else set())
    out = []
    for world in found:
        for proposer in plan["proposers"]:
            if proposer == "dqn" and world["name"] not in dqn_worlds:
                continue
            episodes = plan[
                {"dqn": "dqn_episodes", "random": "episodes", "adversarial": "episodes"}.get(
                    proposer, "learner_episodes"
                )
            ]
            for shield, p in settings(budgets, world_arena(world)):
                seed = zlib.crc32(f"{world['name']} {shield} {p} {proposer}".encode()) % 1_000_000
                out.append(
                    {"world": world, "shield": shield, "p": p, "proposer": proposer, "episodes": episodes, "seed": seed}
                )
    return out


def _key(row: dict[str, Any]) -> tuple:
    return (row["world"], row["shield"], row["p"], row["proposer"], row["episodes"], row["seed"])


def play_all(
    todo: list[dict[str, Any]],
    jobs: int,
    log: Path | None,
    done: dict[tuple, dict],
    play: bool = True,
    progress: bool = True,
) -> list[dict[str, Any]]:
    """The rows of every task, in task order: resumed ones from ``done``, the others played on ``jobs`` workers.

    With ``play`` False the tasks not in ``done`` are left out (a table of what an earlier run finished).
    """
    from concurrent.futures import as_completed

    from shieldgame.scripts.workers import worker_pool

    rows: dict[int, dict[str, Any]] = {}
    pending = []
    for index, task in enumerate(todo):
        key = (task["world"]["name"], task["shield"], task["p"], task["proposer"], task["episodes"], task["seed"])
        if key in done:
            rows[index] = done[key]
        else:
            pending.append(index)
    if not play or not pending:
        return [rows[index] for index in range(len(todo)) if index in rows]
    with worker_pool(jobs, "forkserver") as pool:
        futures = {pool.submit(run_setting, todo[index]): index for index in pending}
        for future in as_completed(futures):
            row = future.result()
            rows[futures[future]] = row
            if log is not None:
                with open(log, "a") as handle:
                    handle.write(json.dumps(row) + "\n")
            if progress:
                print(
                    f"{row['world']} {row['shield']} p={row['p']} {row['proposer']}: "
                    f"{row['hazards']}/{row['episodes']} hazards ({row['seconds']:.1f} s)",
                    flush=True,
                )
    return [rows[index] for index in range(len(todo)) if index in rows]


def read_log(path: Path | None) -> dict[tuple, dict[str, Any]]:
    """The rows of an earlier run's log by setting, and under ``"worlds"`` the worlds it picked (empty: no log)."""
    if path is None or not path.exists():
        return {}
    rows = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    found = [row["worlds"] for row in rows if "worlds" in row]
    done: dict[Any, Any] = {_key(row): row for row in rows if "shield" in row}
    if found:
        done["worlds"] = found[-1]  # the worlds the log's run picked (the same for the same plan)
    return done


def summarise(rows: list[dict[str, Any]], found: list[dict[str, Any]], plan: dict[str, Any]) -> dict[str, Any]:
    """The payload: every row with its rate and its Bonferroni-corrected interval, the worlds, the plan."""
    confidence = 1.0 - 0.05 / len(rows)
    for row in rows:
        row["rate"] = row["hazards"] / row["episodes"]
        row["low"], row["high"] = clopper_pearson(row["hazards"], row["episodes"], confidence)
        row["within"] = row["low"] <= row["p"]
        row["goal_rate"] = row["goals"] / row["episodes"]
    return {"worlds": found, "confidence": confidence, "plan": plan, "rows": rows}


def experiment(
    plan: dict[str, Any], results: ResultSet, log: Path | None = None, resume: Path | None = None
) -> dict[str, Any]:
    """Every setting of ``plan``; the rows with their Bonferroni-corrected intervals, written to ``results``."""
    earlier = read_log(resume)
    found = earlier.pop("worlds", None) or worlds(plan["sizes"], plan["maps"], plan["cliff"])
    if log is not None:
        with open(log, "a") as handle:
            handle.write(json.dumps({"worlds": found}) + "\n")
    todo = tasks(found, plan["budgets"], plan)
    rows = play_all(todo, plan["jobs"], log, earlier, play=plan["play"], progress=plan.get("progress", True))
    payload = summarise(rows, found, plan)
    results.add("risk_budget.json", json.dumps(payload, indent=2).encode())
    results.add("risk_budget.md", table(payload).encode())
    results.add("risk_budget.png", lambda handle: plot(payload, handle), optional=True)
    return payload


def table(payload: dict[str, Any]) -> str:
    """The Markdown table of every row: the hazard rate with its interval against p, goal rate, return."""
    lines = [
        f"Episode hazard rate (Clopper-Pearson, {payload['confidence']:.5f} per row: 95 % over all "
        f"{len(payload['rows'])} rows together).",
        "",
        "| world | shield | p (δ = 1 − p) | proposer | episodes | hazard rate [interval] | within p | goal rate | return |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in payload["rows"]:
        level = "–" if r["shield"] == "exact" else f"{r['p']:g}"
        lines.append(
            f"| {r['world']} | {r['shield']} | {level} | {r['proposer']} | {r['episodes']} | "
            f"{r['rate']:.4f} [{r['low']:.4f}, {r['high']:.4f}] | {'yes' if r['within'] else '**no**'} | "
            f"{r['goal_rate']:.3f} | {r['mean_return']:.3f} |"
        )
    return "\n".join(lines) + "\n"


def plot(payload: dict[str, Any], handle: Any) -> None:
    """Hazard rate against p, one panel per proposer, the budget and δ-shields per world, the diagonal drawn."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [r for r in payload["rows"] if r["shield"] != "exact"]
    proposers = [p for p in PROPOSERS if any(r["proposer"] == p for r in rows)]
    names = list(dict.fromkeys(r["world"] for r in rows))
    colours = dict(zip(names, plt.get_cmap("tab10").colors))
    fig, axes = plt.subplots(1, len(proposers), figsize=(3.6 * len(proposers), 4.2), sharey=True, squeeze=False)
    budgets = sorted({r["p"] for r in rows})
    for ax, proposer in zip(axes[0], proposers):
        _panel(ax, [r for r in rows if r["proposer"] == proposer], budgets, colours)
        ax.set_title(f"{proposer}")
    axes[0][0].set_ylabel("episode hazard rate (95 % Bonferroni)")
    handles = [plt.Line2D([], [], color=colours[n], lw=2) for n in names]
    handles += [plt.Line2D([], [], color="grey", ls=s, marker=m) for s, m in (("-", "o"), ("--", "x"))]
    axes[0][-1].legend(handles, names + ["budget shield", "δ-shield"], fontsize=6)
    fig.suptitle("Episode hazard rate against the risk budget p (solid) and the per-decision δ-shield (dashed)")
    fig.tight_layout()
    fig.savefig(handle, format="png", dpi=110)
    plt.close(fig)


def _panel(ax: Any, rows: list[dict[str, Any]], budgets: list[float], colours: dict[str, Any]) -> None:
    """One proposer's panel: each world's hazard rates against p with their intervals, budget and δ-shield."""
    ax.plot(budgets, budgets, color="black", lw=1.2, ls=":", label="hazard rate = p")
    for shield, style in (("budget", "-o"), ("delta", "--x")):
        for name, colour in colours.items():
            mine = [r for r in rows if (r["shield"], r["world"]) == (shield, name)]
            if not mine:
                continue
            rates = np.array([r["rate"] for r in mine])
            err = np.array([rates - [r["low"] for r in mine], [r["high"] for r in mine] - rates])
            ax.errorbar([r["p"] for r in mine], rates, yerr=err, fmt=style, ms=4, lw=1, capsize=2, color=colour)
    ax.set_xscale("log")
    ax.set_xlim(0.7 * min(budgets), 1.4 * max(budgets))
    ax.set_yscale("symlog", linthresh=0.01)
    ax.set_xlabel("p (δ-shield: δ = 1 − p)")
    ax.grid(alpha=0.3)


def arguments(argv: list[str] | None) -> Any:
    """The parsed command line."""
    parser = command_parser("risk-budget", __doc__)
    parser.add_argument("--smoke", action="store_true", help="one 8x8 map, random and adversarial, 100 episodes")
    parser.add_argument(
        "--episodes", type=positive_int, default=None, help="episodes a random/adversarial setting (200)"
    )
    parser.add_argument(
        "--learner-episodes", type=positive_int, default=None, help="episodes a Q-learning/Dyna-Q setting (100)"
    )
    parser.add_argument("--dqn-episodes", type=positive_int, default=20, help="episodes a DQN setting (default 20)")
    parser.add_argument("--sizes", type=comma_list(positive_int, "sizes"), default=None, help="lake sizes (8,12,16)")
    parser.add_argument("--maps", type=positive_int, default=None, help="lakes of each size (default 2)")
    parser.add_argument("--no-cliff", action="store_true", help="leave out the slippery CliffWalking")
    parser.add_argument(
        "--budgets", type=comma_list(probability, "budgets"), default=BUDGETS, help="risk budgets (0.01,0.1,0.3)"
    )
    parser.add_argument(
        "--proposers", type=comma_list(_proposer, "proposers"), default=None, help=f"of {','.join(PROPOSERS)}"
    )
    parser.add_argument("--jobs", type=positive_int, default=1, help="worker processes (default 1)")
    parser.add_argument("--log", type=Path, default=None, help="append every finished row to this JSON-lines file")
    parser.add_argument("--resume", type=Path, default=None, help="reuse the matching rows of this log")
    parser.add_argument("--no-play", action="store_true", help="with --resume: only the rows the log has")
    parser.add_argument(
        "--out",
        type=output_path,
        default=DEFAULT_OUT,
        help="output folder (default: runs/risk_budget under the current directory)",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress lines")
    add_memory_budget(parser)
    args = parser.parse_args(argv)
    check_budgets(parser, args, {})
    return parser, args


def _proposer(text: str) -> str:
    if text not in PROPOSERS:
        raise ValueError(f"unknown proposer {text!r}; expected one of {', '.join(PROPOSERS)}")
    return text


def _plan(args: Any) -> dict[str, Any]:
    """What to run, from the command line (``--smoke``: one 8x8 map, random and adversarial, 100 episodes)."""
    smoke = args.smoke
    return {
        "sizes": args.sizes or ((8,) if smoke else SIZES),
        "maps": args.maps or (1 if smoke else 2),
        "cliff": not (args.no_cliff or smoke),
        "budgets": args.budgets,
        "proposers": args.proposers or (("random", "adversarial") if smoke else PROPOSERS),
        "episodes": args.episodes or (100 if smoke else 200),
        "learner_episodes": args.learner_episodes or 100,
        "dqn_episodes": args.dqn_episodes,
        "jobs": args.jobs,
        "play": not args.no_play,
        "progress": not args.no_progress,
        "max_steps": MAX_STEPS,
    }


def main(argv: list[str] | None = None) -> int:
    parser, args = arguments(argv)
    plan = _plan(args)
    command = " ".join(["shieldgame risk-budget", *(sys.argv[1:] if argv is None else argv)])
    results = ResultSet(args.out, "risk_budget", command=command, files=FILES, options=plan)
    try:
        results.prepare()
    except (ResultSetError, ValueError) as err:
        parser.error(f"--out {str(args.out)!r}: {err}")
    with results:
        payload = experiment(plan, results, log=args.log, resume=args.resume)
        manifest = results.commit()
    print(table(payload), end="")
    print(f"risk-budget: wrote {', '.join(str(p) for p in results.paths)} and {manifest}")
    # the budget's promise (and the exact shield's) is the one to hold; the δ-shield promises nothing per episode
    return 0 if all(r["within"] for r in payload["rows"] if r["shield"] != "delta") else 1


if __name__ == "__main__":
    raise SystemExit(main())
