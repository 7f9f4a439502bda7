"""The reproduction's figures: trajectories (the paper's Figures 3-4), decision time against N, the sweep.

Each ``plot_*`` draws from the runs (:mod:`shieldgame.scripts.reproduce_runs`)
or the table (:mod:`shieldgame.scripts.reproduce_report`) into a PNG file;
:func:`figure_bytes` gives a figure as bytes, so the command line writes
every output at the very end, atomically.
"""

from __future__ import annotations

import itertools
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from shieldgame import arenas
from shieldgame.metrics import RunOutcome, loop_cells
from shieldgame.scripts.reproduce_report import LABELS
from shieldgame.scripts.reproduce_runs import (
    DEFAULT_EPSILON,
    DEFAULT_K,
    DEFAULT_TOLERANCE,
    METHODS,
    Settings,
    SweepSettings,
    arena_key,
    derived_seed,
    method_key,
    start_cells,
    sweep_key,
)

__all__ = [
    "COLORS",
    "plot_trajectories",
    "plot_decision_time",
    "plot_sweep",
    "figure_bytes",
    "episode_page",
    "figure_start",
    "PAGE_METHODS",
]

#: Colours follow the paper's text where it names them (blue Dyna-Q, yellow
#: retrained, green fallback, red N=0, purple N=1).
COLORS: dict[str, str] = {
    "dyna-q": "tab:blue",
    "retrained-dyna-q": "gold",
    "fallback-shield": "tab:green",
    "predictive-n0": "tab:red",
    "predictive-n1": "tab:purple",
    "predictive-n2": "tab:orange",
    "optimal": "black",
    "predictive-n1-qnetwork": "tab:cyan",
}


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _draw_arena(ax: Any, arena: Any) -> None:
    from matplotlib.patches import Rectangle

    rows, cols = arena.rows, arena.cols
    hazards = np.asarray(arena.hazards(0), dtype=bool)
    gates = dict(arena.gate_open)
    starts = set(int(s) for s in arena.start_cells)
    goal = np.asarray(arena.goal_mask, dtype=bool)
    walls = np.asarray(arena.wall_mask, dtype=bool)
    for cell in range(rows * cols):
        r, c = divmod(cell, cols)
        color = "#eeeeee"
        if cell in starts:
            color = "#96befa"
        if goal[cell]:
            color = "#3caf4b"
        if hazards[cell]:
            color = "#d72828"
        if cell in gates:
            color = "#7d238c"
        if walls[cell]:
            color = "#2d2d37"
        ax.add_patch(Rectangle((c - 0.5, r - 0.5), 1, 1, facecolor=color, edgecolor="#bbbbbb", lw=0.8, zorder=0))
        label = str(cell + 1) + (f"\nopen t≥{gates[cell]}" if cell in gates else "")
        ax.text(c - 0.42, r - 0.42, label, fontsize=5.5, va="top", ha="left", color="#555555", zorder=1)
    ax.set_xlim(-0.5, cols - 0.5)
    ax.set_ylim(rows - 0.5, -0.5)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])


def _goal_distances(cells: np.ndarray, goal_cells: np.ndarray, cols: int) -> np.ndarray:
    """The Manhattan distance from each of ``cells`` to the nearest goal cell."""
    return np.array(
        [
            min(
                abs(divmod(int(s), cols)[0] - divmod(int(g), cols)[0])
                + abs(divmod(int(s), cols)[1] - divmod(int(g), cols)[1])
                for g in goal_cells
            )
            for s in cells
        ]
    )


