"""The closed loop's δ figure (offset per plant against δ and |e1 − e2|, with μ_c) and the
note saying which error measure predicts the offset."""

from __future__ import annotations

from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from lsbench.render import md_escape
from lsbench.report import plots
from lsbench.report.captions import delta_findings
from lsbench.report.leaderboard import board_rows
from lsbench.report.publish import publish_suite
from lsbench.storage.provenance import environment
from lsbench.storage.records import CellInfo, Metric, MetricRecord, Provenance

PROVENANCE = Provenance(environment=environment(), options={}, wall_time_s=0.1,
                        timestamp=datetime(2026, 1, 1, tzinfo=UTC))


def cell(name: str) -> CellInfo:
    return CellInfo(suite="paper", task="closed-loop", task_version="3", approximator=name,
                    approximator_version="1", approximator_kind="learned",
                    options_hash="o", dataset_hash="d", seed=0, reference=name == "exact")


def metric(name: str, metric_name: str, value: float,
           series: dict[str, tuple[float, ...]] | None = None) -> MetricRecord:
    return MetricRecord(cell=cell(name), provenance=PROVENANCE,
                        metric=Metric(name=metric_name, value=value, split="delta",
                                      better="none", series=series))


def delta_records(rho_delta: tuple[float, float, float] = (0.3, 0.05, 0.5),
                  rho_ediff: tuple[float, float, float] = (0.85, 0.7, 0.93)
                  ) -> list[MetricRecord]:
    rng = np.random.default_rng(0)
    out = []
    for name, scale in (("fno", 1e-3), ("deeponet", 3e-3)):
        e1, e2 = rng.normal(0, scale, 21), rng.normal(0, scale, 21)
        delta, ediff = np.abs(e1) + np.abs(e2), np.abs(e1 - e2)
        offset = 2.3 * ediff
        series = {"delta": tuple(delta), "e_diff": tuple(ediff), "offset": tuple(offset),
                  "predicted": tuple(offset)}
        out += [metric(name, "delta_effect", 21.0, series),
                metric(name, "slope_delta", 1.2), metric(name, "slope_ediff", 2.3),
                metric(name, "mu_c_looseness", 910.0)]
        for m, (rho, lo, hi) in (("delta", rho_delta), ("ediff", rho_ediff)):
            out += [metric(name, f"spearman_{m}", rho), metric(name, f"spearman_{m}_lo", lo),
                    metric(name, f"spearman_{m}_hi", hi)]
    grid = tuple(np.geomspace(1e-5, 1e-2, 8))
    curve = {"delta": grid, "mu_c": tuple(2000.0 * g for g in grid),
             "offset": tuple(2.3 * g for g in grid)}
    out += [metric("exact", "mu_c_curve", 8.0, curve),
            metric("exact", "delta_effect", 21.0, {"delta": (0.0,), "e_diff": (0.0,),
                                                   "offset": (0.0,), "predicted": (0.0,)})]
    return out


def test_the_delta_figure_is_drawn_from_the_delta_split(tmp_path: Path) -> None:
    path = tmp_path / "delta_effect.png"
    assert plots.delta_figure(delta_records(), path)
    assert path.read_bytes().startswith(b"\x89PNG")


def test_no_delta_figure_without_per_plant_points(tmp_path: Path) -> None:
    records = [r for r in delta_records() if r.metric.name != "delta_effect"]
    assert not plots.delta_figure(records, tmp_path / "d.png")
    # The reference alone (δ = 0 on every plant) has nothing a log axis can show.
    reference = [r for r in delta_records() if r.cell.reference]
    assert not plots.delta_figure(reference, tmp_path / "d.png")
    assert not (tmp_path / "d.png").exists()


def test_the_notes_say_which_error_measure_predicts_the_offset() -> None:
    rows = board_rows(delta_records(), {})
    found = {line.split(":")[0]: line for line in delta_findings(rows)}
    fno = found["Closed loop, fno"]
    assert "with δ = |e1| + |e2|: ρ = 0.30 [0.05, 0.50]" in fno
    assert "with |e1 − e2|: ρ = 0.85 [0.70, 0.93]" in fno
    assert "|e1 − e2| predicts the offset better" in fno
    assert "2.3 on |e1 − e2|" in fno and "910×" in fno
    overlapping = board_rows(delta_records(rho_delta=(0.6, 0.4, 0.8)), {})
    assert all("not separated" in line for line in delta_findings(overlapping))


def test_publish_writes_the_delta_figure_and_the_finding(tmp_path: Path) -> None:
    folder = tmp_path / "paper"
    written = publish_suite(delta_records(), "paper", folder, {})
    assert folder / "delta_effect.png" in written
    readme = (folder / "README.md").read_text()
    assert "![Closed loop: offset per plant" in readme
    assert md_escape("|e1 − e2| predicts the offset better") in readme
    assert 'src="delta_effect.png"' in (folder / "index.html").read_text()


def test_the_notes_say_how_loose_mu_c_is_at_1e_3() -> None:
    from storeutil import metric_record

    from lsbench.components import Metric
    from lsbench.report.captions import mu_c_findings

    series = {"delta": (1e-4, 1e-3, 1e-2), "mu_c": (0.2, 2.0, 20.0),
              "offset": (2e-4, 2e-3, 2e-2)}
    record = metric_record(Metric(name="mu_c_curve", value=3.0, split="delta",
                                  better="none", series=series),
                           approximator="newton", reference=True)
    (sentence,) = mu_c_findings([record])
    assert "μ_c(δ) = 2" in sentence and "1000×" in sentence
    assert mu_c_findings([record], at=1.0) == []  # outside the curve: nothing said
