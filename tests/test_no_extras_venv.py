"""A numeric plugin author's install: ``pip install lsbench`` with no extra, in a fresh venv.

Builds the working tree as a wheel into a new virtual environment (no torch, distributed
or matplotlib), with the example plugin (plugins/example) as a distribution and a small
numeric plugin file, then runs ``lsbench list``, ``lsbench check`` and a tiny numeric
suite there. Slow (the install): ``pytest -m slow tests/test_no_extras_venv.py``.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from lsbench.cli.new import module_source

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("torch", "matplotlib", "distributed", "dask")
INSTALL_TIMEOUT_S = 900
COMMAND_TIMEOUT_S = 300

# A numeric approximator as a plugin author starts one (numpy and lsbench only):
# `lsbench new approximator --kind numeric`'s module.
PLUGIN = module_source("numeric", {"name": "three-newton-steps", "cls": "ThreeSteps"})

SUITE = {
    "name": "numeric-tiny",
    "reference": "newton",
    "dataset": {"seed": 0, "n": 101, "splits": {
        "train": {"size": 64}, "val": {"size": 16}, "test": {"size": 48}}},
    "approximators": [{"name": "newton"}, {"name": "bisection", "max_cases": 16},
                      {"name": "euler-lotka"}, {"name": "example-ridge"},
                      {"name": "three-newton-steps"}],
    "tasks": [{"name": "accuracy", "splits": ["test"]},
              {"name": "cost", "splits": ["test"], "options": {
                  "repeats": 2, "warmup": 1, "throughput_batch": 50,
                  "throughput_repeats": 1}}],
    "seeds": [0],
}

_BUILD_LEFTOVERS = shutil.ignore_patterns("__pycache__", "build", "*.egg-info", "example")


class Venv:
    """A virtual environment holding lsbench without extras, and the run's files."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self.python = root / "venv" / "bin" / "python"
        self.lsbench = root / "venv" / "bin" / "lsbench"
        self.plugin = root / "three_steps.py"
        self.env = {k: v for k, v in os.environ.items()
                    if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV", "LSBENCH_PLUGINS",
                                 "LSBENCH_DEBUG")}
        self.env |= {"LSBENCH_DATA": str(root / "data"),
                     "LSBENCH_STORE": str(root / "results.sqlite")}

    def run(self, *argv: str | Path) -> subprocess.CompletedProcess[str]:
        """A command of the venv, run outside the source tree (so nothing imports from it)."""
        return subprocess.run([str(a) for a in argv], capture_output=True, text=True,
                              cwd=self.root, env=self.env, timeout=COMMAND_TIMEOUT_S)


def _sources(root: Path) -> tuple[Path, Path]:
    """The working tree's distribution and the example plugin, copied clean."""
    source = root / "lsbench-source"
    source.mkdir()
    shutil.copy2(ROOT / "pyproject.toml", source)
    shutil.copy2(ROOT / "README.md", source)
    for folder in ("lsbench", "plugins"):
        shutil.copytree(ROOT / folder, source / folder, ignore=_BUILD_LEFTOVERS)
    example = root / "lsbench-example"
    shutil.copytree(ROOT / "plugins" / "example", example,
                    ignore=shutil.ignore_patterns("__pycache__", "build", "*.egg-info"))
    return source, example


@pytest.fixture(scope="module")
def venv(tmp_path_factory: pytest.TempPathFactory) -> Venv:
    env = Venv(tmp_path_factory.mktemp("no-extras"))
    source, example = _sources(env.root)
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(env.root / "venv")],
                   check=True, timeout=COMMAND_TIMEOUT_S)
    # This environment's pip installs into the new one (--python): no pip bootstrap there.
    done = subprocess.run(
        [sys.executable, "-m", "pip", "--python", str(env.python), "install", "--quiet",
         str(source), str(example)],
        capture_output=True, text=True, cwd=env.root, env=env.env, timeout=INSTALL_TIMEOUT_S)
    assert done.returncode == 0, done.stderr[-4000:]
    env.plugin.write_text(PLUGIN)
    return env


def test_the_venv_holds_lsbench_without_its_extras(venv: Venv) -> None:
    probe = (
        "import importlib.util, json, lsbench\n"
        f"print(json.dumps({{'lsbench': lsbench.__file__, 'found': "
        f"[m for m in {HEAVY!r} if importlib.util.find_spec(m) is not None]}}))")
    done = venv.run(venv.python, "-c", probe)
    assert done.returncode == 0, done.stderr
    found = json.loads(done.stdout)
    assert Path(found["lsbench"]).is_relative_to(venv.root / "venv"), found
    assert found["found"] == [], f"heavy packages installed without an extra: {found}"


def test_list_shows_the_plugins(venv: Venv) -> None:
    done = venv.run(venv.lsbench, "list", "--plugin", venv.plugin, "--format", "json")
    assert done.returncode == 0, done.stderr
    rows = {row["name"]: row for row in json.loads(done.stdout)}
    for name in ("newton", "bisection", "example-ridge", "three-newton-steps"):
        assert rows[name]["status"] == "ok", rows[name]


@pytest.mark.parametrize("name", ["example-ridge", "three-newton-steps", "bisection"])
def test_check_passes_without_extras(venv: Venv, name: str) -> None:
    done = venv.run(venv.lsbench, "check", name, "--plugin", venv.plugin, "--format", "json")
    assert done.returncode == 0, done.stdout + done.stderr


def test_a_tiny_numeric_suite_runs_without_extras(venv: Venv) -> None:
    suite = venv.root / "numeric-tiny.json"
    suite.write_text(json.dumps(SUITE))
    done = venv.run(venv.lsbench, "run", "--suite", suite, "--plugin", venv.plugin,
                    "--workers", "2", "--quiet", "--format", "md")
    assert done.returncode == 0, done.stdout + done.stderr
    assert "10 ran, 0 already stored, 0 failed" in done.stdout, done.stdout
    for name in ("example-ridge", "three-newton-steps", "euler-lotka", "bisection"):
        assert f"| {name} |" in done.stdout, done.stdout


def test_a_learned_fit_there_names_the_extra(venv: Venv) -> None:
    done = venv.run(venv.lsbench, "fit", "fno", "--budget", "test",
                    "--out", venv.root / "checkpoints")
    assert done.returncode == 2
    assert done.stderr.splitlines() == [
        "lsbench fit: error: fno.fit needs torch: pip install 'lsbench[learned]'"]
