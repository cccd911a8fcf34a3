"""An example lsbench plugin: an approximator, a task and a closed-loop scenario.

- ``example-ridge`` (``register_approximators``): ridge regression of ζ on Euler–Lotka
  features;
- ``sign-bias`` (``register_tasks``): the fraction of cases where ζ̂ overestimates ζ,
  and the mean signed error, on each split of the task spec;
- ``doubled-predator`` (``register_scenarios``): an initial condition with the prey at
  its equilibrium and the predator at twice it (``lsbench simulate --ic
  doubled-predator``).

The features are the classical approximations of the Lotka–Sharpe root and the moments
they come from, computed from the net maternity m = kΠ on the grid's quadrature:
``ln R0 / T``, the second-order estimate ``2 ln R0 / (T + sqrt(T² - 2σ² ln R0))``,
``ln R0``, ``T`` and ``σ²``. Integrals do not depend on the grid size, so the model is
resolution-independent. Fitting is one least-squares solve; the state is a few floats
saved as JSON, so loading executes no code.
"""

from __future__ import annotations

import json
from pathlib import Path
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
from lsbench.control.scenarios import Scenario
from lsbench.errors import InputError
from lsbench.grid import as_grid
from lsbench.hookspecs import hookimpl
from lsbench.operators import survival
from lsbench.storage.records import Metric
from lsbench.tasks import MetricSpec, TaskBase, TaskContext, TaskOptions, checked_predict
from lsbench.validation import as_profile

__all__ = ["DOUBLED_PREDATOR", "ExampleRidge", "ExampleRidgeOptions", "SignBiasTask",
           "features"]

FloatArray = NDArray[np.float64]
STATE_FILE = "example_ridge.json"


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


class ExampleRidge(Approximator):
    """ζ̂ = w · standardized features + b, fitted by ridge regression."""

    name = "example-ridge"
    version = "1"
    kind = "learned"
    tags = frozenset({"resolution-independent"})
    Options = ExampleRidgeOptions
    options: ExampleRidgeOptions

    def __init__(self, options: ApproximatorOptions | None = None, **kwargs: Any) -> None:
        super().__init__(options, **kwargs)
        self.state: dict[str, Any] | None = None

    @property
    def is_fitted(self) -> bool:
        return self.state is not None

    @property
    def train_spec_hash(self) -> str | None:
        """The training set's identity: `lsbench run --reuse-checkpoints` compares it."""
        return None if self.state is None else self.state.get("train_spec_hash")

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

    def save(self, directory: str | Path) -> Path:
        if self.state is None:
            raise NotFittedError(f"{self.name} is not fitted: nothing to save")
        target = Path(directory)
        target.mkdir(parents=True, exist_ok=True)
        record = {"name": self.name, "version": self.version,
                  "options": self.options.model_dump(mode="json"), **self.state}
        (target / STATE_FILE).write_text(json.dumps(record, indent=2) + "\n")
        return target

    @classmethod
    def load(cls, directory: str | Path) -> Self:
        path = Path(directory) / STATE_FILE
        try:
            record = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise InputError(f"{path} is not a readable {cls.name} checkpoint: {exc}",
                             argument="checkpoint", value=str(directory)) from None
        model = cls(cls.Options.model_validate(record["options"]))
        model.state = {key: record[key] for key in ("mean", "scale", "weights", "train_hash")}
        # None for a checkpoint saved before spec identity: --reuse-checkpoints refuses it.
        model.state["train_spec_hash"] = record.get("train_spec_hash")
        return model


@hookimpl
def register_approximators(register: Any) -> None:
    register(ExampleRidge)


class SignBiasOptions(TaskOptions):
    """Options of :class:`SignBiasTask`: none beyond the base."""


class SignBiasTask(TaskBase[SignBiasOptions]):
    """The share of overestimates and the mean signed error ζ̂ − ζ on each split."""

    name = "sign-bias"
    version = "1"
    Options = SignBiasOptions
    metrics = (MetricSpec("overestimate_fraction", "overestimates", unit="1", better="none"),
               MetricSpec("mean_error", "bias", unit="1/time", better="none", primary=True))

    def run(self, approximator: Approximator, context: TaskContext, seed: int) -> list[Metric]:
        out = []
        for split in context.task.splits:
            a, k, mu, zeta = context.cases(split)
            error = checked_predict(approximator, k, mu, a) - zeta
            out += [Metric(name="overestimate_fraction", value=float(np.mean(error > 0)),
                           split=split, better="none"),
                    Metric(name="mean_error", value=float(error.mean()), unit="1/time",
                           split=split, better="none")]
        return out


def _doubled_predator(eq: Any, grid: Any, eta0: Any) -> FloatArray:
    return np.stack([eq.x1star, 2.0 * eq.x2star])


DOUBLED_PREDATOR = Scenario("doubled-predator", "initial-condition", _doubled_predator,
                            "prey at equilibrium, predator at twice its equilibrium")


@hookimpl
def register_tasks(register: Any) -> None:
    register(SignBiasTask)


@hookimpl
def register_scenarios(register: Any) -> None:
    register(DOUBLED_PREDATOR)
