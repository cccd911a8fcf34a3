"""The runner: runs a suite's cells on an executor and stores each one as it finishes.

An :class:`Executor` maps :func:`~lsbench.execution.cells.run_cell` over cells
(planned by :func:`~lsbench.execution.plan.expand`) and yields them as they finish;
:func:`run_suite` writes each to the store in one transaction, so an interrupted run
loses only cells in flight. Cells whose key is already stored (latest attempt
succeeded) are skipped unless ``force`` is set: rerunning a suite resumes it. Each
group of cells is claimed in the store (a lease per cell) right before it runs, so two
runs of one suite on one store split its cells.
"""

from __future__ import annotations

import contextlib
import inspect
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

from lsbench.errors import LsbenchError
from lsbench.execution.cells import lost_records, run_cell
from lsbench.execution.isolation import Lost, run_isolated
from lsbench.execution.limits import check_cell_timeout, check_workers
from lsbench.execution.plan import Cell, Record, group_cells
from lsbench.plugins import get_registry
from lsbench.storage.records import (
    FailureRecord,
)
from lsbench.storage.store import Holder, Store, StoreError

__all__ = [
    "LEASE_TTL_S",
    "Claim",
    "Executor",
    "InfrastructureError",
    "ProcessExecutor",
    "RunSummary",
    "SequentialExecutor",
    "load_plugins",
    "run_suite",
]

# A lease outlives a crashed holder on another host by at most this; a live runner
# renews its leases every third of it.
LEASE_TTL_S = 120.0
# Called with a group of cells just before it runs; returns those this runner may
# compute (the others are done or being computed by another run).
Claim = Callable[[Sequence["Cell"]], list["Cell"]]


class InfrastructureError(LsbenchError):
    """The machinery lost its workers (a Dask scheduler or worker pool), not a cell."""


class Executor(Protocol):
    """Runs cells; yields each ``(cell, records)`` as soon as it finishes (any order).

    ``claim``, when given, is called with each group of cells (:func:`group_cells`)
    right before the group runs, and only the cells it returns run. An executor
    raises :class:`InfrastructureError` when it loses the means to run cells.
    """

    def map(
        self, fn: Callable[[Cell], list[Record]], cells: Sequence[Cell], *,
        claim: Claim | None = None,
    ) -> Iterator[tuple[Cell, list[Record]]]: ...


class SequentialExecutor:
    """Runs cells one after another in this process (fitted approximators are shared)."""

    def map(
        self, fn: Callable[[Cell], list[Record]], cells: Sequence[Cell], *,
        claim: Claim | None = None,
    ) -> Iterator[tuple[Cell, list[Record]]]:
        for group in group_cells(cells):
            for cell in claim(group) if claim is not None else group:
                yield cell, fn(cell)


def load_plugins(plugin_paths: tuple[str, ...]) -> None:
    """Load a run's local plugin files in a worker process.

    Local plugin files get the same module names in every process (they derive from
    the path), so the cells' approximator and task classes unpickle in the workers.
    The tasks, splits and scenarios are collected here too, before any cell's clock
    starts (a cell's time limit covers the cell, not the worker's start).
    """
    get_registry(plugin_paths).load_components()


class ProcessExecutor:
    """Runs cells in ``workers`` child processes (``spawn``ed: no state is inherited).

    The cells of one (approximator, seed) go to one child, in order, so the fit is
    done once and shared by its tasks exactly as in-process. Each cell runs under
    ``cell_timeout`` seconds (none by default; the first cell of a group includes the
    fit). A cell whose child dies (a segfault, ``os._exit``) or that runs past the
    limit is recorded as failed with the reason; the rest of its group runs again in
    a fresh child (fitting again), and every other group is unaffected
    (:func:`lsbench.execution.isolation.run_isolated`).
    """

    def __init__(self, workers: int = 1, plugin_paths: Sequence[str | Path] = (), *,
                 cell_timeout: float | None = None) -> None:
        self.workers = check_workers(workers)
        check_cell_timeout(cell_timeout)
        self.plugin_paths = tuple(str(p) for p in plugin_paths)
        self.cell_timeout = cell_timeout

    def map(
        self, fn: Callable[[Cell], list[Record]], cells: Sequence[Cell], *,
        claim: Claim | None = None,
    ) -> Iterator[tuple[Cell, list[Record]]]:
        for cell, result in run_isolated(fn, group_cells(cells), workers=self.workers,
                                         timeout=self.cell_timeout, initializer=load_plugins,
                                         initargs=(self.plugin_paths,), claim=claim):
            yield cell, (lost_records(cell, result) if isinstance(result, Lost) else result)


