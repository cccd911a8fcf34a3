"""The approximator contract: what every G_LS approximator, built-in or third-party, provides.

An approximator maps batches of profiles (k, μ) on an age grid to estimates
``zeta_hat`` of ζ = G_LS(k, μ). Following scikit-learn, ``__init__`` only stores
validated options, ``fit`` returns ``self``, and state learned from data lives in
attributes set by ``fit`` (or ``load``).
"""

from __future__ import annotations

import inspect
from abc import ABC, abstractmethod
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar, Literal, Protocol, Self, runtime_checkable

from pydantic import BaseModel, ConfigDict, Field

if TYPE_CHECKING:
    # Annotations only: a plugin author's first import stays free of numpy's start-up.
    import numpy as np
    from numpy.typing import ArrayLike, NDArray

    FloatArray = NDArray[np.float64]

__all__ = [
    "FIT_KEYWORDS",
    "TAGS",
    "Approximator",
    "ApproximatorOptions",
    "Kind",
    "LabelledSet",
    "NotFittedError",
    "accepted_fit_keywords",
    "data_identity",
    "fit_approximator",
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
