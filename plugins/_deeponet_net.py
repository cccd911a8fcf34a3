"""DeepONet's torch modules: the sensor interpolation and the branch-trunk network."""

from __future__ import annotations

import math
from functools import lru_cache
from typing import TYPE_CHECKING

import numpy as np
import torch

from lsbench.learned.features import as_tensor

if TYPE_CHECKING:
    from .deeponet import DeepONetOptions

__all__ = ["DeepONetNet"]


@lru_cache(maxsize=16)
def _interpolation(A: float, n: int, sensors: int) -> torch.Tensor:
    """(n, sensors) matrix S with ``f @ S`` = f linearly interpolated at the sensor ages."""
    ages = np.linspace(0.0, A, n)
    at = np.linspace(0.0, A, sensors)
    return as_tensor(np.stack([np.interp(at, ages, row) for row in np.eye(n)]))


def _mlp(width_in: int, hidden: int, depth: int, width_out: int) -> torch.nn.Sequential:
    layers: list[torch.nn.Module] = []
    width = width_in
    for _ in range(depth):
        layers += [torch.nn.Linear(width, hidden), torch.nn.Tanh()]
        width = hidden
    layers.append(torch.nn.Linear(width, width_out))
    return torch.nn.Sequential(*layers)


class DeepONetNet(torch.nn.Module):
    """``(sensor values (B, 2m), ln y (B, 1)) ↦ Σ_p b_p t_p + b_0`` (B,)."""

    in_mean: torch.Tensor
    in_std: torch.Tensor

    def __init__(self, options: DeepONetOptions) -> None:
        super().__init__()
        m = 2 * options.sensors
        self.register_buffer("in_mean", torch.zeros(m, dtype=torch.float64))
        self.register_buffer("in_std", torch.ones(m, dtype=torch.float64))
        self.branch = _mlp(m, options.hidden, options.depth, options.basis)
        self.trunk = _mlp(1, options.trunk_hidden, 2, options.basis)
        self.bias = torch.nn.Parameter(torch.zeros(()))
        self.scale = 1.0 / math.sqrt(options.basis)

    def forward(self, sensors: torch.Tensor, log_level: torch.Tensor) -> torch.Tensor:
        b = self.branch((sensors - self.in_mean) / self.in_std)
        t = self.trunk(log_level)
        return self.scale * (b * t).sum(-1) + self.bias
