"""The approximator contract: what every G_LS approximator, built-in or third-party, provides.

An approximator maps batches of profiles (k, μ) on an age grid to estimates
``zeta_hat`` of ζ = G_LS(k, μ). Following scikit-learn, ``__init__`` only stores
validated options, ``fit`` returns ``self``, and state learned from data lives in
attributes set by ``fit`` (or ``load``).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar, Literal, Protocol, Self, runtime_checkable

from pydantic import BaseModel, ConfigDict

if TYPE_CHECKING:
    # Annotations only: a plugin author's first import stays free of numpy's start-up.
    import numpy as np
    from numpy.typing import ArrayLike, NDArray

    FloatArray = NDArray[np.float64]

__all__ = [
    "TAGS",
    "Approximator",
    "ApproximatorOptions",
    "Kind",
    "LabelledSet",
    "NotFittedError",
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


class ApproximatorOptions(BaseModel):
    """Base of every approximator's options: typed, immutable, unknown fields rejected."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    seed: int = 0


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
