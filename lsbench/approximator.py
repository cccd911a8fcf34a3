"""The approximator contract: what every G_LS approximator, built-in or third-party, provides.

An approximator maps batches of profiles (k, μ) on an age grid to estimates
``zeta_hat`` of ζ = G_LS(k, μ). Following scikit-learn, ``__init__`` only stores
validated options, ``fit`` returns ``self``, and state learned from data lives in
attributes set by ``fit`` (or ``load``).
"""

from __future__ import annotations

import inspect
import types
import typing
from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar, Literal, Protocol, Self, runtime_checkable

from pydantic import BaseModel, ConfigDict, Field

if TYPE_CHECKING:
    # Annotations only: a plugin author's first import stays free of numpy's start-up.
    import numpy as np
    from numpy.typing import ArrayLike, NDArray

    FloatArray = NDArray[np.float64]

__all__ = [
    "FIT_CALL",
    "FIT_KEYWORDS",
    "TAGS",
    "Approximator",
    "ApproximatorOptions",
    "Kind",
    "LabelledSet",
    "NotFittedError",
    "OptionField",
    "accepted_fit_keywords",
    "data_identity",
    "fit_approximator",
    "fit_signature_problem",
    "format_annotation",
    "option_fields",
]

Kind = Literal["numeric", "learned"]
# Capability tags an approximator may declare; the conformance kit checks each one.
TAGS = frozenset({"differentiable", "resolution-independent", "lipschitz-bound"})


class NotFittedError(RuntimeError):
    """``predict`` or ``save`` was called on a learned approximator before ``fit``/``load``."""


@runtime_checkable
class LabelledSet(Protocol):
    """What ``fit`` needs from a dataset: profiles on a grid, exact labels and a content hash.

    Shapes: ``a`` (n,), ``k`` and ``mu`` (B, n), ``zeta`` (B,).

    A set may also have ``spec_hash`` (str), its identity: a digest of the specification
    that defines it, not of its floats (:attr:`lsbench.data.datasets.Dataset.spec_hash`),
    which is the same on every machine and code path. It is optional, so sets written
    before it still satisfy the protocol; :func:`data_identity` reads it, falling back
    to ``content_hash``. Checkpoints record :func:`data_identity` of their training set
    (``train_spec_hash``), and ``--reuse-checkpoints`` compares it.
    """

    @property
    def a(self) -> FloatArray: ...

    @property
    def k(self) -> FloatArray: ...

    @property
    def mu(self) -> FloatArray: ...

    @property
    def zeta(self) -> FloatArray: ...

    @property
    def content_hash(self) -> str: ...


def data_identity(data: LabelledSet) -> str:
    """The identity of a labelled set: its ``spec_hash`` when it has one (a non-empty
    string), else its ``content_hash`` (a set defined by its arrays alone)."""
    identity = getattr(data, "spec_hash", None)
    return identity if isinstance(identity, str) and identity else str(data.content_hash)


