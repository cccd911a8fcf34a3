"""The conformance kit: small named checks that any G_LS approximator must pass.

In the manner of scikit-learn's ``check_estimator``: each check is a function
``check_xxx(approximator, train)`` that raises :class:`AssertionError` with a message
saying what broke. ``approximator`` is an *unfitted* template; a check builds its own
copies from ``type(approximator)(approximator.options)``, so the template is never
changed. ``train`` is any object with the :class:`~lsbench.approximator.LabelledSet`
attributes (``a``, ``k``, ``mu``, ``zeta``, ``content_hash``); by default a tiny set of
the paper's families labelled by the exact operator (:func:`tiny_labelled_set`).

Which checks apply depends on the kind and the declared tags (:func:`applicable_checks`).
Learned approximators are trained by several checks, so the kit builds them cheaply
(:func:`instance_for_tests`): ``cls.for_tests()`` when the class defines it, else
``cls(**cls.test_options)`` when the class has a ``test_options`` mapping (e.g. a tiny
training budget), else ``cls()``.

Entry points: :func:`check_approximator` (returns one :class:`CheckResult` per check;
``lsbench check NAME`` prints them) and :func:`parametrize_with_checks` (a pytest
decorator for a plugin's own test suite).
"""

from __future__ import annotations

import hashlib
import math
import tempfile
from collections import OrderedDict
from collections.abc import Callable, Iterable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import ValidationError

from lsbench.approximator import (
    TAGS,
    Approximator,
    LabelledSet,
    NotFittedError,
    data_identity,
    fit_approximator,
    fit_signature_problem,
)
from lsbench.data.families import sample_paper_family
from lsbench.errors import (
    InputError,
    LsbenchError,
    exception_text,
    interrupt_mark,
    is_plugin_exit,
)
from lsbench.extras import describe_missing
from lsbench.grid import age_grid, as_grid
from lsbench.operators import lotka_sharpe

if TYPE_CHECKING:
    from lsbench.plugins import Registry

__all__ = [
    "RESOLUTIONS",
    "RESOURCE_UNITS",
    "Check",
    "CheckResult",
    "TinySet",
    "applicable_checks",
    "check_approximator",
    "check_split",
    "check_task",
    "instance_for_tests",
    "parametrize_with_checks",
    "tiny_labelled_set",
]

FloatArray = NDArray[np.float64]
# Grid sizes a resolution-independent approximator must accept (besides its own).
RESOLUTIONS = (251, 1001)
# Units of metrics that measure the machine (time, memory), exempt from determinism.
RESOURCE_UNITS = frozenset({"s", "1/s", "bytes"})
# Batch invariance allows the last bits that BLAS blocking may change with the batch.
_BATCH_RTOL, _BATCH_ATOL = 1e-7, 1e-12


@dataclass(frozen=True)
class TinySet:
    """A labelled set (the :class:`~lsbench.approximator.LabelledSet` protocol).

    Shapes: ``a`` (n,), ``k`` and ``mu`` (B, n), ``zeta`` (B,).
    """

    a: FloatArray
    k: FloatArray
    mu: FloatArray
    zeta: FloatArray
    content_hash: str


def tiny_labelled_set(size: int = 32, *, n: int = 101, seed: int = 0, A: float = 1.0) -> TinySet:
    """``size`` paper families on n points of [0, A], labelled by :func:`lotka_sharpe`."""
    sample = sample_paper_family(size, seed, age_grid(A, n))
    zeta = lotka_sharpe(sample.k, sample.mu, sample.a)
    digest = hashlib.sha256()
    for array in (sample.a, sample.k, sample.mu, zeta):
        digest.update(np.ascontiguousarray(array).tobytes())
    return TinySet(a=sample.a, k=sample.k, mu=sample.mu, zeta=zeta,
                   content_hash=digest.hexdigest())


@lru_cache(maxsize=1)
def _cached_default() -> TinySet:
    return tiny_labelled_set()


def _default_train() -> TinySet:
    """A fresh copy of the default set, so that a plugin that writes into it harms no
    other check (``check_inputs_not_mutated`` is the one that reports it)."""
    data = _cached_default()
    return TinySet(a=data.a.copy(), k=data.k.copy(), mu=data.mu.copy(), zeta=data.zeta.copy(),
                   content_hash=data.content_hash)


def instance_for_tests(cls: type[Approximator]) -> Approximator:
    """A cheaply trainable instance: ``for_tests()``, ``test_options`` or the defaults."""
    factory = getattr(cls, "for_tests", None)
    if callable(factory):
        instance = factory()
        if not isinstance(instance, cls):
            raise TypeError(
                f"{cls.__name__}.for_tests() returned {instance!r}, not a {cls.__name__}"
            )
        return instance
    options = getattr(cls, "test_options", None)
    return cls(**dict(options)) if isinstance(options, Mapping) else cls()


