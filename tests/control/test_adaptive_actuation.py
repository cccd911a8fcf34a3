"""One actuation in both loops (issue 30 §6): the adaptive loop feeds the plant the physical
dilution max(û, 0) by default, as the closed-loop task does, and reports the share of its
steps at which û < 0 was clipped (``saturated_share``).

The family cases of ``adaptive_cases(5, 4, 7, 51)``: case 0's commanded û starts at
about -1.8 (its mismatched estimates), case 4's stays above 0.5 over the first 2 time
units.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
import pytest
from numpy.typing import ArrayLike, NDArray

from lsbench.approximator import Approximator
from lsbench.control.adaptive import (
    AdaptiveCase,
    AdaptiveLoopConfig,
    _simulate,
    _Starts,
    adaptive_cases,
    simulate_adaptive_cases,
)
from lsbench.control.pde import compiled_kernels
from lsbench.operators import lotka_sharpe
from lsbench.tasks import TaskContext
from lsbench.tasks.adaptive import AdaptiveOptions, AdaptiveTask

N, HORIZON = 51, 2.0  # 100 steps of dt = 0.02
NEGATIVE, POSITIVE = 0, 4  # a case whose û dips below 0, one whose û stays above it


def _cases() -> tuple[AdaptiveCase, AdaptiveCase]:
    cases = adaptive_cases(5, 4, 7, N)
    return (cases[NEGATIVE], cases[POSITIVE])


def test_the_exact_loop_never_applies_a_negative_input_by_default() -> None:
    runs = simulate_adaptive_cases(_cases(), None, HORIZON)
    negative = runs[0]
    assert negative.trajectory.u.min() < -1.0  # the command dips well below 0
    for run in runs:
        assert run.trajectory.actuation == "saturated"
        assert run.applied_u.shape == run.trajectory.u.shape
        assert (run.applied_u >= 0.0).all()
        np.testing.assert_array_equal(run.applied_u, np.maximum(run.trajectory.u, 0.0))
    # The raw actuation (the paper's loop) feeds the negative command itself.
    raw = simulate_adaptive_cases(_cases(), None, HORIZON, actuation="raw")
    assert raw[0].trajectory.actuation == "raw" and raw[0].applied_u.min() < -1.0


def test_the_applied_input_is_what_the_plant_and_the_update_laws_receive() -> None:
    saturated = simulate_adaptive_cases(_cases(), None, HORIZON)
    raw = simulate_adaptive_cases(_cases(), None, HORIZON, actuation="raw")
    # Where û < 0 was clipped the loops part: the plant saw another dilution.
    gap = np.abs(saturated[0].trajectory.eta - raw[0].trajectory.eta).max()
    assert gap > 1e-3
    assert np.abs(saturated[0].mu_hat - raw[0].mu_hat).max() > 1e-6
    # Where û never dips the two conventions are one loop.
    np.testing.assert_allclose(saturated[1].trajectory.eta, raw[1].trajectory.eta,
                               rtol=0, atol=1e-13)
    np.testing.assert_allclose(saturated[1].k_hat, raw[1].k_hat, rtol=0, atol=1e-13)


@pytest.mark.skipif(compiled_kernels() is None, reason="numba (the loop's kernels) absent")
def test_the_kernels_and_numpy_saturate_alike() -> None:
    cases = _cases()
    starts = _Starts([c.plant for c in cases], [c.equilibrium for c in cases],
                     [c.x0 for c in cases], [c.k_hat0 for c in cases],
                     [c.mu_hat0 for c in cases])
    config = AdaptiveLoopConfig(horizon=HORIZON)
    fast = _simulate(starts, None, config, compiled=True)
    slow = _simulate(starts, None, config, compiled=False)
    for a, b in zip(fast, slow, strict=True):
        np.testing.assert_allclose(a.trajectory.eta, b.trajectory.eta, rtol=1e-9, atol=1e-12)
        assert a.saturated_share == b.saturated_share


def test_the_saturated_share_counts_the_clipped_steps() -> None:
    negative, positive = simulate_adaptive_cases(_cases(), None, HORIZON)
    u = negative.trajectory.u
    assert negative.saturated_share == pytest.approx(np.mean(u < 0))
    assert 0.0 < negative.saturated_share < 0.2
    assert positive.saturated_share == 0.0


class Exact(Approximator):
    """The exact operator under another name."""

    name: ClassVar[str] = "exact-again"

    def predict(self, k: ArrayLike, mu: ArrayLike, a: ArrayLike) -> NDArray[np.float64]:
        return lotka_sharpe(k, mu, a)


OPTIONS = AdaptiveOptions(n=N, horizon=HORIZON, plants=2, estimates=2, online_samples=10)


def test_the_task_reports_the_saturated_share_per_plant(task_context: TaskContext) -> None:
    metrics = {m.column: m for m in AdaptiveTask(OPTIONS).run(Exact(), task_context, 0)}
    share = metrics["cases/saturated_share"]
    assert share.value > 0.0 and share.per_case is not None
    assert share.per_case.count == OPTIONS.plants  # one value per plant
    per_case = [r.saturated_share for r in simulate_adaptive_cases(
        adaptive_cases(2, 2, 7, N), None, HORIZON, query_tolerance=OPTIONS.query_tolerance)]
    np.testing.assert_allclose(share.per_case.values(),
                               [np.mean(per_case[:2]), np.mean(per_case[2:])], atol=1e-12)
    # The exact loop's own share, beside it: the exact operator's is the same.
    exact = metrics["cases/exact_saturated_share"].per_case
    assert exact is not None
    np.testing.assert_allclose(exact.values(), share.per_case.values(), atol=1e-12)
    assert metrics["figure6/saturated_share"].value >= 0.0
    assert (metrics["plants"].value, metrics["cases_per_plant"].value) == (2.0, 2.0)


def test_the_exact_runs_are_kept_apart_per_actuation(task_context: TaskContext) -> None:
    raw = OPTIONS.model_copy(update={"actuation": "raw"})
    saturated = {m.column: m for m in AdaptiveTask(OPTIONS).run(Exact(), task_context, 0)}
    fed = {m.column: m for m in AdaptiveTask(raw).run(Exact(), task_context, 0)}
    column = "cases/exact_final_eta"
    ours, theirs = saturated[column].per_case, fed[column].per_case
    assert ours is not None and theirs is not None
    assert np.abs(ours.values() - theirs.values()).max() > 1e-6

