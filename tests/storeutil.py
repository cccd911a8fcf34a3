"""Test-only views of a results store that the library itself never needs."""

from __future__ import annotations

import sqlite3
from datetime import UTC, datetime

from lsbench.storage.provenance import environment
from lsbench.storage.records import CellInfo, Metric, MetricRecord, Provenance
from lsbench.storage.store import Store


def count_attempts(store: Store) -> int:
    """Number of stored attempts at cells (every status, the whole history)."""
    with sqlite3.connect(f"file:{store.path}?mode=ro", uri=True) as db:
        return int(db.execute("SELECT COUNT(*) FROM cells").fetchone()[0])


def metric_record(metric: Metric, *, task: str = "closed-loop", approximator: str = "a",
                  kind: str = "numeric", reference: bool = False) -> MetricRecord:
    """``metric`` as a stored record of a minimal cell (suite ``s``, seed 0)."""
    cell = CellInfo(suite="s", task=task, task_version="3", approximator=approximator,
                    approximator_version="1", approximator_kind=kind, options_hash="o",
                    dataset_hash="d", seed=0, reference=reference)
    provenance = Provenance(environment=environment(), options={}, wall_time_s=0.1,
                            timestamp=datetime(2026, 1, 1, tzinfo=UTC))
    return MetricRecord(cell=cell, provenance=provenance, metric=metric)