def _clone(template: Approximator) -> Approximator:
    return type(template)(template.options)


def _fit(model: Approximator, train: LabelledSet) -> Any:
    """``fit`` called exactly as ``lsbench run`` and ``lsbench fit`` call it.

    Through :func:`lsbench.approximator.fit_approximator`, with a validation set and
    ``progress=False``: a plugin that passes the kit cannot fail on the keywords there.
    """
    problem = fit_signature_problem(type(model))
    if problem:
        _fail(problem)
    return fit_approximator(model, train, val=train, progress=False)


_FITTED: OrderedDict[tuple[Any, ...], Approximator] = OrderedDict()


def _fitted(template: Approximator, train: LabelledSet) -> Approximator:
    """A fitted copy, shared by the checks that only read it (training is the slow part)."""
    key = (type(template), template.options.model_dump_json(), train.content_hash)
    if key not in _FITTED:
        _FITTED[key] = _fit(_clone(template), train)
        while len(_FITTED) > 4:
            _FITTED.popitem(last=False)
    return _FITTED[key]


def _fail(message: str) -> None:
    raise AssertionError(message)


def _predict(model: Approximator, k: ArrayLike, mu: ArrayLike, a: ArrayLike) -> FloatArray:
    # Copies: the caller's arrays stay intact even when predict writes into its inputs.
    out = model.predict(np.array(k), np.array(mu), np.array(a))
    if not isinstance(out, np.ndarray):
        _fail(f"predict returned {type(out).__name__}, not a numpy array")
    if isinstance(out, np.ma.MaskedArray):  # its mask would hide NaNs from every check
        _fail("predict returned a masked array, not a plain float64 array (numpy.ma.filled)")
    return out


# -- the checks ---------------------------------------------------------------------------

CheckFunction = Callable[[Approximator, LabelledSet], None]


@dataclass(frozen=True)
class Check:
    """A named check, and which approximator classes it applies to."""

    name: str
    function: CheckFunction
    applies: Callable[[type[Approximator]], bool]

    def __call__(self, approximator: Approximator, train: LabelledSet | None = None) -> None:
        self.function(approximator, train if train is not None else _default_train())


_CHECKS: list[Check] = []


def _always(cls: type[Approximator]) -> bool:
    return True


def _learned(cls: type[Approximator]) -> bool:
    return cls.kind == "learned"


def _numeric(cls: type[Approximator]) -> bool:
    return cls.kind == "numeric"


def _tagged(tag: str) -> Callable[[type[Approximator]], bool]:
    return lambda cls: tag in cls.tags


def _check(applies: Callable[[type[Approximator]], bool] = _always
           ) -> Callable[[CheckFunction], CheckFunction]:
    def decorate(function: CheckFunction) -> CheckFunction:
        _CHECKS.append(Check(function.__name__, function, applies))
        return function
    return decorate


@_check()
def check_class_attributes(approximator: Approximator, train: LabelledSet) -> None:
    """name and version are strings, kind is numeric or learned, tags are known ones."""
    cls = type(approximator)
    if not (isinstance(cls.name, str) and cls.name):
        _fail(f"name must be a non-empty string, got {cls.name!r}")
    if not isinstance(cls.version, str):
        _fail(f"version must be a string, got {cls.version!r}")
    if cls.kind not in ("numeric", "learned"):
        _fail(f"kind must be 'numeric' or 'learned', got {cls.kind!r}")
    if not isinstance(cls.tags, frozenset) or not cls.tags <= TAGS:
        _fail(f"tags must be a frozenset of {sorted(TAGS)}, got {cls.tags!r}")


@_check()
def check_options_reject_unknown_fields(approximator: Approximator, train: LabelledSet) -> None:
    """An unknown option is an error, not silently ignored."""
    try:
        type(approximator)(no_such_option_for_lsbench=1)
    except (ValidationError, LsbenchError):
        return
    _fail("an unknown option was accepted: Options must set extra='forbid'")


@_check()
def check_options_frozen_and_serializable(approximator: Approximator, train: LabelledSet) -> None:
    """Options are immutable and survive a JSON round trip (results record them)."""
    options = approximator.options
    name = next(iter(type(options).model_fields))
    try:
        setattr(options, name, getattr(options, name))
    except (ValidationError, TypeError, AttributeError):
        pass
    else:
        _fail(f"options are mutable: setting {name!r} was accepted (use frozen=True)")
    again = type(options).model_validate_json(options.model_dump_json())
    if again != options:
        _fail(f"options changed in a JSON round trip: {options!r} became {again!r}")
    if type(approximator)(**options.model_dump()).options != options:
        _fail("constructing from options.model_dump() gives different options")


