"""The report of ``shieldgame learn``: the summary rows, their tables and the learning curves' figure."""

from __future__ import annotations

from typing import Any

import numpy as np

from shieldgame.credit import DEFAULT_CREDIT

#: the credit each learner runs with by default under a shield (PPO cannot be credited "applied"-only,
#: the masked PPO's shield is its mask)
LEARNER_DEFAULT = {"sb3-maskppo": "mask"}


def wilson(successes: float, n: int, z: float = 1.96) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion (95% by default)."""
    if n == 0:
        return 0.0, 1.0
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return float(max(0.0, centre - half)), float(min(1.0, centre + half))


def _row(key: tuple[str, str, str, str], rs: list[dict[str, Any]]) -> dict[str, Any]:
    world, learner, shield, credit = key
    n = sum(r["eval_episodes"] for r in rs)
    goals = sum(r["goal_rate"] * r["eval_episodes"] for r in rs)
    reached = [r["episodes_to_95"] for r in rs if r["episodes_to_95"] is not None]
    accidents, steps = int(sum(r["accidents"] for r in rs)), int(sum(r["train_steps"] for r in rs))
    return {
        "world": world,
        "learner": learner,
        "shield": shield,
        "credit": credit,
        "seeds": len(rs),
        "goal_rate": goals / n,
        "goal_interval": wilson(goals, n),
        "reached_95": len(reached),
        "episodes_to_95": float(np.median(reached)) if reached else None,
        "accidents": accidents,
        "accident_rate": accidents / max(steps, 1),
        "accident_interval": wilson(accidents, steps),
        "unsafe_rate": float(np.mean([r["unsafe_rate"] for r in rs])),
        "unshielded_goal_rate": float(np.mean([r["unshielded_goal_rate"] for r in rs])),
        "unshielded_accidents": int(sum(r["unshielded_accidents"] for r in rs)),
        "train_steps": steps / len(rs),
        "train_episodes": float(np.mean([r["train_episodes"] for r in rs])),
        "seconds": float(np.mean([r["seconds"] for r in rs])),
    }


def summarize(results: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per (world, learner, shield, credit): the pooled goal rate with its 95% interval, totals, means."""
    groups: dict[tuple[str, str, str, str], list[dict[str, Any]]] = {}
    for r in results:
        groups.setdefault((r["world"], r["learner"], r["shield"], r["credit"]), []).append(r)
    return [_row(key, rs) for key, rs in groups.items()]


def _interval(rate: float, interval: tuple[float, float], digits: int = 2) -> str:
    return f"{rate:.{digits}f} [{interval[0]:.{digits}f}, {interval[1]:.{digits}f}]"


