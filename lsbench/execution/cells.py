"""Running one cell: fit (or reuse the fit), run its task, wrap the metrics as records.

:func:`run_cell` returns the cell's records and never raises for a failure of the
approximator or the task: it returns a :class:`~lsbench.storage.records.FailureRecord`
with the reason. The cell's splits and scenarios are read in the registry it was
expanded in (:attr:`Cell.registry_config`), in whichever process runs it.
"""

from __future__ import annotations

import time
import traceback
from collections.abc import Iterator, Sequence
from datetime import UTC, datetime

from lsbench.data.splits import build_splits
from lsbench.errors import (
    PluginError,
    exception_text,
    interrupt_mark,
    is_plugin_exit,
    safe_text,
)
from lsbench.execution.fitting import FIT_CACHE
from lsbench.execution.isolation import Lost
from lsbench.execution.limits import describe_memory, out_of_memory
from lsbench.execution.plan import Cell
from lsbench.extras import describe_missing
from lsbench.plugins import registry_for
from lsbench.storage.bounds import MAX_SERIES_POINTS, series_points
from lsbench.storage.provenance import environment, providing_distribution
from lsbench.storage.records import (
    FailureRecord,
    Metric,
    MetricRecord,
    Provenance,
    Record,
)
from lsbench.tasks import TaskContext, make_task

__all__ = [
    "failure_records",
    "lost_records",
    "note_memory_limit",
    "run_cell",
    "with_output",
]

_REASON_MAX = 2000
_TRACEBACK_MAX = 4000
_NAME_MAX = 200
# Of a failure's traceback field, what the end of its worker's output may take; and the
# last line of it a lost cell's reason shows (it has no exception to say what happened).
_OUTPUT_MAX = 1500
_LAST_LINE_MAX = 300


def _provenance(cell: Cell, started: datetime, wall: float,
                checkpoint: str | None = None, fit_time_s: float | None = None,
                fit_reused: bool = False) -> Provenance:
    return Provenance(environment=environment(),
                      plugin=providing_distribution(cell.factory.__module__),
                      options=cell.options, key_inputs=cell.key_inputs(),
                      options_in_force=cell.options_in_force(),
                      timestamp=started, wall_time_s=wall, fit_time_s=fit_time_s,
                      checkpoint=checkpoint, fit_reused=fit_reused)


def _failure(cell: Cell, exc: BaseException, started: datetime, wall: float,
             prefix: str = "") -> FailureRecord:
    hint = describe_missing(exc)  # a missing extra names the one to install
    # Sanitised here, where it is recorded, so that every board of it imports back: a
    # plugin's message may hold control characters, megabytes, or a __str__ that raises.
    text = prefix + exception_text(exc, _REASON_MAX) + (f" ({hint})" if hint else "")
    tb = "".join(traceback.format_exception(type(exc), exc, exc.__traceback__))
    return FailureRecord(cell=cell.info, provenance=_provenance(cell, started, wall),
                         error_type=safe_text(type(exc).__name__, _NAME_MAX),
                         reason=safe_text(text, _REASON_MAX),
                         traceback=safe_text(tb, _TRACEBACK_MAX, tail=True))


def _refuse_long_series(cell: Cell, metrics: Sequence[Metric]) -> None:
    """Series are capped where they are recorded, so that every board imports back (the
    import refuses more, :data:`~lsbench.storage.bounds.MAX_SERIES_POINTS`)."""
    for m in metrics:
        if (points := series_points(m.series)) > MAX_SERIES_POINTS:
            raise PluginError(f"task {cell.task.name!r} returned {m.column!r} with series "
                              f"of {points} values in all, more than a metric may hold "
                              f"({MAX_SERIES_POINTS}): record a coarser curve")


