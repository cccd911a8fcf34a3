"""Expanding a suite into cells: approximators × seeds × tasks, the reference, keys."""

from __future__ import annotations

import pytest
from runnerkit import (
    SPLITS,
    Exact,
    Mean,
    Offset,
    make_split,
    suite,
)

from lsbench.errors import InputError
from lsbench.execution.plan import expand
from lsbench.plugins import get_registry

# -- expansion -----------------------------------------------------------------------------


def test_expansion_is_approximators_by_seeds_by_tasks() -> None:
    cells = expand(suite(), approximators=[Exact, Offset, Mean], splits=SPLITS,
                   registry=get_registry())
    # Numeric approximators are deterministic: one seed each; the learned one gets both.
    assert len(cells) == (1 + 1 + 2) * 2
    assert len({c.key for c in cells}) == len(cells)
    assert [c.info.approximator for c in cells[:2]] == ["exact"] * 2
    assert {c.seed for c in cells if c.info.approximator == "offset"} == {0}
    # The seeds of one configuration share its config hash; the task does not.
    mean_cells = [c for c in cells if c.info.approximator == "mean"]
    assert len({(c.info.config_hash, c.info.task) for c in mean_cells}) == 2
    assert [c.info.reference for c in cells] == [c.info.approximator == "exact" for c in cells]
    mean_cell = next(c for c in cells if c.info.approximator == "mean" and c.seed == 1)
    # The suite's seed, epochs and preset reach the options; the spec's own options stay.
    assert mean_cell.options == {"seed": 1, "epochs": 7, "budget": "quick"}
    assert next(c for c in cells if c.info.approximator == "offset").options["offset"] == 1e-6


def test_the_reference_is_always_expanded(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("LSBENCH_PLUGINS", "")
    with pytest.raises(InputError, match="unknown approximator 'exact'"):
        # 'exact' is the reference but no plugin registers it under that name.
        expand(suite(), approximators=[Offset], splits=SPLITS, registry=get_registry())
    cells = expand(suite(reference="offset"), approximators=[Offset], splits=SPLITS,
                   tasks=["accuracy"], seeds=[0], registry=get_registry())
    assert [c.info.approximator for c in cells] == ["offset"]


def test_expansion_rejects_bad_specs() -> None:
    with pytest.raises(InputError, match=r"sets options\.seed"):
        expand(suite(approximators=[{"name": "exact", "options": {"seed": 3}}]),
               approximators=[Exact], splits=SPLITS, registry=get_registry())
    with pytest.raises(InputError, match="invalid option 'offset'"):
        expand(suite(approximators=[{"name": "exact"}, {"name": "offset",
                                                         "options": {"offset": "x"}}]),
               approximators=[Exact, Offset], splits=SPLITS, registry=get_registry())
    with pytest.raises(InputError, match="unknown task 'nope'"):
        expand(suite(), approximators=[Exact], tasks=["nope"], splits=SPLITS,
               registry=get_registry())
    with pytest.raises(InputError, match="unknown task 'nope'"):
        expand(suite(tasks=[{"name": "nope"}]), approximators=[Exact], splits=SPLITS,
               registry=get_registry())
    with pytest.raises(InputError, match="invalid option"):
        expand(suite(tasks=[{"name": "cost", "options": {"repeats": 0}}]),
               approximators=[Exact], splits=SPLITS, registry=get_registry())


def test_keys_change_with_data_and_options() -> None:
    base = {c.key for c in expand(suite(), approximators=[Exact], splits=SPLITS,
                                  registry=get_registry())}
    other_data = {**SPLITS, "test": make_split(24, 4)}
    assert base.isdisjoint(c.key for c in expand(suite(), approximators=[Exact],
                                                 splits=other_data, registry=get_registry()))
    again = {c.key for c in expand(suite(), approximators=[Exact], splits=SPLITS,
                                   registry=get_registry())}
    assert again == base