@_check()
def check_fit_returns_self(approximator: Approximator, train: LabelledSet) -> None:
    """``fit`` returns the approximator itself (so ``A().fit(t).predict(...)`` works)."""
    model = _clone(approximator)
    returned = _fit(model, train)
    if returned is not model:
        _fail(f"fit returned {returned!r} instead of self")
    if not model.is_fitted:
        _fail("is_fitted is False after fit")


@_check(_learned)
def check_predict_before_fit_raises(approximator: Approximator, train: LabelledSet) -> None:
    """A learned approximator is not fitted until fit/load, and predict says so."""
    model = _clone(approximator)
    if model.is_fitted:
        _fail("a fresh learned approximator reports is_fitted = True")
    try:
        model.predict(train.k, train.mu, train.a)
    except NotFittedError:
        return
    except Exception as exc:
        _fail(f"predict before fit raised {type(exc).__name__}, not NotFittedError: {exc}")
    _fail("predict before fit returned a result instead of raising NotFittedError")


@_check(_learned)
def check_save_before_fit_raises(approximator: Approximator, train: LabelledSet) -> None:
    """Saving an unfitted learned approximator raises NotFittedError."""
    with tempfile.TemporaryDirectory() as tmp:
        try:
            _clone(approximator).save(Path(tmp) / "unfitted")
        except NotFittedError:
            return
        except Exception as exc:
            _fail(f"save before fit raised {type(exc).__name__}, not NotFittedError: {exc}")
    _fail("save before fit wrote a checkpoint instead of raising NotFittedError")


@_check(_numeric)
def check_numeric_fit_is_noop(approximator: Approximator, train: LabelledSet) -> None:
    """A numeric approximator predicts without fit, and fit changes nothing."""
    model = _clone(approximator)
    if not model.is_fitted:
        _fail("a numeric approximator must report is_fitted = True without fit")
    before = _predict(model, train.k, train.mu, train.a)
    after = _predict(_fit(model, train), train.k, train.mu, train.a)
    if not np.array_equal(before, after):
        _fail("fit changed the predictions of a numeric approximator")


@_check()
def check_output_shape_dtype_finite(approximator: Approximator, train: LabelledSet) -> None:
    """predict on (B, n) returns a finite float64 array of shape (B,)."""
    out = _predict(_fitted(approximator, train), train.k, train.mu, train.a)
    batch = np.shape(train.k)[0]
    if out.shape != (batch,):
        _fail(f"predict returned shape {out.shape} for a batch of {batch}")
    if out.dtype != np.float64:
        _fail(f"predict returned dtype {out.dtype}, not float64")
    if not np.isfinite(out).all():
        _fail(f"predict returned {int((~np.isfinite(out)).sum())} non-finite values")


@_check()
def check_float32_inputs(approximator: Approximator, train: LabelledSet) -> None:
    """float32 inputs still give float64 outputs, close to those of float64 inputs."""
    model = _fitted(approximator, train)
    k32, mu32 = np.asarray(train.k, np.float32), np.asarray(train.mu, np.float32)
    out = _predict(model, k32, mu32, np.asarray(train.a))
    if out.dtype != np.float64:
        _fail(f"predict returned dtype {out.dtype} for float32 inputs, not float64")
    reference = _predict(model, np.asarray(k32, np.float64), np.asarray(mu32, np.float64),
                         np.asarray(train.a))
    if not np.allclose(out, reference, rtol=1e-12, atol=1e-12):
        _fail("float32 inputs predict differently from the same values in float64")


@_check()
def check_batch_invariance(approximator: Approximator, train: LabelledSet) -> None:
    """A subset of the batch, in another order, predicts as it did in the full batch."""
    model = _fitted(approximator, train)
    full = _predict(model, train.k, train.mu, train.a)
    index = np.arange(np.shape(train.k)[0])[::-3]
    part = _predict(model, np.asarray(train.k)[index], np.asarray(train.mu)[index], train.a)
    if not np.allclose(part, full[index], rtol=_BATCH_RTOL, atol=_BATCH_ATOL):
        worst = float(np.max(np.abs(part - full[index])))
        _fail(f"a reordered subset predicts differently from the full batch (by {worst:.3g})")
    single = _predict(model, np.asarray(train.k)[:1], np.asarray(train.mu)[:1], train.a)
    if single.shape != (1,):
        _fail(f"a batch of one predicts shape {single.shape}, not (1,)")
    if not np.allclose(single, full[:1], rtol=_BATCH_RTOL, atol=_BATCH_ATOL):
        alone, within = float(single[0]), float(full[0])
        _fail(f"a batch of one predicts {alone!r} for case 0, the full batch {within!r} "
              f"(difference {alone - within:.3g}; allowed {_BATCH_ATOL:.3g} + "
              f"{_BATCH_RTOL:.3g} x |value|)")


