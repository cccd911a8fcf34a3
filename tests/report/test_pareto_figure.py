"""The Pareto figure names every point in a legend beside the axes (no labels over each
other at the points) and draws its front as a visible line with a legend entry."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from lsbench.plugins import get_registry
from lsbench.report.plots import pareto_figure
from lsbench.storage.records import ResultsFile

ROOT = Path(__file__).resolve().parents[2]


def test_the_pareto_figure_names_its_points_in_a_legend(tmp_path: Path,
                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    import matplotlib.figure

    records = ResultsFile.model_validate_json(
        (ROOT / "leaderboards" / "quick" / "results.json").read_text()).records
    drawn: list[Any] = []
    save = matplotlib.figure.Figure.savefig

    def keep(self: Any, *args: Any, **kwargs: Any) -> None:
        drawn.append(self)
        save(self, *args, **kwargs)

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", keep)
    assert pareto_figure(records, tmp_path / "pareto.png",
                         get_registry().metric_declarations())
    (ax,) = drawn[0].axes
    assert len(ax.texts) == 0  # no name printed at a point
    entries = [t.get_text() for t in ax.get_legend().get_texts()]
    names = {r.cell.row_name for r in records if r.cell.task == "cost"}
    front_label = "Pareto front (reference aside)"
    assert {e.removesuffix(" (|e| = 0)") for e in entries} == names | {front_label}
    (front,) = [line for line in ax.get_lines() if line.get_label() == front_label]
    assert front.get_linewidth() >= 1.0 and (front.get_alpha() or 1.0) == 1.0
    # A line, not one point: the exact reference does not make the front alone.
    assert len(front.get_xdata()) >= 2
    # The legend lies outside the axes, beside them, so it hides no point.
    assert ax.get_legend().get_window_extent().x0 >= ax.get_window_extent().x1
