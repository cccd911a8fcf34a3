"""The labelled splits of a suite, built by :mod:`lsbench.data.datasets` (cached on disk).

Any object with the :class:`~lsbench.approximator.LabelledSet` attributes works as a
split (tasks read ``a``, ``k``, ``mu``, ``zeta`` and, for closed loops, ``g``);
:func:`build_splits` makes them from a suite's data section,
:class:`~lsbench.suites.SuiteData`.
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping
from functools import lru_cache
from types import MappingProxyType

from lsbench.approximator import LabelledSet, data_identity
from lsbench.components import SplitInfo
from lsbench.data.datasets import BUILTIN_SPLITS, load_split
from lsbench.suites import SuiteData

__all__ = ["build_splits", "dataset_hash"]


@lru_cache(maxsize=4)
def _cached(spec_json: str, cache: bool,
            infos: tuple[tuple[str, SplitInfo], ...]) -> dict[str, LabelledSet]:
    spec = SuiteData.model_validate_json(spec_json)
    splits = dict(infos)

    def grid_size(name: str, n: int | None) -> int | None:
        # The grid-* splits fix their own n; every other split takes the suite's.
        info = splits.get(name)
        return n if n is not None else (None if info is not None and info.n else spec.n)

    return {
        name: load_split(split.split or name, size=split.size, seed=spec.seed,
                         n=grid_size(split.split or name, split.n), A=spec.A, cache=cache,
                         splits=splits)
        for name, split in sorted(spec.splits.items())
    }


def build_splits(spec: SuiteData, *, splits: Mapping[str, SplitInfo] = BUILTIN_SPLITS,
                 cache: bool = True) -> Mapping[str, LabelledSet]:
    """Every split of ``spec`` by name, built from their registrations in ``splits`` (a
    registry's :meth:`~lsbench.plugins.Registry.splits`; default: the built-in ones);
    kept per process so that cells share their data.

    ``cache=False`` neither reads nor writes the on-disk dataset cache.
    """
    wanted = {split.split or name for name, split in spec.splits.items()}
    # Only the registrations this suite uses enter the key (a SplitInfo hashes by value).
    infos = tuple(sorted((name, info) for name, info in splits.items() if name in wanted))
    return MappingProxyType(_cached(spec.model_dump_json(), cache, infos))


def dataset_hash(splits: Mapping[str, LabelledSet]) -> str:
    """The identity of a suite's data (32 hex digits): one hash over the splits' names and
    identities (:func:`~lsbench.approximator.data_identity`), the ``dataset_hash`` of a
    cell key.

    Splits built from a suite are identified by their specification
    (:func:`lsbench.data.datasets.spec_identity`), so the same suite gets the same hash
    on every machine and with the JIT on or off; a set without a ``spec_hash`` enters by
    its content hash.
    """
    digest = hashlib.sha256()
    for name in sorted(splits):
        digest.update(f"{name}={data_identity(splits[name])};".encode())
    return digest.hexdigest()[:32]
