"""Plugin-supplied strings render inert in the Markdown of ``lsbench publish``."""

from __future__ import annotations

import json
import re
import textwrap
from pathlib import Path

import numpy as np
import pytest
from numpy.typing import ArrayLike, NDArray

from lsbench.approximator import Approximator
from lsbench.cli import main
from lsbench.errors import InputError
from lsbench.execution.plan import expand
from lsbench.execution.runner import run_suite
from lsbench.operators import lotka_sharpe
from lsbench.plugins import get_registry, load_registry
from lsbench.storage.store import Store
from lsbench.suites import Suite

SCRIPT = "<script>alert(1)</script>"
N = 41


class Exact(Approximator):
    name = "exact"

    def predict(self, k: ArrayLike, mu: ArrayLike, a: ArrayLike) -> NDArray[np.float64]:
        return lotka_sharpe(k, mu, a)


class Script(Exact):
    name = SCRIPT
    version = '<img src=x onerror="alert(2)">'


class Pipe(Approximator):
    name = "pipe|name"
    version = "1|2"

    def predict(self, k: ArrayLike, mu: ArrayLike, a: ArrayLike) -> NDArray[np.float64]:
        raise ValueError("bad | <b>reason</b>\n| injected | row |")


def test_the_registry_refuses_such_names(tmp_path: Path) -> None:
    plugin = tmp_path / "hostile.py"
    plugin.write_text(textwrap.dedent(f'''
        from lsbench.approximator import Approximator
        from lsbench.hookspecs import hookimpl

        class Script(Approximator):
            name = {SCRIPT!r}
            def predict(self, k, mu, a):
                return None

        @hookimpl
        def register_approximators(register):
            register(Script)
    '''))
    registry = load_registry(plugin_paths=[plugin], entry_points=False, warn=False)
    assert SCRIPT not in registry and len(registry) == 0
    with pytest.raises(InputError, match="names are lower-case letters, digits"):
        registry.get(SCRIPT)


def unescaped_pipes(line: str) -> int:
    return len(re.findall(r"(?<!\\)\|", line))


def tables(text: str) -> list[list[str]]:
    """The Markdown tables of ``text``: runs of lines that start with a pipe."""
    out: list[list[str]] = []
    run: list[str] = []
    for line in [*text.splitlines(), ""]:
        if line.startswith("|"):
            run.append(line)
        elif run:
            out.append(run)
            run = []
    return out


def test_hostile_names_versions_and_reasons_render_inert(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # Classes given to the runner directly skip the registry's name rules, as do
    # results imported from elsewhere: the renderer must not rely on them.
    monkeypatch.setenv("LSBENCH_DATA", str(tmp_path / "data"))
    suite = Suite.model_validate({
        "name": "esc", "reference": "exact",
        "dataset": {"n": N, "splits": {"test": {"size": 8}}, "train_split": None,
                    "val_split": None},
        "approximators": [{"name": "exact"}, {"name": SCRIPT}, {"name": "pipe|name"}],
        "tasks": [{"name": "accuracy"}], "seeds": [0],
    })
    cells = expand(suite, approximators=[Exact, Script, Pipe], cache=False, registry=get_registry())
    store = tmp_path / "r.sqlite"
    with Store(store) as s:
        summary = run_suite(cells, s)
    assert (summary.ran, summary.failed) == (3, 1)
    out = tmp_path / "out"
    assert main(["publish", "--store", str(store), "--out", str(out)]) == 0
    text = (out / "esc" / "README.md").read_text()

    for raw in ("<script", "<img", "<b>", "</"):
        assert raw not in text, raw
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in text
    assert "pipe\\|name" in text and "1\\|2" in text
    assert "bad \\| &lt;b&gt;reason&lt;/b&gt; \\| injected \\| row \\|" in text
    found = tables(text)
    assert len(found) >= 2  # the headline and the accuracy table
    for table in found:
        # Every row has the header's cells: no plugin string split or added a cell.
        assert len({unescaped_pipes(line) for line in table}) == 1, table
    assert not any(line.startswith("| injected") for line in text.splitlines())
    # The raw strings survive, unescaped, in the data files.
    results = json.loads((out / "esc" / "results.json").read_text())
    assert {r["cell"]["approximator"] for r in results["records"]} == {
        "exact", SCRIPT, "pipe|name"}
