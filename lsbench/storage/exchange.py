"""Importing a ``results.json`` from someone else's machine (``lsbench import``).

The file is untrusted: it must validate against
:class:`~lsbench.storage.records.ResultsFile` (the schema ``lsbench publish`` writes), its
records must all belong to its suite, and each cell must be whole (metric records
only, or exactly one failure record). Nothing in it is taken on trust
(:func:`verify_records`): each record's ``options_hash`` is recomputed from its own
provenance (options and key inputs) and must match, all records share one dataset
identity (one by specification among records of schema 3 and later, one by content
among older ones: a store migrated to spec identity publishes both), the cell key is
computed here (the file carries none), every string is bounded
in length and names hold no control characters, and every value is one its metric can
have (:mod:`lsbench.storage.bounds`: finite and bounded, in its unit's and declared
style's range, per-case arrays as long as the cell's cases, aggregates that their own
per-case values give). Anything else is refused, naming the record's index and field,
before a single cell is written. Cells are appended one
transaction each, like ``lsbench run``'s; cells already stored are skipped (see
:func:`import_results`), so importing twice is harmless.

A file that embeds its suite (``suite_definition`` and ``suite_hash``, as ``lsbench
export`` writes them) is checked against it (:func:`verify_suite`): the hash must be the
definition's, the definition must be named as the file's suite and, for a shipped suite,
be the shipped one, and every record's ``dataset_hash`` must be the data that definition
specifies. A file without a definition names its suite only; ``lsbench publish
--contributed`` refuses it unless the suite is shipped.
"""

from __future__ import annotations

import re
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pydantic import ValidationError

from lsbench.components import MetricSpec
from lsbench.errors import InputError, input_file_problem, validation_problem
from lsbench.storage.bounds import verify_values
from lsbench.storage.labels import dataset_clash, label_clash, spec_datasets
from lsbench.storage.records import (
    SPEC_IDENTITY_SCHEMA,
    FailureRecord,
    MetricRecord,
    Record,
    ResultsFile,
    options_hash,
    suite_hash,
)
from lsbench.storage.store import Store
from lsbench.suites import Suite, load_suite, shipped_suites

if TYPE_CHECKING:
    from lsbench.components import SplitInfo
    from lsbench.plugins import Registry

__all__ = ["ImportSummary", "Installed", "import_results", "read_results_file", "verify_records",
           "verify_suite", "verify_suite_data"]

# A published suite is ~2 MB; this bounds what an untrusted file can make us read.
MAX_BYTES = 64 << 20
# The runner cuts reasons and tracebacks to these; an import may not carry more.
MAX_REASON = 2000
MAX_TRACEBACK = 4000
MAX_STRING = 1000
_FREE_TEXT: dict[tuple[str, ...], int] = {("reason",): MAX_REASON,
                                           ("traceback",): MAX_TRACEBACK}
# Per-case values are long base64 blobs (PerCase validates their alphabet and size);
# the file's own size bounds them.
_LONG_DATA: dict[tuple[str, ...], int] = {("metric", "per_case", "data"): MAX_BYTES}
_CONTROL = re.compile("[\x00-\x1f\x7f-\x9f\u202a-\u202e\u2066-\u2069]")
_CONTROL_IN_TEXT = re.compile("[\x00-\x08\x0b-\x1f\x7f-\x9f\u202a-\u202e\u2066-\u2069]")
_HEX = re.compile(r"^[0-9a-f]{16,64}$")


@dataclass(frozen=True)
class ImportSummary:
    """What an import did: cells appended, cells skipped (already stored), records."""

    suite: str
    imported: int
    skipped: int
    records: int
    import_id: int | None = None  # the store's id of this import (None: nothing written)


