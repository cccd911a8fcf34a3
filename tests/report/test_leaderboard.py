"""Leaderboards and publishing: ranking, escaping, formats and byte-identical output."""

from __future__ import annotations

import csv
import io
import json
import re
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lsbench.cli import main
from lsbench.plugins import get_registry
from lsbench.render import md_escape, render_tables
from lsbench.report.format import format_value
from lsbench.report.leaderboard import BoardRow, board_rows
from lsbench.report.publish import publish
from lsbench.report.tables import board_tables
from lsbench.storage.provenance import environment
from lsbench.storage.records import (
    CellInfo,
    FailureRecord,
    Metric,
    MetricRecord,
    Provenance,
    ResultsFile,
)
from lsbench.storage.store import Store

PROVENANCE = Provenance(environment=environment(), options={}, wall_time_s=0.1,
                        timestamp=datetime(2026, 1, 1, tzinfo=UTC))
HOSTILE = "<script>alert(1)</script>|x"


def info(approximator: str, task: str, seed: int = 0, version: str = "1",
         suite: str = "s") -> CellInfo:
    return CellInfo(suite=suite, task=task, task_version="1", approximator=approximator,
                    approximator_version=version, approximator_kind="numeric",
                    options_hash="o", dataset_hash="d", seed=seed,
                    reference=approximator == "ref")


def metrics(cell: CellInfo, **values: Any) -> list[MetricRecord]:
    out = []
    for column, value in values.items():
        split, _, name = column.rpartition("__")
        series = None
        if isinstance(value, tuple):
            value, series = value
        better = "higher" if name in ("throughput_per_s", "score") else "lower"
        out.append(MetricRecord(cell=cell, provenance=PROVENANCE, metric=Metric.model_validate(
            {"name": name, "value": value, "split": split or None, "better": better,
             "series": series})))
    return out


def failure(cell: CellInfo, reason: str) -> list[FailureRecord]:
    return [FailureRecord(cell=cell, provenance=PROVENANCE, error_type="PluginError",
                          reason=reason)]


def ecdf(level: float) -> tuple[float, dict[str, tuple[float, ...]]]:
    return (level, {"eps": (1e-12, 1e-6, 1e-1), "fraction": (0.0, level, 1.0)})


def lipschitz_metrics(name: str, ratio: float, log_error: float) -> list[MetricRecord]:
    """A Lipschitz row's ranked metrics, with per-member and per-pair values (the board
    ranks by the paired test the task declares, on the worst sensitivity, which follows
    the log error here: 1 + 1.5 · log_error)."""
    from lsbench.storage.records import PerCase

    cell = info(name, "lipschitz")
    return [MetricRecord(cell=cell, provenance=PROVENANCE, metric=Metric(
                name=metric, value=value, split="in-distribution", better=better,
                per_case=PerCase.encode("median", [value] * 3)))
            for metric, value, better in (("sensitivity_ratio", ratio, "none"),
                                          ("log_sensitivity_error", log_error, "lower"),
                                          ("worst_sensitivity", 1 + 1.5 * log_error,
                                           "lower"))]


@pytest.fixture
def store(tmp_path: Path) -> Path:
    path = tmp_path / "r.sqlite"
    with Store(path) as s:
        for name, err, latency in (("ref", 0.0, 2e-4), ("fast", 1e-2, 1e-5),
                                   ("good", 1e-9, 5e-4), (HOSTILE, 1e-3, 1e-3)):
            s.write_cell(metrics(info(name, "accuracy"), test__max_abs=err,
                                 test__mae=err / 2, shifted__max_abs=err * 3,
                                 test__ecdf_abs_error=ecdf(0.5)))
            s.write_cell(metrics(info(name, "cost"), latency_batch1_s=latency,
                                 throughput_per_s=1 / latency))
        s.write_cell(failure(info("broken", "accuracy"), "predict returned NaN | twice"))
        s.write_cell(lipschitz_metrics("lip", 0.6, 0.4) + metrics(
                             info("lip", "lipschitz"), random__ratio_to_L1=0.5,
                             random__quotients=(0.5, {"q": (0.0, 0.5, 1.0),
                                                      "quotient": (0.1, 0.5, 0.9),
                                                      "exact": (0.1, 0.4, 0.8)}),
                             domain__L1=2.0))
        s.write_cell(lipschitz_metrics("lip2", 0.9, 0.1) + metrics(
            info("lip2", "lipschitz"), random__ratio_to_L1=0.25))
        s.write_cell(metrics(info("other", "custom"), score=2.0, size=5.0))
        s.write_cell(metrics(info("other2", "custom"), score=3.0, size=1.0))
        for name in ("ref", "good"):
            series = {"t": (0.0, 1.0, 2.0), "x1": (1.0, 2.0, 3.0), "x2": (3.0, 2.0, 1.0),
                      "u": (0.5, 0.6, 0.7)}
            s.write_cell(metrics(info(name, "closed-loop"), plant_0__trajectory=(1.0, series),
                                 pass_rate=1.0))
    return path


