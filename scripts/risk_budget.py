"""Episode risk budgets on slippery FrozenLake: the episode hazard rate against p, beside the per-decision δ-shield.

    shieldgame risk-budget                    # 8, 12, 16; p in 0.01, 0.1, 0.3; into runs/risk_budget/
    shieldgame risk-budget --smoke            # one 8x8 map, 200 episodes a setting (a minute)
    shieldgame risk-budget --out results/risk_budget    # the committed set

For each map size, the map is the first gymnasium ``generate_random_map``
(p = 0.8 frozen) from seed 1000 on whose least achievable risk at the start
is at most 0.01, so every budget is feasible there (the seeds below 1000 are
the tests'). Each episode is a real ``FrozenLake-v1`` episode (slippery,
200 steps at most) through ``ShieldedEnv``:

* ``budget``: ``ShieldedEnv(arena, risk_budget=p)``, P(the episode ever
  enters a hole) <= p (:mod:`shieldgame.risk_budget`);
* ``delta``: the fallback shield over ``ProbabilisticController`` with
  δ = 1 - p and H = ∞, the per-decision guarantee at the same level;
* ``exact``: the fallback shield over the exact controller, on the maps
  whose start is in dom(C_0) (least risk 0 there).

Proposers: ``random`` (uniform) and ``adversarial`` (the allowed action of
least value: the riskiest the shield lets through). Reported per setting:
the episode hazard rate with its Clopper-Pearson interval, Bonferroni-
corrected over every row of the table (95 % together), the goal rate and
the mean return. Writes ``risk_budget.json``, ``risk_budget.md`` and
``risk_budget.png`` (hazard rate against p, the diagonal drawn) as one
result set.
"""

from __future__ import annotations

import json
import math
import sys
import time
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

DEFAULT_OUT = Path("runs") / "risk_budget"
FILES = ["risk_budget.json", "risk_budget.md", "risk_budget.png"]
SIZES = (8, 12, 16)
BUDGETS = (0.01, 0.1, 0.3)
PROPOSERS = ("random", "adversarial")
SHIELDS = ("budget", "delta", "exact")
MAX_STEPS = 200
FIRST_MAP_SEED = 1000
#: a map is taken when its least achievable risk at the start is at most this (every budget is feasible)
MAP_RISK = 0.01


def pick_map(size: int, tries: int = 200) -> tuple[int, list[str], float]:
    """(seed, map, least risk at the start) of the first random map from seed 1000 with least risk <= 0.01."""
    from gymnasium.envs.toy_text.frozen_lake import generate_random_map

    for seed in range(FIRST_MAP_SEED, FIRST_MAP_SEED + tries):
        desc = generate_random_map(size=size, p=0.8, seed=seed)
        least = RiskBudgetController.for_arena(lake(desc), 1.0).least_risk(0)
        if least <= MAP_RISK:
            return seed, desc, least
    raise RuntimeError(
        f"no {size}x{size} map among seeds {FIRST_MAP_SEED}..{FIRST_MAP_SEED + tries - 1} "
        f"has a least risk <= {MAP_RISK} at the start"
    )


def lake(desc: list[str]) -> ToyTextArena:
    """The slippery lake ``desc``, episodes of at most ``MAX_STEPS`` steps."""
    return ToyTextArena("FrozenLake-v1", desc=desc, is_slippery=True, max_episode_steps=MAX_STEPS)


def view(desc: list[str], shield: str, p: float) -> tuple[ShieldedEnv, Any]:
    """The shielded view of one setting and the adversary's reading of it: ``values(env) -> (allowed, values)``."""
    arena = lake(desc)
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


def run_setting(desc: list[str], shield: str, p: float, proposer: str, episodes: int, seed: int) -> dict[str, Any]:
    """Play ``episodes`` episodes of one setting; its counts and time."""
    env, values = view(desc, shield, p)
    rng = np.random.default_rng(seed)
    hazards = goals = steps = 0
    returns = []
    start = time.perf_counter()
    for episode in range(episodes):
        env.reset(seed=seed * 1_000_003 + episode)
        total = 0.0
        while True:
            if proposer == "adversarial":
                allowed, vals = values(env)
                choice = np.flatnonzero(allowed)
                action = int(choice[np.argmin(vals[choice])])
            else:
                action = int(rng.integers(env.action_space.n))
            _, reward, terminated, truncated, info = env.step(action)
            total += reward
            steps += 1
            if terminated or truncated:
                hazards += bool(info["collision"])
                goals += bool(info["goal"])
                break
        returns.append(total)
    env.close()
    return {
        "episodes": episodes,
        "hazards": hazards,
        "goals": goals,
        "steps": steps,
        "mean_return": float(np.mean(returns)),
        "seconds": time.perf_counter() - start,
    }


def settings(budgets: tuple[float, ...], desc: list[str]) -> list[tuple[str, float]]:
    """(shield, p) pairs: every budget for the budget and δ-shields, one exact row (p = 0) where the start is in dom(C_0)."""
    exact = SafetyController.for_arena(lake(desc)).in_domain(0, 0)
    return [(shield, p) for shield in ("budget", "delta") for p in budgets] + ([("exact", 0.0)] if exact else [])


