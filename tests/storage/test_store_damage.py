"""The store refuses damage and strangers; publish writes nothing outside --out."""

from __future__ import annotations

import os
import shutil
import sqlite3
import stat
import subprocess
import sys
from pathlib import Path

import pytest
from storeutil import PROVENANCE, info

from lsbench.cli import main
from lsbench.errors import InputError
from lsbench.execution.plan import Cell
from lsbench.execution.runner import run_suite
from lsbench.plugins import get_registry
from lsbench.storage.records import CellInfo, FailureRecord, Metric, MetricRecord
from lsbench.storage.store import APPLICATION_ID, STORE_VERSION, Holder, Store, StoreError

FIXTURE = Path(__file__).parents[1] / "fixtures" / "store_v1.sqlite"


def ok(cell: CellInfo, reason_size: int = 1) -> list[MetricRecord]:
    return [MetricRecord(cell=cell, provenance=PROVENANCE,
                         metric=Metric(name=f"m{i}", value=float(i), unit="x" * reason_size))
            for i in range(3)]


def filled(path: Path, cells: int = 200) -> Path:
    with Store(path) as store:
        for seed in range(cells):
            store.write_cell(ok(info(seed), 50))
    db = sqlite3.connect(path)
    db.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    db.close()
    return path


def test_a_new_store_is_marked_and_versioned(tmp_path: Path) -> None:
    Store(tmp_path / "r.sqlite").close()
    db = sqlite3.connect(tmp_path / "r.sqlite")
    assert db.execute("PRAGMA application_id").fetchone()[0] == APPLICATION_ID
    assert db.execute("PRAGMA user_version").fetchone()[0] == STORE_VERSION


def test_another_applications_sqlite_file_is_refused_and_left_alone(tmp_path: Path,
                                                                    capsys: pytest.
                                                                    CaptureFixture[str]
                                                                    ) -> None:
    path = tmp_path / "other.sqlite"
    db = sqlite3.connect(path)
    db.execute("CREATE TABLE contacts (name TEXT)")
    db.commit()
    db.close()
    before = path.read_bytes()
    assert main(["import", str(FIXTURE), "--store", str(path)]) == 2
    assert main(["leaderboard", "--store", str(path)]) == 2
    err = capsys.readouterr().err
    assert "not an lsbench results store" in err and "Traceback" not in err
    assert path.read_bytes() == before  # no tables added, not switched to WAL
    assert not Path(f"{path}-wal").exists()


def test_a_store_from_the_previous_schema_is_migrated(tmp_path: Path) -> None:
    path = tmp_path / "old.sqlite"
    shutil.copy(FIXTURE, path)
    with Store(path, readonly=True) as store:  # read as it is, without migrating
        assert store.version == 1 and len(store.records()) == 3
    with Store(path) as store:
        assert store.version == STORE_VERSION
        assert [r.status for r in store.records()] == ["ok", "ok", "failed"]
        assert store.claim(["k"], Holder()) == ["k"]  # the leases table exists now
    db = sqlite3.connect(path)
    assert db.execute("PRAGMA user_version").fetchone()[0] == STORE_VERSION


