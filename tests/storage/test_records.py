"""The results schema: validation, round trips, cell keys and provenance."""

from __future__ import annotations

import json
import math
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from pydantic import ValidationError

from lsbench.storage.provenance import (
    canonical_json,
    environment,
    git_commit,
    providing_distribution,
    stable_hash,
)
from lsbench.storage.records import (
    KEY_FIELDS,
    RECORD_SCHEMA_VERSION,
    SCHEMA_VERSION,
    CellInfo,
    FailureRecord,
    Metric,
    MetricRecord,
    PerCase,
    Provenance,
    ResultsFile,
    parse_record,
)

CELL: dict[str, Any] = dict(suite="quick", task="accuracy", task_version="1", approximator="newton",
            approximator_version="1", approximator_kind="numeric", options_hash="ab",
            dataset_hash="cd", seed=0)


def provenance() -> Provenance:
    return Provenance(environment=environment(), options={"tol": 1e-13, "seed": 0},
                      timestamp=datetime(2026, 1, 2, 3, 4, 5, tzinfo=UTC), wall_time_s=0.5)


def record(**metric: object) -> MetricRecord:
    fields = {"name": "mae", "value": 1e-9, "unit": "1/time", "split": "test", **metric}
    return MetricRecord(cell=CellInfo(**CELL), provenance=provenance(),
                        metric=Metric.model_validate(fields))


# -- exact identities ------------------------------------------------------------------


def test_metric_record_round_trips_through_json() -> None:
    original = record(series={"eps": (1e-12, 1e-6), "fraction": (0.0, 1.0)})
    again = parse_record(original.model_dump_json())
    assert again == original
    assert isinstance(again, MetricRecord)
    assert again.schema_version == RECORD_SCHEMA_VERSION == 5 and SCHEMA_VERSION == 1


def test_failure_record_round_trips_and_is_told_apart_by_status() -> None:
    failure = FailureRecord(cell=CellInfo(**CELL), provenance=provenance(),
                            error_type="PluginError", reason="predict returned NaN")
    again = parse_record(json.loads(failure.model_dump_json()))
    assert isinstance(again, FailureRecord)
    assert again.reason == "predict returned NaN"


def test_results_file_round_trips() -> None:
    results = ResultsFile(suite="quick", records=(record(), record(name="rmse")))
    assert ResultsFile.model_validate_json(results.model_dump_json()) == results


def test_column_joins_split_and_name() -> None:
    assert record().metric.column == "test/mae"
    assert record(split=None).metric.column == "mae"


# -- validation --------------------------------------------------------------------------


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_values_are_rejected(bad: float) -> None:
    with pytest.raises(ValidationError, match="finite"):
        record(value=bad)
    with pytest.raises(ValidationError, match="finite"):
        record(series={"x": (0.0, bad)})


def test_series_must_have_equal_lengths() -> None:
    with pytest.raises(ValidationError, match="equal lengths"):
        record(series={"eps": (1.0, 2.0), "fraction": (0.5,)})


def test_unknown_fields_and_other_schema_versions_are_rejected() -> None:
    data = json.loads(record().model_dump_json())
    with pytest.raises(ValidationError):
        parse_record({**data, "extra": 1})
    with pytest.raises(ValidationError):
        parse_record({**data, "schema_version": RECORD_SCHEMA_VERSION + 1})
    with pytest.raises(ValidationError):
        parse_record({**data, "status": "maybe"})


def test_schema_1_records_without_per_case_values_still_parse() -> None:
    data = json.loads(record().model_dump_json())
    del data["metric"]["per_case"], data["cell"]["config_hash"], data["provenance"]["checkpoint"]
    old = parse_record({**data, "schema_version": 1})
    assert isinstance(old, MetricRecord) and old.metric.per_case is None


def test_per_case_values_round_trip_and_are_validated() -> None:
    values = np.array([1e-16, 2.5e-5, np.nan, 3.0])
    packed = PerCase.encode("abs_error", values, seed=4)
    again = parse_record(record(per_case=packed).model_dump_json())
    assert isinstance(again, MetricRecord) and again.metric.per_case is not None
    np.testing.assert_array_equal(again.metric.per_case.values(), values)
    assert again.metric.per_case.seed == 4
    with pytest.raises(ValidationError, match="expected 8 x count"):
        PerCase(kind="abs_error", count=5, data=packed.data)
    with pytest.raises(ValidationError, match="base64"):
        PerCase(kind="abs_error", count=1, data="not base64!")
    with pytest.raises(ValidationError, match="finite or NaN"):
        PerCase.encode("abs_error", [np.inf])


