"""Configuration labels: one label names one configuration, wherever records meet.

A board row is named by its configuration's label (:attr:`CellInfo.row_name`: the
suite's label, else the approximator's name). Two configurations under one label would
be two rows no reader can tell apart, so a run, an import and a publish refuse records
whose label names two configurations (:func:`label_clash`).

A configuration here is what a suite entry sets: the approximator, its options (the
seed aside: the seeds of one row differ in it) and the spec's ``fit`` and
``max_cases``. The same label at another approximator version is the same entry run
again after an upgrade, not a clash (its board rows say which version is which).
"""

from __future__ import annotations

import json
import re
from collections.abc import Iterable, Mapping
from typing import Any

from lsbench.storage.provenance import stable_hash
from lsbench.storage.records import CellInfo, Record

__all__ = ["checkpoint_folder", "configuration", "describe_configuration", "first_clash",
           "label_clash", "record_configuration"]

# A registry name (the committed layout, DIR/<name>/seed-<seed>) is one safe component.
_PLAIN = re.compile(r"[a-z0-9][a-z0-9._-]{0,99}")


def checkpoint_folder(label: str) -> str:
    """The folder name of configuration ``label`` under a checkpoint directory.

    A plain name (the registry's name pattern) is its own folder, as ``lsbench fit``
    and the committed checkpoints name them. Any other label (``chebyshev[degree=8]``,
    a grid value holding ``../``) becomes a slug of its safe characters plus a hash of
    the whole label, so that no option value is ever a path component and two labels
    that slug alike stay apart. Here, below the runner, so that publishing a board lays
    its checkpoints out as the runner and ``lsbench reproduce`` read them.
    """
    if _PLAIN.fullmatch(label):
        return label
    slug = re.sub(r"[^a-z0-9]+", "-", label.lower()).strip("-")[:60] or "config"
    return f"{slug}-{stable_hash(label, length=12)}"



def configuration(approximator: str, options: Mapping[str, Any],
                  key_inputs: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The configuration a label names: approximator, options without the seed, and
    the ``fit`` and ``max_cases`` of ``key_inputs`` (when known)."""
    inputs = key_inputs or {}
    return {"approximator": approximator,
            "options": {k: v for k, v in sorted(options.items()) if k != "seed"},
            "fit": inputs.get("fit") or {}, "max_cases": inputs.get("max_cases")}


def record_configuration(record: Record) -> dict[str, Any]:
    """:func:`configuration` of one record (from its cell and provenance)."""
    return configuration(record.cell.approximator, record.provenance.options,
                         record.provenance.key_inputs)


def describe_configuration(config: Mapping[str, Any]) -> str:
    """``chebyshev {"degree": 8}`` (with ``fit`` and ``max_cases`` when set): one line."""
    text = f"{config['approximator']} {json.dumps(config['options'], sort_keys=True)}"
    if config.get("fit"):
        text += f" fit {json.dumps(config['fit'], sort_keys=True)}"
    if config.get("max_cases") is not None:
        text += f" max_cases {config['max_cases']}"
    return text


def label_clash(records: Iterable[Record], *, before: Iterable[Record] = ()) -> str | None:
    """The first label of ``records`` that names two configurations, in one line; ``None``
    when there is none. ``before`` (e.g. a store's records) is read first, so the line
    names its configuration first; clashes within ``before`` alone are not reported."""
    return first_clash(((r.cell, record_configuration(r)) for r in records),
                       before=((r.cell, record_configuration(r)) for r in before))


Entry = tuple[CellInfo, Mapping[str, Any]]


def first_clash(entries: Iterable[Entry], *, before: Iterable[Entry] = ()) -> str | None:
    """:func:`label_clash` of (cell, :func:`configuration`) pairs, e.g. a run's cells."""
    seen: dict[tuple[str, str], dict[str, tuple[str, Mapping[str, Any]]]] = {}
    for new, group in ((False, before), (True, entries)):
        for cell, config in group:
            canonical = json.dumps(config, sort_keys=True, default=str)
            versions = seen.setdefault((cell.suite, cell.row_name), {})
            versions.setdefault(cell.approximator_version, (canonical, config))
            # Another approximator under the label clashes at any version; the same one
            # only with other options at the same version.
            clash = next((first for version, first in versions.items()
                          if first[1]["approximator"] != cell.approximator
                          or (version == cell.approximator_version and first[0] != canonical)),
                         None)
            if clash is not None and new:
                return (f"label {cell.row_name!r} of suite {cell.suite!r} names two "
                        f"configurations: {describe_configuration(clash[1])} and "
                        f"{describe_configuration(config)}")
    return None