def _draw_run(left: Any, right: Any, test: Any, m: str, o: RunOutcome, off: float) -> None:
    """One method's run: its path over the arena (``left``, shifted by ``off``) and its distance to goal (``right``)."""
    cells = np.asarray(o.path)
    r, c = np.divmod(cells, test.cols)
    style = "--" if m == "optimal" else "-"
    left.plot(
        c + off,
        r + off,
        style,
        color=COLORS[m],
        lw=1.8,
        alpha=0.9,
        zorder=3,
        label=f"{LABELS[m]}: {o.steps} steps" + (" collision" if o.collisions else " stuck" if o.stuck else ""),
    )
    for cell in loop_cells(o.path, min_returns=2):
        rr, cc = divmod(cell, test.cols)
        left.plot(cc + off, rr + off, "x", color="red", ms=9, mew=2.2, zorder=5)
    if o.collisions:
        left.plot(c[-1], r[-1], "*", color="black", ms=16, zorder=6)
    elif o.stuck:
        left.plot(c[-1] + off, r[-1] + off, "s", mfc="none", mec=COLORS[m], ms=10, mew=2, zorder=6)
    dist = _goal_distances(cells, np.flatnonzero(test.goal_mask), test.cols)
    right.plot(np.arange(len(dist)), dist + off * 0.5, style, color=COLORS[m], lw=1.8, label=LABELS[m])
    if o.collisions:
        right.plot(len(dist) - 1, dist[-1], "*", color="black", ms=14)


def plot_trajectories(name: str, runs: dict[str, list[RunOutcome]], path: Path, seed_label: int) -> None:
    """Figures 3/4: one representative run per method over the test arena, and distance to goal over time.

    The representative start is the first paper start cell (in order) from
    which unshielded Dyna-Q collided in the first seed (the scenario of the
    paper's figures), else the first start; every method is shown from it,
    first seed. Loops (cells returned to at least twice) are red crosses,
    collisions black stars, a stuck run's last cell a square.
    """
    plt = _pyplot()
    test = arenas.make(name, phase="test")
    starts = start_cells(name)
    first = {m: {o.start: o for o in runs[m][: len(starts)]} for m in METHODS if runs[m]}
    start = figure_start(name, runs)
    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 5), gridspec_kw={"width_ratios": [1, 1.25]})
    _draw_arena(left, test)
    shown = [m for m in METHODS if m in first and start in first[m]]
    offsets = np.linspace(-0.22, 0.22, len(shown))
    for off, m in zip(offsets, shown):
        _draw_run(left, right, test, m, first[m][start], off)
    left.plot([], [], "x", color="red", ms=9, mew=2.2, label="loop (cell revisited twice)")
    left.plot([], [], "*", color="black", ms=12, label="collision")
    left.set_title(f"{name} (test), start cell {arenas.cell_to_paper(start)}, seed {seed_label}", fontsize=9)
    left.legend(loc="upper center", bbox_to_anchor=(0.5, -0.02), fontsize=7, ncol=2, frameon=False)
    right.set_xlabel("time step")
    right.set_ylabel("Manhattan distance to the goal")
    right.set_title("distance to goal over time (star: collision)", fontsize=9)
    right.grid(alpha=0.3)
    right.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=130, bbox_inches="tight")
    plt.close(fig)


def log_scale_where_possible(ax: Any) -> None:
    """A log y axis if every finite value drawn on ``ax`` is positive, else linear.

    Decision times can be 0 (a world where no step planned, or a timer's
    resolution); a log axis over them fails in ``savefig`` ("Data cannot be
    log-scaled"), after the whole run. Constant data is fine either way.
    """
    ys = [np.asarray(line.get_ydata(), dtype=float) for line in ax.get_lines()]
    values = np.concatenate([y[np.isfinite(y)] for y in ys]) if ys else np.zeros(0)
    if len(values) and (values > 0).all():
        ax.set_yscale("log")


