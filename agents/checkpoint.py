"""Checkpoints shared by all learners: atomic writes, a format version, and checks on load.

Two containers, one convention:

* tabular learners write ``.npz``: their arrays plus a ``__meta__`` entry, a
  JSON string (so loading never needs pickle);
* the torch learner writes a ``torch.save`` dict ``{"meta": <json str>,
  "state_dict": ...}`` loaded with ``weights_only=True``.

The metadata always holds ``format_version``, ``kind`` (which learner),
``arena_name``, ``config`` and the array ``shapes``; :func:`check_meta` compares
them with what the caller expects and raises :class:`CheckpointError` (a
``ValueError``) naming the mismatch.

Writes go to a temporary file in the target directory, are flushed to disk,
then moved over the target with ``os.replace`` (atomic on POSIX and Windows):
an interrupted save leaves the previous checkpoint intact, never half a file.

Tabular checkpoints may also carry the training state (``planning_pairs``,
``rng_state``, ``curve_*`` arrays and ``extra["progress"]``) that makes a run
resumable; these are optional entries of format version 1 (a reader that does
not know them ignores them, and :meth:`agents.dyna_q.DynaQ.load` still reads
files without them), so the version did not change.
"""

from __future__ import annotations

import json
import os
import tempfile
import zipfile
from os import PathLike
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping

import numpy as np

__all__ = [
    "FORMAT_VERSION", "CheckpointError", "atomic_write", "save_npz", "load_npz",
    "check_meta", "check_shape", "save_torch", "load_torch",
]

FORMAT_VERSION = 1
_META_KEY = "__meta__"


class CheckpointError(ValueError):
    """A checkpoint that cannot be used: unreadable, wrong version, or not for this learner/arena."""


