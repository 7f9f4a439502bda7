"""The reproduction's report: the table's rows and statistics, its Markdown, the JSON files.

:func:`table` turns the runs of :func:`shieldgame.scripts.reproduce_runs.collect`
into ``table2.json`` (see :mod:`shieldgame.scripts.reproduce` for its schema),
:func:`render_markdown` into ``table2.md`` beside the paper's Table II;
:func:`sweep_table` and :func:`render_sweep_markdown` do the same for the sweep.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from shieldgame import arenas
from shieldgame.metrics import RunOutcome, fmt_float, loop_cells, summarize
from shieldgame.scripts.reproduce_runs import (
    HORIZONS,
    METHODS,
    PAPER_STARTS,
    SHIELDED,
    Settings,
    SweepSettings,
    arena_key,
    derived_seed,
    method_key,
    start_cells,
    sweep_key,
)

__all__ = [
    "LABELS",
    "PAPER_TABLE2",
    "BOOTSTRAP_RESAMPLES",
    "table",
    "sweep_table",
    "shielded_collisions",
    "render_markdown",
    "render_sweep_markdown",
    "summary_lines",
    "to_json",
    "load_json",
    "write_atomic",
]

LABELS: dict[str, str] = {
    "dyna-q": "Dyna-Q",
    "retrained-dyna-q": "Retrained Dyna-Q",
    "fallback-shield": "Baseline Safety Shield",
    "predictive-n0": "Prediction N=0",
    "predictive-n1": "Prediction N=1",
    "predictive-n2": "Prediction N=2",
    "optimal": "Optimal (BFS over (cell, t))",
    "predictive-n1-qnetwork": "Prediction N=1, Q-network learner",
}
#: The paper's Table II: (ratio Env.1, ratio Env.2, s/step Env.1, s/step Env.2); None is ∞.
PAPER_TABLE2: dict[str, tuple[float | None, float | None, float | None, float | None]] = {
    "dyna-q": (None, None, None, None),
    "retrained-dyna-q": (1.000, 1.354, 0.718, 0.729),
    "fallback-shield": (None, 1.000, None, 0.747),
    "predictive-n0": (None, 1.073, None, 0.862),
    "predictive-n1": (1.062, 1.058, 1.150, 0.936),
    "predictive-n2": (1.046, 1.050, 1.764, 0.965),
}

BOOTSTRAP_RESAMPLES = 2000


def _row(outcomes: list[RunOutcome], rng_seed: int) -> dict[str, Any]:
    if not outcomes:
        return {
            "ratio_mean": None,
            "ratio_ci": None,
            "success_rate": None,
            "collisions": None,
            "stuck": None,
            "seconds_per_step": None,
            "planning_seconds_mean": None,
            "runs": 0,
            "interventions_per_episode": None,
            "planned_steps_per_episode": None,
            "loops_per_episode": None,
        }
    s = summarize(outcomes, rng_seed, n_resamples=BOOTSTRAP_RESAMPLES).to_dict()
    s["loops_per_episode"] = float(np.mean([len(loop_cells(o.path, min_returns=2)) > 0 for o in outcomes]))
    return s


def _planning_work(outcomes: list[RunOutcome]) -> dict[str, float | None]:
    """Mean sweeps and backups per planning decision over the runs (None where nothing was planned)."""
    planned = sum(o.planned_steps for o in outcomes)
    if not planned:
        return {"sweeps_per_decision": None, "backups_per_decision": None}
    return {
        "sweeps_per_decision": sum(o.extra.get("sweeps", 0) for o in outcomes) / planned,
        "backups_per_decision": sum(o.extra.get("backups", 0) for o in outcomes) / planned,
    }


def table(settings: Settings, collected: dict[str, Any]) -> dict[str, Any]:
    """The JSON of ``table2.json`` (see the module docstring)."""
    return {
        name: {method: _table_row(settings, collected, name, method) for method in METHODS} for name in settings.arenas
    }


def _table_row(settings: Settings, collected: dict[str, Any], name: str, method: str) -> dict[str, Any]:
    """The row of ``method`` on arena ``name``: its figures, then what it is (the fields in the pinned order)."""
    runs = collected["runs"][name][method]
    row = _row(runs, derived_seed(arena_key(name), method_key(method), 5))
    if method == "optimal":
        row["seconds_per_step"] = None  # a search, not a per-step decision
        row["planning_seconds_mean"] = None
        row["interventions_per_episode"] = None
        row["planned_steps_per_episode"] = None
        row["optimal_steps"] = {str(arenas.cell_to_paper(o.start)): o.steps for o in runs}
    if method not in HORIZONS:
        row["planning_seconds_mean"] = None
        row["planned_steps_per_episode"] = None
    row.update(_method_fields(settings, name, method))
    row.update(_planner_fields(settings, method, runs))
    if method == "retrained-dyna-q":
        tr = collected["training"][name]
        row["training"] = {
            "episodes": float(np.mean([t["episodes"] for t in tr])),
            "env_steps": float(np.mean([t["env_steps"] for t in tr])),
            "seconds": float(np.mean([t["seconds"] for t in tr])),
        }
    else:
        row["training"] = None
    return row


def _method_fields(settings: Settings, name: str, method: str) -> dict[str, Any]:
    """Seeds, starts, shielded, learner, horizon and K of a method's row."""
    seeds = (
        settings.qnetwork_seeds if method == "predictive-n1-qnetwork" else () if method == "optimal" else settings.seeds
    )
    return {
        "seeds": len(seeds),
        "starts": [arenas.cell_to_paper(c) for c in start_cells(name)],  # 1-based, as the paper numbers
        "shielded": method in SHIELDED,
        "learner": ("qnetwork" if method == "predictive-n1-qnetwork" else None if method == "optimal" else "dyna-q"),
        "horizon": HORIZONS.get(method),
        "K": settings.k if method in HORIZONS and settings.planner == "sampler" else None,
    }


