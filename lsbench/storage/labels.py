"""Configuration labels: one label names one configuration, wherever records meet.

A board row is named by its configuration's label (:attr:`CellInfo.row_name`: the
suite's label, else the approximator's name). Two configurations under one label would
be two rows no reader can tell apart, so a run, an import and a publish refuse records
whose label names two configurations (:func:`label_clash`). Likewise one suite name
names one dataset in a store: a run or an import that would add a second is refused
(:func:`dataset_clash`), as a board or publish that meets one is.

A configuration here is what a suite entry sets: the approximator, its options (the
seed aside: the seeds of one row differ in it) and the spec's ``fit`` and
``max_cases``. The same label at another approximator version is the same entry run
again after an upgrade, not a clash (its board rows say which version is which).
"""

from __future__ import annotations

import json
import re
import shlex
from collections.abc import Iterable, Mapping
from typing import Any

from lsbench.storage.provenance import stable_hash
from lsbench.storage.records import SPEC_IDENTITY_SCHEMA, CellInfo, Record

__all__ = ["checkpoint_folder", "configuration", "dataset_clash", "describe_configuration",
           "first_clash", "label_clash", "record_configuration", "spec_datasets"]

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


def spec_datasets(records: Iterable[Record]) -> set[str]:
    """The dataset identities (``dataset_hash``) that ``records`` name by their data's
    specification (record schema 3 on). Older records name data by content, which moves
    with the machine, and are not counted."""
    return {r.cell.dataset_hash for r in records if r.schema_version >= SPEC_IDENTITY_SCHEMA}


def dataset_clash(suite: str, stored: Iterable[Record], new: Iterable[str], *,
                  store: str, what: str) -> str | None:
    """One line when ``new`` (dataset hashes of a run's cells or a file's records, called
    ``what``) names a dataset other than those of the records ``stored`` for ``suite`` in
    ``store``: two suite files of one name, whose rows no board can rank together (two
    references, ranks across the datasets). ``None`` when there is no clash: an empty
    store, or the same data again (a ``--force`` rerun, a resumed run).

    The line tells the three ways on: another store, another suite name, or, when the
    suite's data was changed on purpose, pruning the suite's old results first.
    """
    old = spec_datasets(stored)
    mine = set(new)
    if not old or not mine or mine <= old:
        return None
    shown_old = ", ".join(h[:12] for h in sorted(old))
    shown_new = ", ".join(h[:12] for h in sorted(mine - old))
    prune = shlex.join(["lsbench", "store", "prune", "--suite", suite, "--store", store])
    return (f"the results store {store} holds suite {suite!r} on dataset_hash {shown_old}, "
            f"and {what} is on dataset_hash {shown_new}: two suites of one name with "
            "different data cannot share a board; write to another --store or give the suite "
            "a name of its own, or, if its data was changed on purpose, drop the old results "
            f"first ({prune})")
