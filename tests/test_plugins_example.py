"""The example plugin, installed for real, and the plugin written out in docs/plugins.md."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from lsbench.cli import main
from lsbench.plugins import clear_registry_cache, get_approximator, get_registry
from lsbench.testing import applicable_checks, tiny_labelled_set

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE_DIR = ROOT / "plugins" / "example"
DOCS = ROOT / "docs" / "plugins.md"


def _environment(**extra: str) -> dict[str, str]:
    env = {key: value for key, value in os.environ.items() if key != "LSBENCH_PLUGINS"}
    env["PIP_DISABLE_PIP_VERSION_CHECK"] = "1"
    env.update(extra)
    return env


def _lsbench(*args: str, env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "lsbench.cli", *args], capture_output=True,
                          text=True, env=env, timeout=120)


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The example distribution pip-installed into a fresh target (no network)."""
    base = tmp_path_factory.mktemp("example")
    source = base / "source"
    shutil.copytree(EXAMPLE_DIR, source,
                    ignore=shutil.ignore_patterns("build", "*.egg-info", "__pycache__"))
    target = base / "site"
    subprocess.run(
        [sys.executable, "-m", "pip", "install", "--no-deps", "--no-build-isolation",
         "--no-index", "--quiet", "--target", str(target), str(source)],
        check=True, env=_environment(), timeout=300,
    )
    return target


def test_installed_example_is_listed_with_its_distribution(installed: Path) -> None:
    env = _environment(PYTHONPATH=str(installed),
                       LSBENCH_PLUGINS="lsbench-example,newton,chebyshev")
    result = _lsbench("list", "--json", env=env)
    assert result.returncode == 0, result.stderr
    rows = {row["name"]: row for row in json.loads(result.stdout)}
    row = rows["example-ridge"]
    assert row["kind"] == "learned" and row["tags"] == ["resolution-independent"]
    assert (row["provider"], row["distribution"]) == ("example", "lsbench-example")
    assert set(rows) == {"example-ridge", "newton", "chebyshev"}  # built-ins load beside it


def test_installed_example_is_used_in_an_evaluation(
    installed: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    # In this process: entry points are found on sys.path at the time of the call.
    monkeypatch.syspath_prepend(str(installed))
    monkeypatch.setenv("LSBENCH_PLUGINS", "lsbench-example")
    clear_registry_cache()
    train, test = tiny_labelled_set(64, seed=1), tiny_labelled_set(40, seed=2)
    try:
        model = get_approximator("example-ridge").fit(train)
        assert type(model).__module__ == "lsbench_example.ridge"
        assert Path(sys.modules["lsbench_example"].__file__ or "").is_relative_to(installed)
        model.save(tmp_path / "ckpt")
        np.savez(tmp_path / "test.npz", a=test.a, k=test.k, mu=test.mu)
        code = main(["evaluate", "example-ridge", "--data", str(tmp_path / "test.npz"),
                     "--checkpoint", str(tmp_path / "ckpt"), "--json"])
    finally:
        clear_registry_cache()
    assert code == 0
    scores = json.loads(capsys.readouterr().out)
    assert scores["count"] == 40
    expected = np.abs(model.predict(test.k, test.mu, test.a) - test.zeta)
    assert scores["mae"] == pytest.approx(expected.mean(), rel=1e-12)
    # Second-order Euler–Lotka alone errs by about 2e-2 on these families.
    assert scores["mae"] < 2e-2


def _docs_examples() -> dict[str, str]:
    text = DOCS.read_text()
    return dict(re.findall(r"<!-- example: (\S+) -->\n```python\n(.*?)```", text, re.S))


def test_docs_plugin_example_runs(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                  monkeypatch: pytest.MonkeyPatch) -> None:
    examples = _docs_examples()
    assert {"one_newton_step.py"} <= set(examples)
    path = tmp_path / "one_newton_step.py"
    path.write_text(examples["one_newton_step.py"])
    monkeypatch.setenv("LSBENCH_PLUGINS", "")
    assert main(["list", "--json", "--plugin", str(path)]) == 0
    (row,) = json.loads(capsys.readouterr().out)
    assert (row["name"], row["path"]) == ("one-newton-step", str(path))
    assert main(["check", "one-newton-step", "--plugin", str(path), "--format", "json"]) == 0
    results = json.loads(capsys.readouterr().out)
    # Every check that applies to a numeric approximator with its tags ran, and passed.
    expected = [c.name for c in applicable_checks(get_registry([path]).get("one-newton-step"))]
    assert [(r["check"], r["passed"]) for r in results] == [(n, True) for n in expected]
    assert len(expected) > 10
    assert main(["check", "one-newton-step", "--plugin", str(path)]) == 0
    assert f"{len(expected)} of {len(expected)} checks passed" in capsys.readouterr().out
    test = tiny_labelled_set(20, seed=3)
    np.savez(tmp_path / "cases.npz", a=test.a, k=test.k, mu=test.mu, zeta=test.zeta)
    assert main(["evaluate", "one-newton-step", "--plugin", str(path), "--data",
                 str(tmp_path / "cases.npz"), "--option", "steps=4", "--json"]) == 0
    # Four Newton steps from the Euler–Lotka start reach the root to rounding.
    assert json.loads(capsys.readouterr().out)["max_abs"] < 1e-10


@pytest.mark.slow  # a whole subprocess run: `make test-slow`, in CI
def test_installed_example_task_and_scenario_run(installed: Path, tmp_path: Path) -> None:
    env = _environment(PYTHONPATH=str(installed), LSBENCH_PLUGINS="lsbench-example,newton",
                       LSBENCH_DATA=str(tmp_path / "data"))
    listed = _lsbench("list", "--tasks", "--json", env=env)
    rows = {row["name"]: row for row in json.loads(listed.stdout)}
    assert "distribution lsbench-example" in rows["sign-bias"]["provider"]
    assert _lsbench("check", "--task", "sign-bias", env=env).returncode == 0
    simulated = _lsbench("simulate", "--ic", "doubled-predator", "--horizon", "2", "--json",
                         env=env)
    assert simulated.returncode == 0, simulated.stderr
    suite = {"name": "example", "dataset": {"n": 101, "splits": {
        "train": {"size": 48}, "val": {"size": 16}, "test": {"size": 32}}},
        "approximators": [{"name": "newton"}, {"name": "example-ridge"}],
        "tasks": [{"name": "sign-bias", "splits": ["test"]}]}
    (tmp_path / "suite.json").write_text(json.dumps(suite))
    store = tmp_path / "r.sqlite"
    ran = _lsbench("run", "--suite", str(tmp_path / "suite.json"), "--store", str(store),
                   "--no-progress", env=env)
    assert ran.returncode == 0, ran.stdout + ran.stderr
    from lsbench.storage.store import Store

    with Store(store) as s:
        values = {(r.cell.approximator, r.metric.name): r.metric.value for r in s.records()}
    assert values[("newton", "overestimate_fraction")] == 0.0
    assert 0.0 < values[("example-ridge", "overestimate_fraction")] < 1.0