def run_cell(cell: Cell) -> list[Record]:
    """Run one cell: fit (or reuse the fit), run the task, wrap its metrics as records.

    Any exception of the approximator or the task becomes one failure record with
    the reason. So does a ``SystemExit`` (any code) or a ``KeyboardInterrupt`` raised by
    that code, which must neither end the run nor set its exit status; the user's Ctrl-C
    (a SIGINT) propagates (:func:`lsbench.errors.is_plugin_exit`).
    """
    started = datetime.now(UTC)
    start = time.perf_counter()
    mark = interrupt_mark()
    try:
        registry = (cell.registry if cell.registry is not None
                    else registry_for(cell.registry_config))
        splits = cell.splits if cell.splits is not None else build_splits(
            cell.suite.dataset, splits=registry.splits(), cache=cell.cache)
        fitted = FIT_CACHE.get(cell, splits)
        if fitted.error is not None:
            return [_failure(cell, fitted.error, started, time.perf_counter() - start,
                             prefix="fit failed: ")]
        assert fitted.approximator is not None
        context = TaskContext(suite=cell.suite, task=cell.task, approximator=cell.approximator,
                              splits=splits, fit_time_s=fitted.fit_time_s,
                              scenarios=registry.scenarios())
        metrics = make_task(cell.task, cell.task_class).run(fitted.approximator, context,
                                                            cell.seed)
        if not metrics or not all(isinstance(m, Metric) for m in metrics):
            raise PluginError(f"task {cell.task.name!r} returned no metrics or a non-Metric")
        names = [m.column for m in metrics]
        if len(set(names)) != len(names):
            raise PluginError(f"task {cell.task.name!r} returned a metric twice")
        _refuse_long_series(cell, metrics)
    except (Exception, SystemExit, KeyboardInterrupt) as exc:
        if not isinstance(exc, Exception) and not is_plugin_exit(exc, mark):
            raise
        return [_failure(cell, exc, started, time.perf_counter() - start)]
    # A numeric approximator's fit is a no-op: there is no fit time to speak of.
    learned = cell.factory.kind == "learned"
    reused = learned and fitted.reused
    fit_time = fitted.take_fit_time() if learned else None
    provenance = _provenance(cell, started, time.perf_counter() - start, fitted.checkpoint,
                             fit_time, fit_reused=reused)
    return [MetricRecord(cell=cell.info, provenance=provenance, metric=m) for m in metrics]


def failure_records(cells: Sequence[Cell], exc: BaseException, started: datetime, *,
                    prefix: str = "") -> Iterator[tuple[Cell, list[Record]]]:
    """Each of ``cells`` as failed with the reason ``exc`` (a group that never ran)."""
    for cell in cells:
        yield cell, [_failure(cell, exc, started, 0.0, prefix=prefix)]


_LOST_TYPES = {"timeout": "TimeoutError", "crash": "WorkerCrash",
               "unpicklable": "PicklingError"}


def _output_section(output: str) -> str:
    return ("[the end of what its worker process printed while running this cell]\n"
            + safe_text(output, _OUTPUT_MAX, tail=True))


def _last_line(output: str) -> str:
    lines = [line for line in output.splitlines() if line.strip()]
    return safe_text(lines[-1], _LAST_LINE_MAX, tail=True) if lines else ""


def lost_records(cell: Cell, lost: Lost) -> list[Record]:
    """The failure record of a cell its worker process did not bring back: the reason,
    with the last line its worker printed; the end of that output as its traceback."""
    said = _last_line(lost.output)
    reason = lost.reason + (f"; its last output: {said!r}" if said else "")
    return [FailureRecord(cell=cell.info, provenance=_provenance(cell, lost.started,
                                                                  lost.wall_time_s),
                          error_type=_LOST_TYPES[lost.cause],
                          reason=safe_text(reason, _REASON_MAX),
                          traceback=_output_section(lost.output) if lost.output else "")]


def with_output(records: list[Record], output: str) -> list[Record]:
    """``records``, with ``output`` (the end of what the cell's worker process printed
    while running it) after the traceback of its failure record; a cell that succeeded
    keeps nothing of it. Both parts are cut to fit the traceback's bound."""
    if not output:
        return records
    section = _output_section(output)
    out: list[Record] = []
    for record in records:
        if isinstance(record, FailureRecord):
            room = _TRACEBACK_MAX - len(section) - 1
            head = safe_text(record.traceback, room, tail=True) if record.traceback else ""
            record = record.model_copy(
                update={"traceback": f"{head}\n{section}" if head else section})
        out.append(record)
    return out


def note_memory_limit(records: list[Record], limit: int) -> list[Record]:
    """``records``, the reason of a failure that ran out of memory saying that the worker
    process had a memory limit of ``limit`` bytes (``--cell-memory``), or that it may
    have, for a worker process that died."""
    out: list[Record] = []
    for record in records:
        if isinstance(record, FailureRecord):
            shown = describe_memory(limit)
            if record.error_type == "MemoryError" or out_of_memory(record.reason):
                note = f" (past the memory limit of its worker process, {shown}, --cell-memory)"
            elif record.error_type == _LOST_TYPES["crash"]:
                note = (f" (its worker process had a memory limit of {shown}, --cell-memory: "
                        "an allocation past it may have ended it)")
            else:
                note = ""
            if note:
                record = record.model_copy(update={
                    "reason": safe_text(record.reason, _REASON_MAX - len(note)) + note})
        out.append(record)
    return out


