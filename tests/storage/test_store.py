"""The SQLite results store: append-only, one transaction per cell, validated reads."""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
import textwrap
import time
from collections.abc import Iterator
from datetime import UTC, datetime
from pathlib import Path

import pytest
from storeutil import count_attempts

from lsbench.errors import InputError
from lsbench.storage.provenance import environment
from lsbench.storage.records import CellInfo, FailureRecord, Metric, MetricRecord, Provenance
from lsbench.storage.store import ENV_VAR, Store, default_store_path, resolve_store_path

PROVENANCE = Provenance(environment=environment(), options={}, wall_time_s=0.1,
                        timestamp=datetime(2026, 1, 1, tzinfo=UTC))


def cell(seed: int = 0, approximator: str = "newton", task: str = "accuracy") -> CellInfo:
    return CellInfo(suite="s", task=task, task_version="1", approximator=approximator,
                    approximator_version="1", approximator_kind="numeric",
                    options_hash="o", dataset_hash="d", seed=seed)


def ok(info: CellInfo, *values: float) -> list[MetricRecord]:
    return [MetricRecord(cell=info, provenance=PROVENANCE,
                         metric=Metric(name=f"m{i}", value=v)) for i, v in enumerate(values)]


def failed(info: CellInfo, reason: str = "boom") -> list[FailureRecord]:
    return [FailureRecord(cell=info, provenance=PROVENANCE, error_type="E", reason=reason)]


@pytest.fixture
def store(tmp_path: Path) -> Iterator[Store]:
    with Store(tmp_path / "results.sqlite") as s:
        yield s


def test_round_trip_and_wal_mode(store: Store, tmp_path: Path) -> None:
    store.write_cell(ok(cell(), 1.0, 2.0))
    assert [r.metric.value for r in store.records()] == [1.0, 2.0]  # type: ignore[union-attr]
    mode = sqlite3.connect(tmp_path / "results.sqlite").execute("PRAGMA journal_mode").fetchone()
    assert mode[0] == "wal"


def test_resume_keys_are_the_latest_successful_attempts(store: Store) -> None:
    a, b, c = cell(0), cell(1), cell(2)
    store.write_cell(ok(a, 1.0))
    store.write_cell(failed(b))
    store.write_cell(failed(c))
    store.write_cell(ok(c, 3.0))
    assert store.completed_keys() == {a.key(), c.key()}
    store.write_cell(failed(a))  # a forced recompute that failed: the latest attempt counts
    assert a.key() not in store.completed_keys()


def test_history_is_kept_and_latest_wins(store: Store) -> None:
    info = cell()
    store.write_cell(ok(info, 1.0))
    store.write_cell(ok(info, 2.0))
    assert [r.metric.value for r in store.records()] == [2.0]  # type: ignore[union-attr]
    history = store.records(latest=False)
    assert [r.metric.value for r in history] == [1.0, 2.0]  # type: ignore[union-attr]
    assert count_attempts(store) == 2


def test_filters_by_suite_and_task(store: Store) -> None:
    store.write_cell(ok(cell(task="accuracy"), 1.0))
    store.write_cell(ok(cell(task="cost"), 2.0))
    assert [r.cell.task for r in store.records(task="cost")] == ["cost"]
    assert store.records(suite="other") == []
    assert store.suites() == ["s"]


def test_store_is_append_only(store: Store, tmp_path: Path) -> None:
    store.write_cell(ok(cell(), 1.0))
    raw = sqlite3.connect(tmp_path / "results.sqlite")
    for statement in ("UPDATE records SET payload = '{}'", "DELETE FROM records",
                      "UPDATE cells SET status = 'failed'", "DELETE FROM cells"):
        with pytest.raises(sqlite3.DatabaseError, match="append-only"):
            raw.execute(statement)
    assert len(store.records()) == 1


