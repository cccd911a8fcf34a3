"""A fit has its own line: its time is recorded once, on the cell that triggered it, and
the run summary shows it apart from the tasks that share it."""

from __future__ import annotations

from pathlib import Path

from runnerkit import SPLITS, Exact, Mean, suite

from lsbench.cli.run import _summary_table
from lsbench.execution.fitting import FIT_CACHE
from lsbench.execution.plan import expand
from lsbench.execution.runner import run_suite
from lsbench.plugins import get_registry
from lsbench.storage.records import MetricRecord
from lsbench.storage.store import Store


def test_the_fit_time_is_recorded_once_and_summarised_on_its_own_line(tmp_path: Path) -> None:
    FIT_CACHE.clear()
    cells = expand(suite(), approximators=[Exact, Mean], splits=SPLITS, seeds=[0, 1],
                   registry=get_registry())
    with Store(tmp_path / "r.sqlite") as store:
        summary = run_suite(cells, store)
        records = [r for r in store.records() if isinstance(r, MetricRecord)]
    assert summary.exit_code == 0
    by_cell: dict[tuple[str, int, str], set[float | None]] = {}
    for r in records:
        by_cell.setdefault((r.cell.approximator, r.cell.seed, r.cell.task), set()).add(
            r.provenance.fit_time_s)
    # Each (configuration, seed) fitted once: one of its task cells carries the time.
    for seed in (0, 1):
        fits = [by_cell[("mean", seed, task)] for task in ("accuracy", "cost")]
        assert sorted(len(f - {None}) for f in fits) == [0, 1]
    assert all(f == {None} for (name, _, _), f in by_cell.items() if name == "exact")
    assert set(summary.fit_seconds) == {"mean"}
    rows = {(row["approximator"], row["task"]) for row in _summary_table(summary).records}
    assert ("mean", "(fit)") in rows and ("exact", "(fit)") not in rows
