"""Atomic file writes: a temporary file beside the target, flushed to disk, then moved over it.

Writes go to a temporary file in the target directory, are flushed to disk,
then moved over the target with ``os.replace`` (atomic on POSIX and Windows):
an interrupted save leaves the previous file intact, never half a file. The
checkpoints (:mod:`shieldgame.agents.checkpoint`) and the result sets write
through these functions.
"""

from __future__ import annotations

import errno
import os
import re
import tempfile
from os import PathLike
from pathlib import Path
from typing import Any, Callable

__all__ = ["atomic_write", "stage_file", "sync_directory", "clean_stale_temps"]

#: a temporary file of :func:`stage_file`/:func:`atomic_write`: ``.<name>.<pid>-<random>.tmp``
_TEMP_NAME = re.compile(r"^\..+\.(?P<pid>[0-9]+)-[A-Za-z0-9_]+\.tmp$")


def stage_file(path: str | PathLike[str], write: Callable[[Any], None]) -> Path:
    """Call ``write(binary_file)`` on a new temporary file beside ``path``, flushed to disk; returns its path.

    The temporary name (``.<name>.<pid>-<random>.tmp``) carries the writer's
    process id, so :func:`clean_stale_temps` can tell a killed writer's
    leftovers from a live one's. On any error the temporary file is removed.
    The caller moves it into place (``os.replace``) or removes it.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.{os.getpid()}-", suffix=".tmp", dir=path.parent)
    try:
        # mkstemp makes the file private (0600); give it the mode a plain open() would.
        os.chmod(tmp_name, 0o666 & ~_umask())
        with os.fdopen(fd, "wb") as handle:
            write(handle)
            handle.flush()
            os.fsync(handle.fileno())
    except BaseException:
        _unlink_quietly(tmp_name)
        raise
    return Path(tmp_name)


def atomic_write(path: str | PathLike[str], write: Callable[[Any], None]) -> Path:
    """Call ``write(binary_file)`` on a temporary file, then rename it onto ``path``.

    The temporary file lives in the same directory so the rename never
    crosses file systems. On any error the temporary file is removed and the
    old ``path`` (if any) is untouched.
    """
    path = Path(path)
    tmp = stage_file(path, write)
    try:
        os.replace(tmp, path)
    except BaseException:
        _unlink_quietly(tmp)
        raise
    sync_directory(path.parent)
    return path


def sync_directory(folder: str | PathLike[str]) -> None:
    """Flush a directory's entries (renames, new files) to disk where the platform allows it."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:  # Windows cannot open a directory; its renames are durable without this
        return
    try:
        os.fsync(fd)
    except OSError as err:
        if err.errno not in (errno.EINVAL, errno.ENOTSUP, errno.EBADF):  # file systems that cannot sync a directory
            raise
    finally:
        os.close(fd)


def clean_stale_temps(folder: str | PathLike[str]) -> list[Path]:
    """Remove the temporary files that killed writers left in ``folder``; returns what was removed.

    Only names made by :func:`stage_file` whose process is no longer running
    are removed (a live writer's, this process's included, are kept).
    """
    removed = []
    try:
        entries = list(Path(folder).iterdir())
    except OSError:
        return removed
    for entry in entries:
        match = _TEMP_NAME.match(entry.name)
        if match is None or _alive(int(match["pid"])):
            continue
        try:
            if entry.is_file() and not entry.is_symlink():
                entry.unlink()
                removed.append(entry)
        except OSError:
            pass
    return removed


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError, OSError):
        return True  # someone else's process, or a pid we cannot ask about: keep its files
    return True


def _unlink_quietly(name: str | PathLike[str]) -> None:
    try:
        os.unlink(name)
    except FileNotFoundError:
        pass


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask
