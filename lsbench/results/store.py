"""The SQLite results store: append-only, one transaction per cell.

Layout: a ``cells`` table with one row per attempt at a cell (its key, status and
the time it was written) and a ``records`` table with the validated JSON of each
record of that attempt. Nothing is ever updated or deleted (triggers refuse it):
``--force`` appends a new attempt, and readers take the latest attempt of each key.
The database runs in WAL mode and each cell is written by one ``BEGIN IMMEDIATE``
transaction, so a run killed at any instant leaves every finished cell intact and
no half-written one.

The default location is ``results.sqlite`` in the user's data directory
(platformdirs), overridden by ``LSBENCH_STORE`` or an explicit path.
"""

from __future__ import annotations

import os
import sqlite3
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from datetime import UTC, datetime
from pathlib import Path
from types import TracebackType
from typing import Self

from pydantic import ValidationError

from lsbench.errors import InputError, validation_problem
from lsbench.results.records import SCHEMA_VERSION, FailureRecord, MetricRecord, parse_record

__all__ = ["ENV_VAR", "Store", "default_store_path", "resolve_store_path"]

ENV_VAR = "LSBENCH_STORE"
_BUSY_TIMEOUT_MS = 60_000

_SCHEMA = """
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

# The latest attempt of each cell key.
_LATEST = """
SELECT c.id FROM cells AS c
WHERE c.id = (SELECT MAX(id) FROM cells WHERE key = c.key)
"""

Record = MetricRecord | FailureRecord


def default_store_path() -> Path:
    """``$LSBENCH_STORE`` if set, else ``results.sqlite`` in the user data directory."""
    env = os.environ.get(ENV_VAR)
    if env:
        return Path(env).expanduser()
    from platformdirs import user_data_path

    return user_data_path("lsbench", appauthor=False) / "results.sqlite"


def resolve_store_path(path: str | Path | None) -> Path:
    """An explicit ``--store`` path, or :func:`default_store_path`."""
    return Path(path).expanduser() if path else default_store_path()


class Store:
    """An open results store; use as a context manager or call :meth:`close`.

    ``readonly=True`` opens an existing store without creating or migrating it
    (what the leaderboard does, so that reading never writes).
    """

    def __init__(self, path: str | Path, *, readonly: bool = False) -> None:
        self.path = Path(path)
        self.readonly = readonly
        if readonly and not self.path.is_file():
            raise InputError(f"no results store at {self.path} (run `lsbench run` first, or "
                             "pass --store PATH)", argument="store", value=str(self.path))
        try:
            if readonly:
                uri = f"{self.path.resolve().as_uri()}?mode=ro"
                self._db = sqlite3.connect(uri, uri=True, isolation_level=None)
            else:
                self.path.parent.mkdir(parents=True, exist_ok=True)
                self._db = sqlite3.connect(self.path, isolation_level=None)
            self._db.execute(f"PRAGMA busy_timeout = {_BUSY_TIMEOUT_MS}")
            if not readonly:
                self._db.execute("PRAGMA journal_mode = WAL")
                # In WAL mode NORMAL keeps every committed cell through a killed process
                # and never corrupts the file; only a power cut may drop the last cells,
                # which a resumed run recomputes. FULL would cost an fsync per cell.
                self._db.execute("PRAGMA synchronous = NORMAL")
                self._db.execute("PRAGMA foreign_keys = ON")
                with self._transaction():
                    self._create()
            self._check_version()
        except sqlite3.DatabaseError as exc:
            raise InputError(f"{self.path} is not a usable results store: {exc}",
                             argument="store", value=str(self.path)) from exc
        except OSError as exc:
            raise InputError(f"cannot open the results store {self.path}: {exc}",
                             argument="store", value=str(self.path)) from exc

    def _create(self) -> None:
        # Statement by statement: executescript would commit the open transaction.
        for statement in _SCHEMA.split(";\n"):
            if statement.strip():
                self._db.execute(statement)
        self._db.execute(
            "INSERT OR IGNORE INTO meta (name, value) VALUES ('schema_version', ?)",
            (str(SCHEMA_VERSION),),
        )

    def _check_version(self) -> None:
        row = self._db.execute(
            "SELECT value FROM meta WHERE name = 'schema_version'"
        ).fetchone()
        version = int(row[0]) if row else None
        if version != SCHEMA_VERSION:
            raise InputError(
                f"{self.path} has results schema version {version}; this lsbench reads "
                f"version {SCHEMA_VERSION}",
                argument="store", value=str(self.path),
            )

    @contextmanager
    def _transaction(self) -> Iterator[None]:
        # IMMEDIATE takes the write lock up front, so two writers queue instead of
        # failing half-way with SQLITE_BUSY.
        self._db.execute("BEGIN IMMEDIATE")
        try:
            yield
        except BaseException:
            self._db.execute("ROLLBACK")
            raise
        self._db.execute("COMMIT")

    # -- writing ---------------------------------------------------------------

    def write_cell(self, records: Sequence[Record]) -> int:
        """Append one cell's records (all of one cell) in one transaction; returns its id.

        Every record is re-validated before anything is written; a cell is either
        ``ok`` (metric records only) or ``failed`` (exactly one failure record).
        """
        if self.readonly:
            raise InputError(f"the results store {self.path} is open read-only",
                             argument="store", value=str(self.path))
        if not records:
            raise InputError("a cell needs at least one record", argument="records", value=0)
        validated = [parse_record(r.model_dump_json()) for r in records]
        cells = {r.cell for r in validated}
        if len(cells) != 1:
            raise InputError(f"records of one cell have {len(cells)} different cells",
                             argument="records", value=sorted(c.key() for c in cells))
        failed = [r for r in validated if isinstance(r, FailureRecord)]
        if failed and len(validated) != 1:
            raise InputError("a failed cell has exactly one failure record",
                             argument="records", value=len(validated))
        cell = cells.pop()
        with self._transaction():
            cursor = self._db.execute(
                "INSERT INTO cells (key, suite, task, approximator, seed, status, written_at)"
                " VALUES (?, ?, ?, ?, ?, ?, ?)",
                (cell.key(), cell.suite, cell.task, cell.approximator, cell.seed,
                 "failed" if failed else "ok", datetime.now(UTC).isoformat()),
            )
            cell_id = int(cursor.lastrowid or 0)
            self._db.executemany(
                "INSERT INTO records (cell_id, payload) VALUES (?, ?)",
                [(cell_id, r.model_dump_json()) for r in validated],
            )
        return cell_id

    # -- reading ---------------------------------------------------------------

    def completed_keys(self) -> frozenset[str]:
        """Keys whose latest attempt succeeded (one query, for resuming a whole suite)."""
        rows = self._db.execute(
            f"SELECT key FROM cells WHERE id IN ({_LATEST}) AND status = 'ok'"
        ).fetchall()
        return frozenset(row[0] for row in rows)

    def suites(self) -> list[str]:
        """Names of the suites with stored cells, sorted."""
        return [r[0] for r in self._db.execute(
            "SELECT DISTINCT suite FROM cells ORDER BY suite")]

    def records(
        self, *, suite: str | None = None, task: str | None = None, latest: bool = True
    ) -> list[Record]:
        """Stored records (validated on read), oldest cell first.

        ``latest=True`` keeps only the latest attempt of each cell key, which is what
        a leaderboard shows; ``latest=False`` returns the whole append-only history.
        """
        query = "SELECT r.id, r.payload FROM records AS r JOIN cells AS c ON c.id = r.cell_id"
        where, params = [], []
        if latest:
            where.append(f"c.id IN ({_LATEST})")
        if suite is not None:
            where.append("c.suite = ?")
            params.append(suite)
        if task is not None:
            where.append("c.task = ?")
            params.append(task)
        if where:
            query += " WHERE " + " AND ".join(where)
        query += " ORDER BY c.id, r.id"
        out: list[Record] = []
        for record_id, payload in self._db.execute(query, params):
            try:
                out.append(parse_record(payload))
            except ValidationError as exc:
                raise InputError(
                    f"record {record_id} of {self.path} does not match the results schema: "
                    f"{validation_problem(exc).describe()}",
                    argument="store", value=str(self.path), where=f"record {record_id}",
                ) from exc
        return out

    # -- lifetime --------------------------------------------------------------

    def close(self) -> None:
        self._db.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
