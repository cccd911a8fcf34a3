"""``neuralop-fno`` on neuraloperator's FNO: it conforms, keeps its complex spectral
weights complex, saves and loads, and its options are the paper's (text and code)."""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
import pytest

pytest.importorskip("torch", reason="the learned extra (torch) is not installed")
pytest.importorskip("neuralop", reason="the neuralop extra (neuraloperator) is not installed: "
                    "pip install 'lsbench[neuralop]'")

from lsbench_plugins.neuralop_fno import (
    CONFIGURATIONS,
    NeuralopFNO,
    NeuralopFNOOptions,
)

from lsbench.data.datasets import load_split
from lsbench.plugins import get_registry
from lsbench.testing import check_approximator


def test_defaults_are_the_papers_text_and_paper_code_its_entry_point() -> None:
    o = NeuralopFNOOptions()
    assert (o.modes, o.hidden, o.layers, o.out_channels, o.head) == (16, 64, 4, 32, 64)
    assert (o.lr, o.weight_decay) == (4e-3, 1e-6)
    code = NeuralopFNO(**CONFIGURATIONS["paper-code"])
    assert code.options.modes == 32 and code.budget().batch_size == 64
    assert NeuralopFNO.budgets["paper"].epochs == 100


def test_the_network_is_neuraloperators_fno_with_the_papers_head() -> None:
    import torch
    from neuralop.models import FNO

    from lsbench.learned.model import cast_module

    net = cast_module(NeuralopFNO()._make_core(None, None), torch.float32)  # type: ignore[arg-type]
    assert isinstance(net.fno, FNO)
    assert [type(m).__name__ for m in net.head] == ["Linear", "GELU", "Linear"]
    assert (net.head[0].in_features, net.head[0].out_features) == (32, 64)
    assert any(p.is_complex() for p in net.parameters())
    assert net(torch.randn(3, 2, 51)).shape == (3,)


@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_fit_keeps_spectral_weights_complex_and_round_trips(tmp_path: Any, dtype: str) -> None:
    splits = get_registry().splits()
    train = load_split("test", size=24, seed=0, n=51, splits=splits)
    val = load_split("test", size=12, seed=1, n=51, splits=splits)
    options = {**NeuralopFNO.test_options, "dtype": dtype}
    with warnings.catch_warnings():
        warnings.filterwarnings("error", message=".*[Cc]asting complex values to real.*")
        approx = NeuralopFNO(**options).fit(train, val=val)
    complex_dtypes = {p.dtype for p in approx._require_fitted().parameters() if p.is_complex()}
    import torch

    assert complex_dtypes == {torch.complex128 if dtype == "float64" else torch.complex64}
    before = approx.predict(val.k, val.mu, val.a)
    loaded = NeuralopFNO.load(approx.save(tmp_path / "ckpt"))
    np.testing.assert_allclose(loaded.predict(val.k, val.mu, val.a), before, rtol=1e-5,
                               atol=1e-8)


def test_neuralop_fno_passes_the_conformance_kit() -> None:
    failed = [(r.check, r.error) for r in check_approximator(NeuralopFNO) if not r.passed]
    assert failed == []
