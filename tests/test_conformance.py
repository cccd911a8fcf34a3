"""The conformance kit: it passes every registered approximator and catches broken ones."""

from __future__ import annotations

import json
import pickle
from pathlib import Path
from typing import Any, ClassVar, Self

import numpy as np
import pytest
from pydantic import ConfigDict

from lsbench.approximator import (
    Approximator,
    ApproximatorOptions,
    LabelledSet,
    NotFittedError,
    data_identity,
)
from lsbench.errors import InputError
from lsbench.operators import lotka_sharpe
from lsbench.plugins import load_registry
from lsbench.testing import (
    RESOLUTIONS,
    TinySet,
    applicable_checks,
    check_approximator,
    instance_for_tests,
    parametrize_with_checks,
    tiny_labelled_set,
)

REGISTRY = load_registry(environ={}, warn=False)


def test_every_entry_point_of_lsbench_loads() -> None:
    assert [(f.provider.plugin, f.error) for f in REGISTRY.failures] == []


@parametrize_with_checks([reg.cls for reg in REGISTRY])
def test_registered_approximators_conform(approximator: Approximator, check: Any) -> None:
    check(approximator)


# -- approximators broken on purpose: each must fail the check named for it ----------------

class Exact(Approximator):
    """A correct numeric approximator (the exact operator) to break one way at a time."""

    name = "exact"
    kind = "numeric"
    tags = frozenset({"resolution-independent"})

    def predict(self, k: Any, mu: Any, a: Any) -> Any:
        return lotka_sharpe(k, mu, a)


class WrongDtype(Exact):
    def predict(self, k: Any, mu: Any, a: Any) -> Any:
        return super().predict(k, mu, a).astype(np.float32)


class WrongShape(Exact):
    def predict(self, k: Any, mu: Any, a: Any) -> Any:
        return super().predict(k, mu, a)[:, None]


class Unchecked(Exact):
    """Never validates: a NaN in k comes back as a NaN."""

    def predict(self, k: Any, mu: Any, a: Any) -> Any:
        k, a = np.asarray(k, dtype=np.float64), np.asarray(a, dtype=np.float64)
        return np.log(np.trapezoid(k, a, axis=-1))


class BatchDependent(Exact):
    def predict(self, k: Any, mu: Any, a: Any) -> Any:
        zeta = super().predict(k, mu, a)
        return zeta - 1e-3 * zeta.mean()


class FitReturnsNone(Exact):
    def fit(self, train: Any, **kwargs: Any) -> Any:
        return None


class MutatesInput(Exact):
    def predict(self, k: Any, mu: Any, a: Any) -> Any:
        out = super().predict(k, mu, a)
        k[:, 0] = 0.0
        return out


class LooseOptions(Exact):
    class Options(ApproximatorOptions):
        model_config = ConfigDict(extra="ignore", frozen=True)


class MutableOptions(Exact):
    class Options(ApproximatorOptions):
        model_config = ConfigDict(extra="forbid", frozen=False)


class FixedGrid(Exact):
    """Claims resolution independence but only takes n = 101."""

    def predict(self, k: Any, mu: Any, a: Any) -> Any:
        if np.shape(a)[0] != 101:
            raise InputError("only n = 101", argument="a")
        return super().predict(k, mu, a)


class DetachedGradient(Exact):
    tags = frozenset({"differentiable"})

    def torch_forward(self, k: Any, mu: Any, a: Any) -> Any:
        zeta = self.predict(k.detach().numpy(), mu.detach().numpy(), np.asarray(a))
        return __import__("torch").tensor(zeta) + 0.0 * k.sum(-1)


class TooSmallBound(Exact):
    tags = frozenset({"lipschitz-bound"})

    def lipschitz_bound(self) -> float:
        return 1e-6


class HonestBound(Exact):
    """Claims a constant far above the operator's sensitivity on the paper's families."""

    tags = frozenset({"lipschitz-bound", "resolution-independent"})

    def lipschitz_bound(self) -> float:
        return 100.0


class NanBound(Exact):
    tags = frozenset({"lipschitz-bound"})

    def lipschitz_bound(self) -> float:
        return float("nan")


