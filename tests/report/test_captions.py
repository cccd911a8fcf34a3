"""The lines under a task's table: notes, N plants and cases per plant, listed violations."""

from __future__ import annotations

from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from lsbench.components import MetricSpec
from lsbench.render import md_escape, render_md, render_text
from lsbench.report.captions import filled_notes, plants_caption, violation_captions
from lsbench.report.html import render_suite_page
from lsbench.report.leaderboard import board_rows
from lsbench.report.publish import publish_suite
from lsbench.report.tables import board_tables
from lsbench.storage.provenance import environment
from lsbench.storage.records import CellInfo, Metric, MetricRecord, PerCase, Provenance

PROVENANCE = Provenance(environment=environment(), options={}, wall_time_s=0.1,
                        timestamp=datetime(2026, 1, 1, tzinfo=UTC))
TASK = "closed-loop"
DECLARED = (
    MetricSpec("offset", "offset", unit="1/time", primary=True, rank_test="wilcoxon"),
    MetricSpec("plants", "plants", better="none", board=False),
    MetricSpec("cases_per_plant", "cases per plant", better="none", board=False),
    MetricSpec("theorem_violation", "theorem violation", board=False),
    MetricSpec("invariance_violation", "invariance violation", board=False),
)
NOTES = ("μ_c is {delta/mu_c_looseness:.0f}× the measured offset on the default plant.",
         "A sentence about {nowhere/missing:.2f} is left out.")


def cell(name: str) -> CellInfo:
    return CellInfo(suite="s", task=TASK, task_version="3", approximator=name,
                    approximator_version="1", approximator_kind="numeric",
                    options_hash="o", dataset_hash="d", seed=0, reference=name == "exact")


def metric(name: str, metric_name: str, value: float, split: str | None = None,
           per_case: np.ndarray | None = None) -> MetricRecord:
    pc = None if per_case is None else PerCase.encode("median", per_case)
    return MetricRecord(cell=cell(name), provenance=PROVENANCE,
                        metric=Metric(name=metric_name, value=value, split=split,
                                      better="none" if metric_name != "offset" else "lower",
                                      per_case=pc))


def records(plants: float = 21.0) -> list[MetricRecord]:
    rng = np.random.default_rng(0)
    out = []
    for name, scale in (("exact", 0.0), ("fno", 1e-3)):
        out += [metric(name, "offset", 0.0, per_case=scale * rng.uniform(size=21)),
                metric(name, "plants", plants), metric(name, "cases_per_plant", 5.0)]
    out += [metric("exact", "mu_c_looseness", 910.0, split="delta"),
            metric("fno", "mu_c_looseness", 20.0, split="delta"),
            metric("fno", "theorem_violation", 1.0, split="plant-3/ic-1"),
            metric("fno", "theorem_violation", 1.0, split="plant-0/ic-2")]
    return out


def test_the_closed_loop_table_states_its_plants_and_cases_per_plant() -> None:
    rows = board_rows(records(), {TASK: DECLARED})
    assert plants_caption(rows) == "N = 21 plants, up to 5 cases per plant."
    (table,) = board_tables(rows, {TASK: DECLARED})
    assert "N = 21 plants, up to 5 cases per plant." in render_md(table)
    assert "N = 21 plants, up to 5 cases per plant." in render_text(table, width=200)


def test_plants_differing_between_rows_are_shown_as_a_range() -> None:
    rows = board_rows(records()[:3] + records(201.0)[3:6], {TASK: DECLARED})
    assert plants_caption(rows) == "N = 21–201 plants, up to 5 cases per plant."
    assert plants_caption(board_rows(records()[:1], {TASK: DECLARED})) is None


def test_violations_are_listed_by_case_name_per_row_or_none() -> None:
    rows = board_rows(records(), {TASK: DECLARED})
    theorem, invariance = violation_captions(rows, DECLARED)
    assert theorem.endswith("(theorem_violation): fno: plant-0/ic-2, plant-3/ic-1.")
    assert invariance.endswith("(invariance_violation): none.")
    # A task that declares none and has none says nothing.
    assert violation_captions(board_rows(records()[:6], {TASK: ()}), ()) == []


def test_notes_are_filled_from_the_reference_row_and_unfillable_ones_skipped() -> None:
    rows = board_rows(records(), {TASK: DECLARED})
    assert filled_notes(NOTES, rows) == [
        "μ_c is 910× the measured offset on the default plant."]
    without_reference = [r for r in rows if not r.reference]
    assert filled_notes(NOTES, without_reference) == [
        "μ_c is 20× the measured offset on the default plant."]
    assert filled_notes(("{} positional", "{offset:.q}"), rows) == []


def test_notes_reach_the_readme_the_terminal_and_the_web_page(tmp_path: Path) -> None:
    recs = records()
    rows = board_rows(recs, {TASK: DECLARED})
    declarations = {TASK: DECLARED}
    notes = {TASK: NOTES}
    (table,) = board_tables(rows, declarations, notes)
    sentence = "μ_c is 910× the measured offset on the default plant."
    assert sentence in render_text(table, width=300)
    page = render_suite_page("s", recs, rows, [], declarations, notes=notes)
    assert sentence in page and "N = 21 plants" in page
    publish_suite(recs, "s", tmp_path / "s", declarations, notes=notes)
    readme = (tmp_path / "s" / "README.md").read_text()
    # Under the table and once more in the legend, by task.
    assert readme.count(md_escape(sentence)) == 2
    assert "- closed-loop: " + md_escape(sentence) in readme


def test_the_notes_say_plainly_whether_learned_rows_beat_the_exact_solver() -> None:
    from lsbench.report.captions import speedup_findings
    from lsbench.report.leaderboard import BoardRow

    def row(name: str, kind: str, b1: float, large: float) -> BoardRow:
        return BoardRow(suite="s", task="cost", rank=None, approximator=name,
                        approximator_version="1", kind=kind, reference=False, status="ok",
                        seeds=1, failed_seeds=0,
                        metrics={"speedup_batch1": b1, "speedup_large": large},
                        better={"speedup_batch1": "higher", "speedup_large": "higher"})

    rows = [row("fno", "learned", 0.04, 0.003), row("mlp", "learned", 0.14, 2.0),
            row("chebyshev", "numeric", 5.0, 5.0)]
    batch1, large = speedup_findings(rows)
    assert "every learned row (2) is slower than the exact solver" in batch1
    assert "0.14× (mlp)" in batch1
    assert "1 of 2 learned rows are faster than the exact solver (mlp)" in large