def read_results_file(path: Path) -> ResultsFile:
    """Parse and validate ``path``; raises :class:`InputError` with a one-line reason."""
    try:
        if (unreadable := input_file_problem(path)) is not None:
            raise InputError(f"{path}: {unreadable}", argument="results", value=str(path))
        size = path.stat().st_size
    except OSError as exc:
        raise InputError(f"cannot read {path}: {exc.strerror or exc}", argument="results",
                         value=str(path)) from None
    if size > MAX_BYTES:
        raise InputError(f"{path} is {size} bytes, more than a results file may be "
                         f"({MAX_BYTES})", argument="results", value=str(path))
    try:
        data = path.read_bytes()
        # Strict: an untrusted file gets no coercion ("0.0" is not a number).
        return ResultsFile.model_validate_json(data, strict=True)
    except OSError as exc:
        raise InputError(f"cannot read {path}: {exc}", argument="results",
                         value=str(path)) from None
    except ValidationError as exc:
        problem = validation_problem(exc, fallback="the top level")
        if problem.kind == "json_invalid":
            raise InputError(f"{path} is not JSON: {problem.message}", argument="results",
                             value=str(path)) from None
        more = f" ({problem.count} errors; the first)" if problem.count > 1 else ""
        raise InputError(f"{path} does not match the results schema{more}: at "
                         f"{problem.where}: {problem.message}", argument="results",
                         value=str(path), where=problem.where) from None


def _strings(value: Any, where: tuple[str, ...] = ()) -> Iterator[tuple[tuple[str, ...], str]]:
    """Every string in a record's JSON (keys included), with its field path."""
    if isinstance(value, str):
        yield where, value
    elif isinstance(value, dict):
        for key, item in value.items():
            yield (*where, str(key)), str(key)
            yield from _strings(item, (*where, str(key)))
    elif isinstance(value, list | tuple):
        for index, item in enumerate(value):
            yield from _strings(item, (*where, str(index)))


@dataclass(frozen=True)
class Installed:
    """What this installation registers, that an imported row must agree with: each
    approximator's kind and version, each task's version (by registry name)."""

    approximators: Mapping[str, tuple[str, str]]
    tasks: Mapping[str, str]

    @classmethod
    def of(cls, registry: Registry) -> Installed:
        """The approximators and tasks of ``registry`` (a conflicting name is left out)."""
        approximators = {name: (r.cls.kind, str(r.cls.version))
                         for name, r in registry.registrations.items()}
        tasks = {name: str(registry.task(name).version)
                 for name in registry.component_names("task")}
        return cls(approximators, tasks)


def _dotted(version: str) -> tuple[int, ...] | None:
    """``"2.10"`` as (2, 10), or None for a version that is not dotted numbers. By hand:
    packaging is no dependency of lsbench, and its tasks' versions are dotted numbers."""
    parts = version.split(".")
    if not all(p.isdigit() and len(p) <= 9 for p in parts):
        return None
    return tuple(int(p) for p in parts)


def _version_problem(recorded: str, installed: str) -> str | None:
    """Why a row's ``recorded`` version cannot come from a release up to the ``installed``
    one (an older release's rows are fine: their cells have keys of their own)."""
    if recorded == installed:
        return None
    mine, here = _dotted(recorded), _dotted(installed)
    if mine is None or here is None:
        return f"{_quoted(recorded)}, which is not comparable with {installed!r} installed here"
    if mine > here:
        return f"{_quoted(recorded)}, newer than {installed!r} installed here: no release has it"
    return None


def _verify_installed(record: Record, index: int, path: Path, installed: Installed) -> None:
    """A row of an approximator or task installed here has its kind, and a version of a
    release up to the installed one: a kind forged to ``learned`` or a version no release
    has would show on a board as measured."""
    cell = record.cell
    if (known := installed.approximators.get(cell.approximator)) is not None:
        kind, version = known
        if cell.approximator_kind != kind:
            raise _refuse(path, index, "cell.approximator_kind", f"{cell.approximator_kind!r}, "
                          f"but {cell.approximator!r} is a {kind} approximator")
        if (why := _version_problem(cell.approximator_version, version)) is not None:
            raise _refuse(path, index, "cell.approximator_version",
                          f"{why} ({cell.approximator!r})")
    task_version = installed.tasks.get(cell.task)
    if task_version is not None and (
            why := _version_problem(cell.task_version, task_version)) is not None:
        raise _refuse(path, index, "cell.task_version", f"{why} (task {cell.task!r})")


def _quoted(text: str) -> str:
    return repr(text if len(text) <= 40 else text[:40] + "...")


