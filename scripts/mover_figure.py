"""The mover experiment as a figure: success, collisions and stuck per method, one panel per world and mover.

    shieldgame movers table ...                       # writes movers.png beside movers.json
    python -m shieldgame.scripts.mover_figure results/movers/movers.json docs/img/movers.png

Each bar is one method's runs split into the three outcomes (they add up to
100 %); the chasing mover's panel shows where the fallback shield stops and
the predictive shield still reaches the goal.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import IO, Any

#: the outcomes a run ends in, drawn bottom to top, with their colours
OUTCOMES = (("success", "#2e7d32"), ("collisions", "#c62828"), ("stuck", "#9e9e9e"))


def figure(rows: dict[str, dict[str, Any]], target: Path | IO[bytes]) -> Path | IO[bytes]:
    """Draw ``rows`` (``movers.json``'s, keyed ``world/mover/method``) as a PNG into ``target`` (a path or a file)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cases: dict[str, list[tuple[str, dict[str, Any]]]] = {}
    for key, row in rows.items():
        world, mover, method = key.split("/")
        cases.setdefault(f"{world}, {mover} mover", []).append((method, row))
    fig, axes = plt.subplots(1, len(cases), figsize=(4.2 * len(cases), 4.0), sharey=True, squeeze=False)
    for ax, (title, methods) in zip(axes[0], cases.items()):
        names = [m for m, _ in methods]
        bottom = [0.0] * len(methods)
        for outcome, colour in OUTCOMES:
            heights = [100 * r[outcome] for _, r in methods]
            ax.bar(names, heights, bottom=bottom, color=colour, label=outcome)
            bottom = [b + h for b, h in zip(bottom, heights)]
        ax.set_title(title, fontsize=10)
        ax.tick_params(axis="x", labelrotation=60, labelsize=8)
    axes[0][0].set_ylabel("runs (%)")
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="upper center", ncol=len(OUTCOMES), fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0, 1, 0.93))
    if isinstance(target, Path):
        target.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(target, format="png", dpi=110)
    plt.close(fig)
    return target


def main(argv: list[str] | None = None) -> int:
    """``python -m shieldgame.scripts.mover_figure MOVERS_JSON PNG``: the figure of a saved mover table."""
    args = list(sys.argv[1:] if argv is None else argv)
    if len(args) != 2:
        print("usage: python -m shieldgame.scripts.mover_figure MOVERS_JSON PNG", file=sys.stderr)
        return 2
    rows = json.loads(Path(args[0]).read_text())["rows"]
    print(f"wrote {figure(rows, Path(args[1]))}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