class ApproximatorOptions(BaseModel):
    """Base of every approximator's options: typed, immutable, unknown fields rejected."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    seed: int = Field(default=0, description=(
        "random seed; a suite sets it from its seeds (one board row per seed averaged)"))


class Approximator(ABC):
    """Base class of G_LS approximators.

    Class attributes
    ----------------
    name, version:
        Registry name (unique) and version string of the implementation.
    kind:
        ``"numeric"`` (no training; ``fit`` is a no-op) or ``"learned"``.
    tags:
        Subset of :data:`TAGS`. ``differentiable`` approximators implement
        :meth:`torch_forward`; ``lipschitz-bound`` ones implement :meth:`lipschitz_bound`.
    Options:
        The pydantic options model.
    test_options:
        Options for a cheap fit (seconds), used by the conformance kit
        (:mod:`lsbench.testing`) and by tests; empty for numeric approximators.
    """

    name: ClassVar[str]
    version: ClassVar[str] = "0"
    kind: ClassVar[Kind] = "numeric"
    tags: ClassVar[frozenset[str]] = frozenset()
    Options: ClassVar[type[ApproximatorOptions]] = ApproximatorOptions
    test_options: ClassVar[Mapping[str, Any]] = {}

    def __init__(self, options: ApproximatorOptions | None = None, **kwargs: Any) -> None:
        if options is not None and kwargs:
            raise TypeError("pass either an options object or keyword options, not both")
        self.options = options if options is not None else self.Options(**kwargs)

    def fit(self, train: LabelledSet, *, val: LabelledSet | None = None, **kwargs: Any) -> Self:
        """Train on ``train`` (early stopping on ``val`` where supported); returns ``self``.

        Numeric approximators need no data: the default is a no-op.
        """
        return self

    @property
    def is_fitted(self) -> bool:
        """Whether ``predict`` may be called (always true for numeric approximators)."""
        return self.kind == "numeric"

    @abstractmethod
    def predict(self, k: ArrayLike, mu: ArrayLike, a: ArrayLike) -> FloatArray:
        """Estimate ζ for a batch: k, mu of shape (B, n) on ``a`` (n,); returns float64 (B,)."""

    def save(self, directory: str | Path) -> Path:
        """Write learned state (weights, options, training-data hash) to ``directory``."""
        raise NotImplementedError(f"{self.name} has no state to save")

    @classmethod
    def load(cls, directory: str | Path) -> Self:
        """Rebuild an approximator saved by :meth:`save`, executing no code from the files."""
        raise NotImplementedError(f"{cls.name} has no state to load")

    def torch_forward(self, k: Any, mu: Any, a: Any) -> Any:
        """Differentiable forward on torch tensors (tag ``differentiable``)."""
        raise NotImplementedError(f"{self.name} is not differentiable")

    def lipschitz_bound(self) -> float:
        """A claimed Lipschitz constant in the sup norm (tag ``lipschitz-bound``)."""
        raise NotImplementedError(f"{self.name} claims no Lipschitz bound")

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.options!r})"


# The keywords lsbench itself may pass to ``fit``, besides the suite's ``fit`` mapping.
FIT_KEYWORDS: tuple[str, ...] = ("val", "progress")


def accepted_fit_keywords(cls: type[Approximator]) -> frozenset[str] | None:
    """The keyword names ``cls.fit`` accepts, or ``None`` when it takes ``**kwargs``."""
    parameters = inspect.signature(cls.fit).parameters.values()
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in parameters):
        return None
    return frozenset(p.name for p in parameters
                     if p.kind in (inspect.Parameter.KEYWORD_ONLY,
                                   inspect.Parameter.POSITIONAL_OR_KEYWORD))


def fit_approximator(approximator: Approximator, train: LabelledSet, *,
                     val: LabelledSet | None = None, progress: bool = False,
                     extra: Mapping[str, Any] | None = None) -> Any:
    """Call ``approximator.fit`` the one way lsbench does (``run``, ``fit`` and ``check``).

    ``fit(train, val=val, progress=progress, **extra)``, where ``val`` and ``progress``
    are passed only when ``fit`` accepts them (by name or through ``**kwargs``), and
    ``extra`` (a suite's ``fit`` mapping) always is: a key ``fit`` does not accept is
    refused by :func:`lsbench.execution.plan.expand` before any work. Returns what
    ``fit`` returned (the contract says ``self``; callers check).
    """
    accepted = accepted_fit_keywords(type(approximator))
    keywords: dict[str, Any] = {"val": val, "progress": progress}
    if accepted is not None:
        keywords = {key: value for key, value in keywords.items() if key in accepted}
    return approximator.fit(train, **keywords, **dict(extra or {}))


# The call lsbench makes, as the error for a fit that cannot take it states it.
FIT_CALL = "fit(train, *, val=..., progress=...)"


def fit_signature_problem(cls: type[Approximator]) -> str:
    """Why ``cls.fit`` cannot take the call :func:`fit_approximator` makes, or ``""``.

    lsbench passes the training set as the one positional argument and ``val`` and
    ``progress`` only by name (and only where ``fit`` accepts them), so a ``fit`` that
    needs a second positional argument (scikit-learn's ``fit(self, X, y)``) or takes
    none fails every call: this says so once, with the call lsbench makes, instead of
    the ``TypeError`` each call would raise.
    """
    try:
        signature = inspect.signature(cls.fit)
    except (TypeError, ValueError):
        return ""  # a builtin or C callable: nothing to read, the call will tell
    accepted = accepted_fit_keywords(cls)
    keywords = {key: None for key in FIT_KEYWORDS if accepted is None or key in accepted}
    try:
        # Placeholders stand in for self and train: only the binding is checked.
        signature.bind(object(), object(), **keywords)
    except TypeError:
        bare = signature.replace(
            parameters=[p.replace(annotation=inspect.Parameter.empty)
                        for p in signature.parameters.values()],
            return_annotation=inspect.Signature.empty)
        name = getattr(cls, "name", None) or cls.__name__
        return f"{name}.fit{bare} does not accept the call lsbench makes: {FIT_CALL}"
    return ""


@dataclass(frozen=True)
class OptionField:
    """One field of an options model, as ``lsbench list --options`` and docs show it.

    ``type`` is the annotation in words (``"int"``, ``"float | None"``), ``bounds`` its
    constraints (``">= 2, <= 200"``, ``""`` when none); ``default`` is ``None`` when
    the field is required.
    """

    name: str
    type: str
    bounds: str
    required: bool
    default: Any
    description: str

    def typed(self) -> str:
        """The type with its bounds: ``"int (>= 2, <= 200)"``."""
        return f"{self.type} ({self.bounds})" if self.bounds else self.type

    def summary(self) -> str:
        """``"name: type = default"`` (``"name: type (required)"``), for one-line errors."""
        tail = " (required)" if self.required else f" = {self.default!r}"
        return f"{self.name}: {self.typed()}{tail}"


def option_fields(model: type[BaseModel]) -> list[OptionField]:
    """The fields of a pydantic options model, in declaration order."""
    out = []
    for name, info in model.model_fields.items():
        default = None if info.is_required() else info.get_default(call_default_factory=True)
        bounds: list[str] = _bounds(info.metadata)
        kind = format_annotation(info.annotation, bounds)
        out.append(OptionField(
            name=name, type=kind, bounds=", ".join(bounds), required=info.is_required(),
            default=default, description=" ".join((info.description or "").split())))
    return out


_BOUNDS = (("ge", ">="), ("gt", ">"), ("le", "<="), ("lt", "<"),
           ("min_length", "length >="), ("max_length", "length <="))


def _bounds(metadata: typing.Iterable[Any]) -> list[str]:
    return [f"{word} {getattr(item, attr)!r}" for item in metadata
            for attr, word in _BOUNDS if getattr(item, attr, None) is not None]


def format_annotation(annotation: Any, bounds: list[str] | None = None) -> str:
    """An annotation in words: ``int``, ``float | None``, ``tuple['a' | 'b', ...]``.

    The constraints of an ``Annotated`` part (``>= 1``) are appended to ``bounds``
    when it is given, and left out of the text.
    """
    found = bounds if bounds is not None else []
    origin = typing.get_origin(annotation)
    args = typing.get_args(annotation)
    if origin is typing.Annotated:
        found.extend(_bounds(m for item in args[1:]
                             for m in (getattr(item, "metadata", None) or [item])))
        return format_annotation(args[0], found)
    if origin in (typing.Union, types.UnionType):
        return " | ".join(format_annotation(a, found) for a in args)
    if origin is Literal:
        return " | ".join(repr(a) for a in args)
    if annotation is type(None):
        return "None"
    if origin is not None:
        name = getattr(origin, "__name__", str(origin))
        inner = ", ".join("..." if a is Ellipsis else format_annotation(a, found) for a in args)
        return f"{name}[{inner}]"
    if isinstance(annotation, type):
        return annotation.__name__
    return str(annotation).replace("typing.", "")
