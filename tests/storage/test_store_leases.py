"""Leases are visible, clearable and capped; a run says when cells it was asked for are
neither stored nor in progress, and waits for those another run holds."""

from __future__ import annotations

import json
import socket
import sqlite3
import subprocess
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from datetime import UTC, datetime
from pathlib import Path

import pytest
from runnerkit import SPLITS, Exact, Mean, suite

from lsbench.cli import main
from lsbench.execution.cells import lost_records
from lsbench.execution.isolation import Lost
from lsbench.execution.plan import Cell, expand
from lsbench.execution.runner import run_suite
from lsbench.plugins import get_registry
from lsbench.storage.records import Record
from lsbench.storage.store import Holder, Store


def _cells() -> list[Cell]:
    return expand(suite(), approximators=[Exact, Mean], splits=SPLITS, tasks=["accuracy"],
                  registry=get_registry())


def _lease(path: Path, key: str, *, host: str, pid: int, ahead: float,
           label: str | None = None) -> None:
    Store(path).close()
    with sqlite3.connect(path) as db:
        db.execute("INSERT OR REPLACE INTO leases (key, holder, host, pid, expires, label) "
                   "VALUES (?, ?, ?, ?, ?, ?)",
                   (key, f"{host}:{pid}:t", host, pid, time.time() + ahead, label))


def _dead_pid() -> int:
    done = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True)
    return int(done.stdout)


@pytest.mark.parametrize("pid", [2**40, 0, -1])
def test_a_lease_with_a_pid_no_process_can_have_is_not_alive(tmp_path: Path, pid: int) -> None:
    path = tmp_path / "r.sqlite"
    _lease(path, "k", host=socket.gethostname(), pid=pid, ahead=100)
    with Store(path) as store:
        assert store.claim(["k"], Holder()) == ["k"]


def test_a_far_future_lease_counts_as_expiring_at_the_cap(tmp_path: Path) -> None:
    path = tmp_path / "r.sqlite"
    _lease(path, "k", host="otherhost", pid=1, ahead=1e6)
    with Store(path) as store:
        assert store.claim(["k"], Holder(), ttl=0.3) == []  # live: capped, not ignored
        (lease,) = store.leases()
        assert lease.expires <= time.time() + 3 * 0.3
        time.sleep(1.0)
        assert store.claim(["k"], Holder(), ttl=0.3) == ["k"]


def test_store_leases_lists_them_and_clear_drops_only_the_stale(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "r.sqlite"
    here = socket.gethostname()
    _lease(path, "live", host=here, pid=Holder().pid, ahead=100, label="exact · accuracy")
    _lease(path, "expired", host="otherhost", pid=7, ahead=-5)
    _lease(path, "dead", host=here, pid=_dead_pid(), ahead=100)
    assert main(["store", "leases", "--store", str(path), "--format", "json"]) == 0
    rows = {r["key"]: r for r in json.loads(capsys.readouterr().out)}
    assert {k: r["state"] for k, r in rows.items()} == {
        "live": "live", "expired": "stale", "dead": "stale"}
    assert rows["live"]["label"] == "exact · accuracy" and rows["expired"]["host"] == "otherhost"
    assert main(["store", "leases", "--store", str(path), "--clear", "--format", "md"]) == 0
    out = capsys.readouterr().out
    assert "cleared 2 stale leases" in out
    with Store(path) as store:
        assert [lease.key for lease in store.leases()] == ["live"]


def test_run_force_drops_stale_leases(tmp_path: Path) -> None:
    path = tmp_path / "r.sqlite"
    _lease(path, "elsewhere", host="otherhost", pid=7, ahead=-5)
    cells = _cells()[:1]
    with Store(path) as store:
        run_suite(cells, store, force=True)
        assert store.leases() == []


class _Dropping:
    """An executor that loses every cell without a word (a broken cluster adaptor)."""

    def map(self, fn: Callable[[Cell], list[Record]], cells: Sequence[Cell], *,
            claim: Callable[[Sequence[Cell]], list[Cell]] | None = None,
            ) -> Iterator[tuple[Cell, list[Record]]]:
        return iter(())


def test_cells_neither_stored_nor_in_progress_make_the_run_incomplete(tmp_path: Path) -> None:
    cells = _cells()
    with Store(tmp_path / "r.sqlite") as store:
        summary = run_suite(cells, store, executor=_Dropping())
    assert summary.exit_code == 1
    assert [cell.key for cell, _ in summary.missing] == [c.key for c in cells]
    assert all(reason == "no run computed it" for _, reason in summary.missing)


def test_a_cell_held_by_a_stopped_runner_is_named_so(tmp_path: Path) -> None:
    cells = _cells()
    path = tmp_path / "r.sqlite"
    dead = _dead_pid()
    with Store(path) as store:
        # A runner that stopped left its lease; the executor here never claims a cell.
        store.claim([cells[0].key], Holder(pid=dead, tag="gone"))
        summary = run_suite(cells, store, executor=_Dropping())
    reasons = {cell.key: reason for cell, reason in summary.missing}
    assert summary.exit_code == 1 and len(reasons) == len(cells)
    assert reasons[cells[0].key] == f"held by a runner that stopped ({socket.gethostname()}:{dead})"


def test_the_run_summary_says_how_many_cells_are_not_stored(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    from lsbench import api

    monkeypatch.setenv("LSBENCH_DATA", str(tmp_path / "data"))
    monkeypatch.setattr(api, "make_executor", lambda **kwargs: _Dropping())
    code = main(["run", "--suite", "docs/tutorial/tiny.json", "--approximator", "newton",
                 "--task", "accuracy", "--store", str(tmp_path / "r.sqlite"), "--quiet",
                 "--format", "md", "--in-process"])
    out, err = capsys.readouterr()
    assert code == 1
    assert "1 cells not stored: newton · accuracy · seed 0: no run computed it" in err
    assert "1 NOT STORED" in out


def test_a_run_waits_for_a_held_cell_and_runs_it_once_the_lease_lapses(
        tmp_path: Path) -> None:
    cells = _cells()
    path = tmp_path / "r.sqlite"
    messages: list[str] = []
    with Store(path) as store:
        rival = Holder(tag="rival")  # this process: alive, so only the expiry frees it
        assert store.claim([cells[0].key], rival, ttl=0.5) == [cells[0].key]
        summary = run_suite(cells, store, on_wait=messages.append)
        assert {c.key for c in cells} <= store.completed_keys()
    assert summary.exit_code == 0 and summary.ran == len(cells)
    assert len(messages) == 1 and messages[0].startswith(
        f"waiting for 1 cell ({cells[0].label()}) held by another run")


@pytest.mark.slow  # a whole subprocess run: `make test-slow`, in CI
def test_a_cell_that_failed_in_another_run_is_not_run_again(tmp_path: Path) -> None:
    cells = _cells()
    path = tmp_path / "r.sqlite"
    with Store(path) as store:
        rival = Holder(tag="rival")
        assert store.claim([cells[0].key], rival) == [cells[0].key]

        def rival_fails(message: str) -> None:
            lost = Lost("crash", "the rival's worker died", datetime.now(UTC), 0.1)
            with Store(path) as other:
                other.write_cell(lost_records(cells[0], lost))

        summary = run_suite(cells, store, on_wait=rival_fails)
        attempts = store.count_cells()
    assert summary.exit_code == 1 and attempts == len(cells)  # not computed twice
    (failure,) = summary.failures
    assert failure[0].key == cells[0].key
    assert failure[1] == "failed in another run on this store: the rival's worker died"
