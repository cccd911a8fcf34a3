"""The adaptive task's one batch: Figure 6 and the cases share one predict call per step,
agree with the loops run apart, the compiled trigger asks what numpy's asks, and the
exact loop's finals are kept in the data cache."""

from __future__ import annotations

from pathlib import Path
from typing import ClassVar

import numpy as np
import pytest
from numpy.typing import ArrayLike, NDArray

from lsbench.approximator import Approximator
from lsbench.components import Metric
from lsbench.control import DEFAULT_X1STAR0, default_plant, figure5_ic, simulate_adaptive
from lsbench.control.adaptive import (
    AdaptiveLoopConfig,
    _simulate,
    _Starts,
    adaptive_cases,
    simulate_adaptive_cases,
)
from lsbench.control.pde import compiled_kernels
from lsbench.control.scenarios import figure6_estimates
from lsbench.errors import InputError
from lsbench.grid import age_grid
from lsbench.operators import lotka_sharpe
from lsbench.tasks import TaskContext
from lsbench.tasks import adaptive as task_module
from lsbench.tasks.adaptive import AdaptiveOptions, AdaptiveTask, _exact_finals, _sample_steps

N, HORIZON = 51, 2.0  # 100 steps of dt = 0.02
OPTIONS = AdaptiveOptions(n=N, horizon=HORIZON, plants=3, estimates=2, online_samples=10,
                          query_tolerance=1e-3)
STEPS = 100


class Counting(Approximator):
    """The exact operator, a little off (so the trigger's holds show), counting calls."""

    name: ClassVar[str] = "counting"

    def __init__(self, shift: float = 1e-4) -> None:
        super().__init__()
        self.shift = shift
        self.rows: list[int] = []

    def predict(self, k: ArrayLike, mu: ArrayLike, a: ArrayLike) -> NDArray[np.float64]:
        self.rows.append(np.shape(k)[0])
        return lotka_sharpe(k, mu, a) + self.shift


@pytest.fixture(autouse=True)
def _own_data_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("LSBENCH_DATA", str(tmp_path / "data"))
    _exact_finals.cache_clear()


def _by_name(metrics: list[Metric], split: str) -> dict[str, Metric]:
    return {m.name: m for m in metrics if m.split == split}


def test_figure6_and_every_case_share_one_predict_call_per_step(
        task_context: TaskContext) -> None:
    fn = Counting()
    AdaptiveTask(OPTIONS).run(fn, task_context, 0)
    cases = OPTIONS.plants * OPTIONS.estimates
    # One call per step, and Figure 6's two rows in each (it is asked every step).
    assert len(fn.rows) == STEPS + 1
    assert all(2 <= rows <= 2 * (1 + cases) for rows in fn.rows)
    assert fn.rows[0] == 2 * (1 + cases)
    assert sum(fn.rows) < 0.9 * (STEPS + 1) * 2 * (1 + cases)  # the trigger holds some


def test_the_batch_gives_what_the_loops_run_apart_give(task_context: TaskContext) -> None:
    fn = Counting()
    metrics = AdaptiveTask(OPTIONS).run(fn, task_context, 0)
    grid = age_grid(1.0, N)
    # Figure 6 alone, asked every step (task version 5's loop).
    plant = default_plant(grid)
    eq = plant.steady_state(DEFAULT_X1STAR0)
    k0, mu0 = figure6_estimates(grid)
    alone = simulate_adaptive(plant, eq, figure5_ic(eq, grid), k0, mu0, Counting().predict,
                              HORIZON).trajectory
    fig6 = _by_name(metrics, "figure6")
    np.testing.assert_allclose(fig6["final_u_error"].value, abs(alone.u[-1] - eq.u_star),
                               rtol=1e-9, atol=1e-13)
    np.testing.assert_allclose(fig6["min_u"].value, alone.u.min(), rtol=1e-9, atol=1e-13)
    np.testing.assert_allclose(fig6["final_eta"].value, np.abs(alone.eta[-1]).max(),
                               rtol=1e-9, atol=1e-13)
    # The cases alone, under the trigger, at the same recorded steps.
    cases = adaptive_cases(OPTIONS.plants, OPTIONS.estimates, OPTIONS.case_seed, N)
    sampled = _sample_steps(STEPS, OPTIONS.online_samples)
    runs = simulate_adaptive_cases(cases, Counting().predict, HORIZON,
                                   record_steps=[sampled] * len(cases),
                                   query_tolerance=OPTIONS.query_tolerance)
    got = _by_name(metrics, "cases")
    u_final = [abs(r.trajectory.u[-1] - c.equilibrium.u_star) for c, r in
               zip(cases, runs, strict=True)]
    # One value per plant (task version 7): the median of its estimates' cases.
    per = OPTIONS.estimates

    def plants(values: list[float]) -> list[float]:
        return [float(np.median(values[i:i + per])) for i in range(0, len(values), per)]

    np.testing.assert_allclose(got["final_u_error"].per_case.values(), plants(u_final),
                               rtol=1e-9, atol=1e-13)
    online = task_module.online_errors(runs, grid)
    np.testing.assert_allclose(got["online_error_max"].per_case.values(),
                               plants([e.max() for e in online]), rtol=1e-9, atol=1e-13)


