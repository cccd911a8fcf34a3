"""The closed-loop task reports the share of its cases' time with û < 0, where the plant
receives max(û, 0) = 0 (``saturated_share``, per plant), as the adaptive task does
(issue 30 §6)."""

from __future__ import annotations

from typing import ClassVar

import numpy as np
import pytest
from numpy.typing import ArrayLike, NDArray

from lsbench.approximator import Approximator
from lsbench.operators import lotka_sharpe
from lsbench.tasks import TaskContext


class Raised(Approximator):
    """The exact ζ raised by 0.3 for both species: û is pushed down, below 0 at times."""

    name: ClassVar[str] = "raised"

    def predict(self, k: ArrayLike, mu: ArrayLike, a: ArrayLike) -> NDArray[np.float64]:
        return lotka_sharpe(k, mu, a) + 0.3


def test_the_closed_loop_reports_its_saturated_share_per_plant(
        task_context: TaskContext) -> None:
    from lsbench.tasks.closed_loop import ClosedLoopOptions, ClosedLoopTask

    options = ClosedLoopOptions(plants=2, random_starts=1, n=101, horizon=20.0)
    metrics = {m.column: m for m in ClosedLoopTask(options).run(Raised(), task_context, 0)}
    share = metrics["saturated_share"]
    assert share.per_case is not None and share.per_case.count == 3  # default + 2 plants
    values = share.per_case.values()
    assert ((values >= 0.0) & (values <= 1.0)).all()
    assert share.value == pytest.approx(np.mean(values)) and share.value > 0.0
