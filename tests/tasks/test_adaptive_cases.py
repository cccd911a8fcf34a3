"""The adaptive task's family cases (split ``cases``): the draw, the batch, the scores."""

from __future__ import annotations

from typing import ClassVar

import numpy as np
import pytest
from numpy.typing import ArrayLike, NDArray
from pydantic import ValidationError

from lsbench.approximator import Approximator
from lsbench.components import Metric
from lsbench.control.adaptive import adaptive_cases, simulate_adaptive_cases
from lsbench.data.families import sample_paper_family
from lsbench.errors import InputError
from lsbench.grid import age_grid
from lsbench.operators import lotka_sharpe
from lsbench.tasks import TaskContext
from lsbench.tasks.adaptive import AdaptiveOptions, AdaptiveTask, _exact_finals

N, HORIZON = 51, 2.0  # 100 steps of dt = 0.02
OPTIONS = AdaptiveOptions(n=N, horizon=HORIZON, plants=3, estimates=2, online_samples=10)


class Exact(Approximator):
    """The exact operator under another name, counting its calls and rows."""

    name: ClassVar[str] = "exact-again"

    def __init__(self, shift: float = 0.0) -> None:
        super().__init__()
        self.shift = shift
        self.rows: list[int] = []

    def predict(self, k: ArrayLike, mu: ArrayLike, a: ArrayLike) -> NDArray[np.float64]:
        self.rows.append(np.shape(k)[0])
        return lotka_sharpe(k, mu, a) + self.shift


def _cases(metrics: list[Metric]) -> dict[str, Metric]:
    return {m.name: m for m in metrics if m.split == "cases"}


@pytest.fixture
def exact_metrics(task_context: TaskContext) -> dict[str, Metric]:
    return _cases(AdaptiveTask(OPTIONS).run(Exact(), task_context, 0))


class Poisoned(Exact):
    """Exact, but case 1 (rows 4 and 5 of the batch, after Figure 6's two) gets a ζ̂ its
    gains cannot use."""

    def predict(self, k: ArrayLike, mu: ArrayLike, a: ArrayLike) -> NDArray[np.float64]:
        z = super().predict(k, mu, a)
        if z.size == 2 * (1 + OPTIONS.plants * OPTIONS.estimates):
            z[4:6] = -800.0
        return z


def test_cases_are_plants_times_estimates_from_the_closed_loop_draw() -> None:
    cases = adaptive_cases(3, 2, 7, N)
    assert len(cases) == 6 and adaptive_cases(3, 2, 7, N) is cases
    assert [c.name for c in cases[:3]] == ["plant-0-estimate-0", "plant-0-estimate-1",
                                           "plant-1-estimate-0"]
    # The closed-loop task's plants: sample_paper_family(2 plants, seed), paired.
    draw = sample_paper_family(6, 7, age_grid(1.0, N))
    np.testing.assert_array_equal(cases[2].plant.k[1], draw.k[3])
    np.testing.assert_array_equal(cases[2].plant.mu[0], draw.mu[2])
    assert cases[2].plant is cases[3].plant
    # Mismatched: each case's estimates are other draws, different from case to case.
    assert not np.allclose(cases[0].k_hat0, cases[0].plant.k)
    assert not np.allclose(cases[0].mu_hat0, cases[1].mu_hat0)
    for case in cases:
        assert case.equilibrium.u_star == pytest.approx(0.5 * min(case.plant.zeta()),
                                                        rel=1e-9)
    other = adaptive_cases(3, 2, 8, N)
    assert not np.allclose(other[0].k_hat0, cases[0].k_hat0)


def test_one_predict_call_per_step_covers_every_case() -> None:
    cases = adaptive_cases(3, 2, 7, N)
    fn = Exact()
    simulate_adaptive_cases(cases, fn.predict, 0.1)  # 5 steps, 6 calls
    assert fn.rows == [2 * len(cases)] * 6


def test_the_trigger_asks_only_the_rows_that_moved_and_every_row_where_recorded() -> None:
    cases = adaptive_cases(3, 2, 7, N)
    every, held = Exact(), Exact()
    recorded = [np.array([0, 50, 100])] * len(cases)
    full = simulate_adaptive_cases(cases, every.predict, HORIZON, record_steps=recorded)
    runs = simulate_adaptive_cases(cases, held.predict, HORIZON, record_steps=recorded,
                                   query_tolerance=1e-3)
    rows = 2 * len(cases)
    assert every.rows == [rows] * 101
    # Step 0 and the recorded steps ask every row; the others only the rows that moved.
    asked = np.array(held.rows)
    assert asked[0] == rows and (asked <= rows).all() and sum(asked) < 0.9 * sum(every.rows)
    assert (asked == rows).sum() >= 3
    for run, ref in zip(runs, full, strict=True):
        # The answers kept are fresh ones, asked at the recorded estimates themselves.
        k = run.recorded_k.reshape(-1, N)
        exact = lotka_sharpe(k, run.recorded_mu.reshape(-1, N), age_grid(1.0, N))
        np.testing.assert_allclose(run.recorded_zeta_hat.reshape(-1), exact, rtol=0,
                                   atol=1e-13)
        # The held ζ̂ lags by about the operator's Lipschitz constant times the tolerance.
        lag = np.abs(run.trajectory.zeta_hat - ref.trajectory.zeta_hat)
        assert 0 < lag.max() <= 1e-2