def test_figure6_under_the_trigger_makes_fewer_calls_and_ends_where_it_ends_unheld(
        task_context: TaskContext) -> None:
    every = Counting()
    paper = _by_name(AdaptiveTask(OPTIONS).run(every, task_context, 0), "figure6")
    held = Counting()
    options = OPTIONS.model_copy(update={"figure6_query_tolerance": 1e-3})
    quick = _by_name(AdaptiveTask(options).run(held, task_context, 0), "figure6")
    # Some steps ask no row at all, and Figure 6's rows are not in every call.
    assert len(held.rows) < len(every.rows) == STEPS + 1
    assert sum(held.rows) < sum(every.rows)
    # The held ζ̂ lags by about G_LS's Lipschitz constant times the tolerance; ζ̂(T) is
    # asked afresh at the last step.
    for name in ("final_u_error", "final_eta", "min_u", "final_zeta_error"):
        np.testing.assert_allclose(quick[name].value, paper[name].value, rtol=0, atol=5e-3)
    assert held.rows[-1] == 2 * (1 + OPTIONS.plants * OPTIONS.estimates)


@pytest.mark.skipif(compiled_kernels() is None, reason="the compiled trigger needs numba")
def test_the_compiled_trigger_asks_the_rows_numpy_asks_with_mixed_tolerances() -> None:
    cases = adaptive_cases(3, 2, 7, N)
    tolerance = [0.0, 1e-4, 1e-3, 0.0, 1e-5, 1e-4]
    asked = {}
    for compiled in (True, False):
        fn = Counting()
        _simulate(_Starts([c.plant for c in cases], [c.equilibrium for c in cases],
                          [c.x0 for c in cases], [c.k_hat0 for c in cases],
                          [c.mu_hat0 for c in cases]), fn.predict,
                  AdaptiveLoopConfig(horizon=HORIZON, query_tolerance=tolerance),
                  compiled=compiled)
        asked[compiled] = fn.rows
    assert asked[True] == asked[False]
    # Cases 0 and 3 (tolerance 0) are asked at every step: 4 rows at least.
    assert min(asked[True]) >= 4 and max(asked[True]) == 12


def test_a_query_tolerance_per_case_is_checked_for_its_length_and_values() -> None:
    cases = adaptive_cases(3, 2, 7, N)
    for bad in ([1e-5] * 5, [1e-5, -1.0, 0, 0, 0, 0], [float("inf")] * 6):
        with pytest.raises(InputError, match="query_tolerance") as caught:
            simulate_adaptive_cases(cases, None, 0.1, query_tolerance=bad)
        assert caught.value.argument == "query_tolerance"


def test_the_exact_finals_are_read_back_from_the_data_cache(
        task_context: TaskContext, monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    first = _by_name(AdaptiveTask(OPTIONS).run(Counting(), task_context, 0), "cases")
    kept = list((tmp_path / "data" / "adaptive-exact").glob("*.json"))
    assert len(kept) == 1
    # Another process (an empty in-process cache) reads them instead of running the loop.
    _exact_finals.cache_clear()

    def refuse(*args: object, **kwargs: object) -> object:
        raise AssertionError("the exact loop ran again")

    calls: list[int] = []
    real = task_module.simulate_adaptive_cases

    def only_the_approximator(cases: object, fn: object, *args: object, **kwargs: object
                              ) -> object:
        if fn is None:
            refuse()
        calls.append(1)
        return real(cases, fn, *args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(task_module, "simulate_adaptive_cases", only_the_approximator)
    again = _by_name(AdaptiveTask(OPTIONS).run(Counting(), task_context, 0), "cases")
    assert calls == [1]
    for name in ("exact_final_u_error", "exact_final_eta"):
        np.testing.assert_array_equal(again[name].per_case.values(),
                                      first[name].per_case.values())
    # Other options are another file; an unreadable file is computed again.
    monkeypatch.setattr(task_module, "simulate_adaptive_cases", real)
    other = OPTIONS.model_copy(update={"query_tolerance": 1e-4})
    AdaptiveTask(other).run(Counting(), task_context, 0)
    assert len(list((tmp_path / "data" / "adaptive-exact").glob("*.json"))) == 2
    kept[0].write_text("{not json")
    _exact_finals.cache_clear()
    redone = _by_name(AdaptiveTask(OPTIONS).run(Counting(), task_context, 0), "cases")
    np.testing.assert_array_equal(redone["exact_final_eta"].per_case.values(),
                                  first["exact_final_eta"].per_case.values())
