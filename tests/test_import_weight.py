"""What importing lsbench costs: which heavy modules a plain import loads (none)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

import lsbench

HEAVY = ("torch", "scipy", "matplotlib", "pandas", "distributed", "rich",
         "lsbench.execution.runner", "lsbench.storage.store", "lsbench.report.publish",
         "lsbench.control", "numba", "llvmlite", "lsbench._compiled")


def _loaded_after(code: str) -> set[str]:
    probe = f"{code}\nimport json, sys\nprint(json.dumps(sorted(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", probe], check=True, capture_output=True,
                         text=True).stdout
    return set(json.loads(out.splitlines()[-1]))


@pytest.mark.parametrize("code", ["import lsbench", "import lsbench.approximator"])
def test_plain_import_loads_no_heavy_module(code: str) -> None:
    loaded = _loaded_after(code)
    assert not loaded & set(HEAVY), sorted(loaded & set(HEAVY))
    if code.endswith("approximator"):
        assert "numpy" not in loaded  # a plugin's first import pays only for pydantic


def test_registry_loads_without_torch() -> None:
    loaded = _loaded_after("from lsbench.plugins import get_registry\n"
                           "assert 'fno' in get_registry().names()")
    assert "torch" not in loaded and "matplotlib" not in loaded


def test_cli_parser_loads_no_library_module() -> None:
    loaded = _loaded_after("from lsbench.cli import build_parser\nbuild_parser()")
    assert not loaded & {"numpy", "scipy", "torch", "lsbench.plugins"}


def test_every_lazy_export_resolves() -> None:
    exported = set(lsbench.__all__) - {"__version__"}
    assert exported == set(lsbench._EXPORTS)
    for name in sorted(exported):
        assert getattr(lsbench, name) is not None
    assert set(dir(lsbench)) >= exported
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        _ = lsbench.nope  # type: ignore[attr-defined]


@pytest.mark.parametrize("format_", ["md", "json", "table"])
def test_lsbench_list_imports_no_control_report_scipy_or_torch(format_: str) -> None:
    loaded = _loaded_after("import contextlib, io\nfrom lsbench.cli import main\n"
                           "with contextlib.redirect_stdout(io.StringIO()):\n"
                           f"    assert main(['list', '--format', '{format_}']) == 0")
    heavy = {m for m in loaded if m.split(".")[0] in {"scipy", "torch", "matplotlib", "pandas"}
             or m.startswith(("lsbench.control", "lsbench.report", "lsbench.tasks"))}
    assert not heavy, sorted(heavy)


def test_hidden_kernels_send_callers_to_the_numpy_path() -> None:
    from lsbench import jit
    from lsbench.control import pde

    before = pde.compiled_kernels()
    with jit.hidden("lsbench.control._compiled"):
        assert pde.compiled_kernels() is None
    assert pde.compiled_kernels() is before
