"""Labelled datasets of G_LS, their splits, identities, content hashes and the cache.

A :class:`Dataset` holds profiles ``k``, ``mu``, ``g`` (B, n) on an age grid ``a`` (n,),
the exact labels ``zeta = lotka_sharpe(k, mu, a)`` (eq. ``Lotkasharpe``) and ``R0``
(B,), the family parameters (B, p) and a metadata dict. It is deterministic given its
:class:`DatasetSpec` (split, size, seed, grid) on one machine and code path; across
machines and paths its labels agree within the solver's tolerance, not in every bit.

Identity and integrity are two hashes:

- :attr:`Dataset.spec_hash`, its *identity*, is what results, cell keys and
  checkpoints record: a digest of what defines the data (:func:`spec_identity`: the
  spec, the split's registration and :data:`GENERATOR_VERSION`), never of its floats,
  so the same split built on another CPU or with ``LSBENCH_NO_JIT=1`` has the same
  identity. A subset's derives from its parent's and the index. A set given as arrays
  (:func:`from_arrays`) has no spec: its identity falls back to its content hash.
- :attr:`Dataset.content_hash` (sha256 over the arrays and the metadata) checks the
  integrity of a stored ``.npz``: a cached or saved file is verified against it on load.

Splits (:data:`BUILTIN_SPLITS`, and ``adaptive``), all built from one base seed with a
distinct stream each:

========================  ==========================================================
``train`` / ``val`` /     The paper's families (section ``sec-sims``): 1,000 / 200 /
``test``                  1,000 draws with R0 > 1.2.
``paper-test``            100 more draws of the same families, a stream of their own:
                          the size of the paper's test split (10 % of its 1,000).
``shifted``               :data:`lsbench.data.families.SHIFTED_RANGES` (later, broader
                          fertility; heavier baseline and senescent mortality).
``grid-251``,             The *test* parameters, sampled on n = 251 and n = 1001:
``grid-1001``             the same functions at another resolution.
``noisy``                 The *test* profiles times smooth multiplicative noise
                          (10 % standard deviation, 6 sine modes), clipped at >= 0.
``near-critical``         Paper families with k rescaled to R0 ~ U(0.9, 1.1): ζ near 0,
                          of either sign.
``adaptive``              2,000 (k̂, μ̂) along the adaptive closed loops of ``sec-adaptive``
                          (``size=20000`` is the paper's set); it runs the closed loop,
                          so it lives with it: :mod:`lsbench.control.adaptive_split`.
========================  ==========================================================

The cache lives under :func:`data_dir` (argument, else ``$LSBENCH_DATA``, else the user
data directory), one file per identity. A cached file is verified against its recorded
content hash on load and rebuilt when missing, unreadable, corrupt, of another
:data:`FORMAT_VERSION` or of another identity.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import zipfile
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import platformdirs
from numpy.typing import ArrayLike, NDArray
from pydantic import BaseModel, ConfigDict, Field

from lsbench.atomic import atomic_path
from lsbench.components import SplitInfo
from lsbench.data.families import (
    NEAR_CRITICAL_R0,
    PAPER_R0_MIN,
    PAPER_RANGES,
    PARAM_NAMES,
    SHIFTED_RANGES,
    FamilySample,
    noisy_profiles,
    profiles_from_params,
    sample_near_critical,
    sample_paper_family,
    sample_shifted_family,
)
from lsbench.errors import InputError, PluginError
from lsbench.grid import AgeGrid, age_grid, as_grid
from lsbench.operators import solve_lotka_sharpe
from lsbench.validation import as_profile

__all__ = [
    "BUILTIN_SPLITS",
    "DATA_ENV",
    "FORMAT_VERSION",
    "GENERATOR_VERSION",
    "Dataset",
    "DatasetSpec",
    "SplitInfo",
    "build_dataset",
    "content_hash",
    "data_dir",
    "from_arrays",
    "labelled",
    "load_dataset",
    "load_split",
    "save_dataset",
    "spec_grid",
    "spec_identity",
    "split_info",
    "split_meta",
    "split_stream",
]

FloatArray = NDArray[np.float64]
DATA_ENV = "LSBENCH_DATA"
# The cache's version: bumped whenever a split's construction or its labels change, even
# in the last bits, so that stale cache files are rebuilt (2: labels from the compiled
# solver). It is not part of any identity.
FORMAT_VERSION = 2
# The version of the generator and label code (the families, the builders below, the
# exact operator that labels): bumped when a split's sampling or labelling changes
# meaning (another distribution, stream, filter or definition of the label), never when
# the labels' last bits move (another CPU, the JIT on or off). Part of every dataset's
# identity, hence of every cell key and checkpoint that names its data.
GENERATOR_VERSION = 1
_IDENTITY_CHARS = 32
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


def _digest(parts: Any) -> str:
    """sha256 (the first 32 hex digits) of ``parts`` as canonical JSON: an identity."""
    text = json.dumps(parts, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:_IDENTITY_CHARS]


@dataclass(frozen=True, eq=False)
class Dataset:
    """A labelled set on one grid; implements :class:`lsbench.approximator.LabelledSet`.

    Shapes: ``a`` (n,); ``k``, ``mu``, ``g`` (B, n); ``zeta``, ``R0`` (B,); ``params``
    (B, p) with column names ``meta["param_names"]`` (p = 0 where none apply).

    ``meta["spec_hash"]``, set by :func:`build_dataset`, is its identity
    (:attr:`spec_hash`); it is saved with the metadata, so a file keeps it.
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

    @property
    def spec_hash(self) -> str:
        """The identity: of the spec that built it, else (no spec) :attr:`content_hash`."""
        recorded = self.meta.get("spec_hash")
        return recorded if isinstance(recorded, str) and recorded else self.content_hash

    def arrays(self) -> dict[str, FloatArray]:
        """The arrays by name (the keys of a saved ``.npz``)."""
        return {name: getattr(self, name) for name in _ARRAYS}

    def subset(self, index: ArrayLike | slice) -> Dataset:
        """The samples at ``index`` (a slice, integer or boolean array), as a new dataset.

        Its identity is a digest of this one's and of the positions picked, in order.
        """
        idx = np.asarray(index) if not isinstance(index, slice) else index
        picked = {name: getattr(self, name)[idx] for name in _ARRAYS if name != "a"}
        positions = np.atleast_1d(np.arange(len(self))[idx]).astype("<i8")
        identity = hashlib.sha256(f"{self.spec_hash}|subset|".encode() + positions.tobytes())
        meta = {**self.meta, "parent": self.spec_hash, "size": int(picked["zeta"].shape[0]),
                "spec_hash": identity.hexdigest()[:_IDENTITY_CHARS]}
        return Dataset(a=self.a, meta=meta, **picked)

    def summary(self) -> dict[str, Any]:
        """Size, grid, hashes and ranges of ζ and R0: what ``lsbench dataset info`` prints."""
        return {
            "split": self.meta.get("split"),
            "size": len(self),
            "n": int(self.a.shape[0]),
            "A": float(self.a[-1]),
            "spec_hash": self.spec_hash,
            "content_hash": self.content_hash,
            "zeta_min": float(self.zeta.min()),
            "zeta_max": float(self.zeta.max()),
            "R0_min": float(self.R0.min()),
            "R0_max": float(self.R0.max()),
            "meta": self.meta,
        }


