"""Atomic file writes: a reader sees the old file or the new one, never half of either."""

from __future__ import annotations

import errno
import os
import stat
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

__all__ = ["atomic_path", "write_atomic"]


@contextmanager
def atomic_path(path: str | os.PathLike[str], *, suffix: str = "",
                mode: int = 0o644) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success it replaces ``path``, durably:
    the temporary file is fsynced before the rename and the folder after it.

    The caller writes the temporary file by any means (``np.savez``, ``open``); an
    exception leaves ``path`` untouched and removes the temporary. ``mode`` is applied
    before the rename (mkstemp makes files private; published files are for everyone).
    A device node, FIFO or socket at ``path`` is refused (:class:`OSError`): the rename
    would replace it with a regular file.
    """
    target = Path(path)
    _refuse_special(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=suffix)
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, mode)
        # The data reach the disk before the name does, and the name after the rename: a
        # power cut leaves the old file or the whole new one, never an empty file.
        _fsync(tmp)
        os.replace(tmp, target)
        _fsync(target.parent, folder=True)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def _fsync(path: str | os.PathLike[str], *, folder: bool = False) -> None:
    """Flush ``path`` (a file, or with ``folder`` a folder's entries) to the disk."""
    flags = os.O_RDONLY | (getattr(os, "O_DIRECTORY", 0) if folder else 0)
    try:
        fd = os.open(path, flags)
    except OSError:
        if folder:  # a platform that cannot open a folder (Windows) cannot fsync one
            return
        raise
    try:
        os.fsync(fd)
    except OSError as exc:
        # A folder on a filesystem that cannot flush one (some network mounts): the
        # rename is done; there is nothing more to ask of it.
        if not (folder and exc.errno in (errno.EINVAL, errno.ENOTSUP, errno.EBADF)):
            raise
    finally:
        os.close(fd)


def _refuse_special(target: Path) -> None:
    """Raise :class:`OSError` when ``target`` (links followed) exists and is neither a
    regular file nor a folder."""
    try:
        mode = os.stat(target).st_mode
    except OSError:
        return  # nothing there yet (or a dangling link, which the rename replaces)
    if not (stat.S_ISREG(mode) or stat.S_ISDIR(mode)):
        raise OSError(errno.EINVAL, "not a regular file (a device, FIFO or socket): an "
                      "atomic write would replace it", str(target))


def write_atomic(path: str | os.PathLike[str], data: str | bytes, *, mode: int = 0o644) -> None:
    """Write ``data`` (text as UTF-8) to ``path`` atomically."""
    payload = data.encode("utf-8") if isinstance(data, str) else data
    with atomic_path(path, mode=mode) as tmp:
        tmp.write_bytes(payload)
