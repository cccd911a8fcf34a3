"""``fno``: a 1D Fourier Neural Operator for G_LS (Li et al. 2021), as in section ``sec-sims``.

Architecture (the paper's): input channels (μ, k, a / A) on the age grid, a pointwise
lift to ``width`` = 64 channels, 4 Fourier layers keeping 16 modes (spectral
convolution plus a pointwise linear path, GELU between layers), mean pooling over age
and an MLP head to the scalar ζ̂. Trained with AdamW at lr 4e-3 and a cosine schedule;
inputs (per channel) and output are normalised with statistics of the training split.

Resolution: the Fourier layers act on the ``rfft(x, norm="forward")`` coefficients of the
first 16 modes over [0, A] and pooling is a mean, so the network is defined on any grid
and runs on the native one. The 16-mode transform pair is computed as two small matrix
products (:class:`SpectralConv1d`), whose cost does not depend on the factors of n.

Variants (options): ``channels="laplace"`` adds the exact log-survival ``-int_0^a μ`` and
the net maternity kΠ (Figure 1's explicit steps) as channels; ``target="residual"``
learns the correction to the first-order Euler–Lotka estimate ``ln R0 / T`` instead of ζ;
``transform="quadrature"`` replaces the DFT and the plain mean by Fourier coefficients
and a mean over exactly [0, A] with the grid's quadrature weights, so that the network is
the same operator on every grid (the DFT's period n h, and a mean that gives the end
points a weight 1 / n, change with n at first order in h).
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import Any, ClassVar, Literal

import torch
from pydantic import Field

from lsbench.grid import AgeGrid, age_grid
from lsbench.hookspecs import hookimpl
from lsbench.learned.base import (
    LearnedOptions,
    Tensors,
    TorchApproximator,
    as_tensor,
    cumulative_matrix,
    euler_lotka_estimate,
)
from lsbench.learned.budgets import TrainBudget

__all__ = ["FNO", "FNOOptions", "register_approximators"]


class FNOOptions(LearnedOptions):
    """Options of :class:`FNO`; the defaults are the paper's settings."""

    lr: float = Field(default=4e-3, gt=0)
    width: int = Field(default=64, gt=0)
    modes: int = Field(default=16, gt=0)
    layers: int = Field(default=4, gt=0)
    head: int = Field(default=128, gt=0)
    channels: Literal["paper", "laplace"] = "paper"
    target: Literal["zeta", "residual"] = "zeta"
    transform: Literal["dft", "quadrature"] = "dft"