@dataclass
class RunSummary:
    """What a run did: cells ran, skipped (already stored) and failed (with reasons)."""

    total: int = 0
    ran: int = 0
    skipped: int = 0
    failures: list[tuple[Cell, str]] = field(default_factory=list)
    wall_time_s: float = 0.0
    by_cell: list[tuple[Cell, str, float]] = field(default_factory=list)
    # Cells computed (or due) that the store refused, with the reason: they run again.
    unstored: list[tuple[Cell, str]] = field(default_factory=list)
    # Cells another run was computing (its lease was live): left to it.
    elsewhere: int = 0
    # What the executor lost (a Dask scheduler, the worker pool), if it did.
    lost: str | None = None

    @property
    def failed(self) -> int:
        return len(self.failures)

    @property
    def exit_code(self) -> int:
        """0 when every cell is stored as a success, 1 when any failed, 2 when the store
        refused a cell, 3 when the executor lost its workers."""
        if self.lost is not None:
            return 3
        if self.unstored:
            return 2
        return 1 if self.failures else 0


class _Heartbeat:
    """Renews this runner's leases from a thread (with its own connection) while a
    long fit keeps the main loop waiting."""

    def __init__(self, path: Path, holder: Holder, ttl: float) -> None:
        self.path, self.holder, self.ttl = path, holder, ttl
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._beat, name="lsbench-leases", daemon=True)

    def _beat(self) -> None:
        while not self._stop.wait(self.ttl / 3):
            try:
                with Store(self.path) as store:
                    store.renew(self.holder, ttl=self.ttl)
            except LsbenchError:
                pass  # the main loop meets the same store error and reports it

    def __enter__(self) -> _Heartbeat:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()


def run_suite(
    cells: Sequence[Cell],
    store: Store,
    *,
    executor: Executor | None = None,
    force: bool = False,
    on_done: Callable[[Cell, str], None] | None = None,
) -> RunSummary:
    """Run ``cells`` (skipping stored ones unless ``force``), writing each as it finishes.

    ``on_done(cell, status)`` is called after each cell is stored (status ``"ok"``,
    ``"failed"``, ``"skipped"``, ``"elsewhere"``: another run holds its lease, or
    ``"unstored"``: the store refused it): the CLI's progress bar.

    Each group of cells is claimed in the store (a lease per cell) right before it
    runs, so two runs of one suite on one store split its cells. A cell the store
    refuses is reported in :attr:`RunSummary.unstored` and the run goes on; an
    executor that loses its workers ends the run with :attr:`RunSummary.lost` set,
    and nothing is stored for the cells it did not finish.
    """
    start = time.perf_counter()
    summary = RunSummary(total=len(cells))
    done = set() if force else store.completed_keys()
    todo = [cell for cell in cells if cell.key not in done]

    def report(cell: Cell, status: str, wall: float = 0.0) -> None:
        summary.by_cell.append((cell, status, wall))
        if on_done is not None:
            on_done(cell, status)

    for cell in cells:
        if cell.key in done:
            summary.skipped += 1
            report(cell, "skipped")
    holder = Holder()

    def claim(group: Sequence[Cell]) -> list[Cell]:
        try:
            held = set(store.claim([c.key for c in group], holder, ttl=LEASE_TTL_S,
                                   force=force))
        except StoreError as exc:
            for cell in group:
                summary.unstored.append((cell, str(exc)))
                report(cell, "unstored")
            return []
        for cell in group:
            if cell.key not in held:
                summary.elsewhere += 1
                report(cell, "elsewhere")
        return [c for c in group if c.key in held]

    chosen = executor or SequentialExecutor()
    try:
        with _Heartbeat(store.path, holder, LEASE_TTL_S):
            if "claim" in inspect.signature(chosen.map).parameters:
                results = chosen.map(run_cell, todo, claim=claim)
            else:  # an executor written before leases: claim its cells up front
                results = chosen.map(run_cell, claim(todo))
            for cell, records in results:
                _store(cell, records, store, summary, report)
    except InfrastructureError as exc:
        summary.lost = str(exc)
    finally:
        # On a store error the leases lapse on their own once this process is gone.
        with contextlib.suppress(StoreError):
            store.release(holder)
    summary.wall_time_s = time.perf_counter() - start
    return summary


def _store(cell: Cell, records: list[Record], store: Store, summary: RunSummary,
           report: Callable[[Cell, str, float], None]) -> None:
    wall = records[0].provenance.wall_time_s
    try:
        store.write_cell(records)
    except StoreError as exc:
        summary.unstored.append((cell, str(exc)))
        report(cell, "unstored", wall)
        return
    summary.ran += 1
    failure = next((r for r in records if isinstance(r, FailureRecord)), None)
    if failure is not None:
        summary.failures.append((cell, failure.reason))
    report(cell, "failed" if failure is not None else "ok", wall)