def test_a_rejected_cell_writes_nothing(store: Store) -> None:
    store.write_cell(ok(cell(0), 1.0))
    with pytest.raises(InputError, match="different cells"):
        store.write_cell([*ok(cell(1), 1.0), *ok(cell(2), 2.0)])
    with pytest.raises(InputError, match="exactly one failure"):
        store.write_cell([*ok(cell(3), 1.0), *failed(cell(3))])
    with pytest.raises(InputError, match="at least one"):
        store.write_cell([])
    assert count_attempts(store) == 1


def test_records_are_validated_on_read(store: Store, tmp_path: Path) -> None:
    cell_id = store.write_cell(ok(cell(), 1.0))
    raw = sqlite3.connect(tmp_path / "results.sqlite")
    raw.execute("INSERT INTO records (cell_id, payload) VALUES (?, ?)",
                (cell_id, '{"schema_version": 1, "status": "ok"}'))
    raw.commit()
    with pytest.raises(InputError, match="does not match the results schema"):
        store.records()


def test_a_newer_schema_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "r.sqlite"
    Store(path).close()
    raw = sqlite3.connect(path)
    raw.execute("PRAGMA user_version = 99")
    raw.close()
    with pytest.raises(InputError, match="schema version 99"):
        Store(path)


def test_bad_paths_raise_input_errors(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="no results store"):
        Store(tmp_path / "missing.sqlite", readonly=True)
    junk = tmp_path / "junk.sqlite"
    junk.write_bytes(b"this is not a database" * 100)
    with pytest.raises(InputError, match=r"cannot open it|opening it failed"):
        Store(junk)


def test_readonly_store_reads_but_cannot_write(tmp_path: Path) -> None:
    path = tmp_path / "r.sqlite"
    with Store(path) as s:
        s.write_cell(ok(cell(), 1.0))
    with Store(path, readonly=True) as s:
        assert len(s.records()) == 1
        with pytest.raises(InputError, match="read-only"):
            s.write_cell(ok(cell(1), 1.0))
        assert count_attempts(s) == 1


def test_default_path_env_var_and_explicit_path(monkeypatch: pytest.MonkeyPatch,
                                                tmp_path: Path) -> None:
    monkeypatch.delenv(ENV_VAR, raising=False)
    from platformdirs import user_data_path

    assert default_store_path() == user_data_path("lsbench", appauthor=False) / "results.sqlite"
    monkeypatch.setenv(ENV_VAR, str(tmp_path / "env.sqlite"))
    assert default_store_path() == tmp_path / "env.sqlite"
    assert resolve_store_path(None) == tmp_path / "env.sqlite"
    assert resolve_store_path(tmp_path / "x.sqlite") == tmp_path / "x.sqlite"


WRITER = textwrap.dedent("""
    import sys
    from datetime import UTC, datetime
    from lsbench.storage.provenance import environment
    from lsbench.storage.records import CellInfo, Metric, MetricRecord, Provenance
    from lsbench.storage.store import Store

    prov = Provenance(environment=environment(), options={}, wall_time_s=0.0,
                      timestamp=datetime(2026, 1, 1, tzinfo=UTC))
    with Store(sys.argv[1]) as store:
        for seed in range(10**6):
            info = CellInfo(suite="s", task="t", task_version="1", approximator="a",
                            approximator_version="1", approximator_kind="numeric",
                            options_hash="o", dataset_hash="d", seed=seed)
            store.write_cell([MetricRecord(cell=info, provenance=prov,
                                           metric=Metric(name=f"m{i}", value=float(i)))
                              for i in range(20)])
            if seed == 5:
                print("ready", flush=True)
""")


def test_sigkill_mid_run_leaves_only_whole_cells(tmp_path: Path) -> None:
    path = tmp_path / "r.sqlite"
    with subprocess.Popen([sys.executable, "-c", WRITER, str(path)], stdout=subprocess.PIPE,
                          text=True) as proc:  # closes the pipe: no ResourceWarning
        assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
        time.sleep(0.3)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    with Store(path) as store:
        records = store.records()
        cells = count_attempts(store)
    assert cells > 5
    # Every stored cell has all 20 of its records: no transaction was torn.
    assert len(records) == 20 * cells
