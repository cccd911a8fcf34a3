"""``lsbench export``: a suite's latest records as one file to contribute or import.

The file is a :class:`~lsbench.storage.records.ResultsFile` (the schema ``lsbench
import`` and ``lsbench publish --contributed`` verify), with every record's
provenance (hardware, versions, options) and per-case values where the records carry
them. Who ran it is the name of the folder the file is contributed under
(``leaderboards/contributed/<who>/<file>.json``), so the file itself is exactly what
``lsbench import`` reads.

The store keeps no suite definitions, so the suite is named as ``lsbench run`` was
given it: a shipped name or a suite file. Its validated definition and hash are
embedded (``suite_definition``, ``suite_hash``) and checked against the records before
anything is written, as an import checks them (:func:`~lsbench.storage.exchange.verify_suite`).
A bare name that is neither shipped nor a file exports the records alone: such a file
imports, but is no contribution (``publish --contributed`` refuses it).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING

from lsbench.errors import InputError
from lsbench.storage.records import ResultsFile, suite_hash
from lsbench.storage.store import Store
from lsbench.suites import Suite, load_suite, shipped_suites

if TYPE_CHECKING:
    from lsbench.components import SplitInfo

__all__ = ["export_suite", "resolve_suite", "write_export"]


def resolve_suite(given: str) -> Suite | None:
    """The definition ``--suite`` names: a shipped suite, or the suite file at that path
    (:func:`~lsbench.suites.load_suite`, which refuses an invalid one); ``None`` for a
    bare name that is neither, which can only name a suite of the store."""
    looks_like_path = given.endswith(".json") or "/" in given or "\\" in given
    if given in shipped_suites() or looks_like_path or Path(given).is_file():
        return load_suite(given)
    return None


def export_suite(store: Store, suite: str | Suite, *,
                 splits: Mapping[str, SplitInfo]) -> ResultsFile:
    """The latest records of ``suite`` in ``store`` as a results file.

    A :class:`Suite` is embedded with its hash and its records are those of its
    ``name``; the records must be of the data it defines (``splits``: the registered
    splits its data section names), else :class:`InputError`. A plain name exports the
    records alone.
    """
    from lsbench.storage.exchange import verify_suite

    name = suite.name if isinstance(suite, Suite) else suite
    available = store.suites()
    if name not in available:
        named = " (the name in its definition)" if isinstance(suite, Suite) else ""
        raise InputError(f"the store {store.path} has no suite {name!r}{named} (it has "
                         f"{', '.join(available) or 'none'})", argument="--suite", value=name)
    records = sorted(store.records(suite=name),
                     key=lambda r: (r.cell.task, r.cell.approximator, r.cell.seed,
                                    getattr(getattr(r, "metric", None), "column", "")))
    if not isinstance(suite, Suite):
        return ResultsFile(suite=name, records=tuple(records))
    results = ResultsFile(suite=name, suite_hash=suite_hash(suite), suite_definition=suite,
                          records=tuple(records))
    try:
        verify_suite(results, Path(str(store.path)), splits=splits)
    except InputError as exc:
        raise InputError(f"the records of suite {name!r} are not of the suite given: {exc}",
                         argument="--suite", value=name) from None
    return results


def write_export(results: ResultsFile, out: Path) -> Path:
    """Write ``results`` to ``out`` (JSON), after checking that it reads back."""
    from lsbench.atomic import write_atomic

    text = results.model_dump_json(indent=2) + "\n"
    ResultsFile.model_validate_json(text, strict=True)
    write_atomic(out, text)
    return out
