"""Smaller holes: registrations checked when they are made, split builders that hang or
return garbage, misspelt ``--option`` targets, runs of too many cells."""

from __future__ import annotations

import contextlib
import json
import time
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest
from runnerkit import SPLITS, Exact, Offset, suite

from lsbench.components import Scenario, TaskOptions
from lsbench.data.datasets import BUILTIN_SPLITS, SplitInfo
from lsbench.data.splits import build_splits
from lsbench.errors import InputError, PluginError
from lsbench.execution.plan import expand
from lsbench.hookspecs import hookimpl
from lsbench.plugins import clear_registry_cache, get_registry, load_registry
from lsbench.suites import SuiteData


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


def _data(split: str) -> SuiteData:
    return SuiteData.model_validate({"n": 41, "splits": {"test": {"split": split}},
                                     "train_split": None, "val_split": None})


@pytest.mark.parametrize("returned", ["'a string'", "None"])
def test_a_split_builder_returning_garbage_names_the_split(returned: str) -> None:
    info = SplitInfo(8, eval(f"lambda spec: {returned}"))
    spec = _data("garbage")
    with pytest.raises(PluginError, match=r"split 'garbage': build returned (str|NoneType)"):
        build_splits(spec, splits={"garbage": info}, cache=False)


def test_a_split_builder_raising_names_the_split() -> None:
    def build(spec: Any) -> Any:
        raise TypeError("oops")

    spec = _data("raises")
    with pytest.raises(PluginError, match=r"split 'raises'.build raised TypeError: oops"):
        build_splits(spec, splits={"raises": SplitInfo(8, build)}, cache=False)


def test_a_sleeping_split_builder_is_stopped_at_the_timeout() -> None:
    def build(spec: Any) -> Any:
        with contextlib.suppress(Exception):  # a plugin swallowing errors: still stopped
            time.sleep(30)
        return BUILTIN_SPLITS["test"].build(spec)

    spec = _data("sleepy")
    start = time.monotonic()
    with pytest.raises(PluginError, match=r"split 'sleepy': building it took longer than "
                                          r"0.5 s \(--cell-timeout\)"):
        build_splits(spec, splits={"sleepy": SplitInfo(8, build)}, cache=False, timeout=0.5)
    assert time.monotonic() - start < 10