def labelled(a: FloatArray, k: FloatArray, mu: FloatArray, g: FloatArray,
             params: FloatArray, meta: dict[str, Any]) -> Dataset:
    """A :class:`Dataset` of profiles (B, n) on ``a`` (n,), labelled by the exact operator
    (eq. ``Lotkasharpe``): what every split's builder returns."""
    solution = solve_lotka_sharpe(k, mu, a)
    return Dataset(a=a, k=k, mu=mu, g=g, zeta=solution.zeta, R0=solution.R0,
                   params=params, meta=meta)


def from_arrays(a: ArrayLike, k: ArrayLike, mu: ArrayLike, g: ArrayLike | None = None, *,
                meta: Mapping[str, Any] | None = None) -> Dataset:
    """A dataset from the user's own profiles (B, n), labelled by the exact operator.

    ``g`` defaults to zeros (it does not enter ζ); there are no family parameters.
    No spec defines these arrays, so the set's identity (:attr:`Dataset.spec_hash`)
    falls back to its content hash: labelled on another CPU or with the JIT off, the
    same profiles get labels that differ in the last bits and so another identity.
    """
    grid = as_grid(a)
    k_ = np.atleast_2d(as_profile("k", k, grid.n, nonzero=True))
    mu_ = np.atleast_2d(as_profile("mu", mu, grid.n))
    if k_.shape != mu_.shape:
        raise InputError(f"k has shape {k_.shape} but mu has shape {mu_.shape}",
                         argument="mu", value=mu_.shape)
    g_ = np.zeros_like(k_) if g is None else np.atleast_2d(as_profile("g", g, grid.n))
    return labelled(grid.a, k_, mu_, g_, np.zeros((k_.shape[0], 0)),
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
        """A short digest of the spec and :data:`FORMAT_VERSION` (the cache is named by
        :func:`spec_identity`, which also covers the split's registration)."""
        text = json.dumps({**self.model_dump(), "format": FORMAT_VERSION}, sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


Builder = Callable[[DatasetSpec], Dataset]


def split_stream(seed: int, split: str) -> int:
    """A seed of its own for each split, so that no two splits share draws."""
    words = [int.from_bytes(hashlib.sha256(split.encode()).digest()[:4], "little")]
    return int(np.random.SeedSequence([seed, *words]).generate_state(1)[0])


def split_meta(spec: DatasetSpec, family: str, **extra: Any) -> dict[str, Any]:
    """The metadata of a split's dataset: the spec, the family, the format."""
    return {**spec.model_dump(), "family": family, "param_names": list(PARAM_NAMES),
            "format": FORMAT_VERSION, **extra}


def _from_sample(spec: DatasetSpec, sample: FamilySample, family: str,
                 **extra: Any) -> Dataset:
    return labelled(sample.a, sample.k, sample.mu, sample.g, sample.params,
                     split_meta(spec, family, **extra))


def spec_grid(spec: DatasetSpec) -> AgeGrid:
    """The age grid of ``spec`` (A, n)."""
    return age_grid(spec.A, spec.n)


def _paper(name: str) -> Builder:
    def build(spec: DatasetSpec) -> Dataset:
        sample = sample_paper_family(spec.size, split_stream(spec.seed, name), spec_grid(spec))
        return _from_sample(spec, sample, "paper")
    return build


def _shifted(spec: DatasetSpec) -> Dataset:
    sample = sample_shifted_family(spec.size, split_stream(spec.seed, "shifted"), spec_grid(spec))
    return _from_sample(spec, sample, "shifted", ranges=SHIFTED_RANGES)


def _near_critical(spec: DatasetSpec) -> Dataset:
    sample = sample_near_critical(spec.size, split_stream(spec.seed, "near-critical"),
                                  spec_grid(spec))
    return _from_sample(spec, sample, "near-critical", target_R0=list(NEAR_CRITICAL_R0))


def _test_params(spec: DatasetSpec) -> FloatArray:
    """The test split's parameters (drawn on the default grid, where R0 is filtered)."""
    base = sample_paper_family(spec.size, split_stream(spec.seed, "test"), age_grid(spec.A))
    return base.params


def _regridded(spec: DatasetSpec) -> Dataset:
    grid = spec_grid(spec)
    params = _test_params(spec)
    k, mu, g = profiles_from_params(params, grid)
    return labelled(grid.a, k, mu, g, params, split_meta(spec, "paper", same_params_as="test"))


_NOISE_AMPLITUDE = 0.1
_NOISE_MODES = 6


def _noisy(spec: DatasetSpec) -> Dataset:
    grid = spec_grid(spec)
    params = _test_params(spec)
    k, mu, g = profiles_from_params(params, grid)
    stream = split_stream(spec.seed, "noisy")
    k = noisy_profiles(k, grid, stream, amplitude=_NOISE_AMPLITUDE, modes=_NOISE_MODES)
    mu = noisy_profiles(mu, grid, stream + 1, amplitude=_NOISE_AMPLITUDE, modes=_NOISE_MODES)
    noise = {"amplitude": _NOISE_AMPLITUDE, "modes": _NOISE_MODES, "profiles": ["k", "mu"]}
    return labelled(grid.a, k, mu, g, params,
                     split_meta(spec, "paper", same_params_as="test", noise=noise))


# Registered by lsbench's core plugin through the ``register_splits`` hook, like any
# outside split (the ``adaptive`` split with them, from lsbench.control.adaptive_split:
# it runs the closed loop). The functions below take the splits they may build from
# (a registry's, ``Registry.splits()``, which the ``core`` plugin fills with these),
# always passed: none defaults to these, so a plugin's split is never missed.
# Their options name what each builds from, so that changing a constant changes the
# identity even where GENERATOR_VERSION was not bumped.
_PAPER = {"family": "paper", "ranges": PAPER_RANGES, "r0_min": PAPER_R0_MIN}
_TEST_PARAMS = {**_PAPER, "params_from": "test"}
_NOISE = {"amplitude": _NOISE_AMPLITUDE, "modes": _NOISE_MODES, "profiles": ["k", "mu"]}
BUILTIN_SPLITS: dict[str, SplitInfo] = {
    "train": SplitInfo(1000, _paper("train"), description="paper families (sec-sims)",
                       options={**_PAPER, "stream": "train"}),
    "val": SplitInfo(200, _paper("val"), description="paper families, early stopping",
                     options={**_PAPER, "stream": "val"}),
    "test": SplitInfo(1000, _paper("test"), description="paper families",
                      options={**_PAPER, "stream": "test"}),
    # The paper splits 1,000 families 80/10/10; its residual histogram is of 100 cases.
    "paper-test": SplitInfo(100, _paper("paper-test"),
                            description="paper families, the paper's 100-case test size",
                            options={**_PAPER, "stream": "paper-test"}),
    "shifted": SplitInfo(1000, _shifted, description="shifted parameter ranges",
                         options={**_PAPER, "family": "shifted", "shifted": SHIFTED_RANGES}),
    "grid-251": SplitInfo(1000, _regridded, n=251, description="test functions at n=251",
                          options=_TEST_PARAMS),
    "grid-1001": SplitInfo(1000, _regridded, n=1001, description="test functions at n=1001",
                           options=_TEST_PARAMS),
    "noisy": SplitInfo(1000, _noisy, description="test profiles, smooth 10% noise",
                       options={**_TEST_PARAMS, "noise": _NOISE}),
    "near-critical": SplitInfo(1000, _near_critical, description="R0 in (0.9, 1.1)",
                               options={**_PAPER, "family": "near-critical",
                                        "target_R0": NEAR_CRITICAL_R0}),
}


def _spec(split: str, size: int | None, seed: int, n: int | None, A: float,
          splits: Mapping[str, SplitInfo]) -> DatasetSpec:
    info = split_info(split, splits=splits)
    if info.n is not None and n is not None and n != info.n:
        raise InputError(f"split {split!r} is defined at n = {info.n}, got n = {n}",
                         argument="n", value=n)
    return DatasetSpec(split=split, size=size or info.size, seed=seed,
                       n=info.n or n or 501, A=A)


def split_info(split: str, *, splits: Mapping[str, SplitInfo]) -> SplitInfo:
    """The registration of ``split`` among ``splits`` (:class:`InputError` listing the
    known names when it is not there)."""
    if split not in splits:
        raise InputError(f"unknown split {split!r}; known: {', '.join(sorted(splits))}",
                         argument="split", value=split)
    return splits[split]


def spec_identity(spec: DatasetSpec, info: SplitInfo) -> str:
    """The identity of the dataset of ``spec`` (32 hex digits), from what defines it.

    A digest of canonical JSON: :data:`GENERATOR_VERSION`, the spec (split name, size,
    seed, grid n and A) and the split's registration (``info``: its ``version`` and
    :meth:`SplitInfo.identity_options`). No array enters it, so it is the same on every
    machine and code path.
    """
    try:
        return _digest({"generator": GENERATOR_VERSION, "spec": spec.model_dump(mode="json"),
                        "split": {"version": str(info.version),
                                  "options": info.identity_options()}})
    except (TypeError, ValueError) as exc:  # json.dumps: a value that is not JSON
        raise PluginError(f"split {spec.split!r}: SplitInfo.options must hold JSON values "
                          f"(strings, numbers, lists, dicts): {exc}") from None


def build_dataset(spec: DatasetSpec, *, splits: Mapping[str, SplitInfo]) -> Dataset:
    """Build the dataset of ``spec`` from scratch (no cache) with its split's builder among
    ``splits``; deterministic on one machine and code path. Its ``meta["spec_hash"]`` is
    :func:`spec_identity` of ``spec``."""
    info = split_info(spec.split, splits=splits)
    dataset = info.build(spec)
    if not isinstance(dataset, Dataset):
        raise PluginError(f"split {spec.split!r}: build returned {type(dataset).__name__}, "
                          "not an lsbench.data.datasets.Dataset")
    meta = {**dataset.meta, "spec_hash": spec_identity(spec, info)}
    return Dataset(meta=meta, **dataset.arrays())


def data_dir(directory: str | os.PathLike[str] | None = None) -> Path:
    """The dataset cache: ``directory``, else ``$LSBENCH_DATA``, else the user data dir."""
    if directory is not None:
        return Path(directory)
    env = os.environ.get(DATA_ENV)
    if env:
        # "~/x" is the user's folder, as a shell would read it; "~nouser/x" is refused
        # rather than made a literal "./~nouser" folder.
        expanded = os.path.expanduser(env)
        if expanded.startswith("~"):
            raise InputError(f"{DATA_ENV}={env!r} names the home folder of an unknown user",
                             argument=DATA_ENV, value=env)
        return Path(expanded)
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
        # Opened here, so that the handle is closed when np.load refuses the file (it
        # leaks the one it opens itself).
        with open(source, "rb") as handle, np.load(handle, allow_pickle=False) as data:
            arrays = {name: data[name] for name in _ARRAYS}
            meta = json.loads(str(data["meta"]))
            recorded = str(data["content_hash"])
    except FileNotFoundError:
        raise InputError(f"no dataset at {source}", argument="path", value=str(source)) from None
    # TypeError: an .npy; BadZipFile: a truncated .npz, whose zip directory is cut off.
    except (OSError, ValueError, KeyError, EOFError, TypeError, zipfile.BadZipFile) as exc:
        raise InputError(f"{source} is not a readable lsbench dataset: {exc}",
                         argument="path", value=str(source)) from None
    dataset = Dataset(meta=meta, **arrays)
    if dataset.content_hash != recorded:
        raise InputError(
            f"{source} is corrupt: content hash {dataset.content_hash[:12]}… does not match "
            f"the recorded {recorded[:12]}…", argument="path", value=str(source))
    return dataset


# Cached labels re-solved on load, and how far they may be from the solver's: labels are
# roots to 5e-13 (lsbench.components.ZETA_ATOL), so 1e-10 is no rounding but an edit.
SPOT_CHECKS = 4
SPOT_TOLERANCE = 1e-10


def _labels_agree(dataset: Dataset) -> bool:
    """Whether a few of ``dataset``'s labels, drawn at random, are the exact solver's.

    A cache file's hash proves it is whole, not that it is right: a file rewritten with
    its hash recomputed (labels shifted by 0.01, say) verifies. The samples are drawn
    afresh on each load, so an edit of some labels cannot pick the ones checked.
    """
    size = len(dataset)
    if size == 0:
        return True
    index = np.sort(np.random.default_rng().choice(size, min(SPOT_CHECKS, size),
                                                   replace=False))
    try:
        solution = solve_lotka_sharpe(dataset.k[index], dataset.mu[index], dataset.a)
    except (InputError, ValueError, FloatingPointError):
        return False
    return bool(np.allclose(solution.zeta, dataset.zeta[index], rtol=SPOT_TOLERANCE,
                            atol=SPOT_TOLERANCE, equal_nan=True))


def load_split(split: str, *, size: int | None = None, seed: int = 0, n: int | None = None,
               A: float = 1.0, directory: str | os.PathLike[str] | None = None,
               cache: bool = True, splits: Mapping[str, SplitInfo]) -> Dataset:
    """The dataset of a split, from the cache when it is there and intact, else built.

    ``split`` is looked up in ``splits`` (a registry's, :meth:`Registry.splits
    <lsbench.plugins.Registry.splits>`: the built-in ones, ``adaptive`` and the
    plugins'). ``size`` defaults to the split's, ``n`` to 501 (``grid-*``
    splits fix their own). With ``cache=False`` nothing is read or written.
    """
    spec = _spec(split, size, seed, n, A, splits)
    if not cache:
        return build_dataset(spec, splits=splits)
    identity = spec_identity(spec, split_info(spec.split, splits=splits))
    name = f"{spec.split}-n{spec.n}-{spec.size}-s{spec.seed}-{identity[:16]}.npz"
    path = data_dir(directory) / name
    if path.exists():
        try:
            dataset = load_dataset(path)
            if dataset.meta.get("format") == FORMAT_VERSION and dataset.spec_hash == identity:
                if _labels_agree(dataset):
                    return dataset
                _log.warning("rebuilding %s: its labels disagree with the exact solver",
                             path)
        except InputError as exc:
            _log.warning("rebuilding %s: %s", path, exc)
    dataset = build_dataset(spec, splits=splits)
    save_dataset(dataset, path)
    return dataset


def suite_data_identity(splits_spec: Mapping[str, tuple[str, int | None, int | None]],
                        seed: int, n: int, A: float, *,
                        splits: Mapping[str, SplitInfo]) -> str:
    """The ``dataset_hash`` a suite's cells carry, from its data section alone (nothing
    built): ``splits_spec`` maps each of the suite's split names to (registered split,
    size, n) as the suite gives them.

    The same digest as :func:`lsbench.data.splits.dataset_hash` of the built splits
    (their spec identities, by name), so a results file's claim to a suite's data can be
    checked without labelling it. A split of the ``grid-*`` kind fixes its own ``n``;
    every other takes the suite's.
    """
    digest = hashlib.sha256()
    for name in sorted(splits_spec):
        registered, size, split_n = splits_spec[name]
        info = split_info(registered, splits=splits)
        grid = split_n if split_n is not None else (None if info.n else n)
        identity = spec_identity(_spec(registered, size, seed, grid, A, splits), info)
        digest.update(f"{name}={identity};".encode())
    return digest.hexdigest()[:32]

