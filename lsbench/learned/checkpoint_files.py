"""The files of a checkpoint folder, listed and copied without following a link.

Torch-free (``lsbench.learned.checkpoints`` imports torch), so that reproducing and
publishing a board can read its checkpoints' layout anywhere. A checkpoint folder
(``DIR/<row>/seed-<seed>``) written by :meth:`TorchApproximator.save` consists of its
manifest ``checkpoint.json`` and the weights ``weights.pt`` it describes; one written by
another approximator (``krr_laplace.json``) of the files it holds. Either way each must
be a regular file: a symbolic link, FIFO, device or folder there is refused with one
line, never followed or read, and a file is opened with ``O_NOFOLLOW`` and checked again
once open, so that a link swapped in after the listing is refused too.
"""

from __future__ import annotations

import os
import shutil
import stat
from pathlib import Path

from lsbench.errors import InputError

__all__ = ["MANIFEST", "RUNNER_MARK", "WEIGHTS", "checkpoint_files", "copy_checkpoint",
           "file_kind", "real_folder"]

# lsbench.learned.checkpoints' names of the manifest and the weights it describes.
MANIFEST = "checkpoint.json"
WEIGHTS = "weights.pt"
# A checkpoint ``lsbench run`` saved itself (it may refit it when corrupt).
RUNNER_MARK = ".lsbench-run"


def file_kind(mode: int) -> str:
    """What a file of ``mode`` (``os.lstat``) is, in words."""
    for test, name in ((stat.S_ISLNK, "a symbolic link"), (stat.S_ISFIFO, "a FIFO"),
                       (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
                       (stat.S_ISSOCK, "a socket"), (stat.S_ISDIR, "a folder")):
        if test(mode):
            return name
    return "a regular file" if stat.S_ISREG(mode) else "not a regular file"


def _refused(path: Path, what: str) -> InputError:
    return InputError(f"checkpoint file {path} is {what}: refused (a checkpoint holds "
                      "regular files only)", argument="checkpoint", value=str(path))


def real_folder(path: Path) -> bool:
    """Whether ``path`` is a folder and not a link to one; False when it does not exist;
    :class:`InputError` when it is something else (a link, a file, a device)."""
    try:
        mode = os.lstat(path).st_mode
    except OSError:
        return False
    if not stat.S_ISDIR(mode):
        raise _refused(path, file_kind(mode))
    return True


def checkpoint_files(folder: Path, *, mark: bool = False) -> list[str]:
    """The names of the files checkpoint ``folder`` consists of: those its manifest names
    (``checkpoint.json`` and the weights), else every entry; the runner's mark too when
    ``mark`` and present. Each must be a regular file, not a link (:class:`InputError`
    names the first that is not)."""
    entries = sorted(os.listdir(folder))
    names = [n for n in entries if n != RUNNER_MARK]
    if MANIFEST in names:
        names = [n for n in (MANIFEST, WEIGHTS) if n in names]
    if mark and RUNNER_MARK in entries:
        names.append(RUNNER_MARK)
    for name in names:
        mode = os.lstat(folder / name).st_mode
        if not stat.S_ISREG(mode):
            raise _refused(folder / name, file_kind(mode))
    return names


def _copy_regular(source: Path, target: Path) -> None:
    try:
        fd = os.open(source, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK)
    except OSError as exc:
        raise _refused(source, f"unreadable ({exc.strerror or exc})") from None
    with os.fdopen(fd, "rb") as reader:
        mode = os.fstat(reader.fileno()).st_mode
        if not stat.S_ISREG(mode):
            raise _refused(source, file_kind(mode))
        with open(target, "xb") as writer:
            shutil.copyfileobj(reader, writer)


def copy_checkpoint(source: Path, target: Path, *, mark: bool = False) -> list[str]:
    """Copy the files of checkpoint ``source`` (:func:`checkpoint_files`) into a new
    folder ``target``; returns their names."""
    names = checkpoint_files(source, mark=mark)
    target.mkdir(parents=True)
    for name in names:
        _copy_regular(source / name, target / name)
    return names
