"""Result sets: a command's output files, complete or recognisably not.

Every command that writes results (``reproduce``, ``train``, ``demo --gif``,
``bench``, ``soak --json``) writes them as one *result set* of a folder,
named after its main output (``table2``, ``sweep_k``,
``dyna-q-paper-gate-train-seed0``, ``bench``), in three steps:

1. :meth:`ResultSet.prepare`, before any work: the folder can be made and
   written, no file of the set belongs to another set of the folder (a
   folder such as ``results/`` holds several), and temporary files that
   killed runs left there are removed;
2. the files are *staged* (written to temporary files and flushed to disk)
   while the run works; nothing of an earlier run is touched yet;
3. :meth:`ResultSet.commit`: the set's earlier manifest is removed, the
   staged files are renamed into place, and last the manifest
   ``<name>.manifest.json`` is written: the command, its options, and every
   file with its size and SHA-256.

So a manifest on disk always describes exactly the files it lists (unless
someone edits them afterwards, which the hashes show), and a set without its
manifest is an incomplete one: a run killed during its commit, or a run still
working (``train --checkpoint-every`` replaces its checkpoint as it goes, and
removes the manifest before the first replacement). Readers of outputs
(``demo --checkpoint``, ``train --resume``) call :func:`check_output`, which
names what is missing or stale.

A file that fails to render (an optional figure) is recorded in the manifest
under ``"failed"`` with the error instead of losing the rest of the set.
"""

from __future__ import annotations

import hashlib
import json
import os
import stat
import sys
import time
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

from shieldgame.agents.checkpoint import atomic_write, clean_stale_temps, stage_file, sync_directory

__all__ = [
    "MANIFEST_SUFFIX",
    "ResultSetError",
    "ResultSet",
    "manifest_path",
    "read_manifest",
    "verify",
    "find_set",
    "check_output",
    "jsonable",
    "check_target",
]

MANIFEST_SUFFIX = ".manifest.json"
FORMAT = "shieldgame-result-set"
FORMAT_VERSION = 1


class ResultSetError(ValueError):
    """A result set that cannot be written (a claimed name, an unwritable folder) or read (missing or stale files)."""


def check_target(path: str | os.PathLike[str]) -> None:
    """Refuse an output path the atomic rename must not replace: anything but a regular file or a new path.

    A character or block device (``/dev/null``), a FIFO, a socket, a folder
    and a symbolic link (to anything: the rename would replace the link, not
    what it names) are refused with a ResultSetError naming the path and what
    it is; a path below a regular file is refused too. Every command that
    writes calls this (through :meth:`ResultSet.prepare`) before any work.
    """
    path = Path(path)
    try:
        mode = os.lstat(path).st_mode
    except FileNotFoundError:
        return
    except NotADirectoryError:
        raise ResultSetError(
            f"{path}: cannot create the folder {path.parent}: a path above it is not a folder"
        ) from None
    except ValueError as err:  # an embedded NUL byte
        raise ResultSetError(f"{str(path)!r}: not a usable path: {err}") from None
    except OSError as err:
        raise ResultSetError(f"{path}: cannot inspect it: {err.strerror or err}") from None
    if stat.S_ISREG(mode):
        return
    kinds = (
        (stat.S_ISLNK, "a symbolic link"),
        (stat.S_ISDIR, "a folder"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
        (stat.S_ISFIFO, "a FIFO"),
        (stat.S_ISSOCK, "a socket"),
    )
    what = next((text for test, text in kinds if test(mode)), "not a regular file")
    raise ResultSetError(
        f"{path} is {what}; an output must be a regular file or a new path (it would be replaced by the output)"
    )


def manifest_path(folder: str | os.PathLike[str], name: str) -> Path:
    """Where the manifest of set ``name`` in ``folder`` lives."""
    return Path(folder) / f"{name}{MANIFEST_SUFFIX}"


def jsonable(value: Any) -> Any:
    """``value`` (an argparse namespace's contents: paths, tuples, numbers) as plain JSON data."""
    if isinstance(value, Mapping):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, (str, int, float, bool)) or value is None:
        return value
    return str(value)


