"""The accuracy task: closed forms, the ECDF, and the checks on predict's output."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from runnerkit import (
    SPLITS,
    Exact,
    Float32,
    FloatArray,
    NaNs,
    Offset,
    Scalar,
    context,
    suite,
)

from lsbench.approximator import Approximator
from lsbench.control.scenarios import BUILTIN_SCENARIO_MAP
from lsbench.errors import PluginError
from lsbench.tasks import TaskContext, checked_predict
from lsbench.tasks.accuracy import AccuracyOptions, AccuracyTask, ecdf_grid, solved_fraction

# -- the accuracy task: closed forms -----------------------------------------------------


def test_constant_offset_gives_every_error_metric_exactly() -> None:
    c = 3e-5
    metrics = {m.name: m for m in AccuracyTask(AccuracyOptions()).run(
        Offset(offset=c), context("offset"), seed=0)}
    zeta = SPLITS["test"].zeta
    for name in ("mae", "rmse", "max_abs", "p95_abs", "mean_error"):
        assert metrics[name].value == pytest.approx(c, rel=1e-9), name
    assert metrics["max_rel_error"].value == pytest.approx(c / np.abs(zeta).min(), rel=1e-9)
    assert metrics["mean_rel_error"].value == pytest.approx(np.mean(c / np.abs(zeta)), rel=1e-9)
    assert metrics["n_cases"].value == zeta.size
    series = metrics["ecdf_abs_error"].series
    assert series is not None
    eps, fraction = np.array(series["eps"]), np.array(series["fraction"])
    # A constant error c: nothing solved below c (with rounding), everything above it.
    assert (fraction[eps < c * 0.99] == 0).all() and (fraction[eps > c * 1.01] == 1).all()
    assert metrics["ecdf_abs_error"].value == pytest.approx(fraction.mean())
    assert all(m.split == "test" for m in metrics.values())


def test_exact_estimates_have_zero_error_and_rounding_residual() -> None:
    metrics = {m.name: m.value for m in AccuracyTask(AccuracyOptions()).run(
        Exact(), context(), seed=0)}
    assert metrics["max_abs"] == 0.0
    assert metrics["ecdf_abs_error"] == 1.0
    assert metrics["max_residual"] < 1e-12


def test_residual_is_label_free_and_grows_with_the_error() -> None:
    small = {m.name: m.value for m in AccuracyTask(AccuracyOptions()).run(
        Offset(offset=1e-6), context("offset"), seed=0)}
    large = {m.name: m.value for m in AccuracyTask(AccuracyOptions()).run(
        Offset(offset=1e-3), context("offset"), seed=0)}
    assert 0 < small["mean_residual"] < large["mean_residual"]
    # F is smooth and decreasing: |F(ζ+c) - 1| ≈ c |F'(ζ)|, linear in small c.
    assert large["mean_residual"] / small["mean_residual"] == pytest.approx(1000, rel=0.01)


def test_ecdf_grid_and_fraction() -> None:
    eps = ecdf_grid(1e-12, 1e-1, 4)
    assert eps.size == 45 and eps[0] == pytest.approx(1e-12) and eps[-1] == pytest.approx(0.1)
    np.testing.assert_allclose(np.diff(np.log10(eps)), 0.25)
    errors = np.array([0.0, 1e-9, 1e-3, 1e-3, 0.5])
    np.testing.assert_array_equal(solved_fraction(errors, np.array([1e-12, 1e-9, 1e-3, 1.0])),
                                  [0.2, 0.4, 0.8, 1.0])


@settings(max_examples=50, deadline=None)
@given(errors=arrays(np.float64, st.integers(1, 40),
                     elements=st.floats(-1.0, 1.0, allow_subnormal=False)))
def test_error_metrics_are_ordered_and_the_ecdf_is_monotone(errors: FloatArray) -> None:
    zeta = np.linspace(0.5, 2.0, errors.size)
    metrics = {m.name: m for m in AccuracyTask(AccuracyOptions()).split_metrics(
        "test", zeta + errors, zeta, np.zeros_like(zeta))}
    abs_e = np.abs((zeta + errors) - zeta)
    value = {name: m.value for name, m in metrics.items()}
    assert value["mae"] <= value["rmse"] * (1 + 1e-12) + 1e-300
    assert value["rmse"] <= value["max_abs"] * (1 + 1e-12) + 1e-300
    assert value["p95_abs"] <= value["max_abs"]
    assert value["max_abs"] == abs_e.max()
    series = metrics["ecdf_abs_error"].series
    assert series is not None
    fraction = np.array(series["fraction"])
    assert (np.diff(fraction) >= 0).all() and fraction[0] >= 0 and fraction[-1] <= 1
    assert fraction[-1] == np.mean(abs_e <= series["eps"][-1])


def test_max_cases_caps_evaluated_cases() -> None:
    s = suite(approximators=[{"name": "exact", "max_cases": 5}])
    ctx = TaskContext(suite=s, task=s.tasks[0], approximator=s.approximators[0], splits=SPLITS,
                      scenarios=BUILTIN_SCENARIO_MAP)
    metrics = {m.name: m.value for m in AccuracyTask(AccuracyOptions()).run(Exact(), ctx, 0)}
    assert metrics["n_cases"] == 5


@pytest.mark.parametrize(("cls", "message"), [
    (NaNs, "non-finite"), (Float32, "dtype float32"), (Scalar, r"shape \(3, 1\)")])
def test_checked_predict_refuses_bad_outputs(cls: type[Approximator], message: str) -> None:
    split = SPLITS["test"]
    with pytest.raises(PluginError, match=message):
        checked_predict(cls(), split.k[:3], split.mu[:3], split.a)
