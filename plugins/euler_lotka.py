"""``euler-lotka``: the demographers' closed-form approximations of the Lotka–Sharpe root.

Expanding ``ln F(ζ)`` (eq. ``Lotkasharpe``; F is the Laplace transform of the net
maternity m = kΠ, so ln F is a cumulant generating function) to second order in ζ:

    ln F(ζ) ≈ ln R0 - ζ T + ζ² σ² / 2,

with T and σ² the mean and variance of the age at which m is concentrated.

- order 1: ``ζ ≈ ln R0 / T``;
- order 2: the root of ``ln R0 - ζ T + ζ² σ²/2 = 0`` that tends to the first-order
  one as σ → 0, ``ζ = 2 ln R0 / (T + sqrt(T² - 2 σ² ln R0))``. When the
  discriminant is negative (σ² large against T² / (2 ln R0)) the quadratic has no
  real root; then its vertex ``T / σ²``, where the discriminant vanishes, is used.

Cheap, closed-form baselines: one pass over the grid per sample. On the paper's
families the first order errs by about 1e-1 and the second by about 1e-2 (1 / time).
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import Field

from lsbench.approximator import Approximator, ApproximatorOptions
from lsbench.hookspecs import hookimpl

from ._maternity import net_maternity

__all__ = ["EulerLotka", "EulerLotkaOptions", "euler_lotka"]

FloatArray = NDArray[np.float64]


def euler_lotka(
    R0: FloatArray, T: FloatArray, variance: FloatArray, order: int = 2
) -> FloatArray:
    """The order-1 or order-2 Euler–Lotka estimate of ζ from R0, T and σ² (all (B,))."""
    log_r0 = np.log(R0)
    if order == 1:
        return np.asarray(log_r0 / T, dtype=np.float64)
    discriminant = np.maximum(T * T - 2.0 * variance * log_r0, 0.0)
    # The rationalized form avoids cancellation when σ² ln R0 << T².
    return np.asarray(2.0 * log_r0 / (T + np.sqrt(discriminant)), dtype=np.float64)


class EulerLotkaOptions(ApproximatorOptions):
    """Options of :class:`EulerLotka`."""

    order: Literal[1, 2] = Field(2, description="1: ln R0 / T; 2: with the variance σ²")


class EulerLotka(Approximator):
    """Closed-form Euler–Lotka approximations of G_LS (first or second order)."""

    name = "euler-lotka"
    version = "1"
    kind = "numeric"
    tags = frozenset({"resolution-independent"})
    Options = EulerLotkaOptions
    options: EulerLotkaOptions

    def predict(self, k: ArrayLike, mu: ArrayLike, a: ArrayLike) -> FloatArray:
        """ζ̂ for k, mu (B, n) on ``a`` (n,); float64 (B,)."""
        m = net_maternity(k, mu, a)
        return euler_lotka(m.R0, m.T, m.variance, self.options.order).reshape(m.shape)


@hookimpl
def register_approximators(register: Any) -> None:
    register(EulerLotka)