def plot_decision_time(settings: Settings, result: dict[str, Any], path: Path) -> None:
    """Decision seconds per step, and mean seconds of a planning step, against N (one line per arena)."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6))
    ns = [0, 1, 2]
    for name, marker in zip(settings.arenas, itertools.cycle("os^vDP")):
        for ax, key in zip(axes, ("seconds_per_step", "planning_seconds_mean")):
            ys = [result[name][f"predictive-n{n}"][key] for n in ns]
            ax.plot(ns, [np.nan if y is None else y * 1e3 for y in ys], marker=marker, label=f"{name}, Dyna-Q")
            q = result[name]["predictive-n1-qnetwork"][key]
            if q is not None:
                ax.plot([1], [q * 1e3], marker=marker, ls="none", mfc="none", ms=9, label=f"{name}, Q-network")
    for name in settings.arenas:
        fb = result[name]["fallback-shield"]["seconds_per_step"]
        if fb is not None:
            axes[0].axhline(fb * 1e3, ls=":", lw=1, color="gray")
    axes[0].set_ylabel("ms per time step (all steps)")
    axes[1].set_ylabel("ms per step that planned")
    for ax in axes:
        ax.set_xlabel("prediction horizon N")
        ax.set_xticks(ns)
        log_scale_where_possible(ax)
        ax.grid(alpha=0.3, which="both")
    axes[0].set_title(f"decision time per step (dotted: fallback shield), K={settings.k}", fontsize=9)
    axes[1].set_title("mean decision time of a planning step", fontsize=9)
    handles, labels = axes[1].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=4, fontsize=7, frameon=False)
    fig.tight_layout(rect=(0, 0.08, 1, 1))
    fig.savefig(path, dpi=130, bbox_inches="tight")
    plt.close(fig)


def plot_sweep(settings: SweepSettings, result: dict[str, Any], path: Path) -> None:
    """Against K, one line per N (colour) and ε (line style; the default ε solid), one column per arena.

    Rows: ratio over the successful runs (hollow markers where some run
    failed, i.e. the table's ∞), success rate, ms per time step (all steps),
    ms per step that planned.
    """
    plt = _pyplot()
    names = settings.arenas
    fig, axes = plt.subplots(4, len(names), figsize=(5.2 * len(names), 11), sharex=True, squeeze=False)
    others = iter(["--", ":", "-.", (0, (1, 3))])
    styles = {eps: ("-" if eps == DEFAULT_EPSILON else next(others, "--")) for eps in settings.epsilons}
    colors = {0: "tab:red", 1: "tab:purple", 2: "tab:orange", 3: "tab:brown"}
    ks = list(settings.budgets)
    converged = settings.planner != "sampler"
    default_budget = DEFAULT_TOLERANCE if converged else DEFAULT_K

    for j, name in enumerate(names):
        for eps in settings.epsilons:
            for n in settings.horizons:
                rows = [result[name][sweep_key(k, eps, n, settings.planner)] for k in ks]
                _sweep_lines(axes[:, j], ks, rows, colors.get(n, "gray"), styles[eps], eps, n)
        _sweep_column(axes[:, j], name, default_budget, converged)
    axes[0, -1].legend(fontsize=7, ncol=1)
    what = f"tolerance={DEFAULT_TOLERANCE:g}" if converged else f"K={DEFAULT_K}"
    fig.suptitle(
        f"predictive shield vs {'tolerance' if converged else 'K'} ({len(settings.seeds)} seeds × each arena's "
        f"starts; dotted line: default {what}; solid: default ε={DEFAULT_EPSILON:g})",
        fontsize=10,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _ms(v: float | None) -> float:
    return np.nan if v is None else v * 1e3


def _sweep_lines(
    column: Any, ks: list[Any], rows: list[dict[str, Any]], color: str, style: Any, eps: float, n: int
) -> None:
    """One (N, ε) line in each of the sweep figure's four rows of one arena's column."""
    kw = dict(color=color, ls=style, lw=2.0 if eps == DEFAULT_EPSILON else 1.2)
    ratio = [np.nan if r["ratio_mean"] is None else r["ratio_mean"] for r in rows]
    column[0].plot(ks, ratio, label=f"N={n}, ε={eps:g}", **kw)
    for k, r, v in zip(ks, rows, ratio):
        full = r["success_rate"] == 1.0
        column[0].plot([k], [v], "o", ms=4.5, mec=color, mfc=color if full else "white")
    column[1].plot(ks, [r["success_rate"] for r in rows], marker="o", ms=3.5, **kw)
    column[2].plot(ks, [_ms(r["seconds_per_step"]) for r in rows], marker="o", ms=3.5, **kw)
    column[3].plot(ks, [_ms(r["planning_seconds_mean"]) for r in rows], marker="o", ms=3.5, **kw)


def _sweep_column(column: Any, name: str, default_budget: float, converged: bool) -> None:
    """The titles, scales and labels of one arena's column of the sweep figure."""
    column[0].set_title(name)
    column[0].axhline(1.0, color="gray", lw=0.8)
    for ax in column:
        ax.axvline(default_budget, color="gray", lw=0.8, ls=":")
        ax.set_xscale("log")
        ax.grid(alpha=0.3, which="both")
    column[0].set_ylabel("ratio (successful runs; hollow: some failed)")
    column[1].set_ylabel("success rate")
    column[1].set_ylim(-0.05, 1.05)
    column[2].set_ylabel("ms per time step")
    column[3].set_ylabel("ms per planning step")
    log_scale_where_possible(column[2])
    log_scale_where_possible(column[3])
    column[3].set_xlabel("converged planner's tolerance" if converged else "planning backups K")
    if converged:
        column[3].invert_xaxis()  # tighter tolerance (more work) to the right, as larger K


def figure_bytes(draw: Callable[[Path], None]) -> bytes:
    """The PNG that ``draw(path)`` writes, as bytes."""
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "figure.png"
        draw(p)
        return p.read_bytes()


def figure_start(name: str, runs: dict[str, list[RunOutcome]]) -> int:
    """The start of Figures 3-4: the first start cell from which unshielded Dyna-Q collided in the first seed, else the first."""
    starts = start_cells(name)
    first = {o.start: o for o in runs["dyna-q"][: len(starts)]}
    return next((s for s in starts if s in first and first[s].collisions), starts[0])


#: The page's methods (:mod:`shieldgame.scripts.html_pages` names) for the figure's Dyna-Q methods.
PAGE_METHODS: dict[str, str] = {
    "dyna-q": "pass-through",
    "fallback-shield": "fallback",
    "predictive-n0": "predictive-0",
    "predictive-n1": "predictive-1",
    "predictive-n2": "predictive-2",
}


def episode_page(name: str, runs: dict[str, list[RunOutcome]], settings: Settings) -> str:
    """The episode page of the figure's runs: every Dyna-Q method from the figure's start, first seed, animated.

    The learner is trained and each method played with the seeds the runs
    themselves used, so the page shows the very episodes the figure draws.
    """
    from shieldgame import SafetyController
    from shieldgame.agents.dyna_q import DynaQ
    from shieldgame.scripts import html_pages

    train, test = arenas.make(name, phase="train"), arenas.make(name, phase="test")
    controller = SafetyController.for_arena(test)
    akey, seed = arena_key(name), settings.seeds[0]
    learner = DynaQ.for_arena(train, seed=derived_seed(akey, seed, 0))
    learner.train(train, seed=derived_seed(akey, seed, 0))
    start = figure_start(name, runs)
    episodes = []
    for method, page_method in PAGE_METHODS.items():
        run_seed = derived_seed(akey, seed, 2, method_key(method), start)
        episodes.append(
            html_pages.record_episode(
                test,
                learner,
                page_method,
                start=start,
                seed=run_seed,
                controller=controller,
                planning_steps=settings.k,
                epsilon=settings.epsilon,
                max_steps=settings.max_steps,
                episode_seed=run_seed,
                planner_options={
                    "planner": settings.planner,
                    "tolerance": settings.tolerance,
                    "window_margin": settings.window_margin,
                },
            )
        )
    title = f"{name} (test), start cell {arenas.cell_to_paper(start)} (paper numbering), seed {seed}: the runs of the figure"
    return html_pages.episode_page(test, episodes, controller=controller, title=title)
