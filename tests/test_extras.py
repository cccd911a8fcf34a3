"""Optional extras: a missing torch, distributed or matplotlib is one line naming the extra.

The CLI cases run in one fresh interpreter whose ``sys.modules`` holds ``None`` for the
heavy packages, so ``import torch`` raises ``ModuleNotFoundError`` there as it does where
the extra is not installed (this venv has every extra; tests/test_no_extras_venv.py runs
a real install without them).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import types
from pathlib import Path
from typing import Any

import pytest

from lsbench.errors import InputError, MissingExtraError, PluginFault
from lsbench.extras import EXTRAS, describe_missing, missing_extra, missing_module

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("torch", "matplotlib", "distributed", "dask")


def _not_found(name: str) -> ModuleNotFoundError:
    return ModuleNotFoundError(f"No module named {name!r}", name=name)


def _raised_under_plugin_fault(name: str) -> PluginFault:
    try:
        try:
            raise _not_found(name)
        except ModuleNotFoundError as exc:
            raise PluginFault("fno", "fit", exc) from exc
    except PluginFault as fault:
        return fault


@pytest.mark.parametrize(("module", "extra"), [
    ("torch", "learned"), ("distributed", "dask"), ("dask", "dask"), ("matplotlib", "publish"),
])
def test_each_heavy_module_names_its_extra(module: str, extra: str) -> None:
    assert EXTRAS[module] == extra
    assert describe_missing(_not_found(module)) == (
        f"needs {module}: pip install 'lsbench[{extra}]'")


def test_a_missing_extra_under_a_plugin_fault_names_the_plugin_method() -> None:
    error = missing_extra(_raised_under_plugin_fault("torch"))
    assert isinstance(error, MissingExtraError) and isinstance(error, InputError)
    assert str(error) == "fno.fit needs torch: pip install 'lsbench[learned]'"
    assert (error.module, error.extra, error.where) == ("torch", "learned", "fno.fit")


def test_the_caller_can_name_the_feature() -> None:
    error = missing_extra(_not_found("distributed"), "--executor dask")
    assert str(error) == "--executor dask needs distributed: pip install 'lsbench[dask]'"


def _raised_while_handling(name: str, *, suppress: bool) -> RuntimeError:
    try:
        try:
            raise _not_found(name)
        except ModuleNotFoundError:
            if suppress:
                raise RuntimeError("drawing failed") from None
            raise RuntimeError("drawing failed")  # noqa: B904 - the implicit context is the case
    except RuntimeError as exc:
        return exc


def test_an_error_raised_while_handling_the_import_error_is_traced_back() -> None:
    assert missing_module(_raised_while_handling("matplotlib", suppress=False)) == "matplotlib"
    # ``from None`` says the import error is not the cause.
    assert missing_module(_raised_while_handling("matplotlib", suppress=True)) is None


@pytest.mark.parametrize("exc", [
    _not_found("numpy"), _not_found("torchvision"), ModuleNotFoundError("no name given"),
    ValueError("torch"), ImportError("cannot import name 'x' from 'torch'", name="torch"),
])
def test_other_errors_are_not_missing_extras(exc: BaseException) -> None:
    assert missing_module(exc) is None
    assert describe_missing(exc) is None
    assert missing_extra(exc) is None


def test_a_missing_submodule_of_an_imported_package_is_not_a_missing_extra(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """torch imported, ``torch._C`` absent: a broken install, not the extra to install."""
    monkeypatch.setitem(sys.modules, "torch", types.ModuleType("torch"))
    assert missing_module(_not_found("torch._C")) is None
    monkeypatch.setitem(sys.modules, "torch", None)
    assert missing_module(_not_found("torch._C")) == "torch"


# -- the command line, with the heavy packages hidden ------------------------------------

_DRIVER = """
import contextlib, io, json, sys
for name in {heavy!r}:
    sys.modules[name] = None
from lsbench.cli import main
results = []
for argv in json.loads(sys.argv[1]):
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main(argv)
    results.append({{"code": code, "stderr": err.getvalue()}})
print(json.dumps(results))
"""

_SUITE = {"name": "extras", "dataset": {"n": 51, "splits": {"test": {"size": 8}},
                                        "train_split": None, "val_split": None},
          "approximators": [{"name": "newton"}],
          "tasks": [{"name": "accuracy", "splits": ["test"]}]}


@pytest.fixture(scope="module")
def hidden_extras(tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict[str, Any]]:
    """Each command's exit code and stderr in one interpreter without the extras."""
    tmp = tmp_path_factory.mktemp("extras")
    suite = tmp / "suite.json"
    suite.write_text(json.dumps(_SUITE))
    commands = {
        "learned": ["fit", "fno", "--budget", "test", "--out", str(tmp / "checkpoints"),
                    "--data", str(tmp / "data")],
        "publish": ["simulate", "--plot", str(tmp / "plot.png"), "--horizon", "0.5"],
        "dask": ["run", "--suite", str(suite), "--executor", "dask", "--quiet",
                 "--store", str(tmp / "results.sqlite")],
    }
    env = {"LSBENCH_DATA": str(tmp / "data"), "LSBENCH_STORE": str(tmp / "store.sqlite")}
    done = subprocess.run(
        [sys.executable, "-c", _DRIVER.format(heavy=HEAVY), json.dumps(list(commands.values()))],
        capture_output=True, text=True, cwd=tmp, timeout=300,
        env={**_environment(), **env})
    assert done.returncode == 0, done.stderr
    return dict(zip(commands, json.loads(done.stdout.splitlines()[-1]), strict=True))


def _environment() -> dict[str, str]:
    return {k: v for k, v in os.environ.items() if k not in ("LSBENCH_DEBUG", "LSBENCH_PLUGINS")}


@pytest.mark.parametrize(("extra", "line"), [
    ("learned", "lsbench fit: error: fno.fit needs torch: pip install 'lsbench[learned]'"),
    ("publish", "lsbench simulate: error: this command needs matplotlib: "
                "pip install 'lsbench[publish]'"),
    ("dask", "lsbench run: error: --executor dask needs distributed: "
             "pip install 'lsbench[dask]'"),
])
def test_a_command_needing_a_missing_extra_says_which_in_one_line_and_exits_2(
        hidden_extras: dict[str, dict[str, Any]], extra: str, line: str) -> None:
    result = hidden_extras[extra]
    assert result["stderr"].splitlines() == [line], result["stderr"]
    assert result["code"] == 2