def ranked(records: Sequence[MetricRecord | FailureRecord], **filters: Any) -> list[BoardRow]:
    """The board rows of ``records``, the built-in tasks declared as installed."""
    return board_rows(records, get_registry().metric_declarations(), **filters)


def rendered(rows: Sequence[BoardRow], fmt: str) -> str:
    return render_tables(board_tables(rows, get_registry().metric_declarations()), fmt)


def rows_of(path: Path, **filters: str) -> list[BoardRow]:
    with Store(path, readonly=True) as s:
        return ranked(s.records(), **filters)


def test_rows_are_ranked_by_the_board_metric_with_failures_last(store: Path) -> None:
    rows = rows_of(store, task="accuracy")
    assert [(r.rank, r.approximator) for r in rows] == [
        (None, "ref"), (1, "good"), (2, HOSTILE), (3, "fast"), (None, "broken")]
    broken = rows[-1]
    assert broken.status == "failed" and "NaN" in (broken.failure or "")
    assert rows[0].reference and not rows[1].reference
    cost = rows_of(store, task="cost")
    assert [r.approximator for r in cost] == ["ref", "fast", "good", HOSTILE]  # reference pinned


def test_tasks_without_a_board_rank_by_their_first_directed_metric(store: Path) -> None:
    rows = rows_of(store, task="custom")
    assert [r.approximator for r in rows] == ["other2", "other"]  # "score": higher is better
    assert rows[0].metrics["size"] == 1.0
    assert [r.approximator for r in rows_of(store, task="lipschitz")] == ["lip2", "lip"]


@settings(max_examples=25, deadline=None)
@given(values=st.lists(st.floats(0.0, 1e3, allow_subnormal=False), min_size=1, max_size=8))
def test_ranks_follow_the_values(values: list[float]) -> None:
    records: list[MetricRecord] = []
    for i, v in enumerate(values):
        records += metrics(info(f"a{i}", "accuracy"), test__max_abs=v)
        records += metrics(info(f"a{i}", "custom"), score=v)
    rows = ranked(records)
    accuracy = [r for r in rows if r.task == "accuracy"]
    custom = [r for r in rows if r.task == "custom"]
    errors = [r.metrics["test/max_abs"] for r in accuracy]
    # Competition ranks: exact ties share a rank, the next rank skips.
    assert [r.rank for r in accuracy] == [1 + sum(e < x for e in errors) for x in errors]
    assert errors == sorted(errors)  # lower is better
    scores = [r.metrics["score"] for r in custom]
    assert scores == sorted(scores, reverse=True)  # higher is better


def test_seeds_are_averaged_and_partial_failures_shown(tmp_path: Path) -> None:
    with Store(tmp_path / "r.sqlite") as s:
        s.write_cell(metrics(info("a", "accuracy", seed=0), test__max_abs=1.0))
        s.write_cell(metrics(info("a", "accuracy", seed=1), test__max_abs=3.0))
        s.write_cell(failure(info("a", "accuracy", seed=2), "timeout"))
        rows = ranked(s.records())
    assert rows[0].metrics["test/max_abs"] == 2.0
    assert (rows[0].status, rows[0].seeds, rows[0].failed_seeds) == ("partial", 2, 1)
    assert rows[0].failure == "seed 2: timeout"


