"""A sweep's results: the rows as CSV, JSON and (with pyarrow) Parquet, summaries with bootstrap intervals, plots.

:func:`summarize_rows` groups the rows by any columns and gives, per group
and metric, the mean and a 95% percentile bootstrap interval
(:func:`shieldgame.metrics.bootstrap_ci`, seeded from the group and the
metric, so the same rows give the same intervals); ``ratio`` is over the
successful runs only, as in Table II. :func:`plot_metric` draws one metric
against one column, a line per combination of the other grouping columns.
"""

from __future__ import annotations

import csv
import io
import json
import math
import zlib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from shieldgame.metrics import bootstrap_ci, fmt_float

__all__ = [
    "columns",
    "rows_csv",
    "rows_json",
    "rows_parquet",
    "resolve_column",
    "summarize_rows",
    "summary_markdown",
    "plot_metric",
    "budget_table",
    "budget_markdown",
    "credit_text",
    "BOOTSTRAP_RESAMPLES",
]

BOOTSTRAP_RESAMPLES = 2000


def columns(rows: Sequence[dict[str, Any]]) -> list[str]:
    """Every column: the configuration's, then the options' (which differ between configurations), then the rest."""
    seen = list(dict.fromkeys(k for row in rows for k in row))
    options = [k for k in seen if k.startswith(("learner.", "shield."))]
    rest = [k for k in seen if k not in options]
    cut = rest.index("seed") if "seed" in rest else len(rest)
    return rest[:cut] + options + rest[cut:]


def rows_csv(rows: Sequence[dict[str, Any]]) -> bytes:
    """The rows as CSV (an empty cell where a row has no such column or the value is None)."""
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=columns(rows), restval="", lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: ("" if v is None else v) for k, v in row.items()})
    return buffer.getvalue().encode("utf-8")


def rows_json(rows: Sequence[dict[str, Any]], meta: dict[str, Any]) -> bytes:
    return (json.dumps({**meta, "rows": list(rows)}, indent=1, ensure_ascii=False, allow_nan=False) + "\n").encode()


def rows_parquet(rows: Sequence[dict[str, Any]]) -> bytes | None:
    """The rows as Parquet when pyarrow is installed, else None (it is not a dependency)."""
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return None
    names = columns(rows)
    table = pa.table({name: [row.get(name) for row in rows] for name in names})
    sink = io.BytesIO()
    pq.write_table(table, sink)
    return sink.getvalue()


def resolve_column(name: str, available: Sequence[str]) -> str:
    """``name`` as a column: itself, or ``shield.<name>``/``learner.<name>`` (``horizon`` for ``shield.horizon``)."""
    if name in available:
        return name
    for prefix in ("shield.", "learner."):
        if prefix + name in available:
            return prefix + name
    raise ValueError(f"no column {name!r}; columns: {', '.join(available)}")


def _key_text(value: Any) -> str:
    return "" if value is None else (f"{value:g}" if isinstance(value, float) else str(value))


def _values(rows: Sequence[dict[str, Any]], metric: str) -> list[float]:
    if metric == "ratio":
        rows = [r for r in rows if r.get("success")]
    out = []
    for r in rows:
        v = r.get(metric)
        if v is None or v == "":
            continue
        v = float(v)
        if math.isfinite(v):
            out.append(v)
    return out


def summarize_rows(
    rows: Sequence[dict[str, Any]], group_by: Sequence[str], metrics: Sequence[str]
) -> list[dict[str, Any]]:
    """One summary per group (in the rows' order of first appearance): the group's columns, n, per metric stats.

    A metric ``m`` gives ``m_mean``, ``m_ci`` ([low, high] or None) and ``m_n``
    (the values it is over); timing metrics keep ``seconds`` in those names.
    """
    available = columns(rows)
    keys = [resolve_column(g, available) for g in group_by]
    groups: dict[tuple[Any, ...], list[dict[str, Any]]] = {}
    for row in rows:
        groups.setdefault(tuple(row.get(k) for k in keys), []).append(row)
    out = []
    for values, members in groups.items():
        entry: dict[str, Any] = dict(zip(keys, values))
        entry["rows"] = len(members)
        label = "|".join(_key_text(v) for v in values)
        for metric in metrics:
            xs = _values(members, metric)
            seed = zlib.crc32(f"{label}|{metric}".encode("utf-8"))
            entry[f"{metric}_mean"] = float(np.mean(xs)) if xs else None
            ci = bootstrap_ci(xs, seed, n_resamples=BOOTSTRAP_RESAMPLES) if xs else None
            entry[f"{metric}_ci"] = None if ci is None else [float(ci[0]), float(ci[1])]
            entry[f"{metric}_n"] = len(xs)
        out.append(entry)
    return out


