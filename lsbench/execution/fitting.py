"""Fitting a cell's approximator once per process, or loading it from a checkpoint.

:class:`FitCache` keeps the fitted approximators of this process by (approximator,
options, data): the tasks of one approximator and seed share one fit. It holds the fits
of one run only (:meth:`FitCache.begin_run`): a long-lived process, such as a Dask
worker, refits for the next run, ``--force`` or not. A checkpoint
directory (``--reuse-checkpoints DIR``) is read and written at
:func:`checkpoint_path`; :func:`check_checkpoint` refuses one trained for another cell.
"""

from __future__ import annotations

import os
import time
from collections import OrderedDict
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import cast

import numpy as np

from lsbench.approximator import (
    Approximator,
    LabelledSet,
    data_identity,
    fit_approximator,
)
from lsbench.errors import InputError, PluginError
from lsbench.execution.plan import Cell
from lsbench.storage.labels import checkpoint_folder
from lsbench.storage.provenance import stable_hash

__all__ = [
    "FIT_CACHE",
    "FitCache",
    "check_checkpoint",
    "checkpoint_folder",
    "checkpoint_leaf",
    "checkpoint_path",
]

@dataclass
class _Fitted:
    approximator: Approximator | None
    fit_time_s: float | None
    error: BaseException | None = None
    checkpoint: str | None = None
    # Whether a cell's records already carry this fit's time: only the first cell that
    # used the fit (the one whose wall time includes it) reports it.
    reported: bool = False

    def take_fit_time(self) -> float | None:
        """The fit's wall time for the first cell that asks, ``None`` afterwards."""
        if self.reported:
            return None
        self.reported = True
        return self.fit_time_s

    @property
    def reused(self) -> bool:
        """Whether a cell asking now runs on a fit an earlier cell made (not a checkpoint)."""
        return self.reported and self.checkpoint is None and self.fit_time_s is not None


def _predates_spec_identity(directory: Path, loaded: Approximator, cell: Cell) -> None:
    """Refuse a checkpoint that names its training set by content only (``train_hash``
    without ``train_spec_hash``): written before spec identity, it cannot be matched."""
    if (getattr(loaded, "train_spec_hash", None) is None
            and getattr(loaded, "train_hash", None) is not None):
        raise InputError(f"checkpoint {directory} predates specification identity: it "
                         "records its training set's content hash only (train_hash), no "
                         "train_spec_hash; re-fit it (delete that folder, or `lsbench fit`)",
                         argument="checkpoint.train_spec_hash", value=str(directory),
                         where=cell.label())


def check_checkpoint(directory: Path, loaded: Approximator, cell: Cell,
                     train_identity: str | None) -> None:
    """Refuse a checkpoint trained for another cell: the first of its approximator
    version, options or training set that differs is named in a one-line error.

    The version is read from ``checkpoint.json`` when the checkpoint has one; the
    training set's identity from the loaded model's ``train_spec_hash`` when it records
    one, compared with ``train_identity`` (:func:`~lsbench.approximator.data_identity`
    of the suite's train split): the identity of a specification, so a checkpoint
    trained on the same spec on another machine or code path is accepted. A checkpoint
    that records only the content ``train_hash`` predates that identity and is refused.
    """
    import json

    version: object = None
    manifest = directory / "checkpoint.json"
    if manifest.is_file():
        try:
            version = json.loads(manifest.read_text(encoding="utf-8")).get("version")
        except (OSError, ValueError, AttributeError):
            version = "unreadable"
    checks: list[tuple[str, object, object]] = [
        ("version", None if version is None else str(version),
         str(cell.info.approximator_version)),
        ("options", loaded.options.model_dump(mode="json"), cell.options),
        ("train_spec_hash", getattr(loaded, "train_spec_hash", None), train_identity),
    ]
    for field_name, got, want in checks:
        if field_name == "train_spec_hash":
            _predates_spec_identity(directory, loaded, cell)
        if got is None and field_name != "options":
            continue  # not recorded by this checkpoint format
        if got != want:
            def shown(v: object) -> str:
                return json.dumps(v, sort_keys=True, default=str)[:120]

            raise InputError(f"checkpoint {directory} does not match the cell: {field_name} "
                             f"is {shown(got)}, the suite needs {shown(want)}",
                             argument=f"checkpoint.{field_name}", value=str(directory),
                             where=cell.label())