def reference_problem(results: ResultsFile, suite: Suite | None) -> str | None:
    """Why the rows of ``results`` cannot be one suite's, as to its reference: more than
    one reference configuration, or (the suite known) another than the suite's, or the
    suite's reference configuration in a row not marked as the reference."""
    references = sorted({r.cell.row_name for r in results.records if r.cell.reference})
    if len(references) > 1:
        return (f"{len(references)} reference configurations ({', '.join(references)}); a "
                "suite has exactly one")
    if suite is None:
        return None
    if references and references != [suite.reference]:
        return (f"the reference is {references[0]!r}, but suite {suite.name!r} is measured "
                f"against {suite.reference!r}")
    unmarked = next((i for i, r in enumerate(results.records)
                     if r.cell.row_name == suite.reference and not r.cell.reference), None)
    if unmarked is not None:
        return (f"record {unmarked} is of {suite.reference!r}, the reference of suite "
                f"{suite.name!r}, but not marked as the reference")
    return None


def _refuse(path: Path, index: int, field: str, message: str) -> InputError:
    return InputError(f"{path}: record {index}, field {field}: {message}; refusing the file",
                      argument="results", value=str(path), where=f"records.{index}.{field}")


def _verify_strings(record: Record, index: int, path: Path) -> None:
    for where, text in _strings(record.model_dump(mode="json")):
        field = ".".join(where)
        limit = _FREE_TEXT.get(where, _LONG_DATA.get(where, MAX_STRING))
        if len(text) > limit:
            raise _refuse(path, index, field, f"{len(text)} characters, more than {limit}")
        pattern = _CONTROL_IN_TEXT if where in _FREE_TEXT else _CONTROL
        if (bad := pattern.search(text)) is not None:
            raise _refuse(path, index, field, f"holds the control character "
                          f"U+{ord(bad.group()):04X}")


def _verify_options_hash(record: Record, index: int, path: Path) -> None:
    cell, inputs = record.cell, record.provenance.key_inputs or {}
    task = inputs.get("task")
    if not isinstance(task, dict) or task.get("name") != cell.task:
        raise _refuse(path, index, "provenance.key_inputs.task", f"does not name the "
                      f"record's task {cell.task!r}")
    if options_hash(record.provenance.options, inputs) != cell.options_hash:
        raise _refuse(path, index, "cell.options_hash", "does not match the hash of the "
                      "record's own options and key inputs (forged or damaged)")


def _verify_dataset(record: Record, index: int, path: Path,
                    seen: dict[bool, tuple[int, str]]) -> None:
    """One dataset identity per kind (by specification, by content) in one file."""
    cell = record.cell
    if not _HEX.match(cell.dataset_hash):
        raise _refuse(path, index, "cell.dataset_hash", "is not a dataset identity (16 to 64 "
                      "hex digits)")
    by_spec = record.schema_version >= SPEC_IDENTITY_SCHEMA
    first = seen.setdefault(by_spec, (index, cell.dataset_hash))
    if cell.dataset_hash != first[1]:
        raise _refuse(path, index, "cell.dataset_hash", f"differs from record "
                      f"{first[0]}'s: one suite has one dataset")


def _refuse_field(path: Path, field: str, message: str) -> InputError:
    return InputError(f"{path}: field {field}: {message}; refusing the file",
                      argument="results", value=str(path), where=field)


def _first_difference(given: Suite, expected: Suite) -> str:
    """The first top-level field of the suite definition where ``given`` differs."""
    a, b = given.model_dump(mode="json"), expected.model_dump(mode="json")
    return next((key for key in b if a.get(key) != b[key]), "name")


