"""Known answers of the closed-loop task's scores: the exact ζ under another name ties the
reference, a constant shift of ζ̂ gives offsets that grow with it and that the paired
test over plants separates, and the exact controller keeps the theorem's promises."""

from __future__ import annotations

from itertools import pairwise
from typing import ClassVar

import numpy as np
import pytest
from lsbench_plugins.newton import Newton
from numpy.typing import ArrayLike, NDArray
from runnerkit import Exact as Renamed  # the exact ζ under another name

from lsbench.approximator import Approximator
from lsbench.control.closed_loop import run_cases
from lsbench.control.metrics import ClosedLoopMetrics
from lsbench.operators import lotka_sharpe
from lsbench.report.stats import wilcoxon_pvalue
from lsbench.storage.records import Metric
from lsbench.tasks import TaskContext
from lsbench.tasks.closed_loop import (
    ClosedLoopOptions,
    ClosedLoopTask,
    _bounds,
    _start,
    certified_deltas,
    closed_loop_cases,
)
from lsbench.tasks.closed_loop_scores import CaseTable, plant_groups

# Seven plants (the default one and six drawn), two starts each: enough units for a
# two-sided Wilcoxon test to reach p < 0.05 (its least p at 7 pairs is 1/64).
OPTIONS = ClosedLoopOptions(plants=6, random_starts=0, n=101,
                            pde_check_plants=2)


class Shifted(Approximator):
    """The exact ζ raised by ``shift`` for both species: e1 = e2 = -shift."""

    name: ClassVar[str] = "shifted"

    def __init__(self, shift: float) -> None:
        self.shift = shift

    def predict(self, k: ArrayLike, mu: ArrayLike, a: ArrayLike) -> NDArray[np.float64]:
        return lotka_sharpe(k, mu, a) + self.shift


def by_name(metrics: list[Metric]) -> dict[str, Metric]:
    return {f"{m.split}:{m.name}": m for m in metrics}


def per_plant(metric: Metric) -> NDArray[np.float64]:
    assert metric.per_case is not None
    return metric.per_case.values()


def run(approximator: Approximator, context: TaskContext) -> dict[str, Metric]:
    return by_name(ClosedLoopTask(OPTIONS).run(approximator, context, 0))


def test_the_exact_zeta_under_another_name_ties_the_reference(task_context: TaskContext) -> None:
    newton, renamed = run(Newton(), task_context), run(Renamed(), task_context)
    for metrics in (newton, renamed):
        assert metrics["None:offset"].value == pytest.approx(0.0, abs=1e-12)
        assert metrics["None:agreement"].value == 1.0
        assert metrics["None:theorem_held"].value == 1.0
        assert metrics["None:invariance_held"].value == 1.0
        assert metrics["None:plants"].value == 7 and metrics["None:cases_per_plant"].value == 2
        assert 0 < metrics["None:coverage"].value < 1  # the Figure 5 starts are outside
        assert not any(m.name.endswith("_violation") for m in metrics.values())
    for name in ("offset", "agreement", "coverage", "theorem_held"):
        a, b = per_plant(newton[f"None:{name}"]), per_plant(renamed[f"None:{name}"])
        assert a.size == 7  # one value per plant, the default plant first
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
    assert newton["None:offset"].per_case.kind == "median"  # type: ignore[union-attr]
    assert newton["None:agreement"].per_case.kind == "share"  # type: ignore[union-attr]
    assert wilcoxon_pvalue(per_plant(newton["None:offset"]),
                           per_plant(renamed["None:offset"])) == 1.0
    assert renamed["pde:pde_cases"].value == 4 and renamed["pde:pde_agreement"].value == 1.0


def test_a_constant_shift_gives_offsets_that_grow_and_are_separated(
        task_context: TaskContext) -> None:
    exact = per_plant(run(Newton(), task_context)["None:offset"])
    offsets = [exact]
    for shift in (1e-4, 1e-3, 1e-2):
        metrics = run(Shifted(shift), task_context)
        offsets.append(per_plant(metrics["None:offset"]))
        # The offset is the equilibrium's move, which the (e1, e2) predict; on the slower
        # plants r(η) still approaches r(η∞) at the horizon (up to 25 % below it here).
        predicted = per_plant(metrics["None:predicted_offset"])
        np.testing.assert_allclose(offsets[-1], predicted, rtol=0.35)
        assert metrics["delta:slope_delta"].value > 0
    medians = [float(np.median(o)) for o in offsets]
    assert medians == sorted(medians) and medians[1] > 1e-6
    for smaller, larger in pairwise(offsets):
        assert np.all(larger > smaller)
        assert wilcoxon_pvalue(larger, smaller) < 0.05


