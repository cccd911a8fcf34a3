"""A tutorial plugin: the Euler–Lotka estimate ln R0 / T refined by a few Newton steps.

F(ζ) = ∫ k Π e^{-ζa} da is decreasing in ζ, and Newton's step ζ ← ζ + (F(ζ) − 1) / ∫ a k Π
e^{-ζa} da converges from the demographers' estimate in a handful of steps.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import Field

from lsbench import Approximator, ApproximatorOptions, hookimpl
from lsbench.grid import as_grid
from lsbench.operators import survival
from lsbench.validation import as_profile


class RefinedOptions(ApproximatorOptions):
    steps: int = Field(3, ge=0, le=50, description="Newton steps after ln R0 / T")


class RefinedEulerLotka(Approximator):
    """ζ̂ = ln R0 / T, then ``steps`` Newton steps on F(ζ) = 1."""

    name = "refined-euler-lotka"
    version = "1"
    kind = "numeric"
    Options = RefinedOptions
    options: RefinedOptions

    def predict(self, k: ArrayLike, mu: ArrayLike, a: ArrayLike) -> NDArray[np.float64]:
        grid = as_grid(a)
        # Checked like the built-ins: a NaN or a wrong shape is an InputError, not a guess.
        k_ = as_profile("k", k, grid.n, nonzero=True)
        mu_ = as_profile("mu", mu, grid.n)
        m = k_ * survival(mu_, grid) * grid.weights  # net maternity times the quadrature
        r0 = m.sum(axis=-1)
        zeta = np.log(r0) / ((m @ grid.a) / r0)
        for _ in range(self.options.steps):
            e = m * np.exp(-zeta[..., None] * grid.a)
            zeta = zeta + (e.sum(axis=-1) - 1.0) / (e @ grid.a)
        return np.asarray(zeta, dtype=np.float64)


@hookimpl
def register_approximators(register: Any) -> None:
    register(RefinedEulerLotka)