def verify_suite_data(results: ResultsFile, suite: Suite, path: Path, what: str, *,
                      splits: Mapping[str, SplitInfo]) -> None:
    """Refuse a record whose ``dataset_hash`` is not the data ``suite`` specifies
    (:func:`~lsbench.data.datasets.suite_data_identity`); ``what`` says which suite it
    is ("the shipped suite", "the embedded suite"); ``splits`` are the registry's
    (:meth:`~lsbench.plugins.Registry.splits`), a plugin's included. Records of schema 1
    and 2 name their data by content, which no definition gives: they are refused too."""
    from lsbench.data.datasets import suite_data_identity

    data = suite.dataset
    try:
        expected = suite_data_identity({k: (v.split or k, v.size, v.n) for k, v in
                                        data.splits.items()}, data.seed, data.n, data.A,
                                       splits=splits)
    except InputError as exc:  # a split no plugin of this installation registers
        raise _refuse_field(path, "suite_definition.dataset.splits", str(exc)) from None
    for index, record in enumerate(results.records):
        if record.schema_version < SPEC_IDENTITY_SCHEMA:
            raise _refuse(path, index, "schema_version", f"{record.schema_version} names its "
                          f"data by content, which cannot be checked against {what} "
                          f"{suite.name!r}")
        if record.cell.dataset_hash != expected:
            raise _refuse(path, index, "cell.dataset_hash", f"{record.cell.dataset_hash} is "
                          f"not the data of {what} {suite.name!r} ({expected})")


def _verify_definition_strings(definition: Suite, path: Path) -> None:
    """No control character in the embedded definition (its description may break lines)."""
    for where, text in _strings(definition.model_dump(mode="json")):
        pattern = _CONTROL_IN_TEXT if where == ("description",) else _CONTROL
        if (bad := pattern.search(text)) is not None:
            raise _refuse_field(path, ".".join(("suite_definition", *where)),
                                f"holds the control character U+{ord(bad.group()):04X}")


def verify_suite(results: ResultsFile, path: Path, *,
                 splits: Mapping[str, SplitInfo]) -> Suite | None:
    """The suite the records of ``results`` were run from: the embedded definition, once
    verified (see the module doc), else the shipped suite of that name, else ``None``.

    ``splits`` (the registry's, a plugin's included) are the registered splits that the
    definition's data section names.
    """
    definition, claimed = results.suite_definition, results.suite_hash
    if definition is None and claimed is None:
        return load_suite(results.suite) if results.suite in shipped_suites() else None
    if definition is None or claimed is None:
        present, absent = (("suite_hash", "suite_definition") if definition is None
                           else ("suite_definition", "suite_hash"))
        raise _refuse_field(path, absent, f"missing, although {present} is given: an "
                            "export embeds both")
    if (actual := suite_hash(definition)) != claimed:
        raise _refuse_field(path, "suite_hash", f"{claimed} is not the hash of the embedded "
                            f"suite_definition ({actual}): one of them was changed")
    _verify_definition_strings(definition, path)
    if definition.name != results.suite:
        raise _refuse_field(path, "suite_definition.name", f"{definition.name!r} is not the "
                            f"file's suite {results.suite!r}")
    if results.suite in shipped_suites():
        shipped = load_suite(results.suite)
        if definition != shipped:
            field = _first_difference(definition, shipped)
            raise _refuse_field(path, f"suite_definition.{field}", "differs from the shipped "
                                f"suite {results.suite!r} the file names")
    verify_suite_data(results, definition, path, "the embedded suite", splits=splits)
    return definition


def verify_records(results: ResultsFile, path: Path, *,
                   declarations: Mapping[str, Sequence[MetricSpec]],
                   splits: Mapping[str, SplitInfo],
                   installed: Installed | None = None) -> Suite | None:
    """Refuse a file whose records do not prove what they claim (see the module doc).

    ``declarations`` (task name to its declared metrics, from the registry) add each
    metric's declared style and tolerance to the bounds of its values; ``splits`` (the
    registry's) name the data of an embedded suite definition (:func:`verify_suite`);
    ``installed`` (:meth:`Installed.of` the registry) the kinds and versions a row of an
    approximator or task installed here must have. Returns the suite the records were
    run from, when it is known (:func:`verify_suite`).
    """
    datasets: dict[bool, tuple[int, str]] = {}
    for index, record in enumerate(results.records):
        _verify_strings(record, index, path)
        if installed is not None:
            _verify_installed(record, index, path, installed)
        if record.provenance.key_inputs is None:
            raise _refuse(path, index, "provenance.key_inputs", "missing, so the options "
                          "hash cannot be verified (publish the results again with this "
                          "lsbench)")
        else:
            _verify_options_hash(record, index, path)
        _verify_dataset(record, index, path, datasets)
    problem = verify_values(results.records, declarations)
    if problem is not None:
        raise _refuse(path, *problem)
    suite = verify_suite(results, path, splits=splits)
    if (why := reference_problem(results, suite)) is not None:
        raise InputError(f"{path}: {why}; refusing the file", argument="results",
                         value=str(path))
    return suite


