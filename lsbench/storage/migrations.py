"""The results store's schema and its numbered migrations.

A store is marked (``PRAGMA application_id`` = :data:`APPLICATION_ID`) and versioned
(``PRAGMA user_version``). :data:`MIGRATIONS` ``[v]`` brings a store from version ``v`` to
``v + 1``; :func:`migrate` runs the steps a store lacks, inside the caller's write
transaction, so that a store is either at its old version or wholly at the new one.
Migrations are appended, never edited: a store written by any release opens in every
later one.
"""

from __future__ import annotations

import sqlite3
from collections.abc import Callable

__all__ = [
    "APPLICATION_ID",
    "DELETE_TRIGGERS",
    "IMPORTS_VERSION",
    "LEASES_VERSION",
    "MIGRATIONS",
    "SPEC_KEYED_VERSION",
    "STORE_VERSION",
    "migrate",
]

# "LSBn" in ASCII: marks the file as an lsbench results store.
APPLICATION_ID = 0x4C53426E

_V1_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (
    name  TEXT PRIMARY KEY,
    value TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS cells (
    id           INTEGER PRIMARY KEY AUTOINCREMENT,
    key          TEXT NOT NULL,
    suite        TEXT NOT NULL,
    task         TEXT NOT NULL,
    approximator TEXT NOT NULL,
    seed         INTEGER NOT NULL,
    status       TEXT NOT NULL CHECK (status IN ('ok', 'failed')),
    written_at   TEXT NOT NULL
);
CREATE INDEX IF NOT EXISTS cells_key ON cells (key, id);
CREATE INDEX IF NOT EXISTS cells_suite ON cells (suite, task);
CREATE TABLE IF NOT EXISTS records (
    id      INTEGER PRIMARY KEY AUTOINCREMENT,
    cell_id INTEGER NOT NULL REFERENCES cells (id),
    payload TEXT NOT NULL
);
CREATE INDEX IF NOT EXISTS records_cell ON records (cell_id);
CREATE TRIGGER IF NOT EXISTS cells_append_only_u BEFORE UPDATE ON cells
    BEGIN SELECT RAISE(ABORT, 'the results store is append-only'); END;
CREATE TRIGGER IF NOT EXISTS cells_append_only_d BEFORE DELETE ON cells
    BEGIN SELECT RAISE(ABORT, 'the results store is append-only'); END;
CREATE TRIGGER IF NOT EXISTS records_append_only_u BEFORE UPDATE ON records
    BEGIN SELECT RAISE(ABORT, 'the results store is append-only'); END;
CREATE TRIGGER IF NOT EXISTS records_append_only_d BEFORE DELETE ON records
    BEGIN SELECT RAISE(ABORT, 'the results store is append-only'); END;
"""

_V2_SCHEMA = """
CREATE TABLE IF NOT EXISTS leases (
    key     TEXT PRIMARY KEY,
    holder  TEXT NOT NULL,
    host    TEXT NOT NULL,
    pid     INTEGER NOT NULL,
    expires REAL NOT NULL
);
CREATE INDEX IF NOT EXISTS leases_holder ON leases (holder);
"""


_V4_SCHEMA = """
CREATE TABLE IF NOT EXISTS imports (
    id          INTEGER PRIMARY KEY AUTOINCREMENT,
    source      TEXT NOT NULL,
    suite       TEXT NOT NULL,
    imported_at TEXT NOT NULL
);
ALTER TABLE cells ADD COLUMN import_id INTEGER REFERENCES imports (id);
CREATE INDEX IF NOT EXISTS cells_import ON cells (import_id);
ALTER TABLE leases ADD COLUMN label TEXT;
CREATE TABLE IF NOT EXISTS prunes (
    id        INTEGER PRIMARY KEY AUTOINCREMENT,
    pruned_at TEXT NOT NULL,
    criteria  TEXT NOT NULL,
    cells     INTEGER NOT NULL,
    records   INTEGER NOT NULL
)
"""
# Recreated by Store.prune around its deletes, in the same transaction.
DELETE_TRIGGERS = {
    "cells_append_only_d": "CREATE TRIGGER cells_append_only_d BEFORE DELETE ON cells "
    "BEGIN SELECT RAISE(ABORT, 'the results store is append-only'); END",
    "records_append_only_d": "CREATE TRIGGER records_append_only_d BEFORE DELETE ON "
    "records BEGIN SELECT RAISE(ABORT, 'the results store is append-only'); END",
}


def _statements(db: sqlite3.Connection, script: str) -> None:
    # Statement by statement: executescript would commit the open transaction.
    for statement in script.split(";\n"):
        if statement.strip():
            db.execute(statement)


def _migrate_to_1(db: sqlite3.Connection) -> None:
    """Version 1: cells, records (JSON payloads) and the append-only triggers."""
    _statements(db, _V1_SCHEMA)
    db.execute("INSERT OR IGNORE INTO meta (name, value) VALUES ('schema_version', '1')")


def _migrate_to_2(db: sqlite3.Connection) -> None:
    """Version 2: leases, so that concurrent runners split a suite's cells."""
    _statements(db, _V2_SCHEMA)


def _migrate_to_3(db: sqlite3.Connection) -> None:
    """Version 3: cells are keyed by the specification identity of their data.

    Until now a cell key's ``dataset_hash`` hashed the float content of the suite's
    splits, which another CPU or ``LSBENCH_NO_JIT=1`` changes in the last bits; from
    record schema 3 on it is the identity of the data's specification
    (:func:`lsbench.data.splits.dataset_hash`). What an older store keeps: every record
    as it was, readable, shown on boards and published, with its content-based
    ``dataset_hash`` and its record schema (1 or 2), by which boards and imports tell it
    from the new ones. No record is rewritten (the store is append-only, and a content
    hash cannot be turned back into the specification it came from), so its cells do not
    resume: a run of their suite computes them again under the new keys, as new cells,
    and the old attempts stay in the history. The ``meta`` table notes the change:
    ``cell_identity = spec`` and ``content_keyed_through``, the last cell id written
    before this migration (0 for a new store), so that cells up to it are known to be
    keyed by content.
    """
    (last,) = db.execute("SELECT COALESCE(MAX(id), 0) FROM cells").fetchone()
    db.execute("INSERT OR REPLACE INTO meta (name, value) VALUES ('cell_identity', 'spec')")
    db.execute("INSERT OR REPLACE INTO meta (name, value) VALUES ('content_keyed_through', ?)",
               (str(int(last)),))


def _migrate_to_4(db: sqlite3.Connection) -> None:
    """Version 4: where imported cells came from, lease labels, and pruning.

    An ``imports`` table gets a row per ``lsbench import`` and each cell attempt it
    wrote names it (``cells.import_id``; NULL for cells a run computed, and for every
    cell written before this version), so that one import can be dropped again
    (:meth:`Store.prune <lsbench.storage.store.Store.prune>`). Leases carry the cell's
    label, for ``lsbench store leases``. The ``prunes`` table notes every prune: when,
    what it selected, how many cells.
    """
    _statements(db, _V4_SCHEMA)


# MIGRATIONS[v] brings a store from user_version v to v + 1; append, never edit.
MIGRATIONS: tuple[Callable[[sqlite3.Connection], None], ...] = (
    _migrate_to_1, _migrate_to_2, _migrate_to_3, _migrate_to_4)
STORE_VERSION = len(MIGRATIONS)
# The store versions that brought leases, spec-keyed cells, and imports with pruning.
LEASES_VERSION = 2
SPEC_KEYED_VERSION = 3
IMPORTS_VERSION = 4


def migrate(db: sqlite3.Connection, version: int) -> None:
    """Bring the store open on ``db`` from ``version`` to :data:`STORE_VERSION`, and mark
    it; call inside a write transaction (``BEGIN IMMEDIATE``), with ``version`` read
    under its lock."""
    for step in range(version, STORE_VERSION):
        MIGRATIONS[step](db)
    if version < STORE_VERSION:
        db.execute(f"PRAGMA application_id = {APPLICATION_ID}")
        db.execute(f"PRAGMA user_version = {STORE_VERSION}")
