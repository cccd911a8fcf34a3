"""Output paths checked before any work: an output never replaces an input or a device.

Every command that writes (``--out``, ``--plot``, a checkpoint folder) checks its
output here first, so that a mistyped path cannot replace the store it reads, a
dataset or plugin it was given, or a checkpoint folder it loads from. Outputs are
written by an atomic rename (:mod:`lsbench.atomic`), which would replace a device
node, a FIFO or a socket with a regular file: those are refused too. Paths are
compared as the file system resolves them (symbolic links and ``..`` followed).
"""

from __future__ import annotations

import os
import stat
from collections.abc import Iterable
from pathlib import Path
from typing import NoReturn

from lsbench.errors import InputError

__all__ = ["Named", "check_output_file", "check_output_folder", "special_kind", "store_inputs"]

# (argument, path) pairs: the inputs of a command as the user named them; None: not given.
Named = Iterable[tuple[str, "str | os.PathLike[str] | None"]]


def store_inputs(store: str | os.PathLike[str], argument: str = "--store"
                 ) -> list[tuple[str, Path]]:
    """The store's files as inputs: the database and SQLite's ``-wal`` and ``-shm``."""
    path = Path(store)
    return [(argument, path), *((argument, path.with_name(path.name + end))
                                for end in ("-wal", "-shm"))]


def special_kind(path: str | os.PathLike[str]) -> str | None:
    """``"a FIFO"``, ``"a device node"`` or ``"a socket"`` for such a file at ``path``
    (links followed), else None (a regular file, a folder, or nothing)."""
    try:
        mode = os.stat(path).st_mode
    except (OSError, ValueError):
        return None
    if stat.S_ISFIFO(mode):
        return "a FIFO"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device node"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return None


def _real(path: str | os.PathLike[str]) -> Path:
    return Path(os.path.realpath(path))


def _within(path: Path, folder: Path) -> bool:
    return path == folder or folder in path.parents


def _refuse(argument: str, path: str | os.PathLike[str], reason: str) -> NoReturn:
    raise InputError(f"{argument} {path} {reason}", argument=argument, value=str(path))


def _given(inputs: Named) -> list[tuple[str, str | os.PathLike[str], Path]]:
    return [(name, value, _real(value)) for name, value in inputs if value is not None]


def check_output_file(path: str | os.PathLike[str], argument: str, *, inputs: Named = (),
                      folders: Named = ()) -> None:
    """Refuse ``path`` as the file ``argument`` writes (:class:`InputError`, one line).

    Refused: a device node, FIFO or socket; a folder; the same file as one of
    ``inputs`` (the store, a data file, a plugin); a path inside one of ``folders``
    (a checkpoint folder the command reads).
    """
    kind = special_kind(path)
    if kind is not None:
        _refuse(argument, path, f"is {kind}, not a regular file: an output replaces "
                "the file at its path, so it is refused")
    if Path(path).is_dir():
        _refuse(argument, path, "is a folder")
    real = _real(path)
    for name, value, resolved in _given(inputs):
        if resolved == real:
            _refuse(argument, path, f"is {name} {value}: writing it would replace that "
                    "input; choose another path")
    for name, value, resolved in _given(folders):
        if _within(real, resolved):
            _refuse(argument, path, f"is inside {name} {value}, which this command reads; "
                    "choose a path outside it")


def _blocked(path: Path, *, leaf: bool) -> Path | None:
    """The first existing part of ``path`` that is not a folder (``path`` itself too when
    ``leaf``: it is to be a folder), else None."""
    parts = [*reversed(path.parents), *([path] if leaf else [])]
    for part in parts:
        if part.exists() and not part.is_dir():
            return part
    return None


def check_output_folder(path: str | os.PathLike[str], argument: str, *, inputs: Named = (),
                        written: Iterable[str | os.PathLike[str]] = (),
                        files: Iterable[str | os.PathLike[str]] = ()) -> None:
    """Refuse ``path`` as the folder ``argument`` writes into (:class:`InputError`).

    ``written`` are the folders under ``path`` that the command replaces or fills, and
    ``files`` the files it writes there. Refused: an existing file (the store, a FIFO,
    any non-folder) at ``path`` or in the way of one of those; a special file (device,
    FIFO, socket) at one of ``files``; and an input of ``inputs`` that lies in one of
    them. Checked before any work, so that a long fit is not lost to a bad path.
    """
    target = Path(path)
    given = _given(inputs)
    if target.exists() and not target.is_dir():
        same = [f"{name} {value}, " for name, value, resolved in given
                if resolved == _real(target)]
        _refuse(argument, path, f"is {''.join(same[:1])}{special_kind(target) or 'a file'}, "
                "not a folder")
    outputs = [(Path(p), True) for p in written]
    outputs += [(Path(p), False) for p in files]
    for part, is_folder in outputs:
        blocked = _blocked(part, leaf=is_folder)
        if blocked is not None:
            _refuse(argument, path, f"cannot hold the output: {blocked} is "
                    f"{special_kind(blocked) or 'a file'}, not a folder")
        if not is_folder and special_kind(part) is not None:
            _refuse(argument, path, f"cannot hold the output: {part} is "
                    f"{special_kind(part)}, not a regular file")
        resolved_part = _real(part)
        for name, value, resolved in given:
            if _within(resolved, resolved_part):
                _refuse(argument, path, f"would overwrite {name} {value}, which lies in "
                        f"{part}; choose another folder")