@pytest.mark.parametrize("suite", ["../etc", "a/b", "", ".hidden", "x y"])
def test_suite_names_cannot_escape_a_folder(suite: str) -> None:
    with pytest.raises(ValidationError):
        CellInfo(**{**CELL, "suite": suite})


def test_a_failure_needs_a_reason() -> None:
    with pytest.raises(ValidationError):
        FailureRecord(cell=CellInfo(**CELL), provenance=provenance(), error_type="E", reason="")


# -- cell keys ---------------------------------------------------------------------------


def test_key_ignores_descriptive_fields() -> None:
    base = CellInfo(**CELL)
    assert CellInfo(**{**CELL, "reference": True}).key() == base.key()
    assert CellInfo(**{**CELL, "approximator_kind": "learned"}).key() == base.key()


@given(field=st.sampled_from(KEY_FIELDS), salt=st.integers(1, 10**6))
def test_key_changes_with_every_key_field(field: str, salt: int) -> None:
    base = CellInfo(**CELL)
    value = getattr(base, field)
    changed = value + salt if isinstance(value, int) else f"{value}{salt}"
    assert CellInfo(**{**CELL, field: changed}).key() != base.key()


@given(st.dictionaries(st.text(max_size=5), st.one_of(st.integers(), st.floats(allow_nan=False),
                                                       st.text(max_size=5)), max_size=6))
def test_stable_hash_ignores_key_order(mapping: dict[str, object]) -> None:
    reordered = dict(reversed(list(mapping.items())))
    assert stable_hash(mapping) == stable_hash(reordered)
    assert canonical_json(mapping) == canonical_json(reordered)


def test_stable_hash_tells_tuples_and_floats_apart_consistently() -> None:
    assert stable_hash({"a": (1, 2)}) == stable_hash({"a": [1, 2]})
    assert stable_hash({"a": 1.0}) != stable_hash({"a": 1.5})
    assert canonical_json({"x": math.inf}) == '{"x":"inf"}'


# -- provenance --------------------------------------------------------------------------


def test_environment_names_this_interpreter_and_numpy() -> None:
    import platform

    import numpy

    env = environment()
    assert env.python == platform.python_version()
    assert env.numpy == numpy.__version__
    assert env.cpu_count >= 1 and env.cpu


def test_plugin_distribution_is_recorded() -> None:
    from lsbench import __version__

    assert providing_distribution("lsbench_plugins.newton") == f"lsbench {__version__}"
    assert providing_distribution("_lsbench_plugin_local_file_0123") is None


def test_git_commit_outside_a_repository_is_none(tmp_path: Path) -> None:
    assert git_commit(tmp_path) is None


def test_git_commit_reads_head_and_marks_dirty_trees(tmp_path: Path) -> None:
    import subprocess

    def git(*args: str) -> str:
        return subprocess.run(["git", *args], cwd=tmp_path, check=True, capture_output=True,
                              text=True).stdout.strip()

    git("init", "-q")
    (tmp_path / "f.txt").write_text("one")
    git("add", "f.txt")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-q", "-m", "one")
    head = git("rev-parse", "HEAD")
    assert git_commit(tmp_path) == head
    (tmp_path / "f.txt").write_text("two")
    assert git_commit(tmp_path) == f"{head}+dirty"


def test_the_recorded_commit_is_lsbench_s_own_not_the_working_directory_s(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import subprocess

    from lsbench.storage.provenance import _source_root, lsbench_commit

    monkeypatch.chdir(tmp_path)  # not a repository: must not matter
    root = _source_root()
    expected = git_commit(root) if (root / ".git").exists() else None
    assert lsbench_commit() == expected
    # A folder inside another repository, not its top level, is not lsbench's checkout.
    subprocess.run(["git", "init", "-q", str(tmp_path)], check=True)
    (tmp_path / "site").mkdir()
    assert lsbench_commit(tmp_path / "site") is None
