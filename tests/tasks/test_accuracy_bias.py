"""The accuracy task's paper-terms scores: the share within 1e-3, the bias and the MAE ratio."""

from __future__ import annotations

from typing import ClassVar

import numpy as np
import pytest
from numpy.typing import ArrayLike
from runnerkit import SPLITS, Exact, FloatArray, Offset, Split, context

from lsbench.approximator import Approximator
from lsbench.components import Metric
from lsbench.control.scenarios import BUILTIN_SCENARIO_MAP
from lsbench.operators import lotka_sharpe
from lsbench.report.leaderboard import task_board
from lsbench.suites import Suite
from lsbench.tasks import TaskContext
from lsbench.tasks.accuracy import AccuracyOptions, AccuracyTask

TEST = SPLITS["test"]
# The far split: the test split's profiles with the hazard raised by SHIFT (ζ drops by
# SHIFT); the Marked approximator tells the two apart by the hazard's mean.
SHIFT = 1.0
MARK = float(TEST.mu.mean(axis=1).max()) + SHIFT / 2
C = 3e-4


def _far() -> Split:
    mu = TEST.mu + SHIFT
    return Split(TEST.a, TEST.k, mu, lotka_sharpe(TEST.k, mu, TEST.a), "far")


class Marked(Approximator):
    """Exact ζ + C on the test split's cases and + 2 C on the far split's: twice as wrong."""

    name: ClassVar[str] = "marked"

    def predict(self, k: ArrayLike, mu: ArrayLike, a: ArrayLike) -> FloatArray:
        mu_ = np.asarray(mu)
        return lotka_sharpe(k, mu_, a) + C * (1.0 + (mu_.mean(axis=1) > MARK))


def _context(approximator: str = "exact") -> TaskContext:
    suite = Suite.model_validate({
        "name": "t", "reference": approximator,
        "dataset": {"n": 41, "splits": {"train": {}, "val": {}, "test": {}, "far": {}}},
        "approximators": [{"name": approximator}],
        "tasks": [{"name": "accuracy", "splits": ["far", "test"]}]})
    return TaskContext(suite=suite, task=suite.tasks[0], approximator=suite.approximators[0],
                       splits={**SPLITS, "far": _far()}, scenarios=BUILTIN_SCENARIO_MAP)


def _by_column(approximator: Approximator, ctx: TaskContext) -> dict[str, Metric]:
    return {m.column: m for m in AccuracyTask(AccuracyOptions()).run(approximator, ctx, 0)}


@pytest.mark.parametrize("offset", [5e-4, -5e-4])
def test_an_offset_within_the_band_is_all_within_with_its_signed_bias(offset: float) -> None:
    metrics = {m.name: m for m in AccuracyTask(AccuracyOptions()).run(
        Offset(offset=offset), context("offset"), seed=0)}
    within, bias = metrics["frac_within_1e-3"], metrics["bias"]
    assert within.value == 1.0 and within.better == "higher" and within.split == "test"
    # e = ζ̂ − ζ: an estimate above the label has a positive bias.
    assert bias.value == pytest.approx(offset, rel=1e-9) and bias.better == "none"
    assert bias.value == metrics["mean_error"].value
    assert within.per_case is not None and within.per_case.kind == "share"
    np.testing.assert_array_equal(within.per_case.values(), np.ones(TEST.zeta.size))
    assert bias.per_case is not None and bias.per_case.kind == "mean"
    np.testing.assert_allclose(bias.per_case.values(), offset, rtol=1e-9)


def test_an_offset_outside_the_band_is_never_within() -> None:
    metrics = {m.name: m for m in AccuracyTask(AccuracyOptions()).run(
        Offset(offset=2e-3), context("offset"), seed=0)}
    assert metrics["frac_within_1e-3"].value == 0.0
    assert metrics["bias"].value == pytest.approx(2e-3, rel=1e-9)


def test_the_share_counts_cases_one_by_one_with_the_bound_included() -> None:
    zeta = np.linspace(0.5, 2.0, 5)
    errors = np.array([0.0, -1e-3, 9e-4, 1.1e-3, -0.5])
    metrics = {m.name: m for m in AccuracyTask(AccuracyOptions()).split_metrics(
        "test", zeta + errors, zeta, np.zeros_like(zeta))}
    # 1e-3 itself rounds either way once added to ζ: only the clear cases are asserted.
    per_case = metrics["frac_within_1e-3"].per_case
    assert per_case is not None
    values = per_case.values()
    np.testing.assert_array_equal(values[[0, 2, 3, 4]], [1.0, 1.0, 0.0, 0.0])
    assert metrics["bias"].value == pytest.approx(errors.mean(), abs=1e-15)


def test_a_split_twice_as_wrong_has_an_mae_ratio_of_two() -> None:
    metrics = _by_column(Marked(), _context("marked"))
    ratio = metrics["far/mae_ratio"]
    assert ratio.value == pytest.approx(2.0, rel=1e-6)
    assert "test/mae_ratio" not in metrics
    # Every split has MAE with its per-case |e|, bias and the share, not max |e| alone.
    for split in ("test", "far"):
        for name, kind in (("mae", "abs_error"), ("bias", "mean"),
                           ("frac_within_1e-3", "share")):
            per_case = metrics[f"{split}/{name}"].per_case
            assert per_case is not None and per_case.kind == kind, (split, name)
    assert metrics["far/bias"].value == pytest.approx(2 * C, rel=1e-6)
    # Its tolerance's scale: (max_far + ratio max_test) / MAE_test = (2C + 2C) / C.
    scale = metrics["far/mae_ratio_scale"]
    assert scale.value == pytest.approx(4.0, rel=1e-6)


def test_no_ratio_of_label_grade_errors() -> None:
    metrics = _by_column(Exact(), _context())
    assert not any(column.endswith("mae_ratio") for column in metrics)
    assert metrics["far/frac_within_1e-3"].value == 1.0


def test_the_board_shows_mae_bias_share_and_ratio_of_every_split() -> None:
    columns = {c: "lower" for c in ("test/max_abs", "far/max_abs", "test/mae", "far/mae",
                                     "test/bias", "far/bias", "test/frac_within_1e-3",
                                     "far/frac_within_1e-3", "far/mae_ratio")}
    board = task_board(AccuracyTask.metrics, columns)
    shown = {c.metric for c in board.columns}
    assert set(columns) <= shown
    headline = sorted((s.headline, s.column()) for s in AccuracyTask.metrics
                      if s.headline is not None)
    assert headline == [(10, "test/max_abs"), (11, "test/mae"),
                        (12, "test/frac_within_1e-3"), (13, "test/bias")]
    assert AccuracyTask.version == "4"
