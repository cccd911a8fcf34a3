"""A closed-loop trajectory: what every plant simulator returns, whether it finished or not."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import NDArray

__all__ = ["Actuation", "Model", "Trajectory"]

FloatArray = NDArray[np.float64]
Model = Literal["reduced", "pde", "adaptive"]
# "raw": the plant receives û as computed, negative values included (the theorem's
# setting, with every violation recorded); "saturated": it receives max(û, 0).
Actuation = Literal["raw", "saturated"]


@dataclass(frozen=True, eq=False)
class Trajectory:
    """Samples of one closed loop.

    Attributes
    ----------
    model, actuation:
        Which plant produced it and how û was applied.
    t:
        Times (T,). ``u`` (T,) is the commanded ``û(t)`` before any saturation;
        ``eta`` (T, 2) the state η (for the PDE computed from the state with the exact
        π0, κ: ``η_i = ln(⟨π_{0,i}, x_i⟩ / (x_i*(0) κ_i))``).
    t_x, x1, x2:
        PDE only: subsampled snapshot times (S,) and densities (S, n); else ``None``.
    zeta_hat:
        Adaptive only: the online estimates ζ̂(t), shape (T, 2); else ``None``.
    failure:
        ``None`` when the run reached the horizon; otherwise the reason it stopped
        (the samples then end where it stopped).
    """

    model: Model
    actuation: Actuation
    horizon: float
    t: FloatArray
    u: FloatArray
    eta: FloatArray
    t_x: FloatArray | None = None
    x1: FloatArray | None = None
    x2: FloatArray | None = None
    zeta_hat: FloatArray | None = None
    failure: str | None = None

    @property
    def completed(self) -> bool:
        return self.failure is None

    def arrays(self) -> dict[str, FloatArray]:
        """The arrays written to TRAJ.npz (``t``, ``u``, ``eta``; ``t_x``, ``x1``, ``x2``
        for the PDE; ``zeta_hat`` for the adaptive loop)."""
        out = {"t": self.t, "u": self.u, "eta": self.eta}
        for name in ("t_x", "x1", "x2", "zeta_hat"):
            value = getattr(self, name)
            if value is not None:
                out[name] = value
        return out

    def save(self, path: str | Path) -> Path:
        target = Path(path)
        np.savez(target, **self.arrays())  # type: ignore[arg-type]
        return target
