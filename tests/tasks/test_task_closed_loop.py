"""The closed-loop and adaptive tasks: exact ζ passes, a biased ζ̂ is caught."""

from __future__ import annotations

from typing import ClassVar

import numpy as np
import pytest
from lsbench_plugins.newton import Newton
from numpy.typing import ArrayLike, NDArray

from lsbench.approximator import Approximator
from lsbench.operators import lotka_sharpe
from lsbench.storage.records import Metric
from lsbench.tasks import TaskContext
from lsbench.tasks.adaptive import AdaptiveOptions, AdaptiveTask
from lsbench.tasks.closed_loop import ClosedLoopOptions, ClosedLoopTask, closed_loop_cases


class Biased(Approximator):
    """The exact ζ lowered by 0.2 for every species: e1 = e2 = 0.2."""

    name: ClassVar[str] = "biased"

    def predict(self, k: ArrayLike, mu: ArrayLike, a: ArrayLike) -> NDArray[np.float64]:
        return lotka_sharpe(k, mu, a) - 0.2


def by_name(metrics: list[Metric]) -> dict[str, Metric]:
    return {f"{m.split}:{m.name}": m for m in metrics}


SMALL = ClosedLoopOptions(plants=1, random_starts=0, n=101, horizon=20.0)


def test_the_fixed_cases_are_the_same_every_time() -> None:
    first = closed_loop_cases(2, 7, 101, 1.0, 1)
    assert [c.name for c in first] == [
        "default-figure5", "default-perturbed", "sampled-0", "sampled-0-figure5",
        "sampled-0-random-0", "sampled-1", "sampled-1-figure5", "sampled-1-random-0"]
    assert closed_loop_cases(2, 7, 101, 1.0, 1) is first
    again = closed_loop_cases(2, 7, 101, 1.0, 1, 0.5, 0.2000001)
    assert [c.eta0 for c in again] == [c.eta0 for c in first]
    random = [c for c in first if c.ic == "random"]
    assert all(c.eta0 is not None and max(map(abs, c.eta0)) <= 0.5 for c in random)
    # Every setpoint is feasible: Proposition 1 gives a positive u*.
    assert all(c.plant.steady_state(c.x1star0).u_star > 0 for c in first)


def test_exact_zeta_has_no_offset_and_agrees(task_context: TaskContext) -> None:
    metrics = by_name(ClosedLoopTask(SMALL).run(Newton(), task_context, 0))
    assert metrics["None:offset"].value == pytest.approx(0.0, abs=1e-12)
    assert metrics["None:agreement"].value == 1.0
    assert metrics["None:ultimate_bound_ratio_median"].value == pytest.approx(1.0, rel=1e-6)
    assert metrics["None:newly_negative"].value == 0
    assert metrics["None:max_delta"].value < 1e-9
    assert metrics["pde:pde_agreement"].value == 1.0
    trajectory = metrics["default-figure5:trajectory"].series
    assert trajectory is not None and set(trajectory) == {"t", "x1", "x2", "u"}
    assert np.all(np.diff(trajectory["t"]) > 0)


def test_a_biased_zeta_hat_is_caught(task_context: TaskContext) -> None:
    metrics = by_name(ClosedLoopTask(SMALL).run(Biased(), task_context, 0))
    assert metrics["None:offset"].value > 0.01
    assert metrics["None:agreement"].value < 1
    assert metrics["None:ultimate_bound_ratio_median"].value > 5
    assert metrics["None:max_delta"].value == pytest.approx(0.4, abs=1e-9)
    # δ = 0.4 is beyond every case's certified δ: nothing is covered.
    assert metrics["None:coverage"].value == 0.0 and "None:theorem_held" not in metrics


def test_adaptive_loop_converges_with_the_exact_solver_only(task_context: TaskContext) -> None:
    task = AdaptiveTask(AdaptiveOptions(n=101, horizon=25.0))
    exact = by_name(task.run(Newton(), task_context, 0))
    biased = by_name(task.run(Biased(), task_context, 0))
    assert exact["figure6:passed"].value == 1.0
    assert exact["figure6:final_u_error"].value < 1e-2
    assert biased["figure6:final_zeta_error"].value == pytest.approx(0.2, abs=1e-2)
    assert biased["figure6:passed"].value == 0.0


def test_the_suites_give_the_case_counts_they_promise() -> None:
    from lsbench.suites import load_suite

    for name, least in (("quick", 100), ("paper", 1000)):
        suite = load_suite(name)
        spec = next(t for t in suite.tasks if t.name == "closed-loop")
        opts = ClosedLoopOptions(**spec.options)
        assert 2 + opts.plants * (2 + opts.random_starts) >= least


def test_the_task_reads_the_suite_grid_and_max_cases(task_context: TaskContext) -> None:
    task = ClosedLoopTask(ClosedLoopOptions(plants=3, random_starts=1))
    cases = task.cases(task_context)
    assert len(cases) == 2 + 3 * 3 and cases[0].plant.grid.n == task_context.suite.dataset.n
    capped = TaskContext(suite=task_context.suite, task=task_context.task,
                         approximator=task_context.approximator.model_copy(
                             update={"max_cases": 4}), splits={},
                         scenarios=task_context.scenarios)
    assert len(task.cases(capped)) == 4


def test_per_case_values_are_one_per_plant(task_context: TaskContext) -> None:
    metrics = by_name(ClosedLoopTask(SMALL).run(Biased(), task_context, 0))
    offset = metrics["None:offset"].per_case
    assert offset is not None and offset.kind == "median"
    values = offset.values()
    assert values.size == 2  # the default plant, then the sampled one
    assert np.median(values) == pytest.approx(metrics["None:offset"].value)
    agreement = metrics["None:agreement"].per_case
    assert agreement is not None and agreement.kind == "share" and agreement.count == 2