def test_damaged_middle_pages_are_refused_at_open(tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    sound = filled(tmp_path / "sound.sqlite", cells=2)
    assert main(["publish", "--store", str(sound), "--out", str(tmp_path / "pub")]) == 0
    capsys.readouterr()  # its notes (no suite.json for suite s) are not the errors below
    results = tmp_path / "pub" / "s" / "results.json"
    path = filled(tmp_path / "r.sqlite")
    page = 4096
    size = path.stat().st_size
    assert size > 20 * page
    with path.open("r+b") as handle:
        handle.seek((size // page // 2) * page + 100)
        handle.write(os.urandom(2000))
    for args in (["leaderboard"], ["publish", "--out", str(tmp_path / "out")],
                 ["import", str(results)]):
        assert main([*args, "--store", str(path)]) == 2
        err = capsys.readouterr().err
        assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
        assert "damaged" in err or "malformed" in err, err
    assert not (tmp_path / "out").exists()
    assert main(["store", "check", "--store", str(path)]) == 2
    assert "damaged" in capsys.readouterr().err


def test_damage_on_the_last_page_is_one_line(tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    path = filled(tmp_path / "r.sqlite")
    with path.open("r+b") as handle:
        handle.seek(path.stat().st_size - 3000)
        handle.write(b"\xff" * 3000)
    code = main(["leaderboard", "--store", str(path)])
    err = capsys.readouterr().err
    assert code == 2 and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_store_check_passes_a_sound_store(tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    path = filled(tmp_path / "r.sqlite", cells=3)
    assert main(["store", "check", "--store", str(path)]) == 0
    assert "ok (3 cell attempts" in capsys.readouterr().out


def _as_ordinary_user(argv: list[str]) -> list[str]:
    """``argv`` run so that folder permissions bind: as root, without the capabilities
    that override them (util-linux's setpriv drops them from the bounding set)."""
    if os.geteuid() != 0:
        return argv
    return ["setpriv", "--bounding-set", "-dac_override,-dac_read_search", *argv]


def test_reporting_works_in_a_read_only_folder(tmp_path: Path) -> None:
    folder = tmp_path / "ro"
    folder.mkdir()
    path = filled(folder / "r.sqlite", cells=3)
    folder.chmod(stat.S_IRUSR | stat.S_IXUSR)
    try:
        probe = subprocess.run(_as_ordinary_user(["touch", str(folder / "probe")]),
                               capture_output=True)
        assert probe.returncode != 0  # the folder really is read-only to the commands
        for command in (["leaderboard", "--store", str(path), "--format", "csv"],
                        ["store", "check", "--store", str(path)]):
            done = subprocess.run(_as_ordinary_user([sys.executable, "-m", "lsbench.cli",
                                                     *command]),
                                  capture_output=True, text=True)
            assert done.returncode == 0, done.stderr
            assert "Traceback" not in done.stderr
    finally:
        folder.chmod(stat.S_IRWXU)


def test_read_only_reading_uses_immutable_mode_when_the_folder_is_read_only(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # Root ignores permissions, so stand in for the kernel's answer.
    path = filled(tmp_path / "r.sqlite", cells=3)
    real_access = os.access
    monkeypatch.setattr(os, "access", lambda p, mode: False if Path(p) == tmp_path
                        else real_access(p, mode))
    from lsbench.storage import store as store_module

    assert store_module._readonly_uri(path).endswith("mode=ro&immutable=1")
    with Store(path, readonly=True) as store:
        assert len(store.records()) == 9


class FullStore(Store):
    """A store whose disk fills after ``room`` more cells (SQLite's own SQLITE_FULL)."""

    def __init__(self, path: Path, room_pages: int) -> None:
        super().__init__(path)
        pages = self._db.execute("PRAGMA page_count").fetchone()[0]
        self._db.execute(f"PRAGMA max_page_count = {pages + room_pages}")


def test_a_full_disk_reports_every_unstored_cell_and_they_run_again(tmp_path: Path) -> None:
    from runnerkit import SPLITS, Exact, suite

    from lsbench.execution.plan import expand

    cells: list[Cell] = expand(suite(), approximators=[Exact], splits=SPLITS, seeds=[0, 1],
                               tasks=["accuracy"], registry=get_registry())
    path = tmp_path / "r.sqlite"
    Store(path).close()
    with FullStore(path, room_pages=3) as store:
        summary = run_suite(cells, store)
    assert summary.unstored and summary.exit_code == 2
    assert all("full" in reason for _, reason in summary.unstored)
    with Store(path) as store:
        stored = store.completed_keys()
        assert {c.key for c, _ in summary.unstored}.isdisjoint(stored)
        again = run_suite(cells, store)
    assert again.exit_code == 0 and again.ran == len(summary.unstored)
    assert again.skipped == len(cells) - len(summary.unstored)


def test_a_store_error_on_write_is_a_store_error(tmp_path: Path) -> None:
    with Store(tmp_path / "r.sqlite") as store:
        store._db.execute("PRAGMA query_only = 1")
        with pytest.raises(StoreError, match="writing a cell failed"):
            store.write_cell(ok(info()))


# -- publish trusts nothing it reads -----------------------------------------------------

def hostile_store(path: Path, suite_column: str) -> Path:
    with Store(path) as store:
        store.write_cell(ok(info()))
    db = sqlite3.connect(path)
    payload = db.execute("SELECT payload FROM records LIMIT 1").fetchone()[0]
    db.execute("INSERT INTO cells (key, suite, task, approximator, seed, status, written_at) "
               "VALUES ('k', ?, 'accuracy', 'newton', 0, 'ok', 'now')", (suite_column,))
    db.execute("INSERT INTO records (cell_id, payload) VALUES (last_insert_rowid(), ?)",
               (payload,))
    db.commit()
    db.close()
    return path


@pytest.mark.parametrize("name", ["../../evil", "..", "a/b", "/abs", "x\x1b[2J"])
def test_publish_refuses_a_hostile_suite_name_before_writing(
        tmp_path: Path, name: str, capsys: pytest.CaptureFixture[str]) -> None:
    store = hostile_store(tmp_path / "r.sqlite", name)
    out = tmp_path / "deep" / "er" / "out"
    assert main(["publish", "--store", str(store), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "not a valid suite name" in err and "Traceback" not in err
    assert "\x1b" not in err
    assert [p for p in tmp_path.rglob("*") if not p.name.startswith("r.sqlite")] == []
    assert not (tmp_path.parent / "evil").exists()


def test_publish_refuses_a_record_filed_under_another_suite(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    store = hostile_store(tmp_path / "r.sqlite", "other")
    out = tmp_path / "out"
    assert main(["publish", "--store", str(store), "--out", str(out)]) == 2
    assert "files a record of suite 's' under suite 'other'" in capsys.readouterr().err
    assert not out.exists()


def test_readonly_store_refuses_an_empty_file(tmp_path: Path) -> None:
    (tmp_path / "empty.sqlite").write_bytes(b"")
    with pytest.raises(InputError, match="holds no results"):
        Store(tmp_path / "empty.sqlite", readonly=True)


def test_failed_records_are_stored_as_before(tmp_path: Path) -> None:
    failure = FailureRecord(cell=info(), provenance=PROVENANCE, error_type="E", reason="boom")
    with Store(tmp_path / "r.sqlite") as store:
        store.write_cell([failure])
        # Stored, and not a completed cell: a rerun tries it again.
        assert store.completed_keys() == frozenset()
    with Store(tmp_path / "r.sqlite", readonly=True) as store:
        (stored,) = store.records()
    assert isinstance(stored, FailureRecord)
    assert (stored.cell, stored.error_type, stored.reason) == (info(), "E", "boom")
