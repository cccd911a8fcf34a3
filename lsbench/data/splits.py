"""The labelled splits of a suite, built by :mod:`lsbench.data.datasets` (cached on disk).

Any object with the :class:`~lsbench.approximator.LabelledSet` attributes works as a
split (tasks read ``a``, ``k``, ``mu``, ``zeta`` and, for closed loops, ``g``);
:func:`build_splits` makes them from a suite's data section,
:class:`~lsbench.suites.SuiteData`.
"""

from __future__ import annotations

import hashlib
import signal
import threading
from collections.abc import Collection, Iterator, Mapping
from contextlib import contextmanager
from functools import lru_cache
from types import MappingProxyType

from lsbench.approximator import LabelledSet, data_identity
from lsbench.components import SplitInfo
from lsbench.data.datasets import load_split
from lsbench.errors import PluginError, plugin_call
from lsbench.suites import SuiteData

__all__ = ["build_splits", "dataset_hash", "identities_hash"]


@lru_cache(maxsize=4)
def _cached(spec_json: str, cache: bool, infos: tuple[tuple[str, SplitInfo], ...],
            names: tuple[str, ...] | None = None) -> dict[str, LabelledSet]:
    spec = SuiteData.model_validate_json(spec_json)
    splits = dict(infos)

    def grid_size(name: str, n: int | None) -> int | None:
        # The grid-* splits fix their own n; every other split takes the suite's.
        info = splits.get(name)
        return n if n is not None else (None if info is not None and info.n else spec.n)

    built: dict[str, LabelledSet] = {}
    for name, split in sorted(spec.splits.items()):
        if names is not None and name not in names:
            continue
        registered = split.split or name
        # A plugin's builder raising names its split (a wrong return type is named by
        # build_dataset); a timeout is attributed to the split being built.
        try:
            with plugin_call(f"split {registered!r}", "build"):
                built[name] = load_split(registered, size=split.size, seed=spec.seed,
                                         n=grid_size(registered, split.n), A=spec.A,
                                         cache=cache, splits=splits)
        except _Expired as expired:
            raise PluginError(f"split {registered!r}: building it took longer than "
                              f"{expired.seconds:g} s (--cell-timeout)") from None
    return built


class _Expired(BaseException):
    """The time limit of :func:`build_splits` ran out. A BaseException, so that a plugin's
    ``except Exception`` around its own work cannot swallow it."""

    def __init__(self, seconds: float) -> None:
        super().__init__(seconds)
        self.seconds = seconds


@contextmanager
def _time_limit(seconds: float | None) -> Iterator[None]:
    """Interrupt the builders after ``seconds`` (SIGALRM, so only in the main thread; a
    builder inside one long compiled call is interrupted when it returns to Python).

    Only code that lets the alarm through is bounded so: lsbench's own builders. A
    plugin's builder can ignore SIGALRM or swallow the exception, so a run builds those
    in a worker process that it kills (:mod:`lsbench.execution.split_workers`).
    """
    if (seconds is None or not hasattr(signal, "setitimer")
            or threading.current_thread() is not threading.main_thread()):
        yield
        return

    def expire(signum: int, frame: object) -> None:
        raise _Expired(seconds)

    previous = signal.signal(signal.SIGALRM, expire)
    try:
        # The timer is armed and disarmed inside the try: however short it is, an alarm
        # that fires before the building starts or after it ends is handled here.
        try:
            signal.setitimer(signal.ITIMER_REAL, seconds)
            yield
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0)
    except _Expired:  # between two builders, or around them: no split to name
        raise PluginError(f"building the splits took longer than {seconds:g} s "
                          "(--cell-timeout)") from None
    finally:
        signal.signal(signal.SIGALRM, previous)


def build_splits(spec: SuiteData, *, splits: Mapping[str, SplitInfo],
                 cache: bool = True, timeout: float | None = None,
                 names: Collection[str] | None = None) -> Mapping[str, LabelledSet]:
    """Every split of ``spec`` by name (or those of ``names``, among the suite's split
    names), built from their registrations in ``splits`` (a registry's
    :meth:`~lsbench.plugins.Registry.splits`); kept per process so that cells share
    their data.

    ``cache=False`` neither reads nor writes the on-disk dataset cache. ``timeout``
    (seconds; a run's ``--cell-timeout``) bounds the building in this process, by
    SIGALRM: a builder past it is a :class:`~lsbench.errors.PluginError` naming its
    split, if it lets the alarm through (:func:`_time_limit`).
    """
    chosen = {name: split for name, split in spec.splits.items()
              if names is None or name in names}
    wanted = {split.split or name for name, split in chosen.items()}
    # Only the registrations this suite uses enter the key (a SplitInfo hashes by value).
    infos = tuple(sorted((name, info) for name, info in splits.items() if name in wanted))
    subset = None if names is None else tuple(sorted(chosen))
    with _time_limit(timeout):
        built = _cached(spec.model_dump_json(), cache, infos, subset)
    return MappingProxyType(built)


def dataset_hash(splits: Mapping[str, LabelledSet]) -> str:
    """The identity of a suite's data (32 hex digits): one hash over the splits' names and
    identities (:func:`~lsbench.approximator.data_identity`), the ``dataset_hash`` of a
    cell key.

    Splits built from a suite are identified by their specification
    (:func:`lsbench.data.datasets.spec_identity`), so the same suite gets the same hash
    on every machine and with the JIT on or off; a set without a ``spec_hash`` enters by
    its content hash.
    """
    return identities_hash({name: data_identity(data) for name, data in splits.items()})


def identities_hash(identities: Mapping[str, str]) -> str:
    """:func:`dataset_hash` from each split's identity, by name
    (:func:`~lsbench.approximator.data_identity`): for splits built in another process,
    which sends back only their identities."""
    digest = hashlib.sha256()
    for name in sorted(identities):
        digest.update(f"{name}={identities[name]};".encode())
    return digest.hexdigest()[:32]
