"""krr-laplace's ridge solve is conditioned: the last bits of its inputs do not move it.

Another CPU's labels and features differ from this one's in their last bits; a model whose
predictions follow those bits makes a board that reproduces on one machine only. The
training inputs are moved by one ulp (what a change of ISA does to them) and the model is
refitted on them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest
from numpy.typing import NDArray
from pydantic import ValidationError

from lsbench.data.splits import build_splits
from lsbench.plugins import get_registry
from lsbench.suites import load_suite
from plugins.kernel_ridge import KernelRidgeLaplace, _effective_alpha, _kernel

FloatArray = NDArray[np.float64]

# Half the quick suite's training set: at alpha = 1e-12 without a floor, one ulp upwards
# moved its test MAE by 1.65e-3 relative (max prediction change 6.3e-7 at an MAE of
# 2.0e-6); with the default floor by 1.5e-5 (1.6e-8). A fit takes about a second.
_TRAIN = slice(500, 1000)


@dataclass(frozen=True)
class _Set:
    """A labelled set (:class:`lsbench.approximator.LabelledSet`) from arrays."""

    a: FloatArray
    k: FloatArray
    mu: FloatArray
    zeta: FloatArray
    content_hash: str = "one-ulp-perturbation"


@pytest.fixture(scope="module")
def quick() -> dict[str, _Set]:
    splits = build_splits(load_suite("quick").dataset, splits=get_registry().splits())
    train = splits["train"]
    sets = {name: _Set(s.a, s.k, s.mu, s.zeta) for name, s in splits.items()
            if name in ("val", "test")}
    sets["train"] = _Set(train.a, train.k[_TRAIN], train.mu[_TRAIN], train.zeta[_TRAIN])
    return sets


def _one_ulp(data: _Set, towards: float) -> _Set:
    return _Set(data.a, np.nextafter(data.k, towards), np.nextafter(data.mu, towards),
                data.zeta)


@pytest.fixture(scope="module")
def reference(quick: dict[str, _Set]) -> FloatArray:
    model = KernelRidgeLaplace().fit(quick["train"], val=quick["val"])
    test = quick["test"]
    return model.predict(test.k, test.mu, test.a)


@pytest.mark.parametrize("towards", [np.inf, -np.inf], ids=["up", "down"])
def test_one_ulp_of_the_training_inputs_moves_the_test_mae_by_under_1e_3(
        quick: dict[str, _Set], reference: FloatArray, towards: float) -> None:
    test = quick["test"]
    moved = KernelRidgeLaplace().fit(_one_ulp(quick["train"], towards), val=quick["val"])
    guess = moved.predict(test.k, test.mu, test.a)
    mae, mae_moved = (float(np.mean(np.abs(p - test.zeta))) for p in (reference, guess))
    assert abs(mae_moved - mae) < 1e-3 * mae, (mae, mae_moved)
    # Per case too: the largest change stays a small fraction of the model's own error
    # (measured 2e-3 of the MAE here; 0.3 without the floor).
    assert float(np.max(np.abs(guess - reference))) < 1e-2 * mae


def test_the_floor_is_relative_to_the_trace_of_the_gram_matrix() -> None:
    z = np.random.default_rng(0).normal(size=(50, 4))
    gram = _kernel(z, z, 2.0)
    # The squared-exponential kernel is 1 on its diagonal: trace(K) = N.
    assert _effective_alpha(1e-12, 1e-13, gram) == pytest.approx(50 * 1e-13, rel=1e-12)
    assert _effective_alpha(1e-6, 1e-13, gram) == 1e-6
    assert _effective_alpha(1e-12, 0.0, gram) == 1e-12


def test_a_zero_floor_solves_with_alpha_as_given(quick: dict[str, _Set]) -> None:
    train, test = quick["train"], quick["test"]
    options: dict[str, Any] = {"length_scales": (2.0,), "alphas": (1e-8,)}
    # 1e-8 is above 1e-13 * trace(K) = 5e-11: the floor leaves it alone.
    floored = KernelRidgeLaplace(**options).fit(train)
    plain = KernelRidgeLaplace(**options, alpha_floor=0.0).fit(train)
    assert np.array_equal(floored.predict(test.k, test.mu, test.a),
                          plain.predict(test.k, test.mu, test.a))


@pytest.mark.parametrize("floor", [-1e-13, 1.0])
def test_a_floor_outside_0_1_is_refused(floor: float) -> None:
    with pytest.raises(ValidationError, match="alpha_floor"):
        KernelRidgeLaplace(alpha_floor=floor)
