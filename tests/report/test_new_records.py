"""Boards and figures on records of the new task versions (no pass_rate, no max_quotient)
and on old ones: nothing crashes, and the headline shows recomputed intervals."""

from __future__ import annotations

from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from lsbench.components import MetricSpec
from lsbench.report import plots
from lsbench.report.leaderboard import board_rows, headline_rows
from lsbench.report.publish import FIGURES, publish_suite
from lsbench.storage.provenance import environment
from lsbench.storage.records import CellInfo, Metric, MetricRecord, PerCase, Provenance

PROVENANCE = Provenance(environment=environment(), options={}, wall_time_s=0.1,
                        timestamp=datetime(2026, 1, 1, tzinfo=UTC))
DECLARED = {
    "closed-loop": (
        MetricSpec("offset", "offset", unit="1/time", primary=True, split="",
                   rank_test="wilcoxon", headline=30),
        MetricSpec("agreement", "agreement", better="higher", split="", style="fraction",
                   headline=31),
    ),
    "lipschitz": (
        MetricSpec("sensitivity_ratio", "q̂/q", better="none", primary=True,
                   split="in-distribution", rank_test="wilcoxon",
                   rank_on="log_sensitivity_error", headline=20),
        MetricSpec("log_sensitivity_error", "|log(q̂/q)|", split="in-distribution"),
    ),
}


def cell(name: str, task: str) -> CellInfo:
    return CellInfo(suite="s", task=task, task_version="3", approximator=name,
                    approximator_version="1", approximator_kind="numeric",
                    options_hash="o", dataset_hash="d", seed=0, reference=name == "exact")


def metric(name: str, task: str, metric_name: str, kind: str, values: np.ndarray,
           split: str | None = None, better: str = "lower") -> MetricRecord:
    return MetricRecord(cell=cell(name, task), provenance=PROVENANCE,
                        metric=Metric(name=metric_name, value=0.0, split=split, better=better,
                                      per_case=PerCase.encode(kind, values)))


def new_records() -> list[MetricRecord]:
    rng = np.random.default_rng(0)
    out = []
    for name, scale in (("exact", 0.0), ("fno", 1e-3), ("mlp", 5e-3)):
        out += [metric(name, "closed-loop", "offset", "median", scale * rng.uniform(size=21)),
                metric(name, "closed-loop", "agreement", "share",
                       np.clip(1 - 50 * scale * rng.uniform(size=21), 0, 1), better="higher")]
        ratio = 1 + scale * 100 * rng.normal(size=50)
        out += [metric(name, "lipschitz", "sensitivity_ratio", "median", ratio,
                       "in-distribution", "none"),
                metric(name, "lipschitz", "log_sensitivity_error", "median",
                       np.abs(np.log(np.abs(ratio))), "in-distribution")]
    return out


def test_the_headline_shows_the_intervals_of_recomputed_columns() -> None:
    records = new_records()
    rows = board_rows(records, DECLARED)
    entries = {e.approximator: e for e in headline_rows(rows, "s", DECLARED)}
    fno = entries["fno"]
    for title in ("offset", "agreement", "q̂/q"):
        lo, hi = fno.intervals[title]
        assert lo <= fno.values[title] <= hi and lo < hi


def test_every_figure_survives_new_records_and_draws_what_they_hold(tmp_path: Path) -> None:
    records = new_records()
    for name, (_, draw) in sorted(FIGURES.items()):
        # New records hold no pass_rate, max_quotient, latency or trajectories: a figure
        # that needs them draws nothing, and none raises; the Lipschitz figure draws the
        # per-pair sensitivity ratios they hold.
        drawn = draw(records, tmp_path / name, DECLARED)
        assert drawn == (name in ("rank_groups.png", "lipschitz_quotients.png")), name
    written = publish_suite(records, "s", tmp_path / "s", DECLARED)
    assert tmp_path / "s" / "rank_groups.png" in written


def test_old_records_still_render_their_figures(tmp_path: Path) -> None:
    series = {"t": (0.0, 1.0), "x1": (1.0, 2.0), "x2": (2.0, 1.0), "u": (0.5, 0.6)}
    quotients = {"quotient": (0.1, 0.5, 0.9), "exact": (0.1, 0.4, 0.8)}
    old = [MetricRecord(cell=cell("fno", "closed-loop"), provenance=PROVENANCE,
                        metric=Metric(name="trajectory", value=1.0, split="plant_0",
                                      better="none", series=series)),
           MetricRecord(cell=cell("fno", "lipschitz"), provenance=PROVENANCE,
                        metric=Metric(name="quotients", value=0.5, split="random",
                                      series=quotients)),
           MetricRecord(cell=cell("fno", "closed-loop"), provenance=PROVENANCE,
                        metric=Metric(name="pass_rate", value=0.8, better="higher"))]
    assert plots.trajectory_figure(old, tmp_path / "t.png")
    assert plots.lipschitz_figure(old, tmp_path / "l.png")
    # Old closed-loop records under the new declarations: rows, no crash, no ranks.
    rows = board_rows(old, DECLARED)
    assert [r.rank for r in rows if r.task == "closed-loop"] == [None]
    publish_suite(old, "s", tmp_path / "s", DECLARED)
    assert (tmp_path / "s" / "closed_loop_trajectories.png").exists()
