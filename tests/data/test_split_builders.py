"""Split builders that hang, raise or return garbage: each is stopped or refused, naming
the split, in the library and in ``lsbench run``."""

from __future__ import annotations

import contextlib
import json
import time
from pathlib import Path
from typing import Any

import pytest

from lsbench.data.datasets import BUILTIN_SPLITS, SplitInfo
from lsbench.data.splits import build_splits
from lsbench.errors import PluginError
from lsbench.plugins import clear_registry_cache
from lsbench.suites import SuiteData


@pytest.fixture(autouse=True)
def _fresh_cache() -> Any:
    clear_registry_cache()
    yield
    clear_registry_cache()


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
