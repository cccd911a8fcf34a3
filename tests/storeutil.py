"""Test-only views of a results store that the library itself never needs."""

from __future__ import annotations

import sqlite3
from datetime import UTC, datetime

from lsbench.storage.provenance import environment
from lsbench.storage.records import CellInfo, Metric, MetricRecord, Provenance
from lsbench.storage.store import Store

# The provenance of a record made by hand: options none, a fixed timestamp.
PROVENANCE = Provenance(environment=environment(), options={}, wall_time_s=0.1,
                        timestamp=datetime(2026, 1, 1, tzinfo=UTC))


def info(seed: int = 0, suite: str = "s") -> CellInfo:
    """A minimal accuracy cell of newton (suite ``suite``, seed ``seed``)."""
    return CellInfo(suite=suite, task="accuracy", task_version="1", approximator="newton",
                    approximator_version="1", approximator_kind="numeric",
                    options_hash="o", dataset_hash="d", seed=seed)


def count_attempts(store: Store) -> int:
    """Number of stored attempts at cells (every status, the whole history)."""
    with sqlite3.connect(f"file:{store.path}?mode=ro", uri=True) as db:
        return int(db.execute("SELECT COUNT(*) FROM cells").fetchone()[0])


def content_keyed_cells(store: Store) -> int:
    """Stored attempts keyed by the content of their data, not its specification: those
    written before migration 3 (every one in a store not yet migrated). Their records
    stay readable; their cells do not resume."""
    db = sqlite3.connect(f"file:{store.path}?mode=ro", uri=True)
    try:
        if int(db.execute("PRAGMA user_version").fetchone()[0]) < 3:
            return int(db.execute("SELECT COUNT(*) FROM cells").fetchone()[0])
        row = db.execute(
            "SELECT value FROM meta WHERE name = 'content_keyed_through'").fetchone()
        last = int(row[0]) if row is not None else 0
        return int(db.execute("SELECT COUNT(*) FROM cells WHERE id <= ?",
                              (last,)).fetchone()[0])
    finally:
        db.close()


def metric_record(metric: Metric, *, task: str = "closed-loop", approximator: str = "a",
                  kind: str = "numeric", reference: bool = False) -> MetricRecord:
    """``metric`` as a stored record of a minimal cell (suite ``s``, seed 0)."""
    cell = CellInfo(suite="s", task=task, task_version="3", approximator=approximator,
                    approximator_version="1", approximator_kind=kind, options_hash="o",
                    dataset_hash="d", seed=0, reference=reference)
    provenance = Provenance(environment=environment(), options={}, wall_time_s=0.1,
                            timestamp=datetime(2026, 1, 1, tzinfo=UTC))
    return MetricRecord(cell=cell, provenance=provenance, metric=metric)
