"""Exact features in torch, on the grid's own 6th-order quadrature (section ``sec-oper``).

The explicit steps of the paper's Figure 1: the survival Π, the net maternity kΠ, its
Laplace transform ``F(ζ) = L{kΠ}(ζ)`` and the first-order Euler–Lotka estimate. All
float64, differentiable, on profiles of shape (B, n).

Grid constants (the cumulative-integral matrix, the quadrature nodes and weights, the
Laplace kernel) are built once per grid by :func:`constant_cache`, which builds them
outside ``torch.inference_mode`` so that a constant first asked for by ``predict`` (which
runs under it) can still enter a later gradient (a fit, ``torch_forward``).
"""

from __future__ import annotations

from collections.abc import Callable
from functools import lru_cache, wraps
from typing import ParamSpec, TypeVar

import numpy as np
import torch
from numpy.typing import ArrayLike

from lsbench.grid import AgeGrid, age_grid

__all__ = [
    "Tensors",
    "as_tensor",
    "constant_cache",
    "cumulative_matrix",
    "euler_lotka_estimate",
    "log_laplace",
    "net_maternity",
    "standardise_inputs",
]

Tensors = tuple[torch.Tensor, ...]
P = ParamSpec("P")
R = TypeVar("R")


def constant_cache(maxsize: int = 16) -> Callable[[Callable[P, R]], Callable[P, R]]:
    """``functools.lru_cache`` for functions that build torch constants, built outside
    inference mode.

    A tensor created under ``torch.inference_mode()`` is an inference tensor: autograd
    refuses to save it for backward ("Inference tensors cannot be saved for backward"). A
    cache first filled during ``predict`` would then break every later fit or
    ``torch_forward`` on that grid; built under ``inference_mode(False)``, the cached
    tensors are ordinary ones. The arguments must be hashable, as for ``lru_cache``.
    """
    def decorate(build: Callable[P, R]) -> Callable[P, R]:
        @wraps(build)
        def outside_inference(*args: P.args, **kwargs: P.kwargs) -> R:
            with torch.inference_mode(False):
                return build(*args, **kwargs)

        return lru_cache(maxsize=maxsize)(outside_inference)  # type: ignore[return-value]

    return decorate


def standardise_inputs(net: torch.nn.Module, x: torch.Tensor,
                       dim: int | tuple[int, ...] = 0) -> None:
    """Set ``net``'s ``in_mean`` and ``in_std`` buffers to the training inputs' ``x``
    mean and standard deviation over ``dim`` (samples, and ages for a channel layout
    (B, C, n): ``dim=(0, 2)``), the deviation floored at 1e-12 so that a constant
    feature divides by no zero."""
    keep = isinstance(dim, tuple)
    net.get_buffer("in_mean").copy_(x.mean(dim=dim, keepdim=keep))
    net.get_buffer("in_std").copy_(torch.clamp(x.std(dim=dim, keepdim=keep), min=1e-12))


def as_tensor(values: ArrayLike) -> torch.Tensor:
    """A float64 torch copy of ``values`` (never a view of a read-only numpy array)."""
    return torch.from_numpy(np.array(values, dtype=np.float64))


@constant_cache(maxsize=16)
def _cumulative(A: float, n: int) -> torch.Tensor:
    return as_tensor(age_grid(A, n).cumulative(np.eye(n)))


@constant_cache(maxsize=16)
def _nodes_and_weights(A: float, n: int) -> tuple[torch.Tensor, torch.Tensor]:
    grid = age_grid(A, n)
    return as_tensor(grid.a), as_tensor(grid.weights)


@constant_cache(maxsize=16)
def _laplace_kernel(A: float, n: int, zeta_q: tuple[float, ...]) -> torch.Tensor:
    a, _ = _nodes_and_weights(A, n)
    return torch.exp(-a[:, None] * torch.tensor(zeta_q, dtype=torch.float64)[None, :])


def cumulative_matrix(grid: AgeGrid) -> torch.Tensor:
    """(n, n) float64 matrix M with ``f @ M = grid.cumulative(f)`` (``int_0^{a_i} f``)."""
    return _cumulative(grid.A, grid.n)


def net_maternity(k: torch.Tensor, mu: torch.Tensor, grid: AgeGrid) -> torch.Tensor:
    """``k(a) Π(a)`` with ``Π = exp(-int_0^a μ)`` (section ``sec-oper``); (B, n) float64."""
    return k * torch.exp(-(mu @ cumulative_matrix(grid)))


def log_laplace(k: torch.Tensor, mu: torch.Tensor, grid: AgeGrid,
                zeta_q: torch.Tensor) -> torch.Tensor:
    """``ln F(ζ_q) = ln L{kΠ}(ζ_q)`` at query points ``zeta_q`` (Q,); returns (B, Q).

    The same quadrature as :func:`lsbench.operators.characteristic`, so the features
    are exact to rounding (F(ζ) = 1 exactly at the label ζ).
    """
    # Grid constants built once (per call they cost more than the features themselves);
    # a zeta_q that needs gradients is not a constant.
    _, weights = _nodes_and_weights(grid.A, grid.n)
    if zeta_q.requires_grad:
        kernel = torch.exp(-as_tensor(grid.a)[:, None] * zeta_q[None, :])
    else:
        kernel = _laplace_kernel(grid.A, grid.n, tuple(zeta_q.tolist()))
    return torch.log((net_maternity(k, mu, grid) * weights) @ kernel)


def euler_lotka_estimate(k: torch.Tensor, mu: torch.Tensor, grid: AgeGrid) -> torch.Tensor:
    """First-order Euler–Lotka ``ζ0 = ln R0 / T``, T the mean age of net maternity; (B,)."""
    a, weights = _nodes_and_weights(grid.A, grid.n)
    m = net_maternity(k, mu, grid) * weights
    R0 = m.sum(-1)
    T = (m @ a) / R0
    return torch.log(R0) / T
