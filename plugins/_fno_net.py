"""The FNO's torch modules: spectral layers over the age grid and the network (see ``fno``)."""

from __future__ import annotations

import math

import torch

from lsbench.grid import age_grid
from lsbench.learned.features import as_tensor, constant_cache

__all__ = ["FNONet", "SpectralConv1d", "relative_ages"]


@constant_cache(maxsize=16)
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


@constant_cache(maxsize=16)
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


@constant_cache(maxsize=16)
def relative_ages(A: float, n: int) -> torch.Tensor:
    """The channel a / A (n,), float64, built once per grid."""
    grid = age_grid(A, n)
    return as_tensor(grid.a / grid.A)


@constant_cache(maxsize=16)
def _pooling_weights(points: int) -> torch.Tensor:
    """Quadrature weights of the mean over [0, A] (they sum to 1), shape (n, 1)."""
    return as_tensor(age_grid(1.0, points).weights)[:, None]


@constant_cache(maxsize=64)
def _bases_as(points: int, modes: int, transform: str, dtype: torch.dtype,
              device: torch.device) -> tuple[torch.Tensor, torch.Tensor]:
    """The transform pair in the network's dtype and on its device, converted once (a
    conversion per call cost more than a batch-1 forward pass)."""
    build = _quadrature_bases if transform == "quadrature" else _dft_bases
    forward, inverse = build(points, modes)
    return forward.to(device, dtype), inverse.to(device, dtype)


@constant_cache(maxsize=64)
def _pooling_as(points: int, dtype: torch.dtype, device: torch.device) -> torch.Tensor:
    return _pooling_weights(points).to(device, dtype)


class SpectralConv1d(torch.nn.Module):
    """``x ↦ irfft(W · rfft(x)[:modes])``: a learned complex linear map on the lowest modes.

    Channels last: x is (B, n, width). With 16 of the n / 2 + 1 modes kept, the transform
    pair is two (n × 32) matrix products, computed on the native grid: no resampling or
    padding, and its cost does not depend on n having small prime factors (as an FFT's
    does: 501 = 3 · 167).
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
        else:
            modes = min(self.modes, points // 2 + 1)
        forward, inverse = _bases_as(points, modes, self.transform, x.dtype, x.device)
        spectrum = (forward @ x).transpose(0, 1)  # (2M, B, width)
        re, im = spectrum[:modes], spectrum[modes:]
        w_re, w_im = self.weight_re[:modes], self.weight_im[:modes]
        mixed = torch.cat([re @ w_re - im @ w_im, re @ w_im + im @ w_re])
        return inverse @ mixed.transpose(0, 1)


class FNONet(torch.nn.Module):
    """Lift, Fourier layers, mean pooling over age, MLP head: (B, C, n) ↦ (B,).

    ``channels`` C input channels lifted to ``width``; ``layers`` Fourier layers keeping
    ``modes`` modes with the ``transform`` ``"dft"`` or ``"quadrature"``; a head of
    ``head`` hidden units (the hyperparameters of ``fno.FNOOptions``).
    """

    in_mean: torch.Tensor
    in_std: torch.Tensor

    def __init__(self, channels: int, *, width: int, modes: int, layers: int, head: int,
                 transform: str) -> None:
        super().__init__()
        self.register_buffer("in_mean", torch.zeros(1, channels, 1, dtype=torch.float64))
        self.register_buffer("in_std", torch.ones(1, channels, 1, dtype=torch.float64))
        self.lift = torch.nn.Linear(channels, width)
        self.spectral = torch.nn.ModuleList(
            SpectralConv1d(width, modes, transform) for _ in range(layers))
        self.transform = transform
        self.pointwise = torch.nn.ModuleList(
            torch.nn.Linear(width, width) for _ in range(layers))
        self.head = torch.nn.Sequential(
            torch.nn.Linear(width, head), torch.nn.GELU(), torch.nn.Linear(head, 1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.lift(((x - self.in_mean) / self.in_std).transpose(1, 2))
        last = len(self.spectral) - 1
        for i, (spectral, pointwise) in enumerate(zip(self.spectral, self.pointwise,
                                                      strict=True)):
            x = spectral(x) + pointwise(x)
            if i < last:
                x = torch.nn.functional.gelu(x)
        if self.transform == "quadrature":
            pooled = (x * _pooling_as(x.shape[-2], x.dtype, x.device)).sum(dim=-2)
        else:
            pooled = x.mean(dim=-2)
        out: torch.Tensor = self.head(pooled).squeeze(-1)
        return out