def checkpoint_path(directory: str | Path, name: str, seed: int) -> Path:
    """Where ``--reuse-checkpoints DIR`` (and ``lsbench fit --out DIR``) keeps a checkpoint:
    ``DIR/<folder>/seed-<seed>``, the folder :func:`checkpoint_folder` of ``name`` (the
    configuration's label in a sweep)."""
    return Path(directory) / checkpoint_folder(name) / f"seed-{seed}"


def _inside(checkpoint: Path, directory: Path) -> None:
    """Refuse a checkpoint whose path resolves outside ``directory`` (a symbolic link out
    of it): it is neither loaded nor written over."""
    root = Path(os.path.realpath(directory))
    real = Path(os.path.realpath(checkpoint))
    if root not in real.parents:
        raise InputError(f"checkpoint {checkpoint} resolves to {real}, outside the checkpoint "
                         f"folder {directory}: refused (replace the link with a folder)",
                         argument="checkpoint", value=str(checkpoint))


class FitCache:
    """Fitted approximators of this process, by (approximator, options, data).

    The tasks of one approximator and seed share one fit; a fit that failed fails
    each of those cells with the same reason instead of being retried. With a
    checkpoint directory, a learned approximator is loaded from
    ``DIR/<name>/seed-<seed>`` when that exists and saved there after fitting.
    """

    def __init__(self, size: int = 2) -> None:
        self.size = size
        self._entries: OrderedDict[str, _Fitted] = OrderedDict()
        self.run: str | None = None

    def clear(self) -> None:
        self._entries.clear()

    def begin_run(self, run: str) -> None:
        """Serve the cells of run ``run`` (an id unique to it): the fits of any other run
        are forgotten, so a worker that outlives a run never hands its fit to the next."""
        if run != self.run:
            self._entries.clear()
            self.run = run

    def get(self, cell: Cell, splits: Mapping[str, LabelledSet]) -> _Fitted:
        key = stable_hash([cell.info.approximator, cell.info.approximator_version,
                           cell.options, *cell.approximator.key_inputs().values(),
                           cell.info.dataset_hash, str(cell.checkpoint_dir)])
        entry = self._entries.get(key)
        if entry is None:
            entry = self._fit(cell, splits)
            self._entries[key] = entry
            while len(self._entries) > self.size:
                self._entries.popitem(last=False)
        self._entries.move_to_end(key)
        return entry

    def _fit(self, cell: Cell, splits: Mapping[str, LabelledSet]) -> _Fitted:
        cls = cell.factory
        checkpoint = (checkpoint_path(cell.checkpoint_dir, cell.info.row_name, cell.seed)
                      if cell.checkpoint_dir is not None and cls.kind == "learned" else None)
        try:
            train = _training_set(cell, splits)
            if checkpoint is not None and cell.checkpoint_dir is not None:
                _inside(checkpoint, cell.checkpoint_dir)
            if checkpoint is not None and checkpoint.is_dir():
                loaded = _load_checkpoint(cls, checkpoint)
                if loaded is not None:
                    check_checkpoint(checkpoint, loaded, cell,
                                     data_identity(train) if train else None)
                    return _Fitted(loaded, None, checkpoint=str(checkpoint))
            approximator = cls(options=cls.Options(**cell.options))
            dataset = cell.suite.dataset
            val = splits[dataset.val_split] if dataset.val_split else None
            if train is None and cls.kind == "learned":
                raise InputError(f"{cls.name} is learned but the suite has no train_split",
                                 argument="dataset.train_split", value=None)
            start = time.perf_counter()
            if train is not None:
                # Unwrapped: the failure record keeps the plugin's own exception type.
                approximator = fit_approximator(approximator, train, val=val,
                                                extra=cell.approximator.fit)
            elapsed = time.perf_counter() - start
            if not isinstance(approximator, Approximator) or not approximator.is_fitted:
                raise PluginError(f"{cls.name}.fit did not return a fitted approximator")
            if checkpoint is not None:
                approximator.save(checkpoint)
                (checkpoint / _OWN_CHECKPOINT).write_text("written by lsbench run\n")
            return _Fitted(approximator, elapsed)
        except Exception as exc:
            return _Fitted(None, None, exc)


