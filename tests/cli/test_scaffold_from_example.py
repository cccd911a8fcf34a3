"""``lsbench new approximator --kind learned`` writes the example plugin's approximator.

The scaffold's module is ``plugins/example/lsbench_example/ridge.py`` under the new
names: the template shipped inside lsbench is that file, byte for byte, and a wheel of
lsbench (no editable install, no repository) carries it and writes the scaffold.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

from lsbench.cli import main
from lsbench.cli.new import LEARNED_TEMPLATE, learned_module, rename_example

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "plugins" / "example" / "lsbench_example" / "ridge.py"
TEMPLATE = ROOT / "lsbench" / "cli" / LEARNED_TEMPLATE


def test_the_shipped_template_is_the_example_module() -> None:
    assert TEMPLATE.read_bytes() == EXAMPLE.read_bytes(), (
        f"copy {EXAMPLE.relative_to(ROOT)} to {TEMPLATE.relative_to(ROOT)}")


def test_the_learned_scaffold_is_the_example_module_modulo_the_names(
        tmp_path: Path) -> None:
    assert main(["new", "approximator", "my-learned", "--kind", "learned", "--dir",
                 str(tmp_path)]) == 0
    written = (tmp_path / "lsbench_my_learned" / "__init__.py").read_text(encoding="utf-8")
    example = EXAMPLE.read_text(encoding="utf-8")
    assert written == rename_example(example, "my-learned", "MyLearned")
    assert not re.search("example", written, re.I)  # every name was replaced
    # Renamed back, the scaffold is the example: the two differ by the names alone.
    back = {"my-learned": "example-ridge", "MyLearned": "ExampleRidge",
            "my_learned": "example_ridge"}
    assert re.sub("|".join(back), lambda m: back[m.group()], written) == example
    for line in ('name = "my-learned"', 'state_file = "my_learned.json"',
                 "class MyLearned(DictStateMixin, Approximator):",
                 "class MyLearnedOptions(ApproximatorOptions):"):
        assert line in written


def test_renaming_is_one_pass() -> None:
    # A new name that contains the example's is not renamed twice.
    text = "ExampleRidge example-ridge example_ridge"
    assert rename_example(text, "example-ridge-2", "ExampleRidge2") == (
        "ExampleRidge2 example-ridge-2 example_ridge_2")
    assert learned_module("example-ridge", "ExampleRidge") == EXAMPLE.read_text("utf-8")


def test_an_installed_wheel_of_lsbench_writes_the_learned_scaffold(tmp_path: Path) -> None:
    source = tmp_path / "src"
    skip = shutil.ignore_patterns("__pycache__", "build", "*.egg-info", "example")
    for part in ("lsbench", "plugins"):
        shutil.copytree(ROOT / part, source / part, ignore=skip)
    for part in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / part, source / part)
    env = {**os.environ, "PIP_DISABLE_PIP_VERSION_CHECK": "1"}
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
                    "--no-index", "--quiet", "-w", str(tmp_path / "wheel"), str(source)],
                   check=True, env=env, timeout=300, capture_output=True)
    (wheel,) = (tmp_path / "wheel").glob("lsbench-*.whl")
    site = tmp_path / "site"
    with zipfile.ZipFile(wheel) as archive:
        assert f"lsbench/cli/{LEARNED_TEMPLATE}" in archive.namelist()
        archive.extractall(site)
    out = tmp_path / "scaffold"
    env |= {"PYTHONPATH": str(site)}
    code = ("import lsbench, sys; from lsbench.cli import main; print(lsbench.__file__); "
            f"sys.exit(main(['new', 'approximator', 'my-learned', '--kind', 'learned', "
            f"'--dir', {str(out)!r}]))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env=env, cwd=tmp_path, timeout=120)
    assert done.returncode == 0, done.stdout + done.stderr
    assert Path(done.stdout.splitlines()[0]).is_relative_to(site)  # the wheel's copy ran
    written = (out / "lsbench_my_learned" / "__init__.py").read_text(encoding="utf-8")
    assert written == rename_example(EXAMPLE.read_text(encoding="utf-8"), "my-learned",
                                     "MyLearned")

