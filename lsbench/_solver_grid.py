"""Per-grid constants of the Lotka–Sharpe solve (eq. ``Lotkasharpe``), built once per grid.

:mod:`lsbench.operators` (the numpy path) and :mod:`lsbench._compiled` (the numba kernel)
read the same constants: the 6th-order cell weights of ``-int_0^a μ`` cell by cell, the
weighted Taylor basis of the 24 moments and the series constants of Newton's stopping
rule and bound. numpy only: the numpy path must not import numba.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from lsbench.grid import AgeGrid

FloatArray = NDArray[np.float64]
_EPS = float(np.finfo(np.float64).eps)


@dataclass(frozen=True, eq=False)
class SolverGrid:
    """The constants of the Lotka–Sharpe solve on one grid.

    Attributes
    ----------
    grid:
        The grid, kept so that a lookup by ``id`` can be confirmed.
    stencil, shift:
        The negated cell weights of ``-int`` over each cell, shape (n - 1, p): cell j on
        the p nodes from ``min(max(j - shift, 0), n - p)`` (the grid's head, interior and
        tail weights), for the compiled kernel.
    basis_t:
        The weighted Taylor basis ``w_i u_i^j / j!`` transposed, C-contiguous (J, n),
        ``u = a - A/2``: ``ν_j = sum_i basis_t[j, i] k_i Π_i``, for the compiled kernel.
    even, odd:
        The plain Taylor basis ``u^j / j!`` at the ``n // 2`` nodes with ``u > 0``, for
        even j (ceil(J/2), n // 2) and odd j (J // 2, n // 2). ``u`` is antisymmetric
        about A/2 to the bit, so the numpy path folds each weighted row onto that half
        (sums for the even moments, differences for the odd ones) and halves its work.
    c, reach, terms, trust, max_iter, log_factorial, rounding:
        The series constants: the centre ``A/2``, the trust radius ``trust / c`` in ζ,
        the number of Taylor terms J, the trust region in ``|d| A/2``, the Newton
        iteration cap, ``ln J!`` and the relative rounding allowance ``4 J eps`` of the
        bound on ``|F(ζ) - 1|``.
    """

    grid: AgeGrid
    stencil: FloatArray
    shift: int
    basis_t: FloatArray
    even: FloatArray
    odd: FloatArray
    c: float
    reach: float
    terms: int
    trust: float
    max_iter: int
    log_factorial: float
    rounding: float

    @classmethod
    def build(cls, grid: AgeGrid, *, terms: int, trust: float, max_iter: int) -> SolverGrid:
        nb, nt = grid.head.shape[0], grid.tail.shape[0]
        stencil = -np.concatenate(
            [grid.head, np.tile(grid.interior, (grid.n - 1 - nb - nt, 1)), grid.tail]
        )
        plain = _powers(grid, terms)[:, grid.n - grid.n // 2 :]
        even, odd = np.ascontiguousarray(plain[0::2]), np.ascontiguousarray(plain[1::2])
        for value in (stencil, even, odd):
            value.setflags(write=False)
        c = grid.A / 2
        return cls(
            grid=grid, stencil=stencil, shift=nb, basis_t=taylor_basis(grid, terms),
            even=even, odd=odd, c=c, reach=trust / c,
            terms=terms, trust=trust, max_iter=max_iter,
            log_factorial=float(np.sum(np.log(np.arange(1, terms + 1)))),
            rounding=4 * terms * _EPS,
        )


def taylor_basis(grid: AgeGrid, terms: int) -> FloatArray:
    """``w_i u_i^j / j!`` (J, n), read-only, with ``u = a - A/2`` and w the grid's weights.

    Centring at A/2 bounds ``|u| <= A/2``, which is what the truncation bound uses.
    """
    basis = _powers(grid, terms)
    basis *= grid.weights
    basis.setflags(write=False)
    return basis


def _powers(grid: AgeGrid, terms: int) -> FloatArray:
    """``u_i^j / j!`` (J, n) with ``u = a - A/2``, antisymmetric in u to the bit."""
    # Index arithmetic puts the centre at exactly u = 0 and makes u_{n-1-i} = -u_i: a
    # rounding residue at the centre would turn u^j into subnormals, which slow every
    # product with the basis.
    u = (np.arange(grid.n) - (grid.n - 1) / 2) * grid.h
    basis = np.ones((terms, grid.n))
    for j in range(1, terms):
        basis[j] = basis[j - 1] * u / j
    basis[np.abs(basis) < np.finfo(np.float64).tiny] = 0.0
    return basis


def supported(grid: AgeGrid) -> bool:
    """Whether the compiled kernel handles the grid: interior cells between the
    one-sided ones at both ends."""
    return grid.order >= 2 and grid.n >= 2 * grid.order + 2