def _cells(results: ResultsFile, path: Path) -> dict[str, list[Record]]:
    """The file's records grouped by cell key, each group checked to be one whole cell."""
    groups: dict[str, list[Record]] = {}
    for index, record in enumerate(results.records):
        if record.cell.suite != results.suite:
            raise InputError(f"{path}: record {index} belongs to suite {record.cell.suite!r}, "
                             f"not the file's suite {results.suite!r}", argument="results",
                             value=str(path), where=f"records.{index}")
        groups.setdefault(record.cell.key(), []).append(record)
    for key, records in groups.items():
        if len({r.cell for r in records}) != 1:
            raise InputError(f"{path}: the records of cell {key} disagree about the cell",
                             argument="results", value=str(path), where=f"cell {key}")
        failures = sum(isinstance(r, FailureRecord) for r in records)
        if failures and len(records) != 1:
            raise InputError(f"{path}: cell {key} mixes a failure with other records",
                             argument="results", value=str(path), where=f"cell {key}")
        columns = [r.metric.column for r in records if isinstance(r, MetricRecord)]
        if len(set(columns)) != len(columns):
            raise InputError(f"{path}: cell {key} has a metric twice", argument="results",
                             value=str(path), where=f"cell {key}")
    return groups


def _reference_clash(results: ResultsFile, stored: Sequence[Record]) -> str | None:
    """The file's reference configuration against the one stored for its suite."""
    mine = {r.cell.row_name for r in results.records if r.cell.reference}
    theirs = {r.cell.row_name for r in stored if r.cell.reference}
    if mine and theirs and mine != theirs:
        return (f"its reference is {', '.join(sorted(mine))}, but the store measures suite "
                f"{results.suite!r} against {', '.join(sorted(theirs))}")
    return None


def import_results(results: ResultsFile, store: Store, *, source: str | Path = "results",
                   declarations: Mapping[str, Sequence[MetricSpec]],
                   splits: Mapping[str, SplitInfo],
                   installed: Installed | None = None) -> ImportSummary:
    """Append the cells of ``results`` (from :func:`read_results_file`) to ``store``.

    Nothing is written unless every record verifies (:func:`verify_records`, with the
    tasks' ``declarations``, the registered ``splits`` and what is ``installed``), its
    reference is the one the store holds for the suite, its data is the dataset the store
    holds the suite on (:func:`~lsbench.storage.labels.dataset_clash`), and every cell is
    whole and of the file's suite (else :class:`InputError` naming ``source``). A cell whose key
    is stored as a success is skipped, and so is an imported failure of a key stored at
    all; a stored failure is superseded by an imported success (the store keeps both
    attempts, as for a rerun).
    """
    verify_records(results, Path(source), declarations=declarations, splits=splits,
                   installed=installed)
    groups = _cells(results, Path(source))
    stored = store.records(suite=results.suite)
    clash = dataset_clash(results.suite, stored, spec_datasets(results.records),
                          store=str(store.path), what=f"the file {source}")
    if clash is not None:  # one suite name, one dataset in a store
        raise InputError(f"{source}: {clash}; refusing the file", argument="results",
                         value=str(source))
    clash = label_clash(results.records, before=stored)
    if clash is None:
        clash = _reference_clash(results, stored)
    if clash is not None:
        raise InputError(f"{source}: {clash}; refusing the file", argument="results",
                         value=str(source))
    done = store.completed_keys()
    seen = {r.cell.key() for r in store.records()}
    imported = skipped = 0
    import_id: int | None = None
    for key, records in groups.items():
        failed = isinstance(records[0], FailureRecord)
        # A failure adds nothing to a key already stored (as a success or a failure).
        if key in done or (failed and key in seen):
            skipped += 1
            continue
        if import_id is None:  # noted with its cells, so that `store prune --import` can
            import_id = store.begin_import(str(source), results.suite)  # drop them again
        store.write_cell(records, import_id=import_id)
        imported += 1
    return ImportSummary(results.suite, imported, skipped, len(results.records), import_id)
