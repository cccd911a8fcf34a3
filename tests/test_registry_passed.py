"""The registry is passed, never defaulted: a plugin's scenarios, splits and task
declarations reach every place that reads them, and no function falls back to the
built-ins when the caller forgets to pass them."""

from __future__ import annotations

import inspect
from collections.abc import Callable
from pathlib import Path
from types import SimpleNamespace
from typing import Any, ClassVar

import numpy as np
import pytest

from lsbench.approximator import Approximator
from lsbench.components import Metric, MetricSpec, Scenario, TaskContext, TaskOptions
from lsbench.hookspecs import hookimpl
from lsbench.plugins import load_registry
from lsbench.testing import check_task


def _my_ic(eq: Any, grid: Any, eta0: Any) -> Any:
    return np.stack([eq.x1star, eq.x2star])


class ReadsMyIc:
    """A task that needs the scenario its own plugin registers."""

    name: ClassVar[str] = "reads-my-ic"
    version: ClassVar[str] = "1"
    Options: ClassVar[type[TaskOptions]] = TaskOptions
    metrics: ClassVar[tuple[MetricSpec, ...]] = (
        MetricSpec("found", "my-ic found", unit="1", better="none", primary=True),)

    def __init__(self, options: TaskOptions) -> None:
        self.options = options

    def run(self, approximator: Approximator, context: TaskContext, seed: int) -> list[Metric]:
        scenario = context.scenarios["my-ic"]  # KeyError when the context lacks it
        return [Metric(name="found", value=1.0, better="none",
                       unit="1" if scenario.kind == "initial-condition" else "?")]


def _plugin() -> SimpleNamespace:
    return SimpleNamespace(
        __name__="my_plugin",
        register_scenarios=hookimpl(lambda register: register(
            Scenario("my-ic", "initial-condition", _my_ic, "the plugin's start"))),
        register_tasks=hookimpl(lambda register: register(ReadsMyIc)))


def test_the_conformance_kit_runs_a_task_with_its_registrys_scenarios() -> None:
    registry = load_registry(plugins=[_plugin()], warn=False)
    assert "my-ic" in registry.scenarios()
    results = check_task(registry.task("reads-my-ic"), registry=registry)
    assert [(r.check, r.passed, r.error) for r in results] == [
        ("check_task_contract", True, None), ("check_task_metrics", True, None),
        ("check_task_deterministic", True, None)]


def _required_keyword(function: Callable[..., Any], name: str) -> bool:
    parameter = inspect.signature(function).parameters[name]
    return (parameter.kind is inspect.Parameter.KEYWORD_ONLY
            and parameter.default is inspect.Parameter.empty)


def _places() -> list[tuple[Callable[..., Any], str]]:
    from lsbench.data import datasets
    from lsbench.execution.plan import expand
    from lsbench.report.contributed import verify_contributed
    from lsbench.report.publish import publish
    from lsbench.storage.exchange import verify_suite_data

    return [(TaskContext, "scenarios"), (TaskContext, "splits"), (check_task, "registry"),
            (datasets.split_info, "splits"), (datasets.build_dataset, "splits"),
            (datasets.load_split, "splits"), (datasets.suite_data_identity, "splits"),
            (verify_suite_data, "splits"), (verify_contributed, "splits"),
            (verify_contributed, "declarations"), (publish, "registry"),
            (expand, "registry")]


@pytest.mark.parametrize(("function", "name"), _places(),
                         ids=lambda x: x if isinstance(x, str) else x.__qualname__)
def test_the_registrys_parts_are_required_keywords(function: Callable[..., Any],
                                                   name: str) -> None:
    assert _required_keyword(function, name)


def test_a_context_without_scenarios_is_refused() -> None:
    from lsbench.suites import ApproximatorSpec, TaskSpec, load_suite

    suite = load_suite("quick")
    with pytest.raises(TypeError, match="scenarios"):
        TaskContext(suite=suite, task=TaskSpec(name="accuracy"),  # type: ignore[call-arg]
                    approximator=ApproximatorSpec(name="newton"), splits={})


# -- the faces that read declarations take --plugin -----------------------------------------

