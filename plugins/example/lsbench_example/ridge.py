"""``example-ridge``: ridge regression of ζ on Euler–Lotka features, saved as JSON.

The features are the classical approximations of the Lotka–Sharpe root and the moments
they come from, computed from the net maternity m = kΠ on the grid's quadrature:
``ln R0 / T``, the second-order estimate ``2 ln R0 / (T + sqrt(T² - 2σ² ln R0))``,
``ln R0``, ``T`` and ``σ²``. Integrals do not depend on the grid size, so the model is
resolution-independent. Fitting is one least-squares solve; the state is a few floats,
saved and loaded as JSON by :class:`lsbench.learned.json_state.DictStateMixin`, so
loading executes no code. Errors are in 1/time.
"""

from __future__ import annotations

from typing import Any, Self

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import Field

from lsbench.approximator import (
    Approximator,
    ApproximatorOptions,
    LabelledSet,
    NotFittedError,
    data_identity,
)
from lsbench.errors import InputError
from lsbench.grid import as_grid
from lsbench.hookspecs import hookimpl
from lsbench.learned.json_state import DictStateMixin
from lsbench.operators import survival
from lsbench.validation import as_profile

__all__ = ["ExampleRidge", "ExampleRidgeOptions", "features", "register_approximators"]

FloatArray = NDArray[np.float64]


def features(k: ArrayLike, mu: ArrayLike, a: ArrayLike) -> FloatArray:
    """The (B, 5) Euler–Lotka features of profiles k, mu (B, n) on the grid ``a`` (n,)."""
    grid = as_grid(a)
    k_ = as_profile("k", k, grid.n, nonzero=True)
    mu_ = as_profile("mu", mu, grid.n)
    if k_.shape != mu_.shape or k_.ndim != 2:
        raise InputError(f"k {k_.shape} and mu {mu_.shape} must both be (B, {grid.n})",
                         argument="mu", value=mu_.shape)
    m = k_ * survival(mu_, grid) * grid.weights
    R0 = m.sum(axis=-1)
    T = (m @ grid.a) / R0
    variance = np.maximum((m @ grid.a**2) / R0 - T**2, 0.0)
    log_r0 = np.log(R0)
    second = 2.0 * log_r0 / (T + np.sqrt(np.maximum(T**2 - 2.0 * variance * log_r0, 0.0)))
    return np.stack([log_r0 / T, second, log_r0, T, variance], axis=-1)


class ExampleRidgeOptions(ApproximatorOptions):
    """Options of :class:`ExampleRidge`: the ridge penalty on standardized features."""

    alpha: float = Field(1e-6, ge=0.0, description="ridge penalty")


class ExampleRidge(DictStateMixin, Approximator):
    """ζ̂ = w · standardized features + b, fitted by ridge regression."""

    name = "example-ridge"
    version = "1"
    kind = "learned"
    tags = frozenset({"resolution-independent"})
    Options = ExampleRidgeOptions
    options: ExampleRidgeOptions
    state_file = "example_ridge.json"
    state_keys = ("mean", "scale", "weights", "train_hash")

    def fit(self, train: LabelledSet, *, val: LabelledSet | None = None, **kwargs: Any) -> Self:
        x = features(train.k, train.mu, train.a)
        y = np.asarray(train.zeta, dtype=np.float64)
        mean, scale = x.mean(axis=0), x.std(axis=0) + 1e-12
        z = np.column_stack([(x - mean) / scale, np.ones(len(y))])
        penalty = self.options.alpha * np.diag([1.0] * x.shape[1] + [0.0])
        weights = np.linalg.solve(z.T @ z + penalty, z.T @ y)
        self.state = {"mean": mean.tolist(), "scale": scale.tolist(),
                      "weights": weights.tolist(), "train_hash": train.content_hash,
                      "train_spec_hash": data_identity(train)}
        return self

    def predict(self, k: ArrayLike, mu: ArrayLike, a: ArrayLike) -> FloatArray:
        if self.state is None:
            raise NotFittedError(f"{self.name} is not fitted: call fit() or load() first")
        x = (features(k, mu, a) - np.array(self.state["mean"])) / np.array(self.state["scale"])
        weights = np.array(self.state["weights"])
        return np.asarray(x @ weights[:-1] + weights[-1], dtype=np.float64)


@hookimpl
def register_approximators(register: Any) -> None:
    register(ExampleRidge)
