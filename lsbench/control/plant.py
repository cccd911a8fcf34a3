"""The biological functions of the predator–prey plant (eq. ``eq:pred-prey-model``).

Species 1 is the prey, species 2 the predator. A :class:`Plant` holds the fertility
``k_i``, mortality ``μ_i`` and interaction kernel ``g_i`` of both species as arrays of
shape (2, n) on one age grid; ``g1`` weighs the predator in the prey's loss and ``g2``
the prey in the predator's loss (eqs. ``eq:ipde1``, ``eq:ipde2``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from lsbench.control.equilibrium import Equilibrium, steady_state
from lsbench.errors import InputError
from lsbench.grid import AgeGrid, as_grid
from lsbench.operators import lotka_sharpe
from lsbench.validation import as_profile

__all__ = ["PLANT_KEYS", "Plant", "load_plant"]

FloatArray = NDArray[np.float64]
PLANT_KEYS: tuple[str, ...] = ("a", "k1", "mu1", "g1", "k2", "mu2", "g2")


@dataclass(frozen=True, eq=False)
class Plant:
    """``(k_i, μ_i, g_i)``, ``i = 1`` (prey), ``2`` (predator), each of shape (2, n).

    Build it with :meth:`from_profiles`, which checks every profile (finite,
    non-negative, ``k_i`` and ``g_i`` not identically zero).
    """

    grid: AgeGrid
    k: FloatArray
    mu: FloatArray
    g: FloatArray

    @classmethod
    def from_profiles(
        cls,
        a: ArrayLike | AgeGrid,
        k1: ArrayLike,
        mu1: ArrayLike,
        g1: ArrayLike,
        k2: ArrayLike,
        mu2: ArrayLike,
        g2: ArrayLike,
    ) -> Plant:
        grid = as_grid(a)
        named = {"k1": k1, "mu1": mu1, "g1": g1, "k2": k2, "mu2": mu2, "g2": g2}
        checked: dict[str, FloatArray] = {}
        for name, value in named.items():
            arr = as_profile(name, value, grid.n, nonzero=not name.startswith("mu"))
            if arr.ndim != 1:
                raise InputError(
                    f"{name} must be one profile of shape ({grid.n},), got shape {arr.shape}",
                    argument=name, value=arr.shape,
                )
            checked[name] = arr
        stack = {
            f: np.stack([checked[f"{f}1"], checked[f"{f}2"]]) for f in ("k", "mu", "g")
        }
        for arr in stack.values():
            arr.setflags(write=False)
        return cls(grid=grid, k=stack["k"], mu=stack["mu"], g=stack["g"])

    @property
    def a(self) -> FloatArray:
        return self.grid.a

    def zeta(self) -> FloatArray:
        """Exact Lotka–Sharpe roots ``(ζ1, ζ2) = G_LS(k_i, μ_i)``, shape (2,)."""
        return lotka_sharpe(self.k, self.mu, self.grid)

    def steady_state(self, x1star0: float) -> Equilibrium:
        """The equilibrium commanded by ``x1*(0)`` (Proposition ``prop:steady``).

        Raises :class:`~lsbench.errors.InfeasibleSetpointError` when it does not exist.
        """
        return steady_state(
            self.k[0], self.mu[0], self.g[0], self.k[1], self.mu[1], self.g[1],
            self.grid, x1star0,
        )

    def profiles(self) -> dict[str, FloatArray]:
        """The arrays of :data:`PLANT_KEYS`, as written to a PLANT.npz file."""
        return {
            "a": self.grid.a, "k1": self.k[0], "mu1": self.mu[0], "g1": self.g[0],
            "k2": self.k[1], "mu2": self.mu[1], "g2": self.g[1],
        }

    def save(self, path: str | Path) -> Path:
        """Write the plant to ``path`` (.npz with the keys of :data:`PLANT_KEYS`)."""
        target = Path(path)
        np.savez(target, **self.profiles())  # type: ignore[arg-type]
        return target


def load_plant(path: str | Path) -> Plant:
    """Read a PLANT.npz holding ``a, k1, mu1, g1, k2, mu2, g2`` (all shape (n,)).

    Raises :class:`InputError` (argument ``"plant"``) when the file is missing,
    unreadable or lacks a key; profile errors name the profile.
    """
    source = Path(path)
    try:
        with np.load(source, allow_pickle=False) as data:
            files = set(data.files)
            arrays = {key: np.array(data[key], dtype=np.float64) for key in PLANT_KEYS
                      if key in files}
    except (OSError, ValueError, TypeError, EOFError, KeyError) as exc:  # TypeError: an .npy
        raise InputError(
            f"cannot read plant file {source}: {exc}", argument="plant", value=str(source)
        ) from None
    missing = [key for key in PLANT_KEYS if key not in arrays]
    if missing:
        raise InputError(
            f"plant file {source} lacks {', '.join(missing)} (it needs "
            f"{', '.join(PLANT_KEYS)})",
            argument="plant", value=str(source),
        )
    return Plant.from_profiles(**arrays)