GAP_PLUGIN = '''
from typing import Any

import numpy as np

from lsbench.components import Metric
from lsbench.hookspecs import hookimpl
from lsbench.tasks import MetricSpec, TaskBase, TaskOptions, checked_predict


class GapTask(TaskBase[TaskOptions]):
    name = "gap-demo"
    version = "1"
    Options = TaskOptions
    metrics = (
        MetricSpec("worst_gap", "worst gap", unit="1/time", primary=True, split="test"),
        MetricSpec("a_spread", "spread", unit="1/time", split="test"),
        MetricSpec("internal", "internal", unit="1", split="test", board=False),
    )

    def run(self, approximator: Any, context: Any, seed: int) -> list[Metric]:
        a, k, mu, zeta = context.cases("test")
        gap = float(np.max(np.abs(checked_predict(approximator, k, mu, a) - zeta)))
        # a_spread ranks the rows the other way round, and is the first directed column by
        # name: what a board that lacks the declarations ranks by.
        return [Metric(name="worst_gap", value=gap, unit="1/time", split="test"),
                Metric(name="a_spread", value=1.0 / (1.0 + gap), unit="1/time", split="test"),
                Metric(name="internal", value=1.0, split="test")]


@hookimpl
def register_tasks(register: Any) -> None:
    register(GapTask)
'''
GAP_SUITE = {
    "name": "gaps", "reference": "newton", "seeds": [0],
    "dataset": {"seed": 0, "n": 101, "splits": {"test": {"size": 12}}, "train_split": None,
                "val_split": None},
    "approximators": [{"name": "newton"}, {"name": "chebyshev"}, {"name": "euler-lotka"}],
    "tasks": [{"name": "gap-demo"}],
}


@pytest.fixture(scope="module")
def gap_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    import json

    from lsbench.cli import main

    folder = tmp_path_factory.mktemp("gaps")
    plugin, suite, store = folder / "gap_demo.py", folder / "gaps.json", folder / "s.sqlite"
    plugin.write_text(GAP_PLUGIN)
    suite.write_text(json.dumps(GAP_SUITE))
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("LSBENCH_DATA", str(folder / "data"))
        assert main(["run", "--suite", str(suite), "--plugin", str(plugin), "--store",
                     str(store), "--in-process", "--no-progress"]) == 0
    return plugin, store


def _json(capsys: pytest.CaptureFixture[str], argv: list[str]) -> Any:
    import json

    from lsbench.cli import main

    capsys.readouterr()
    assert main(argv) == 0
    return json.loads(capsys.readouterr().out)


def test_leaderboard_ranks_a_plugins_task_by_its_declared_primary_with_plugin(
        gap_run: tuple[Path, Path], capsys: pytest.CaptureFixture[str]) -> None:
    plugin, store = gap_run
    argv = ["leaderboard", "--store", str(store), "--format", "json"]

    def ranked(rows: list[dict[str, Any]]) -> list[str]:
        return [row["approximator"] for row in rows
                if row.get("task") == "gap-demo" and row.get("rank") is not None]

    # By the worst gap, lower first; without the declarations, by the spread.
    assert ranked(_json(capsys, [*argv, "--plugin", str(plugin)])) == ["chebyshev",
                                                                        "euler-lotka"]
    assert ranked(_json(capsys, argv)) == ["euler-lotka", "chebyshev"]


def test_publish_and_compare_read_a_plugins_declarations_with_plugin(
        gap_run: tuple[Path, Path], capsys: pytest.CaptureFixture[str],
        tmp_path: Path) -> None:
    from lsbench.cli import main

    plugin, store = gap_run
    assert main(["publish", "--store", str(store), "--out", str(tmp_path / "out"),
                 "--plugin", str(plugin)]) == 0
    readme = (tmp_path / "out" / "gaps" / "README.md").read_text()
    assert "| worst gap |" in readme and "ranked by worst gap" in readme
    argv = ["compare", "--store", str(store), "--a", "chebyshev", "--b", "euler-lotka",
            "--format", "json"]
    # The board's columns, as the task declares them: `internal` is stored, not shown.
    declared = {row["metric"] for row in _json(capsys, [*argv, "--plugin", str(plugin)])}
    assert declared == {"test/worst_gap", "test/a_spread"}
    assert "test/internal" in {row["metric"] for row in _json(capsys, argv)}


def test_the_pandas_board_reads_a_plugins_declarations_from_plugins(
        gap_run: tuple[Path, Path]) -> None:
    import lsbench

    plugin, store = gap_run
    frame = lsbench.board(store, task="gap-demo", plugins=[plugin])
    assert list(frame[frame["rank"].notna()].approximator) == ["chebyshev", "euler-lotka"]