def test_configurations_are_rows_never_averaged(tmp_path: Path) -> None:
    with Store(tmp_path / "r.sqlite") as s:
        s.write_cell(metrics(info("a", "accuracy", version="1"), test__max_abs=1.0))
        s.write_cell(failure(info("a", "accuracy", version="1", seed=3), "old timeout"))
        s.write_cell(metrics(info("a", "accuracy", version="2"), test__max_abs=5.0))
        rows = ranked(s.records())
        assert sorted((r.approximator_version, r.metrics["test/max_abs"], r.label,
                       r.status) for r in rows) == [
            ("1", 1.0, "a (version=1)", "partial"), ("2", 5.0, "a (version=2)", "ok")]
        latest = ranked(s.records(), latest=True)
        assert [(r.approximator_version, r.metrics["test/max_abs"], r.seeds, r.status)
                for r in latest] == [("2", 5.0, 1, "ok")]
        # Back to version 1 on another seed: version 1 is the latest configuration again.
        s.write_cell(metrics(info("a", "accuracy", version="1", seed=1),
                             test__max_abs=3.0))
        rows = ranked(s.records(), latest=True)
    assert [(r.approximator_version, r.metrics["test/max_abs"], r.seeds)
            for r in rows] == [("1", 2.0, 2)]


def unescaped_pipes(line: str) -> int:
    return len(re.findall(r"(?<!\\)\|", line))


def test_markdown_renders_plugin_strings_inert(store: Path) -> None:
    text = rendered(rows_of(store), "md")
    assert "<script>" not in text and "&lt;script&gt;" in text
    sections = text.split("\n## ")
    assert len(sections) == 5
    for section in sections:
        lines = [line for line in section.splitlines() if line.startswith("|")]
        # Every row has exactly the header's cells: no plugin string split a cell.
        assert len({unescaped_pipes(line) for line in lines}) == 1, section
    accuracy = next(s for s in sections if "s: accuracy" in s)
    assert "max \\|e\\| shifted" in accuracy
    assert "predict returned NaN \\| twice" in accuracy


def test_md_escape() -> None:
    assert md_escape("a|b") == "a\\|b"
    assert md_escape("<b>&") == "&lt;b&gt;&amp;"
    assert md_escape("[x](javascript:y)") == "\\[x\\](javascript:y)"
    assert md_escape("two\nlines") == "two lines"


def test_csv_and_json_carry_the_raw_values(store: Path) -> None:
    rows = rows_of(store, task="accuracy")
    parsed = list(csv.DictReader(io.StringIO(rendered(rows, "csv"))))
    assert [p["approximator"] for p in parsed] == [r.approximator for r in rows]
    assert float(parsed[1]["test/max_abs"]) == 1e-9
    assert parsed[-1]["status"] == "failed" and parsed[-1]["test/max_abs"] == ""
    objects = json.loads(rendered(rows, "json"))
    assert isinstance(objects, list) and len(objects) == len(rows)
    assert all({"approximator", "task", "rank", "metrics"} <= set(o) for o in objects)
    assert objects[0]["approximator"] == "ref" and objects[0]["task"] == "accuracy"


def test_publish_is_byte_identical_and_complete(store: Path, tmp_path: Path) -> None:
    with Store(store, readonly=True) as s:
        first = publish(s, tmp_path / "one", registry=get_registry())
        second = publish(s, tmp_path / "two", registry=get_registry())
        publish(s, tmp_path / "one", registry=get_registry())
    names = sorted(p.name for p in first)
    assert names == sorted(p.name for p in second) == [
        "CLAIMS.md", "README.md", "accuracy_cost_pareto.png", "closed_loop_trajectories.png",
        "ecdf_abs_error.png", "index.html", "index.html", "lipschitz_quotients.png",
        "rank_groups.png", "results.csv", "results.json"]  # lipschitz ranks by a test
    for a, b in zip(sorted(first), sorted(second), strict=True):
        assert a.read_bytes() == b.read_bytes(), a.name
        assert a.stat().st_size > 0
    folder = tmp_path / "one" / "s"
    results = ResultsFile.model_validate_json((folder / "results.json").read_text())
    assert results.suite == "s" and len(results.records) > 0
    png = (folder / "ecdf_abs_error.png").read_bytes()
    assert png.startswith(b"\x89PNG") and b"Matplotlib" not in png
    readme = (folder / "README.md").read_text()
    assert environment().cpu in readme.replace("\\", "")
    assert "<script>" not in readme and "## Failed cells" in readme
    # Old closed-loop records (pass_rate) keep their table under the task's new columns.
    assert "### s: closed-loop" in readme and "(CLAIMS.md)" in readme


