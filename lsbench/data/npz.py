"""Reading user-supplied ``.npz`` files, with errors that name the file and the field."""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from lsbench.errors import InputError, input_file_problem

__all__ = ["load_arrays"]

FloatArray = NDArray[np.float64]


def load_arrays(
    path: str | Path, required: tuple[str, ...], optional: tuple[str, ...] = (),
    *, argument: str = "data",
) -> dict[str, FloatArray]:
    """The named float64 arrays of the ``.npz`` at ``path`` (``optional`` ones when present).

    Never unpickles (``allow_pickle=False``). Errors name the file, the field and
    ``argument`` (the CLI's name for the path).
    """
    path = Path(path)
    if (problem := input_file_problem(path)) is not None:
        raise InputError(f"data file {path}: {problem}", argument=argument, value=str(path))
    try:
        # The handle is opened here: np.load leaks the one it opens itself when the zip
        # is unreadable (numpy 2.4, a truncated .npz).
        with path.open("rb") as handle, np.load(handle, allow_pickle=False) as data:
            present = set(data.files)
            missing = [name for name in required if name not in present]
            if missing:
                has = ", ".join(sorted(present)) or "nothing"
                raise InputError(
                    f"{path} lacks {', '.join(missing)} (it has: {has})",
                    argument=missing[0], where=str(path),
                )
            out = {}
            for name in (*required, *(o for o in optional if o in present)):
                try:
                    out[name] = np.asarray(data[name], dtype=np.float64)
                except (TypeError, ValueError) as exc:
                    raise InputError(
                        f"{path}: field {name} is not a numeric array without pickled objects "
                        f"({exc})", argument=name,
                        where=str(path),
                    ) from None
            return out
    # TypeError: np.load gave an .npy array, which is no context manager.
    except (OSError, zipfile.BadZipFile, ValueError, EOFError, TypeError) as exc:
        if isinstance(exc, InputError):
            raise
        raise InputError(f"data file {path} is not a readable .npz without pickled objects: "
                         f"{exc}", argument=argument, value=str(path)) from None
