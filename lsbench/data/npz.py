"""Reading user-supplied ``.npz`` files, with errors that name the file and the field.

One reader for every command: :func:`load_arrays` reads named arrays whole (``lsbench
evaluate``), :func:`iter_profiles` streams the profiles of a batch in chunks
(``lsbench solve``, whose memory does not grow with B). Both open the archive with
:mod:`zipfile` and read each member's ``.npy`` header themselves, so that nothing is
ever unpickled and a bad file gets the same one-line error from either.
"""

from __future__ import annotations

import math
import zipfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from lsbench.errors import InputError, input_file_problem

__all__ = ["CHUNK_BYTES", "MAX_N", "iter_profiles", "load_arrays"]

FloatArray = NDArray[np.float64]

# Rows per chunk are chosen so one chunk of k and of mu is about this many bytes.
CHUNK_BYTES = 16 << 20
MAX_N = 100_001
# What a damaged archive or member raises while it is read.
_READ_ERRORS = (OSError, zipfile.BadZipFile, ValueError, EOFError)


def _unreadable(path: Path, exc: BaseException, argument: str) -> InputError:
    return InputError(f"data file {path} is not a readable .npz file: {exc}",
                      argument=argument, value=str(path))


class _Archive(zipfile.ZipFile):
    """A zip archive on a file opened here, and closed with it: zipfile leaks the file it
    opens itself when the archive is unreadable (Python 3.11, a truncated .npz)."""

    def __init__(self, path: Path) -> None:
        self._file = path.open("rb")
        try:
            super().__init__(self._file)
        except BaseException:
            self._file.close()
            raise

    def close(self) -> None:
        try:
            super().close()
        finally:
            self._file.close()


def _open(path: Path, required: tuple[str, ...], argument: str) -> zipfile.ZipFile:
    """The archive at ``path``, refused unless it is a readable zip holding ``required``."""
    if (problem := input_file_problem(path)) is not None:
        raise InputError(f"data file {path}: {problem}", argument=argument, value=str(path))
    try:
        archive = _Archive(path)
    except _READ_ERRORS as exc:
        raise _unreadable(path, exc, argument) from None
    names = {n.removesuffix(".npy") for n in archive.namelist()}
    missing = [name for name in required if name not in names]
    if missing:
        archive.close()
        raise InputError(f"data file {path} lacks {', '.join(missing)} (it has: "
                         f"{', '.join(sorted(names)) or 'nothing'})", argument=missing[0],
                         where=str(path))
    return archive


class _Member:
    """One ``.npy`` member of an open archive: its header, read without its data."""

    def __init__(self, archive: zipfile.ZipFile, name: str, path: Path) -> None:
        self.name, self.path = name, path
        self.handle = archive.open(f"{name}.npy")
        try:
            self._header()
        except BaseException:
            self.handle.close()
            raise

    def _header(self) -> None:
        name, path = self.name, self.path
        version = np.lib.format.read_magic(self.handle)
        if version == (1, 0):
            header = np.lib.format.read_array_header_1_0(self.handle)
        elif version in ((2, 0), (3, 0)):
            header = np.lib.format.read_array_header_2_0(self.handle)
        else:
            raise ValueError(f"unknown .npy format version {version}")
        self.shape, self.fortran, self.dtype = header
        if self.dtype.hasobject or self.dtype.kind not in "biuf":
            raise InputError(f"data file {path}: field {name} is not a numeric array "
                             f"without pickled objects (dtype {self.dtype})", argument=name,
                             where=str(path))

    def rows(self, count: int, n: int) -> FloatArray:
        """The next ``count`` rows of ``n`` values, as float64."""
        return self._read(count * n).reshape(count, n)

    def whole(self) -> FloatArray:
        """The whole array, in its shape, as float64 (the member is closed after)."""
        with self.handle:
            return self._read(math.prod(self.shape)).reshape(
                self.shape, order="F" if self.fortran else "C")

    def _read(self, values: int) -> FloatArray:
        want = values * self.dtype.itemsize
        blob = self.handle.read(want)
        if len(blob) != want:
            raise InputError(f"data file {self.path}: field {self.name} is truncated",
                             argument=self.name, where=str(self.path))
        return np.frombuffer(blob, dtype=self.dtype).astype(np.float64)