class Mean(Approximator):
    """A correct learned approximator: the mean training label, saved as JSON."""

    name = "mean"
    kind = "learned"

    def __init__(self, options: Any = None, **kwargs: Any) -> None:
        super().__init__(options, **kwargs)
        self.state: dict[str, Any] | None = None

    @property
    def is_fitted(self) -> bool:
        return self.state is not None

    @property
    def train_spec_hash(self) -> str | None:
        return None if self.state is None else str(self.state["hash"])

    def fit(self, train: LabelledSet, **kwargs: Any) -> Self:
        self.state = {"mean": float(np.mean(train.zeta)), "hash": data_identity(train)}
        return self

    def predict(self, k: Any, mu: Any, a: Any) -> Any:
        if self.state is None:
            raise NotFittedError("not fitted")
        lotka_sharpe(k, mu, a)  # validates the input the same way as the operator
        return np.full(np.shape(k)[0], self.state["mean"])

    def save(self, directory: str | Path) -> Path:
        if self.state is None:
            raise NotFittedError("not fitted")
        Path(directory).mkdir(parents=True)
        (Path(directory) / "state.json").write_text(json.dumps(self.state))
        return Path(directory)

    @classmethod
    def load(cls, directory: str | Path) -> Self:
        model = cls()
        model.state = json.loads((Path(directory) / "state.json").read_text())
        return model


class PredictsUnfitted(Mean):
    def predict(self, k: Any, mu: Any, a: Any) -> Any:
        lotka_sharpe(k, mu, a)
        return np.full(np.shape(k)[0], (self.state or {"mean": 0.0})["mean"])


class Noisy(Mean):
    """Ignores its seed."""

    def fit(self, train: LabelledSet, **kwargs: Any) -> Self:
        super().fit(train)
        assert self.state is not None
        self.state["mean"] += float(np.random.default_rng().normal(scale=1e-3))
        return self


class LossySave(Mean):
    def save(self, directory: str | Path) -> Path:
        super().save(directory)
        assert self.state is not None
        rounded = {**self.state, "mean": float(np.float32(self.state["mean"]))}
        (Path(directory) / "state.json").write_text(json.dumps(rounded))
        return Path(directory)


class Pickled(Mean):
    def save(self, directory: str | Path) -> Path:
        super().save(directory)
        (Path(directory) / "state.pkl").write_bytes(pickle.dumps(self.state))
        return Path(directory)

    @classmethod
    def load(cls, directory: str | Path) -> Self:
        model = cls()
        model.state = pickle.loads((Path(directory) / "state.pkl").read_bytes())
        return model


class NoHash(Mean):
    def save(self, directory: str | Path) -> Path:
        super().save(directory)
        assert self.state is not None
        (Path(directory) / "state.json").write_text(json.dumps({"mean": self.state["mean"],
                                                               "hash": "unknown"}))
        return Path(directory)


class ContentHashOnly(Mean):
    """Saves the hash but exposes no train_spec_hash, as checkpoints before spec identity."""

    @property
    def train_spec_hash(self) -> str | None:
        return None


class SaveUnfitted(Mean):
    """Writes an empty checkpoint when not fitted instead of refusing."""

    def save(self, directory: str | Path) -> Path:
        if self.state is None:
            Path(directory).mkdir(parents=True)
            return Path(directory)
        return super().save(directory)


def failed(approximator: type[Approximator]) -> set[str]:
    return {r.check for r in check_approximator(approximator) if not r.passed}


def test_correct_references_pass_every_check() -> None:
    assert failed(Exact) == set() and failed(Mean) == set() and failed(HonestBound) == set()
    assert "check_lipschitz_bound" in {c.name for c in applicable_checks(HonestBound)}


@pytest.mark.parametrize(("broken", "expected"), [
    (WrongDtype, {"check_output_shape_dtype_finite", "check_float32_inputs",
                  "check_resolution_independent"}),
    (WrongShape, {"check_output_shape_dtype_finite", "check_batch_invariance",
                  "check_resolution_independent"}),
    (Unchecked, {"check_bad_input_raises_input_error"}),
    (BatchDependent, {"check_batch_invariance"}),
    (FitReturnsNone, {"check_fit_returns_self", "check_fit_idempotent", "check_determinism",
                      "check_inputs_not_mutated", "check_numeric_fit_is_noop",
                      "check_output_shape_dtype_finite", "check_float32_inputs",
                      "check_batch_invariance", "check_bad_input_raises_input_error",
                      "check_resolution_independent"}),
    (MutatesInput, {"check_inputs_not_mutated"}),
    (LooseOptions, {"check_options_reject_unknown_fields"}),
    (MutableOptions, {"check_options_frozen_and_serializable"}),
    (FixedGrid, {"check_resolution_independent"}),
    (DetachedGradient, {"check_differentiable"}),
    (TooSmallBound, {"check_lipschitz_bound"}),
    (NanBound, {"check_lipschitz_bound"}),
    (PredictsUnfitted, {"check_predict_before_fit_raises"}),
    (Noisy, {"check_determinism", "check_fit_idempotent"}),
    (LossySave, {"check_save_load_round_trip"}),
    (Pickled, {"check_save_load_round_trip"}),
    (NoHash, {"check_checkpoint_records_train_hash"}),
    (ContentHashOnly, {"check_checkpoint_records_train_hash"}),
    (SaveUnfitted, {"check_save_before_fit_raises"}),
])
def test_broken_approximators_fail_exactly_their_checks(broken: type[Approximator],
                                                        expected: set[str]) -> None:
    assert failed(broken) == expected


