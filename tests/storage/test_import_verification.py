"""Imports are verified, not trusted: forged hashes, huge strings, control characters."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from importkit import refused, tampered

from lsbench.cli import main


def metric_index(data: dict[str, Any]) -> int:
    return next(i for i, r in enumerate(data["records"]) if r["status"] == "ok")


def test_a_forged_options_hash_is_refused_with_index_and_field(
        published: dict[str, Path], tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    def forge(data: dict[str, Any]) -> None:
        i = metric_index(data)
        data["records"][i]["cell"]["options_hash"] = "0" * 16
        data["records"][i]["metric"]["value"] /= 2
        data["forged"] = i

    data = json.loads(published["results"].read_text())
    index = metric_index(data)
    path = tampered(published["results"], tmp_path / "forged.json",
                    lambda d: (forge(d), d.pop("forged")))
    err = refused(path, tmp_path, capsys)
    assert f"record {index}, field cell.options_hash" in err and "forged" in err


def test_options_changed_without_their_hash_are_refused(
        published: dict[str, Path], tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    def change(data: dict[str, Any]) -> None:
        data["records"][0]["provenance"]["options"]["extra"] = 1

    err = refused(tampered(published["results"], tmp_path / "f.json", change), tmp_path,
                  capsys)
    assert "record 0, field cell.options_hash" in err


def test_a_record_without_key_inputs_cannot_be_verified(
        published: dict[str, Path], tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    def drop(data: dict[str, Any]) -> None:
        del data["records"][1]["provenance"]["key_inputs"]

    err = refused(tampered(published["results"], tmp_path / "f.json", drop), tmp_path, capsys)
    assert "record 1, field provenance.key_inputs" in err


def test_two_dataset_hashes_in_one_file_are_refused(
        published: dict[str, Path], tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    def change(data: dict[str, Any]) -> None:
        data["records"][-1]["cell"]["dataset_hash"] = "f" * 32

    err = refused(tampered(published["results"], tmp_path / "f.json", change), tmp_path,
                  capsys)
    assert "field cell.dataset_hash" in err


def test_a_huge_failure_reason_is_refused(published: dict[str, Path],
                                          tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    def grow(data: dict[str, Any]) -> None:
        i = next(i for i, r in enumerate(data["records"]) if r["status"] == "failed")
        data["records"][i]["reason"] = "x" * 3_000_000
        data["index"] = i

    data = json.loads(published["results"].read_text())
    index = next(i for i, r in enumerate(data["records"]) if r["status"] == "failed")
    path = tampered(published["results"], tmp_path / "f.json",
                    lambda d: (grow(d), d.pop("index")))
    err = refused(path, tmp_path, capsys)
    assert f"record {index}, field reason: 3000000 characters, more than 2000" in err


def test_a_file_beyond_the_size_bound_is_refused_unread(tmp_path: Path,
                                                       capsys: pytest.CaptureFixture[str]
                                                       ) -> None:
    from lsbench.storage.exchange import MAX_BYTES

    path = tmp_path / "big.json"
    with path.open("wb") as handle:
        handle.truncate(MAX_BYTES + 1)
    assert "more than a results file may be" in refused(path, tmp_path, capsys)


@pytest.mark.parametrize("field", ["approximator", "approximator_version", "task_version"])
def test_control_characters_in_names_are_refused(published: dict[str, Path],
                                                 tmp_path: Path, field: str,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    def change(data: dict[str, Any]) -> None:
        data["records"][2]["cell"][field] = "evil\x1b]0;pwned\x07"

    err = refused(tampered(published["results"], tmp_path / "f.json", change), tmp_path,
                  capsys)
    assert f"record 2, field cell.{field}" in err and "control character U+001B" in err
    assert "\x1b" not in err


def test_the_genuine_file_still_imports(published: dict[str, Path],
                                        tmp_path: Path) -> None:
    assert main(["import", str(published["results"]), "--store",
                 str(tmp_path / "t.sqlite")]) == 0
