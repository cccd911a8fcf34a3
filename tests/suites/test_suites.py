"""Suite definitions: the shipped suites and the validation of user-written ones."""

from __future__ import annotations

import json
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from lsbench.data.datasets import BUILTIN_SPLITS
from lsbench.data.splits import build_splits, dataset_hash
from lsbench.errors import InputError
from lsbench.execution.plan import effective_options
from lsbench.learned.budgets import DEFAULT_BUDGETS
from lsbench.plugins import get_registry
from lsbench.suites import Suite, load_suite, shipped_suites
from lsbench.tasks import make_task

BUILT_INS = sorted(ep.name for ep in metadata.entry_points(group="lsbench")
                   if ep.dist is not None and ep.dist.name == "lsbench" and ep.name != "core")
# Built-ins a shipped suite leaves out, each with why. neuralop-fno is the paper's own
# model, trained at the paper's protocol (800 training families, 100 epochs, three seeds)
# on the paper board, from its committed checkpoints; the quick job keeps lsbench's fno.
LEFT_OUT = {"quick": {"neuralop-fno": "the paper's model runs at the paper's protocol only"},
            "paper": {}}


def minimal(**overrides: Any) -> dict[str, Any]:
    data: dict[str, Any] = {
        "name": "mine", "reference": "newton",
        "dataset": {"n": 41, "splits": {"train": {"size": 8}, "val": {"size": 4},
                                        "test": {"size": 6}}},
        "approximators": [{"name": "newton"}],
        "tasks": [{"name": "accuracy"}],
    }
    data.update(overrides)
    return data


def test_quick_and_paper_ship() -> None:
    assert {"quick", "paper"} <= set(shipped_suites())


@pytest.mark.parametrize("name", ["quick", "paper"])
def test_shipped_suites_run_every_built_in_approximator_and_task(name: str) -> None:
    suite = load_suite(name)
    assert suite.name == name
    names = {a.name for a in suite.approximators}
    left_out = set(LEFT_OUT[name])
    assert sorted(names) == sorted(set(BUILT_INS) - left_out)
    # A row left out that a suite runs must leave the list, so it cannot go stale.
    assert not names & left_out
    assert left_out <= set(BUILT_INS)
    registry = get_registry()
    assert sorted(t.name for t in suite.tasks) == registry.component_names("task")
    assert suite.reference == "newton"
    for task in suite.tasks:
        make_task(task, registry.task(task.name))  # options valid for the task


@pytest.mark.parametrize("name", ["quick", "paper"])
def test_shipped_options_are_valid_for_the_registered_approximators(name: str) -> None:
    suite = load_suite(name)
    registry = get_registry()
    for spec in suite.approximators:
        cls = registry.get(spec.name)
        options = effective_options(cls, spec, suite, seed=suite.seeds[0])
        assert options.get("seed", suite.seeds[0]) == suite.seeds[0]


def test_paper_suite_has_the_papers_budgets() -> None:
    paper = load_suite("paper")
    assert paper.dataset.splits["train"].size == 1000
    assert paper.budget.preset == "paper" and paper.budget.epochs is None
    registry = get_registry()
    for name in ("fno", "deeponet"):  # the paper's networks: 100 epochs
        assert registry.get(name).budgets["paper"].epochs == 100  # type: ignore[attr-defined]


def test_the_paper_budget_is_never_smaller_than_the_quick_one() -> None:
    registry = get_registry()
    learned = [reg.cls for reg in registry if hasattr(reg.cls, "budgets")]
    assert {cls.name for cls in learned} >= {"fno", "deeponet", "laplace-mlp"}
    for cls in learned:
        quick, paper = cls.budgets["quick"], cls.budgets["paper"]  # type: ignore[attr-defined]

        def steps(b: Any) -> int:
            return b.epochs * -(-b.train_size // b.batch_size)

        assert paper.train_size >= quick.train_size, cls.name
        assert steps(paper) >= steps(quick), cls.name
        assert paper.lbfgs_steps >= quick.lbfgs_steps, cls.name
        assert paper.patience is None or (quick.patience is not None
                                          and paper.patience >= quick.patience), cls.name


def test_quick_suite_is_smaller_than_paper() -> None:
    quick, paper = load_suite("quick"), load_suite("paper")
    quick_train = quick.dataset.splits["train"].size
    paper_train = paper.dataset.splits["train"].size
    assert quick_train is not None and paper_train is not None and quick_train <= paper_train

    def epochs(suite: Suite) -> int:
        assert suite.budget.preset is not None
        return suite.budget.epochs or DEFAULT_BUDGETS[suite.budget.preset].epochs

    assert epochs(quick) < epochs(paper) == 100
    assert len(quick.seeds) <= len(paper.seeds)


def test_a_suite_file_loads(tmp_path: Path) -> None:
    path = tmp_path / "mine.json"
    path.write_text(json.dumps(minimal()))
    suite = load_suite(path)
    assert suite == Suite.model_validate(minimal())
    assert suite.seeds == (0,)


@pytest.mark.parametrize(("change", "message"), [
    ({"approximators": [{"name": "newton"}, {"name": "newton"}]}, "listed twice"),
    ({"reference": "fno"}, "reference 'fno' is not one of"),
    ({"tasks": [{"name": "accuracy", "splits": ["nope"]}]}, "unknown split 'nope'"),
    ({"seeds": [1, 1]}, "repeated"),
    ({"tasks": []}, "tasks"),
    ({"colour": "blue"}, "colour"),
    ({"name": "../up"}, "name"),
    ({"dataset": {"splits": {"test": {}}, "train_split": "train"}}, "train_split 'train'"),
])
def test_invalid_suites_name_the_problem(tmp_path: Path, change: dict[str, Any],
                                         message: str) -> None:
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(minimal(**change)))
    with pytest.raises(InputError, match=message):
        load_suite(path)


def test_unreadable_suites_are_input_errors(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="not a shipped suite"):
        load_suite(tmp_path / "missing.json")
    broken = tmp_path / "broken.json"
    broken.write_text("{not json")
    with pytest.raises(InputError, match="not valid JSON"):
        load_suite(broken)


def test_splits_are_labelled_deterministic_and_hashed() -> None:
    suite = Suite.model_validate(minimal())
    splits = build_splits(suite.dataset, cache=False, splits=BUILTIN_SPLITS)
    assert sorted(splits) == ["test", "train", "val"]
    test = splits["test"]
    assert test.k.shape == (6, 41) and test.zeta.shape == (6,)
    assert np.all(test.zeta > 0)  # paper families have R0 > 1.2
    digest = dataset_hash(splits)
    changed = Suite.model_validate(minimal(dataset={**minimal()["dataset"], "seed": 1}))
    assert dataset_hash(build_splits(changed.dataset, cache=False, splits=BUILTIN_SPLITS)) != digest
    assert dataset_hash(build_splits(suite.dataset, cache=False, splits=BUILTIN_SPLITS)) == digest