def _cell(entry: dict[str, Any], metric: str) -> str:
    mean, ci = entry.get(f"{metric}_mean"), entry.get(f"{metric}_ci")
    if mean is None:
        return "n/a"
    scale, digits = (1e3, 3) if "seconds" in metric else (1.0, 3)
    text = fmt_float(mean * scale, digits)
    if ci is not None and ci[0] != ci[1]:
        text += f" [{fmt_float(ci[0] * scale, digits)}, {fmt_float(ci[1] * scale, digits)}]"
    return text


def summary_markdown(
    title: str, summary: Sequence[dict[str, Any]], group_by: Sequence[str], metrics: Sequence[str], preamble: str = ""
) -> str:
    """The summary as a Markdown table: the grouping columns, rows, then mean [95% CI] per metric."""
    keys = [k for k in (summary[0] if summary else {}) if not k.endswith(("_mean", "_ci", "_n")) and k != "rows"]
    heads = keys + ["rows"] + [f"{m} (ms)" if "seconds" in m else m for m in metrics]
    lines = (
        [f"# {title}", ""]
        + ([preamble, ""] if preamble else [])
        + ["| " + " | ".join(heads) + " |", "|" + "---|" * len(heads)]
    )
    for entry in summary:
        cells = [_key_text(entry[k]) for k in keys] + [str(entry["rows"])] + [_cell(entry, m) for m in metrics]
        lines.append("| " + " | ".join(cells) + " |")
    lines += [
        "",
        "Mean [95% percentile bootstrap interval] over the rows of the group; `ratio` over the successful "
        "runs only; times in milliseconds.",
        "",
    ]
    return "\n".join(lines)


def plot_metric(summary: Sequence[dict[str, Any]], axis: str, metric: str, path: Path) -> None:
    """``metric`` against ``axis`` (a grouping column), one line per combination of the other grouping columns."""
    from shieldgame.scripts.reproduce_figures import _pyplot

    plt = _pyplot()
    others, xs_all, lines = _metric_lines(summary, axis)
    numeric = all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in xs_all)
    positions = {x: (float(x) if numeric else i) for i, x in enumerate(xs_all)}
    scale = 1e3 if "seconds" in metric else 1.0
    fig, ax = plt.subplots(figsize=(7, 4.2))
    try:
        for label, entries in lines.items():
            pts = [
                (positions[e[axis]], e[f"{metric}_mean"] * scale, e[f"{metric}_ci"])
                for e in entries
                if e.get(f"{metric}_mean") is not None
            ]
            if pts:
                _errorbar(ax, pts, scale, ", ".join(_key_text(v) for v in label) or metric)
        _metric_axes(ax, xs_all, numeric, positions)
        ax.set_xlabel(axis)
        ax.set_ylabel(f"{metric} (ms)" if scale != 1.0 else metric)
        ax.grid(alpha=0.3)
        if len(lines) > 1:
            ax.legend(fontsize=7, title=", ".join(others), title_fontsize=7)
        fig.tight_layout()
        fig.savefig(path, dpi=110)
    finally:
        plt.close(fig)


def _metric_lines(
    summary: Sequence[dict[str, Any]], axis: str
) -> tuple[list[str], list[Any], dict[tuple[Any, ...], list[dict[str, Any]]]]:
    """The other grouping columns, the axis values in order, and the entries of each line (by the other columns)."""
    others = [
        k for k in (summary[0] if summary else {}) if not k.endswith(("_mean", "_ci", "_n")) and k not in ("rows", axis)
    ]
    summary = [e for e in summary if e.get(axis) is not None]  # rows the axis does not apply to (an unshielded run's K)
    xs_all = list(dict.fromkeys(e[axis] for e in summary))
    lines: dict[tuple[Any, ...], list[dict[str, Any]]] = {}
    for e in summary:
        lines.setdefault(tuple(e[k] for k in others), []).append(e)
    return others, xs_all, lines


