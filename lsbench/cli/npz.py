"""Reading user-supplied .npz files with errors that name the file and the field."""

from __future__ import annotations

import zipfile
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING

from lsbench.errors import InputError, input_file_problem

if TYPE_CHECKING:
    import numpy as np
    from numpy.typing import NDArray

    FloatArray = NDArray[np.float64]


__all__ = ["iter_profiles"]

# Rows per chunk are chosen so one chunk of k and of mu is about this many bytes.
CHUNK_BYTES = 16 << 20
# Whole-array reads (the grid, a Fortran-ordered array) are refused beyond this.
MAX_WHOLE_BYTES = 256 << 20
MAX_N = 100_001


class _Member:
    """One ``.npy`` member of an open .npz: its header, read without its data."""

    def __init__(self, archive: zipfile.ZipFile, name: str, path: Path) -> None:
        import numpy as np

        self.name = name
        self.handle = archive.open(f"{name}.npy")
        version = np.lib.format.read_magic(self.handle)
        if version == (1, 0):
            header = np.lib.format.read_array_header_1_0(self.handle)
        elif version in ((2, 0), (3, 0)):
            header = np.lib.format.read_array_header_2_0(self.handle)
        else:
            raise ValueError(f"unknown .npy format version {version}")
        self.shape, self.fortran, self.dtype = header
        if self.dtype.hasobject or self.dtype.kind not in "biuf":
            raise InputError(f"{path}: field {name} is not numeric (dtype {self.dtype})",
                             argument=name, where=str(path))
        if self.fortran and len(self.shape) > 1:
            raise InputError(f"{path}: field {name} is stored in Fortran order; save it "
                             "C-ordered (np.ascontiguousarray) to solve it in chunks",
                             argument=name, where=str(path))

    def rows(self, count: int, n: int) -> NDArray[np.float64]:
        """The next ``count`` rows of ``n`` values, as float64."""
        import numpy as np

        want = count * n * self.dtype.itemsize
        blob = self.handle.read(want)
        if len(blob) != want:
            raise ValueError(f"field {self.name} is truncated")
        return np.frombuffer(blob, dtype=self.dtype).astype(np.float64).reshape(count, n)


def iter_profiles(path: Path, chunk_bytes: int = CHUNK_BYTES) -> tuple[
        FloatArray, tuple[int, ...], Iterator[tuple[int, FloatArray, FloatArray]]]:
    """``a`` (n,), the batch shape (``()`` or ``(B,)``) and an iterator of
    ``(start, k, mu)`` chunks of rows, read from ``path`` without loading k or mu
    whole, so memory does not grow with B. Never unpickles."""
    import numpy as np

    if (problem := input_file_problem(path)) is not None:
        raise InputError(f"{path}: {problem}", argument="DATA", value=str(path))
    try:
        archive = zipfile.ZipFile(path)
        names = {n.removesuffix(".npy") for n in archive.namelist()}
        missing = [n for n in ("a", "k", "mu") if n not in names]
        if missing:
            raise InputError(f"{path} lacks {', '.join(missing)} (it has: "
                             f"{', '.join(sorted(names)) or 'nothing'})", argument=missing[0],
                             where=str(path))
        members = {name: _Member(archive, name, path) for name in ("a", "k", "mu")}
    except (OSError, zipfile.BadZipFile, ValueError, EOFError) as exc:
        if isinstance(exc, InputError):
            raise
        raise InputError(f"{path} is not a readable .npz file: {exc}", argument="DATA",
                         value=str(path)) from None
    a_member = members["a"]
    if len(a_member.shape) != 1 or not 3 <= a_member.shape[0] <= MAX_N:
        raise InputError(f"{path}: a has shape {a_member.shape}, expected (n,) with 3 <= n "
                         f"<= {MAX_N}", argument="a", value=a_member.shape, where=str(path))
    n = int(a_member.shape[0])
    try:
        a = a_member.rows(1, n).reshape(n)
    except ValueError as exc:
        raise InputError(f"{path}: {exc}", argument="a", where=str(path)) from None
    batch: set[int] = set()
    for name in ("k", "mu"):
        found = members[name].shape
        if len(found) not in (1, 2) or found[-1] != n:
            raise InputError(f"{path}: {name} has shape {found}, expected (n,) or (B, n) "
                             f"with n = {n}",
                             argument=name, value=found, where=str(path))
        if len(found) == 2:
            batch.add(int(found[0]))
    if len(batch) > 1:
        raise InputError(f"{path}: k and mu have different batch sizes {sorted(batch)}",
                         argument="mu", value=sorted(batch), where=str(path))
    rows = batch.pop() if batch else 1
    if rows == 0:
        raise InputError(f"{path} holds no profiles (B = 0)", argument="k", value=0,
                         where=str(path))
    shape: tuple[int, ...] = (rows,) if len(members["k"].shape) == 2 or len(
        members["mu"].shape) == 2 else ()
    step = max(1, chunk_bytes // (8 * n))
    # Whole blocks of the solver's 2048 rows where they fit (no short block per chunk).
    # A row's result does not depend on its chunk: on one machine and one solver path
    # the output is the one-shot solve's, bit for bit.
    step = step // 2048 * 2048 or step
    fixed = {name: members[name].rows(1, n) for name in ("k", "mu")
             if len(members[name].shape) == 1}

    def chunks() -> Iterator[tuple[int, FloatArray, FloatArray]]:
        try:
            for start in range(0, rows, step):
                count = min(step, rows - start)
                k, mu = (fixed[name] if name in fixed else members[name].rows(count, n)
                         for name in ("k", "mu"))
                yield start, np.broadcast_to(k, (count, n)), np.broadcast_to(mu, (count, n))
        except (OSError, zipfile.BadZipFile, ValueError, EOFError) as exc:
            raise InputError(f"{path} is not a readable .npz file: {exc}", argument="DATA",
                             value=str(path)) from None
        finally:
            archive.close()

    return a, shape, chunks()
