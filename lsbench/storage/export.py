"""``lsbench export``: a suite's latest records as one file to contribute or import.

The file is a :class:`~lsbench.storage.records.ResultsFile` (the schema ``lsbench
import`` and ``lsbench publish --contributed`` verify), with every record's
provenance (hardware, versions, options) and per-case values where the records carry
them. Who ran it is the name of the folder the file is contributed under
(``leaderboards/contributed/<who>/<file>.json``), so the file itself is exactly what
``lsbench import`` reads.
"""

from __future__ import annotations

from pathlib import Path

from lsbench.errors import InputError
from lsbench.storage.records import ResultsFile
from lsbench.storage.store import Store

__all__ = ["export_suite", "write_export"]


def export_suite(store: Store, suite: str) -> ResultsFile:
    """The latest records of ``suite`` in ``store`` as a results file."""
    available = store.suites()
    if suite not in available:
        raise InputError(f"the store {store.path} has no suite {suite!r} (it has "
                         f"{', '.join(available) or 'none'})", argument="--suite", value=suite)
    records = sorted(store.records(suite=suite),
                     key=lambda r: (r.cell.task, r.cell.approximator, r.cell.seed,
                                    getattr(getattr(r, "metric", None), "column", "")))
    return ResultsFile(suite=suite, records=tuple(records))


def write_export(results: ResultsFile, out: Path) -> Path:
    """Write ``results`` to ``out`` (JSON), after checking that it reads back."""
    from lsbench.atomic import write_atomic

    text = results.model_dump_json(indent=2) + "\n"
    ResultsFile.model_validate_json(text, strict=True)
    write_atomic(out, text)
    return out