@_check()
def check_inputs_not_mutated(approximator: Approximator, train: LabelledSet) -> None:
    """Neither fit nor predict writes into the caller's arrays."""
    names = ("a", "k", "mu", "zeta")
    before = {name: np.array(getattr(train, name), dtype=np.float64) for name in names}
    model = _fit(_clone(approximator), train)
    for name in names:
        if not np.array_equal(getattr(train, name), before[name]):
            _fail(f"fit modified train.{name}")
    k, mu, a = (before[name].copy() for name in ("k", "mu", "a"))
    model.predict(k, mu, a)
    for name, after in (("k", k), ("mu", mu), ("a", a)):
        if not np.array_equal(after, before[name]):
            _fail(f"predict modified its argument {name}")


@_check()
def check_bad_input_raises_input_error(approximator: Approximator, train: LabelledSet) -> None:
    """NaN, negative or mis-shaped profiles raise InputError, never return NaN."""
    model = _fitted(approximator, train)
    k, mu, a = (np.array(x, dtype=np.float64) for x in (train.k[:4], train.mu[:4], train.a))
    nan_k = k.copy()
    nan_k[1, 3] = np.nan
    negative_mu = mu.copy()
    negative_mu[2, 5] = -0.5
    cases = {
        "k with a NaN": (nan_k, mu, a),
        "mu with a negative value": (k, negative_mu, a),
        "k longer than the grid": (np.concatenate([k, k[:, :1]], axis=1), mu, a),
        "a not starting at 0": (k, mu, a + 0.1),
    }
    for what, (k_, mu_, a_) in cases.items():
        try:
            out = model.predict(k_, mu_, a_)
        except InputError:
            continue
        except Exception as exc:
            _fail(f"{what} raised {type(exc).__name__}, not InputError: {exc}")
        _fail(f"{what} was accepted and predicted {np.asarray(out)!r}")


@_check()
def check_determinism(approximator: Approximator, train: LabelledSet) -> None:
    """Two approximators with the same options (seed) fitted on the same data agree exactly."""
    first = _fit(_clone(approximator), train)
    second = _fit(_clone(approximator), train)
    p1 = _predict(first, train.k, train.mu, train.a)
    if not np.array_equal(p1, _predict(first, train.k, train.mu, train.a)):
        _fail("predicting twice with the same approximator gives different results")
    if not np.array_equal(p1, _predict(second, train.k, train.mu, train.a)):
        worst = float(np.max(np.abs(p1 - _predict(second, train.k, train.mu, train.a))))
        _fail(f"two fits with the same seed disagree (by up to {worst:.3g})")


@_check()
def check_fit_idempotent(approximator: Approximator, train: LabelledSet) -> None:
    """Fitting twice on the same data gives what fitting once gives."""
    once = _predict(_fit(_clone(approximator), train), train.k, train.mu, train.a)
    twice = _predict(_fit(_fit(_clone(approximator), train), train), train.k, train.mu, train.a)
    if not np.array_equal(once, twice):
        _fail(f"a second fit changed the predictions (by up to {np.max(np.abs(once - twice)):.3g})")


@contextmanager
def _no_code_execution() -> Iterator[list[str]]:
    """Make every loader that can run code from a file fail while a checkpoint loads."""
    import pickle
    import sys

    used: list[str] = []

    def refuse(what: str) -> Callable[..., Any]:
        def refused(*args: Any, **kwargs: Any) -> Any:
            used.append(what)
            raise AssertionError(f"load called {what}, which can execute code from the file")
        return refused

    patches: list[tuple[Any, str, Any]] = [
        (pickle, "load", refuse("pickle.load")),
        (pickle, "loads", refuse("pickle.loads")),
        (pickle, "Unpickler", refuse("pickle.Unpickler")),
    ]
    original_np_load = np.load

    def guarded_np_load(*args: Any, **kwargs: Any) -> Any:
        if kwargs.get("allow_pickle"):
            used.append("numpy.load(allow_pickle=True)")
            raise AssertionError("load called numpy.load(allow_pickle=True)")
        return original_np_load(*args, **kwargs)

    patches.append((np, "load", guarded_np_load))
    torch = sys.modules.get("torch")
    if torch is not None:
        original_torch_load = torch.load

        def guarded_torch_load(*args: Any, **kwargs: Any) -> Any:
            if kwargs.get("weights_only") is not True:
                used.append("torch.load without weights_only=True")
                raise AssertionError("load called torch.load without weights_only=True")
            return original_torch_load(*args, **kwargs)

        patches.append((torch, "load", guarded_torch_load))
    saved = [(owner, name, getattr(owner, name)) for owner, name, _ in patches]
    try:
        for owner, name, replacement in patches:
            setattr(owner, name, replacement)
        yield used
    finally:
        for owner, name, value in saved:
            setattr(owner, name, value)


