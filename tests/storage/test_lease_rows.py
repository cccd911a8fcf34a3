"""Lease rows are checked where they are read, and a store that refuses a write mid-run
ends the run at once, with each cell's own reason."""

from __future__ import annotations

import json
import sqlite3
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

import pytest
from runnerkit import SPLITS, Exact, Mean, suite

from lsbench.cli import main
from lsbench.execution.plan import Cell, expand, group_cells
from lsbench.execution.runner import SequentialExecutor, run_suite
from lsbench.plugins import get_registry
from lsbench.storage.records import Record
from lsbench.storage.store import Holder, Store

# What a hand-edited or foreign row may hold in its expiry, as SQL literals.
BAD_EXPIRIES = {"far": "1e12", "never": "'never'", "overflow": "9e999", "nan": "'nan'",
                "blob": "x'00'", "past": "-1e300"}


def _row(path: Path, key: str, expires_sql: str, *, host: str = "otherhost",
         pid: str = "7") -> None:
    Store(path).close()
    with sqlite3.connect(path) as db:
        db.execute("INSERT OR REPLACE INTO leases (key, holder, host, pid, expires, label) "
                   f"VALUES (?, ?, ?, {pid}, {expires_sql}, 'c')", (key, f"{host}:t", host))


@pytest.fixture
def odd_leases(tmp_path: Path) -> Path:
    path = tmp_path / "r.sqlite"
    for key, expires in BAD_EXPIRIES.items():
        _row(path, key, expires)
    _row(path, "pid", "1e6 * 1e6 * 1e6", pid="'seven'")
    return path


def test_store_leases_shows_every_row_whatever_its_expiry(
        odd_leases: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["store", "leases", "--store", str(odd_leases), "--format", "json"]) == 0
    out, err = capsys.readouterr()
    rows = {r["key"]: r for r in json.loads(out)}
    assert set(rows) == {*BAD_EXPIRIES, "pid"} and "Traceback" not in err
    assert rows["far"]["state"] == "live"  # a valid, far expiry: capped when claimed
    for key in ("never", "overflow", "nan", "blob", "pid"):
        assert rows[key]["state"] == "malformed" and rows[key]["problem"], rows[key]
    assert rows["past"]["state"] == "stale"
    for fmt in ("md", "csv"):
        assert main(["store", "leases", "--store", str(odd_leases), "--format", fmt]) == 0
        assert "malformed" in capsys.readouterr().out


def test_store_leases_clear_drops_the_malformed_rows(
        odd_leases: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["store", "leases", "--store", str(odd_leases), "--clear"]) == 0
    assert "cleared 6 stale leases" in capsys.readouterr().out
    with Store(odd_leases) as store:
        assert [lease.key for lease in store.leases()] == ["far"]


def test_a_malformed_lease_does_not_withhold_its_cell(odd_leases: Path) -> None:
    with Store(odd_leases) as store:
        taken = store.claim([*BAD_EXPIRIES, "pid"], Holder(), ttl=5)
    assert sorted(taken) == sorted({*BAD_EXPIRIES, "pid"} - {"far"})


@pytest.mark.parametrize("force", [True, False])
@pytest.mark.parametrize("expires", ["'never'", "9e999", "'nan'", "x'00'"])
def test_run_force_and_a_plain_run_read_a_bad_lease_row(tmp_path: Path, expires: str,
                                                        force: bool) -> None:
    """A malformed row withholds nothing: the cell runs at once (an infinite expiry read
    as a far one would make the run wait three TTLs, six minutes, for another host)."""
    cells = expand(suite(), approximators=[Exact], splits=SPLITS, tasks=["accuracy"],
                   registry=get_registry())
    path = tmp_path / "r.sqlite"
    _row(path, cells[0].key, expires)
    start = time.monotonic()
    with Store(path) as store:
        summary = run_suite(cells, store, force=force)
        assert summary.exit_code == 0, summary
        assert cells[0].key in store.completed_keys()
        assert store.leases() == []
    assert time.monotonic() - start < 30