def test_publish_drops_figures_whose_data_is_gone(store: Path, tmp_path: Path) -> None:
    stale = tmp_path / "out" / "t" / "lipschitz_quotients.png"
    stale.parent.mkdir(parents=True)
    stale.write_bytes(b"old")
    with Store(tmp_path / "other.sqlite") as s:
        s.write_cell(metrics(info("ref", "accuracy", suite="t"), test__max_abs=0.0))
        written = publish(s, tmp_path / "out", registry=get_registry())
    assert not stale.exists()
    assert {p.name for p in written} == {"CLAIMS.md", "README.md", "index.html",
                                         "results.csv", "results.json"}


def test_cli_leaderboard_and_publish(store: Path, tmp_path: Path,
                                     capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["leaderboard", "--store", str(store), "--task", "accuracy",
                 "--format", "json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert rows[0]["approximator"] == "ref"
    assert main(["leaderboard", "--store", str(store), "--format", "md"]) == 0
    assert "## s: cost" in capsys.readouterr().out
    assert main(["leaderboard", "--store", str(store)]) == 0
    assert "fast" in capsys.readouterr().out
    assert main(["leaderboard", "--store", str(store), "--suite", "none"]) == 1
    assert main(["leaderboard", "--store", str(tmp_path / "missing.sqlite")]) == 2
    assert "no results store" in capsys.readouterr().err
    small = tmp_path / "small.sqlite"
    with Store(small) as s:
        s.write_cell(metrics(info("ref", "accuracy", suite="t"), test__max_abs=0.0))
    assert main(["publish", "--store", str(small), "--out", str(tmp_path / "pub")]) == 0
    assert str(tmp_path / "pub" / "t" / "README.md") in capsys.readouterr().out
    assert (tmp_path / "pub" / "t" / "results.json").is_file()
    assert main(["publish", "--store", str(small), "--suite", "zzz"]) == 2
    assert "no suite 'zzz'" in capsys.readouterr().err


def test_board_statistics_are_recomputed_from_per_case_values() -> None:
    from lsbench.storage.records import PerCase

    rng = np.random.default_rng(0)
    errors = {"ref": np.zeros(200), "close": rng.exponential(1e-4, 200)}
    errors["shifted"] = errors["close"] + 1e-3
    errors["twin"] = errors["close"].copy()
    records = []
    for name, e in errors.items():
        cell = info(name, "accuracy")
        # The stored value is deliberately wrong: the board must recompute it.
        records += [MetricRecord(cell=cell, provenance=metrics(cell, x=0.0)[0].provenance,
                                 metric=Metric(name="mae", value=123.0, unit="1/time",
                                               split="test",
                                               per_case=PerCase.encode("abs_error", e)))]
    rows = ranked(records)
    by = {r.approximator: r for r in rows}
    assert by["close"].metrics["test/mae"] == pytest.approx(errors["close"].mean())
    lo, hi = by["close"].intervals["test/mae"]
    assert lo < errors["close"].mean() < hi
    assert by["close"].cases["test/max_abs"] == 200
    assert [(r.approximator, r.rank_group) for r in rows] == [
        ("ref", None), ("close", "1–2"), ("twin", "1–2"), ("shifted", "3")]
    assert ranked(records) == rows  # seeded: the same bytes every time
    text = rendered(rows, "md")
    assert f"\\[{format_value(lo)}, {format_value(hi)}\\]" in text
    assert "test/mae_lo" in rendered(rows, "csv").splitlines()[0]


def test_rows_without_per_case_values_say_so() -> None:
    rows = ranked(metrics(info("a", "accuracy"), test__mae=1.0))
    assert not rows[0].per_case and "no per-case values" in rendered(rows, "md")


def test_leaderboard_latest_flag_keeps_the_last_configuration(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from lsbench.cli import main

    path = tmp_path / "r.sqlite"
    with Store(path) as s:
        s.write_cell(metrics(info("a", "accuracy", version="1"), test__max_abs=1.0))
        s.write_cell(metrics(info("a", "accuracy", version="2"), test__max_abs=5.0))
    assert main(["leaderboard", "--store", str(path), "--format", "json"]) == 0
    every = json.loads(capsys.readouterr().out)
    assert main(["leaderboard", "--store", str(path), "--format", "json", "--latest"]) == 0
    latest = json.loads(capsys.readouterr().out)
    assert len(every) == 2 and [r["approximator_version"] for r in latest] == ["2"]
