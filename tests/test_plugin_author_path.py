"""A plugin author's path: the docs' examples, sweeps, names, exit codes, the scaffold."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from lsbench.cli import main
from lsbench.plugins import clear_registry_cache
from lsbench.render import md_escape
from lsbench.storage.store import Store
from lsbench.suites import Suite, load_suite
from lsbench.suites.reference import BEGIN, END, suite_reference

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs" / "plugins.md"
SUITES_DOC = ROOT / "docs" / "suites.md"
EXAMPLES = dict(re.findall(r"<!-- example: (\S+) -->\n```python\n(.*?)```",
                           DOCS.read_text(), re.S))


def tiny_suite(approximators: list[dict[str, Any]], tasks: list[dict[str, Any]] | None = None,
               **extra: Any) -> dict[str, Any]:
    return {"name": "tiny", "dataset": {"n": 101, "splits": {
        "train": {"size": 64}, "val": {"size": 32}, "test": {"size": 48}}},
        "approximators": [{"name": "newton"}, *approximators],
        "tasks": tasks or [{"name": "accuracy", "splits": ["test"]}], **extra}


@pytest.fixture(autouse=True)
def _isolated(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Any:
    monkeypatch.setenv("LSBENCH_DATA", str(tmp_path / "data"))
    monkeypatch.setenv("LSBENCH_PLUGINS", "newton,chebyshev")
    clear_registry_cache()
    yield
    clear_registry_cache()


def _run_tiny(tmp_path: Path, suite: dict[str, Any], *argv: str) -> tuple[int, Path]:
    path = tmp_path / "tiny.json"
    path.write_text(json.dumps(suite))
    store = tmp_path / "results.sqlite"
    code = main(["run", "--suite", str(path), "--store", str(store), "--in-process",
                 "--quiet", *argv])
    return code, store


# Each example of docs/plugins.md has one test that runs it: these three here, and the
# Torch approximators section's, which needs torch and neuralop, in the learned tests.
RUN_HERE = {"one_newton_step.py", "laplace_ridge.py", "mean_bias_task.py"}
RUN_ELSEWHERE = {"my_fno.py": ROOT / "tests" / "learned" / "test_torch_docs.py"}


def test_the_docs_examples_are_the_ones_this_test_runs() -> None:
    assert set(EXAMPLES) == RUN_HERE | set(RUN_ELSEWHERE)
    assert not RUN_HERE & set(RUN_ELSEWHERE)
    for example, owner in RUN_ELSEWHERE.items():
        assert f'examples["{example}"]' in owner.read_text(encoding="utf-8"), owner


@pytest.mark.parametrize("example", ["one_newton_step.py", "laplace_ridge.py"])
def test_docs_approximator_runs_through_check_fit_run_and_publish(
        example: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / example
    path.write_text(EXAMPLES[example])
    name = re.search(r'name = "([^"]+)"', EXAMPLES[example]).group(1)  # type: ignore[union-attr]
    plugin = ["--plugin", str(path)]
    assert main(["check", name, *plugin]) == 0, capsys.readouterr().out
    capsys.readouterr()
    learned = 'kind = "learned"' in EXAMPLES[example]
    if learned:
        assert main(["fit", name, *plugin, "--budget", "test", "--out",
                     str(tmp_path / "ckpt"), "--json"]) == 0
        summary = json.loads(capsys.readouterr().out)
        assert Path(summary["checkpoint"]) == tmp_path / "ckpt" / name / "seed-0"
        # A linear model of ln F at four points: a few 1e-2, far below ζ's spread of 2.
        assert summary["test_mae"] < 0.1
    code, store = _run_tiny(tmp_path, tiny_suite([{"name": name}]), *plugin)
    assert code == 0, capsys.readouterr().err
    with Store(store) as s:
        rows = {r.cell.approximator for r in s.records()}
    assert rows == {"newton", name}
    assert main(["publish", "--store", str(store), "--out", str(tmp_path / "board")]) == 0
    board = (tmp_path / "board" / "tiny" / "README.md").read_text()
    assert name in board and "newton (reference)" in board


def test_docs_task_example_runs_in_a_suite(tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "mean_bias_task.py"
    path.write_text(EXAMPLES["mean_bias_task.py"])
    assert main(["check", "--task", "mean-bias", "--plugin", str(path)]) == 0
    capsys.readouterr()
    suite = tiny_suite([{"name": "chebyshev", "options": {"degree": 8}}],
                       tasks=[{"name": "mean-bias", "splits": ["test"]}])
    code, store = _run_tiny(tmp_path, suite, "--plugin", str(path))
    assert code == 0, capsys.readouterr().err
    with Store(store) as s:
        values = {r.cell.approximator: r.metric.value for r in s.records()}
    assert abs(values["newton"]) < 1e-12 < abs(values["chebyshev"])


def test_a_fit_that_raises_is_one_line_naming_plugin_and_method_exit_3(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    source = EXAMPLES["laplace_ridge.py"].replace(
        "        x = features(train.k, train.mu, train.a)\n",
        "        x = features(train.k, train.mu, train.a) + 'oops'\n")
    path = tmp_path / "broken.py"
    path.write_text(source)
    argv = ["fit", "laplace-ridge", "--plugin", str(path), "--out", str(tmp_path / "c")]
    assert main(argv) == 3
    err = capsys.readouterr().err
    assert err.startswith("lsbench fit: error: laplace-ridge.fit raised ")
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert main(["--traceback", *argv]) == 3
    assert "Traceback (most recent call last)" in capsys.readouterr().err
    assert main([*argv, "--traceback"]) == 3
    assert "Traceback (most recent call last)" in capsys.readouterr().err


def test_bad_input_stays_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["fit", "chebyshev", "--out", "x"]) == 2
    assert "numeric approximator" in capsys.readouterr().err


def test_a_grid_sweep_gives_one_labelled_board_row_per_configuration(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    suite = tiny_suite([{"name": "chebyshev", "grid": {"degree": [6, 24]}},
                        {"name": "chebyshev", "label": "cheb-12", "options": {"degree": 12}}])
    assert [c.label for c in Suite.model_validate(suite).configurations()] == [
        "newton", "chebyshev[degree=6]", "chebyshev[degree=24]", "cheb-12"]
    code, store = _run_tiny(tmp_path, suite, "--option", "cheb-12.degree=10")
    assert code == 0, capsys.readouterr().err
    with Store(store) as s:
        records = s.records()
    options = {r.cell.row_name: r.provenance.options["degree"] for r in records
               if r.cell.approximator == "chebyshev"}
    # An --option override is another configuration: its label says what it changed.
    assert options == {"chebyshev[degree=6]": 6, "chebyshev[degree=24]": 24,
                       "cheb-12[degree=10]": 10}
    errors = {r.cell.row_name: r.metric.value for r in records
              if r.metric.column == "test/max_abs"}
    assert errors["chebyshev[degree=24]"] < errors["chebyshev[degree=6]"]
    assert main(["publish", "--store", str(store), "--out", str(tmp_path / "board")]) == 0
    assert (tmp_path / "board" / "tiny" / "sweeps.png").stat().st_size > 0
    board = (tmp_path / "board" / "tiny" / "README.md").read_text()
    # A label naming the approximator is the row's name; another is shown beside it.
    for name in ("chebyshev[degree=6]", "chebyshev[degree=24]",
                 "chebyshev (cheb-12[degree=10])"):
        assert f"| {md_escape(name)} |" in board


def test_duplicate_labels_and_identical_configurations_are_refused(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(Exception, match="listed twice"):
        Suite.model_validate(tiny_suite([{"name": "chebyshev"}, {"name": "chebyshev"}]))
    same = tiny_suite([{"name": "chebyshev"}, {"name": "chebyshev", "grid": {"degree": [24]}}])
    assert _run_tiny(tmp_path, same)[0] == 2
    assert "'chebyshev' and 'chebyshev[degree=24]' have the same options" in (
        capsys.readouterr().err)


def test_a_file_plugin_named_newton_is_a_conflict_not_a_replacement(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "my_newton.py"
    path.write_text(EXAMPLES["one_newton_step.py"].replace('"one-newton-step"', '"newton"'))
    assert main(["list", "--json", "--plugin", str(path)]) == 0
    rows = [r for r in json.loads(capsys.readouterr().out) if r["name"] == "newton"]
    assert sorted(r["status"] for r in rows) == ["conflict", "conflict"]
    assert main(["check", "chebyshev", "--plugin", str(path)]) == 0  # unrelated: unaffected
    capsys.readouterr()
    code, _ = _run_tiny(tmp_path, tiny_suite([{"name": "chebyshev"}]), "--plugin", str(path))
    err = capsys.readouterr().err
    assert code == 3 and "'newton' is registered twice" in err and str(path) in err


def test_lsbench_plugins_misspelled_or_filtering_the_reference(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setenv("LSBENCH_PLUGINS", "chebyshv")
    assert main(["list"]) == 2
    assert "LSBENCH_PLUGINS names 'chebyshv'" in capsys.readouterr().err
    monkeypatch.setenv("LSBENCH_PLUGINS", "chebyshev")
    clear_registry_cache()
    code, _ = _run_tiny(tmp_path, tiny_suite([{"name": "chebyshev"}]))
    assert code == 2
    assert "add 'newton' to LSBENCH_PLUGINS" in capsys.readouterr().err
    assert main(["run", "--suite", "quick", "--approximator", "nope", "--store",
                 str(tmp_path / "s.sqlite")]) == 2


def test_docs_suites_md_is_generated_from_the_schema() -> None:
    text = SUITES_DOC.read_text()
    block = text[text.index(BEGIN):text.index(END) + len(END)] + "\n"
    assert block == suite_reference(), "run: lsbench suite schema, and paste into suites.md"
    for field in Suite.model_fields:
        assert f"| `{field}` |" in block


def test_suite_show_and_list_options(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["suite", "show", "quick"]) == 0
    assert json.loads(capsys.readouterr().out) == json.loads(
        (ROOT / "lsbench" / "suites" / "quick.json").read_text())
    assert main(["list", "--options", "chebyshev", "--json"]) == 0
    rows = {r["name"]: r for r in json.loads(capsys.readouterr().out)}
    assert rows["degree"]["type"] == "int" and rows["degree"]["default"] == 24
    assert rows["degree"]["description"]
    assert load_suite("quick").approximator("newton").label == "newton"


def _pip_target(source: Path, target: Path) -> None:
    env = {k: v for k, v in os.environ.items() if k != "LSBENCH_PLUGINS"}
    subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps",
                    "--no-build-isolation", "--no-index", "--quiet", "--target", str(target),
                    str(source)], check=True, env={**env, "PIP_DISABLE_PIP_VERSION_CHECK": "1"},
                   timeout=300)


@pytest.mark.slow  # a whole subprocess run: `make test-slow`, in CI
@pytest.mark.parametrize("kind", ["numeric", "learned"])
def test_scaffold_installs_passes_its_tests_check_and_a_tiny_suite(
        kind: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    name = f"my-{kind}"
    source = tmp_path / "src"
    assert main(["new", "approximator", name, "--kind", kind, "--dir", str(source)]) == 0
    assert main(["new", "approximator", name, "--dir", str(source)]) == 2  # not empty
    capsys.readouterr()
    target = tmp_path / "site"
    _pip_target(source, target)
    env = {k: v for k, v in os.environ.items() if k != "LSBENCH_PLUGINS"}
    env |= {"PYTHONPATH": str(target), "LSBENCH_PLUGINS": f"lsbench-{name},newton"}
    tests = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                            str(source / "tests")], capture_output=True, text=True, env=env,
                           cwd=tmp_path, timeout=300)
    assert tests.returncode == 0 and " passed" in tests.stdout, tests.stdout + tests.stderr
    shutil.rmtree(source)  # from here on only the installed copy exists
    check = subprocess.run([sys.executable, "-m", "lsbench.cli", "check", name],
                           capture_output=True, text=True, env=env, timeout=300)
    assert check.returncode == 0, check.stdout + check.stderr
    suite = tmp_path / "tiny.json"
    suite.write_text(json.dumps(tiny_suite([{"name": name}])))
    run = subprocess.run([sys.executable, "-m", "lsbench.cli", "run", "--suite", str(suite),
                          "--store", str(tmp_path / "r.sqlite"), "--quiet"],
                         capture_output=True, text=True, env=env, timeout=300)
    assert run.returncode == 0, run.stdout + run.stderr
    with Store(tmp_path / "r.sqlite") as s:
        names = {r.cell.approximator for r in s.records() if r.status == "ok"}
    assert names == {"newton", name}
