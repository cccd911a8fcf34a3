"""The SQLite results store: append-only, one transaction per cell.

Layout: a ``cells`` table with one row per attempt at a cell (its key, status and
the time it was written) and a ``records`` table with the validated JSON of each
record of that attempt (the payload is the record's JSON, whatever fields the
results schema gives it: the store does not look inside). Nothing is ever updated
or deleted (triggers refuse it): ``--force`` appends a new attempt, and readers take
the latest attempt of each key. The one exception is :meth:`Store.prune` (``lsbench
store prune``), which deletes the cells a user names in one transaction and notes it
in the ``prunes`` table. A ``leases`` table says which runner is computing which
cell, so that two runs of one suite split the work (:meth:`Store.claim`, with the rows
read and checked by :mod:`lsbench.storage.leases`); an ``imports`` table says which
``lsbench import`` each imported attempt came from.

The database runs in WAL mode and each cell is written by one ``BEGIN IMMEDIATE``
transaction, so a run killed at any instant leaves every finished cell intact and
no half-written one. A store is marked (``PRAGMA application_id``) and versioned
(``PRAGMA user_version``); an older store is brought up to date by the numbered
migrations of :mod:`lsbench.storage.migrations`, another application's SQLite file is
refused, and every open runs ``PRAGMA quick_check`` (:meth:`Store.check` runs the full
``integrity_check``).
Every SQLite error becomes a one-line :class:`StoreError`.

The default location is ``results.sqlite`` in the user's data directory
(platformdirs), overridden by ``LSBENCH_STORE`` or an explicit path.
"""

from __future__ import annotations

import functools
import json
import os
import sqlite3
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from types import TracebackType
from typing import Any, Concatenate, ParamSpec, Self, TypeVar

from pydantic import ValidationError

from lsbench.errors import InputError, validation_problem
from lsbench.storage import leases as _leases
from lsbench.storage.leases import LEASE_CAP_FACTOR, Holder, Lease
from lsbench.storage.migrations import (
    APPLICATION_ID,
    DELETE_TRIGGERS,
    IMPORTS_VERSION,
    MIGRATIONS,
    STORE_VERSION,
    migrate,
)
from lsbench.storage.records import FailureRecord, Record, parse_record

# The schema's and the leases' names are re-exported: importers of the store keep them.
__all__ = [
    "APPLICATION_ID",
    "BUSY_TIMEOUT_ENV",
    "ENV_VAR",
    "LEASE_CAP_FACTOR",
    "MIGRATIONS",
    "STORE_VERSION",
    "Attempt",
    "Holder",
    "Lease",
    "PruneSelection",
    "PrunedCell",
    "Store",
    "StoreError",
    "default_store_path",
    "resolve_store_path",
]

ENV_VAR = "LSBENCH_STORE"
# How long a writer waits for another's write lock before the store error; overridable
# (seconds) for stores on slow shared file systems, and by tests of a locked store.
BUSY_TIMEOUT_ENV = "LSBENCH_STORE_BUSY_TIMEOUT_S"
_BUSY_TIMEOUT_MS = 60_000
# The latest attempt of each cell key.
_LATEST = """
SELECT c.id FROM cells AS c
WHERE c.id = (SELECT MAX(id) FROM cells WHERE key = c.key)
"""

P = ParamSpec("P")
R = TypeVar("R")


class StoreError(InputError):
    """The results store cannot be opened, read or written (one line, exit code 2)."""


def _guarded(what: str) -> Callable[[Callable[Concatenate[Store, P], R]],
                                    Callable[Concatenate[Store, P], R]]:
    """Turn any SQLite error of a store method into a one-line :class:`StoreError`."""
    def decorate(method: Callable[Concatenate[Store, P], R]) -> Callable[Concatenate[Store, P], R]:
        @functools.wraps(method)
        def wrapper(self: Store, *args: P.args, **kwargs: P.kwargs) -> R:
            try:
                return method(self, *args, **kwargs)
            except sqlite3.Error as exc:
                raise self.error(f"{what} failed: {exc}") from None
        return wrapper
    return decorate


