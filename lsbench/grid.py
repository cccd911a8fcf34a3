"""The age grid and the one quadrature every operator shares.

The quadrature is composite Lagrange interpolation: each cell ``[a_j, a_{j+1}]``
is integrated exactly for the polynomial of degree ``p - 1`` through ``p``
neighbouring nodes (centred where possible, shifted at the ends). With
``p = 6`` the local error is O(h^7) and the global error O(h^6), both for the
cumulative integral ``int_0^{a_i} f`` and for the full integral ``int_0^A f``.
The trapezoid rule (p = 2) leaves ζ errors near 2e-5 on the paper's families at
n = 501; this rule leaves at most 2e-10 there (against n = 2001; most below 1e-11).

Because the full integral is the sum of the cell integrals, the outer weights
``w`` are the column sums of the cell weights: cumulative and outer integrals
are one quadrature, which is what makes the discrete identities of
:mod:`lsbench.operators` hold to rounding.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from fractions import Fraction
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from lsbench.errors import GridError

__all__ = ["DEFAULT_A", "DEFAULT_N", "QUADRATURE_ORDER", "AgeGrid", "age_grid", "as_grid"]

DEFAULT_A = 1.0
DEFAULT_N = 501
QUADRATURE_ORDER = 6
# Relative tolerance on the spacing: grids written by linspace pass, grids with
# a misplaced node fail.
_UNIFORM_RTOL = 1e-9

FloatArray = NDArray[np.float64]


def _solve_exact(matrix: list[list[Fraction]], rhs: list[Fraction]) -> list[Fraction]:
    """Gaussian elimination in exact rationals (the systems are at most 6x6)."""
    size = len(rhs)
    aug = [[*row, rhs[i]] for i, row in enumerate(matrix)]
    for col in range(size):
        pivot = next(r for r in range(col, size) if aug[r][col] != 0)
        aug[col], aug[pivot] = aug[pivot], aug[col]
        for r in range(size):
            if r != col and aug[r][col] != 0:
                factor = aug[r][col] / aug[col][col]
                aug[r] = [x - factor * y for x, y in zip(aug[r], aug[col], strict=True)]
    return [aug[i][size] / aug[i][i] for i in range(size)]


@lru_cache(maxsize=64)
def _cell_weights(offsets: tuple[int, ...]) -> tuple[float, ...]:
    """Weights (in units of h) integrating the interpolant on nodes ``offsets`` over [0, 1].

    Exact for polynomials of degree ``len(offsets) - 1``; computed in rationals so
    that the weights are correctly rounded.
    """
    p = len(offsets)
    vandermonde = [[Fraction(o) ** r for o in offsets] for r in range(p)]
    moments = [Fraction(1, r + 1) for r in range(p)]
    return tuple(float(x) for x in _solve_exact(vandermonde, moments))


def _shifted_cells(p: int) -> tuple[int, int]:
    """How many cells at the start and at the end use a shifted (one-sided) stencil."""
    nb = p // 2 - 1
    return nb, p - 2 - nb


def _stencil_start(cell: int, n: int, p: int) -> int:
    return min(max(cell - (p // 2 - 1), 0), n - p)


@dataclass(frozen=True, eq=False)
class AgeGrid:
    """A uniform age grid ``a_i = i h``, ``i = 0..n-1``, ``h = A / (n - 1)``.

    Attributes
    ----------
    n, A, h:
        Number of points, maximum age and spacing.
    a:
        The nodes, shape (n,).
    order:
        Order ``p`` of the quadrature (6, or ``n`` when fewer points exist).
    weights:
        Outer weights ``w``, shape (n,): ``int_0^A f ≈ w @ f``.
    moment_weights:
        Weights ``ŵ``, shape (n,), with ``ŵ @ f = sum_i w_i int_{a_i}^A f``, a quadrature
        of ``int_0^A a f(a) da`` (Fubini); used for κ so that ``<π0, n> = κ`` exactly.
    """

    n: int
    A: float
    order: int = field(init=False)
    h: float = field(init=False)
    a: FloatArray = field(init=False, repr=False)
    interior: FloatArray = field(init=False, repr=False)
    head: FloatArray = field(init=False, repr=False)
    tail: FloatArray = field(init=False, repr=False)
    weights: FloatArray = field(init=False, repr=False)
    moment_weights: FloatArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if self.n < 3:
            raise GridError(
                f"a must have at least 3 points, got {self.n}", argument="a", value=self.n
            )
        if not (np.isfinite(self.A) and self.A > 0):
            raise GridError(f"a must end at A > 0, got A = {self.A}", argument="a", value=self.A)
        p = min(QUADRATURE_ORDER, self.n)
        h = self.A / (self.n - 1)
        set_ = object.__setattr__
        set_(self, "order", p)
        set_(self, "h", h)
        a = np.arange(self.n, dtype=np.float64) * h
        a[-1] = self.A
        set_(self, "a", a)
        cells = self._cell_matrix(p)
        # Cells whose stencil is shifted at the ends: the first nb and the last nt,
        # handled by small dense blocks in `cell_integrals`.
        nb, nt = _shifted_cells(p)
        interior = np.array(_cell_weights(tuple(range(-nb, p - nb))), dtype=np.float64) * h
        set_(self, "interior", interior)
        set_(self, "head", cells[:nb, :p].copy())
        set_(self, "tail", cells[self.n - 1 - nt :, self.n - p :].copy())
        w = cells.sum(axis=0)
        set_(self, "weights", w)
        c = np.cumsum(w)[:-1]
        set_(self, "moment_weights", c @ cells)
        for name in ("a", "interior", "head", "tail", "weights", "moment_weights"):
            getattr(self, name).setflags(write=False)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, AgeGrid) and (self.n, self.A) == (other.n, other.A)

    def __hash__(self) -> int:
        return hash((self.n, self.A))

    def _cell_matrix(self, p: int) -> FloatArray:
        """Dense (n - 1, n) matrix of cell weights; built once per grid."""
        cells = np.zeros((self.n - 1, self.n))
        for j in range(self.n - 1):
            s = _stencil_start(j, self.n, p)
            cells[j, s : s + p] = np.array(_cell_weights(tuple(range(s - j, s - j + p)))) * self.h
        return cells

    def integrate(self, f: FloatArray) -> FloatArray:
        """``int_0^A f(a) da`` for f of shape (..., n); returns shape (...).

        Summed along each row by einsum, never BLAS: a gemv sums the last rows of a
        batch in another order, so a sample's integral would depend on its neighbours.
        """
        return np.asarray(np.einsum("...n,n->...", f, self.weights), dtype=np.float64)

    def cell_integrals(self, f: FloatArray) -> FloatArray:
        """``int_{a_j}^{a_{j+1}} f`` for f of shape (..., n); returns shape (..., n - 1)."""
        flat = np.ascontiguousarray(f, dtype=np.float64).reshape(-1, self.n)
        out = np.empty(flat.shape, dtype=np.float64)
        self._cells_into(flat, out)
        return out[:, 1:].reshape((*np.shape(f)[:-1], self.n - 1))

    def _cells_into(self, f: FloatArray, out: FloatArray) -> None:
        """Cell integrals of f (B, n) into ``out[:, 1:]`` (B, n); ``out[:, 0]`` is untouched.

        The interior cells share one stencil, applied by one correlation pass (row by
        row); the shifted cells at the ends are two small products, by einsum rather than
        BLAS so that each row's sums do not depend on the batch around it.
        """
        # Imported here: the grid is imported by every layer, scipy.ndimage only by what
        # integrates cumulatively (listing plugins loads no scipy).
        from scipy.ndimage import correlate1d

        p, n = self.order, self.n
        nb, nt = _shifted_cells(p)
        # With an even-length filter, correlate1d's output at i + 1 is the cell starting
        # at i - nb, so out[:, j + 1] holds cell j for every interior cell.
        correlate1d(f, self.interior, axis=-1, output=out, mode="constant")
        cells = out[:, 1:]
        if nb:
            cells[:, :nb] = np.einsum("bq,jq->bj", f[:, :p], self.head)
        if nt:
            cells[:, n - 1 - nt :] = np.einsum("bq,jq->bj", f[:, n - p :], self.tail)

    def cumulative(self, f: FloatArray) -> FloatArray:
        """``int_0^{a_i} f`` for f of shape (..., n); returns shape (..., n), zero at i = 0."""
        flat = np.ascontiguousarray(f, dtype=np.float64).reshape(-1, self.n)
        out = np.empty(flat.shape, dtype=np.float64)
        self.cumulative_into(flat, out)
        return out.reshape(np.shape(f))

    def cumulative_into(self, f: FloatArray, out: FloatArray) -> None:
        """:meth:`cumulative` of f (B, n) written into ``out`` (B, n), with no allocation."""
        self._cells_into(f, out)
        out[:, 0] = 0.0
        np.cumsum(out[:, 1:], axis=-1, out=out[:, 1:])

def age_grid(A: float = DEFAULT_A, n: int = DEFAULT_N) -> AgeGrid:
    """The uniform grid of n points on [0, A] (default: the paper's A = 1, n = 501)."""
    return _cached_grid(float(A), int(n))


@lru_cache(maxsize=32)
def _cached_grid(A: float, n: int) -> AgeGrid:
    # One instance per (A, n), however the caller spells the arguments.
    return AgeGrid(n=n, A=A)


def as_grid(a: object, argument: str = "a") -> AgeGrid:
    """Validate the nodes ``a`` (shape (n,)) and return the matching :class:`AgeGrid`.

    Raises :class:`GridError` naming the first offending index when ``a`` is not a
    finite, strictly increasing, uniform grid starting at 0 with n >= 3.
    """
    if isinstance(a, AgeGrid):
        return a
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim != 1:
        raise GridError(
            f"{argument} must be one-dimensional, got shape {arr.shape}", argument=argument
        )
    if arr.size < 3:
        raise GridError(
            f"{argument} must have at least 3 points, got {arr.size}",
            argument=argument,
            value=arr.size,
        )
    bad = np.flatnonzero(~np.isfinite(arr))
    if bad.size:
        i = int(bad[0])
        raise GridError(
            f"{argument} has a non-finite value {arr[i]} at index {i}",
            argument=argument, value=float(arr[i]), where=f"index {i}",
        )
    if arr[0] != 0.0:
        raise GridError(
            f"{argument} must start at age 0, got {arr[0]} at index 0",
            argument=argument, value=float(arr[0]), where="index 0",
        )
    steps = np.diff(arr)
    bad = np.flatnonzero(steps <= 0)
    if bad.size:
        i = int(bad[0]) + 1
        raise GridError(
            f"{argument} is not increasing: {arr[i]} at index {i} follows {arr[i - 1]}",
            argument=argument, value=float(arr[i]), where=f"index {i}",
        )
    h = (arr[-1] - arr[0]) / (arr.size - 1)
    bad = np.flatnonzero(np.abs(steps - h) > _UNIFORM_RTOL * h)
    if bad.size:
        # Name the first node whose step differs from the step before it, which is
        # where a user would look; fall back to the first deviation from the mean.
        jumps = np.flatnonzero(np.abs(np.diff(steps)) > _UNIFORM_RTOL * h)
        i = int(jumps[0]) + 2 if jumps.size else int(bad[0]) + 1
        raise GridError(
            f"{argument} is not uniform: the step to index {i} is {steps[i - 1]:.6g}, "
            f"the one before it {steps[i - 2] if i >= 2 else steps[0]:.6g}",
            argument=argument, value=float(arr[i]), where=f"index {i}",
        )
    return age_grid(float(arr[-1]), int(arr.size))
