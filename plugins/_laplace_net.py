"""laplace-mlp's torch parts: the quadratic crossing estimate and the MLP on Laplace features."""

from __future__ import annotations

import torch

__all__ = ["LaplaceNet", "quadratic_crossing"]


def quadratic_crossing(features: torch.Tensor, zeta_q: torch.Tensor) -> torch.Tensor:
    """Zero of the parabola through ``ln F`` at the three query points around its crossing.

    ``features`` (B, Q) are ``ln F(ζ_q)`` on equispaced ``zeta_q`` (Q,); returns (B,).
    The parabola's root nearest the middle point, by the cancellation-free form
    ``t = -2C / (B + sign(B) sqrt(B² - 4AC))``, which tends to the secant root as the
    curvature vanishes. Outside ``[ζ_1, ζ_Q]`` the end parabolas extrapolate.
    """
    q = features.shape[-1]
    below = (features < 0).to(torch.int64)
    # Index of the last query point with ln F >= 0, kept where a middle point exists.
    last = (q - below.sum(-1) - 1).clamp(1, q - 2)[:, None]
    y0, y1, y2 = (features.gather(-1, last + shift).squeeze(-1) for shift in (-1, 0, 1))
    a, b, c = (y0 - 2 * y1 + y2) / 2, (y2 - y0) / 2, y1
    root = torch.sqrt(torch.clamp(b * b - 4 * a * c, min=0.0))
    t = -2 * c / (b + torch.where(b < 0, -root, root))
    h = zeta_q[1] - zeta_q[0]
    return zeta_q[last.squeeze(-1)] + h * t


class LaplaceNet(torch.nn.Module):
    """Standardisation of the Q features, then an MLP with SiLU activations: (B, Q) ↦ (B,).

    ``queries`` Q inputs, ``depth`` hidden layers of ``hidden`` units (the
    hyperparameters of ``laplace_mlp.LaplaceMLPOptions``).
    """

    in_mean: torch.Tensor
    in_std: torch.Tensor

    def __init__(self, *, queries: int, hidden: int, depth: int) -> None:
        super().__init__()
        self.register_buffer("in_mean", torch.zeros(queries, dtype=torch.float64))
        self.register_buffer("in_std", torch.ones(queries, dtype=torch.float64))
        layers: list[torch.nn.Module] = []
        width = queries
        for _ in range(depth):
            layers += [torch.nn.Linear(width, hidden), torch.nn.SiLU()]
            width = hidden
        layers.append(torch.nn.Linear(width, 1))
        self.mlp = torch.nn.Sequential(*layers)

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        out: torch.Tensor = self.mlp((features - self.in_mean) / self.in_std).squeeze(-1)
        return out
