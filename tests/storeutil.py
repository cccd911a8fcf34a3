"""Test-only views of a results store that the library itself never needs."""

from __future__ import annotations

import sqlite3

from lsbench.storage.store import Store


def count_attempts(store: Store) -> int:
    """Number of stored attempts at cells (every status, the whole history)."""
    with sqlite3.connect(f"file:{store.path}?mode=ro", uri=True) as db:
        return int(db.execute("SELECT COUNT(*) FROM cells").fetchone()[0])
