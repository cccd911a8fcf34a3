"""What a published board folder holds besides its pages, and how it is put in place.

- :func:`refuse_reserved` and :func:`refuse_mixed_datasets`: a suite whose name is one
  :func:`~lsbench.report.publish.publish` writes beside the suites (:data:`RESERVED`),
  or whose records in the store span two datasets (two suite files of one name), is
  refused before anything is written: its board would be overwritten, or would rank
  rows measured on other cases against each other;
- :func:`suite_for` and :func:`suite_text`: the ``suite.json`` that made the records
  (a suite file given, else the shipped suite of that name), checked against them, so
  that ``lsbench reproduce`` of the folder re-runs the same cells;
- :func:`copy_checkpoints`: the checkpoint of every learned row and seed whose folder is
  known (a checkpoint folder given, the records' own ``provenance.checkpoint``, or the
  board's previous ``checkpoints/``), its options checked against the records', copied
  as regular files only (:mod:`lsbench.learned.checkpoint_files`);
- :func:`swap_folder`: the suite's folder is written whole into a temporary folder
  beside it and then put in place by two renames, so that a publish that fails (a full
  disk, ``ulimit -f``) leaves the previous board as it was, never half of each.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from lsbench.errors import InputError
from lsbench.learned.checkpoint_files import MANIFEST, copy_checkpoint, real_folder
from lsbench.storage.labels import checkpoint_folder, spec_datasets
from lsbench.storage.records import FailureRecord, Record
from lsbench.suites import Suite, load_suite, shipped_suites

__all__ = ["CHECKPOINTS", "RESERVED", "SUITE_FILE", "Shipped", "copy_checkpoints",
           "refuse_mixed_datasets", "refuse_reserved", "suite_for", "suite_text",
           "swap_folder"]

SUITE_FILE = "suite.json"
CHECKPOINTS = "checkpoints"
# Names publish gives to what it writes beside the suites' folders (the community board,
# the index page) and the folder it suggests for contributed files: no suite may have one.
RESERVED = frozenset({"community", "contributed", "index.html"})
_MANIFEST_LIMIT = 4 << 20  # bytes of a checkpoint.json read to compare its options


def refuse_reserved(suite: str, source: str) -> None:
    """:class:`InputError` for a suite named as something publish writes beside it."""
    if suite.lower() in RESERVED or suite.lower().endswith((".html", ".htm")):
        raise InputError(f"{source} names a suite {suite!r}, a name publish keeps for its own "
                         f"files ({', '.join(sorted(RESERVED))}, *.html): rename the suite "
                         "and run it again", argument="suite", value=suite, where=source)


def refuse_mixed_datasets(records: Sequence[Record], suite: str, source: str) -> None:
    """:class:`InputError` when ``records`` of ``suite`` name two datasets by their
    specification (records of schema 3 on): two suite files of one name were run into
    one store, and their rows cannot share a board. Older records name data by content,
    which moves with the machine, and are not counted."""
    hashes = sorted(spec_datasets(records))
    if len(hashes) > 1:
        shown = ", ".join(h[:12] for h in hashes)
        raise InputError(f"{source} holds suite {suite!r} on {len(hashes)} datasets "
                         f"(dataset_hash {shown}): two suites of one name with different "
                         "data, whose rows one board cannot rank together; give each suite a "
                         "name of its own, or prune one from the store (lsbench store prune)",
                         argument="suite", value=suite, where=source)


@dataclass
class Shipped:
    """What was found for one suite: its suite and checkpoints, and what was not."""

    suite: Suite | None = None
    notes: list[str] = field(default_factory=list)
    checkpoints: list[tuple[str, int]] = field(default_factory=list)


def _mismatch(suite: Suite, records: Sequence[Record]) -> str | None:
    """Why ``suite`` did not make ``records`` (the first difference), or None."""
    labels = {str(c.label): c for c in suite.configurations()}
    tasks = {t.name: t.model_dump(mode="json") for t in suite.tasks}
    for record in records:
        c = record.cell
        spec = labels.get(c.row_name)
        if spec is None or spec.name != c.approximator:
            return f"it has no configuration {c.row_name!r} of {c.approximator!r}"
        if c.task not in tasks:
            return f"it has no task {c.task!r}"
        recorded = (record.provenance.key_inputs or {}).get("task")
        if recorded is not None and recorded != tasks[c.task]:
            return f"its task {c.task!r} is not the one the records name"
    return None


def suite_for(suite: str, records: Sequence[Record], given: Mapping[str, Suite],
              found: Shipped) -> None:
    """Set ``found.suite`` to the suite that made ``records``: the one ``given`` under
    that name, else the shipped suite of the name; a note says why there is none."""
    candidate = given.get(suite)
    source = "the suite file given"
    if candidate is None and suite in shipped_suites():
        candidate, source = load_suite(suite), f"the shipped suite {suite!r}"
    if candidate is None:
        found.notes.append(f"{suite}: no {SUITE_FILE} written (not a shipped suite): pass "
                           "--suite-file FILE, the file it was run from, so that `lsbench "
                           "reproduce` can re-run the board")
        return
    problem = _mismatch(candidate, records)
    if problem is not None:
        raise InputError(f"{source} did not make the results of suite {suite!r}: {problem}",
                         argument="--suite-file", value=suite)
    found.suite = candidate


def suite_text(suite: Suite) -> str:
    """The suite as the JSON file ``lsbench reproduce`` reads: the fields set, sorted."""
    data = suite.model_dump(mode="json", exclude_defaults=True)
    data.setdefault("name", suite.name)
    return json.dumps(data, indent=2, sort_keys=True, ensure_ascii=False) + "\n"


def _manifest_options(folder: Path) -> dict[str, Any] | None:
    """The options a checkpoint's manifest records, or None when it has none."""
    path = folder / MANIFEST
    try:
        if path.stat().st_size > _MANIFEST_LIMIT:
            return None
        options = json.loads(path.read_text(encoding="utf-8")).get("options")
    except (OSError, ValueError, AttributeError):
        return None
    return options if isinstance(options, dict) else None


