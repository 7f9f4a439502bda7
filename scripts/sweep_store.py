"""The run store of a sweep: one file per finished run, written atomically, so a killed sweep resumes.

``<out>/runs/<key>.json`` holds a run's configuration, its rows and the
SHA-256 of its rows; it is written to a temporary file, flushed and renamed
into place (:func:`shieldgame.agents.atomic_files.atomic_write`), so a file
under a run's key is always a complete run, and a sweep killed at any moment
loses at most the runs it was executing. A stored run is reused only when
its configuration matches its key and its rows match their digest and have
the shape of the run (one row per shield configuration and start cell, in
order, every fixed column present); any other file under a key (edited,
truncated, from another code version, not JSON) is named in a one-line note
on stderr and the run is executed again. ``<out>/runs/log.txt`` gets one
line per run executed (process id, key, seconds): what a resumed sweep ran,
for people and for the tests.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from shieldgame.agents.checkpoint import atomic_write, clean_stale_temps
from shieldgame.scripts.resultset import ResultSetError, check_target
from shieldgame.scripts.sweep_grid import RunSpec

__all__ = ["RunStore", "rows_digest"]


def rows_digest(rows: list[dict[str, Any]]) -> str:
    """The SHA-256 of ``rows`` as canonical JSON (sorted keys, no NaN): what a stored run's rows must hash to."""
    text = json.dumps(rows, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def _no_constant(name: str) -> Any:
    raise ValueError(f"{name} is not a number a run stores")


def _shape_problem(run: RunSpec, rows: Any) -> str | None:
    """Why ``rows`` are not the rows of ``run`` (None when they have its shape)."""
    from shieldgame.scripts.sweep_runs import FIXED_COLUMNS, world_starts

    if not isinstance(rows, list):
        return f"its rows are a {type(rows).__name__}, not a list"
    expected = [(shield.name, start) for shield in run.shields for start in world_starts(run.world, run)]
    if len(rows) != len(expected):
        return f"it holds {len(rows)} rows; the run has {len(expected)} deployments"
    for i, (row, (shield, start)) in enumerate(zip(rows, expected)):
        if not isinstance(row, dict):
            return f"row {i} is a {type(row).__name__}, not a table"
        missing = [c for c in FIXED_COLUMNS if c not in row]
        if missing:
            return f"row {i} has no column {', '.join(missing[:3])}"
        if row["run"] != run.key or row["shield"] != shield or row["start"] != start:
            return f"row {i} is not the run's deployment of {shield!r} from cell {start}"
    return None


class RunStore:
    """Finished runs under ``folder`` (``<out>/runs``), by key."""

    def __init__(self, folder: str | os.PathLike[str]) -> None:
        self.folder = Path(folder)
        self.log = self.folder / "log.txt"

    def check(self, runs: Iterable[RunSpec] = ()) -> None:
        """Refuse a store the sweep could not write (ResultSetError), before any work.

        The folder must be a folder (or absent), ``log.txt`` and the file of
        every run in ``runs`` a regular file (or absent).
        """
        if self.folder.exists() and not self.folder.is_dir():
            raise ResultSetError(f"{self.folder} exists and is not a folder")
        check_target(self.log)
        for run in runs:
            check_target(self.path(run.key))

    def prepare(self) -> None:
        """Make the folder and remove the temporary files that killed sweeps left in it."""
        self.check()
        self.folder.mkdir(parents=True, exist_ok=True)
        clean_stale_temps(self.folder)

    def path(self, key: str) -> Path:
        return self.folder / f"{key}.json"

    def load(self, run: RunSpec) -> list[dict[str, Any]] | None:
        """The stored rows of ``run``, or None when it has not finished or its file is not to be trusted.

        A file that exists but is not this run's intact result is named on
        stderr (one line) and the run is executed again.
        """
        path = self.path(run.key)
        try:
            text = path.read_text(encoding="utf-8")
        except FileNotFoundError:
            return None
        except (OSError, UnicodeDecodeError) as err:
            return self._distrust(path, f"cannot be read ({type(err).__name__})")
        try:
            data = json.loads(text, parse_constant=_no_constant)
        except (ValueError, RecursionError) as err:
            return self._distrust(path, f"is not JSON ({type(err).__name__}: {str(err)[:80]})")
        if not isinstance(data, dict) or data.get("key") != run.key or data.get("config") != run.config():
            return self._distrust(path, "is not this configuration's run")
        rows = data.get("rows")
        try:
            intact = isinstance(rows, list) and data.get("rows_sha256") == rows_digest(rows)
        except (TypeError, ValueError, RecursionError):
            intact = False
        if not intact:
            return self._distrust(path, "rows do not match their digest (edited, or written by an older version)")
        problem = _shape_problem(run, rows)
        if problem is not None:
            return self._distrust(path, problem)
        return rows

    @staticmethod
    def _distrust(path: Path, reason: str) -> None:
        print(f"sweep: note: {path}: {reason}; running it again", file=sys.stderr)
        return None

    def save(self, run: RunSpec, rows: list[dict[str, Any]], seconds: float) -> None:
        """Write ``run``'s rows and their digest as one complete file, then log the run."""
        payload = (
            json.dumps(
                {
                    "key": run.key,
                    "config": run.config(),
                    "seconds": seconds,
                    "rows": rows,
                    "rows_sha256": rows_digest(rows),
                },
                allow_nan=False,
            )
            + "\n"
        ).encode("utf-8")
        atomic_write(self.path(run.key), lambda handle: handle.write(payload))
        with open(self.log, "a", encoding="utf-8") as handle:
            handle.write(f"{os.getpid()} {run.key} {seconds:.3f}\n")
