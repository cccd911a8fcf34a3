"""The pandas API: run_suite, results and board, and the examples of docs/api.md."""

from __future__ import annotations

import contextlib
import io
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from PIL import Image

import lsbench
from lsbench.errors import InputError
from lsbench.plugins import get_registry
from lsbench.report.leaderboard import board_rows
from lsbench.storage.records import MetricRecord
from lsbench.storage.store import Store

ROOT = Path(__file__).resolve().parents[1]
TINY = ROOT / "docs" / "tutorial" / "tiny.json"
DOCS = ROOT / "docs" / "api.md"


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("api") / "s.sqlite"
    assert lsbench.run_suite(TINY, store=path, in_process=True).exit_code == 0
    return path


def test_results_is_tidy_with_configuration_and_provenance(store: Path) -> None:
    frame = lsbench.results(store)
    with Store(store, readonly=True) as s:
        records = s.records()
    assert len(frame) == len(records)
    assert frame.value.dtype == np.float64
    assert not frame.duplicated(["cell_key", "split", "metric"]).any()
    for column in ("suite", "approximator", "seed", "options_hash", "cpu", "git_commit",
                   "timestamp", "wall_time_s", "plugin"):
        assert column in frame.columns
    accuracy = lsbench.results(store, task="accuracy")
    assert set(accuracy.task) == {"accuracy"} and len(accuracy) < len(frame)


def test_board_is_the_leaderboards_rows(store: Path) -> None:
    frame = lsbench.board(store)
    with Store(store, readonly=True) as s:
        rows = board_rows(s.records(), get_registry().metric_declarations())
    assert list(frame.approximator) == [r.approximator for r in rows]
    # The reference is never ranked: its rank is missing (NaN in the frame).
    assert [None if r != r else int(r) for r in frame["rank"]] == [r.rank for r in rows]
    for row, (_, line) in zip(rows, frame.iterrows(), strict=True):
        for metric, value in row.metrics.items():
            assert line[metric] == value


def test_run_suite_takes_the_cli_options_and_checks_them(store: Path) -> None:
    again = lsbench.run_suite(TINY, store=store, tasks=["accuracy"], in_process=True)
    assert again.skipped == 3 and again.ran == 0
    with pytest.raises(InputError, match="--workers"):
        lsbench.run_suite(TINY, store=store, workers=0)
    with pytest.raises(InputError, match="--scheduler needs --executor dask"):
        lsbench.run_suite(TINY, store=store, scheduler="tcp://x:1")
    # The low-level runner stays importable where it lives.
    from lsbench.execution.runner import run_suite as low_level

    assert low_level is not lsbench.run_suite


def test_a_missing_store_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="no results store"):
        lsbench.results(tmp_path / "none.sqlite")


def test_import_lsbench_does_not_load_pandas() -> None:
    code = "import sys, lsbench; lsbench.run_suite; print('pandas' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=60).stdout
    assert out.strip() == "False"


def test_the_examples_of_docs_api_md_print_what_they_say(store: Path, tmp_path: Path,
                                                        monkeypatch: pytest.MonkeyPatch
                                                        ) -> None:
    monkeypatch.chdir(ROOT)
    text = DOCS.read_text(encoding="utf-8")
    pairs = re.findall(r"```python\n(.*?)```\n\n```text\n(.*?)```", text, re.S)
    assert len(pairs) == 5
    namespace: dict[str, Any] = {"STORE": tmp_path / "docs.sqlite"}
    for code, expected in pairs:
        out = io.StringIO()
        with contextlib.redirect_stdout(out):
            exec(code, namespace)
        assert out.getvalue() == expected, code
    # The plot draws each configuration's per-case errors: its ECDF steps through them.
    cases, ax = namespace["cases"], namespace["ax"]
    for line in ax.get_lines():
        drawn = np.unique(np.asarray(line.get_xdata(), dtype=np.float64))
        values = cases[cases.label == line.get_label()].value.to_numpy()
        np.testing.assert_array_equal(drawn[np.isfinite(drawn)], np.unique(values))
    with Image.open(tmp_path / "abs_error_ecdf.png") as image:
        assert image.format == "PNG" and np.unique(np.asarray(image.convert("L"))).size > 2


def test_per_case_is_one_row_per_case_of_every_stored_per_case_array(store: Path) -> None:
    frame = lsbench.per_case(store)
    with Store(store, readonly=True) as s:
        arrays = [r for r in s.records()
                  if isinstance(r, MetricRecord) and r.metric.per_case is not None]
    total = sum(r.metric.per_case.count for r in arrays if r.metric.per_case is not None)
    assert len(frame) == total > 0
    assert list(frame.columns) == list(lsbench.api.PER_CASE_COLUMNS)
    assert (frame.value.dtype, frame.case.dtype) == (np.float64, np.int64)
    record = next(r for r in arrays if r.cell.approximator == "euler-lotka"
                  and r.metric.name == "mae" and r.metric.split == "test")
    rows = frame[(frame.cell_key == record.cell.key()) & (frame.metric == "mae")
                 & (frame.split == "test")]
    cases = record.metric.per_case
    assert cases is not None
    np.testing.assert_array_equal(rows.value, cases.values())
    assert list(rows.case) == list(range(cases.count))
    assert set(rows.kind) == {"abs_error"} and set(rows.label) == {"euler-lotka"}
    # The mean of the per-case values is the stored aggregate they rest on.
    assert rows.value.mean() == pytest.approx(record.metric.value, rel=1e-12)
    chosen = lsbench.per_case(store, task="accuracy", split="shifted", metric="bias")
    assert set(chosen.metric) == {"bias"} and set(chosen.split) == {"shifted"}
    assert len(lsbench.per_case(store, task="cost")) == 0


def test_board_reads_the_declarations_of_the_registry_it_is_given(store: Path) -> None:
    class Counting:
        calls = 0

        def metric_declarations(self) -> dict[str, Any]:
            self.calls += 1
            return get_registry().metric_declarations()

        # The approximators' defaults and budgets (the rows' options in force).
        def names(self) -> list[str]:
            return get_registry().names()

        def get(self, name: str) -> Any:
            return get_registry().get(name)

    registry = Counting()
    frame = lsbench.board(store, registry=registry)  # type: ignore[arg-type]
    assert registry.calls == 1
    assert frame.equals(lsbench.board(store))
