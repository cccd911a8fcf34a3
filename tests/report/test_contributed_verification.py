"""Contributed files prove what they claim: a shipped suite's data and reference, one
reference, each content once, no link out of the folder, and no folder the publish
writes into."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import pytest
from tinykit import export_tiny

from lsbench.cli import main
from lsbench.plugins import get_registry
from lsbench.report.contributed import verify_contributed


@pytest.fixture(scope="module")
def exported(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    return export_tiny(tmp_path_factory.mktemp("contributed"))


def contribute(source: Path, folder: Path, who: str, change: Any = None) -> Path:
    data = json.loads(source.read_text())
    if change is not None:
        change(data)
    target = folder / who / "tiny.json"
    target.parent.mkdir(parents=True, exist_ok=True)
    target.write_text(json.dumps(data))
    return target


def refused(folder: Path, store: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
            ) -> str:
    out = tmp_path / "out"
    assert main(["publish", "--store", str(store), "--out", str(out),
                 "--contributed", str(folder)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert not out.exists()
    return err


def test_a_file_claiming_a_shipped_suite_with_other_data_is_refused(
        exported: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    def as_quick(data: dict[str, Any]) -> None:
        # Claims the shipped suite by name alone: its data is then the shipped suite's.
        del data["suite_definition"], data["suite_hash"]
        data["suite"] = "quick"
        for record in data["records"]:
            record["cell"]["suite"] = "quick"

    bad = contribute(exported["file"], tmp_path / "c", "mallory", as_quick)
    err = refused(tmp_path / "c", exported["store"], tmp_path, capsys)
    assert str(bad) in err and "field cell.dataset_hash" in err and "'quick'" in err, err


def test_two_reference_configurations_are_refused(
        exported: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    def two(data: dict[str, Any]) -> None:
        for record in data["records"]:
            if record["cell"]["approximator"] == "chebyshev":
                record["cell"]["reference"] = True

    contribute(exported["file"], tmp_path / "c", "mallory", two)
    err = refused(tmp_path / "c", exported["store"], tmp_path, capsys)
    assert "2 reference configurations" in err and "chebyshev" in err, err


def test_a_link_out_of_the_folder_is_refused(
        exported: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    outside = tmp_path / "elsewhere" / "tiny.json"
    outside.parent.mkdir()
    shutil.copy(exported["file"], outside)
    (tmp_path / "c" / "eve").mkdir(parents=True)
    (tmp_path / "c" / "eve" / "tiny.json").symlink_to(outside)
    err = refused(tmp_path / "c", exported["store"], tmp_path, capsys)
    assert "outside" in err and "eve" in err, err
    shutil.rmtree(tmp_path / "c")
    (tmp_path / "c").mkdir()
    (tmp_path / "c" / "eve").symlink_to(outside.parent)
    err = refused(tmp_path / "c", exported["store"], tmp_path, capsys)
    assert "outside" in err, err


def test_the_same_content_under_two_names_is_shown_once(
        exported: dict[str, Path], tmp_path: Path) -> None:
    folder = tmp_path / "c"
    contribute(exported["file"], folder, "alice")
    contribute(exported["file"], folder, "alice-again")
    contributions = verify_contributed(folder, declarations=get_registry().metric_declarations(),
                                       splits=get_registry().splits())
    assert [c.who for c in contributions] == ["alice"]
    out = tmp_path / "out"
    assert main(["publish", "--store", str(exported["store"]), "--out", str(out),
                 "--contributed", str(folder)]) == 0
    board = json.loads((out / "community" / "board.json").read_text())
    rows = [(r["who"], r["approximator"]) for r in board]
    assert rows.count(("alice", "chebyshev")) == 1 and not any(
        who == "alice-again" for who, _ in rows)


def test_the_community_readme_names_the_folder_passed(
        exported: dict[str, Path], tmp_path: Path) -> None:
    folder = tmp_path / "mine"
    contribute(exported["file"], folder, "alice")
    out = tmp_path / "out"
    assert main(["publish", "--store", str(exported["store"]), "--out", str(out),
                 "--contributed", str(folder)]) == 0
    readme = (out / "community" / "README.md").read_text()
    assert f"`{folder.as_posix()}/`" in readme and "leaderboards/contributed" not in readme


def test_publishing_into_the_contributed_folder_is_refused_every_time(
        exported: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    folder = tmp_path / "d"
    contribute(exported["file"], folder, "alice")
    for _ in range(2):
        assert main(["publish", "--store", str(exported["store"]), "--out", str(folder),
                     "--contributed", str(folder)]) == 2
        err = capsys.readouterr().err
        assert "--contributed" in err and "community" in err, err
    assert not (folder / "community").exists()
    # The shipped layout, contributions in a folder of the output's own, publishes twice.
    (folder / "contributed").mkdir()
    shutil.move(str(folder / "alice"), str(folder / "contributed" / "alice"))
    for _ in range(2):
        assert main(["publish", "--store", str(exported["store"]), "--out", str(folder),
                     "--contributed", str(folder / "contributed")]) == 0
