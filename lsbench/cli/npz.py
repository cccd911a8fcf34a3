"""Reading user-supplied .npz files with errors that name the file and the field."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from lsbench.errors import InputError

if TYPE_CHECKING:
    import numpy as np
    from numpy.typing import NDArray

    FloatArray = NDArray[np.float64]


__all__ = ["load_profiles"]


def load_profiles(path: Path) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``a`` (n,), ``k`` and ``mu`` ((n,) or (B, n)) from an .npz file."""
    from lsbench.data.npz import load_arrays

    arrays = load_arrays(path, ("a", "k", "mu"), argument="DATA")
    for name in ("k", "mu"):
        if arrays[name].ndim not in (1, 2):
            raise InputError(
                f"{path}: {name} has shape {arrays[name].shape}, expected (n,) or (B, n)",
                argument=name, value=arrays[name].shape, where=str(path),
            )
    return arrays["a"], arrays["k"], arrays["mu"]
