"""A task's metric declarations (``Task.metrics``) are what every board shows.

A tiny task from an outside file plugin declares two metrics; its records get the
declared titles and units in the Markdown board, the terminal table and the HTML page,
its help text in the README legend and the page, and rows ranked by its declared
primary metric (not by the first metric with a direction, as for an undeclared task).
The declarations are handed to the boards (``Registry.metric_declarations()``): the
report reads no registry of its own, and imports no task.
"""

from __future__ import annotations

import re
import subprocess
import sys
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path

import pytest

from lsbench.components import MetricSpec
from lsbench.plugins import get_registry
from lsbench.render import render_tables
from lsbench.report.html import render_suite_page
from lsbench.report.leaderboard import board_columns, board_rows
from lsbench.report.publish import publish_suite
from lsbench.report.tables import board_tables
from lsbench.storage.provenance import environment
from lsbench.storage.records import CellInfo, Metric, MetricRecord, Provenance
from lsbench.tasks import primary_metric

PLUGIN = '''
from typing import Any

from lsbench.hookspecs import hookimpl
from lsbench.storage.records import Metric
from lsbench.tasks import MetricSpec, TaskBase, TaskOptions


class GapOptions(TaskOptions):
    pass


class GapTask(TaskBase[GapOptions]):
    name = "gap-demo"
    version = "1"
    Options = GapOptions
    metrics = (
        MetricSpec("worst_gap", "worst gap", unit="furlong", primary=True, split="test",
                   headline=50, help="largest gap over the {split} split"),
        MetricSpec("a_spread", "spread", unit="furlong", split="test",
                   help="spread of the gaps"),
    )

    def run(self, approximator: Any, context: Any, seed: int) -> list[Metric]:
        return []


@hookimpl
def register_tasks(register: Any) -> None:
    register(GapTask)
'''
PROVENANCE = Provenance(environment=environment(), options={}, wall_time_s=0.1,
                        timestamp=datetime(2026, 1, 1, tzinfo=UTC))
# worst_gap ranks c, b, a; a_spread (the first directed column by name) would rank a, b, c.
VALUES = {"a": (3e-3, 1e-6), "b": (2e-3, 2e-6), "c": (1e-3, 3e-6)}


@pytest.fixture
def declarations(tmp_path: Path) -> dict[str, tuple[MetricSpec, ...]]:
    path = tmp_path / "gap_demo.py"
    path.write_text(PLUGIN)
    registry = get_registry([path])
    assert primary_metric(registry.task("gap-demo")).name == "worst_gap"  # type: ignore[union-attr]
    return registry.metric_declarations()


def records() -> list[MetricRecord]:
    out = []
    for name, (gap, spread) in VALUES.items():
        cell = CellInfo(suite="demo", task="gap-demo", task_version="1", approximator=name,
                        approximator_version="1", approximator_kind="numeric",
                        options_hash="o", dataset_hash="d", seed=0, reference=False)
        for metric, value in (("worst_gap", gap), ("a_spread", spread)):
            out.append(MetricRecord(cell=cell, provenance=PROVENANCE, metric=Metric(
                name=metric, value=value, unit="furlong", split="test")))
    return out


@pytest.mark.parametrize("undeclared", [{}, {"gap-demo": ()}])
def test_an_undeclared_task_ranks_by_its_first_directed_column(
        undeclared: dict[str, Sequence[MetricSpec]]) -> None:
    rows = board_rows(records(), undeclared)
    assert [r.approximator for r in rows] == ["a", "b", "c"]  # by test/a_spread
    assert [c.title for c in board_columns(rows, "gap-demo", undeclared)] == [
        "test/a_spread", "test/worst_gap"]


def test_a_plugin_task_declaration_drives_every_board(
        declarations: dict[str, tuple[MetricSpec, ...]], tmp_path: Path) -> None:
    rows = board_rows(records(), declarations)
    assert [(r.approximator, r.rank) for r in rows] == [("c", 1), ("b", 2), ("a", 3)]
    assert [c.title for c in board_columns(rows, "gap-demo", declarations)] == [
        "worst gap", "spread"]

    markdown = render_tables(board_tables(rows, declarations), "md")
    header = next(line for line in markdown.splitlines() if line.startswith("| rank"))
    assert "| worst gap | spread |" in header
    assert "ranked by worst gap, by value" in markdown
    assert "Units: worst gap, spread in furlong." in markdown

    terminal = render_tables(board_tables(rows, declarations), "table", width=200)
    assert re.search(r"worst gap\s+spread", terminal)
    assert "Units: worst gap, spread in furlong." in terminal

    page = render_suite_page("demo", records(), rows, [], declarations)
    assert ('title="largest gap over the test split"><button type="button">worst gap'
            in page)
    assert ("<dt>worst gap</dt><dd>largest gap over the test split <span class=\"dir\">"
            "(unit furlong, lower is better)</span></dd>") in page

    # The headline column it declares, and its legend line in the README.
    folder = tmp_path / "out"
    publish_suite(records(), "demo", folder, declarations)
    readme = (folder / "README.md").read_text()
    assert "| accuracy rank | approximator | kind | worst gap | status |" in readme
    assert ("- worst gap (furlong, lower is better): largest gap over the test split"
            in readme)
    first = {p.name: p.read_bytes() for p in sorted(folder.iterdir())}
    publish_suite(records(), "demo", folder, declarations)
    assert {p.name: p.read_bytes() for p in sorted(folder.iterdir())} == first


def test_the_declarations_are_the_ones_handed_in(
        declarations: dict[str, tuple[MetricSpec, ...]]) -> None:
    # The registry that knows the task is still loaded: the boards read only their argument.
    assert [r.approximator for r in board_rows(records(), {})] == ["a", "b", "c"]
    assert [r.approximator for r in board_rows(records(), declarations)] == ["c", "b", "a"]


def test_the_report_imports_no_task_and_no_registry() -> None:
    # Every module of lsbench.report, imported in a fresh process: the registry reaches
    # them as an argument, from the faces.
    code = """
import importlib, pkgutil, sys
import lsbench.report as report
for module in pkgutil.iter_modules(report.__path__):
    importlib.import_module(f"lsbench.report.{module.name}")
print(sorted(m for m in sys.modules
             if m.startswith(("lsbench.tasks", "lsbench.plugins", "lsbench.control"))))
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, check=True).stdout
    assert out.strip() == "[]"