@_check(_learned)
def check_save_load_round_trip(approximator: Approximator, train: LabelledSet) -> None:
    """save then load gives identical predictions and options, executing no code."""
    model = _fitted(approximator, train)
    expected = _predict(model, train.k, train.mu, train.a)
    with tempfile.TemporaryDirectory() as tmp:
        directory = Path(tmp) / "checkpoint"
        model.save(directory)
        with _no_code_execution() as used:
            try:
                loaded = type(approximator).load(directory)
            except AssertionError:
                _fail(f"load used a code-executing loader: {', '.join(used)}")
        if used:
            _fail(f"load used a code-executing loader: {', '.join(used)}")
    if not isinstance(loaded, type(approximator)):
        _fail(f"load returned {type(loaded).__name__}, not {type(approximator).__name__}")
    if loaded.options != model.options:
        _fail(f"options changed in the round trip: {model.options!r} -> {loaded.options!r}")
    if not loaded.is_fitted:
        _fail("a loaded approximator reports is_fitted = False")
    got = _predict(loaded, train.k, train.mu, train.a)
    if not np.array_equal(got, expected):
        worst = float(np.max(np.abs(got - expected)))
        _fail(f"predictions changed in the round trip (by up to {worst:.3g})")


@_check(_learned)
def check_checkpoint_records_train_hash(approximator: Approximator, train: LabelledSet) -> None:
    """The saved state names the training set by its identity, and a loaded copy says it.

    The identity is :func:`~lsbench.approximator.data_identity` (the set's ``spec_hash``,
    else its content hash); a file must record it and the loaded approximator must
    expose it as ``train_spec_hash``, which ``lsbench run --reuse-checkpoints`` compares.
    """
    model = _fitted(approximator, train)
    identity = data_identity(train)
    with tempfile.TemporaryDirectory() as tmp:
        directory = model.save(Path(tmp) / "checkpoint") or Path(tmp) / "checkpoint"
        files = [p for p in Path(directory).rglob("*") if p.is_file()]
        if not any(identity.encode() in p.read_bytes() for p in files):
            _fail(f"no saved file records the training set's identity {identity}")
        loaded = type(approximator).load(directory)
    recorded = getattr(loaded, "train_spec_hash", None)
    if recorded != identity:
        _fail(f"a loaded copy's train_spec_hash is {recorded!r}, not the training set's "
              f"identity {identity!r} (lsbench.approximator.data_identity)")


def _other_resolution(train: LabelledSet, n: int) -> tuple[FloatArray, FloatArray, FloatArray]:
    sample = sample_paper_family(6, 1, age_grid(as_grid(train.a).A, n))
    return sample.k, sample.mu, sample.a


def _output_problem(out: FloatArray, size: int) -> str:
    """What is wrong with ``out`` as a prediction for ``size`` cases, in one line ("" if
    nothing): an array's repr spans lines, which a one-line report cannot show."""
    if out.shape != (size,):
        return f"shape {out.shape}, not ({size},)"
    if out.dtype != np.float64:
        return f"dtype {out.dtype}, not float64"
    bad = np.flatnonzero(~np.isfinite(out))
    if bad.size:
        return (f"{bad.size} non-finite values of {size}, e.g. {float(out[bad[0]])!r} for "
                f"case {int(bad[0])}")
    return ""


@_check(_tagged("resolution-independent"))
def check_resolution_independent(approximator: Approximator, train: LabelledSet) -> None:
    """Tag resolution-independent: predicts on n = 251 and n = 1001 grids, finite (B,)."""
    model = _fitted(approximator, train)
    for n in RESOLUTIONS:
        k, mu, a = _other_resolution(train, n)
        try:
            out = _predict(model, k, mu, a)
        except Exception as exc:
            _fail(f"declared resolution-independent, but n = {n} raised "
                  f"{type(exc).__name__}: {exc}")
        problem = _output_problem(out, k.shape[0])
        if problem:
            _fail(f"declared resolution-independent, but on n = {n} predict returned "
                  f"{problem}")