@dataclass(frozen=True)
class Attempt:
    """The latest stored attempt at a cell key: its row id, status and failure reason."""

    id: int
    status: str
    reason: str | None = None


@dataclass(frozen=True)
class PruneSelection:
    """Which cells :meth:`Store.prune` drops: every attempt matching all given fields.

    ``labels`` matches a board row's name (a configuration's label, else the
    approximator's name); ``keep_keys`` with ``keep_suite`` drops the attempts of that
    suite whose key is not among them (``--not-in-suite-file``); ``import_id`` the
    attempts one ``lsbench import`` wrote.
    """

    suites: tuple[str, ...] = ()
    approximators: tuple[str, ...] = ()
    labels: tuple[str, ...] = ()
    keep_suite: str | None = None
    keep_keys: frozenset[str] | None = None
    import_id: int | None = None

    def describe(self) -> str:
        parts = [f"suite={s}" for s in self.suites]
        parts += [f"approximator={a}" for a in self.approximators]
        parts += [f"label={lb}" for lb in self.labels]
        if self.keep_suite is not None:
            parts.append(f"not-in-suite-file={self.keep_suite}")
        if self.import_id is not None:
            parts.append(f"import={self.import_id}")
        return ", ".join(parts)


@dataclass(frozen=True)
class PrunedCell:
    """One attempt :meth:`Store.prune` selects (and drops unless ``dry_run``)."""

    id: int
    key: str
    suite: str
    task: str
    row_name: str
    seed: int
    status: str
    records: int
    import_id: int | None


def _busy_timeout_ms() -> int:
    raw = os.environ.get(BUSY_TIMEOUT_ENV)
    if not raw:
        return _BUSY_TIMEOUT_MS
    try:
        seconds = float(raw)
    except ValueError:
        seconds = -1.0
    if not 0 <= seconds <= 86_400:
        raise InputError(f"${BUSY_TIMEOUT_ENV} is seconds between 0 and 86400, got {raw!r}",
                         argument=BUSY_TIMEOUT_ENV, value=raw)
    return int(seconds * 1000)


def _payload_field(payload: str | None) -> dict[str, Any]:
    try:
        value = json.loads(payload) if payload else {}
    except ValueError:
        return {}
    return value if isinstance(value, dict) else {}


def _row_name(payload: str | None, approximator: str) -> str:
    """A stored cell's board row name (its label, else its approximator's name)."""
    cell = _payload_field(payload).get("cell")
    label = cell.get("label") if isinstance(cell, dict) else None
    return label if isinstance(label, str) and label else approximator


def _reason(payload: str | None) -> str | None:
    reason = _payload_field(payload).get("reason")
    return reason if isinstance(reason, str) else None


@contextmanager
def _nothing() -> Iterator[None]:
    yield


def default_store_path() -> Path:
    """``$LSBENCH_STORE`` if set, else ``results.sqlite`` in the user data directory."""
    env = os.environ.get(ENV_VAR)
    if env:
        return _expanded(env, f"${ENV_VAR}")
    from platformdirs import user_data_path

    return user_data_path("lsbench", appauthor=False) / "results.sqlite"


def _expanded(path: str | Path, argument: str) -> Path:
    """``path`` with ``~`` expanded; a ``~user`` with no home is a one-line InputError."""
    try:
        return Path(path).expanduser()
    except RuntimeError:
        raise InputError(f"{argument} {path}: its '~' names no user with a home directory",
                         argument=argument, value=str(path)) from None


def resolve_store_path(path: str | Path | None) -> Path:
    """An explicit ``--store`` path, or :func:`default_store_path`."""
    return _expanded(path, "--store") if path else default_store_path()


def _readonly_uri(path: Path) -> str:
    uri = f"{path.resolve().as_uri()}?mode=ro"
    wal = path.with_name(path.name + "-wal")
    # A WAL reader needs a -shm file next to the store; in a folder it cannot write,
    # with no -wal there, no writer can exist either: read the file as immutable.
    if not os.access(path.parent, os.W_OK) and not wal.exists():
        uri += "&immutable=1"
    return uri