def atomic_write(path: str | PathLike[str], write: Callable[[Any], None]) -> Path:
    """Call ``write(binary_file)`` on a temporary file, then rename it onto ``path``.

    The temporary file lives in the same directory so the rename never
    crosses file systems. On any error the temporary file is removed and the
    old ``path`` (if any) is untouched.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        # mkstemp makes the file private (0600); give it the mode a plain open() would.
        os.chmod(tmp_name, 0o666 & ~_umask())
        with os.fdopen(fd, "wb") as handle:
            write(handle)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp_name, path)
    except BaseException:
        try:
            os.unlink(tmp_name)
        except FileNotFoundError:
            pass
        raise
    return path


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _meta(kind: str, arena_name: str | None, config: Mapping[str, Any], shapes: Mapping[str, tuple[int, ...]],
          extra: Mapping[str, Any] | None) -> dict[str, Any]:
    return {
        "format_version": FORMAT_VERSION,
        "kind": kind,
        "arena_name": arena_name,
        "config": dict(config),
        "shapes": {k: list(v) for k, v in shapes.items()},
        "extra": dict(extra or {}),
    }


def check_meta(path: Any, meta: Mapping[str, Any], *, kind: str | None = None, arena_name: str | None = None) -> None:
    """Raise :class:`CheckpointError` unless ``meta`` has this format version, ``kind`` and ``arena_name``.

    ``None`` for ``kind`` or ``arena_name`` means "do not check". An arena name
    stored as ``None`` (a learner that never saw a named arena) matches any.
    """
    version = meta.get("format_version")
    if version != FORMAT_VERSION:
        raise CheckpointError(f"{path}: checkpoint format version {version!r}, this code reads version {FORMAT_VERSION}")
    if kind is not None and meta.get("kind") != kind:
        raise CheckpointError(f"{path}: checkpoint is for learner {meta.get('kind')!r}, expected {kind!r}")
    stored = meta.get("arena_name")
    if arena_name is not None and stored is not None and stored != arena_name:
        raise CheckpointError(f"{path}: checkpoint was trained on arena {stored!r}, expected {arena_name!r}")


def check_shape(path: Any, name: str, actual: Iterable[int], expected: Iterable[int] | None) -> None:
    """Raise :class:`CheckpointError` if ``actual`` differs from ``expected`` (None: no check)."""
    if expected is None:
        return
    if tuple(actual) != tuple(expected):
        raise CheckpointError(f"{path}: {name} has shape {tuple(actual)}, expected {tuple(expected)}")


# -- .npz (tabular learners) -------------------------------------------------
def save_npz(
    path: str | PathLike[str], *, kind: str, arena_name: str | None, config: Mapping[str, Any],
    arrays: Mapping[str, np.ndarray], extra: Mapping[str, Any] | None = None,
) -> Path:
    """Write ``arrays`` and their metadata to ``path`` atomically; returns the path."""
    if _META_KEY in arrays:
        raise ValueError(f"array name {_META_KEY!r} is reserved for the metadata")
    shapes = {k: np.shape(v) for k, v in arrays.items()}
    meta = json.dumps(_meta(kind, arena_name, config, shapes, extra))
    payload = {k: np.asarray(v) for k, v in arrays.items()}
    payload[_META_KEY] = np.array(meta)
    # np.savez would append ".npz" to a bare file name; writing to an open file does not.
    return atomic_write(path, lambda handle: np.savez(handle, **payload))


def load_npz(
    path: str | PathLike[str], *, kind: str | None = None, arena_name: str | None = None,
    required: Iterable[str] = (),
) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Read a checkpoint written by :func:`save_npz`: ``(meta, arrays)``.

    Checks the format version, ``kind``, ``arena_name``, that the ``required``
    arrays are present and that every array has its recorded shape.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no checkpoint at {path}")
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except (zipfile.BadZipFile, EOFError, OSError, ValueError, KeyError) as err:
        raise CheckpointError(f"{path}: not a readable checkpoint (truncated or corrupt file?): {err}") from err
    if _META_KEY not in arrays:
        raise CheckpointError(f"{path}: no {_META_KEY!r} entry; not a shieldgame checkpoint")
    try:
        meta = json.loads(str(arrays.pop(_META_KEY)))
    except json.JSONDecodeError as err:
        raise CheckpointError(f"{path}: corrupt checkpoint metadata: {err}") from err
    if not isinstance(meta, dict):
        raise CheckpointError(f"{path}: corrupt checkpoint metadata (not a mapping)")
    check_meta(path, meta, kind=kind, arena_name=arena_name)
    missing = [k for k in required if k not in arrays]
    if missing:
        raise CheckpointError(f"{path}: checkpoint lacks arrays {missing}")
    for key, shape in meta.get("shapes", {}).items():
        if key not in arrays:
            raise CheckpointError(f"{path}: checkpoint lacks array {key!r} listed in its metadata")
        check_shape(path, key, arrays[key].shape, shape)
    return meta, arrays


# -- torch (the Q-network) ---------------------------------------------------
def save_torch(
    path: str | PathLike[str], *, kind: str, arena_name: str | None, config: Mapping[str, Any],
    state_dict: Mapping[str, Any], extra: Mapping[str, Any] | None = None,
) -> Path:
    """Write a torch state dict with metadata atomically (imports torch only here)."""
    import torch

    shapes = {k: tuple(v.shape) for k, v in state_dict.items() if hasattr(v, "shape")}
    payload = {"meta": json.dumps(_meta(kind, arena_name, config, shapes, extra)), "state_dict": dict(state_dict)}
    return atomic_write(path, lambda handle: torch.save(payload, handle))


def load_torch(
    path: str | PathLike[str], *, kind: str | None = None, arena_name: str | None = None,
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Read a checkpoint written by :func:`save_torch`: ``(meta, state_dict)`` with the same checks."""
    import pickle

    import torch

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no checkpoint at {path}")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except (RuntimeError, EOFError, OSError, ValueError, pickle.UnpicklingError, zipfile.BadZipFile) as err:
        raise CheckpointError(f"{path}: not a readable checkpoint (truncated or corrupt file?): {err}") from err
    if not isinstance(payload, dict) or "meta" not in payload or "state_dict" not in payload:
        raise CheckpointError(f"{path}: not a shieldgame torch checkpoint (expected keys 'meta' and 'state_dict')")
    try:
        meta = json.loads(payload["meta"])
    except (TypeError, json.JSONDecodeError) as err:
        raise CheckpointError(f"{path}: corrupt checkpoint metadata: {err}") from err
    check_meta(path, meta, kind=kind, arena_name=arena_name)
    state_dict = payload["state_dict"]
    for key, shape in meta.get("shapes", {}).items():
        if key not in state_dict:
            raise CheckpointError(f"{path}: state dict lacks {key!r} listed in its metadata")
        check_shape(path, key, state_dict[key].shape, shape)
    return meta, state_dict
