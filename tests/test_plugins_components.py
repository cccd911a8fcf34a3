"""Tasks, splits and scenarios as plugins: the hooks, called through pluggy's ``pm.hook``."""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from lsbench.control.scenarios import Scenario, default_plant, initial_condition
from lsbench.data.datasets import BUILTIN_SPLITS, SplitInfo
from lsbench.errors import InputError, PluginError
from lsbench.grid import age_grid
from lsbench.hookspecs import hookimpl
from lsbench.plugins import clear_registry_cache, get_registry, load_registry
from lsbench.storage.records import Metric
from lsbench.tasks import MetricSpec, TaskBase, TaskOptions, primary_metric


class NoOptions(TaskOptions):
    pass


class ZeroTask(TaskBase[NoOptions]):
    name = "zero"
    version = "1"
    Options = NoOptions
    metrics = (MetricSpec("zero", "zero", primary=True),)

    def run(self, approximator: Any, context: Any, seed: int) -> list[Metric]:
        return [Metric(name="zero", value=0.0)]


def _plugin(name: str, **hooks: Any) -> Any:
    return SimpleNamespace(__name__=name, **{k: hookimpl(v) for k, v in hooks.items()})


@pytest.fixture(autouse=True)
def _fresh_cache() -> Any:
    clear_registry_cache()
    yield
    clear_registry_cache()


def test_hook_register_tasks_adds_a_task_with_its_metric_declaration() -> None:
    def register_tasks(register: Any) -> None:
        register(ZeroTask)

    registry = load_registry(plugins=[_plugin("zeros", register_tasks=register_tasks)],
                             entry_points=False)
    assert registry.component("task", "zero") is ZeroTask
    assert registry.components["task"]["zero"].provider.plugin == "zeros"
    assert primary_metric(ZeroTask) == MetricSpec("zero", "zero", primary=True)
    with pytest.raises(InputError, match=r"unknown task 'accuracy' \(known: zero\)"):
        registry.component("task", "accuracy")


def test_built_in_tasks_splits_and_scenarios_come_from_the_core_entry_point() -> None:
    registry = load_registry(environ={"LSBENCH_PLUGINS": ""})  # core still loads
    assert registry.names() == []
    assert registry.component_names("task") == ["accuracy", "adaptive", "closed-loop",
                                                "cost", "lipschitz"]
    assert set(registry.component_names("split")) == {*BUILTIN_SPLITS, "adaptive", "adaptive-train"}
    assert {"default", "figure5", "manifold", "perturbed"} <= set(
        registry.component_names("scenario"))
    assert {c.provider.plugin for c in registry.components["task"].values()} == {"core"}


def test_hook_register_splits_adds_a_split_found_by_name() -> None:
    info = SplitInfo(7, BUILTIN_SPLITS["test"].build, description="seven test cases")

    def register_splits(register: Any) -> None:
        register(info, "seven")

    registry = load_registry(plugins=[_plugin("sevens", register_splits=register_splits)],
                             entry_points=False)
    assert registry.component("split", "seven") is info


def test_hook_register_scenarios_adds_an_initial_condition() -> None:
    scenario = Scenario("flat", "initial-condition",
                        lambda eq, grid, eta0: np.stack([eq.x1star, eq.x2star]))

    def register_scenarios(register: Any) -> None:
        register(scenario)

    registry = load_registry(plugins=[_plugin("flats", register_scenarios=register_scenarios)])
    grid = age_grid(1.0, 101)
    eq = default_plant(grid).steady_state(8.45)
    scenarios = registry.scenarios()
    np.testing.assert_array_equal(initial_condition("flat", eq, grid, scenarios=scenarios),
                                  np.stack([eq.x1star, eq.x2star]))
    with pytest.raises(InputError, match=r"unknown initial condition 'nope'.*flat"):
        initial_condition("nope", eq, grid, scenarios=scenarios)
    # Passed explicitly: the default (lsbench's own scenarios) does not know it.
    with pytest.raises(InputError, match="unknown initial condition 'flat'"):
        initial_condition("flat", eq, grid)


def test_hooks_run_in_pluggys_order_one_implementation_at_a_time() -> None:
    order: list[str] = []

    def late(register: Any) -> None:
        order.append("late")

    def early(register: Any) -> None:
        order.append("early")

    def wrapper(register: Any) -> Any:
        order.append("wrapper-before")
        result = yield
        order.append("wrapper-after")
        return result

    plugins = [
        SimpleNamespace(__name__="late", register_tasks=hookimpl(trylast=True)(late)),
        SimpleNamespace(__name__="early", register_tasks=hookimpl(tryfirst=True)(early)),
        SimpleNamespace(__name__="wrap", register_tasks=hookimpl(wrapper=True)(wrapper)),
    ]
    registry = load_registry(plugins=plugins, entry_points=False, warn=False)
    assert order == []  # components are collected on first use
    assert registry.component_names("task") == []
    assert order == ["early", "late"]
    # A registration hook has nothing to wrap: the wrapper's plugin fails, alone.
    (failure,) = registry.failures
    assert failure.provider.plugin == "wrap" and "cannot be a wrapper" in failure.error


def test_a_raising_hook_is_skipped_whole_and_the_others_register() -> None:
    def bad(register: Any) -> None:
        register(ZeroTask)
        raise RuntimeError("boom after one registration")

    class Other(ZeroTask):
        name = "other"

    def good(register: Any) -> None:
        register(Other)

    registry = load_registry(plugins=[_plugin("bad", register_tasks=bad),
                                      _plugin("good", register_tasks=good)],
                             entry_points=False, warn=False)
    assert registry.component_names("task") == ["other"]
    (failure,) = registry.failures
    assert failure.provider.plugin == "bad" and "boom after one registration" in failure.error


def test_a_task_name_clash_is_refused_only_where_used() -> None:
    class Accuracy(ZeroTask):
        name = "accuracy"

    def clash(register: Any) -> None:
        register(Accuracy)

    registry = load_registry(plugins=[_plugin("clash", register_tasks=clash)])
    assert "accuracy" not in registry.component_names("task")
    assert registry.component("task", "cost").name == "cost"
    with pytest.raises(PluginError, match="task name 'accuracy' is registered twice") as info:
        registry.component("task", "accuracy")
    assert "plugin 'clash'" in str(info.value)
    assert "plugin 'core' (distribution lsbench" in str(info.value)


def test_a_registry_resolves_tasks_splits_and_scenarios_by_name() -> None:
    registry = get_registry()
    assert registry.task("accuracy").name == "accuracy"
    assert registry.split("test").size == 1000 and "adaptive" in registry.splits()
    assert registry.scenarios()["figure5"].kind == "initial-condition"
    assert "closed-loop" in registry.metric_declarations()


def test_the_plugin_module_keeps_no_current_registry() -> None:
    import lsbench.plugins as plugins

    assert not hasattr(plugins, "current_registry")
    assert not hasattr(plugins, "_LAST")