def test_store_leases_shows_a_far_and_a_long_past_expiry_as_text(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "r.sqlite"
    _row(path, "far", "1e12")
    _row(path, "past", "-1e300")
    assert main(["store", "leases", "--store", str(path)]) == 0
    out, err = capsys.readouterr()
    assert "after 9999-12-31" in out and "before 0001-01-01" in out and err == ""


def _locker(path: Path) -> sqlite3.Connection:
    locker = sqlite3.connect(path, isolation_level=None)
    locker.execute("BEGIN IMMEDIATE")  # another program holds the write lock
    return locker


def _many_cells() -> list[Cell]:
    return expand(suite(), approximators=[Exact, Mean], splits=SPLITS, tasks=["accuracy"],
                  seeds=[0, 1, 2, 3, 4, 5], registry=get_registry())


def test_a_store_locked_between_groups_stops_the_claims(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("LSBENCH_STORE_BUSY_TIMEOUT_S", "1")
    cells = _many_cells()
    assert len(group_cells(cells)) == 7
    path = tmp_path / "r.sqlite"
    lockers: list[sqlite3.Connection] = []
    messages: list[str] = []

    def lock_after_first(cell: Cell, status: str) -> None:
        if not lockers and status == "ok":
            lockers.append(_locker(path))

    start = time.monotonic()
    try:
        with Store(path) as store:
            summary = run_suite(cells, store, on_done=lock_after_first,
                                on_wait=messages.append)
    finally:
        for locker in lockers:
            locker.execute("ROLLBACK")
            locker.close()
    elapsed = time.monotonic() - start
    # One wait of the busy timeout, not one per group (and none to release leases).
    assert elapsed < 3.5, elapsed
    assert summary.exit_code == 2 and summary.ran == 1
    assert summary.missing == []  # not "no run computed it": each says why
    reasons = [reason for _, reason in summary.unstored]
    assert len(reasons) == len(cells) - 1
    assert "database is locked" in reasons[0] and reasons[0].startswith("not run")
    assert all(r.startswith("not run: the store refused an earlier write") for r in reasons[1:])
    assert all("database is locked" in r for r in reasons)
    assert any("no more cells are claimed" in m for m in messages), messages


class _LockingExecutor:
    """Runs in this process, and locks the store once the second group is claimed."""

    def __init__(self, path: Path) -> None:
        self.path, self.ran = path, 0
        self.lockers: list[sqlite3.Connection] = []

    def map(self, fn: Callable[[Cell], list[Record]], cells: Sequence[Cell], *,
            claim: Callable[[Sequence[Cell]], list[Cell]] | None = None,
            ) -> Iterator[tuple[Cell, list[Record]]]:
        assert claim is not None
        for number, group in enumerate(group_cells(cells)):
            for cell in claim(group):
                if number == 1 and not self.lockers:
                    self.lockers.append(_locker(self.path))
                self.ran += 1
                yield cell, fn(cell)


def test_a_store_locked_mid_group_stops_the_run_with_each_cells_reason(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("LSBENCH_STORE_BUSY_TIMEOUT_S", "1")
    cells = _many_cells()
    path = tmp_path / "r.sqlite"
    executor = _LockingExecutor(path)
    start = time.monotonic()
    try:
        with Store(path) as store:
            summary = run_suite(cells, store, executor=executor)
    finally:
        for locker in executor.lockers:
            locker.execute("ROLLBACK")
            locker.close()
    assert time.monotonic() - start < 3.5
    assert executor.ran == 2  # nothing is computed once the store refused a cell
    assert summary.exit_code == 2 and summary.ran == 1 and summary.missing == []
    (first, reason), *rest = summary.unstored
    assert first.key == group_cells(cells)[1][0].key
    assert "database is locked" in reason and not reason.startswith("not run")
    assert len(rest) == len(cells) - 2
    assert all(r.startswith("not run: the store refused an earlier write") for _, r in rest)


def test_run_on_a_locked_store_says_each_cells_reason_and_stops_at_once(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    """The command: the progress line says that the run stops, its summary counts the
    cells the store refused, and each one's reason is on its own line."""
    from lsbench import api

    monkeypatch.setenv("LSBENCH_STORE_BUSY_TIMEOUT_S", "1")
    monkeypatch.setenv("LSBENCH_DATA", str(tmp_path / "data"))
    path = tmp_path / "r.sqlite"
    Store(path).close()
    executor = _LockingExecutor(path)
    monkeypatch.setattr(api, "make_executor", lambda **kwargs: executor)
    start = time.monotonic()
    try:
        code = main(["run", "--suite", "docs/tutorial/tiny.json", "--task", "accuracy",
                     "--store", str(path), "--format", "md", "--in-process"])
    finally:
        for locker in executor.lockers:
            locker.execute("ROLLBACK")
            locker.close()
    elapsed = time.monotonic() - start
    out, err = capsys.readouterr()
    assert code == 2, err
    assert elapsed < 30, elapsed
    assert "no more cells are claimed" in err
    assert "no run computed it" not in err + out
    refused = [line for line in err.splitlines() if line.startswith("not stored: ")]
    assert len(refused) >= 2 and "database is locked" in refused[0]
    assert all("not run: the store refused an earlier write" in line for line in refused[1:])
    assert f"{len(refused)} NOT STORED (the store refused them)" in out


def test_a_healthy_run_is_unchanged(tmp_path: Path) -> None:
    cells = _many_cells()
    with Store(tmp_path / "r.sqlite") as store:
        summary = run_suite(cells, store, executor=SequentialExecutor())
        assert store.leases() == []
    assert summary.exit_code == 0 and summary.ran == len(cells)


def test_a_million_refused_cells_are_said_in_a_few_lines() -> None:
    from lsbench.cli.run import _unstored_lines
    from lsbench.execution.runner import RunSummary

    cells = _many_cells()
    summary = RunSummary(total=25, unstored=[(cells[0], "locked")] + [
        (cells[1], "not run: the store refused an earlier write (locked)")] * 24)
    lines = _unstored_lines(summary, shown=5)
    assert len(lines) == 6 and "locked; it runs again" in lines[0]
    assert lines[-1] == ("not stored: 20 more cells: 20 not run: the store refused an "
                         "earlier write (locked)")
