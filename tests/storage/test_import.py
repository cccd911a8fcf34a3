"""``lsbench import``: a published results.json round-trips; anything else is refused."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from storeutil import count_attempts

from lsbench.cli import main
from lsbench.storage.records import RECORD_SCHEMA_VERSION
from lsbench.storage.store import Store


def contents(path: Path) -> list[tuple[str, str, str, str]]:
    with Store(path) as store:
        return sorted((r.cell.key(), r.status, r.model_dump_json(), r.cell.approximator)
                      for r in store.records())


def test_a_published_file_imports_to_the_same_records(
        published: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    target = tmp_path / "target.sqlite"
    assert main(["import", str(published["results"]), "--store", str(target)]) == 0
    assert "imported 2 cells" in capsys.readouterr().out
    assert contents(target) == contents(published["store"])
    statuses = sorted((approximator, status) for _, status, _, approximator in contents(target))
    assert statuses[0] == ("imp-broken", "failed") and statuses[-1][1] == "ok"
    # A second import finds every cell stored: nothing is appended.
    assert main(["import", str(published["results"]), "--store", str(target)]) == 0
    assert "imported 0 cells" in capsys.readouterr().out
    with Store(target) as store:
        assert count_attempts(store) == 2


def test_an_imported_success_supersedes_a_stored_failure(
        published: dict[str, Path], tmp_path: Path) -> None:
    data = json.loads(published["results"].read_text())
    ok = data["records"][_first_ok(data)]
    failed = next(r for r in data["records"] if r["status"] == "failed")
    # A failure of a cell that the published file has as a success.
    earlier = tmp_path / "earlier.json"
    earlier.write_text(json.dumps({**data, "records": [{**failed, "cell": ok["cell"]}]}))
    target = tmp_path / "target.sqlite"
    assert main(["import", str(earlier), "--store", str(target)]) == 0
    with Store(target) as store:
        assert store.completed_keys() == frozenset() and count_attempts(store) == 1
    assert main(["import", str(published["results"]), "--store", str(target)]) == 0
    with Store(target) as store:
        assert count_attempts(store) == 1 + 2  # the failed attempt stays in the history
        assert len(store.records(latest=False)) == 1 + len(data["records"])
    assert contents(target) == contents(published["store"])


Tamper = Callable[[dict[str, Any]], object]


def _set(path: tuple[Any, ...], value: object) -> Tamper:
    def tamper(data: dict[str, Any]) -> None:
        node: Any = data
        for part in path[:-1]:
            node = node[part]
        node[path[-1]] = value
    return tamper


def _first_ok(data: dict[str, Any]) -> int:
    return next(i for i, r in enumerate(data["records"]) if r["status"] == "ok")


def _metric_value(data: dict[str, Any]) -> None:
    data["records"][_first_ok(data)]["metric"]["value"] = "0.0"


def _extra_field(data: dict[str, Any]) -> None:
    data["records"][0]["cell"]["payload"] = "<script>"


def _other_suite(data: dict[str, Any]) -> None:
    data["records"][0]["cell"]["suite"] = "elsewhere"


def _duplicate_metric(data: dict[str, Any]) -> None:
    data["records"].append(data["records"][_first_ok(data)])


def _failure_with_metrics(data: dict[str, Any]) -> None:
    ok = data["records"][_first_ok(data)]
    failed = next(r for r in data["records"] if r["status"] == "failed")
    data["records"].append({**failed, "cell": ok["cell"]})


@pytest.mark.parametrize(("tamper", "message"), [
    (_metric_value, "does not match the results schema"),
    (_set(("records", 0, "status"), "maybe"), "does not match the results schema: at records.0"),
    (_set(("schema_version",), RECORD_SCHEMA_VERSION + 1), "at schema_version"),
    (_set(("records",), {}), "at records"),
    (_extra_field, "at records.0.failed.cell.payload: Extra inputs are not permitted"),
    (_other_suite, "record 0 belongs to suite 'elsewhere', not the file's suite 'imp'"),
    (_duplicate_metric, "has a metric twice"),
    (_failure_with_metrics, "mixes a failure with other records"),
])
def test_a_tampered_file_is_refused_with_one_line_and_exit_2(
        published: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str],
        tamper: Tamper, message: str) -> None:
    data = json.loads(published["results"].read_text())
    tamper(data)
    bad = tmp_path / "results.json"
    bad.write_text(json.dumps(data))
    target = tmp_path / "target.sqlite"
    assert main(["import", str(bad), "--store", str(target)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("lsbench import: error: ") and len(err.strip().splitlines()) == 1
    assert message in err, err
    # Refused before anything was written.
    assert not target.exists() or contents(target) == []


def test_a_nan_smuggled_into_a_metric_is_refused(published: dict[str, Path], tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    text = published["results"].read_text()
    data = json.loads(text)
    value = data["records"][_first_ok(data)]["metric"]["value"]
    needle = f'"value": {json.dumps(value)}'
    assert needle in text
    bad = tmp_path / "nan.json"
    bad.write_text(text.replace(needle, '"value": NaN', 1))
    assert main(["import", str(bad), "--store", str(tmp_path / "t.sqlite")]) == 2
    assert "must be finite" in capsys.readouterr().err


@pytest.mark.parametrize(("payload", "message"), [
    (b"not json {", "is not JSON"),
    (b"", "is not JSON"),
    (b"\xff\xfe\x00garbage", "is not JSON"),
    (b"[1, 2, 3]", "does not match the results schema"),
])
def test_not_a_results_file_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                       payload: bytes, message: str) -> None:
    bad = tmp_path / "results.json"
    bad.write_bytes(payload)
    target = tmp_path / "target.sqlite"
    assert main(["import", str(bad), "--store", str(target)]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1
    assert not target.exists()


def test_a_missing_file_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["import", str(tmp_path / "nope.json"), "--store",
                 str(tmp_path / "t.sqlite")]) == 2
    assert "nope.json: no such file" in capsys.readouterr().err