def _leaf(row: str, seed: int) -> Path:
    """``<folder>/seed-<seed>``: where a checkpoint directory keeps one (the layout of
    ``lsbench run --reuse-checkpoints DIR``)."""
    return Path(checkpoint_folder(row)) / f"seed-{seed}"


def _candidates(row: str, seed: int, record: Record, given: Path | None,
                previous: Path) -> list[Path]:
    """Where the checkpoint of ``row`` and ``seed`` may be, in order of trust: the folder
    given, the one the record says it was loaded from, the previous board's."""
    found = [given / _leaf(row, seed)] if given is not None else []
    if record.provenance.checkpoint:
        found.append(Path(record.provenance.checkpoint))
    return [*found, previous / _leaf(row, seed)]


def copy_checkpoints(records: Sequence[Record], target: Path, given: Path | None,
                     previous: Path, found: Shipped) -> list[Path]:
    """Copy into ``target/checkpoints/`` the checkpoint of each learned (row, seed) of
    ``records`` that succeeded, from the first of ``given`` (a folder laid out as
    ``--reuse-checkpoints DIR``), the record's ``provenance.checkpoint`` and ``previous``
    (the board's checkpoints of the last publish) that holds it with the records'
    options; returns the files written. The rows without one are noted in ``found``."""
    learned: dict[tuple[str, int], Record] = {}
    for r in records:
        if r.cell.approximator_kind == "learned" and not isinstance(r, FailureRecord):
            learned.setdefault((r.cell.row_name, r.cell.seed), r)
    written: list[Path] = []
    missing = []
    for (row, seed), record in sorted(learned.items()):
        for candidate in _candidates(row, seed, record, given, previous):
            if not real_folder(candidate) or not any(candidate.iterdir()):
                continue
            options = _manifest_options(candidate)
            if options is not None and options != record.provenance.options:
                continue  # trained for another configuration
            destination = target / CHECKPOINTS / _leaf(row, seed)
            names = copy_checkpoint(candidate, destination, mark=True)
            written += [destination / n for n in names]
            found.checkpoints.append((row, seed))
            break
        else:
            missing.append(f"{row} seed {seed}")
    if missing:
        found.notes.append(f"{records[0].cell.suite}: no checkpoint published for "
                           f"{', '.join(missing)}: the store does not know where they are; "
                           "run with --reuse-checkpoints DIR to keep them and publish with "
                           "--checkpoints DIR")
    return written


def swap_folder(staged: Path, folder: Path) -> None:
    """Put the fully written ``staged`` in place of ``folder``: the old one is renamed
    aside, the new one renamed in, the old one deleted. Two renames within one folder:
    a failure between them leaves both whole, the old one under its aside name."""
    aside = folder.with_name(f".{folder.name}.replaced-{os.getpid()}")
    if aside.exists():
        shutil.rmtree(aside)
    exists = os.path.lexists(folder)
    if exists:
        os.rename(folder, aside)
    try:
        os.rename(staged, folder)
    except OSError:
        if exists:
            os.rename(aside, folder)
        raise
    if exists:
        shutil.rmtree(aside, ignore_errors=True)
