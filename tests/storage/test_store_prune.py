"""`lsbench store prune`: the one exception to the append-only store, counted before it
deletes, by suite, approximator, label, the current suite file, or one import."""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path

import pytest
from runnerkit import GATE_PLUGIN, GATE_SUITE

from lsbench.cli import main
from lsbench.storage.store import APPLICATION_ID, MIGRATIONS, PruneSelection, Store


@pytest.fixture
def env(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> dict[str, Path]:
    monkeypatch.setenv("LSBENCH_PLUGINS", "")
    monkeypatch.setenv("LSBENCH_DATA", str(tmp_path / "data"))
    (tmp_path / "gate.py").write_text(GATE_PLUGIN)
    (tmp_path / "cc.json").write_text(json.dumps(GATE_SUITE))
    return {"tmp": tmp_path, "plugin": tmp_path / "gate.py", "suite": tmp_path / "cc.json",
            "store": tmp_path / "r.sqlite"}


def _run(env: dict[str, Path], store: Path | None = None, *more: str) -> int:
    return main(["run", "--suite", str(env["suite"]), "--plugin", str(env["plugin"]),
                 "--store", str(store or env["store"]), "--quiet", "--format", "md",
                 "--in-process", *more])


def _prune(env: dict[str, Path], *criteria: str, store: Path | None = None) -> int:
    return main(["store", "prune", "--store", str(store or env["store"]), *criteria])


def _rows(store: Path) -> list[str]:
    with Store(store) as opened:
        return sorted({r.cell.row_name for r in opened.records()})


def test_dry_run_lists_what_would_go_and_deletes_nothing(
        env: dict[str, Path], capsys: pytest.CaptureFixture[str]) -> None:
    assert _run(env) == 0
    capsys.readouterr()
    assert _prune(env, "--approximator", "fast-b", "--dry-run") == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("1 cell attempts (") and out[0].endswith(
        "records) match approximator=fast-b: would delete them")
    assert out[1].startswith("  cc · fast-b · accuracy · seed 0: ok, ")
    assert _rows(env["store"]) == ["fast-a", "fast-b", "fast-c", "gate"]


def test_prune_counts_then_deletes_what_matches_every_criterion(
        env: dict[str, Path], capsys: pytest.CaptureFixture[str]) -> None:
    assert _run(env) == 0
    capsys.readouterr()
    assert _prune(env, "--suite", "cc", "--label", "fast-c", "--label", "gate") == 0
    first, last = capsys.readouterr().out.splitlines()
    assert first.startswith("2 cell attempts (") and "deleting them" in first
    assert last.startswith("deleted 2 cell attempts (")
    assert _rows(env["store"]) == ["fast-a", "fast-b"]
    with sqlite3.connect(env["store"]) as db:
        (criteria, cells), = db.execute("SELECT criteria, cells FROM prunes").fetchall()
        assert (criteria, cells) == ("suite=cc, label=fast-c, label=gate", 2)
        with pytest.raises(sqlite3.IntegrityError, match="append-only"):
            db.execute("DELETE FROM cells")  # the exception ends with the prune
    assert _run(env) == 0  # the pruned cells run again; the others are stored
    assert "2 ran, 2 already stored" in capsys.readouterr().out


def test_not_in_suite_file_drops_configurations_the_suite_no_longer_has(
        env: dict[str, Path], capsys: pytest.CaptureFixture[str]) -> None:
    assert _run(env) == 0
    edited = {**GATE_SUITE, "approximators": [a for a in GATE_SUITE["approximators"]  # type: ignore
                                         if a["name"] != "fast-b"]}
    trimmed = env["tmp"] / "trimmed.json"
    trimmed.write_text(json.dumps(edited))
    capsys.readouterr()
    assert _prune(env, "--not-in-suite-file", str(trimmed), "--plugin",
                  str(env["plugin"])) == 0
    assert "match not-in-suite-file=cc" in capsys.readouterr().out
    assert _rows(env["store"]) == ["fast-a", "fast-c", "gate"]


def test_an_import_can_be_dropped_again(env: dict[str, Path],
                                        capsys: pytest.CaptureFixture[str]) -> None:
    assert _run(env) == 0
    exported = env["tmp"] / "cc-results.json"
    assert main(["export", "--suite", str(env["suite"]), "--store", str(env["store"]),
                 "--out", str(exported)]) == 0
    mine = env["tmp"] / "mine.sqlite"
    assert _run(env, mine, "--approximator", "fast-a") == 0  # computed here: stays
    assert main(["import", str(exported), "--store", str(mine), "--format", "md"]) == 0
    out = capsys.readouterr().out
    assert "(import 1: " in out and "store prune --import 1" in out
    assert main(["store", "imports", "--store", str(mine), "--format", "json"]) == 0
    (listed,) = json.loads(capsys.readouterr().out)
    assert (listed["id"], listed["suite"], listed["cells"]) == (1, "cc", 3)
    assert _prune(env, "--import", "1", store=mine) == 0
    assert _rows(mine) == ["fast-a"]
    capsys.readouterr()
    assert _prune(env, "--import", "9", store=mine) == 2
    err = capsys.readouterr().err
    assert "--import 9: no such import in" in err and "(its imports: 1)" in err


def test_prune_without_a_criterion_is_refused(env: dict[str, Path],
                                              capsys: pytest.CaptureFixture[str]) -> None:
    assert _run(env) == 0
    assert _prune(env) == 2
    assert "prune needs at least one criterion" in capsys.readouterr().err
    assert len(_rows(env["store"])) == 4


def test_a_version_3_store_gains_import_ids_and_can_be_pruned(tmp_path: Path) -> None:
    path = tmp_path / "old.sqlite"
    db = sqlite3.connect(path, isolation_level=None)
    for migrate in MIGRATIONS[:3]:
        migrate(db)
    db.execute(f"PRAGMA application_id = {APPLICATION_ID}")
    db.execute("PRAGMA user_version = 3")
    db.execute("INSERT INTO cells (key, suite, task, approximator, seed, status, written_at) "
               "VALUES ('k', 'old', 'accuracy', 'x', 0, 'ok', '2025-01-01')")
    db.close()
    with Store(path) as store:
        assert store.version == 4 and store.imports() == []
        (pruned,) = store.prune(PruneSelection(suites=("old",)))
        assert (pruned.key, pruned.import_id, pruned.records) == ("k", None, 0)
        assert store.count_cells() == 0