def test_cli_run_time_limits_a_sleeping_split(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    from lsbench.cli import main

    monkeypatch.setenv("LSBENCH_PLUGINS", "")
    monkeypatch.setenv("LSBENCH_DATA", str(tmp_path / "data"))
    plugin = tmp_path / "sleepy.py"
    plugin.write_text(
        "import time\n"
        "from lsbench.components import SplitInfo\n"
        "from lsbench.data.datasets import BUILTIN_SPLITS\n"
        "from lsbench.hookspecs import hookimpl\n"
        "def build(spec):\n    time.sleep(60)\n    return BUILTIN_SPLITS['test'].build(spec)\n"
        "@hookimpl\ndef register_splits(register):\n"
        "    register(SplitInfo(8, build), 'sleepy')\n")
    definition = {"name": "sleeps", "reference": "newton-ref",
                  "dataset": {"n": 41, "splits": {"test": {"split": "sleepy"}},
                              "train_split": None, "val_split": None},
                  "approximators": [{"name": "newton", "label": "newton-ref"}],
                  "tasks": [{"name": "accuracy"}]}
    path = tmp_path / "sleeps.json"
    path.write_text(json.dumps(definition))
    monkeypatch.setenv("LSBENCH_PLUGINS", "newton")
    start = time.monotonic()
    code = main(["run", "--suite", str(path), "--plugin", str(plugin), "--store",
                 str(tmp_path / "r.sqlite"), "--no-progress", "--cell-timeout", "1"])
    assert time.monotonic() - start < 30
    assert code == 3
    assert "split 'sleepy': building it took longer than 1 s" in capsys.readouterr().err


def test_an_option_for_no_approximator_of_the_run_is_refused() -> None:
    s = suite()
    with pytest.raises(InputError, match=r"--option ofset.KEY=VALUE: no approximator "
                                         r"'ofset' in this run"):
        expand(s, approximators=[Exact, Offset], splits=SPLITS, seeds=[0],
               overrides={"ofset": {"offset": 1.0}}, registry=get_registry())
    cells = expand(s, approximators=[Exact, Offset], splits=SPLITS, seeds=[0],
                   overrides={"offset": {"offset": 1.0}}, registry=get_registry())
    assert {c.options.get("offset") for c in cells if c.info.approximator == "offset"} == {1.0}


def test_cli_refuses_a_misspelt_option_target(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    from lsbench.cli import main

    monkeypatch.setenv("LSBENCH_DATA", str(tmp_path / "data"))
    code = main(["run", "--suite", "quick", "--store", str(tmp_path / "r.sqlite"),
                 "--no-progress", "--in-process", "--option", "chebychev.degree=3"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1
    assert "no approximator 'chebychev' in this run" in err[0]
    assert not (tmp_path / "r.sqlite").exists()


def _grid_suite(values: int, seeds: int, entries: int = 1) -> Any:
    grids = [{"name": "mean", "label": f"mean-{i}",
              "grid": {"epochs": list(range(1 + i * values, 1 + (i + 1) * values))}}
             for i in range(entries)]
    return suite(approximators=[{"name": "exact"}, *grids], seeds=list(range(seeds)))


def test_a_run_of_too_many_cells_is_refused_with_the_count_and_the_cap(
        monkeypatch: pytest.MonkeyPatch) -> None:
    from runnerkit import Mean

    monkeypatch.delenv("LSBENCH_MAX_CELLS", raising=False)
    big = _grid_suite(100, 100, entries=6)  # 600 learned configurations x 100 seeds x 2 + 2
    with pytest.raises(InputError, match=r"expands to 120,002 cells, over the cap of 100,000"):
        expand(big, approximators=[Exact, Mean], splits=SPLITS, registry=get_registry())
    small = _grid_suite(3, 2)  # 3 x 2 x 2 + 2 = 14 cells
    with pytest.raises(InputError, match=r"expands to 14 cells, over the cap of 10"):
        expand(small, approximators=[Exact, Mean], splits=SPLITS, max_cells=10,
               registry=get_registry())
    monkeypatch.setenv("LSBENCH_MAX_CELLS", "13")
    with pytest.raises(InputError, match=r"over the cap of 13"):
        expand(small, approximators=[Exact, Mean], splits=SPLITS, registry=get_registry())
    monkeypatch.setenv("LSBENCH_MAX_CELLS", "14")
    assert len(expand(small, approximators=[Exact, Mean], splits=SPLITS,
                      registry=get_registry())) == 14
    monkeypatch.setenv("LSBENCH_MAX_CELLS", "lots")
    with pytest.raises(InputError, match=r"LSBENCH_MAX_CELLS must be a positive integer"):
        expand(small, approximators=[Exact, Mean], splits=SPLITS, registry=get_registry())


def test_compare_refuses_runs_on_different_datasets(tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    import numpy as np
    from test_compare import DECLARATIONS, record

    from lsbench.cli import main
    from lsbench.report.compare import compare_records
    from lsbench.storage.store import Store

    cases = np.linspace(1e-4, 1e-3, 25)
    a = [record("x", 1e-3, cases)]
    other = record("x", 2e-3, cases * 2)
    b = [other.model_copy(update={"cell": other.cell.model_copy(
        update={"dataset_hash": "e" * 32})})]
    with pytest.raises(InputError, match=r"A and B ran 'accuracy' on different datasets "
                                         r"\(dataset_hash d in A, eeeeeeeeeeee in B"):
        compare_records(a, b, DECLARATIONS)
    a_path, b_path = tmp_path / "a.sqlite", tmp_path / "b.sqlite"
    with Store(a_path) as sa, Store(b_path) as sb:
        sa.write_cell(a)
        sb.write_cell(b)
    assert main(["compare", str(a_path), str(b_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "different datasets" in err[0]


def test_the_malicious_pickle_error_does_not_advise_weights_only_false(tmp_path: Path) -> None:
    import hashlib
    import pickle

    import torch

    from lsbench.learned.checkpoints import MANIFEST, WEIGHTS, load_checkpoint, save_checkpoint

    class _Payload:
        def __reduce__(self) -> tuple[object, tuple[str]]:
            return (print, ("code ran",))

    from pydantic import BaseModel

    class _Options(BaseModel):
        seed: int = 0

    directory = save_checkpoint(tmp_path / "ck", name="demo", version="1", options=_Options(),
                                tensors={"w": torch.zeros(2)}, train_hash="h",
                                train_spec_hash="s")
    (directory / WEIGHTS).write_bytes(pickle.dumps({"w": _Payload()}, protocol=2))
    manifest = json.loads((directory / MANIFEST).read_text())
    manifest["weights_sha256"] = hashlib.sha256((directory / WEIGHTS).read_bytes()).hexdigest()
    (directory / MANIFEST).write_text(json.dumps(manifest))
    with pytest.raises(InputError) as info:
        load_checkpoint(directory)
    message = str(info.value)
    assert "not a readable weights file" in message and "print" in message
    assert "weights_only" not in message and "safe_globals" not in message
    assert "\n" not in message and "\x1b" not in message


def test_a_manifest_naming_a_bigger_network_is_refused_before_it_is_built(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import torch
    from lsbench_plugins.laplace_mlp import LaplaceMLP

    from lsbench.learned.checkpoints import MANIFEST
    from lsbench.testing import tiny_labelled_set

    model = LaplaceMLP(budget="test", queries=4, hidden=8, depth=1)
    model.fit(tiny_labelled_set(size=16, n=41)).save(tmp_path / "ck")
    manifest = json.loads((tmp_path / "ck" / MANIFEST).read_text())
    manifest["options"]["hidden"] = 100000  # tens of GB, were it allocated
    (tmp_path / "ck" / MANIFEST).write_text(json.dumps(manifest))
    devices: list[str] = []
    original = LaplaceMLP._make_core

    def recording(self: Any, grid: Any, inputs: Any) -> Any:
        devices.append(torch.empty(0).device.type)
        if devices[-1] != "meta":
            raise AssertionError("the network was built for real before the check")
        return original(self, grid, inputs)

    monkeypatch.setattr(LaplaceMLP, "_make_core", recording)
    with pytest.raises(InputError, match=r"does not fit laplace-mlp's network with its "
                                         r"recorded options"):
        LaplaceMLP.load(tmp_path / "ck")
    assert devices == ["meta"]