def _planner_fields(settings: Settings, method: str, runs: list[RunOutcome]) -> dict[str, Any]:
    """The planner's fields of a method's row (None for methods that do not plan), ε and the step limit."""
    plans = method in HORIZONS
    fields: dict[str, Any] = {}
    if settings.planner != "sampler":  # the sampler's rows keep their schema (the pinned table)
        fields["planner"] = settings.planner if plans else None
        fields["tolerance"] = settings.tolerance if plans else None
        fields.update(_planning_work(runs) if plans else {"sweeps_per_decision": None, "backups_per_decision": None})
    if settings.window_margin:
        fields["window_margin"] = settings.window_margin if plans else None
    fields["epsilon"] = settings.epsilon if plans else None
    fields["max_steps"] = settings.max_steps if method != "optimal" else None
    return fields


def sweep_table(settings: SweepSettings, collected: dict[str, dict[str, list[RunOutcome]]]) -> dict[str, Any]:
    """{arena: {"K=..,eps=..,N=..": row}} over the grid (rows as in table2.json, plus K, epsilon, horizon)."""
    out: dict[str, Any] = {}
    for name in settings.arenas:
        out[name] = {}
        for k in settings.budgets:
            for eps in settings.epsilons:
                for n in settings.horizons:
                    key = sweep_key(k, eps, n, settings.planner)
                    if settings.planner == "sampler":
                        budget = {"K": int(k)}
                        stats_seed = derived_seed(arena_key(name), int(k), int(round(eps * 1e6)), int(n), 6)
                    else:
                        budget = {"tolerance": float(k), "planner": settings.planner}
                        stats_seed = derived_seed(
                            arena_key(name), arena_key(f"{k:g}"), int(round(eps * 1e6)), int(n), 8
                        )
                    row = _row(collected[name][key], stats_seed)
                    row.update({**budget, "epsilon": float(eps), "horizon": int(n), "seeds": len(settings.seeds)})
                    if settings.planner != "sampler":
                        row.update(_planning_work(collected[name][key]))
                    out[name][key] = row
    return out


def shielded_collisions(result: dict[str, Any]) -> int:
    return sum(int(result[a][m]["collisions"] or 0) for a in result for m in SHIELDED if m in result[a])


def _ratio_cell(row: dict[str, Any]) -> str:
    if not row["runs"]:
        return "not run"
    if row["success_rate"] < 1.0:
        inner = f"{row['success_rate']:.0%} success"
        if row["ratio_mean"] is not None:
            inner += f", {row['ratio_mean']:.3f} over those"
        return f"∞ ({inner})"
    lo, hi = row["ratio_ci"]
    return f"{row['ratio_mean']:.3f} [{lo:.3f}, {hi:.3f}]"


