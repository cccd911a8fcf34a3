"""The net maternity function shared by the numeric approximators.

``m(a) = k(a) Π(a)`` is the net maternity function of demography: its integral is
R0 (section ``sec-sims``), and ``F(ζ) = int_0^A m(a) e^{-ζ a} da`` is the
characteristic function of the Lotka–Sharpe condition (eq. ``Lotkasharpe``), the
Laplace transform of m. Its normalized moments give the mean age T and the
variance σ² of the Euler–Lotka approximations.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from lsbench.grid import AgeGrid, as_grid
from lsbench.operators import check_net_maternity, survival
from lsbench.validation import as_profile, broadcast_profiles

__all__ = ["NetMaternity", "net_maternity"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class NetMaternity:
    """Quadrature-weighted net maternity of a batch, flattened to (B, n).

    Attributes
    ----------
    grid:
        The age grid.
    shape:
        The batch shape of the inputs (``predict`` reshapes to it).
    weighted:
        ``w_i k_i Π_i`` with the grid's 6th-order weights, shape (B, n), so that
        ``F(ζ) = weighted @ exp(-ζ a)``.
    R0, T, variance:
        ``int m``, ``int a m / R0`` and ``int (a - T)^2 m / R0``, each (B,).
    k_max:
        ``||k||_∞`` on the grid, (B,).
    """

    grid: AgeGrid
    shape: tuple[int, ...]
    weighted: FloatArray
    R0: FloatArray
    T: FloatArray
    variance: FloatArray
    k_max: FloatArray


def net_maternity(k: ArrayLike, mu: ArrayLike, a: ArrayLike | AgeGrid) -> NetMaternity:
    """Check (k, μ) on the grid ``a`` and return their net maternity and its moments.

    Raises :class:`~lsbench.errors.InputError` for invalid profiles, and when k·Π
    vanishes at every age a > 0 (then F is constant and the Lotka–Sharpe condition has
    no unique root; see :func:`lsbench.operators.check_net_maternity`).
    """
    grid = as_grid(a)
    k_, mu_ = broadcast_profiles(
        k=as_profile("k", k, grid.n, nonzero=True), mu=as_profile("mu", mu, grid.n)
    )
    shape = k_.shape[:-1]
    weighted = (k_ * survival(mu_, grid) * grid.weights).reshape(-1, grid.n)
    R0 = weighted.sum(axis=-1)
    first = weighted @ grid.a
    check_net_maternity(R0, first)
    T = first / R0
    variance = np.maximum(weighted @ grid.a**2 / R0 - T**2, 0.0)
    return NetMaternity(
        grid=grid, shape=shape, weighted=weighted, R0=R0, T=T, variance=variance,
        k_max=k_.reshape(-1, grid.n).max(axis=-1),
    )