def _training_set(cell: Cell, splits: Mapping[str, LabelledSet]) -> LabelledSet | None:
    """The cases ``cell``'s configuration fits on: its own ``train_split`` or the suite's,
    the first ``train_size`` of them when it sets one (an InputError past the split's end)."""
    spec = cell.approximator
    name = spec.train_split or cell.suite.dataset.train_split
    if not name:
        return None
    train = splits[name]
    if spec.train_size is None:
        return train
    size = int(np.asarray(train.zeta).shape[0])
    subset = getattr(train, "subset", None)
    if spec.train_size > size or subset is None:
        raise InputError(f"approximator {spec.label!r} asks train_size = {spec.train_size} "
                         f"but split {name!r} has {size} cases" if subset is not None else
                         f"approximator {spec.label!r} asks train_size but split {name!r} "
                         "cannot be subset", argument="train_size", value=spec.train_size,
                         where=str(spec.label))
    return cast(LabelledSet, subset(slice(0, spec.train_size)))


FIT_CACHE = FitCache()
# Marks a checkpoint the runner saved itself: when it is corrupt, the runner refits it.
_OWN_CHECKPOINT = ".lsbench-run"


def _load_checkpoint(cls: type[Approximator], checkpoint: Path) -> Approximator | None:
    """The approximator saved in ``checkpoint``, or None to refit over a corrupt one the
    runner wrote; a corrupt checkpoint from elsewhere is a one-line InputError."""
    try:
        return cls.load(checkpoint)
    except Exception as exc:
        if (checkpoint / _OWN_CHECKPOINT).is_file():
            return None  # the runner's own: refit, and the save replaces it atomically
        reason = " ".join(str(exc).split())[:300]
        raise InputError(f"checkpoint {checkpoint} cannot be loaded ({type(exc).__name__}: "
                         f"{reason}); delete that folder to refit it, or pass another "
                         "--reuse-checkpoints DIR", argument="checkpoint",
                         value=str(checkpoint)) from None


def _seed_folders(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.glob("seed-*") if p.is_dir())


def checkpoint_leaf(directory: str | Path, name: str, seed: int | None = None) -> Path:
    """The checkpoint folder to load for approximator ``name`` from ``directory``.

    ``directory`` is either the folder ``lsbench fit NAME --out DIR`` (and ``run
    --reuse-checkpoints DIR``) fills, ``DIR/<name>/seed-<seed>/`` as
    :func:`lsbench.execution.fitting.checkpoint_path` lays it out, or that leaf folder
    itself. ``seed`` (default 0) picks the seed in the first case; given for a folder
    without that seed it is an :class:`InputError` naming the seeds there.
    """
    root = Path(directory)
    leaf = checkpoint_path(root, name, 0 if seed is None else seed)
    if leaf.is_dir():
        return leaf
    seeds = _seed_folders(leaf.parent) if leaf.parent.is_dir() else []
    if seeds or seed is not None:
        there = (f"seeds there: {', '.join(seeds)}" if seeds
                 else f"no {leaf.parent.relative_to(root)}/seed-* folder in it")
        raise InputError(f"--checkpoint {root} has no {leaf.relative_to(root)} ({there}): "
                         "pass --checkpoint-seed N, or the checkpoint's own folder",
                         argument="--checkpoint", value=str(root))
    others = sorted(p.parent.name for p in root.glob("*/seed-*") if p.is_dir())
    if others and root.is_dir():
        raise InputError(f"--checkpoint {root} holds checkpoints of "
                         f"{', '.join(dict.fromkeys(others))}, not of {name}: pass the "
                         "folder of its own fit", argument="--checkpoint", value=str(root))
    return root