@_check(_tagged("differentiable"))
def check_differentiable(approximator: Approximator, train: LabelledSet) -> None:
    """Tag differentiable: torch_forward matches predict and its gradient matches a
    central finite difference of predict along a smooth direction."""
    import torch

    model = _fitted(approximator, train)
    k = np.asarray(train.k, dtype=np.float64)[:4]
    mu = np.asarray(train.mu, dtype=np.float64)[:4]
    a = np.asarray(train.a, dtype=np.float64)
    k_t = torch.tensor(k, requires_grad=True)
    mu_t = torch.tensor(mu, requires_grad=True)
    out = model.torch_forward(k_t, mu_t, torch.tensor(a))
    if not isinstance(out, torch.Tensor) or tuple(out.shape) != (k.shape[0],):
        _fail(f"torch_forward returned {type(out).__name__} of shape {getattr(out, 'shape', None)}")
    value = out.detach().to(torch.float64).numpy()
    expected = _predict(model, k, mu, a)
    if not np.allclose(value, expected, rtol=1e-6, atol=1e-9):
        _fail(f"torch_forward gives {value!r}, predict gives {expected!r}")
    # Relative, smooth perturbations keep the profiles non-negative.
    wave = np.sin(2.0 * np.pi * a / a[-1])[None, :]
    dk, dmu = k * wave, mu * np.cos(np.pi * a / a[-1])[None, :]
    out.sum().backward()
    if k_t.grad is None or mu_t.grad is None:
        _fail("torch_forward's output has no gradient with respect to k and mu")
    assert k_t.grad is not None and mu_t.grad is not None
    grad_k, grad_mu = k_t.grad.numpy(), mu_t.grad.numpy()
    if not (np.isfinite(grad_k).all() and np.isfinite(grad_mu).all()):
        _fail("the gradient of torch_forward is not finite")
    analytic = (grad_k * dk).sum(-1) + (grad_mu * dmu).sum(-1)
    eps = 1e-3
    numeric = (_predict(model, k + eps * dk, mu + eps * dmu, a)
               - _predict(model, k - eps * dk, mu - eps * dmu, a)) / (2.0 * eps)
    if not np.allclose(analytic, numeric, rtol=2e-2, atol=1e-3):
        _fail(f"gradient disagrees with finite differences of predict: directional "
              f"derivatives {analytic!r} vs {numeric!r}")


@_check(_tagged("lipschitz-bound"))
def check_lipschitz_bound(approximator: Approximator, train: LabelledSet) -> None:
    """Tag lipschitz-bound: a finite positive constant L with, on every pair of samples,
    ``|ζ̂ - ζ̂'| <= L (||k - k'||_∞ + ||μ - μ'||_∞)`` (the most lenient sup-norm reading)."""
    model = _fitted(approximator, train)
    bound = model.lipschitz_bound()
    if not isinstance(bound, float | np.floating) or not (math.isfinite(bound) and bound > 0):
        _fail(f"lipschitz_bound() returned {bound!r}, not a finite positive float")
    k, mu = np.asarray(train.k, dtype=np.float64), np.asarray(train.mu, dtype=np.float64)
    zeta_hat = _predict(model, k, mu, train.a)
    distance = (np.abs(k[:, None] - k[None]).max(-1) + np.abs(mu[:, None] - mu[None]).max(-1))
    gap = np.abs(zeta_hat[:, None] - zeta_hat[None])
    violated = gap > float(bound) * distance * (1.0 + 1e-9) + 1e-12
    if violated.any():
        i, j = map(int, np.argwhere(violated)[0])
        _fail(f"samples {i} and {j} differ by {gap[i, j]:.3g} in ζ̂ but only "
              f"{distance[i, j]:.3g} in (k, μ): more than L = {float(bound):.3g} allows")


# -- running the kit ----------------------------------------------------------------------

def applicable_checks(approximator: Approximator | type[Approximator]) -> list[Check]:
    """The checks that apply to this approximator's kind and declared tags, in order."""
    cls = approximator if isinstance(approximator, type) else type(approximator)
    return [check for check in _CHECKS if check.applies(cls)]


@dataclass(frozen=True)
class CheckResult:
    """The outcome of one check: passed, or the error it raised (as text)."""

    approximator: str
    check: str
    passed: bool
    error: str | None = None
    allowed: str | None = None


def _template(approximator: Approximator | type[Approximator]) -> Approximator:
    return instance_for_tests(approximator) if isinstance(approximator, type) else approximator


def check_approximator(
    approximator: Approximator | type[Approximator],
    *,
    train: LabelledSet | None = None,
    allowed_failures: Mapping[str, str] | None = None,
) -> list[CheckResult]:
    """Run every applicable check; one :class:`CheckResult` each, none raised.

    A class is instantiated with :func:`instance_for_tests`. ``allowed_failures`` maps
    a check name to the reason its failure is expected (recorded in the result).
    """
    template = _template(approximator)
    data = train if train is not None else _default_train()
    allowed = dict(allowed_failures or {})
    problem = fit_signature_problem(type(template))
    if problem:
        # Every check fits: one line for the signature, not the same TypeError per check.
        return [CheckResult(template.name, "check_fit_signature", False, problem,
                            allowed.get("check_fit_signature"))]
    results = []
    for check in applicable_checks(template):
        mark = interrupt_mark()
        try:
            check(template, data)
        except (Exception, SystemExit, KeyboardInterrupt) as exc:
            _reraise_user_interrupt(exc, mark)
            hint = describe_missing(exc)
            reason = _reason(template.name, exc) + (f" ({hint})" if hint else "")
            results.append(CheckResult(template.name, check.name, False, reason,
                                       allowed.get(check.name)))
        else:
            results.append(CheckResult(template.name, check.name, True,
                                       allowed=allowed.get(check.name)))
    return results