def _sha256(path: Path) -> tuple[str, int]:
    digest = hashlib.sha256()
    size = 0
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
            size += len(block)
    return digest.hexdigest(), size


def read_manifest(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The manifest at ``path``, checked for its shape; ResultSetError naming the file otherwise."""
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise
    except (OSError, UnicodeDecodeError, ValueError, RecursionError) as err:
        raise ResultSetError(f"{path}: not a readable result-set manifest: {err}") from None
    files = data.get("files") if isinstance(data, dict) else None
    if (
        not isinstance(data, dict)
        or data.get("format") != FORMAT
        or not isinstance(files, dict)
        or not all(
            isinstance(v, dict) and isinstance(v.get("sha256"), str) and isinstance(v.get("bytes"), int)
            for v in files.values()
        )
    ):
        raise ResultSetError(f"{path}: not a shieldgame result-set manifest")
    if data.get("version") != FORMAT_VERSION:
        raise ResultSetError(
            f"{path}: result-set manifest version {data.get('version')!r}, this code reads version {FORMAT_VERSION}"
        )
    return data


def _kind(command: str) -> str:
    """``"shieldgame train --seed 3"`` -> ``"train"``."""
    words = command.split()
    return words[1] if len(words) > 1 and words[0] == "shieldgame" else (words[0] if words else "")


def _manifests(folder: Path) -> list[Path]:
    try:
        return sorted(p for p in folder.iterdir() if p.name.endswith(MANIFEST_SUFFIX) and p.is_file())
    except OSError:
        return []


def verify(folder: str | os.PathLike[str], name: str) -> dict[str, Any]:
    """The manifest of set ``name`` after checking every file it lists; ResultSetError naming what is wrong.

    Missing files, files whose contents changed since the manifest was written
    (stale), and a missing manifest (an incomplete set) are all named.
    """
    folder = Path(folder)
    path = manifest_path(folder, name)
    try:
        manifest = read_manifest(path)
    except FileNotFoundError:
        present = sorted(p.name for p in folder.glob(f"{name}*") if p.is_file()) if folder.is_dir() else []
        hint = f" ({', '.join(present)} present)" if present else ""
        raise ResultSetError(
            f"result set {name!r} in {folder} has no manifest {path.name}{hint}: it is incomplete "
            "(a run was interrupted, or is still running)"
        ) from None
    missing, stale = [], []
    for filename, entry in manifest["files"].items():
        file = folder / filename
        if not file.is_file():
            missing.append(filename)
            continue
        digest, size = _sha256(file)
        if (digest, size) != (entry["sha256"], entry["bytes"]):
            stale.append(filename)
    if missing or stale:
        parts = ([f"missing {', '.join(missing)}"] if missing else []) + (
            [f"stale (changed since the manifest was written) {', '.join(stale)}"] if stale else []
        )
        raise ResultSetError(f"result set {name!r} in {folder} is not intact: {'; '.join(parts)}")
    return manifest


def find_set(path: str | os.PathLike[str]) -> tuple[str, dict[str, Any]] | None:
    """``(set name, manifest)`` of the set in ``path``'s folder that lists ``path``, or None."""
    path = Path(path)
    for candidate in _manifests(path.parent):
        try:
            manifest = read_manifest(candidate)
        except (ResultSetError, FileNotFoundError):
            continue
        if path.name in manifest["files"] or path.name in manifest.get("failed", {}):
            return candidate.name[: -len(MANIFEST_SUFFIX)], manifest
    return None


def check_output(path: str | os.PathLike[str], *, require: bool = False) -> dict[str, Any] | None:
    """For a reader of ``path``: the verified manifest of its set, or None if no set lists it.

    Raises ResultSetError naming the missing or stale files when ``path``
    belongs to a set that is not intact, and (with ``require``) when no
    complete set lists ``path``.
    """
    path = Path(path)
    found = find_set(path)
    if found is None:
        if require:
            raise ResultSetError(
                f"{path} is not listed in a result-set manifest in {path.parent}: it is not from a complete run"
            )
        return None
    name, _ = found
    manifest = verify(path.parent, name)
    if path.name in manifest.get("failed", {}):
        raise ResultSetError(
            f"{path} is missing from result set {name!r}: its writing failed ({manifest['failed'][path.name]})"
        )
    return manifest


class ResultSet:
    """One run's output files in ``folder``: staged while the run works, committed with a manifest last.

    Args:
        folder: the output folder (made by :meth:`prepare`).
        name: the set's name; its manifest is ``<name>.manifest.json``.
        command: the command line that makes the set (recorded).
        options: the run's options (recorded, as JSON).
        files: the file names the set will hold, where known up front (checked by :meth:`prepare`).

    Use as a context manager: leaving the block with an exception removes
    the staged files and leaves the folder as it was (apart from what
    :meth:`replace_now` already wrote).
    """

    def __init__(
        self,
        folder: str | os.PathLike[str],
        name: str,
        *,
        command: str,
        options: Mapping[str, Any] | None = None,
        files: Iterable[str] = (),
    ) -> None:
        if not name or "/" in name or os.sep in name:
            raise ValueError(f"a result set's name must be a plain file name stem, got {name!r}")
        self.folder = Path(folder)
        self.name = name
        self.command = command
        self.options = jsonable(dict(options or {}))
        self.planned = list(dict.fromkeys(files))
        self.manifest = manifest_path(self.folder, name)
        self._staged: dict[str, Path] = {}
        self._written: list[str] = []  # placed by replace_now
        self._failed: dict[str, str] = {}
        self._invalidated = False

    @property
    def kind(self) -> str:
        """The command's name (``reproduce``, ``train``, ...): a set of another kind is another run's."""
        return _kind(self.command)

    # -- before any work ----------------------------------------------------
    def prepare(self) -> list[Path]:
        """Check that the set can be written, before any work; returns the stale temporary files removed.

        Raises ResultSetError with the reason (the folder cannot be made or
        written, a planned file belongs to another result set of the folder).
        """
        folder = self.folder
        if folder.exists() and not folder.is_dir():
            raise ResultSetError(f"{folder} exists and is not a folder")
        for name in self.planned + [self.manifest.name]:
            check_target(folder / name)
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except (OSError, ValueError) as err:
            reason = getattr(err, "strerror", None) or err
            raise ResultSetError(f"cannot create the folder {folder}: {reason}") from None
        if not os.access(folder, os.W_OK | os.X_OK):
            raise ResultSetError(f"the folder {folder} is not writable")
        self._check_claims(self.planned)
        return clean_stale_temps(folder)

    def _check_claims(self, names: Iterable[str]) -> None:
        names = set(names)
        for candidate in _manifests(self.folder):
            try:
                manifest = read_manifest(candidate)
            except ResultSetError:
                continue
            set_name = candidate.name[: -len(MANIFEST_SUFFIX)]
            owner = str(manifest.get("command", "?"))
            if candidate == self.manifest:
                if _kind(owner) != self.kind:
                    raise ResultSetError(
                        f"{candidate} is the manifest of another command's result set ({owner!r}); "
                        "choose another output name"
                    )
                continue
            taken = sorted(names & (set(manifest["files"]) | set(manifest.get("failed", {}))))
            if taken:
                raise ResultSetError(
                    f"{', '.join(taken)} in {self.folder} belong{'s' if len(taken) == 1 else ''} to "
                    f"result set {set_name!r} ({owner!r}); choose another output name"
                )

    # -- while the run works ------------------------------------------------
    def add(self, filename: str, write: Callable[[Any], None] | bytes, *, optional: bool = False) -> bool:
        """Stage ``filename``: ``write(binary_file)`` or the bytes given; True if it was staged.

        With ``optional`` (a figure), an error while writing is recorded in the
        manifest under ``"failed"`` and reported on stderr instead of raised,
        so the rest of the set is kept.
        """
        self._check_name(filename)
        writer = (lambda handle: handle.write(write)) if isinstance(write, (bytes, bytearray)) else write
        try:
            tmp = stage_file(self.folder / filename, writer)
        except Exception as err:
            if not optional:
                raise
            self.record_failure(filename, err)
            return False
        old = self._staged.pop(filename, None)
        if old is not None:
            old.unlink(missing_ok=True)
        self._staged[filename] = tmp
        return True

    def record_failure(self, filename: str, error: BaseException) -> None:
        """Record that ``filename`` (an optional file) could not be made, and say so on stderr."""
        self._check_name(filename)
        self._failed[filename] = f"{type(error).__name__}: {error}"
        print(
            f"{self.command.split(' --')[0]}: warning: could not write {self.folder / filename}: "
            f"{type(error).__name__}: {error}; the rest of the results are kept",
            file=sys.stderr,
        )

    def add_file(self, filename: str, write_to: Callable[[Path], None]) -> None:
        """Stage ``filename`` through ``write_to(path)``, for writers that take a path (``learner.save``).

        ``path`` is a temporary name of this run beside the final one; the
        writer may replace it atomically.
        """
        self._check_name(filename)
        tmp = stage_file(self.folder / filename, lambda handle: None)  # reserves a temporary name of this process
        try:
            write_to(tmp)
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
        old = self._staged.pop(filename, None)
        if old is not None:
            old.unlink(missing_ok=True)
        self._staged[filename] = tmp

    def replace_now(self, filename: str, write: Callable[[Path], None]) -> None:
        """Write ``filename`` in place now (atomically) through ``write(path)``, e.g. a periodic checkpoint.

        The set's manifest is removed first: from then until :meth:`commit`
        the set is recognisably incomplete.
        """
        self._check_name(filename)
        self.invalidate()
        write(self.folder / filename)
        if filename not in self._written:
            self._written.append(filename)

    def invalidate(self) -> None:
        """Remove the set's earlier manifest (once): its files are about to change."""
        if self._invalidated:
            return
        try:
            self.manifest.unlink()
        except FileNotFoundError:
            pass
        else:
            sync_directory(self.folder)
        self._invalidated = True

    def _check_name(self, filename: str) -> None:
        if not filename or Path(filename).name != filename or filename.endswith(MANIFEST_SUFFIX):
            raise ValueError(f"a result-set file must be a plain file name (not a manifest), got {filename!r}")
        if filename not in self.planned:
            check_target(self.folder / filename)
            self._check_claims([filename])
            self.planned.append(filename)

    @property
    def failed(self) -> dict[str, str]:
        """Files whose writing failed (optional ones): name -> error."""
        return dict(self._failed)

    # -- the end ----------------------------------------------------------------
    def commit(self) -> Path:
        """Move the staged files into place and write the manifest last; returns the manifest's path."""
        entries = {}
        for filename, tmp in self._staged.items():
            digest, size = _sha256(tmp)
            entries[filename] = {"sha256": digest, "bytes": size}
        for filename in self._written:
            if filename not in entries:
                digest, size = _sha256(self.folder / filename)
                entries[filename] = {"sha256": digest, "bytes": size}
        manifest = {
            "format": FORMAT,
            "version": FORMAT_VERSION,
            "name": self.name,
            "command": self.command,
            "options": self.options,
            "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            "files": {k: entries[k] for k in sorted(entries)},
        }
        if self._failed:
            manifest["failed"] = dict(sorted(self._failed.items()))
        for filename in list(self._staged) + [self.manifest.name]:  # again: a path may have changed while it worked
            check_target(self.folder / filename)
        self.invalidate()
        for filename in list(self._staged):
            os.replace(self._staged[filename], self.folder / filename)
            del self._staged[filename]
        sync_directory(self.folder)
        data = (json.dumps(manifest, indent=2, ensure_ascii=False) + "\n").encode("utf-8")
        atomic_write(self.manifest, lambda handle: handle.write(data))
        return self.manifest

    def discard(self) -> None:
        """Remove the staged files (the folder keeps what it had)."""
        for tmp in self._staged.values():
            tmp.unlink(missing_ok=True)
        self._staged.clear()

    def __enter__(self) -> "ResultSet":
        return self

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        if exc_type is not None:
            self.discard()

    @property
    def paths(self) -> list[Path]:
        """The paths of the set's files (staged, written or planned)."""
        names = list(dict.fromkeys(self.planned + list(self._staged) + self._written))
        return [self.folder / n for n in names if n not in self._failed]
