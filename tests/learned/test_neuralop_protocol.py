"""``neuralop-fno``'s paper protocol: 800 training families, the best-validation-MAE epoch
on 100 validation cases, 100 epochs at batch 64, expressed as options and a suite entry."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

pytest.importorskip("torch", reason="the learned extra (torch) is not installed")
pytest.importorskip("neuralop", reason="the neuralop extra (neuraloperator) is not installed: "
                    "pip install 'lsbench[neuralop]'")

from lsbench_plugins.neuralop_fno import (
    CONFIGURATIONS,
    PAPER_PROTOCOL_ENTRY,
    NeuralopFNO,
    first_cases,
)

from lsbench.errors import InputError
from lsbench.suites import load_suite
from lsbench.testing import tiny_labelled_set

TINY = {**NeuralopFNO.test_options, "epochs": 1}


def test_the_protocol_is_the_papers_schedule() -> None:
    model = NeuralopFNO(**CONFIGURATIONS["paper-protocol"])
    budget = model.budget()
    assert (budget.epochs, budget.batch_size, budget.patience) == (100, 64, None)
    assert (model.options.lr, model.options.weight_decay) == (4e-3, 1e-6)
    assert model.options.val_size == 100 and model.select_on == "mae"
    assert PAPER_PROTOCOL_ENTRY["train_size"] == 800


def test_the_entry_fits_the_paper_board() -> None:
    # A row of the paper suite, as the plugin states it: 800 of its train split's cases,
    # 100 of its val split's.
    suite = load_suite("paper")
    entry = next(a for a in suite.model_dump(mode="json")["approximators"]
                 if a["label"] == PAPER_PROTOCOL_ENTRY["label"])
    assert {k: entry[k] for k in PAPER_PROTOCOL_ENTRY} == PAPER_PROTOCOL_ENTRY
    spec = next(s for s in suite.configurations() if s.label == "neuralop-fno-paper-protocol")
    assert spec.train_size == 800 and spec.options["val_size"] == 100
    sizes = {name: suite.dataset.splits[name].size for name in ("train", "val")}
    assert sizes == {"train": 1000, "val": 200}  # the paper board's, which the entry subsets


def test_val_size_validates_on_the_first_cases(monkeypatch: pytest.MonkeyPatch) -> None:
    from lsbench.learned import base

    seen: list[int] = []
    original = base.TorchApproximator.fit

    def spy(self: Any, train: Any, *, val: Any = None, **kwargs: Any) -> Any:
        seen.append(int(np.asarray(val.zeta).shape[0]))
        np.testing.assert_array_equal(val.zeta, VAL.zeta[:len(val.zeta)])
        return original(self, train, val=val, **kwargs)

    monkeypatch.setattr(base.TorchApproximator, "fit", spy)
    NeuralopFNO(**TINY, val_size=5).fit(TRAIN, val=VAL)
    NeuralopFNO(**TINY).fit(TRAIN, val=VAL)
    assert seen == [5, 12]


def test_val_size_is_refused_past_the_set_or_without_one() -> None:
    with pytest.raises(InputError, match="val_size is 13 but the validation set has 12") as info:
        NeuralopFNO(**TINY, val_size=13).fit(TRAIN, val=VAL)
    assert info.value.argument == "val_size"
    with pytest.raises(InputError, match="no validation set"):
        NeuralopFNO(**TINY, val_size=5).fit(TRAIN)


def test_first_cases_of_a_plain_labelled_set() -> None:
    class Plain:
        a, k, mu, zeta = VAL.a, VAL.k, VAL.mu, VAL.zeta
        content_hash, spec_hash = "c", "s"

    first = first_cases(Plain(), 3)
    assert first.k.shape == (3, VAL.k.shape[1]) and list(first.zeta) == list(VAL.zeta[:3])


TRAIN = tiny_labelled_set(size=16, n=41)
VAL = tiny_labelled_set(size=12, n=41, seed=1)
