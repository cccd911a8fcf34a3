"""Input checks shared by the operators: one place that words the error messages."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from lsbench.errors import InputError

__all__ = ["as_profile", "as_scalar_batch", "broadcast_profiles", "locate", "refuse_masked"]

FloatArray = NDArray[np.float64]


def locate(flat_index: int, shape: tuple[int, ...]) -> str:
    """Word a flat index into ``shape`` (..., n) as ``"index i of sample s"``."""
    idx = np.unravel_index(flat_index, shape)
    where = f"index {int(idx[-1])}"
    if len(shape) == 2:
        where += f" of sample {int(idx[0])}"
    elif len(shape) > 2:
        where += f" of sample {tuple(int(i) for i in idx[:-1])}"
    return where


def refuse_masked(name: str, values: object) -> None:
    """Refuse a numpy masked array by name: its mask would be dropped silently (a NaN under
    the mask then surfaces far away as a confusing non-finite value)."""
    if isinstance(values, np.ma.MaskedArray):
        raise InputError(f"{name} is a masked array ({int(np.ma.count_masked(values))} values "
                         "masked); lsbench takes plain arrays: fill or drop the masked "
                         "values first (numpy.ma.filled, numpy.ma.compressed)",
                         argument=name, value="masked array")


def _sample_word(index: tuple[int, ...]) -> str:
    if not index:
        return ""
    if len(index) == 1:
        return f" in sample {index[0]}"
    return f" in sample {index}"


def as_profile(
    name: str, values: ArrayLike, n: int, *, nonnegative: bool = True, nonzero: bool = False,
    check_values: bool = True,
) -> FloatArray:
    """Return ``values`` as a float64 array of shape (..., n), checked.

    Raises :class:`InputError` naming ``name``, the first offending value and its
    index when a value is non-finite or negative, when the last axis is not n,
    or (``nonzero``) when a whole profile is identically zero. ``check_values=False``
    checks the shape only, for callers that check the values on the fly and come back
    here to word the error.
    """
    refuse_masked(name, values)
    try:
        arr = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name} is not a numeric array: {exc}", argument=name) from None
    if arr.ndim == 0 or arr.shape[-1] != n:
        raise InputError(
            f"{name} has shape {arr.shape}, expected (..., {n}) to match the age grid",
            argument=name, value=arr.shape,
        )
    if not check_values:
        return arr
    # Two reductions decide the common case: min is NaN if any value is, and a
    # non-finite max or min flags infinities. Only a failing array is searched.
    lo, hi = (float(arr.min()), float(arr.max())) if arr.size else (0.0, 0.0)
    # math.isfinite on the two Python floats: np.isfinite costs microseconds a call, and
    # a batch-1 predict validates two profiles per call.
    if not (math.isfinite(lo) and math.isfinite(hi)):
        i = int(np.flatnonzero(~np.isfinite(arr))[0])
        raise InputError(
            f"{name} has a non-finite value {arr.flat[i]} at {locate(i, arr.shape)}",
            argument=name, value=float(arr.flat[i]), where=locate(i, arr.shape),
        )
    if nonnegative and lo < 0:
        i = int(np.flatnonzero(arr < 0)[0])
        raise InputError(
            f"{name} has a negative value {arr.flat[i]:.6g} at {locate(i, arr.shape)}",
            argument=name, value=float(arr.flat[i]), where=locate(i, arr.shape),
        )
    # One non-negative profile with a positive maximum is not identically zero: the
    # common case (a batch-1 predict) needs no further pass over the values.
    if nonzero and not (nonnegative and arr.size == n and hi > 0):
        zero = ~(arr != 0).any(axis=-1)
        if zero.any():
            index = tuple(int(i) for i in np.argwhere(zero)[0]) if zero.ndim else ()
            raise InputError(
                f"{name} is identically zero{_sample_word(index)}",
                argument=name, value=0.0, where=_sample_word(index).strip(),
            )
    return arr


def as_scalar_batch(name: str, values: ArrayLike) -> FloatArray:
    """Return a float64 array of scalars (any shape), checked finite."""
    refuse_masked(name, values)
    try:
        arr = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name} is not numeric: {exc}", argument=name) from None
    finite = np.isfinite(arr)
    if not finite.all():
        i = int(np.flatnonzero(~finite.ravel())[0])
        index = tuple(int(j) for j in np.unravel_index(i, arr.shape))
        where = f"sample {index}" if arr.ndim else ""
        raise InputError(
            f"{name} has a non-finite value {arr.flat[i]}" + (f" at {where}" if where else ""),
            argument=name, value=float(arr.flat[i]), where=where,
        )
    return arr


def broadcast_profiles(**profiles: FloatArray) -> tuple[FloatArray, ...]:
    """Broadcast profiles of shape (..., n) together, naming them when they do not fit."""
    shapes = {name: arr.shape for name, arr in profiles.items()}
    try:
        return tuple(np.broadcast_arrays(*profiles.values()))
    except ValueError:
        described = ", ".join(f"{name} {shape}" for name, shape in shapes.items())
        first = next(iter(shapes))
        raise InputError(
            f"mismatched shapes: {described} do not broadcast together",
            argument=first, value=shapes[first],
        ) from None
