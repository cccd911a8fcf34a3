"""A run's plan is checked before any work: misspelt ``--option`` targets and runs of too
many cells are refused, with the name or the count and the cap."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from runnerkit import SPLITS, Exact, Offset, suite

from lsbench.errors import InputError
from lsbench.execution.plan import expand
from lsbench.plugins import clear_registry_cache, get_registry


@pytest.fixture(autouse=True)
def _fresh_cache() -> Any:
    clear_registry_cache()
    yield
    clear_registry_cache()


def test_an_option_for_no_approximator_of_the_run_is_refused() -> None:
    s = suite()
    with pytest.raises(InputError, match=r"--option ofset.KEY=VALUE: no approximator "
                                         r"'ofset' in this run"):
        expand(s, approximators=[Exact, Offset], splits=SPLITS, seeds=[0],
               overrides={"ofset": {"offset": 1.0}}, registry=get_registry())
    cells = expand(s, approximators=[Exact, Offset], splits=SPLITS, seeds=[0],
                   overrides={"offset": {"offset": 1.0}}, registry=get_registry())
    assert {c.options.get("offset") for c in cells if c.info.approximator == "offset"} == {1.0}


def test_cli_refuses_a_misspelt_option_target(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    from lsbench.cli import main

    monkeypatch.setenv("LSBENCH_DATA", str(tmp_path / "data"))
    code = main(["run", "--suite", "quick", "--store", str(tmp_path / "r.sqlite"),
                 "--no-progress", "--in-process", "--option", "chebychev.degree=3"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1
    assert "no approximator 'chebychev' in this run" in err[0]
    assert not (tmp_path / "r.sqlite").exists()


def _grid_suite(values: int, seeds: int, entries: int = 1) -> Any:
    grids = [{"name": "mean", "label": f"mean-{i}",
              "grid": {"epochs": list(range(1 + i * values, 1 + (i + 1) * values))}}
             for i in range(entries)]
    return suite(approximators=[{"name": "exact"}, *grids], seeds=list(range(seeds)))


def test_a_run_of_too_many_cells_is_refused_with_the_count_and_the_cap(
        monkeypatch: pytest.MonkeyPatch) -> None:
    from runnerkit import Mean

    monkeypatch.delenv("LSBENCH_MAX_CELLS", raising=False)
    big = _grid_suite(100, 100, entries=6)  # 600 learned configurations x 100 seeds x 2 + 2
    with pytest.raises(InputError, match=r"expands to 120,002 cells, over the cap of 100,000"):
        expand(big, approximators=[Exact, Mean], splits=SPLITS, registry=get_registry())
    small = _grid_suite(3, 2)  # 3 x 2 x 2 + 2 = 14 cells
    with pytest.raises(InputError, match=r"expands to 14 cells, over the cap of 10"):
        expand(small, approximators=[Exact, Mean], splits=SPLITS, max_cells=10,
               registry=get_registry())
    monkeypatch.setenv("LSBENCH_MAX_CELLS", "13")
    with pytest.raises(InputError, match=r"over the cap of 13"):
        expand(small, approximators=[Exact, Mean], splits=SPLITS, registry=get_registry())
    monkeypatch.setenv("LSBENCH_MAX_CELLS", "14")
    assert len(expand(small, approximators=[Exact, Mean], splits=SPLITS,
                      registry=get_registry())) == 14
    monkeypatch.setenv("LSBENCH_MAX_CELLS", "lots")
    with pytest.raises(InputError, match=r"LSBENCH_MAX_CELLS must be a positive integer"):
        expand(small, approximators=[Exact, Mean], splits=SPLITS, registry=get_registry())
