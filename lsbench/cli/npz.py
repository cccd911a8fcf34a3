"""Reading user-supplied .npz files with errors that name the file and the field."""

from __future__ import annotations

import zipfile
from pathlib import Path
from typing import TYPE_CHECKING

from lsbench.errors import InputError

if TYPE_CHECKING:
    import numpy as np
    from numpy.typing import NDArray

    FloatArray = NDArray[np.float64]


__all__ = ["load_arrays", "load_profiles"]


def load_arrays(
    path: Path, required: tuple[str, ...], optional: tuple[str, ...] = ()
) -> dict[str, NDArray[np.float64]]:
    """Load the named float arrays from ``path``; never unpickles (allow_pickle=False)."""
    import numpy as np

    if not path.is_file():
        raise InputError(f"{path}: no such file", argument="DATA", value=str(path))
    try:
        with np.load(path, allow_pickle=False) as data:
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
                        f"{path}: field {name} is not numeric ({exc})", argument=name,
                        where=str(path),
                    ) from None
            return out
    except (OSError, zipfile.BadZipFile, ValueError) as exc:
        if isinstance(exc, InputError):
            raise
        raise InputError(f"{path} is not a readable .npz file: {exc}", argument="DATA",
                         value=str(path)) from None



def load_profiles(path: Path) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``a`` (n,), ``k`` and ``mu`` ((n,) or (B, n)) from an .npz file."""
    arrays = load_arrays(path, ("a", "k", "mu"))
    for name in ("k", "mu"):
        if arrays[name].ndim not in (1, 2):
            raise InputError(
                f"{path}: {name} has shape {arrays[name].shape}, expected (n,) or (B, n)",
                argument=name, value=arrays[name].shape, where=str(path),
            )
    return arrays["a"], arrays["k"], arrays["mu"]
