"""DeepONet's torch modules: the sensor interpolation and the branch-trunk network."""

from __future__ import annotations

import math

import numpy as np
import torch

from lsbench.learned.features import as_tensor, constant_cache

__all__ = ["DeepONetNet"]


@constant_cache(maxsize=16)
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
    """``(sensor values (B, 2m), ln y (B, 1)) ↦ Σ_p b_p t_p + b_0`` (B,).

    ``sensors`` m ages per profile; a branch of ``depth`` hidden layers of ``hidden``
    units and a trunk of two of ``trunk_hidden``, both to ``basis`` outputs (the
    hyperparameters of ``deeponet.DeepONetOptions``).
    """

    in_mean: torch.Tensor
    in_std: torch.Tensor

    def __init__(self, *, sensors: int, hidden: int, depth: int, trunk_hidden: int,
                 basis: int) -> None:
        super().__init__()
        m = 2 * sensors
        self.register_buffer("in_mean", torch.zeros(m, dtype=torch.float64))
        self.register_buffer("in_std", torch.ones(m, dtype=torch.float64))
        self.branch = _mlp(m, hidden, depth, basis)
        self.trunk = _mlp(1, trunk_hidden, 2, basis)
        self.bias = torch.nn.Parameter(torch.zeros(()))
        self.scale = 1.0 / math.sqrt(basis)

    def forward(self, sensors: torch.Tensor, log_level: torch.Tensor) -> torch.Tensor:
        b = self.branch((sensors - self.in_mean) / self.in_std)
        t = self.trunk(log_level)
        return self.scale * (b * t).sum(-1) + self.bias
