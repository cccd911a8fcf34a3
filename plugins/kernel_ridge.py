"""``krr-laplace``: kernel ridge regression (a GP posterior mean) on exact log-Laplace features.

The explicit steps of section ``sec-oper`` are computed exactly, as in ``laplace-mlp``:
the net maternity kΠ and its Laplace transform ``F(ζ) = L{kΠ}(ζ)`` at Q query points
``ζ_q`` equispaced on ``[zeta_min, zeta_max]`` (default 4 points on [-0.5, 2.5], which
brackets the paper families' ζ in (0.45, 2.45)). The inversion ``(ln F(ζ_q))_q ↦ ζ`` is
learned by kernel ridge regression: a least-squares affine mean on the standardised
features plus a squared-exponential kernel on its residuals,

    ζ̂(x) = w·z(x) + b + k(z(x), Z) (K + α I)^{-1} r,    K = k(Z, Z),

solved with a Cholesky factorisation (``scipy.linalg.cho_factor``/``cho_solve``) with
α floored at ``alpha_floor · trace(K)`` (default 1e-13): the condition number of K + αI
stays below ~1e13, so that a one-ulp change of the inputs (another CPU's labels and
features) moves the predictions by well under a percent of the model's own error. The
length scale and α are chosen from small grids by the validation MAE (``val``, else
the last fifth of ``train``), then the model is refitted on ``train``. No iterative
training: one factorisation per (length scale, α) on the grid. The state is JSON (floats written
exactly; :class:`lsbench.learned.json_state.DictStateMixin`), so loading executes no
code. Errors are in 1/time; arrays float64.
"""

from __future__ import annotations

from typing import Any, ClassVar, Self

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import Field, model_validator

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

__all__ = ["KernelRidgeLaplace", "KernelRidgeOptions", "log_laplace_features"]

FloatArray = NDArray[np.float64]
_BATCH = 2048  # predict in blocks: the cross-kernel is (batch, n_train)


class KernelRidgeOptions(ApproximatorOptions):
    """Options of :class:`KernelRidgeLaplace`."""

    queries: int = Field(default=4, ge=2, le=64, description="query points zeta_q")
    zeta_min: float = Field(default=-0.5, description="first query point")
    zeta_max: float = Field(default=2.5, description="last query point")
    length_scales: tuple[float, ...] = Field(
        default=(0.5, 1.0, 2.0, 4.0, 8.0, 16.0), min_length=1,
        description="candidate kernel length scales (standardised features)")
    alphas: tuple[float, ...] = Field(
        default=(1e-12, 1e-10, 1e-8, 1e-6), min_length=1,
        description="candidate ridge penalties alpha (each raised to alpha_floor * trace K)")
    alpha_floor: float = Field(
        default=1e-13, ge=0.0, lt=1.0,
        description="least alpha relative to trace K (bounds cond(K + alpha I) by about its "
                    "inverse); 0 solves with alpha as given")

    @model_validator(mode="after")
    def _valid(self) -> KernelRidgeOptions:
        if not self.zeta_min < self.zeta_max:
            raise ValueError(f"zeta_min {self.zeta_min} must be below zeta_max {self.zeta_max}")
        if min(self.length_scales) <= 0 or min(self.alphas) < 0:
            raise ValueError("length scales must be positive and alphas non-negative")
        return self


def log_laplace_features(k: ArrayLike, mu: ArrayLike, a: ArrayLike,
                         zeta_q: FloatArray) -> FloatArray:
    """``ln F(ζ_q) = ln L{kΠ}(ζ_q)`` (section ``sec-oper``) for k, mu (B, n); returns (B, Q).

    The grid's own quadrature, so F(ζ) = 1 exactly at the label, as in
    :func:`lsbench.operators.characteristic`.
    """
    grid = as_grid(a)
    k_ = as_profile("k", k, grid.n, nonzero=True)
    mu_ = as_profile("mu", mu, grid.n)
    if k_.ndim != 2 or k_.shape != mu_.shape:
        raise InputError(f"k {k_.shape} and mu {mu_.shape} must both be (B, {grid.n})",
                         argument="mu", value=mu_.shape)
    maternity = k_ * survival(mu_, grid) * grid.weights
    return np.log(maternity @ np.exp(-np.outer(grid.a, zeta_q)))


def _kernel(x: FloatArray, y: FloatArray, length_scale: float) -> FloatArray:
    # scipy is imported where the kernel is built: listing the plugins loads none of it.
    from scipy.spatial.distance import cdist

    return np.exp(-0.5 * cdist(x, y, "sqeuclidean") / length_scale**2)


