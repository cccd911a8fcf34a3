"""Seeds counted as seeds, one interval method per column (issue 30 §4), on the committed
paper board's own records (leaderboards/paper/results.json holds the per-case values).

- the fno share within 1e-3 of the test split: its interval, a bootstrap over seeds then
  cases, contains each of its three seeds' own shares (0.621, 0.596, 0.569); the pooled
  Wilson interval of the old board, [0.578, 0.613], excluded two of them;
- krr-laplace's three seeds are bit-identical: the row is deterministic and counted as
  one seed, its intervals those of one seed's cases;
- the reference's agreement with itself reads "by construction", with no interval;
- krr-laplace and laplace-mlp get the same method in the same column.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

from lsbench.plugins import get_registry
from lsbench.report import stats
from lsbench.report.format import format_cell
from lsbench.report.leaderboard import BoardRow, Column, board_rows, headline_rows, row_title
from lsbench.storage.records import MetricRecord, Record, ResultsFile

ROOT = Path(__file__).resolve().parents[2]
SHARE = "test/frac_within_1e-3"


@lru_cache(maxsize=1)
def _records() -> tuple[Record, ...]:
    path = ROOT / "leaderboards" / "paper" / "results.json"
    return tuple(ResultsFile.model_validate_json(path.read_text()).records)


def _rows(task: str) -> dict[str, BoardRow]:
    records = [r for r in _records() if r.cell.task == task]
    rows = board_rows(records, get_registry().metric_declarations())
    return {row_title(r): r for r in rows}


def _seed_values(approximator: str, column: str, task: str = "accuracy") -> list[np.ndarray]:
    out = []
    for r in sorted(_records(), key=lambda r: r.cell.seed):
        if (isinstance(r, MetricRecord) and r.cell.task == task
                and r.cell.approximator == approximator and r.cell.label is None
                and r.metric.column == column and r.metric.per_case is not None):
            out.append(r.metric.per_case.values())
    return out


def test_the_fno_share_interval_contains_each_seeds_own_share() -> None:
    row = _rows("accuracy")["fno"]
    seeds = [float(np.mean(v)) for v in _seed_values("fno", SHARE)]
    assert len(seeds) == 3 and max(seeds) - min(seeds) > 0.04  # the seeds differ
    lo, hi = row.intervals[SHARE]
    assert all(lo <= s <= hi for s in seeds), (lo, hi, seeds)
    # Seeds, then cases: about [0.565, 0.625] (the pooled Wilson one was [0.578, 0.613]).
    assert lo == pytest.approx(0.565, abs=0.006) and hi == pytest.approx(0.625, abs=0.006)
    assert not row.deterministic and row.seeds == 3


def test_a_deterministic_row_is_counted_as_one_seed() -> None:
    rows = _rows("accuracy")
    krr = rows["krr-laplace"]
    arrays = _seed_values("krr-laplace", "test/mae")
    assert len(arrays) == 3 and stats.identical_seeds(arrays)
    assert krr.deterministic and krr.seeds == 3
    # Its intervals are one seed's: the three copies do not narrow them.
    one = stats.bootstrap_interval(arrays[:1], "mean")
    assert krr.intervals["test/mae"] == (one.lo, one.hi)
    assert krr.intervals["test/mae"] != pytest.approx(
        (lambda ci: (ci.lo, ci.hi))(stats.bootstrap_interval(arrays, "mean")))
    # Its share interval is no tighter than a single-seed row's with the same values.
    assert krr.intervals[SHARE] == rows["chebyshev"].intervals[SHARE]
    assert not rows["laplace-mlp"].deterministic and not rows["fno"].deterministic


def test_the_references_agreement_reads_by_construction() -> None:
    rows = _rows("closed-loop")
    reference = next(r for r in rows.values() if r.reference)
    assert reference.metrics["agreement"] == 1.0
    assert "agreement" in reference.by_construction
    assert "agreement" not in reference.intervals
    assert format_cell(reference, Column("agreement", "agreement", "fraction")).endswith(
        "(by construction)")
    # A property of the exact controller that the task also measures as exact_<name> is
    # not a self-comparison: it keeps its interval.
    assert "theorem_held" not in reference.by_construction
    assert "theorem_held" in reference.intervals
    # The accuracy reference's errors against itself: 0 by construction.
    accuracy = next(r for r in _rows("accuracy").values() if r.reference)
    assert {"test/mae", "test/rmse", SHARE} <= set(accuracy.by_construction)
    declarations = get_registry().metric_declarations()
    heads = headline_rows(list(_rows("closed-loop").values()), "paper", declarations)
    head = next(h for h in heads if h.reference)
    assert "closed-loop agreement" in head.by_construction
    assert "closed-loop agreement" not in head.intervals


def test_one_method_per_column_for_krr_and_laplace_mlp() -> None:
    rows = _rows("closed-loop")
    krr, mlp = rows["krr-laplace"], rows["laplace-mlp"]
    for row, name in ((krr, "krr-laplace"), (mlp, "laplace-mlp")):
        arrays = _seed_values(name, "agreement", task="closed-loop")
        if row.deterministic:
            arrays = arrays[:1]
        ci = stats.bootstrap_interval(arrays, "mean")
        assert row.intervals["agreement"] == (ci.lo, ci.hi), name
    # krr agrees on every plant: the bootstrap has no spread, and is not replaced by a
    # wider Wilson interval than laplace-mlp's bootstrap over plants.
    assert krr.intervals["agreement"] == (1.0, 1.0)
    assert mlp.intervals["agreement"][0] < mlp.metrics["agreement"]
