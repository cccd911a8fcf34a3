"""The network of a learned approximator wrapped with its output normalisation."""

from __future__ import annotations

import torch

__all__ = ["NormalisedModel"]


class NormalisedModel(torch.nn.Module):
    """The network plus the output normalisation fitted on the training targets."""

    y_mean: torch.Tensor
    y_std: torch.Tensor

    def __init__(self, core: torch.nn.Module, target: torch.Tensor | None) -> None:
        super().__init__()
        self.core = core
        mean = target.mean() if target is not None else torch.tensor(0.0)
        std = target.std() if target is not None and target.numel() > 1 else torch.tensor(1.0)
        self.register_buffer("y_mean", mean.to(torch.float64).reshape(()))
        self.register_buffer("y_std", torch.clamp(std.to(torch.float64), min=1e-12).reshape(()))

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        out: torch.Tensor = self.core(*inputs)
        return out

    def normalise(self, target: torch.Tensor) -> torch.Tensor:
        return (target - self.y_mean) / self.y_std

    def denormalise(self, out: torch.Tensor) -> torch.Tensor:
        return out.to(torch.float64) * self.y_std + self.y_mean
