"""``lsbench new approximator NAME --kind torch``: a minimal torch plugin that passes
``lsbench check`` as written; every scaffold says what it wrote and what to run next."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from lsbench.cli import main
from lsbench.plugins import clear_registry_cache


@pytest.mark.parametrize("kind", ["numeric", "learned", "torch"])
def test_new_says_what_it_wrote_and_the_next_command(
        kind: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    target = tmp_path / "plugin"
    assert main(["new", "approximator", "my-model", "--kind", kind, "--dir", str(target)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0] == f"wrote the {kind} approximator plugin 'my-model' to {target}/:"
    listed = {line.strip() for line in out[1:-1]}
    assert listed == {"pyproject.toml", "README.md", "lsbench_my_model/__init__.py",
                      "tests/test_lsbench_my_model.py"}
    assert all((target / name).is_file() for name in listed)
    assert out[-1] == f"next: pip install -e {target} && lsbench check my-model"


def test_the_torch_scaffold_passes_lsbench_check_as_generated(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("torch", reason="the learned extra (torch) is not installed")
    target = tmp_path / "plugin"
    assert main(["new", "approximator", "my-net", "--kind", "torch", "--dir", str(target)]) == 0
    module = target / "lsbench_my_net" / "__init__.py"
    text = module.read_text()
    assert "class MyNet(TorchApproximator)" in text and "__CLASS__" not in text
    assert '"lsbench[learned]"' in (target / "pyproject.toml").read_text()
    capsys.readouterr()
    clear_registry_cache()
    try:
        code = main(["check", "my-net", "--plugin", str(module)])
    finally:
        clear_registry_cache()
    out = capsys.readouterr().out
    assert code == 0, out
    assert "FAIL" not in out
    lint = subprocess.run([sys.executable, "-m", "ruff", "check", "--isolated",
                           "--line-length", "100", str(module)], capture_output=True, text=True)
    assert lint.returncode == 0, lint.stdout
