"""Labelled datasets of G_LS, their splits, content hashes and the on-disk cache.

A :class:`Dataset` holds profiles ``k``, ``mu``, ``g`` (B, n) on an age grid ``a`` (n,),
the exact labels ``zeta = lotka_sharpe(k, mu, a)`` (eq. ``Lotkasharpe``) and ``R0``
(B,), the family parameters (B, p) and a metadata dict. It is deterministic given its
:class:`DatasetSpec` (split, size, seed, grid), and its :attr:`Dataset.content_hash`
(sha256 over the arrays and the metadata) is what results record.

Splits (:data:`SPLITS`), all built from one base seed with a distinct stream each:

========================  ==========================================================
``train`` / ``val`` /     The paper's families (section ``sec-sims``): 1,000 / 200 /
``test``                  1,000 draws with R0 > 1.2.
``shifted``               :data:`lsbench.data.families.SHIFTED_RANGES` (later, broader
                          fertility; heavier baseline and senescent mortality).
``grid-251``,             The *test* parameters, sampled on n = 251 and n = 1001:
``grid-1001``             the same functions at another resolution.
``noisy``                 The *test* profiles times smooth multiplicative noise
                          (10 % standard deviation, 6 sine modes), clipped at >= 0.
``near-critical``         Paper families with k rescaled to R0 ~ U(0.9, 1.1): ζ near 0,
                          of either sign.
``adaptive``              2,000 (k̂, μ̂) along the adaptive closed loops of ``sec-adaptive``
                          (:func:`closed_loop_estimates`; ``size=20000`` is the paper's
                          set); :func:`register_adaptive_provider` replaces the source.
========================  ==========================================================

The cache lives under :func:`data_dir` (argument, else ``$LSBENCH_DATA``, else the user
data directory). A cached file is verified against its recorded hash on load and
rebuilt when missing, unreadable or corrupt.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import os
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import platformdirs
from numpy.typing import ArrayLike, NDArray
from pydantic import BaseModel, ConfigDict, Field

from lsbench.atomic import atomic_path
from lsbench.data.families import (
    NEAR_CRITICAL_R0,
    PARAM_NAMES,
    SHIFTED_RANGES,
    FamilySample,
    noisy_profiles,
    profiles_from_params,
    sample_near_critical,
    sample_paper_family,
    sample_shifted_family,
)
from lsbench.errors import InputError
from lsbench.grid import AgeGrid, age_grid, as_grid
from lsbench.operators import solve_lotka_sharpe
from lsbench.validation import as_profile

__all__ = [
    "BUILTIN_SPLITS",
    "DATA_ENV",
    "FORMAT_VERSION",
    "SPLITS",
    "AdaptiveProvider",
    "Dataset",
    "DatasetSpec",
    "SplitInfo",
    "build_dataset",
    "closed_loop_estimates",
    "content_hash",
    "data_dir",
    "from_arrays",
    "load_dataset",
    "load_split",
    "register_adaptive_provider",
    "save_dataset",
]

FloatArray = NDArray[np.float64]
DATA_ENV = "LSBENCH_DATA"
# Bumped whenever a split's construction or its labels change, so that stale caches are
# not reused (2: labels from the compiled solver, which differ in the last bits).
FORMAT_VERSION = 2
_ARRAYS = ("a", "k", "mu", "g", "zeta", "R0", "params")
_log = logging.getLogger(__name__)


def content_hash(arrays: Mapping[str, ArrayLike], meta: Mapping[str, Any]) -> str:
    """sha256 (hex) over each array's name, dtype, shape and bytes, then the metadata.

    The metadata enters as canonical JSON (sorted keys), so equal content gives an
    equal hash on every platform; float64 arrays are hashed little-endian.
    """
    digest = hashlib.sha256()
    for name in sorted(arrays):
        arr = np.ascontiguousarray(arrays[name])
        if arr.dtype.kind == "f":
            arr = arr.astype("<f8", copy=False)
        digest.update(f"{name}|{arr.dtype.str}|{arr.shape}|".encode())
        digest.update(arr.tobytes())
    digest.update(json.dumps(meta, sort_keys=True, separators=(",", ":")).encode())
    return digest.hexdigest()


@dataclass(frozen=True, eq=False)
class Dataset:
    """A labelled set on one grid; implements :class:`lsbench.approximator.LabelledSet`.

    Shapes: ``a`` (n,); ``k``, ``mu``, ``g`` (B, n); ``zeta``, ``R0`` (B,); ``params``
    (B, p) with column names ``meta["param_names"]`` (p = 0 where none apply).
    """

    a: FloatArray
    k: FloatArray
    mu: FloatArray
    g: FloatArray
    zeta: FloatArray
    R0: FloatArray
    params: FloatArray
    meta: dict[str, Any] = field(default_factory=dict)
    content_hash: str = field(init=False)

    def __post_init__(self) -> None:
        for name in _ARRAYS:
            arr = np.array(getattr(self, name), dtype=np.float64)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "content_hash", content_hash(self.arrays(), self.meta))

    def __len__(self) -> int:
        return int(self.zeta.shape[0])

    @property
    def grid(self) -> AgeGrid:
        return as_grid(self.a)

    def arrays(self) -> dict[str, FloatArray]:
        """The arrays by name (the keys of a saved ``.npz``)."""
        return {name: getattr(self, name) for name in _ARRAYS}

    def subset(self, index: ArrayLike) -> Dataset:
        """The samples at ``index`` (a slice, integer or boolean array), as a new dataset."""
        idx = np.asarray(index) if not isinstance(index, slice) else index
        picked = {name: getattr(self, name)[idx] for name in _ARRAYS if name != "a"}
        meta = {**self.meta, "parent": self.content_hash, "size": int(picked["zeta"].shape[0])}
        return Dataset(a=self.a, meta=meta, **picked)

    def summary(self) -> dict[str, Any]:
        """Size, grid, hash and ranges of ζ and R0: what ``lsbench dataset info`` prints."""
        return {
            "split": self.meta.get("split"),
            "size": len(self),
            "n": int(self.a.shape[0]),
            "A": float(self.a[-1]),
            "content_hash": self.content_hash,
            "zeta_min": float(self.zeta.min()),
            "zeta_max": float(self.zeta.max()),
            "R0_min": float(self.R0.min()),
            "R0_max": float(self.R0.max()),
            "meta": self.meta,
        }


def _labelled(a: FloatArray, k: FloatArray, mu: FloatArray, g: FloatArray,
              params: FloatArray, meta: dict[str, Any]) -> Dataset:
    solution = solve_lotka_sharpe(k, mu, a)
    return Dataset(a=a, k=k, mu=mu, g=g, zeta=solution.zeta, R0=solution.R0,
                   params=params, meta=meta)


def from_arrays(a: ArrayLike, k: ArrayLike, mu: ArrayLike, g: ArrayLike | None = None, *,
                meta: Mapping[str, Any] | None = None) -> Dataset:
    """A dataset from the user's own profiles (B, n), labelled by the exact operator.

    ``g`` defaults to zeros (it does not enter ζ); there are no family parameters.
    """
    grid = as_grid(a)
    k_ = np.atleast_2d(as_profile("k", k, grid.n, nonzero=True))
    mu_ = np.atleast_2d(as_profile("mu", mu, grid.n))
    if k_.shape != mu_.shape:
        raise InputError(f"k has shape {k_.shape} but mu has shape {mu_.shape}",
                         argument="mu", value=mu_.shape)
    g_ = np.zeros_like(k_) if g is None else np.atleast_2d(as_profile("g", g, grid.n))
    return _labelled(grid.a, k_, mu_, g_, np.zeros((k_.shape[0], 0)),
                     {"split": "custom", "param_names": [], **(meta or {})})


class DatasetSpec(BaseModel):
    """What determines a dataset: the split, its size, the base seed and the grid."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    split: str
    size: int = Field(gt=0)
    seed: int = 0
    n: int = Field(default=501, ge=3)
    A: float = Field(default=1.0, gt=0)

    def key(self) -> str:
        """A short digest of the spec and :data:`FORMAT_VERSION`: the cache file's name."""
        text = json.dumps({**self.model_dump(), "format": FORMAT_VERSION}, sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


Builder = Callable[[DatasetSpec], Dataset]
AdaptiveProvider = Callable[[int, int, AgeGrid], Mapping[str, ArrayLike]]
"""``(size, seed, grid) -> {"k": (B, n), "mu": (B, n)[, "g": (B, n)]}`` of estimates."""


@dataclass(frozen=True)
class SplitInfo:
    """A split: its default size, the grid size it forces (if any) and its builder."""

    size: int
    build: Builder
    n: int | None = None
    description: str = ""


def _stream(seed: int, split: str) -> int:
    """A seed of its own for each split, so that no two splits share draws."""
    words = [int.from_bytes(hashlib.sha256(split.encode()).digest()[:4], "little")]
    return int(np.random.SeedSequence([seed, *words]).generate_state(1)[0])


def _meta(spec: DatasetSpec, family: str, **extra: Any) -> dict[str, Any]:
    return {**spec.model_dump(), "family": family, "param_names": list(PARAM_NAMES),
            "format": FORMAT_VERSION, **extra}


def _from_sample(spec: DatasetSpec, sample: FamilySample, family: str,
                 **extra: Any) -> Dataset:
    return _labelled(sample.a, sample.k, sample.mu, sample.g, sample.params,
                     _meta(spec, family, **extra))


def _grid(spec: DatasetSpec) -> AgeGrid:
    return age_grid(spec.A, spec.n)


def _paper(name: str) -> Builder:
    def build(spec: DatasetSpec) -> Dataset:
        sample = sample_paper_family(spec.size, _stream(spec.seed, name), _grid(spec))
        return _from_sample(spec, sample, "paper")
    return build


def _shifted(spec: DatasetSpec) -> Dataset:
    sample = sample_shifted_family(spec.size, _stream(spec.seed, "shifted"), _grid(spec))
    return _from_sample(spec, sample, "shifted", ranges=SHIFTED_RANGES)


def _near_critical(spec: DatasetSpec) -> Dataset:
    sample = sample_near_critical(spec.size, _stream(spec.seed, "near-critical"), _grid(spec))
    return _from_sample(spec, sample, "near-critical", target_R0=list(NEAR_CRITICAL_R0))


def _test_params(spec: DatasetSpec) -> FloatArray:
    """The test split's parameters (drawn on the default grid, where R0 is filtered)."""
    base = sample_paper_family(spec.size, _stream(spec.seed, "test"), age_grid(spec.A))
    return base.params


def _regridded(spec: DatasetSpec) -> Dataset:
    grid = _grid(spec)
    params = _test_params(spec)
    k, mu, g = profiles_from_params(params, grid)
    return _labelled(grid.a, k, mu, g, params, _meta(spec, "paper", same_params_as="test"))


_NOISE_AMPLITUDE = 0.1
_NOISE_MODES = 6


def _noisy(spec: DatasetSpec) -> Dataset:
    grid = _grid(spec)
    params = _test_params(spec)
    k, mu, g = profiles_from_params(params, grid)
    stream = _stream(spec.seed, "noisy")
    k = noisy_profiles(k, grid, stream, amplitude=_NOISE_AMPLITUDE, modes=_NOISE_MODES)
    mu = noisy_profiles(mu, grid, stream + 1, amplitude=_NOISE_AMPLITUDE, modes=_NOISE_MODES)
    noise = {"amplitude": _NOISE_AMPLITUDE, "modes": _NOISE_MODES, "profiles": ["k", "mu"]}
    return _labelled(grid.a, k, mu, g, params,
                     _meta(spec, "paper", same_params_as="test", noise=noise))


def closed_loop_estimates(size: int, seed: int, grid: AgeGrid) -> dict[str, FloatArray]:
    """The default ``adaptive`` provider: :func:`lsbench.control.adaptive.adaptive_dataset`.

    Paper-family plants run the adaptive closed loop of ``sec-adaptive`` (mismatched
    initial estimates, exact ζ̂ in the loop); (k̂, μ̂) is recorded at 200 random times per
    triple, with ``2 ceil(size / 400)`` triples (at most 100, the paper's 20,000 pairs),
    and ``size`` of the pairs are kept (a seeded random subset).
    """
    from lsbench.control.adaptive import adaptive_dataset

    triples = min(100, max(2, 2 * math.ceil(size / 400)))
    run = adaptive_dataset(triples, math.ceil(size / triples), seed=seed, a=grid)
    keep = np.random.default_rng(seed).permutation(run.k.shape[0])[:size]
    keep.sort()
    return {"k": run.k[keep], "mu": run.mu[keep]}


_ADAPTIVE: list[AdaptiveProvider] = [closed_loop_estimates]


def register_adaptive_provider(provider: AdaptiveProvider | None) -> None:
    """Install the source of the ``adaptive`` split: the closed-loop adaptive estimates.

    ``provider(size, seed, grid)`` returns a mapping with ``k`` and ``mu`` (B, n) (and
    optionally ``g``) sampled along adaptive trajectories (section ``sec-adaptive``);
    labels come from the exact operator. It replaces the current provider; ``None``
    restores the default, :func:`closed_loop_estimates`.
    """
    _ADAPTIVE[:] = [closed_loop_estimates if provider is None else provider]


def _adaptive(spec: DatasetSpec) -> Dataset:
    grid = _grid(spec)
    arrays = _ADAPTIVE[0](spec.size, _stream(spec.seed, "adaptive"), grid)
    k = as_profile("k", arrays["k"], grid.n, nonzero=True)
    mu = as_profile("mu", arrays["mu"], grid.n)
    g = as_profile("g", arrays["g"], grid.n) if "g" in arrays else np.zeros_like(k)
    meta = {**_meta(spec, "adaptive"), "param_names": [],
            "provider": getattr(_ADAPTIVE[0], "__qualname__", repr(_ADAPTIVE[0]))}
    return _labelled(grid.a, k, mu, g, np.zeros((k.shape[0], 0)), meta)


# Registered by lsbench's core plugin through the ``register_splits`` hook, like any
# outside split; the functions below look splits up in the registry, never here.
BUILTIN_SPLITS: dict[str, SplitInfo] = {
    "train": SplitInfo(1000, _paper("train"), description="paper families (sec-sims)"),
    "val": SplitInfo(200, _paper("val"), description="paper families, early stopping"),
    "test": SplitInfo(1000, _paper("test"), description="paper families"),
    "shifted": SplitInfo(1000, _shifted, description="shifted parameter ranges"),
    "grid-251": SplitInfo(1000, _regridded, n=251, description="test functions at n=251"),
    "grid-1001": SplitInfo(1000, _regridded, n=1001, description="test functions at n=1001"),
    "noisy": SplitInfo(1000, _noisy, description="test profiles, smooth 10% noise"),
    "near-critical": SplitInfo(1000, _near_critical, description="R0 in (0.9, 1.1)"),
    "adaptive": SplitInfo(2000, _adaptive, description="adaptive closed-loop (k̂, μ̂), sec-adaptive"),
}


class _Splits(Mapping[str, SplitInfo]):
    """The registered splits by name (the ``register_splits`` hook), read on each use."""

    def _all(self) -> Mapping[str, SplitInfo]:
        from lsbench.plugins import current_registry

        registry = current_registry()
        return {name: registry.component("split", name)
                for name in registry.component_names("split")}

    def __getitem__(self, name: str) -> SplitInfo:
        from lsbench.plugins import current_registry

        if name not in self._all():
            raise KeyError(name)
        info: SplitInfo = current_registry().component("split", name)
        return info

    def __iter__(self) -> Iterator[str]:
        return iter(self._all())

    def __len__(self) -> int:
        return len(self._all())


SPLITS: Mapping[str, SplitInfo] = _Splits()


def _spec(split: str, size: int | None, seed: int, n: int | None, A: float) -> DatasetSpec:
    if split not in SPLITS:
        raise InputError(f"unknown split {split!r}; known: {', '.join(SPLITS)}",
                         argument="split", value=split)
    info = SPLITS[split]
    if info.n is not None and n is not None and n != info.n:
        raise InputError(f"split {split!r} is defined at n = {info.n}, got n = {n}",
                         argument="n", value=n)
    return DatasetSpec(split=split, size=size or info.size, seed=seed,
                       n=info.n or n or 501, A=A)


def build_dataset(spec: DatasetSpec) -> Dataset:
    """Build the dataset of ``spec`` from scratch (no cache); deterministic."""
    if spec.split not in SPLITS:
        raise InputError(f"unknown split {spec.split!r}; known: {', '.join(SPLITS)}",
                         argument="split", value=spec.split)
    return SPLITS[spec.split].build(spec)


def data_dir(directory: str | os.PathLike[str] | None = None) -> Path:
    """The dataset cache: ``directory``, else ``$LSBENCH_DATA``, else the user data dir."""
    if directory is not None:
        return Path(directory)
    env = os.environ.get(DATA_ENV)
    if env:
        return Path(env)
    return Path(platformdirs.user_data_dir("lsbench")) / "datasets"


def save_dataset(dataset: Dataset, path: str | os.PathLike[str]) -> Path:
    """Write ``dataset`` as ``.npz`` (arrays, metadata JSON, hash), atomically.

    The file is also valid input of ``lsbench evaluate`` and ``lsbench solve``.
    """
    target = Path(path)
    payload: dict[str, Any] = {
        **dataset.arrays(),
        "meta": np.array(json.dumps(dataset.meta, sort_keys=True)),
        "content_hash": np.array(dataset.content_hash),
    }
    with atomic_path(target, suffix=".npz") as tmp:
        np.savez(tmp, **payload)
    return target


def load_dataset(path: str | os.PathLike[str]) -> Dataset:
    """Read a file written by :func:`save_dataset`, verifying its recorded hash.

    Raises :class:`InputError` (argument ``path``) when the file is missing, unreadable,
    lacks an array, or its content does not match the recorded hash.
    """
    source = Path(path)
    try:
        with np.load(source, allow_pickle=False) as data:
            arrays = {name: data[name] for name in _ARRAYS}
            meta = json.loads(str(data["meta"]))
            recorded = str(data["content_hash"])
    except FileNotFoundError:
        raise InputError(f"no dataset at {source}", argument="path", value=str(source)) from None
    except (OSError, ValueError, KeyError, EOFError, TypeError) as exc:  # TypeError: .npy
        raise InputError(f"{source} is not a readable lsbench dataset: {exc}",
                         argument="path", value=str(source)) from None
    dataset = Dataset(meta=meta, **arrays)
    if dataset.content_hash != recorded:
        raise InputError(
            f"{source} is corrupt: content hash {dataset.content_hash[:12]}… does not match "
            f"the recorded {recorded[:12]}…", argument="path", value=str(source))
    return dataset


def load_split(split: str, *, size: int | None = None, seed: int = 0, n: int | None = None,
               A: float = 1.0, directory: str | os.PathLike[str] | None = None,
               cache: bool = True) -> Dataset:
    """The dataset of a split, from the cache when it is there and intact, else built.

    ``size`` defaults to the split's (see :data:`SPLITS`), ``n`` to 501 (``grid-*``
    splits fix their own). With ``cache=False`` nothing is read or written.
    """
    spec = _spec(split, size, seed, n, A)
    if not cache:
        return build_dataset(spec)
    path = data_dir(directory) / f"{spec.split}-n{spec.n}-{spec.size}-s{spec.seed}-{spec.key()}.npz"
    if path.exists():
        try:
            dataset = load_dataset(path)
            if dataset.meta.get("format") == FORMAT_VERSION:
                return dataset
        except InputError as exc:
            _log.warning("rebuilding %s: %s", path, exc)
    dataset = build_dataset(spec)
    save_dataset(dataset, path)
    return dataset