@lru_cache(maxsize=16)
def _dft_bases(points: int, modes: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Truncated real DFT pair on ``points`` samples for the first ``modes`` frequencies.

    ``forward`` (2M, n): ``forward @ x`` stacks Re and Im of ``rfft(x, norm="forward")``
    up to mode M - 1; ``inverse`` (n, 2M) is ``irfft(·, n, norm="forward")`` restricted to
    those modes.
    """
    j = torch.arange(points, dtype=torch.float64)
    m = torch.arange(modes, dtype=torch.float64)
    angle = 2 * math.pi * m[:, None] * j[None, :] / points
    forward = torch.cat([torch.cos(angle), -torch.sin(angle)]) / points
    # irfft counts the mean (and the Nyquist mode of an even n) once and drops their Im.
    once = (m == 0) | (2 * m == points)
    weight = torch.where(once, 1.0, 2.0).to(torch.float64)[:, None]
    sine = torch.where(once[:, None], 0.0, -weight * torch.sin(angle))
    inverse = torch.cat([weight * torch.cos(angle), sine]).T.contiguous()
    return forward, inverse


@lru_cache(maxsize=16)
def _quadrature_bases(points: int, modes: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Fourier pair of period exactly A, with the grid's 6th-order quadrature weights.

    ``forward`` (2M, n) gives Re and Im of ``c_m = (1/A) int_0^A x(a) e^{-2πi m a / A} da``
    and ``inverse`` (n, 2M) evaluates ``sum_m c_m e^{2πi m a / A}`` (+ conjugates) at the
    nodes. Unlike the DFT, whose period n h grows with h, nothing here depends on n
    beyond the quadrature error, so the layer is the same operator on every grid.
    """
    grid = age_grid(1.0, points)
    m = torch.arange(modes, dtype=torch.float64)
    angle = 2 * math.pi * m[:, None] * as_tensor(grid.a)[None, :]
    w = as_tensor(grid.weights)[None, :]
    forward = torch.cat([torch.cos(angle) * w, -torch.sin(angle) * w])
    weight = torch.where(m == 0, 1.0, 2.0).to(torch.float64)[:, None]
    inverse = torch.cat([weight * torch.cos(angle), -weight * torch.sin(angle)]).T.contiguous()
    return forward, inverse


@lru_cache(maxsize=16)
def _pooling_weights(points: int) -> torch.Tensor:
    """Quadrature weights of the mean over [0, A] (they sum to 1), shape (n, 1)."""
    return as_tensor(age_grid(1.0, points).weights)[:, None]


class SpectralConv1d(torch.nn.Module):
    """``x ↦ irfft(W · rfft(x)[:modes])``: a learned complex linear map on the lowest modes.

    Channels last: x is (B, n, width). With 16 of the n / 2 + 1 modes kept, the transform
    pair is two (n × 32) matrix products, computed on the native grid: no resampling or
    padding, and its cost does not depend on n having small prime factors (an FFT of
    501 = 3 · 167 points is several times slower than one of 512).
    """

    def __init__(self, width: int, modes: int, transform: str = "dft") -> None:
        super().__init__()
        self.modes = modes
        self.transform = transform
        scale = 1.0 / (width * width)
        self.weight_re = torch.nn.Parameter(scale * torch.rand(modes, width, width))
        self.weight_im = torch.nn.Parameter(scale * torch.rand(modes, width, width))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        points = x.shape[-2]
        if self.transform == "quadrature":
            modes = min(self.modes, max(1, (points - 1) // 2))
            bases = _quadrature_bases(points, modes)
        else:
            modes = min(self.modes, points // 2 + 1)
            bases = _dft_bases(points, modes)
        forward, inverse = (b.to(x.dtype) for b in bases)
        spectrum = (forward @ x).transpose(0, 1)  # (2M, B, width)
        re, im = spectrum[:modes], spectrum[modes:]
        w_re, w_im = self.weight_re[:modes], self.weight_im[:modes]
        mixed = torch.cat([re @ w_re - im @ w_im, re @ w_im + im @ w_re])
        return inverse @ mixed.transpose(0, 1)


class FNONet(torch.nn.Module):
    """Lift, Fourier layers, mean pooling over age, MLP head: (B, C, n) ↦ (B,)."""

    in_mean: torch.Tensor
    in_std: torch.Tensor

    def __init__(self, channels: int, options: FNOOptions) -> None:
        super().__init__()
        self.register_buffer("in_mean", torch.zeros(1, channels, 1, dtype=torch.float64))
        self.register_buffer("in_std", torch.ones(1, channels, 1, dtype=torch.float64))
        self.lift = torch.nn.Linear(channels, options.width)
        self.spectral = torch.nn.ModuleList(
            SpectralConv1d(options.width, options.modes, options.transform)
            for _ in range(options.layers))
        self.transform = options.transform
        self.pointwise = torch.nn.ModuleList(
            torch.nn.Linear(options.width, options.width) for _ in range(options.layers))
        self.head = torch.nn.Sequential(
            torch.nn.Linear(options.width, options.head), torch.nn.GELU(),
            torch.nn.Linear(options.head, 1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.lift(((x - self.in_mean) / self.in_std).transpose(1, 2))
        last = len(self.spectral) - 1
        for i, (spectral, pointwise) in enumerate(zip(self.spectral, self.pointwise,
                                                      strict=True)):
            x = spectral(x) + pointwise(x)
            if i < last:
                x = torch.nn.functional.gelu(x)
        if self.transform == "quadrature":
            pooled = (x * _pooling_weights(x.shape[-2]).to(x.dtype)).sum(dim=-2)
        else:
            pooled = x.mean(dim=-2)
        out: torch.Tensor = self.head(pooled).squeeze(-1)
        return out


class FNO(TorchApproximator):
    """The paper's Fourier Neural Operator (see the module docstring)."""

    name: ClassVar[str] = "fno"
    version: ClassVar[str] = "1"
    tags: ClassVar[frozenset[str]] = frozenset({"differentiable", "resolution-independent"})
    Options: ClassVar[type[FNOOptions]] = FNOOptions
    budgets: ClassVar[dict[str, TrainBudget]] = {
        "test": TrainBudget(train_size=32, epochs=2, batch_size=16),
        "quick": TrainBudget(train_size=1000, epochs=30, batch_size=32, patience=10),
        "paper": TrainBudget(train_size=1000, epochs=100, batch_size=32),
    }
    test_options: ClassVar[dict[str, Any]] = {"budget": "test", "width": 8, "modes": 4,
                                              "layers": 2, "head": 16}

    options: FNOOptions

    def _encode(self, k: torch.Tensor, mu: torch.Tensor, grid: AgeGrid
                ) -> tuple[Tensors, torch.Tensor]:
        ages = as_tensor(grid.a / grid.A).expand_as(k)
        channels = [mu, k, ages]
        if self.options.channels == "laplace":
            log_survival = -(mu @ cumulative_matrix(grid))
            channels += [log_survival, k * torch.exp(log_survival)]
        offset = (euler_lotka_estimate(k, mu, grid) if self.options.target == "residual"
                  else torch.zeros(k.shape[0], dtype=torch.float64))
        return (torch.stack(channels, dim=1),), offset

    def _make_core(self, grid: AgeGrid, inputs: Tensors | None) -> torch.nn.Module:
        width = 5 if self.options.channels == "laplace" else 3
        net = FNONet(width, self.options)
        if inputs is not None:
            x = inputs[0]
            net.in_mean.copy_(x.mean(dim=(0, 2), keepdim=True))
            net.in_std.copy_(torch.clamp(x.std(dim=(0, 2), keepdim=True), min=1e-12))
        return net


@hookimpl
def register_approximators(register: Any) -> None:
    """Register :class:`FNO` under the name ``fno``."""
    register(FNO)