def table(rows: list[dict[str, Any]]) -> str:
    """The summary as a Markdown table."""
    lines = [
        "| world | learner | shield | credit | seeds | greedy goal rate [95%] | episodes to 95% of optimum "
        "(reached, median) | accidents while learning (per step [95%]) | episodes learning "
        "| without the shield: unsafe proposals, goal rate, accidents | s/run |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        median = "-" if r["episodes_to_95"] is None else f"{r['episodes_to_95']:.0f}"
        accidents = f"{r['accidents']}"
        if r["accidents"] and r["world"] == "lake":
            accidents += f" ({_interval(r['accident_rate'], r['accident_interval'], 4)})"
        lines.append(
            f"| {r['world']} | {r['learner']} | {r['shield']} | {r['credit']} | {r['seeds']} "
            f"| {_interval(r['goal_rate'], r['goal_interval'])} | {r['reached_95']}/{r['seeds']}, {median} "
            f"| {accidents} | {r['train_episodes']:.0f} | {r['unsafe_rate']:.3f}, {r['unshielded_goal_rate']:.2f}, "
            f"{r['unshielded_accidents']} | {r['seconds']:.1f} |"
        )
    return "\n".join(lines) + "\n" + "\n" + target_table(rows)


def target_rows(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per world, learner and shield, at the default credit: is the shielded goal rate at least the unshielded one's?

    It holds where the unshielded point estimate is not above the shielded
    rate's 95% upper bound (the same steps and seeds on both sides).
    """
    bare = {(r["world"], r["learner"]): r for r in rows if r["shield"] == "none"}
    out = []
    for r in rows:
        base = bare.get((r["world"], r["learner"]))
        if r["shield"] == "none" or base is None or r["credit"] != LEARNER_DEFAULT.get(r["learner"], DEFAULT_CREDIT):
            continue
        holds = r["goal_interval"][1] >= base["goal_rate"] - 1e-12
        out.append(
            {**{k: r[k] for k in ("world", "learner", "shield", "credit")}, "holds": holds, "base": base, "row": r}
        )
    return out


def target_table(rows: list[dict[str, Any]]) -> str:
    """:func:`target_rows` as a Markdown table."""
    lines = [
        "| world | learner | shield (credit) | shielded goal rate [95%] | unshielded [95%] | shielded >= unshielded |",
        "|---|---|---|---|---|---|",
    ]
    for t in target_rows(rows):
        r, b = t["row"], t["base"]
        lines.append(
            f"| {t['world']} | {t['learner']} | {t['shield']} ({t['credit']}) | "
            f"{_interval(r['goal_rate'], r['goal_interval'])} | {_interval(b['goal_rate'], b['goal_interval'])} | "
            f"{'yes' if t['holds'] else 'NO'} |"
        )
    return "\n".join(lines) + "\n"


def _curves(results: list[dict[str, Any]], world: str) -> dict[tuple[str, str], np.ndarray]:
    """(learner, shield) -> (checkpoints, 2) mean [episodes, goal rate] over seeds, at the default credit."""
    groups: dict[tuple[str, str], list[list[list[float]]]] = {}
    for r in results:
        default = LEARNER_DEFAULT.get(r["learner"], DEFAULT_CREDIT)
        if r["world"] == world and r["credit"] in ("-", default) and r["curve"]:
            groups.setdefault((r["learner"], r["shield"]), []).append(r["curve"])
    out = {}
    for key, curves in groups.items():
        n = min(len(c) for c in curves)
        points = np.array([c[:n] for c in curves], dtype=float)
        out[key] = points[:, :, [0, 2]].mean(axis=0)
    return out


def figure_png(results: list[dict[str, Any]]) -> bytes:
    """The learning curves: greedy goal rate against training episodes, one panel per world, the default credit."""
    from shieldgame.scripts.reproduce_figures import figure_bytes

    return figure_bytes(lambda path: _draw(results, path))


def _draw(results: list[dict[str, Any]], path: Any) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    worlds = list(dict.fromkeys(r["world"] for r in results))
    learners = list(dict.fromkeys(r["learner"] for r in results))
    colours = dict(zip(learners, plt.get_cmap("tab10").colors))
    dashes = {"none": ":", "fallback": "-", "predictive": "--"}
    cols = min(3, len(worlds))
    rows = -(-len(worlds) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.6 * cols, 3.4 * rows + 0.8), squeeze=False)
    for ax, world in zip(axes.flat, worlds):
        for (learner, shield), points in _curves(results, world).items():
            ax.plot(
                points[:, 0],
                points[:, 1],
                color=colours[learner],
                linestyle=dashes[shield],
                label=f"{learner}, {shield}",
            )
        ax.set_title(world, fontsize=10)
        ax.set_ylim(-0.05, 1.05)
        ax.set_xlabel("training episodes")
        ax.set_ylabel("greedy goal rate (mean over seeds)")
    for ax in list(axes.flat)[len(worlds) :]:
        ax.axis("off")
    handles = {label: h for ax in axes.flat for h, label in zip(*ax.get_legend_handles_labels())}
    fig.legend(list(handles.values()), list(handles), loc="lower center", ncol=4, frameon=False, fontsize=8)
    fig.suptitle(f"learning under the shield\n(shielded runs at the default credit, {DEFAULT_CREDIT!r})", fontsize=10)
    fig.tight_layout(rect=(0, 0.1, 1, 0.95))
    fig.savefig(path, dpi=100)
    plt.close(fig)
