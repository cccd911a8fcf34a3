"""Importing a ``results.json`` from someone else's machine (``lsbench import``).

The file is untrusted: it must validate against
:class:`~lsbench.results.records.ResultsFile` (the schema ``lsbench publish`` writes), its
records must all belong to its suite, and each cell must be whole (metric records
only, or exactly one failure record). Anything else is refused before a single cell
is written. Cells are appended one transaction each, like ``lsbench run``'s; cells
already stored are skipped (see :func:`import_results`), so importing twice is
harmless.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from pydantic import ValidationError

from lsbench.errors import InputError, validation_problem
from lsbench.results.records import FailureRecord, MetricRecord, ResultsFile
from lsbench.results.store import Store

__all__ = ["ImportSummary", "import_results", "read_results_file"]

Record = MetricRecord | FailureRecord
# A published suite is far smaller; this bounds what an untrusted file can make us read.
MAX_BYTES = 1 << 30


@dataclass(frozen=True)
class ImportSummary:
    """What an import did: cells appended, cells skipped (already stored), records."""

    suite: str
    imported: int
    skipped: int
    records: int


def read_results_file(path: Path) -> ResultsFile:
    """Parse and validate ``path``; raises :class:`InputError` with a one-line reason."""
    if not path.is_file():
        raise InputError(f"{path}: no such file", argument="results", value=str(path))
    size = path.stat().st_size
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


def import_results(results: ResultsFile, store: Store, *,
                   source: str | Path = "results") -> ImportSummary:
    """Append the cells of ``results`` (from :func:`read_results_file`) to ``store``.

    Nothing is written unless every cell is whole and of the file's suite (else
    :class:`InputError` naming ``source``). A cell whose key is stored as a success
    is skipped, and so is an imported failure of a key stored at all; a stored
    failure is superseded by an imported success (the store keeps both attempts, as
    for a rerun).
    """
    groups = _cells(results, Path(source))
    done = store.completed_keys()
    seen = {r.cell.key() for r in store.records()}
    imported = skipped = 0
    for key, records in groups.items():
        failed = isinstance(records[0], FailureRecord)
        # A failure adds nothing to a key already stored (as a success or a failure).
        if key in done or (failed and key in seen):
            skipped += 1
            continue
        store.write_cell(records)
        imported += 1
    return ImportSummary(results.suite, imported, skipped, len(results.records))