def _label(template: Approximator) -> str:
    defaults = type(template.options)()
    changed = {key: value for key, value in template.options.model_dump().items()
               if getattr(defaults, key, object()) != value}
    if not changed:
        return template.name
    return template.name + "[" + ",".join(f"{k}={v}" for k, v in sorted(changed.items())) + "]"


def parametrize_with_checks(
    approximators: Iterable[Approximator | type[Approximator]],
    *,
    allowed_failures: Mapping[str, str] | None = None,
    train: LabelledSet | None = None,
) -> Any:
    """A ``pytest.mark.parametrize`` over (approximator, check) pairs, ids ``name-check``.

    Use it on a test taking ``approximator`` and ``check``::

        @parametrize_with_checks([MyApproximator])
        def test_conformance(approximator, check):
            check(approximator)

    ``allowed_failures`` maps ``"check_name"`` (every approximator) or
    ``"name:check_name"`` (one approximator) to a reason; those cases are marked
    ``xfail`` with that reason, strictly: a listed check that passes fails the test, so
    that a fixed failure is noticed and its entry removed. Classes are instantiated with
    :func:`instance_for_tests`.
    """
    import pytest

    allowed = dict(allowed_failures or {})
    params = []
    for item in approximators:
        template = _template(item)
        label = _label(template)
        for check in applicable_checks(template):
            reason = allowed.get(f"{template.name}:{check.name}", allowed.get(check.name))
            marks = [pytest.mark.xfail(reason=reason, strict=True)] if reason else []
            bound = _Bound(check, train)
            params.append(pytest.param(template, bound, id=f"{label}-{check.name}", marks=marks))
    return pytest.mark.parametrize(("approximator", "check"), params)


@dataclass(frozen=True)
class _Bound:
    """A check with the training set fixed, callable as ``check(approximator)``."""

    check: Check
    train: LabelledSet | None

    @property
    def name(self) -> str:
        return self.check.name

    def __call__(self, approximator: Approximator) -> None:
        self.check(approximator, self.train)


# -- tasks and splits ------------------------------------------------------------------


class _ExactForTasks(Approximator):
    """The exact operator: the approximator a task check measures (no plugin in the way)."""

    name = "exact-for-checks"
    version = "1"

    def predict(self, k: ArrayLike, mu: ArrayLike, a: ArrayLike) -> FloatArray:
        return lotka_sharpe(k, mu, a)


def _task_context(task: Any, splits: Mapping[str, LabelledSet],
                  scenarios: Mapping[str, Any]) -> Any:
    from lsbench.components import TaskContext
    from lsbench.suites import ApproximatorSpec, Suite, TaskSpec

    suite = Suite.model_validate({
        "name": "kit", "reference": "exact-for-checks",
        "dataset": {"n": int(np.asarray(splits["test"].a).size),
                    "splits": {name: {} for name in splits}},
        "approximators": [{"name": "exact-for-checks"}],
        "tasks": [{"name": task.name, "splits": ["test"]}]})
    return TaskContext(suite=suite, task=TaskSpec(name=task.name, splits=("test",)),
                       approximator=ApproximatorSpec(name="exact-for-checks"),
                       splits=splits, scenarios=scenarios, fit_time_s=0.0)


