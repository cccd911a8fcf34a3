"""Smaller holes of plugin text: exceptions whose ``__str__`` raises or that carry
megabytes and control characters, metric declarations with control characters, masked
arrays, suite files with control characters or duplicate keys, a FIFO given as a file."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from lsbench.cli import main
from lsbench.components import MetricSpec
from lsbench.errors import InputError
from lsbench.grid import age_grid
from lsbench.operators import lotka_sharpe

ROOT = Path(__file__).resolve().parents[1]
LSBENCH = str(Path(sys.executable).with_name("lsbench"))

ATTACKS = textwrap.dedent('''
    from lsbench.approximator import Approximator
    from lsbench.hookspecs import hookimpl
    from lsbench.operators import lotka_sharpe
    from lsbench.storage.records import Metric
    from lsbench.tasks import MetricSpec, TaskBase, TaskOptions

    class Unprintable(Exception):
        def __str__(self):
            raise RuntimeError("no text")

    class Exact(Approximator):
        name = "sx-exact"
        def predict(self, k, mu, a):
            return lotka_sharpe(k, mu, a)

    class BadStr(Approximator):
        name = "sx-badstr"
        def predict(self, k, mu, a):
            raise Unprintable()

    class Huge(Approximator):
        name = "sx-huge"
        def predict(self, k, mu, a):
            raise ValueError("\\x1b[2J\\x1b]0;owned\\x07" + "x" * 10_000_000)

    class Masked(Approximator):
        name = "sx-masked"
        def predict(self, k, mu, a):
            import numpy as np
            z = lotka_sharpe(k, mu, a)
            z[0] = np.nan
            return np.ma.masked_invalid(z)

    class NoOptions(TaskOptions):
        pass

    class Curve(TaskBase[NoOptions]):
        """A task whose curve has two million points."""
        name = "sx-curve"
        version = "1"
        Options = NoOptions
        metrics = (MetricSpec("curve", "curve", primary=True),)

        def run(self, approximator, context, seed):
            points = tuple(float(i) for i in range(1_000_000))
            return [Metric(name="curve", value=0.0, series={"x": points, "y": points})]

    @hookimpl
    def register_approximators(register):
        register(Exact)
        register(BadStr)
        register(Huge)
        register(Masked)

    @hookimpl
    def register_tasks(register):
        register(Curve)
''')


def lsbench(*args: str, cwd: Path, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "LSBENCH_PLUGINS": "", "LSBENCH_DATA": str(cwd / "data"),
           "COLUMNS": "120"}
    return subprocess.run([LSBENCH, *args], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=timeout, check=False)


@pytest.fixture(scope="module")
def attacked(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """A folder with the attacking plugin and a suite of it, run in-process and published."""
    tmp = tmp_path_factory.mktemp("attacks")
    (tmp / "attacks.py").write_text(ATTACKS)
    (tmp / "suite.json").write_text(json.dumps({
        "name": "sx", "reference": "sx-exact",
        "dataset": {"n": 41, "splits": {"test": {"size": 8}}, "train_split": None,
                    "val_split": None},
        "approximators": [{"name": "sx-exact"}, {"name": "sx-badstr"}, {"name": "sx-huge"}],
        "tasks": [{"name": "accuracy"}], "seeds": [0]}))
    (tmp / "curve.json").write_text(json.dumps({
        "name": "sx-curve", "reference": "sx-exact",
        "dataset": {"n": 41, "splits": {"test": {"size": 8}}, "train_split": None,
                    "val_split": None},
        "approximators": [{"name": "sx-exact"}], "tasks": [{"name": "sx-curve"}],
        "seeds": [0]}))
    yield tmp


@pytest.mark.parametrize("name", ["sx-badstr", "sx-huge"])
def test_check_reports_a_hostile_exception_as_a_failed_check(attacked: Path, name: str
                                                             ) -> None:
    done = lsbench("check", name, "--plugin", "attacks.py", "--format", "md", cwd=attacked)
    assert done.returncode == 1, done.stderr[-2000:]
    assert "internal error" not in done.stderr, done.stderr[-2000:]
    assert "\x1b" not in done.stdout + done.stderr
    assert len(done.stdout) < 200_000, len(done.stdout)
    if name == "sx-badstr":
        assert "Unprintable" in done.stdout, done.stdout[-2000:]


def test_a_run_records_hostile_exceptions_and_its_boards_import_back(attacked: Path) -> None:
    done = lsbench("run", "--suite", "suite.json", "--plugin", "attacks.py", "--store",
                   "s.sqlite", "--in-process", "--no-progress", cwd=attacked)
    assert done.returncode == 1, done.stderr[-2000:]  # failed cells, not an internal error
    assert "\x1b" not in done.stdout + done.stderr and len(done.stdout) < 200_000
    assert lsbench("publish", "--store", "s.sqlite", "--out", "out",
                   cwd=attacked).returncode == 0
    board = attacked / "out" / "sx"
    for name in ("README.md", "index.html"):
        text = (board / name).read_text()
        assert "\x1b" not in text and len(text) < 1_000_000, (name, len(text))
    reasons = [r["reason"] for r in json.loads((board / "results.json").read_text())["records"]
               if r["status"] == "failed"]
    assert any("Unprintable: <unprintable" in r for r in reasons), reasons
    assert any(r.startswith("ValueError: \\x1b[2J") and len(r) <= 2000 for r in reasons)
    done = lsbench("import", str(board / "results.json"), "--store", "back.sqlite",
                   cwd=attacked)
    assert done.returncode == 0, done.stderr


def test_a_series_of_two_million_points_is_capped_where_it_is_recorded(attacked: Path
                                                                      ) -> None:
    done = lsbench("run", "--suite", "curve.json", "--plugin", "attacks.py", "--store",
                   "c.sqlite", "--in-process", "--no-progress", "--format", "json",
                   cwd=attacked)
    assert done.returncode == 1, done.stderr[-2000:]
    assert lsbench("export", "--suite", "curve.json", "--store", "c.sqlite", "--plugin",
                   "attacks.py", "--out", "curve-results.json", cwd=attacked).returncode == 0
    data = json.loads((attacked / "curve-results.json").read_text())
    [failure] = data["records"]
    assert failure["status"] == "failed" and "2000000 values" in failure["reason"], failure
    assert "100000" in failure["reason"]
    done = lsbench("import", "curve-results.json", "--store", "back.sqlite", "--plugin",
                   "attacks.py", cwd=attacked)
    assert done.returncode == 0, done.stderr


@pytest.mark.parametrize("text", [{"title": "a\x1b[31mred"}, {"help": "x\u202ey"},
                                  {"unit": "s\x07"}, {"headline_title": "\x1b]0;t\x07"}])
def test_a_metric_declaration_with_control_characters_is_refused(text: dict[str, str]
                                                                 ) -> None:
    [attribute] = text
    with pytest.raises(InputError, match=f"MetricSpec.{attribute} .* U\\+00|U\\+202E"):
        MetricSpec("m", **{"title": "t", **text})


def test_a_masked_prediction_fails_its_cell_by_name(attacked: Path) -> None:
    done = lsbench("check", "sx-masked", "--plugin", "attacks.py", "--format", "json",
                   cwd=attacked)
    assert done.returncode == 1, done.stderr[-2000:]
    errors = [r["error"] for r in json.loads(done.stdout) if not r["passed"]]
    assert errors and all("masked array" in e for e in errors), errors
    done = lsbench("run", "--suite", "suite.json", "--plugin", "attacks.py", "--store",
                   "m.sqlite", "--in-process", "--no-progress", "--approximator",
                   "sx-masked", cwd=attacked)
    assert done.returncode == 1, done.stderr[-2000:]
    assert lsbench("export", "--suite", "suite.json", "--store", "m.sqlite", "--plugin",
                   "attacks.py", "--out", "m.json", cwd=attacked).returncode == 0
    [reason] = [r["reason"] for r in json.loads((attacked / "m.json").read_text())["records"]
                if r["cell"]["approximator"] == "sx-masked"]
    assert "masked array" in reason and "ValidationError" not in reason, reason


@pytest.mark.parametrize("argument", ["k", "mu"])
def test_a_masked_profile_is_refused_by_name(argument: str) -> None:
    grid = age_grid(1.0, 41)
    profiles: dict[str, Any] = {"k": np.ones(41), "mu": np.full(41, 0.1)}
    values = profiles[argument].copy()
    values[2] = np.nan
    profiles[argument] = np.ma.masked_invalid(values)
    with pytest.raises(InputError, match=f"{argument} is a masked array"):
        lotka_sharpe(profiles["k"], profiles["mu"], grid.a)


def tiny_suite(**changes: Any) -> dict[str, Any]:
    data: dict[str, Any] = json.loads((ROOT / "docs" / "tutorial" / "tiny.json").read_text())
    data.update(changes)
    return data


@pytest.mark.parametrize("where", ["description", "option"])
def test_a_suite_with_control_characters_is_refused_by_its_validation(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], where: str) -> None:
    from lsbench.suites import load_suite

    data = tiny_suite(description="ok\nalso ok\tand \x1b[2J not")
    if where == "option":
        data = tiny_suite()
        data["approximators"][1]["options"] = {"degree": "cheb\u202eyshev"}
    path = tmp_path / "s.json"
    path.write_text(json.dumps(data))
    with pytest.raises(InputError, match=r"holds the control character U\+(001B|202E)"):
        load_suite(path)
    assert main(["run", "--suite", str(path), "--store", str(tmp_path / "s.sqlite"),
                 "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "control character" in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "s.sqlite").exists()


def test_newlines_and_tabs_stay_allowed_in_a_description(tmp_path: Path) -> None:
    from lsbench.suites import load_suite

    path = tmp_path / "s.json"
    path.write_text(json.dumps(tiny_suite(description="two\nlines\tand a tab")))
    assert load_suite(path).description == "two\nlines\tand a tab"


def test_duplicate_keys_in_a_suite_file_are_refused(tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    text = json.dumps(tiny_suite()).replace('"name": "tiny"', '"name": "tiny", "name": "other"')
    path = tmp_path / "dup.json"
    path.write_text(text)
    assert main(["suite", "show", str(path)]) == 2
    err = capsys.readouterr().err
    assert "'name' twice" in err and len(err.strip().splitlines()) == 1, err
    nested = json.dumps(tiny_suite()).replace('"size": 200}', '"size": 200, "size": 3}')
    path.write_text(nested)
    assert main(["suite", "show", str(path)]) == 2
    assert "'size' twice" in capsys.readouterr().err


@pytest.mark.parametrize("command", [["import", "{fifo}"], ["run", "--suite", "{fifo}"],
                                     ["solve", "{fifo}"],
                                     ["evaluate", "newton", "--data", "{fifo}"]])
def test_a_fifo_given_as_an_input_file_says_what_it_is(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], command: list[str]) -> None:
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    store = ["--store", str(tmp_path / "s.sqlite")] if command[0] in ("import", "run") else []
    assert main([part.format(fifo=fifo) for part in command] + store) == 2
    err = capsys.readouterr().err
    assert "FIFO" in err and "no such file" not in err, err
    assert len(err.strip().splitlines()) == 1, err


WANDER = textwrap.dedent('''
    import os
    from lsbench.approximator import Approximator
    from lsbench.hookspecs import hookimpl
    from lsbench.operators import lotka_sharpe

    class Wander(Approximator):
        name = "sx-wander"
        def predict(self, k, mu, a):
            os.chdir("/")
            return lotka_sharpe(k, mu, a)

    @hookimpl
    def register_approximators(register):
        register(Wander)
''')


def test_an_in_process_plugin_that_changes_directory_leaves_the_paths_given(
        tmp_path: Path) -> None:
    (tmp_path / "wander.py").write_text(WANDER)
    (tmp_path / "suite.json").write_text(json.dumps({
        "name": "sxw", "reference": "sx-wander",
        "dataset": {"n": 41, "splits": {"test": {"size": 8}}, "train_split": None,
                    "val_split": None},
        "approximators": [{"name": "sx-wander"}],
        "tasks": [{"name": "accuracy"}], "seeds": [0]}))
    done = lsbench("run", "--suite", "suite.json", "--plugin", "wander.py", "--store",
                   "s.sqlite", "--in-process", "--no-progress", cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "sx-wander" in done.stdout
    assert (tmp_path / "s.sqlite").exists() and not Path("/s.sqlite").exists()
    help_text = lsbench("run", "--help", cwd=tmp_path).stdout
    assert "not isolated" in " ".join(help_text.split())
