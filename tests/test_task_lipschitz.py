"""The Lipschitz task: the exact operator obeys Theorem 1 on S, a steep map does not."""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
import pytest
from lsbench_plugins.newton import Newton
from numpy.typing import ArrayLike, NDArray

from lsbench.approximator import Approximator
from lsbench.operators import lotka_sharpe
from lsbench.storage.records import Metric
from lsbench.tasks import TaskContext
from lsbench.tasks.lipschitz import LipschitzOptions, LipschitzTask, theorem_distance


class Steep(Approximator):
    """ζ plus 1e4 times the peak fertility: Lipschitz, but with a constant far above L1."""

    name: ClassVar[str] = "steep"

    def predict(self, k: ArrayLike, mu: ArrayLike, a: ArrayLike) -> NDArray[np.float64]:
        k_ = np.asarray(k, dtype=np.float64)
        return lotka_sharpe(k_, mu, a) + 1e4 * k_.max(axis=1)


def by_name(metrics: list[Metric]) -> dict[str, Metric]:
    return {f"{m.split}:{m.name}": m for m in metrics}


OPTIONS: dict[str, Any] = {"n_pairs": 60, "n": 201, "adversarial_pairs": 3,
                           "adversarial_steps": 5}


def test_theorem_distance_is_the_weighted_sup_norm() -> None:
    k = np.zeros((1, 5))
    mu = np.zeros((1, 5))
    k_t = k.copy()
    k_t[0, 2] = -0.3
    mu_t = mu.copy()
    mu_t[0, 4] = 0.1
    assert theorem_distance(k, mu, k_t, mu_t, k_max_sup=4.0, A=2.0)[0] == pytest.approx(
        0.3 + 4.0 * 2.0 * 0.1)


def test_exact_operator_obeys_the_theorem_on_S(task_context: TaskContext) -> None:
    metrics = by_name(LipschitzTask(LipschitzOptions(**OPTIONS)).run(Newton(), task_context, 0))
    assert metrics["random:violations"].value == 0
    assert metrics["random:exact_violations"].value == 0
    assert metrics["random:ratio_to_exact"].value == pytest.approx(1.0, rel=1e-6)
    assert 0 < metrics["random:ratio_to_L1"].value < 1
    assert metrics["domain:L1"].value < metrics["domain:L"].value
    # The finding: the paper's own ranges violate the hypothesis, the declared S does not.
    assert metrics["domain:paper_hypothesis_value"].value < 1
    assert metrics["domain:hypothesis_value"].value == pytest.approx(1.25)
    # The attack starts from the worst random pairs, so it can only go up.
    assert metrics["adversarial:adversarial_max_quotient"].value >= (
        metrics["random:max_quotient"].value * (1 - 1e-9))
    assert metrics["adversarial:adversarial_violations"].value == 0
    series = metrics["random:quotient_quantiles"].series
    assert series is not None and np.all(np.diff(series["quotient"]) >= 0)


def test_a_steep_approximator_violates_the_bound(task_context: TaskContext) -> None:
    metrics = by_name(LipschitzTask(LipschitzOptions(**OPTIONS)).run(Steep(), task_context, 0))
    assert metrics["random:violations"].value > 0
    assert metrics["random:ratio_to_L1"].value > 1
    assert "adversarial:adversarial_max_quotient" not in metrics