def check_task(task: Any, *, registry: Registry, options: Mapping[str, Any] | None = None,
               seed: int = 0) -> list[CheckResult]:
    """Checks of a task class (``register_tasks``): one :class:`CheckResult` per check.

    The task runs with the scenarios of ``registry`` (a :class:`~lsbench.plugins.Registry`,
    the one the task is registered in: a plugin's own scenarios included).

    ``contract``: ``name``, ``version`` and ``Options`` (a pydantic model); ``metrics``
    returns :class:`~lsbench.storage.records.Metric` values, finite, named, each column
    once, declared by ``task.metrics`` when the task declares any (one ``primary``, the
    same unit and direction as declared);
    ``deterministic``: the same seed gives the same metrics (except measurements of the
    machine: metrics in :data:`RESOURCE_UNITS`, times and memory).
    """
    splits = {"train": tiny_labelled_set(16, seed=1), "val": tiny_labelled_set(8, seed=2),
              "test": tiny_labelled_set(16, seed=3)}
    name = str(getattr(task, "name", task))

    def contract() -> None:
        for attribute in ("name", "version", "Options", "run"):
            if not hasattr(task, attribute):
                _fail(f"the task has no {attribute!r}")

    def run_once() -> list[Any]:
        instance = task(task.Options(**dict(options or {})))
        context = _task_context(task, splits, registry.scenarios())
        return list(instance.run(_ExactForTasks(), context, seed))

    def metrics() -> None:
        from lsbench.components import Metric

        out = run_once()
        if not out or not all(isinstance(m, Metric) for m in out):
            _fail("run returned no metrics, or something that is not a Metric")
        columns = [m.column for m in out]
        if len(set(columns)) != len(columns):
            _fail(f"a metric column is returned twice: {sorted(columns)}")
        declared = {spec.name for spec in getattr(task, "metrics", ())}
        if declared:
            undeclared = sorted({m.name for m in out} - declared)
            if undeclared:
                _fail(f"metrics {undeclared} are not declared in {name}.metrics")
            if sum(spec.primary for spec in task.metrics) != 1:
                _fail(f"{name}.metrics must mark exactly one metric primary")
            specs = {spec.name: spec for spec in task.metrics}
            for m in out:
                spec = specs[m.name]
                if (m.unit, m.better) != (spec.unit, spec.better):
                    _fail(f"metric {m.column!r} has unit {m.unit!r} and better {m.better!r}, "
                          f"but {name}.metrics declares {spec.unit!r} and {spec.better!r}")

    def deterministic() -> None:
        def measured(out: list[Any]) -> list[Any]:
            return [m.model_dump() for m in out if m.unit not in RESOURCE_UNITS]

        first, second = measured(run_once()), measured(run_once())
        if first != second:
            _fail(f"two runs with seed {seed} gave different metrics")

    return _run_named(name, {"check_task_contract": contract, "check_task_metrics": metrics,
                             "check_task_deterministic": deterministic})


def check_split(name: str, info: Any, *, size: int = 8, n: int = 101) -> list[CheckResult]:
    """Checks of a split (``register_splits``): one :class:`CheckResult` per check.

    ``labels``: the built set has ``size`` cases (unless the split fixes its size),
    float64 profiles and finite labels equal to the exact operator's;
    ``stable_hash``: building it twice gives the same content hash, and another seed
    another one.
    """
    from lsbench.data.datasets import DatasetSpec

    grid_n = info.n or n

    def build(seed: int) -> Any:
        return info.build(DatasetSpec(split=name, size=size, seed=seed, n=grid_n, A=1.0))

    def labels() -> None:
        data = build(0)
        k, mu, zeta = (np.asarray(data.k), np.asarray(data.mu), np.asarray(data.zeta))
        if k.dtype != np.float64 or mu.dtype != np.float64 or zeta.dtype != np.float64:
            _fail("k, mu and zeta must be float64")
        if zeta.shape != (k.shape[0],) or not np.isfinite(zeta).all():
            _fail(f"zeta has shape {zeta.shape} for {k.shape[0]} cases, or non-finite values")
        exact = lotka_sharpe(k, mu, data.a)
        if not np.allclose(zeta, exact, rtol=0.0, atol=1e-10):
            _fail(f"labels differ from the exact operator by {np.max(np.abs(zeta - exact)):.3g}")

    def stable_hash() -> None:
        first, again, other = build(0).content_hash, build(0).content_hash, build(1).content_hash
        if first != again:
            _fail("building the split twice with one seed gave two content hashes")
        if first == other:
            _fail("seeds 0 and 1 gave the same content hash")

    return _run_named(name, {"check_split_labels": labels, "check_split_stable_hash": stable_hash})


def _reraise_user_interrupt(exc: BaseException, mark: int | None) -> None:
    # A SystemExit or KeyboardInterrupt of the plugin's own fails the check like any
    # exception (a CI gate must not pass on sys.exit(0)); the user's Ctrl-C stops the kit.
    if not isinstance(exc, Exception) and not is_plugin_exit(exc, mark):
        raise exc


# A failed check's reason is one bounded line of safe text (errors.exception_text): a
# plugin's message of megabytes, with control characters, or whose __str__ raises.
_REASON_MAX = 2000


def _reason(subject: str, exc: BaseException) -> str:
    if isinstance(exc, Exception):
        return exception_text(exc, _REASON_MAX)
    return (f"{subject} raised {exception_text(exc, _REASON_MAX)}: plugin code must not exit "
            "or interrupt the process")


def _run_named(subject: str, checks: Mapping[str, Callable[[], None]]) -> list[CheckResult]:
    results = []
    for check_name, check in checks.items():
        mark = interrupt_mark()
        try:
            check()
        except (Exception, SystemExit, KeyboardInterrupt) as exc:
            _reraise_user_interrupt(exc, mark)
            results.append(CheckResult(subject, check_name, False, _reason(subject, exc)))
        else:
            results.append(CheckResult(subject, check_name, True))
    return results
