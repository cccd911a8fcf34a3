"""Fixtures of the storage tests: the published board of a real run that the import
tests tamper with (their helpers are in importkit)."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import pytest
from runnerkit import exact_and_broken_plugin

from lsbench.cli import main

N = 41

PLUGIN = exact_and_broken_plugin("imp")


@pytest.fixture(scope="module")
def published(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, Path]]:
    """A store from a real run (one success, one failure per task) and its results.json."""
    tmp = tmp_path_factory.mktemp("import")
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("LSBENCH_PLUGINS", "")
        patch.setenv("LSBENCH_DATA", str(tmp / "data"))
        plugin = tmp / "plugin.py"
        plugin.write_text(PLUGIN)
        suite = tmp / "suite.json"
        suite.write_text(json.dumps({
            "name": "imp", "reference": "imp-exact",
            "dataset": {"n": N, "splits": {"test": {"size": 12}}, "train_split": None,
                        "val_split": None},
            "approximators": [{"name": "imp-exact"}, {"name": "imp-broken"}],
            "tasks": [{"name": "accuracy"}], "seeds": [0, 1],  # numeric: run on seed 0 only
        }))
        store = tmp / "source.sqlite"
        assert main(["run", "--suite", str(suite), "--plugin", str(plugin), "--store",
                     str(store), "--no-progress", "--in-process"]) == 1
        assert main(["publish", "--store", str(store), "--out", str(tmp / "out")]) == 0
        yield {"store": store, "results": tmp / "out" / "imp" / "results.json"}
