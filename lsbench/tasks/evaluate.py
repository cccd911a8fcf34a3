"""Scores of ζ̂ against labels: the metrics of ``lsbench evaluate`` and the accuracy task.

With ``e = ζ̂ - ζ`` (absolute, 1 / time) over B cases:

- ``mae = mean |e|``, ``rmse = sqrt(mean e²)``, ``max_abs = max |e|``,
  ``p95_abs``: the 95th percentile of |e| (linear interpolation between order statistics);
- ``mean_residual``, ``max_residual``: mean and max of ``|F(ζ̂) - 1|``, with F the characteristic
  function of eq. ``Lotkasharpe`` (:func:`lsbench.operators.characteristic`); it needs no
  label, and is ``inf`` where F(ζ̂) is not representable in float64 (ζ̂ far below the root);
- ``count = B``.

Data files (``.npz``, read without pickle) hold ``a`` (n,), ``k`` and ``mu`` (B, n) or
(n,), and optionally ``zeta`` (B,); without ``zeta`` the exact operator
:func:`lsbench.operators.lotka_sharpe` labels the cases.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import BaseModel, ConfigDict

from lsbench.approximator import Approximator
from lsbench.data.npz import load_arrays
from lsbench.errors import InputError
from lsbench.grid import as_grid
from lsbench.operators import characteristic, lotka_sharpe
from lsbench.tasks import checked_predict
from lsbench.validation import as_profile, as_scalar_batch

__all__ = [
    "EvaluationData",
    "Scores",
    "error_scores",
    "evaluate",
    "load_evaluation_data",
    "residuals",
    "score",
]

FloatArray = NDArray[np.float64]
# -ζ̂ A beyond this overflows exp in F(ζ̂) (exp(709) is the float64 limit; ∫μ >= 0 only
# lowers the exponent, so this bound is safe).
_EXP_LIMIT = 700.0


class Scores(BaseModel):
    """The scores of one batch of estimates (see the module docstring); errors in 1 / time."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    mae: float
    rmse: float
    max_abs: float
    p95_abs: float
    mean_residual: float
    max_residual: float
    count: int


def residuals(
    k: ArrayLike, mu: ArrayLike, zeta_hat: ArrayLike, a: ArrayLike
) -> FloatArray:
    """``|F(ζ̂) - 1|`` per case, shape (B,); ``inf`` where F(ζ̂) overflows float64."""
    grid = as_grid(a)
    zeta_hat = np.asarray(zeta_hat, dtype=np.float64)
    out = np.full(zeta_hat.shape, np.inf)
    safe = -zeta_hat * grid.A <= _EXP_LIMIT
    if safe.any():
        k_, mu_ = np.asarray(k, dtype=np.float64), np.asarray(mu, dtype=np.float64)
        out[safe] = np.abs(characteristic(k_[safe], mu_[safe], zeta_hat[safe], grid) - 1.0)
    return out


def error_scores(zeta_hat: FloatArray, zeta: FloatArray) -> dict[str, float]:
    """``mae``, ``rmse``, ``max_abs``, ``p95_abs`` of ``e = ζ̂ - ζ`` (B,), in 1 / time.

    The one definition behind ``lsbench evaluate`` and the accuracy task; the percentile
    interpolates linearly between order statistics.
    """
    e = zeta_hat - zeta
    abs_e = np.abs(e)
    return {
        "mae": float(abs_e.mean()),
        "rmse": float(np.sqrt(np.mean(e * e))),
        "max_abs": float(abs_e.max()),
        "p95_abs": float(np.quantile(abs_e, 0.95)),
    }


def score(
    zeta_hat: ArrayLike, zeta: ArrayLike, k: ArrayLike, mu: ArrayLike, a: ArrayLike
) -> Scores:
    """Scores of estimates ``zeta_hat`` (B,) against labels ``zeta`` (B,) for (k, μ) (B, n)."""
    zeta_hat = as_scalar_batch("zeta_hat", zeta_hat)
    zeta = as_scalar_batch("zeta", zeta)
    if zeta_hat.shape != zeta.shape or zeta.ndim != 1 or zeta.size == 0:
        raise InputError(
            f"zeta_hat has shape {zeta_hat.shape} and zeta shape {zeta.shape}: both must be "
            "(B,) with B >= 1", argument="zeta_hat", value=zeta_hat.shape,
        )
    residual = residuals(k, mu, zeta_hat, a)
    return Scores(**error_scores(zeta_hat, zeta), mean_residual=float(residual.mean()),
                  max_residual=float(residual.max()), count=int(zeta.size))


@dataclass(frozen=True)
class EvaluationData:
    """Cases to score: ``a`` (n,), ``k`` and ``mu`` (B, n), labels ``zeta`` (B,).

    ``labelled`` says whether the labels came with the data (else: the exact operator).
    """

    a: FloatArray
    k: FloatArray
    mu: FloatArray
    zeta: FloatArray
    labelled: bool


def _as_cases(name: str, values: object, n: int) -> FloatArray:
    arr = as_profile(name, values, n)  # type: ignore[arg-type]
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2:
        raise InputError(
            f"{name} has shape {arr.shape}, expected (B, {n})", argument=name, value=arr.shape
        )
    return arr


def load_evaluation_data(path: str | Path) -> EvaluationData:
    """Read and check an ``.npz`` of cases (see the module docstring)."""
    arrays = load_arrays(path, ("a", "k", "mu"), ("zeta",))
    grid = as_grid(arrays["a"])
    k = _as_cases("k", arrays["k"], grid.n)
    mu = _as_cases("mu", arrays["mu"], grid.n)
    if k.shape != mu.shape:
        raise InputError(
            f"k has shape {k.shape} but mu has shape {mu.shape}", argument="mu", value=mu.shape
        )
    if "zeta" in arrays:
        zeta = as_scalar_batch("zeta", arrays["zeta"]).reshape(-1)
        if zeta.shape != k.shape[:1]:
            raise InputError(
                f"zeta has {zeta.size} labels for {k.shape[0]} cases",
                argument="zeta", value=zeta.shape,
            )
        return EvaluationData(a=grid.a, k=k, mu=mu, zeta=zeta, labelled=True)
    return EvaluationData(a=grid.a, k=k, mu=mu, zeta=lotka_sharpe(k, mu, grid), labelled=False)


def evaluate(approximator: Approximator, data: EvaluationData) -> Scores:
    """Predict every case of ``data`` and score the estimates against its labels."""
    zeta_hat = checked_predict(approximator, data.k, data.mu, data.a)
    return score(zeta_hat, data.zeta, data.k, data.mu, data.a)
