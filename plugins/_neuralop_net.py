"""The network of ``neuralop-fno``: neuraloperator's ``FNO`` on (μ, k), a mean over ages
and the paper code's head (see :mod:`lsbench_plugins.neuralop_fno`).

Importing this module imports neuraloperator (the extra ``lsbench[neuralop]``).
"""

from __future__ import annotations

import torch
from neuralop.models import FNO

__all__ = ["PaperFNO"]


class PaperFNO(torch.nn.Module):
    """(B, 2, n) ↦ (B,): standardise each channel, ``FNO`` to ``out_channels`` channels,
    mean over the n ages, then Linear(out_channels, head), GELU, Linear(head, 1).

    The FNO takes the library's defaults for what the paper's code does not set (its
    lifting and projection sizes are ignored by neuraloperator 1.0.2): lifting and
    projection channel ratio 2, a grid positional embedding, channel MLPs with
    soft-gating skips and linear FNO skips. Its spectral weights are complex.
    """

    in_mean: torch.Tensor
    in_std: torch.Tensor

    def __init__(self, *, modes: int, hidden: int, layers: int, out_channels: int,
                 head: int) -> None:
        super().__init__()
        self.register_buffer("in_mean", torch.zeros(1, 2, 1, dtype=torch.float64))
        self.register_buffer("in_std", torch.ones(1, 2, 1, dtype=torch.float64))
        self.fno = FNO(n_modes=(modes,), in_channels=2, out_channels=out_channels,
                       hidden_channels=hidden, n_layers=layers)
        self.head = torch.nn.Sequential(torch.nn.Linear(out_channels, head), torch.nn.GELU(),
                                        torch.nn.Linear(head, 1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        features = self.fno((x - self.in_mean) / self.in_std)  # (B, out_channels, n)
        out: torch.Tensor = self.head(features.mean(dim=-1)).squeeze(-1)
        return out