def load_arrays(
    path: str | Path, required: tuple[str, ...], optional: tuple[str, ...] = (),
    *, argument: str = "data",
) -> dict[str, FloatArray]:
    """The named float64 arrays of the ``.npz`` at ``path`` (``optional`` ones when present).

    Never unpickles. Errors name the file, the field and ``argument`` (the CLI's name
    for the path).
    """
    path = Path(path)
    with _open(path, required, argument) as archive:
        present = {n.removesuffix(".npy") for n in archive.namelist()}
        try:
            return {name: _Member(archive, name, path).whole()
                    for name in (*required, *(o for o in optional if o in present))}
        except InputError:  # a ValueError, already worded
            raise
        except _READ_ERRORS as exc:
            raise _unreadable(path, exc, argument) from None


def iter_profiles(path: Path, chunk_bytes: int = CHUNK_BYTES, *, argument: str = "DATA"
                  ) -> tuple[FloatArray, tuple[int, ...],
                             Iterator[tuple[int, FloatArray, FloatArray]]]:
    """``a`` (n,), the batch shape (``()`` or ``(B,)``) and an iterator of
    ``(start, k, mu)`` chunks of rows, read from ``path`` without loading k or mu
    whole, so memory does not grow with B. Never unpickles; errors as
    :func:`load_arrays`'s."""
    archive = _open(path, ("a", "k", "mu"), argument)
    members: dict[str, _Member] = {}

    def close() -> None:
        for member in members.values():
            member.handle.close()
        archive.close()

    try:
        for name in ("a", "k", "mu"):
            members[name] = _Member(archive, name, path)
        a, shape, fixed, step = _layout(path, members, chunk_bytes)
    except InputError:  # a ValueError, already worded
        close()
        raise
    except _READ_ERRORS as exc:
        close()
        raise _unreadable(path, exc, argument) from None
    rows = shape[0] if shape else 1
    n = a.size

    def chunks() -> Iterator[tuple[int, FloatArray, FloatArray]]:
        try:
            for start in range(0, rows, step):
                count = min(step, rows - start)
                k, mu = (fixed[name] if name in fixed else members[name].rows(count, n)
                         for name in ("k", "mu"))
                yield start, np.broadcast_to(k, (count, n)), np.broadcast_to(mu, (count, n))
        except InputError:
            raise
        except _READ_ERRORS as exc:
            raise _unreadable(path, exc, argument) from None
        finally:
            close()

    return a, shape, chunks()


def _layout(path: Path, members: dict[str, _Member], chunk_bytes: int) -> tuple[
        FloatArray, tuple[int, ...], dict[str, FloatArray], int]:
    """``a``, the batch shape, the profiles shared by every row and the rows per chunk
    of a streamed file, its shapes checked."""
    a_member = members["a"]
    if len(a_member.shape) != 1 or not 3 <= a_member.shape[0] <= MAX_N:
        raise InputError(f"data file {path}: a has shape {a_member.shape}, expected (n,) "
                         f"with 3 <= n <= {MAX_N}", argument="a", value=a_member.shape,
                         where=str(path))
    n = int(a_member.shape[0])
    a = a_member.rows(1, n).reshape(n)
    batch: set[int] = set()
    for name in ("k", "mu"):
        member = members[name]
        if len(member.shape) not in (1, 2) or member.shape[-1] != n:
            raise InputError(f"data file {path}: {name} has shape {member.shape}, expected "
                             f"(n,) or (B, n) with n = {n}", argument=name,
                             value=member.shape, where=str(path))
        if member.fortran and len(member.shape) > 1:
            raise InputError(f"data file {path}: field {name} is stored in Fortran order; "
                             "save it C-ordered (np.ascontiguousarray) to solve it in chunks",
                             argument=name, where=str(path))
        if len(member.shape) == 2:
            batch.add(int(member.shape[0]))
    if len(batch) > 1:
        raise InputError(f"data file {path}: k and mu have different batch sizes "
                         f"{sorted(batch)}", argument="mu", value=sorted(batch),
                         where=str(path))
    rows = batch.pop() if batch else 1
    if rows == 0:
        raise InputError(f"data file {path} holds no profiles (B = 0)", argument="k",
                         value=0, where=str(path))
    shape: tuple[int, ...] = (rows,) if any(len(members[name].shape) == 2
                                            for name in ("k", "mu")) else ()
    step = max(1, chunk_bytes // (8 * n))
    # Whole blocks of the solver's 2048 rows where they fit (no short block per chunk).
    # A row's result does not depend on its chunk: on one machine and one solver path
    # the output is the one-shot solve's, bit for bit.
    step = step // 2048 * 2048 or step
    fixed = {name: members[name].rows(1, n) for name in ("k", "mu")
             if len(members[name].shape) == 1}
    return a, shape, fixed, step