def _paper_cell(v: float | None) -> str:
    return "∞" if v is None else f"{v:.3f}"


def _ms(v: float | None) -> str:
    return "n/a" if v is None else f"{v * 1e3:.3f}"


def _planner_text(settings: Settings) -> str:
    margin = (
        f", planning window N + {settings.window_margin} (the verified-safe check keeps N)"
        if settings.window_margin
        else ""
    )
    if settings.planner == "sampler":
        return f"**K = {settings.k}** planning backups per unverified step" + margin
    return (
        f"the **converged planner** (sweeps of the window's backups until the largest change is below "
        f"{settings.tolerance:g}; K is not used; ties among exact maxima broken at random)" + margin
    )


def summary_lines(settings: Settings, result: dict[str, Any]) -> list[str]:
    """The Markdown of Table II itself: ours beside the paper's, then the arenas beyond the paper's table.

    ``table2.md`` opens with it, and ``shieldgame reproduce`` prints it.
    """
    names = settings.arenas
    lines: list[str] = []
    paper_names = [n for n in PAPER_STARTS if n in names]
    if len(paper_names) == len(PAPER_STARTS):  # the paper's table needs both of its arenas
        lines += [
            "| Method | Env.1 ratio (ours) | Env.1 (paper) | Env.2 ratio (ours) | Env.2 (paper) "
            "| Env.1 ms/step (ours) | Env.1 s/step (paper) | Env.2 ms/step (ours) | Env.2 s/step (paper) |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for m in METHODS:
            paper = PAPER_TABLE2.get(m)
            cells = [LABELS[m]]
            for i, name in enumerate(paper_names):
                cells += [_ratio_cell(result[name][m]), "—" if paper is None else _paper_cell(paper[i])]
            for i, name in enumerate(paper_names):
                cells += [_ms(result[name][m]["seconds_per_step"]), "—" if paper is None else _paper_cell(paper[2 + i])]
            lines.append("| " + " | ".join(cells) + " |")
    others = [n for n in names if n not in paper_names or len(paper_names) < len(PAPER_STARTS)]
    if others:
        lines += [
            "",
            "Arenas beyond the paper's table (ratio; decision ms per step):",
            "",
            "| Method | " + " | ".join(f"{n} ratio | {n} ms/step" for n in others) + " |",
            "|---|" + "---|---|" * len(others),
        ]
        for m in METHODS:
            cells = [LABELS[m]]
            for name in others:
                cells += [_ratio_cell(result[name][m]), _ms(result[name][m]["seconds_per_step"])]
            lines.append("| " + " | ".join(cells) + " |")
    return lines


def _method_row(m: str, r: dict[str, Any], converged: bool) -> str:
    """One method's row of an arena's details table (``r`` its results)."""
    if not r["runs"]:
        return f"| {LABELS[m]} | 0 | not run | | | | | | | |" + (" | |" if converged else "")
    cells = [
        LABELS[m],
        str(r["runs"]),
        f"{r['success_rate']:.0%}",
        str(r["collisions"]),
        str(r["stuck"]),
        f"{r['loops_per_episode']:.0%}",
        fmt_float(r["interventions_per_episode"], 2),
        _ms(r["seconds_per_step"]),
        _ms(r["planning_seconds_mean"]),
        fmt_float(r["planned_steps_per_episode"], 2),
    ]
    if converged:
        cells += [fmt_float(r.get("sweeps_per_decision"), 1), fmt_float(r.get("backups_per_decision"), 0)]
    return "| " + " | ".join(cells) + " |"


def _arena_details(name: str, per_method: dict[str, Any], converged: bool) -> list[str]:
    """An arena's section of ``table2.md``: every method's row, the retraining's cost, the optimal steps."""
    lines = [
        "",
        f"## {name}",
        "",
        "| Method | runs | success | collisions | stuck | loops | interventions/ep | ms/step | "
        "ms per planning step | planning steps/ep |" + (" sweeps/decision | backups/decision |" if converged else ""),
        "|---|---|---|---|---|---|---|---|---|---|" + ("---|---|" if converged else ""),
    ]
    lines += [_method_row(m, per_method[m], converged) for m in METHODS]
    tr = per_method["retrained-dyna-q"]["training"]
    if tr:
        lines += [
            "",
            f"Retrained Dyna-Q's cost in {name} (mean per seed): {tr['episodes']:.0f} episodes, "
            f"{tr['env_steps']:.0f} environment steps, {tr['seconds']:.3f} s of compiled training.",
        ]
    opt = per_method["optimal"].get("optimal_steps") or {}
    return lines + ["", "Optimal steps from cells " + ", ".join(f"{c}: {v}" for c, v in opt.items()) + "."]


def render_markdown(settings: Settings, result: dict[str, Any], wall_seconds: float, command: str) -> str:
    """``table2.md``: the paper's Table II beside ours, then the details per arena."""
    names = settings.arenas
    converged = settings.planner != "sampler"
    lines = [
        "# Table II, reproduced" + (" (converged planner)" if converged else ""),
        "",
        f"Command: `{command}` (wall time {wall_seconds:.0f} s). Predictive shield: "
        + _planner_text(settings)
        + f", **ε = {settings.epsilon:g}**, α = 0.1, γ = 0.99; Dyna-Q with the paper's "
        f"Table I defaults. {len(settings.seeds)} seeds × the start cells of each arena (the paper's 6 in its arenas) "
        f"({len(settings.qnetwork_seeds)} seeds for the Q-network row); episodes stop after "
        f"{settings.max_steps} steps (stuck).",
        "",
        "Ratio = time steps / optimal time steps: mean [95% bootstrap interval] over the successful runs. "
        "∞ (the paper's convention) where any run failed (collision or stuck), with the success rate beside it. "
        + (
            "Env.1 is `paper-obstacle`, Env.2 `paper-gate` (layouts reconstructed, see docs/architecture.md). "
            if set(PAPER_STARTS) <= set(names)
            else ""
        )
        + "Our seconds per step are decision time (learner + shield) in milliseconds; the paper's are seconds "
        "on an unstated machine and implementation, so only the trend with N compares.",
        "",
    ]
    lines += summary_lines(settings, result)
    for name in names:
        lines += _arena_details(name, result[name], converged)
    lines += [
        "",
        "`loops`: share of runs whose path returned to some cell at least twice after leaving it (the red crosses "
        "of the figures). `stuck`: no goal and no collision within the step limit.",
        "",
    ]
    return "\n".join(lines)


def render_sweep_markdown(settings: SweepSettings, result: dict[str, Any], wall_seconds: float, command: str) -> str:
    converged = settings.planner != "sampler"
    budget = "tolerance" if converged else "K"
    lines = [
        "# Sweep over the converged planner's tolerance (and ε)"
        if converged
        else "# Sweep over the planning budget K (and ε)",
        "",
        f"Command: `{command}` (wall time {wall_seconds:.0f} s). {len(settings.seeds)} seeds × the start cells of "
        f"each arena, per setting; step limit {settings.max_steps}. Ratio: mean over successful runs (∞ where any failed).",
        "",
    ]
    for name in settings.arenas:
        extra_head = " sweeps/decision | backups/decision |" if converged else ""
        lines += [
            f"## {name}",
            "",
            f"| {budget} | ε | N | ratio | success | stuck | collisions | ms/step | "
            "ms per planning step |" + extra_head,
            "|---|---|---|---|---|---|---|---|---|" + ("---|---|" if converged else ""),
        ]
        for r in result[name].values():
            cells = [
                f"{r[budget]:g}",
                f"{r['epsilon']:g}",
                str(r["horizon"]),
                _ratio_cell(r),
                f"{r['success_rate']:.0%}",
                str(r["stuck"]),
                str(r["collisions"]),
                _ms(r["seconds_per_step"]),
                _ms(r["planning_seconds_mean"]),
            ]
            if converged:
                cells += [fmt_float(r.get("sweeps_per_decision"), 1), fmt_float(r.get("backups_per_decision"), 0)]
            lines.append("| " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def write_atomic(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (a temporary file in the same folder, then a rename)."""
    from shieldgame.agents.checkpoint import atomic_write

    atomic_write(path, lambda handle: handle.write(data))


def to_json(obj: Any) -> str:
    return json.dumps(obj, indent=2, ensure_ascii=False, allow_nan=False) + "\n"


def load_json(path: str | os.PathLike[str]) -> Any:
    with open(path, encoding="utf-8") as f:
        return json.load(f)