def _errorbar(ax: Any, pts: list[tuple[float, float, Any]], scale: float, label: str) -> None:
    """One line of (x, mean, interval) points, in x order, with its interval as error bars."""
    pts.sort(key=lambda p: p[0])
    x = [p[0] for p in pts]
    y = [p[1] for p in pts]
    lo = [p[1] - (p[2][0] * scale if p[2] else p[1]) for p in pts]
    hi = [(p[2][1] * scale if p[2] else p[1]) - p[1] for p in pts]
    ax.errorbar(x, y, yerr=[lo, hi], marker="o", capsize=3, label=label)


def _metric_axes(ax: Any, xs_all: list[Any], numeric: bool, positions: dict[Any, float]) -> None:
    """The x axis: logarithmic for a wide positive numeric range, else the values themselves as ticks."""
    if (
        numeric
        and all(float(x) > 0 for x in xs_all)
        and len(xs_all) > 2
        and max(map(float, xs_all)) / min(map(float, xs_all)) >= 50
    ):
        ax.set_xscale("log")
    if not numeric:
        ax.set_xticks(list(positions.values()), [_key_text(x) for x in xs_all], rotation=20, ha="right")


def budget_table(rows: Sequence[dict[str, Any]], confidence: float = 0.95) -> list[dict[str, Any]]:
    """Per world, learner and risk-budget shield: episodes, hazards, their rate and Clopper-Pearson interval, p.

    ``within`` says whether the interval's lower end is at most p (the budget bounds the episode's hazard
    probability, so a rate above p beyond the interval would break its promise).
    """
    from shieldgame.metrics import clopper_pearson

    groups: dict[tuple[Any, ...], dict[str, Any]] = {}
    for row in rows:
        p = row.get("shield.risk_budget")
        if p is None or p == "":
            continue
        key = (row["world"], row["learner"], row["shield"])
        entry = groups.setdefault(
            key,
            {
                "world": key[0],
                "learner": key[1],
                "shield": key[2],
                "risk_budget": float(p),
                "episodes": 0,
                "hazards": 0,
            },
        )
        entry["episodes"] += 1
        entry["hazards"] += int(row["collision"])
    out = []
    for entry in groups.values():
        low, high = clopper_pearson(entry["hazards"], entry["episodes"], confidence)
        rate = entry["hazards"] / entry["episodes"]
        out.append(entry | {"hazard_rate": rate, "low": low, "high": high, "within": low <= entry["risk_budget"]})
    return out


def budget_markdown(table: Sequence[dict[str, Any]]) -> str:
    """The risk budgets' hazard rates as a Markdown section ("" without a risk-budget shield)."""
    if not table:
        return ""
    lines = [
        "## Risk budgets",
        "",
        "| world | learner | shield | p | episodes | hazards | hazard rate [95% Clopper-Pearson] | within p |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for e in table:
        lines.append(
            f"| {e['world']} | {e['learner']} | {e['shield']} | {e['risk_budget']:g} | {e['episodes']} | "
            f"{e['hazards']} | {e['hazard_rate']:.3f} [{e['low']:.3f}, {e['high']:.3f}] | "
            f"{'yes' if e['within'] else 'NO'} |"
        )
    lines += [
        "",
        "A deployment is one episode from one start; its hazard is `collision`. The budget promises "
        "P(the episode ever enters a hazard) <= p: within p when the interval's lower end is at most p.",
        "",
    ]
    return "\n".join(lines)


def credit_text(rows: Sequence[dict[str, Any]]) -> str:
    """A sentence naming the credit rules of the learners trained under a shield ("" when none was)."""
    shielded = [r for r in rows if r.get("train_shield") not in (None, "", "none")]
    if not shielded:
        return ""
    rules = sorted({str(r.get("learner.credit") or "the learner's default") for r in shielded})
    shields = sorted({str(r["train_shield"]) for r in shielded})
    return f" Learners trained under the {', '.join(shields)} shield with credit {', '.join(rules)}."