class Store:
    """An open results store; use as a context manager or call :meth:`close`.

    ``readonly=True`` opens an existing store without creating or migrating it, in
    SQLite's ``mode=ro`` (what the reporting commands do, so that reading never
    writes and works in a read-only folder). ``quick_check=False`` skips the check
    at open (for :meth:`check`, which runs the full one).
    """

    def __init__(self, path: str | Path, *, readonly: bool = False,
                 quick_check: bool = True) -> None:
        self.path = Path(path)
        self.readonly = readonly
        self._run_quick_check = quick_check
        try:
            exists = self.path.is_file()
        except OSError as exc:  # a name too long for the file system, ...
            raise self.error(f"cannot open it: {exc.strerror or exc}") from None
        if readonly and not exists:
            raise StoreError(f"no results store at {self.path} (run `lsbench run` first, or "
                             "pass --store PATH)", argument="store", value=str(self.path))
        try:
            if readonly:
                self._db = sqlite3.connect(_readonly_uri(self.path), uri=True,
                                           isolation_level=None)
            else:
                self.path.parent.mkdir(parents=True, exist_ok=True)
                self._db = sqlite3.connect(self.path, isolation_level=None)
        except (sqlite3.Error, OSError) as exc:
            raise self.error(f"cannot open it: {exc}") from None
        try:
            self._open()
        except BaseException:
            self._db.close()
            raise

    def error(self, message: str) -> StoreError:
        """A one-line error about this store."""
        return StoreError(f"results store {self.path}: {message}", argument="store",
                          value=str(self.path))

    @_guarded("opening it")
    def _open(self) -> None:
        self._db.execute(f"PRAGMA busy_timeout = {_busy_timeout_ms()}")
        version = self._version()
        if self._run_quick_check:
            self._quick_check()
        if self.readonly:
            if version == 0:
                raise self.error("holds no results yet (it is an empty database)")
            self.version = version
            return
        self._db.execute("PRAGMA journal_mode = WAL")
        # In WAL mode NORMAL keeps every committed cell through a killed process
        # and never corrupts the file; only a power cut may drop the last cells,
        # which a resumed run recomputes. FULL would cost an fsync per cell.
        self._db.execute("PRAGMA synchronous = NORMAL")
        self._db.execute("PRAGMA foreign_keys = ON")
        with self._transaction():
            migrate(self._db, self._version())  # the version again, under the write lock
        self.version = STORE_VERSION

    def _version(self) -> int:
        """The store's schema version; refuses other SQLite files and newer stores."""
        application = int(self._db.execute("PRAGMA application_id").fetchone()[0])
        version = int(self._db.execute("PRAGMA user_version").fetchone()[0])
        tables = {row[0] for row in self._db.execute(
            "SELECT name FROM sqlite_master WHERE type = 'table'")}
        if application == 0 and version == 0:
            if not tables - {"sqlite_sequence"}:
                return 0
            # Stores written before the marks: schema version 1 in their meta table.
            if {"meta", "cells", "records"} <= tables:
                row = self._db.execute(
                    "SELECT value FROM meta WHERE name = 'schema_version'").fetchone()
                if row is not None and row[0] == "1":
                    return 1
        if application != APPLICATION_ID:
            raise self.error("is not an lsbench results store (another application's SQLite "
                             "database); pass another --store PATH")
        if version > STORE_VERSION:
            raise self.error(f"has store schema version {version}; this lsbench reads up to "
                             f"version {STORE_VERSION} (upgrade lsbench)")
        return version

    def _quick_check(self) -> None:
        rows = self._db.execute("PRAGMA quick_check(5)").fetchall()
        if [tuple(r) for r in rows] != [("ok",)]:
            raise self.error(f"is damaged ({rows[0][0]}); `lsbench store check --store "
                             f"{self.path}` lists the damage, and a new store is needed")

    @_guarded("the integrity check")
    def check(self) -> list[str]:
        """Problems found by SQLite's full ``integrity_check`` and by reading every record
        against the results schema (an empty list: the store is sound)."""
        problems = [str(r[0]) for r in self._db.execute("PRAGMA integrity_check(100)")]
        if problems == ["ok"]:
            problems = []
        problems += [f"record {row[1]} refers to a missing cell" for row in
                     self._db.execute("PRAGMA foreign_key_check(records)")]
        if not problems:
            for record_id, payload in self._db.execute("SELECT id, payload FROM records"):
                try:
                    parse_record(payload)
                except ValidationError as exc:
                    problems.append(f"record {record_id} does not match the results schema: "
                                    f"{validation_problem(exc).describe()}")
        return problems

    @contextmanager
    def _transaction(self) -> Iterator[None]:
        # IMMEDIATE takes the write lock up front, so two writers queue instead of
        # failing half-way with SQLITE_BUSY.
        self._db.execute("BEGIN IMMEDIATE")
        try:
            yield
        except BaseException:
            if self._db.in_transaction:
                self._db.execute("ROLLBACK")
            raise
        self._db.execute("COMMIT")

    def _writable(self) -> None:
        if self.readonly:
            raise self.error("is open read-only")

    # -- writing ---------------------------------------------------------------

    @_guarded("writing a cell")
    def write_cell(self, records: Sequence[Record], *, import_id: int | None = None) -> int:
        """Append one cell's records (all of one cell) in one transaction; returns its id.

        Every record is re-validated before anything is written; a cell is either
        ``ok`` (metric records only) or ``failed`` (exactly one failure record). The
        cell's lease, if any, is released in the same transaction. ``import_id`` (from
        :meth:`begin_import`) notes the import the cell came from.
        """
        self._writable()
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
        key = cell.key()
        with self._transaction():
            cursor = self._db.execute(
                "INSERT INTO cells (key, suite, task, approximator, seed, status, written_at,"
                " import_id) VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
                (key, cell.suite, cell.task, cell.approximator, cell.seed,
                 "failed" if failed else "ok", datetime.now(UTC).isoformat(), import_id),
            )
            cell_id = int(cursor.lastrowid or 0)
            self._db.executemany(
                "INSERT INTO records (cell_id, payload) VALUES (?, ?)",
                [(cell_id, r.model_dump_json()) for r in validated],
            )
            self._db.execute("DELETE FROM leases WHERE key = ?", (key,))
        return cell_id

    # -- leases ------------------------------------------------------------------

    @_guarded("recording an import")
    def begin_import(self, source: str, suite: str) -> int:
        """Note an ``lsbench import`` of ``source`` (a file) into ``suite``; returns its
        id, which :meth:`write_cell` records with each cell the import writes."""
        self._writable()
        with self._transaction():
            cursor = self._db.execute(
                "INSERT INTO imports (source, suite, imported_at) VALUES (?, ?, ?)",
                (source, suite, datetime.now(UTC).isoformat()))
        return int(cursor.lastrowid or 0)

    @_guarded("reading")
    def imports(self) -> list[tuple[int, str, str, str, int]]:
        """Every recorded import: ``(id, source, suite, imported_at, cells it wrote)``."""
        if self.version < IMPORTS_VERSION:
            return []
        return [(int(r[0]), r[1], r[2], r[3], int(r[4])) for r in self._db.execute(
            "SELECT i.id, i.source, i.suite, i.imported_at, COUNT(c.id) FROM imports AS i "
            "LEFT JOIN cells AS c ON c.import_id = i.id GROUP BY i.id ORDER BY i.id")]

    # -- leases ------------------------------------------------------------------

    @_guarded("claiming cells")
    def claim(self, keys: Sequence[str], holder: Holder, *, ttl: float = 120.0,
              force: bool = False, labels: Mapping[str, str] | None = None) -> list[str]:
        """Lease those of ``keys`` nobody else computes; returns the keys now held.

        A key is skipped when its latest attempt succeeded (unless ``force``: a
        concurrent run stored it meanwhile) or when another holder's lease on it is
        live: unexpired, and its process alive where this host can tell. A lease
        lapses ``ttl`` seconds after it was taken or last renewed (:meth:`renew`); one
        whose row claims more than :data:`LEASE_CAP_FACTOR` TTLs from now is cut to
        that, here and for every later claimant, and a malformed row
        (:func:`~lsbench.storage.leases.read_lease`) withholds nothing. ``labels``
        names the cells of ``keys`` for ``lsbench store leases``.
        """
        self._writable()
        with self._transaction():
            done = set() if force else self._completed(keys)
            return _leases.claim(self._db, keys, holder, ttl=ttl, done=done, labels=labels)

    @_guarded("reading leases")
    def leases(self, keys: Sequence[str] | None = None) -> list[Lease]:
        """The leases (on ``keys``, or all of them), soonest to expire first; a row with
        a value of the wrong type is read as a malformed lease (``Lease.problem``)."""
        return _leases.read_leases(self._db, self.version, keys)

    @_guarded("clearing leases")
    def clear_stale_leases(self) -> list[Lease]:
        """Drop every lease that is no longer live (expired, its process gone, or
        malformed); returns the leases dropped."""
        self._writable()
        with self._transaction():
            return _leases.clear_stale(self._db, self.version)

    @_guarded("renewing leases")
    def renew(self, holder: Holder, *, ttl: float = 120.0) -> None:
        """Extend every lease of ``holder`` to ``ttl`` seconds from now."""
        self._writable()
        with self._transaction():
            _leases.renew(self._db, holder, ttl=ttl)

    @_guarded("releasing leases")
    def release(self, holder: Holder, keys: Sequence[str] | None = None) -> None:
        """Drop ``holder``'s leases (on ``keys``, or all of them)."""
        self._writable()
        with self._transaction():
            _leases.release(self._db, holder, keys)

    # -- pruning -----------------------------------------------------------------

    def _prune_rows(self, selection: PruneSelection) -> list[PrunedCell]:
        where: list[str] = []
        params: list[Any] = []
        for column, values in (("suite", selection.suites),
                               ("approximator", selection.approximators)):
            if values:
                where.append(f"c.{column} IN ({', '.join('?' * len(values))})")
                params += list(values)
        if selection.keep_suite is not None:
            where.append("c.suite = ?")
            params.append(selection.keep_suite)
        imported = "c.import_id" if self.version >= IMPORTS_VERSION else "NULL"
        if selection.import_id is not None:
            where.append(f"{imported} = ?")
            params.append(selection.import_id)
        query = ("SELECT c.id, c.key, c.suite, c.task, c.approximator, c.seed, c.status, "
                 f"{imported}, COUNT(r.id), MIN(r.payload) FROM cells AS c "
                 "LEFT JOIN records AS r ON r.cell_id = c.id")
        if where:
            query += " WHERE " + " AND ".join(where)
        query += " GROUP BY c.id ORDER BY c.id"
        out: list[PrunedCell] = []
        for row in self._db.execute(query, params):
            if selection.keep_keys is not None and row[1] in selection.keep_keys:
                continue
            row_name = _row_name(row[9], row[4])
            if selection.labels and row_name not in selection.labels:
                continue
            out.append(PrunedCell(int(row[0]), row[1], row[2], row[3], row_name, int(row[5]),
                                  row[6], int(row[8]), row[7]))
        return out

    @_guarded("pruning")
    def prune(self, selection: PruneSelection, *, dry_run: bool = False,
              announce: Callable[[list[PrunedCell]], None] | None = None) -> list[PrunedCell]:
        """Delete every attempt ``selection`` matches, with its records; returns them.

        The one exception to the store's append-only rule, for results a user no longer
        wants (a configuration dropped from its suite, a bad import). The attempts are
        selected, handed to ``announce`` (the CLI prints their count) and, unless
        ``dry_run``, deleted in the same transaction: the append-only triggers are
        dropped and created again inside it, so no other connection ever sees the store
        without them. Every prune is noted in the ``prunes`` table. An empty selection
        (no criterion) is refused.
        """
        if selection == PruneSelection():
            raise InputError("prune needs at least one criterion (--suite, --approximator, "
                             "--label, --not-in-suite-file or --import)", argument="prune",
                             value="")
        if not dry_run:
            self._writable()
        with self._transaction() if not dry_run else _nothing():
            chosen = self._prune_rows(selection)
            if announce is not None:
                announce(chosen)
            if dry_run or not chosen:
                return chosen
            ids = [(c.id,) for c in chosen]
            for name in DELETE_TRIGGERS:
                self._db.execute(f"DROP TRIGGER IF EXISTS {name}")
            self._db.executemany("DELETE FROM records WHERE cell_id = ?", ids)
            self._db.executemany("DELETE FROM cells WHERE id = ?", ids)
            for statement in DELETE_TRIGGERS.values():
                self._db.execute(statement)
            self._db.execute("INSERT INTO prunes (pruned_at, criteria, cells, records) "
                             "VALUES (?, ?, ?, ?)",
                             (datetime.now(UTC).isoformat(), selection.describe(), len(chosen),
                              sum(c.records for c in chosen)))
        return chosen

    # -- reading ---------------------------------------------------------------

    @_guarded("reading")
    def last_cell_id(self) -> int:
        """The id of the latest stored attempt (0 for an empty store): later attempts
        were written after this call."""
        return int(self._db.execute("SELECT COALESCE(MAX(id), 0) FROM cells").fetchone()[0])

    @_guarded("reading")
    def latest_attempts(self, keys: Sequence[str]) -> dict[str, Attempt]:
        """The latest attempt at each of ``keys`` that has one (a failure with its reason)."""
        wanted = set(keys)
        out: dict[str, Attempt] = {}
        rows = self._db.execute(
            f"SELECT c.key, c.id, c.status, (SELECT payload FROM records WHERE cell_id = c.id "
            f"LIMIT 1) FROM cells AS c WHERE c.id IN ({_LATEST})")
        for key, cell_id, status, payload in rows:
            if key in wanted:
                out[key] = Attempt(int(cell_id), status,
                                   _reason(payload) if status == "failed" else None)
        return out

    def _completed(self, keys: Sequence[str]) -> set[str]:
        wanted = set(keys)
        return {k for k in self._completed_all() if k in wanted}

    def _completed_all(self) -> frozenset[str]:
        rows = self._db.execute(
            f"SELECT key FROM cells WHERE id IN ({_LATEST}) AND status = 'ok'"
        ).fetchall()
        return frozenset(row[0] for row in rows)

    @_guarded("reading")
    def completed_keys(self) -> frozenset[str]:
        """Keys whose latest attempt succeeded (one query, for resuming a whole suite)."""
        return self._completed_all()

    @_guarded("reading")
    def suites(self) -> list[str]:
        """Names of the suites with stored cells, sorted (as stored: not yet validated)."""
        return [r[0] for r in self._db.execute(
            "SELECT DISTINCT suite FROM cells ORDER BY suite")]

    @_guarded("reading")
    def records(
        self, *, suite: str | None = None, task: str | None = None, latest: bool = True
    ) -> list[Record]:
        """Stored records (validated on read), oldest cell first.

        ``latest=True`` keeps only the latest attempt of each cell key, which is what
        a leaderboard shows; ``latest=False`` returns the whole append-only history.
        """
        query = "SELECT r.id, r.payload FROM records AS r JOIN cells AS c ON c.id = r.cell_id"
        where: list[str] = []
        params: list[Any] = []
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
                raise StoreError(
                    f"record {record_id} of {self.path} does not match the results schema: "
                    f"{validation_problem(exc).describe()}",
                    argument="store", value=str(self.path), where=f"record {record_id}",
                ) from None
        return out

    @_guarded("reading")
    def count_cells(self) -> int:
        """Number of stored attempts (all statuses, all history)."""
        return int(self._db.execute("SELECT COUNT(*) FROM cells").fetchone()[0])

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
