"""The data-efficiency board: MAE against N_train, with intervals and a log–log slope."""

from __future__ import annotations

from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from lsbench.components import Metric, PerCase
from lsbench.report.efficiency import (
    efficiency_figure,
    efficiency_fits,
    efficiency_points,
    efficiency_table,
)
from lsbench.storage.provenance import environment
from lsbench.storage.records import CellInfo, MetricRecord, Provenance


def _record(name: str, size: int | None, errors: np.ndarray,
            kind: str = "learned") -> MetricRecord:
    label = f"{name}-n{size}" if size else name
    cell = CellInfo(suite="data-efficiency", task="accuracy", task_version="4",
                    approximator=name, approximator_version="1", approximator_kind=kind,
                    options_hash=label, dataset_hash="d", seed=0, reference=False,
                    label=label)
    inputs = {"fit": {}, "max_cases": None, **({"train_size": size} if size else {})}
    provenance = Provenance(environment=environment(), options={}, wall_time_s=0.1,
                            timestamp=datetime(2026, 1, 1, tzinfo=UTC), key_inputs=inputs)
    metric = Metric(name="mae", value=float(errors.mean()), unit="1/time", split="test",
                    per_case=PerCase.encode("abs_error", errors))
    return MetricRecord(cell=cell, provenance=provenance, metric=metric)


def _records(rate: float) -> list[MetricRecord]:
    rng = np.random.default_rng(0)
    out = [_record("newton", None, np.zeros(50), kind="numeric")]
    for size in (250, 500, 1000, 2000, 4000):
        scale = 1e-2 * (size / 250) ** rate
        out.append(_record("fno", size, scale * (0.5 + rng.random(200))))
    return out


def test_slope_recovers_a_known_rate() -> None:
    points = efficiency_points(_records(-0.5))
    assert [p.train_size for p in points] == [250, 500, 1000, 2000, 4000]
    assert all(p.lo <= p.mae <= p.hi for p in points)
    (fit,) = efficiency_fits(points)
    assert fit.slope == pytest.approx(-0.5, abs=0.05)
    assert fit.lo < -0.5 < fit.hi
    # A rate of -1 is told apart from -1/2: the intervals do not overlap.
    (steeper,) = efficiency_fits(efficiency_points(_records(-1.0)))
    assert steeper.hi < fit.lo


def test_table_and_figure(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from matplotlib.figure import Figure
    from PIL import Image

    records = _records(-0.5)
    points = efficiency_points(records)
    table = efficiency_table(points)
    assert "N = 4,000" in table and "| fno |" in table and "-0.5" in table
    saved: list[Figure] = []
    savefig = Figure.savefig

    def keep(figure: Figure, *args: Any, **kwargs: Any) -> None:
        saved.append(figure)
        savefig(figure, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", keep)
    path = efficiency_figure(records, tmp_path / "efficiency.png")
    assert path is not None
    with Image.open(path) as image:
        assert image.format == "PNG"
    # What is drawn: each point's MAE at its N_train, on log–log axes, with the slope.
    (figure,) = saved
    (ax,) = figure.axes
    (line,) = [line for line in ax.get_lines() if line.get_marker() == "o"]  # not the caps
    np.testing.assert_array_equal(np.asarray(line.get_xdata(), dtype=np.float64),
                                  [p.train_size for p in points])
    np.testing.assert_allclose(np.asarray(line.get_ydata(), dtype=np.float64),
                               [p.mae for p in points], rtol=1e-12)
    assert (ax.get_xscale(), ax.get_yscale()) == ("log", "log")
    (fit,) = efficiency_fits(points)
    legend = ax.get_legend()
    assert legend is not None
    assert [t.get_text() for t in legend.get_texts()] == [f"fno (slope {fit.slope:.2f})"]


def test_numeric_rows_and_unsized_cells_are_not_points(tmp_path: Path) -> None:
    records = [_record("newton", None, np.zeros(5), kind="numeric"),
               _record("fno", None, np.ones(5))]
    assert efficiency_points(records) == []
    assert efficiency_figure(records, tmp_path / "x.png") is None


def test_one_training_size_alone_is_no_curve(tmp_path: Path) -> None:
    # A row trained on a subset (the paper's protocol: 800 of 1,000) beside a sweep.
    records = [*_records(-0.5), _record("neuralop-fno", 800, np.ones(50))]
    assert {p.approximator for p in efficiency_points(records)} == {"fno"}
    assert efficiency_figure(records[-1:], tmp_path / "x.png") is None


def test_publish_draws_the_efficiency_figure_and_states_the_slope(tmp_path: Path) -> None:
    from lsbench.report.publish import publish_suite

    written = publish_suite(_records(-0.5), "data-efficiency", tmp_path, {})
    assert tmp_path / "data_efficiency.png" in written
    readme = (tmp_path / "README.md").read_text()
    assert "Data efficiency, fno: test MAE ∝ N\\_train^s with s = -0.5" in readme \
        or "Data efficiency, fno: test MAE ∝ N_train^s with s = -0.5" in readme
