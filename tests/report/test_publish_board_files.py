"""`lsbench publish` writes a board that reproduces itself (suite.json, checkpoints),
refuses boards that would be confused (two datasets under one suite name, reserved
names), and swaps each suite's folder in whole."""

from __future__ import annotations

import copy
import errno
import json
from pathlib import Path
from typing import Any

import pytest

from lsbench.cli import main

SUITE: dict[str, Any] = {
    "name": "tiny-pub", "reference": "newton",
    "dataset": {"seed": 5, "n": 51, "A": 1.0,
                "splits": {"train": {"size": 32}, "test": {"size": 12}},
                "train_split": "train", "val_split": None},
    "approximators": [{"name": "newton"}, {"name": "chebyshev"},
                      {"name": "krr-laplace",
                       "options": {"length_scales": [2.0], "alphas": [1e-8]}}],
    "tasks": [{"name": "accuracy", "splits": ["test"]}],
    "seeds": [0],
}


@pytest.fixture(autouse=True)
def _data(monkeypatch: pytest.MonkeyPatch, tmp_path_factory: pytest.TempPathFactory) -> None:
    monkeypatch.setenv("LSBENCH_DATA", str(tmp_path_factory.getbasetemp() / "data"))


def run(root: Path, suite: dict[str, Any], store: Path, *, keep: Path | None = None) -> Path:
    from lsbench.api import run_suite

    path = root / f"{suite['name']}-{suite['dataset']['seed']}.json"
    path.write_text(json.dumps(suite))
    summary = run_suite(path, store=store, in_process=True, reuse_checkpoints=keep)
    assert summary.exit_code == 0, summary.failures
    return path


def run_beside(root: Path, suite: dict[str, Any], store: Path) -> None:
    """``suite`` run into a store of its own, its cells then written into ``store`` as
    they are: a store holding one suite name on two datasets, as run made them before it
    refused a second dataset under a stored suite name."""
    from lsbench.storage.store import Store

    side = root / f"side-{suite['dataset']['seed']}.sqlite"
    run(root, suite, side)
    with Store(side, readonly=True) as source:
        cells: dict[str, list[Any]] = {}
        for record in source.records():
            cells.setdefault(record.cell.key(), []).append(record)
    with Store(store) as target:
        for records in cells.values():
            target.write_cell(records)


def publish(store: Path, out: Path, *flags: str) -> int:
    return main(["publish", "--store", str(store), "--out", str(out), *flags])


def test_a_published_board_reproduces_itself(tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    store, kept, out = tmp_path / "s.sqlite", tmp_path / "kept", tmp_path / "out"
    suite_file = run(tmp_path, SUITE, store, keep=kept)
    assert publish(store, out, "--suite-file", str(suite_file), "--checkpoints",
                   str(kept)) == 0
    board = out / "tiny-pub"
    assert json.loads((board / "suite.json").read_text())["name"] == "tiny-pub"
    assert (board / "checkpoints" / "krr-laplace" / "seed-0" / "krr_laplace.json").is_file()
    capsys.readouterr()
    assert main(["reproduce", str(board), "--in-process", "--quiet", "--format", "md"]) == 0
    assert capsys.readouterr().out.splitlines()[0] == (
        f"reproduce {board}: 3 rows checked, 0 skipped")
    # Published twice: byte for byte the same files, checkpoints included.
    first = {p: p.read_bytes() for p in sorted(board.rglob("*")) if p.is_file()}
    assert publish(store, out, "--suite-file", str(suite_file), "--checkpoints",
                   str(kept)) == 0
    assert {p: p.read_bytes() for p in sorted(board.rglob("*")) if p.is_file()} == first


def test_without_kept_checkpoints_publish_says_how_to_keep_them(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    store, out = tmp_path / "s.sqlite", tmp_path / "out"
    run(tmp_path, SUITE, store)
    assert publish(store, out) == 0
    err = capsys.readouterr().err
    assert "no suite.json written" in err and "--suite-file" in err
    assert "krr-laplace seed 0" in err and "--reuse-checkpoints DIR" in err
    assert not (out / "tiny-pub" / "checkpoints").exists()


def test_two_datasets_under_one_suite_name_are_refused(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    store, out = tmp_path / "s.sqlite", tmp_path / "out"
    other = copy.deepcopy(SUITE)
    other["dataset"]["seed"] = 6
    run(tmp_path, {**SUITE, "approximators": SUITE["approximators"][:2]}, store)
    run_beside(tmp_path, {**other, "approximators": other["approximators"][:2]}, store)
    assert publish(store, out) == 2
    err = capsys.readouterr().err
    assert "on 2 datasets" in err and len(err.strip().splitlines()) == 1
    assert not (out / "tiny-pub").exists()


def test_leaderboard_refuses_two_datasets_under_one_suite_name_as_publish_does(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    store = tmp_path / "s.sqlite"
    other = copy.deepcopy(SUITE)
    other["dataset"]["seed"] = 6
    run(tmp_path, {**SUITE, "approximators": SUITE["approximators"][:2]}, store)
    assert main(["leaderboard", "--store", str(store), "--format", "md"]) == 0
    capsys.readouterr()
    run_beside(tmp_path, {**other, "approximators": other["approximators"][:2]}, store)
    for fmt in ("md", "json"):
        assert main(["leaderboard", "--store", str(store), "--format", fmt]) == 2
        out, err = capsys.readouterr()
        assert "on 2 datasets" in err and len(err.strip().splitlines()) == 1 and out == ""


@pytest.mark.parametrize("name", ["community", "index.html"])
def test_reserved_suite_names_are_refused_before_anything_is_written(
        name: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    store, out = tmp_path / "s.sqlite", tmp_path / "out"
    run(tmp_path, {**SUITE, "name": name, "approximators": SUITE["approximators"][:2]},
        store)
    assert publish(store, out) == 2
    assert "a name publish keeps for its own files" in capsys.readouterr().err
    assert not out.exists() or not any(out.iterdir())


def test_a_publish_that_fails_midway_leaves_the_previous_board_whole(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    import lsbench.report.publish as publishing

    store, out = tmp_path / "s.sqlite", tmp_path / "out"
    run(tmp_path, {**SUITE, "approximators": SUITE["approximators"][:2]}, store)
    assert publish(store, out) == 0
    board = out / "tiny-pub"
    before = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    run(tmp_path, SUITE, store)  # krr-laplace too: every file of the board changes
    real = publishing._write

    def full_disk(path: Path, data: str | bytes) -> None:
        if path.name == "index.html" and path.parent != out:
            raise OSError(errno.EFBIG, "File too large", str(path))
        real(path, data)

    monkeypatch.setattr(publishing, "_write", full_disk)
    assert publish(store, out) == 2
    assert "File too large" in capsys.readouterr().err
    after = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    assert after == before  # README, CSV and figures as old as results.json and index.html
    assert sorted(p.name for p in out.iterdir()) == sorted(p.name for p in [board,
                                                                            out / "index.html"])
