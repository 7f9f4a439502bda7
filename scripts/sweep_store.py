"""The run store of a sweep: one file per finished run, written atomically, so a killed sweep resumes.

``<out>/runs/<key>.json`` holds a run's configuration and its rows; it is
written to a temporary file, flushed and renamed into place
(:func:`shieldgame.agents.checkpoint.atomic_write`), so a file under a run's
key is always a complete run, and a sweep killed at any moment loses at most
the runs it was executing. A file whose configuration does not match its key
(edited, or from another code version) is not trusted: the run is executed
again. ``<out>/runs/log.txt`` gets one line per run executed (process id,
key, seconds): what a resumed sweep ran, for people and for the tests.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from shieldgame.agents.checkpoint import atomic_write, clean_stale_temps
from shieldgame.scripts.sweep_grid import RunSpec

__all__ = ["RunStore"]


class RunStore:
    """Finished runs under ``folder`` (``<out>/runs``), by key."""

    def __init__(self, folder: str | os.PathLike[str]) -> None:
        self.folder = Path(folder)
        self.log = self.folder / "log.txt"

    def prepare(self) -> None:
        """Make the folder and remove the temporary files that killed sweeps left in it."""
        self.folder.mkdir(parents=True, exist_ok=True)
        clean_stale_temps(self.folder)

    def path(self, key: str) -> Path:
        return self.folder / f"{key}.json"

    def load(self, run: RunSpec) -> list[dict[str, Any]] | None:
        """The stored rows of ``run``, or None when it has not finished (or its file is not this run's)."""
        try:
            data = json.loads(self.path(run.key).read_text(encoding="utf-8"))
        except (FileNotFoundError, ValueError, UnicodeDecodeError, OSError):
            return None
        if not isinstance(data, dict) or data.get("key") != run.key or data.get("config") != run.config():
            return None
        rows = data.get("rows")
        return rows if isinstance(rows, list) else None

    def save(self, run: RunSpec, rows: list[dict[str, Any]], seconds: float) -> None:
        """Write ``run``'s rows as one complete file, then log the run."""
        payload = (json.dumps({"key": run.key, "config": run.config(), "seconds": seconds, "rows": rows},
                              allow_nan=False) + "\n").encode("utf-8")
        atomic_write(self.path(run.key), lambda handle: handle.write(payload))
        with open(self.log, "a", encoding="utf-8") as handle:
            handle.write(f"{os.getpid()} {run.key} {seconds:.3f}\n")
