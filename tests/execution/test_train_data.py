"""A configuration may fit on its own split and on the first N cases of it."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from lsbench.data.datasets import Dataset
from lsbench.errors import InputError
from lsbench.execution.fitting import _training_set
from lsbench.plugins import get_registry
from lsbench.suites import ApproximatorSpec, Suite


def _dataset(size: int, offset: float = 0.0) -> Dataset:
    a = np.linspace(0.0, 1.0, 5)
    k = np.ones((size, 5)) + offset
    mu = np.full((size, 5), 0.1)
    zeta = np.arange(size, dtype=float) + offset
    return Dataset(a=a, k=k, mu=mu, g=k, zeta=zeta, R0=zeta, params=np.zeros((size, 0)),
                   meta={"spec_hash": f"spec-{size}-{offset}"})


def _cell(spec: ApproximatorSpec, train_split: str = "train") -> SimpleNamespace:
    return SimpleNamespace(approximator=spec,
                           suite=SimpleNamespace(dataset=SimpleNamespace(train_split=train_split)))


SPLITS = {"train": _dataset(10), "adaptive": _dataset(6, offset=100.0)}


def test_the_suite_train_split_by_default() -> None:
    train = _training_set(_cell(ApproximatorSpec(name="fno")), SPLITS)
    assert train is SPLITS["train"]


def test_a_configuration_fits_on_its_own_split_and_size() -> None:
    spec = ApproximatorSpec(name="fno", train_split="adaptive", train_size=4)
    train = _training_set(_cell(spec), SPLITS)
    assert train is not None
    np.testing.assert_array_equal(train.zeta, [100.0, 101.0, 102.0, 103.0])
    # Its identity names the subset, not the whole split.
    assert getattr(train, "spec_hash", "") not in ("", "spec-6-100.0")


def test_a_train_size_past_the_split_is_refused_by_name() -> None:
    spec = ApproximatorSpec(name="fno", label="fno-big", train_size=11)
    with pytest.raises(InputError, match=r"train_size = 11 but split 'train' has 10") as info:
        _training_set(_cell(spec), SPLITS)
    assert info.value.argument == "train_size"


def test_key_inputs_unchanged_without_training_choices() -> None:
    # Configurations that choose nothing keep their cell keys (the committed boards').
    assert ApproximatorSpec(name="fno").key_inputs() == {"fit": {}, "max_cases": None}
    chosen = ApproximatorSpec(name="fno", train_split="adaptive", train_size=250).key_inputs()
    assert chosen["train_split"] == "adaptive" and chosen["train_size"] == 250


def test_an_unknown_train_split_is_refused() -> None:
    with pytest.raises(ValueError, match="unknown train_split 'nope'"):
        Suite.model_validate({
            "name": "s", "dataset": {"splits": {"train": {}, "val": {}, "test": {}}},
            "approximators": [{"name": "newton"}, {"name": "fno", "train_split": "nope"}],
            "tasks": [{"name": "accuracy"}]})


def test_training_choices_enter_the_cell_key() -> None:
    # Two sizes of one approximator are two cells; a configuration without them keeps
    # the key it had before they existed.
    from lsbench.execution.plan import key_inputs
    from lsbench.storage.records import options_hash
    from lsbench.suites import TaskSpec

    task = TaskSpec(name="accuracy")
    plain, small, big = (ApproximatorSpec(name="fno", train_size=n) for n in (None, 250, 500))
    hashes = {options_hash({}, key_inputs(s, task)) for s in (plain, small, big)}
    assert len(hashes) == 3
    before = options_hash({}, {"fit": {}, "max_cases": None, "task": task.model_dump(mode="json")})
    assert options_hash({}, key_inputs(plain, task)) == before


def test_a_configuration_runs_only_its_own_seeds() -> None:
    from runnerkit import SPLITS as KIT_SPLITS
    from runnerkit import Exact, Mean, suite

    from lsbench.execution.plan import expand

    chosen = suite(approximators=[{"name": "exact"}, {"name": "mean", "label": "all-seeds"},
                                  {"name": "mean", "label": "one-seed", "seeds": [1],
                                   "options": {"epochs": 3}}])
    cells = expand(chosen, approximators=[Exact, Mean], splits=KIT_SPLITS, tasks=["accuracy"],
                   registry=get_registry())
    seeds = {label: sorted(c.seed for c in cells if c.info.row_name == label)
             for label in ("exact", "all-seeds", "one-seed")}
    assert seeds == {"exact": [0], "all-seeds": [0, 1], "one-seed": [1]}
    with pytest.raises(ValueError, match=r"names seeds \[5\] that are not the suite's"):
        suite(approximators=[{"name": "exact"}, {"name": "mean", "seeds": [5]}])