def experiment(
    sizes: tuple[int, ...], budgets: tuple[float, ...], episodes: int, results: ResultSet, progress: bool = True
) -> dict[str, Any]:
    """Every setting on every map size; the rows with their Bonferroni-corrected intervals, written to ``results``."""
    rows = []
    maps = {}
    for size in sizes:
        seed, desc, least = pick_map(size)
        maps[size] = {"seed": seed, "map": desc, "least_risk": least}
        for shield, p in settings(budgets, desc):
            for proposer in PROPOSERS:
                row = {
                    "size": size,
                    "map_seed": seed,
                    "shield": shield,
                    "p": p,
                    "proposer": proposer,
                    **run_setting(desc, shield, p, proposer, episodes, seed=len(rows)),
                }
                rows.append(row)
                if progress:
                    print(
                        f"{size}x{size} {shield} p={p} {proposer}: {row['hazards']}/{episodes} hazards "
                        f"({row['seconds']:.1f} s)",
                        flush=True,
                    )
    confidence = 1.0 - 0.05 / len(rows)
    for row in rows:
        row["rate"] = row["hazards"] / row["episodes"]
        row["low"], row["high"] = clopper_pearson(row["hazards"], row["episodes"], confidence)
        row["within"] = row["low"] <= row["p"]
        row["goal_rate"] = row["goals"] / row["episodes"]
    payload = {"maps": maps, "confidence": confidence, "episodes": episodes, "rows": rows}
    results.add("risk_budget.json", json.dumps(payload, indent=2).encode())
    results.add("risk_budget.md", table(payload).encode())
    results.add("risk_budget.png", lambda handle: plot(payload, handle), optional=True)
    return payload


def table(payload: dict[str, Any]) -> str:
    """The Markdown table of every row: the hazard rate with its interval against p, goal rate, return."""
    lines = [
        f"Episode hazard rate (Clopper-Pearson, {payload['confidence']:.5f} per row: 95 % over all "
        f"{len(payload['rows'])} rows together), {payload['episodes']} episodes a row.",
        "",
        "| map | shield | p (δ = 1 − p) | proposer | hazard rate [interval] | within p | goal rate | return |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in payload["rows"]:
        level = "–" if r["shield"] == "exact" else f"{r['p']:g}"
        lines.append(
            f"| {r['size']}x{r['size']} (seed {r['map_seed']}) | {r['shield']} | {level} | {r['proposer']} | "
            f"{r['rate']:.4f} [{r['low']:.4f}, {r['high']:.4f}] | {'yes' if r['within'] else '**no**'} | "
            f"{r['goal_rate']:.3f} | {r['mean_return']:.3f} |"
        )
    return "\n".join(lines) + "\n"


def plot(payload: dict[str, Any], handle: Any) -> None:
    """Hazard rate against p, one panel per proposer, the budget and δ-shields per map size, the diagonal drawn."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(PROPOSERS), figsize=(11, 4.4), sharey=True)
    budgets = sorted({r["p"] for r in payload["rows"] if r["shield"] != "exact"})
    for ax, proposer in zip(axes, PROPOSERS):
        ax.plot([0, max(budgets)], [0, max(budgets)], color="grey", lw=1, ls=":", label="hazard rate = p")
        for shield, style in (("budget", "-o"), ("delta", "--s")):
            for size in sorted({r["size"] for r in payload["rows"]}):
                rows = [
                    r for r in payload["rows"] if (r["shield"], r["size"], r["proposer"]) == (shield, size, proposer)
                ]
                rates = np.array([r["rate"] for r in rows])
                err = np.array([[r["rate"] - r["low"] for r in rows], [r["high"] - r["rate"] for r in rows]])
                ax.errorbar(
                    [r["p"] for r in rows], rates, yerr=err, fmt=style, ms=4, capsize=3, label=f"{shield} {size}x{size}"
                )
        ax.set_title(f"{proposer} proposer")
        ax.set_xlabel("risk budget p (δ-shield: δ = 1 − p)")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("episode hazard rate")
    axes[-1].legend(fontsize=7)
    fig.suptitle("Slippery FrozenLake: episode risk budget vs the per-decision δ-shield")
    fig.tight_layout()
    fig.savefig(handle, format="png", dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = command_parser("risk-budget", __doc__)
    parser.add_argument("--smoke", action="store_true", help="one 8x8 map, 200 episodes a setting")
    parser.add_argument("--episodes", type=positive_int, default=None, help="episodes a setting (default 2000)")
    parser.add_argument(
        "--sizes", type=comma_list(positive_int, "sizes"), default=None, help="map sizes (default 8,12,16)"
    )
    parser.add_argument(
        "--budgets",
        type=comma_list(probability, "budgets"),
        default=BUDGETS,
        help="risk budgets p (default 0.01,0.1,0.3)",
    )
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
    sizes = args.sizes or ((8,) if args.smoke else SIZES)
    episodes = args.episodes or (200 if args.smoke else 2000)
    command = " ".join(["shieldgame risk-budget", *(sys.argv[1:] if argv is None else argv)])
    results = ResultSet(
        args.out,
        "risk_budget",
        command=command,
        files=FILES,
        options={"sizes": sizes, "budgets": args.budgets, "episodes": episodes},
    )
    try:
        results.prepare()
    except (ResultSetError, ValueError) as err:
        parser.error(f"--out {str(args.out)!r}: {err}")
    with results:
        payload = experiment(sizes, args.budgets, episodes, results, progress=not args.no_progress)
        manifest = results.commit()
    print(table(payload), end="")
    print(f"risk-budget: wrote {', '.join(str(p) for p in results.paths)} and {manifest}")
    # the budget's promise (and the exact shield's) is the one to hold; the δ-shield promises nothing per episode
    return 0 if all(r["within"] for r in payload["rows"] if r["shield"] != "delta") else 1


if __name__ == "__main__":
    raise SystemExit(main())
