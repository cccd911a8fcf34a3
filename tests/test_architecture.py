"""The layers hold: no import cycle anywhere, and the names the suite needs are resolved
when it is expanded, in the registry it was given."""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import grimp
import pytest

from lsbench.errors import InputError
from lsbench.execution.plan import expand
from lsbench.hookspecs import hookimpl
from lsbench.plugins import load_registry
from lsbench.suites import Suite


def _cycles(graph: Any) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan's algorithm;
    grimp reports chains between two modules, not the cycles of a whole graph)."""
    modules = sorted(graph.modules)
    edges = {m: sorted(graph.find_modules_directly_imported_by(m)) for m in modules}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(root: str) -> None:
        # Iterative: the import graph is deep enough to make recursion fragile.
        work = [(root, iter(edges[root]))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = len(index)
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(edges.get(child, ()))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.append(member)
                    if member == node:
                        break
                if len(component) > 1:
                    found.append(sorted(component))

    for module in modules:
        if module not in index:
            visit(module)
    return found


def test_no_module_of_lsbench_or_its_plugins_is_in_an_import_cycle() -> None:
    # Imports inside functions count (they run), and so do those under TYPE_CHECKING: an
    # annotation that needs a module above its own is a layer in the wrong place (the
    # layers contract of pyproject.toml excludes them; this test does not).
    graph = grimp.build_graph("lsbench", "lsbench_plugins", include_external_packages=False,
                              exclude_type_checking_imports=False)
    assert _cycles(graph) == []


def test_the_cycle_finder_finds_a_cycle() -> None:
    graph = grimp.ImportGraph()
    for importer, imported in (("a.x", "a.y"), ("a.y", "a.z"), ("a.z", "a.x"), ("a.z", "a.w")):
        graph.add_import(importer=importer, imported=imported)
    assert _cycles(graph) == [["a.x", "a.y", "a.z"]]


def _suite(**changes: Any) -> Suite:
    spec: dict[str, Any] = {
        "name": "layers", "reference": "newton", "seeds": [0],
        "approximators": [{"name": "newton"}],
        "tasks": [{"name": "accuracy"}],
        "dataset": {"n": 51, "splits": {"test": {"size": 4}}, "train_split": None,
                    "val_split": None},
    }
    return Suite.model_validate({**spec, **changes})


def test_expand_resolves_tasks_and_splits_in_the_registry_it_is_given() -> None:
    registry = load_registry(warn=False)
    cells = expand(_suite(), registry=registry, cache=False)
    assert [c.task_class for c in cells] == [registry.task("accuracy")]
    assert {c.registry_config for c in cells} == {registry.config}
    with pytest.raises(InputError, match="unknown task 'sevens'"):
        expand(_suite(tasks=[{"name": "sevens"}]), registry=registry, cache=False)
    with pytest.raises(InputError, match="unknown split 'sevens'"):
        expand(_suite(dataset={"n": 51, "splits": {"test": {"split": "sevens", "size": 4}},
                               "train_split": None, "val_split": None}),
               registry=registry, cache=False)


def test_a_task_of_another_registry_is_unknown_to_this_one() -> None:
    from lsbench.tasks.accuracy import AccuracyTask

    class Renamed(AccuracyTask):
        name = "accuracy-again"

    plugin = SimpleNamespace(__name__="again",
                             register_tasks=hookimpl(lambda register: register(Renamed)))
    with_it = load_registry(plugins=[plugin], warn=False)
    cells = expand(_suite(tasks=[{"name": "accuracy-again"}]), registry=with_it, cache=False)
    assert cells[0].task_class is Renamed
    with pytest.raises(InputError, match="unknown task 'accuracy-again'"):
        expand(_suite(tasks=[{"name": "accuracy-again"}]), registry=load_registry(warn=False),
               cache=False)