def test_agreement_is_relative_to_the_exact_tail_with_a_floor() -> None:
    def loop(tail: float, r0: float = 0.5) -> ClosedLoopMetrics:
        return ClosedLoopMetrics(label="x", model="reduced", actuation="saturated",
                                 ic="random", completed=True, failure=None, passed=True,
                                 tol=1e-2, ultimate_bound=tail, r0=r0, min_u=0.1)

    exact = [loop(1e-8), loop(1e-8), loop(4e-3), loop(0.5)]
    approx = [loop(4e-3), loop(6e-3), loop(7e-3), loop(0.5)]
    table = CaseTable(approx=approx, exact=exact, errors=np.zeros((4, 2)),
                      certified=np.zeros(4), mu_c=np.full(4, np.nan),
                      groups=plant_groups([0, 0, 1, 2]), tol=1e-2, agreement_rtol=0.01)
    # 1 % of r(η0) = 5e-3 floors a converged case; 2 x the exact tail a slow one.
    assert table.agrees.tolist() == [True, False, True, True]
    assert table.exact_passes.tolist() == [True, True, True, False]
    share = table.per_plant(table.agrees.astype(float), table.exact_passes, np.mean)
    assert share[:2].tolist() == [0.5, 1.0] and np.isnan(share[2])


def test_the_exact_controller_keeps_the_theorem_inside_omega_c_star_0() -> None:
    cases = closed_loop_cases(1, 7, 101, 1.0, 2, 0.2, 0.2)
    delta = certified_deltas(cases)
    inside = [c for c, d in zip(cases, delta, strict=True) if d > 0]
    assert [c.name for c, d in zip(cases, delta, strict=True) if d == 0][:1] == \
        ["default-figure5"]  # V1 = 0.59 > c*_0: outside
    assert len(inside) >= 2
    bounds = [_bounds(c, _start(c), 0.0) for c in inside]
    runs = run_cases(inside, [None] * len(inside), label="exact", model="reduced",
                     horizon=20.0, actuation="raw", bounds=bounds)
    for run in runs:
        assert run.completed and run.min_u is not None and run.min_u >= 0
        assert run.stays_in_omega_c and run.theorem_held
        assert run.bound_excess is not None and run.bound_excess < 0


class GridBiased(Approximator):
    """Exact on a 101-point grid, ζ + 1e-3 on any other: a model that does not transfer."""

    name: ClassVar[str] = "grid-biased"

    def predict(self, k: ArrayLike, mu: ArrayLike, a: ArrayLike) -> NDArray[np.float64]:
        shift = 0.0 if np.asarray(a).size == 101 else 1e-3
        return lotka_sharpe(k, mu, a) + shift


def test_grid_transfer_is_its_own_split(task_context: TaskContext) -> None:
    options = OPTIONS.model_copy(update={"transfer_grids": (61,), "pde_check_plants": 0})
    metrics = by_name(ClosedLoopTask(options).run(GridBiased(), task_context, 0))
    # On the grid of its cases it is exact; on the 61-point grid its loop is offset, and
    # that shows under grid-61 only.
    assert metrics["None:offset"].value == pytest.approx(0.0, abs=1e-12)
    assert metrics["grid-61:offset"].value > 1e-5
    assert metrics["grid-61:agreement"].per_case is not None
    assert metrics["grid-61:plants"].value == 7
    newton = by_name(ClosedLoopTask(options).run(Newton(), task_context, 0))
    assert newton["grid-61:offset"].value == pytest.approx(0.0, abs=1e-12)


def test_no_level_set_below_the_shifted_equilibrium_is_invariant(
        task_context: TaskContext) -> None:
    # With e != 0 the loop settles at eta_inf != 0: Omega_c with c < V1(eta_inf) cannot
    # hold it, whatever the theorem states for every c in (0, c*_delta).
    newton = run(Newton(), task_context)
    shifted = run(Shifted(1e-2), task_context)
    assert newton["delta:equilibrium_level_max"].value < 1e-20
    floor = shifted["delta:equilibrium_level_max"].value
    assert 1e-7 < floor < 1e-2
    # The certificate requires the proof's lower bound on c (its ball holds η∞), so no
    # covered case lies below its plant's V1(η∞); at δ = 0.02 none is covered at all.
    assert shifted["delta:invariance_counterexamples"].value == 0
    assert shifted["None:coverage"].value == 0.0
    assert "delta:min_covered_level" not in shifted
    assert shifted["delta:invariant_level_multiple"].value > 1.0
