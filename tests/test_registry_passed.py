"""The registry is passed, never defaulted: a plugin's scenarios, splits and task
declarations reach every place that reads them, and no function falls back to the
built-ins when the caller forgets to pass them."""

from __future__ import annotations

import inspect
from collections.abc import Callable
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
