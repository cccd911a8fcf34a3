"""What the Lipschitz task's tests share: maps of known sensitivity and one task run."""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from lsbench.approximator import Approximator
from lsbench.components import Metric
from lsbench.operators import lotka_sharpe
from lsbench.tasks import TaskContext
from lsbench.tasks.lipschitz import LipschitzOptions, LipschitzTask


class Scaled(Approximator):
    """1.1 ζ: smooth, and ten per cent more sensitive than G_LS on every pair."""

    name: ClassVar[str] = "scaled"

    def predict(self, k: ArrayLike, mu: ArrayLike, a: ArrayLike) -> NDArray[np.float64]:
        return 1.1 * lotka_sharpe(k, mu, a)


class Constant(Approximator):
    """A constant map: no sensitivity at all (and the smallest quotients of all)."""

    name: ClassVar[str] = "constant"

    def predict(self, k: ArrayLike, mu: ArrayLike, a: ArrayLike) -> NDArray[np.float64]:
        return np.full(np.shape(k)[0], 1.5)


def run(approximator: Approximator, context: TaskContext, defaults: dict[str, Any],
        **options: Any) -> dict[str, Metric]:
    """The task's metrics on ``approximator`` under ``defaults`` and ``options``, by
    ``split/name``."""
    task = LipschitzTask(LipschitzOptions(**{**defaults, **options}))
    return {f"{m.split}/{m.name}": m for m in task.run(approximator, context, 0)}
