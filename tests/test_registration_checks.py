"""Registrations are checked when they are made: a bad split, task or scenario is refused,
naming the plugin that registered it and what is wrong with it."""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import pytest

from lsbench.components import Scenario, TaskOptions
from lsbench.data.datasets import BUILTIN_SPLITS, SplitInfo
from lsbench.hookspecs import hookimpl
from lsbench.plugins import clear_registry_cache, load_registry


@pytest.fixture(autouse=True)
def _fresh_cache() -> Any:
    clear_registry_cache()
    yield
    clear_registry_cache()


def _registry(kind: str, obj: Any, name: str = "bad") -> Any:
    def hook(register: Any) -> None:
        register(obj, name)

    plugin = SimpleNamespace(__name__="badplug", **{f"register_{kind}s": hookimpl(hook)})
    registry = load_registry(plugins=[plugin], environ={"LSBENCH_PLUGINS": ""}, warn=False)
    registry.load_components()
    return registry


def _build(spec: Any) -> Any:
    return BUILTIN_SPLITS["test"].build(spec)


class _Options(TaskOptions):
    pass


class _NoMetrics:
    name = "no-metrics"
    version = "1"
    Options = _Options

    def run(self, approximator: Any, context: Any, seed: int) -> list[Any]:
        return []


@pytest.mark.parametrize(("kind", "obj", "problem"), [
    ("split", SplitInfo(-5, _build), "size is -5, not a positive integer"),
    ("split", SplitInfo(0, _build), "size is 0"),
    ("split", SplitInfo(8, _build, n=2), "n is 2, not None or an integer of at least 3"),
    ("split", SplitInfo(8, "not callable"), "build is 'not callable', not callable"),
    ("split", {"size": 8}, "a split is a SplitInfo, got dict"),
    ("task", _NoMetrics, "it has no attribute 'metrics'"),
    ("task", type("T", (), {"name": "t", "version": "1", "Options": dict, "metrics": (),
                            "run": lambda *a: []}),
     "Options does not subclass lsbench.components.TaskOptions"),
    ("scenario", Scenario("bad", "plant-ish", print), "kind is 'plant-ish'"),  # type: ignore[arg-type]
    ("scenario", Scenario("bad", "plant", None), "build is None, not callable"),  # type: ignore[arg-type]
])
def test_a_bad_registration_is_refused_naming_the_plugin(kind: str, obj: Any,
                                                         problem: str) -> None:
    registry = _registry(kind, obj)
    assert "bad" not in registry.components[kind]
    (failure,) = registry.failures
    assert failure.provider.plugin == "badplug"
    message = str(failure.to_error())
    assert f"registered the {kind} 'bad': {problem}" in message and "\n" not in message
