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
    for split in ("in-distribution", "out-of-distribution"):
        # In distribution the constants are each pair's own (local envelopes).
        assert metrics[f"{split}:violations"].value == 0
        assert metrics[f"{split}:exact_violations"].value == 0
        assert metrics[f"{split}:sensitivity_ratio"].value == pytest.approx(1.0, rel=1e-6)
        assert 0 < metrics[f"{split}:ratio_to_L1"].value < 1
        assert metrics[f"{split}:L1"].value < metrics[f"{split}:L"].value
        # The sharp constant lies between the quotients seen and Theorem 1's L1.
        assert (metrics[f"{split}:exact_max_quotient"].value
                < metrics[f"{split}:sharp_constant"].value < metrics[f"{split}:L1"].value)
        # The attack starts from the worst random pairs, so it can only go up.
        assert metrics[f"{split}:adversarial_quotient"].value >= (
            metrics[f"{split}:max_quotient"].value * (1 - 1e-9))
        series = metrics[f"{split}:quotient_quantiles"].series
        assert series is not None and np.all(np.diff(series["quotient"]) >= 0)
    # The finding: the paper's own ranges violate the hypothesis, the widened domain does not.
    assert metrics["in-distribution:paper_hypothesis_value"].value < 1
    assert metrics["out-of-distribution:hypothesis_value"].value == pytest.approx(1.25)


def test_a_steep_approximator_violates_the_bound(task_context: TaskContext) -> None:
    metrics = by_name(LipschitzTask(LipschitzOptions(**OPTIONS)).run(Steep(), task_context, 0))
    for split in ("in-distribution", "out-of-distribution"):
        assert metrics[f"{split}:violations"].value > 0
        assert metrics[f"{split}:ratio_to_L1"].value > 1
        assert metrics[f"{split}:sensitivity_ratio"].value > 100
        assert f"{split}:adversarial_quotient" not in metrics
