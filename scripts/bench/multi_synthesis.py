"""The ``multi-synthesis`` section: centralized and factored joint controllers for several learners, time and memory."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from . import registry
from .fixtures import multi_world
from .registry import section
from .timing import median_seconds

#: (structure, k, side) of the multi-synthesis table
MULTI_SYNTHESIS_CASES = [("centralized", 2, 8), ("centralized", 3, 8)] + [("factored", k, 16) for k in range(2, 9)]
MULTI_SYNTHESIS_TARGETS = {"centralized_k3_8x8_seconds": 2.0, "factored_k8_16x16_seconds": 1.0}


def plot_multi_synthesis(rows: list[dict[str, Any]], path: Path) -> None:
    """Synthesis time and peak memory against k, one line per structure, with the targets, saved to ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_time, ax_mem) = plt.subplots(1, 2, figsize=(10, 4))
    for structure, marker in (("centralized", "o"), ("factored", "s")):
        mine = [r for r in rows if r["structure"] == structure]
        label = f"{structure} ({mine[0]['side']}x{mine[0]['side']})"
        ax_time.plot([r["k"] for r in mine], [r["seconds_median"] for r in mine], marker=marker, label=label)
        ax_mem.plot([r["k"] for r in mine], [r["peak_mib"] for r in mine], marker=marker, label=label)
    ax_time.axhline(
        MULTI_SYNTHESIS_TARGETS["centralized_k3_8x8_seconds"],
        color="C0",
        ls=":",
        lw=1,
        label="target centralized k=3 (2 s)",
    )
    ax_time.axhline(
        MULTI_SYNTHESIS_TARGETS["factored_k8_16x16_seconds"],
        color="C1",
        ls=":",
        lw=1,
        label="target factored k=8 (1 s)",
    )
    for ax, what in ((ax_time, "synthesis time, median (s)"), (ax_mem, "peak memory during synthesis (MiB)")):
        ax.set_yscale("log")
        ax.set_xlabel("learners k")
        ax.set_ylabel(what)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("Joint controller synthesis against the number of learners")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


@section("multi-synthesis")
def bench_multi_synthesis(quick: bool) -> dict[str, Any]:
    """Centralized (k = 2, 3 on 8x8) and factored (k = 2..8 on 16x16) joint controller synthesis: time and memory."""
    import tracemalloc

    from shieldgame.joint_controller import controller_for

    repeats = 3 if quick else 7
    controller_for(multi_world(4, 2), "centralized")  # compile (or load from the cache) outside the timings
    controller_for(multi_world(4, 2), "factored")
    rows = []
    for structure, k, side in MULTI_SYNTHESIS_CASES:
        world = multi_world(side, k)
        seconds, times, ctrl = median_seconds(lambda: controller_for(world, structure), repeats)
        tracemalloc.start()
        controller_for(world, structure)
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        rows.append(
            {
                "structure": structure,
                "k": k,
                "side": side,
                "cells": side * side,
                "T": ctrl.horizon,
                "joint_states": (side * side + 1) ** k if structure == "centralized" else None,
                "seconds_median": seconds,
                "seconds_min": min(times),
                "table_mib": ctrl.nbytes / 2**20,
                "peak_mib": peak / 2**20,
            }
        )
    centralized = next(r for r in rows if (r["structure"], r["k"]) == ("centralized", 3))
    factored = next(r for r in rows if (r["structure"], r["k"]) == ("factored", 8))
    figure = registry.FIGURES_DIR / "multi_synthesis.png"
    plot_multi_synthesis(rows, figure)
    return {
        "repeats": repeats,
        "rows": rows,
        "figure": str(figure),
        **MULTI_SYNTHESIS_TARGETS,
        "centralized_k3_8x8_median": centralized["seconds_median"],
        "factored_k8_16x16_median": factored["seconds_median"],
        "meets_centralized_target": centralized["seconds_median"]
        < MULTI_SYNTHESIS_TARGETS["centralized_k3_8x8_seconds"],
        "meets_factored_target": factored["seconds_median"] < MULTI_SYNTHESIS_TARGETS["factored_k8_16x16_seconds"],
    }