def test_pickle_is_named_in_the_failure() -> None:
    (result,) = [r for r in check_approximator(Pickled) if r.check == "check_save_load_round_trip"]
    assert result.error is not None and "pickle.loads" in result.error


def test_applicable_checks_follow_kind_and_tags() -> None:
    numeric = {c.name for c in applicable_checks(Exact)}
    learned = {c.name for c in applicable_checks(Mean)}
    assert "check_numeric_fit_is_noop" in numeric - learned
    assert {"check_save_load_round_trip", "check_predict_before_fit_raises"} <= learned - numeric
    assert "check_differentiable" in {c.name for c in applicable_checks(DetachedGradient)}
    assert "check_differentiable" not in numeric and "check_lipschitz_bound" not in numeric
    assert RESOLUTIONS == (251, 1001)


def test_instance_for_tests_prefers_for_tests_then_test_options() -> None:
    class Budgeted(Exact):
        class Options(ApproximatorOptions):
            budget: int = 1000

        test_options: ClassVar[dict[str, int]] = {"budget": 2}

    class Factory(Budgeted):
        @classmethod
        def for_tests(cls) -> Self:
            return cls(budget=3)

    assert instance_for_tests(Exact).options == Exact.Options()
    assert instance_for_tests(Budgeted).options.budget == 2  # type: ignore[attr-defined]
    assert instance_for_tests(Factory).options.budget == 3  # type: ignore[attr-defined]


def test_parametrize_with_checks_ids_and_allowed_failures() -> None:
    marker = parametrize_with_checks(
        [Exact, Exact(seed=3)],
        allowed_failures={"check_batch_invariance": "reason one",
                          "exact:check_determinism": "reason two"},
    )
    names, params = marker.args
    assert names == ("approximator", "check")
    ids = [p.id for p in params]
    assert "exact-check_output_shape_dtype_finite" in ids
    assert "exact[seed=3]-check_output_shape_dtype_finite" in ids
    reasons = {p.id: [m.kwargs["reason"] for m in p.marks] for p in params if p.marks}
    assert reasons == {
        "exact-check_batch_invariance": ["reason one"],
        "exact[seed=3]-check_batch_invariance": ["reason one"],
        "exact-check_determinism": ["reason two"],
        "exact[seed=3]-check_determinism": ["reason two"],
    }


@parametrize_with_checks([BatchDependent],
                         allowed_failures={"check_batch_invariance": "subtracts the batch mean"})
def test_allowed_failure_is_an_xfail(approximator: Approximator, check: Any) -> None:
    check(approximator)


def test_kit_accepts_any_labelled_set() -> None:
    class Plain:
        """Not a TinySet: only the LabelledSet attributes."""

        def __init__(self, data: TinySet) -> None:
            self.a, self.k, self.mu, self.zeta = data.a, data.k, data.mu, data.zeta
            self.content_hash = "plain-" + data.content_hash

    data = Plain(tiny_labelled_set(12, n=61, seed=5))
    assert isinstance(data, LabelledSet)
    results = check_approximator(Mean, train=data)
    assert all(r.passed for r in results), [r for r in results if not r.passed]


def test_tiny_labelled_set_is_labelled_by_the_exact_operator() -> None:
    data = tiny_labelled_set(8, n=51, seed=2)
    assert data.k.shape == data.mu.shape == (8, 51) and data.zeta.shape == (8,)
    np.testing.assert_array_equal(data.zeta, lotka_sharpe(data.k, data.mu, data.a))
    assert data.content_hash == tiny_labelled_set(8, n=51, seed=2).content_hash
    assert data.content_hash != tiny_labelled_set(8, n=51, seed=3).content_hash
