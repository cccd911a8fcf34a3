"""``newton``: the exact batched Lotka–Sharpe solver as an approximator (the reference row).

Wraps :func:`lsbench.operators.solve_lotka_sharpe` (Newton's method on ln F from the
first-order Euler–Lotka start, eq. ``Lotkasharpe``), which every label of lsbench
comes from. Its error is the quadrature error of the grid, O(h^6), below 1e-9 in
1 / time on the paper's families at n = 501.

It is also differentiable: :meth:`Newton.torch_forward` returns ζ with the gradient
of the implicit function theorem, ``dζ = -dF / F'(ζ)``, which the adversarial
search of later tasks can use as an exact reference.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import Field

from lsbench.approximator import Approximator, ApproximatorOptions
from lsbench.grid import AgeGrid, as_grid
from lsbench.hookspecs import hookimpl
from lsbench.operators import RESIDUAL_TOL, solve_lotka_sharpe

__all__ = ["Newton", "NewtonOptions"]

FloatArray = NDArray[np.float64]


class NewtonOptions(ApproximatorOptions):
    """Options of :class:`Newton`."""

    tol: float = Field(RESIDUAL_TOL, gt=0.0, lt=1.0, description="stop when |F(ζ) - 1| <= tol")


@lru_cache(maxsize=8)
def _cumulative_matrix(grid: AgeGrid) -> FloatArray:
    """``C`` (n, n) with ``f @ C = grid.cumulative(f)``: the quadrature as one matrix."""
    return grid.cumulative(np.eye(grid.n))


class Newton(Approximator):
    """The exact operator G_LS (eq. ``Lotkasharpe``), batched Newton on ln F."""

    name = "newton"
    version = "1"
    kind = "numeric"
    tags = frozenset({"resolution-independent", "differentiable"})
    Options = NewtonOptions
    options: NewtonOptions

    def predict(self, k: ArrayLike, mu: ArrayLike, a: ArrayLike) -> FloatArray:
        """ζ for k, mu (B, n) on ``a`` (n,); float64 (B,), residual |F(ζ) - 1| <= tol."""
        return solve_lotka_sharpe(k, mu, a, tol=self.options.tol).zeta

    def torch_forward(self, k: Any, mu: Any, a: Any) -> Any:
        """ζ as a torch tensor (B,) whose gradient in (k, μ) is the implicit one.

        One Newton step from the root ζ0 (a constant): ``ζ0 - (F(ζ0) - 1) / F'(ζ0)``
        with F' detached. Its value is ζ0 (F(ζ0) = 1 to tol) and its derivative is
        ``-dF / F'``, the implicit-function gradient of ζ(k, μ).
        """
        import torch

        grid = as_grid(a.detach().cpu().numpy() if isinstance(a, torch.Tensor) else a)
        k_t = torch.as_tensor(k, dtype=torch.float64)
        mu_t = torch.as_tensor(mu, dtype=torch.float64)
        zeta0 = torch.as_tensor(
            self.predict(k_t.detach().cpu().numpy(), mu_t.detach().cpu().numpy(), grid.a),
            dtype=torch.float64, device=k_t.device,
        )
        ages = torch.tensor(grid.a, dtype=torch.float64, device=k_t.device)
        weights = torch.tensor(grid.weights, dtype=torch.float64, device=k_t.device)
        cumulative = torch.tensor(_cumulative_matrix(grid), dtype=torch.float64,
                                     device=k_t.device)
        density = k_t * torch.exp(-(mu_t @ cumulative) - zeta0[..., None] * ages)
        F = density @ weights
        slope = -(density * ages) @ weights
        return zeta0 - (F - 1.0) / slope.detach()


@hookimpl
def register_approximators(register: Any) -> None:
    register(Newton)
