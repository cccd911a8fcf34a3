"""``bisection``: the textbook baseline, trapezoid sums and bisection, one root at a time.

This is how the Lotka–Sharpe condition (eq. ``Lotkasharpe``) is usually solved in
scripts: the trapezoid rule for ``int_0^a μ`` and for ``F(ζ)``, a bracket found by
doubling, then bisection to a tolerance on ζ, in a Python loop over samples. It
exists to be the slow baseline every cost ratio is measured against. Its error is
the trapezoid rule's O(h^2), about 2e-5 in 1 / time on the paper's families at
n = 501, not the tolerance.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import Field

from lsbench.approximator import Approximator, ApproximatorOptions
from lsbench.errors import ConvergenceError
from lsbench.grid import as_grid
from lsbench.hookspecs import hookimpl
from lsbench.validation import as_profile, broadcast_profiles

__all__ = ["Bisection", "BisectionOptions", "bisection_root"]

FloatArray = NDArray[np.float64]
_MAX_DOUBLINGS = 60


def _trapezoid_cumulative(f: FloatArray, a: FloatArray) -> FloatArray:
    steps = 0.5 * (f[1:] + f[:-1]) * np.diff(a)
    return np.concatenate(([0.0], np.cumsum(steps)))


def bisection_root(
    k: FloatArray, mu: FloatArray, a: FloatArray, tol: float = 1e-10, max_iter: int = 200
) -> float:
    """ζ with ``F(ζ) = 1`` for one sample: k, mu, a of shape (n,), trapezoid sums.

    Starting from [-1, 1], each end is doubled away from zero until F(lo) >= 1 >= F(hi)
    (F is decreasing), then the bracket is halved until it is narrower than ``tol``
    (absolute, 1 / time). Inputs are not checked: :class:`Bisection` checks them.
    Raises :class:`ConvergenceError` when no bracket or no convergence is found.
    """
    log_survival = -_trapezoid_cumulative(mu, a)
    steps = np.diff(a)

    def characteristic(zeta: float) -> float:
        f = k * np.exp(log_survival - zeta * a)
        return float(0.5 * np.dot(f[1:] + f[:-1], steps))

    lo, hi = -1.0, 1.0
    for _ in range(_MAX_DOUBLINGS):
        if characteristic(lo) >= 1.0:
            break
        lo *= 2.0
    else:
        raise ConvergenceError(f"bisection found no ζ with F(ζ) >= 1 above {lo:g}")
    for _ in range(_MAX_DOUBLINGS):
        if characteristic(hi) <= 1.0:
            break
        hi *= 2.0
    else:
        raise ConvergenceError(f"bisection found no ζ with F(ζ) <= 1 below {hi:g}")
    for _ in range(max_iter):
        if hi - lo <= tol:
            return 0.5 * (lo + hi)
        mid = 0.5 * (lo + hi)
        if characteristic(mid) > 1.0:
            lo = mid
        else:
            hi = mid
    raise ConvergenceError(
        f"bisection did not narrow the bracket to {tol:g} in {max_iter} halvings"
    )


class BisectionOptions(ApproximatorOptions):
    """Options of :class:`Bisection`."""

    tol: float = Field(1e-10, gt=0.0, lt=1.0, description="bracket width to stop at (1 / time)")
    max_iter: int = Field(200, ge=1, le=10_000, description="most halvings per sample")


class Bisection(Approximator):
    """Trapezoid sums plus bisection, in a Python loop over samples (the slow baseline)."""

    name = "bisection"
    version = "1"
    kind = "numeric"
    tags = frozenset({"resolution-independent"})
    Options = BisectionOptions
    options: BisectionOptions

    def predict(self, k: ArrayLike, mu: ArrayLike, a: ArrayLike) -> FloatArray:
        """ζ for k, mu (B, n) on ``a`` (n,); float64 (B,), O(h^2) quadrature error."""
        grid = as_grid(a)
        k_, mu_ = broadcast_profiles(
            k=as_profile("k", k, grid.n, nonzero=True), mu=as_profile("mu", mu, grid.n)
        )
        shape = k_.shape[:-1]
        flat_k, flat_mu = k_.reshape(-1, grid.n), mu_.reshape(-1, grid.n)
        zeta = np.array([
            bisection_root(flat_k[i], flat_mu[i], grid.a, self.options.tol, self.options.max_iter)
            for i in range(flat_k.shape[0])
        ])
        return zeta.reshape(shape)


@hookimpl
def register_approximators(register: Any) -> None:
    register(Bisection)