def test_a_query_tolerance_must_be_finite_and_non_negative() -> None:
    cases = adaptive_cases(3, 2, 7, N)
    for bad in (-1e-5, float("nan")):
        with pytest.raises(InputError, match="query_tolerance") as caught:
            simulate_adaptive_cases(cases, None, 0.1, query_tolerance=bad)
        assert caught.value.argument == "query_tolerance"
    with pytest.raises(ValidationError, match="query_tolerance"):
        AdaptiveOptions(query_tolerance=-1.0)


def test_exact_zeta_under_another_name_matches_the_exact_loop(exact_metrics) -> None:
    m = exact_metrics
    assert m["online_error_max"].per_case.count == 3  # one value per plant (version 7)
    assert np.max(m["online_error_max"].per_case.values()) <= 1e-12
    assert np.max(m["online_error_mean"].per_case.values()) <= 1e-12
    for name in ("final_u_error", "final_eta"):
        np.testing.assert_allclose(m[name].per_case.values(),
                                   m[f"exact_{name}"].per_case.values(), rtol=0, atol=1e-9)
        assert np.isfinite(m[name].per_case.values()).all()


def test_exact_zeta_matches_the_exact_loop_when_the_trigger_holds_answers(task_context) -> None:
    # A tolerance that holds ζ̂ over many steps: both loops must ask at the same steps.
    held = OPTIONS.model_copy(update={"query_tolerance": 1e-3})
    m = _cases(AdaptiveTask(held).run(Exact(), task_context, 0))
    for name in ("final_u_error", "final_eta"):
        np.testing.assert_allclose(m[name].per_case.values(),
                                   m[f"exact_{name}"].per_case.values(), rtol=0, atol=1e-9)
    every = _cases(AdaptiveTask(OPTIONS.model_copy(update={"query_tolerance": 0.0})).run(
        Exact(), task_context, 0))
    assert not np.allclose(m["final_eta"].per_case.values(),
                           every["final_eta"].per_case.values(), rtol=1e-6, atol=0)


def test_a_shifted_operator_has_its_shift_as_online_error(task_context, exact_metrics) -> None:
    m = _cases(AdaptiveTask(OPTIONS).run(Exact(shift=1e-3), task_context, 0))
    np.testing.assert_allclose(m["online_error_max"].per_case.values(), 1e-3, rtol=1e-9)
    np.testing.assert_allclose(m["online_error_mean"].per_case.values(), 1e-3, rtol=1e-9)
    assert m["online_error_max"].value == pytest.approx(1e-3, rel=1e-9)
    # The exact loop's finals are the same numbers whatever approximator asked for them.
    np.testing.assert_array_equal(m["exact_final_eta"].per_case.values(),
                                  exact_metrics["exact_final_eta"].per_case.values())
    assert not np.allclose(m["final_eta"].per_case.values(),
                           exact_metrics["final_eta"].per_case.values(), rtol=1e-6, atol=0)


def test_the_exact_runs_are_computed_once_per_case_set(task_context) -> None:
    AdaptiveTask(OPTIONS).run(Exact(), task_context, 0)
    hits = _exact_finals.cache_info().hits
    AdaptiveTask(OPTIONS).run(Exact(), task_context, 0)
    assert _exact_finals.cache_info().hits == hits + 1


def test_the_cases_split_is_primary_ranked_by_wilcoxon_with_per_case_kinds(
        exact_metrics) -> None:
    primary = [s for s in AdaptiveTask.metrics if s.primary]
    assert [(s.name, s.split, s.rank_test) for s in primary] == [
        ("online_error_max", "cases", "wilcoxon")]
    kinds = {name: m.per_case.kind for name, m in exact_metrics.items()
             if m.per_case is not None}
    assert kinds == {"online_error_max": "median", "online_error_mean": "median",
                     "final_u_error": "median", "final_eta": "median",
                     "exact_final_u_error": "median", "exact_final_eta": "median",
                     "min_u": "mean", "passed": "share", "saturated_share": "mean",
                     "exact_saturated_share": "mean"}
    m = exact_metrics
    assert m["min_u"].value == pytest.approx(np.mean(m["min_u"].per_case.values()))
    assert m["final_eta"].value == pytest.approx(np.median(m["final_eta"].per_case.values()))
    assert m["seconds_per_step"].value > 0
    assert m["online_error_worst"].value == np.max(m["online_error_max"].per_case.values())
    assert AdaptiveTask.version == "7"


def test_a_case_that_stops_is_not_measured_and_fails(task_context) -> None:
    lenient = OPTIONS.model_copy(update={"tol": 10.0})  # every completed case passes
    m = _cases(AdaptiveTask(lenient).run(Poisoned(), task_context, 0))
    # One value per plant (task version 7): case 1 is plant 0's second estimate, so
    # plant 0's values are its first case's alone, its pass share 1/2.
    final = m["final_u_error"].per_case.values()
    assert final.size == 3 and np.isfinite(final).all()
    assert m["passed"].per_case.values().tolist() == [0.5, 1.0, 1.0]
    assert m["passed"].value == pytest.approx(5 / 6)
    assert m["final_u_error"].value == pytest.approx(np.median(final))
    # Its online error is measured at the steps it reached (step 0: ζ̂ = -800): the
    # plant's median over its two cases is at least half of it.
    assert m["online_error_max"].per_case.values()[0] > 50
