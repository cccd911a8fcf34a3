"""An export embeds its suite's definition and hash; import and ``publish --contributed``
check a file against the suite it embeds, and a contribution's suite must be shipped or
embedded."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from tinykit import ROOT, TINY, export_tiny

from lsbench.cli import main
from lsbench.storage.exchange import read_results_file
from lsbench.storage.provenance import stable_hash
from lsbench.storage.records import ResultsFile, suite_hash
from lsbench.suites import Suite, load_suite


@pytest.fixture(scope="module")
def exported(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    return export_tiny(tmp_path_factory.mktemp("embedding"))


def one_line(code: int, err: str, *needles: str) -> None:
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    for needle in needles:
        assert needle in err, (needle, err)


def edited(source: Path, folder: Path, change: Any) -> Path:
    """A copy of ``source`` at ``folder/mallory/tiny.json``, changed by ``change(data)``."""
    data = json.loads(source.read_text())
    change(data)
    target = folder / "mallory" / "tiny.json"
    target.parent.mkdir(parents=True, exist_ok=True)
    target.write_text(json.dumps(data))
    return target


def rehash(data: dict[str, Any]) -> None:
    """Recompute the embedded hash, as a forger who edits the definition would."""
    data["suite_hash"] = suite_hash(Suite.model_validate(data["suite_definition"]))


def refused_both_ways(path: Path, store: Path, tmp_path: Path,
                      capsys: pytest.CaptureFixture[str], *needles: str) -> None:
    """``lsbench import`` and ``lsbench publish --contributed`` both refuse ``path``."""
    target = tmp_path / "target.sqlite"
    code = main(["import", str(path), "--store", str(target)])
    one_line(code, capsys.readouterr().err, str(path), *needles)
    out = tmp_path / "out"
    code = main(["publish", "--store", str(store), "--out", str(out),
                 "--contributed", str(path.parent.parent)])
    one_line(code, capsys.readouterr().err, str(path), *needles)
    assert not out.exists()


# -- what an export writes --------------------------------------------------------------

def test_an_export_embeds_the_validated_suite_and_its_hash(exported: dict[str, Path]) -> None:
    data = json.loads(exported["file"].read_text())
    suite = load_suite(TINY)
    assert data["suite_definition"] == suite.model_dump(mode="json")
    # The hash of the definition's JSON, fields at their defaults left out: a field
    # written out at its default (or one the schema gains later) leaves it as it was.
    assert data["suite_hash"] == suite_hash(suite) == stable_hash(
        suite.model_dump(mode="json", exclude_defaults=True), length=32)
    without_defaults = json.loads(TINY.read_text())
    del without_defaults["reference"], without_defaults["seeds"]
    assert suite_hash(Suite.model_validate(without_defaults)) == data["suite_hash"]
    results = read_results_file(exported["file"])
    assert results.suite_definition == suite and results.suite == suite.name


def test_an_export_by_a_bare_name_embeds_nothing_and_says_so(
        exported: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "bare.json"
    assert main(["export", "--suite", "tiny", "--store", str(exported["store"]),
                 "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "embeds no suite definition" in err and "--suite FILE.json" in err, err
    data = json.loads(out.read_text())
    assert "suite_definition" not in data and "suite_hash" not in data


def test_an_export_of_a_suite_file_the_store_does_not_hold_is_refused(
        exported: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    other = tmp_path / "other.json"
    other.write_text(json.dumps({**json.loads(TINY.read_text()), "name": "other"}))
    code = main(["export", "--suite", str(other), "--store", str(exported["store"]),
                 "--out", str(tmp_path / "x.json")])
    one_line(code, capsys.readouterr().err, "'other'", "tiny")
    assert not (tmp_path / "x.json").exists()


def test_an_export_of_a_suite_file_with_other_data_is_refused(
        exported: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    changed = json.loads(TINY.read_text())
    changed["dataset"]["seed"] = 1
    path = tmp_path / "tiny.json"
    path.write_text(json.dumps(changed))
    code = main(["export", "--suite", str(path), "--store", str(exported["store"]),
                 "--out", str(tmp_path / "x.json")])
    one_line(code, capsys.readouterr().err, "field cell.dataset_hash", "'tiny'")
    assert not (tmp_path / "x.json").exists()


def test_a_file_without_a_definition_keeps_the_published_bytes() -> None:
    # What `lsbench publish` writes (ResultsFile's own JSON) is the committed file, byte
    # for byte: the optional fields are left out when absent, not written as null.
    for suite in ("quick", "paper"):
        committed = (ROOT / "leaderboards" / suite / "results.json").read_bytes()
        results = ResultsFile.model_validate_json(committed, strict=True)
        assert results.suite_definition is None and results.suite_hash is None
        assert (results.model_dump_json(indent=2) + "\n").encode() == committed


# -- what import and publish --contributed refuse -----------------------------------------

def test_an_exported_file_imports_and_is_contributed(
        exported: dict[str, Path], tmp_path: Path) -> None:
    assert main(["import", str(exported["file"]), "--store", str(tmp_path / "t.sqlite")]) == 0
    folder = tmp_path / "c" / "alice"
    folder.mkdir(parents=True)
    (folder / "tiny.json").write_bytes(exported["file"].read_bytes())
    assert main(["publish", "--store", str(exported["store"]), "--out", str(tmp_path / "out"),
                 "--contributed", str(tmp_path / "c")]) == 0


def test_a_contribution_of_a_suite_neither_shipped_nor_embedded_is_refused(
        exported: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    def strip(data: dict[str, Any]) -> None:
        del data["suite_definition"], data["suite_hash"]

    bad = edited(exported["file"], tmp_path / "c", strip)
    code = main(["publish", "--store", str(exported["store"]), "--out", str(tmp_path / "out"),
                 "--contributed", str(tmp_path / "c")])
    one_line(code, capsys.readouterr().err, str(bad), "suite 'tiny'", "neither shipped",
             "embedded")


@pytest.mark.parametrize("field", ["suite_hash", "description"])
def test_a_definition_that_does_not_match_its_hash_is_refused(
        exported: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str],
        field: str) -> None:
    def tamper(data: dict[str, Any]) -> None:
        if field == "suite_hash":
            data["suite_hash"] = "0" * 32
        else:
            data["suite_definition"]["description"] = "another suite"

    bad = edited(exported["file"], tmp_path / "c", tamper)
    refused_both_ways(bad, exported["store"], tmp_path, capsys, "field suite_hash")


def test_a_hash_without_its_definition_is_refused(
        exported: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = edited(exported["file"], tmp_path / "c", lambda d: d.pop("suite_definition"))
    refused_both_ways(bad, exported["store"], tmp_path, capsys, "field suite_definition")


def test_an_embedded_definition_of_other_data_is_refused(
        exported: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    def other_data(data: dict[str, Any]) -> None:
        data["suite_definition"]["dataset"]["splits"]["test"]["size"] = 101
        rehash(data)

    bad = edited(exported["file"], tmp_path / "c", other_data)
    refused_both_ways(bad, exported["store"], tmp_path, capsys, "record 0",
                      "field cell.dataset_hash", "embedded suite 'tiny'")


def test_an_embedded_definition_named_otherwise_is_refused(
        exported: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    def renamed(data: dict[str, Any]) -> None:
        data["suite_definition"]["name"] = "elsewhere"
        rehash(data)

    bad = edited(exported["file"], tmp_path / "c", renamed)
    refused_both_ways(bad, exported["store"], tmp_path, capsys,
                      "field suite_definition.name", "'elsewhere'")


def test_a_shipped_name_with_another_definition_embedded_is_refused(
        exported: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    def as_quick(data: dict[str, Any]) -> None:
        data["suite"] = data["suite_definition"]["name"] = "quick"
        for record in data["records"]:
            record["cell"]["suite"] = "quick"
        rehash(data)

    bad = edited(exported["file"], tmp_path / "c", as_quick)
    refused_both_ways(bad, exported["store"], tmp_path, capsys, "field suite_definition.",
                      "differs from the shipped suite 'quick'")
