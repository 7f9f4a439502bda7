"""What the command prints and writes: each section as a table on stdout, all of them merged into the results file."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from .registry import RESULTS


def format_value(value: Any) -> str:
    """A figure as printed: floats to 4 significant digits (large ones in exponent form), dicts as key=value pairs."""
    if isinstance(value, float):
        return f"{value:.4g}" if abs(value) < 1e5 else f"{value:.3e}"
    if isinstance(value, dict):
        return ", ".join(f"{k}={format_value(v)}" for k, v in value.items())
    return str(value)


#: section -> the columns of its ``rows`` table on stdout: (header, dotted key into a row).
ROW_COLUMNS: dict[str, list[tuple[str, str]]] = {
    "shield-latency": [
        ("world", "world"),
        ("S", "states"),
        ("shield", "shield"),
        ("N", "N"),
        ("K", "K"),
        ("|R(N+1)|", "reach_n1_mean"),
        ("n plan", "planning.n"),
        ("plan mean ms", "planning.mean_ms"),
        ("plan med", "planning.median_ms"),
        ("plan p90", "planning.p90_ms"),
        ("n safe", "verified_safe.n"),
        ("safe mean ms", "verified_safe.mean_ms"),
        ("safe med", "verified_safe.median_ms"),
        ("safe p90", "verified_safe.p90_ms"),
        ("all med ms", "decision.median_ms"),
        ("all p90", "decision.p90_ms"),
    ],
    "multi-synthesis": [
        ("structure", "structure"),
        ("k", "k"),
        ("grid", "side"),
        ("T", "T"),
        ("joint states", "joint_states"),
        ("median s", "seconds_median"),
        ("min s", "seconds_min"),
        ("tables MiB", "table_mib"),
        ("peak MiB", "peak_mib"),
    ],
    "decision-glue": [
        ("path", "path"),
        ("n plan", "planning.n"),
        ("plan mean us", "planning.mean_us"),
        ("plan med", "planning.median_us"),
        ("plan p90", "planning.p90_us"),
        ("n safe", "verified_safe.n"),
        ("safe med us", "verified_safe.median_us"),
        ("safe p90", "verified_safe.p90_us"),
        ("cpu plan med", "planning_cpu.median_us"),
        ("cpu safe med", "verified_safe_cpu.median_us"),
    ],
    "planners": [
        ("world", "world"),
        ("N", "N"),
        ("n", "converged.n"),
        ("sampler med ms", "sampler_K3000.median_ms"),
        ("converged med ms", "converged.median_ms"),
        ("speed-up", "speedup_median"),
        ("sweeps mean", "sweeps_mean"),
        ("sweeps max", "sweeps_max"),
        ("backups mean", "backups_mean"),
    ],
}


def _lookup(row: dict[str, Any], dotted: str) -> Any:
    value: Any = row
    for part in dotted.split("."):
        value = value.get(part) if isinstance(value, dict) else None
    return value


def print_rows(name: str, rows: list[dict[str, Any]]) -> None:
    """A section's ``rows`` as right-aligned columns (:data:`ROW_COLUMNS`, else every key of the first row)."""
    columns = ROW_COLUMNS.get(name) or [(key, key) for key in rows[0]]
    cells = [
        [("-" if v is None else format_value(v)) for v in (_lookup(row, key) for _, key in columns)] for row in rows
    ]
    widths = [max(len(header), *(len(c[i]) for c in cells)) for i, (header, _) in enumerate(columns)]
    print("  " + "  ".join(h.rjust(w) for (h, _), w in zip(columns, widths)))
    for c in cells:
        print("  " + "  ".join(v.rjust(w) for v, w in zip(c, widths)))


def print_table(name: str, figures: dict[str, Any]) -> None:
    """A section's figures, one ``key  value`` line each, then its rows as a table."""
    width = max(len(k) for k in figures)
    print(f"\n== {name} ==")
    for key, value in figures.items():
        if key == "rows" and isinstance(value, list) and value:
            continue
        print(f"  {key:<{width}}  {format_value(value)}")
    rows = figures.get("rows")
    if isinstance(rows, list) and rows:
        print_rows(name, rows)


def read_results(path: Path) -> dict[str, Any]:
    """The sections already in ``path`` ({} if there is no file); ValueError naming the file if it is not ours.

    A file listed in a result-set manifest must still match it (see
    :mod:`shieldgame.scripts.resultset`).
    """
    from shieldgame.scripts.resultset import check_output

    if not path.is_file():
        return {}
    check_output(path)
    try:
        existing = json.loads(path.read_bytes().decode("utf-8"))
    except UnicodeDecodeError as err:
        raise ValueError(
            f"{path} is not UTF-8 text ({err.reason} at byte {err.start}); not a benchmark results file"
        ) from None
    except (ValueError, RecursionError) as err:
        raise ValueError(f"{path} is not valid JSON ({err}); not a benchmark results file") from None
    if not isinstance(existing, dict):
        raise ValueError(f"{path} holds a JSON {type(existing).__name__}, expected an object of benchmark sections")
    return existing


def results_set(path: Path, argv: list[str]) -> Any:
    """The results file as a result set of its own (``<stem>.manifest.json`` beside it)."""
    from shieldgame.scripts.resultset import ResultSet

    return ResultSet(
        path.parent, path.stem, command=" ".join(["shieldgame bench", *argv]), options={"argv": argv}, files=[path.name]
    )


def write_results(new: dict[str, Any], path: Path = RESULTS, argv: list[str] | None = None) -> None:
    """Merge ``new`` sections into ``path`` (keeping the others), with its manifest written last."""
    existing = read_results(path)
    existing.update(new)
    with results_set(path, list(argv or [])) as results:
        results.prepare()
        results.add(path.name, (json.dumps(existing, indent=2, sort_keys=True) + "\n").encode())
        results.commit()