class KernelRidgeLaplace(DictStateMixin, Approximator):
    """Kernel ridge regression of ζ on ``ln F(ζ_q)`` (see the module docstring)."""

    name: ClassVar[str] = "krr-laplace"
    version: ClassVar[str] = "1"
    kind = "learned"
    tags: ClassVar[frozenset[str]] = frozenset({"resolution-independent"})
    Options: ClassVar[type[KernelRidgeOptions]] = KernelRidgeOptions
    test_options: ClassVar[dict[str, Any]] = {"length_scales": (2.0,), "alphas": (1e-8,)}
    options: KernelRidgeOptions
    state_file: ClassVar[str] = "krr_laplace.json"
    state_keys: ClassVar[tuple[str, ...]] = (
        "mean", "scale", "inputs", "weights", "dual", "length_scale", "alpha", "train_hash")

    def _zeta_q(self) -> FloatArray:
        o = self.options
        return np.linspace(o.zeta_min, o.zeta_max, o.queries)

    def _standardised(self, k: ArrayLike, mu: ArrayLike, a: ArrayLike,
                      mean: FloatArray, scale: FloatArray) -> FloatArray:
        return (log_laplace_features(k, mu, a, self._zeta_q()) - mean) / scale

    def fit(self, train: LabelledSet, *, val: LabelledSet | None = None,
            **kwargs: Any) -> Self:
        raw = log_laplace_features(train.k, train.mu, train.a, self._zeta_q())
        y = np.asarray(train.zeta, dtype=np.float64)
        mean, scale = raw.mean(axis=0), raw.std(axis=0) + 1e-12
        z = (raw - mean) / scale
        if val is not None:
            z_fit, y_fit = z, y
            z_val = self._standardised(val.k, val.mu, val.a, mean, scale)
            y_val = np.asarray(val.zeta, dtype=np.float64)
        else:
            cut = max(1, len(y) - len(y) // 5)
            z_fit, y_fit, z_val, y_val = z[:cut], y[:cut], z[cut:], y[cut:]
        length_scale, alpha = self._select(z_fit, y_fit, z_val, y_val)
        # The state keeps the penalty the solve used, floored (see _effective_alpha).
        weights, dual, alpha = _solve(z, y, length_scale, alpha, self.options.alpha_floor)
        self.state = {"mean": mean.tolist(), "scale": scale.tolist(), "inputs": z.tolist(),
                      "weights": weights.tolist(), "dual": dual.tolist(),
                      "length_scale": length_scale, "alpha": alpha,
                      "train_hash": train.content_hash,
                      "train_spec_hash": data_identity(train)}
        return self

    def _select(self, z: FloatArray, y: FloatArray, z_val: FloatArray,
                y_val: FloatArray) -> tuple[float, float]:
        if len(self.options.length_scales) == 1 and len(self.options.alphas) == 1:
            return self.options.length_scales[0], self.options.alphas[0]
        best: tuple[float, float, float] | None = None
        for length_scale in self.options.length_scales:
            for alpha in self.options.alphas:
                try:
                    weights, dual, _ = _solve(z, y, length_scale, alpha,
                                              self.options.alpha_floor)
                except np.linalg.LinAlgError:  # scipy.linalg raises numpy's class
                    continue  # too small an alpha for this length scale: not positive
                guess = _predict(z_val, z, weights, dual, length_scale)
                mae = float(np.mean(np.abs(guess - y_val)))
                if best is None or mae < best[0]:
                    best = (mae, length_scale, alpha)
        if best is None:
            raise InputError("no (length scale, alpha) pair gave a positive definite kernel "
                             "matrix: raise alphas", argument="alphas",
                             value=self.options.alphas)
        return best[1], best[2]

    def predict(self, k: ArrayLike, mu: ArrayLike, a: ArrayLike) -> FloatArray:
        if self.state is None:
            raise NotFittedError(f"{self.name} is not fitted: call fit() or load() first")
        s = self.state
        z = self._standardised(k, mu, a, np.array(s["mean"]), np.array(s["scale"]))
        return _predict(z, np.array(s["inputs"]), np.array(s["weights"]),
                        np.array(s["dual"]), float(s["length_scale"]))


def _affine(z: FloatArray) -> FloatArray:
    return np.column_stack([z, np.ones(len(z))])


def _effective_alpha(alpha: float, alpha_floor: float, gram: FloatArray) -> float:
    """The ridge penalty the solve uses: ``max(alpha, alpha_floor * trace(K))``.

    trace(K) bounds K's largest eigenvalue λ_max, and rounding K's entries leaves
    eigenvalues of size ~ε λ_max (K's computed smallest is about -2e-16 λ_max): a
    penalty not far above that makes the dual coefficients follow the last bits of the
    inputs (measured: 1e-13 trace(K) holds a one-ulp change of the training inputs to a
    test-MAE change below 4e-5 relative, from 1.6e-3 at alpha = 1e-12, 500 families).
    """
    return max(alpha, alpha_floor * float(np.trace(gram)))


def _solve(z: FloatArray, y: FloatArray, length_scale: float, alpha: float,
           alpha_floor: float) -> tuple[FloatArray, FloatArray, float]:
    """The affine mean's weights (Q + 1,), the kernel's dual coefficients (N,) and the
    penalty used: ``alpha`` floored by :func:`_effective_alpha`."""
    from scipy.linalg import cho_factor, cho_solve

    weights = np.asarray(np.linalg.lstsq(_affine(z), y, rcond=None)[0], dtype=np.float64)
    gram = _kernel(z, z, length_scale)
    used = _effective_alpha(alpha, alpha_floor, gram)
    gram[np.diag_indices_from(gram)] += used
    dual = cho_solve(cho_factor(gram, lower=True), y - _affine(z) @ weights)
    return weights, np.asarray(dual, dtype=np.float64), used


def _predict(z: FloatArray, inputs: FloatArray, weights: FloatArray, dual: FloatArray,
             length_scale: float) -> FloatArray:
    out = _affine(z) @ weights
    for start in range(0, len(z), _BATCH):
        block = slice(start, start + _BATCH)
        out[block] += _kernel(z[block], inputs, length_scale) @ dual
    return np.asarray(out, dtype=np.float64)


@hookimpl
def register_approximators(register: Any) -> None:
    """Register :class:`KernelRidgeLaplace` under the name ``krr-laplace``."""
    register(KernelRidgeLaplace)
