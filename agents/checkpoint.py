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
not know them ignores them, and :meth:`shieldgame.agents.dyna_q.DynaQ.load` still reads
files without them), so the version did not change.

A learner's ``config`` carries its credit rule and proposal penalty
(:mod:`shieldgame.credit`) with its other options. A file written before
they existed holds neither; :func:`config_of_file` reads it with the rule its
learner used then, ``"applied"``, not with today's default.
"""

from __future__ import annotations

import json
import math
import zipfile
from os import PathLike
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping

import numpy as np

from shieldgame.agents.atomic_files import atomic_write, clean_stale_temps, stage_file, sync_directory

__all__ = [
    "FORMAT_VERSION",
    "CheckpointError",
    "atomic_write",
    "stage_file",
    "sync_directory",
    "clean_stale_temps",
    "save_npz",
    "load_npz",
    "check_meta",
    "check_shape",
    "save_torch",
    "load_torch",
    "config_of_file",
]

FORMAT_VERSION = 1
_META_KEY = "__meta__"
#: the credit rule of a learner saved before configs carried one: it learned from the applied action
_CREDIT_BEFORE_IT_WAS_STORED = "applied"


class CheckpointError(ValueError):
    """A checkpoint that cannot be used: unreadable, wrong version, or not for this learner/arena."""


def _meta(
    kind: str,
    arena_name: str | None,
    config: Mapping[str, Any],
    shapes: Mapping[str, tuple[int, ...]],
    extra: Mapping[str, Any] | None,
) -> dict[str, Any]:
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
        raise CheckpointError(
            f"{path}: checkpoint format version {version!r}, this code reads version {FORMAT_VERSION}"
        )
    if kind is not None and meta.get("kind") != kind:
        raise CheckpointError(f"{path}: checkpoint is for learner {meta.get('kind')!r}, expected {kind!r}")
    stored = meta.get("arena_name")
    if arena_name is not None and stored is not None and stored != arena_name:
        raise CheckpointError(f"{path}: checkpoint was trained on arena {stored!r}, expected {arena_name!r}")


def config_of_file(config: Any) -> Any:
    """A file's stored config with ``credit`` filled in as ``"applied"`` where a file written before it lacks it.

    Anything but a mapping is returned as it is (the config's own ``from_dict`` refuses it).
    """
    if not isinstance(config, Mapping) or "credit" in config:
        return config
    return {**config, "credit": _CREDIT_BEFORE_IT_WAS_STORED}


def check_shape(path: Any, name: str, actual: Iterable[int], expected: Iterable[int] | None) -> None:
    """Raise :class:`CheckpointError` if ``actual`` differs from ``expected`` (None: no check)."""
    if expected is None:
        return
    if tuple(actual) != tuple(expected):
        raise CheckpointError(f"{path}: {name} has shape {tuple(actual)}, expected {tuple(expected)}")


# -- .npz (tabular learners) -------------------------------------------------
def save_npz(
    path: str | PathLike[str],
    *,
    kind: str,
    arena_name: str | None,
    config: Mapping[str, Any],
    arrays: Mapping[str, np.ndarray],
    extra: Mapping[str, Any] | None = None,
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
    path: str | PathLike[str],
    *,
    kind: str | None = None,
    arena_name: str | None = None,
    required: Iterable[str] = (),
    check_shapes: Callable[[Mapping[str, tuple[int, ...]]], None] | None = None,
) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Read a checkpoint written by :func:`save_npz`: ``(meta, arrays)``.

    Checks the format version, ``kind``, ``arena_name``, that the ``required``
    arrays are present and that every array has its recorded shape. Only the
    small array headers and the metadata are read before these checks: an
    array that its metadata does not list, whose header disagrees with the
    metadata or with the size the archive declares for it, a shape that
    ``check_shapes`` refuses (it is called with ``{name: declared shape}``
    and raises :class:`CheckpointError`: the caller's arena decides), or
    arrays that together exceed the memory budget
    (:mod:`shieldgame.arenas.budget`) are refused before anything is decompressed.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no checkpoint at {path}")
    try:
        with zipfile.ZipFile(path) as archive:
            headers = _npz_headers(path, archive)
            meta = _npz_meta(path, archive, headers)
            check_meta(path, meta, kind=kind, arena_name=arena_name)
            _check_npz_arrays(path, headers, meta["shapes"], required)
            if check_shapes is not None:
                check_shapes({key: shape for key, (_, shape, _) in headers.items()})
            _check_budget(path, sum(info.file_size for info, _, _ in headers.values()))
            arrays = {key: _read_member(archive, info) for key, (info, _, _) in headers.items()}
    except (zipfile.BadZipFile, zipfile.LargeZipFile, EOFError, OSError, ValueError, KeyError) as err:
        if isinstance(err, CheckpointError):
            raise
        raise CheckpointError(f"{path}: not a readable checkpoint (truncated or corrupt file?): {err}") from err
    return meta, arrays


_MAX_META_BYTES = 16 * 2**20
#: integer counters a checkpoint's ``extra`` may carry; each must be an int >= 0
_COUNTERS = ("env_steps", "updates", "global_step", "buffer_next", "buffer_size", "n_states", "n_actions")


def _npz_headers(path: Path, archive: zipfile.ZipFile) -> dict[str, tuple[zipfile.ZipInfo, tuple[int, ...], np.dtype]]:
    """``{array name: (zip entry, shape, dtype)}`` from the .npy headers alone, each checked against its entry size."""
    out = {}
    for info in archive.infolist():
        if not info.filename.endswith(".npy"):
            raise CheckpointError(f"{path}: unexpected entry {info.filename!r}; not a shieldgame checkpoint")
        with archive.open(info) as handle:
            version = np.lib.format.read_magic(handle)
            read = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
            shape, _, dtype = read(handle)
            header_bytes = handle.tell()
        if dtype.hasobject:
            raise CheckpointError(f"{path}: array {info.filename[:-4]!r} holds Python objects; refused (no pickle)")
        declared = header_bytes + math.prod(shape) * dtype.itemsize
        if info.file_size != declared:
            raise CheckpointError(
                f"{path}: array {info.filename[:-4]!r} declares shape {shape} ({declared} bytes) but "
                f"its archive entry holds {info.file_size} bytes; corrupt or tampered file"
            )
        out[info.filename[:-4]] = (info, tuple(shape), dtype)
    return out


def _npz_meta(path: Path, archive: zipfile.ZipFile, headers: dict[str, Any]) -> dict[str, Any]:
    """The checkpoint's metadata, its entry popped from ``headers`` (checked to be a bounded JSON string first)."""
    if _META_KEY not in headers:
        raise CheckpointError(f"{path}: no {_META_KEY!r} entry; not a shieldgame checkpoint")
    info, shape, dtype = headers.pop(_META_KEY)
    if shape != () or dtype.kind != "U" or info.file_size > _MAX_META_BYTES:
        raise CheckpointError(
            f"{path}: the {_META_KEY!r} entry is not a JSON string of at most "
            f"{_MAX_META_BYTES} bytes (got {dtype} {shape}, {info.file_size} bytes)"
        )
    return _parse_meta(path, str(_read_member(archive, info)))


def _check_npz_arrays(
    path: Path, headers: dict[str, Any], shapes: Mapping[str, tuple[int, ...]], required: Iterable[str]
) -> None:
    """The archive's arrays are the ``required`` ones and those its metadata lists, each of its listed shape."""
    missing = [k for k in required if k not in headers]
    if missing:
        raise CheckpointError(f"{path}: checkpoint lacks arrays {missing}")
    for key in shapes:
        if key not in headers:
            raise CheckpointError(f"{path}: checkpoint lacks array {key!r} listed in its metadata")
    for key, (_, shape, _) in headers.items():
        if key not in shapes:
            raise CheckpointError(f"{path}: array {key!r} is not listed in the checkpoint's metadata")
        check_shape(path, key, shape, shapes[key])


def _read_member(archive: zipfile.ZipFile, info: zipfile.ZipInfo) -> np.ndarray:
    with archive.open(info) as handle:
        return np.lib.format.read_array(handle, allow_pickle=False)


def _check_budget(path: Path, n_bytes: int) -> None:
    from shieldgame.arenas.budget import MemoryBudgetError, check_fits

    try:
        check_fits(f"the arrays of checkpoint {path}", n_bytes)
    except MemoryBudgetError as err:
        raise CheckpointError(str(err)) from None


def _parse_meta(path: Any, text: Any) -> dict[str, Any]:
    """The metadata JSON as a dict with well-formed ``shapes``, ``config`` and ``extra``; CheckpointError otherwise."""
    meta = _json_object(path, text)
    meta["shapes"] = _shapes_of(path, meta.get("shapes", {}))
    for key in ("config", "extra"):
        if not isinstance(meta.get(key, {}), dict):
            raise CheckpointError(
                f"{path}: corrupt checkpoint metadata: {key!r} must be a JSON object, got {_brief(meta[key])}"
            )
    _check_extra(path, meta.setdefault("extra", {}))
    return meta


def _json_object(path: Any, text: Any) -> dict[str, Any]:
    """``text`` read as a JSON object, refused when it is not a string, too long, not JSON or not an object."""
    if not isinstance(text, str):
        raise CheckpointError(f"{path}: corrupt checkpoint metadata: expected a JSON string, got {type(text).__name__}")
    if len(text) > _MAX_META_BYTES:
        raise CheckpointError(
            f"{path}: checkpoint metadata of {len(text)} characters; at most {_MAX_META_BYTES} expected"
        )
    try:
        meta = json.loads(text)
    except (json.JSONDecodeError, RecursionError) as err:
        reason = "nested too deeply" if isinstance(err, RecursionError) else str(err)
        raise CheckpointError(f"{path}: corrupt checkpoint metadata: {reason}") from None
    if not isinstance(meta, dict):
        raise CheckpointError(
            f"{path}: corrupt checkpoint metadata (expected a JSON object, got {type(meta).__name__})"
        )
    return meta


def _shapes_of(path: Any, shapes: Any) -> dict[str, tuple[int, ...]]:
    """The metadata's ``shapes`` as ``{name: shape tuple}``, refused unless they are lists of integers >= 0."""
    if not isinstance(shapes, dict) or not all(
        isinstance(v, list) and all(isinstance(d, int) and not isinstance(d, bool) and d >= 0 for d in v)
        for v in shapes.values()
    ):
        raise CheckpointError(
            f"{path}: corrupt checkpoint metadata: 'shapes' must map array names to lists of "
            f"non-negative integers, got {_brief(shapes)}"
        )
    return {k: tuple(v) for k, v in shapes.items()}


def _check_extra(path: Any, extra: dict[str, Any]) -> None:
    """The counters of ``extra`` are integers >= 0 and its ``progress`` an object."""
    for key in _COUNTERS:
        if key in extra and (not isinstance(extra[key], int) or isinstance(extra[key], bool) or extra[key] < 0):
            raise CheckpointError(
                f"{path}: corrupt checkpoint metadata: extra.{key} must be an integer >= 0, got {_brief(extra[key])}"
            )
    if "progress" in extra and not isinstance(extra["progress"], dict):
        raise CheckpointError(
            f"{path}: corrupt checkpoint metadata: extra.progress must be a JSON object, "
            f"got {_brief(extra['progress'])}"
        )


def _brief(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


# -- torch (the Q-network) ---------------------------------------------------
def _check_torch_archive(path: Path) -> None:
    """Refuse a torch zip archive with compressed entries or entries over the memory budget, from its directory."""
    try:
        if not zipfile.is_zipfile(path):
            return  # not torch's zip format: torch.load names what is wrong
        with zipfile.ZipFile(path) as archive:
            infos = archive.infolist()
    except (zipfile.BadZipFile, zipfile.LargeZipFile, OSError) as err:
        raise CheckpointError(f"{path}: not a readable checkpoint (truncated or corrupt file?): {err}") from err
    packed = [info.filename for info in infos if info.compress_type != zipfile.ZIP_STORED]
    if packed:
        raise CheckpointError(
            f"{path}: archive entries {packed[:3]} are compressed; torch.save stores its entries "
            "uncompressed, so this file is refused unread (a compressed entry may inflate to any size)"
        )
    _check_budget(path, sum(info.file_size for info in infos))


def save_torch(
    path: str | PathLike[str],
    *,
    kind: str,
    arena_name: str | None,
    config: Mapping[str, Any],
    state_dict: Mapping[str, Any],
    extra: Mapping[str, Any] | None = None,
) -> Path:
    """Write a torch state dict with metadata atomically (imports torch only here)."""
    import torch

    shapes = {k: tuple(v.shape) for k, v in state_dict.items() if hasattr(v, "shape")}
    payload = {"meta": json.dumps(_meta(kind, arena_name, config, shapes, extra)), "state_dict": dict(state_dict)}
    return atomic_write(path, lambda handle: torch.save(payload, handle))


def load_torch(
    path: str | PathLike[str],
    *,
    kind: str | None = None,
    arena_name: str | None = None,
    nested: Iterable[str] = ("optimizer",),
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Read a checkpoint written by :func:`save_torch`: ``(meta, state_dict)`` with the same checks.

    Every state-dict entry must be a tensor of its recorded shape, except the
    ``nested`` ones (an optimizer's own state dict), which must be mappings.
    Before torch reads anything, the archive's directory is checked: every
    entry must be stored uncompressed, as ``torch.save`` writes them (so the
    file is at least as large as what it holds; a deflated entry could inflate
    to any size), and the entries together must fit the memory budget.
    """
    import pickle

    import torch

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no checkpoint at {path}")
    _check_torch_archive(path)
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except (RuntimeError, EOFError, OSError, ValueError, pickle.UnpicklingError, zipfile.BadZipFile) as err:
        raise CheckpointError(f"{path}: not a readable checkpoint (truncated or corrupt file?): {err}") from err
    if not isinstance(payload, dict) or "meta" not in payload or "state_dict" not in payload:
        raise CheckpointError(f"{path}: not a shieldgame torch checkpoint (expected keys 'meta' and 'state_dict')")
    meta = _parse_meta(path, payload["meta"])
    check_meta(path, meta, kind=kind, arena_name=arena_name)
    state_dict = payload["state_dict"]
    if not isinstance(state_dict, dict):
        raise CheckpointError(f"{path}: the state dict is a {type(state_dict).__name__}, expected a mapping")
    nested = set(nested)
    for key, value in state_dict.items():
        if key in nested:
            if not isinstance(value, dict):
                raise CheckpointError(f"{path}: state dict entry {key!r} must be a mapping, got {type(value).__name__}")
        elif not isinstance(value, torch.Tensor):
            raise CheckpointError(f"{path}: state dict entry {key!r} is a {type(value).__name__}, expected a tensor")
        elif key not in meta["shapes"]:
            raise CheckpointError(f"{path}: state dict entry {key!r} is not listed in the checkpoint's metadata")
    for key, shape in meta["shapes"].items():
        if key not in state_dict:
            raise CheckpointError(f"{path}: state dict lacks {key!r} listed in its metadata")
        if key in nested:
            raise CheckpointError(f"{path}: state dict entry {key!r} cannot have a shape")
        check_shape(path, key, state_dict[key].shape, shape)
    return meta, state_dict
