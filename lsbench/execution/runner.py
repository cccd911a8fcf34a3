"""The runner: runs a suite's cells on an executor and stores each one as it finishes.

An :class:`Executor` maps :func:`~lsbench.execution.cells.run_cell` over cells
(planned by :func:`~lsbench.execution.plan.expand`) and yields them as they finish;
:func:`run_suite` writes each to the store in one transaction, so an interrupted run
loses only cells in flight. Cells whose key is already stored (latest attempt
succeeded) are skipped unless ``force`` is set: rerunning a suite resumes it. Each
group of cells is claimed in the store (a lease per cell) right before it runs, so two
runs of one suite on one store split its cells. A run whose remaining cells are all
held by other runs waits for them, looking again at each lease's expiry: it runs a
cell itself once the holder's lease lapses, and ends when every cell is stored (or
only cells another run stored as failed remain).
"""

from __future__ import annotations

import contextlib
import inspect
import os
import threading
import time
from collections.abc import Callable, Collection, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

from lsbench.errors import InputError, LsbenchError
from lsbench.execution.cells import lost_records, note_memory_limit, run_cell, with_output
from lsbench.execution.isolation import Lost, run_isolated
from lsbench.execution.limits import (
    check_cell_memory,
    check_cell_timeout,
    check_workers,
    refuse_starved,
)
from lsbench.execution.plan import Cell, group_cells
from lsbench.plugins import get_registry
from lsbench.storage.records import (
    FailureRecord,
    Record,
)
from lsbench.storage.store import LEASE_CAP_FACTOR, Attempt, Holder, Lease, Store, StoreError

__all__ = [
    "LEASE_TTL_ENV",
    "LEASE_TTL_S",
    "Claim",
    "Executor",
    "InfrastructureError",
    "ProcessExecutor",
    "RunSummary",
    "SequentialExecutor",
    "lease_ttl",
    "load_plugins",
    "run_suite",
]

# A lease outlives a crashed holder on another host by at most this; a live runner
# renews its leases every third of it.
LEASE_TTL_S = 120.0
# Overrides LEASE_TTL_S (seconds): shorter on one machine, longer on a cluster whose
# store sits on a slow file system; the tests of concurrent runs use a few seconds.
LEASE_TTL_ENV = "LSBENCH_LEASE_TTL_S"
# A waiting run looks at the store at least this often for cells stored meanwhile.
_MAX_POLL_S = 5.0
# How long a run whose store failed waits for its lease renewals to end (the thread is
# a daemon: one still waiting for the store's lock ends with the process).
_ABANDON_JOIN_S = 0.5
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
    """Runs cells one after another in this process (fitted approximators are shared
    within the run; a later run in this process fits again)."""

    def map(
        self, fn: Callable[[Cell], list[Record]], cells: Sequence[Cell], *,
        claim: Claim | None = None,
    ) -> Iterator[tuple[Cell, list[Record]]]:
        import uuid

        from lsbench.execution.fitting import FIT_CACHE

        FIT_CACHE.begin_run(uuid.uuid4().hex)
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
    refuse_starved(get_registry(plugin_paths))


class ProcessExecutor:
    """Runs cells in ``workers`` child processes (``spawn``ed: no state is inherited).

    The cells of one (approximator, seed) go to one child, in order, so the fit is
    done once and shared by its tasks exactly as in-process. Each cell runs under
    ``cell_timeout`` seconds (none by default; the first cell of a group includes the
    fit). A cell whose child dies (a segfault, ``os._exit``) or that runs past the
    limit is recorded as failed with the reason; the rest of its group runs again in
    a fresh child (fitting again), and every other group is unaffected
    (:func:`lsbench.execution.isolation.run_isolated`).

    ``cell_memory`` caps each child's address space in bytes (``RLIMIT_AS``; none by
    default): a cell whose allocation fails past it is recorded as failed, saying so.
    What a child prints never reaches this process's output; the end of what it printed
    while running a failed cell goes with the failure record, after its traceback.
    Every process a cell starts is killed when its child ends.
    """

    def __init__(self, workers: int = 1, plugin_paths: Sequence[str | Path] = (), *,
                 cell_timeout: float | None = None, cell_memory: int | None = None) -> None:
        self.workers = check_workers(workers)
        check_cell_timeout(cell_timeout)
        self.plugin_paths = tuple(str(p) for p in plugin_paths)
        self.cell_timeout = cell_timeout
        self.cell_memory = check_cell_memory(cell_memory)

    def map(
        self, fn: Callable[[Cell], list[Record]], cells: Sequence[Cell], *,
        claim: Claim | None = None,
    ) -> Iterator[tuple[Cell, list[Record]]]:
        for cell, result in run_isolated(fn, group_cells(cells), workers=self.workers,
                                         timeout=self.cell_timeout, initializer=load_plugins,
                                         initargs=(self.plugin_paths,), claim=claim,
                                         memory=self.cell_memory, annotate=with_output):
            records = lost_records(cell, result) if isinstance(result, Lost) else result
            if self.cell_memory is not None:
                records = note_memory_limit(records, self.cell_memory)
            yield cell, records


def lease_ttl() -> float:
    """The lease TTL in seconds: ``$LSBENCH_LEASE_TTL_S``, else :data:`LEASE_TTL_S`."""
    raw = os.environ.get(LEASE_TTL_ENV)
    if not raw:
        return LEASE_TTL_S
    try:
        ttl = float(raw)
    except ValueError:
        ttl = -1.0
    if not 0.5 <= ttl <= 86_400:
        raise InputError(f"${LEASE_TTL_ENV} is seconds between 0.5 and 86400, got {raw!r}",
                         argument=LEASE_TTL_ENV, value=raw)
    return ttl


@dataclass
class RunSummary:
    """What a run did: cells ran, skipped (already stored) and failed (with reasons).

    ``missing`` lists cells the run was asked for that it leaves neither stored nor
    being computed by a live run, with the reason (for instance held by a runner that
    stopped): they make the run incomplete (exit code 1).
    """

    total: int = 0
    ran: int = 0
    skipped: int = 0
    failures: list[tuple[Cell, str]] = field(default_factory=list)
    wall_time_s: float = 0.0
    by_cell: list[tuple[Cell, str, float]] = field(default_factory=list)
    # Cells computed (or due) that the store refused, with the reason: they run again. The
    # first refusal ends the run; the cells after it say "not run: ..." and its error.
    unstored: list[tuple[Cell, str]] = field(default_factory=list)
    # Cells another run computed and stored while this one waited for them.
    elsewhere: int = 0
    # Cells asked for and at the end neither stored nor in progress, with the reason.
    missing: list[tuple[Cell, str]] = field(default_factory=list)
    # Wall time of the fits this run did, by configuration (board row): part of the wall
    # time of the cell that triggered each fit (by_cell holds the cells' time without it).
    fit_seconds: dict[str, float] = field(default_factory=dict)
    # What the executor lost (a Dask scheduler, the worker pool), if it did.
    lost: str | None = None

    @property
    def failed(self) -> int:
        return len(self.failures)

    @property
    def exit_code(self) -> int:
        """0 when every cell is stored as a success, 1 when any failed or is missing, 2
        when the store refused a cell, 3 when the executor lost its workers."""
        if self.lost is not None:
            return 3
        if self.unstored:
            return 2
        return 1 if self.failures or self.missing else 0


class _Heartbeat:
    """Renews this runner's leases from a thread (with its own connection) while a
    long fit keeps the main loop waiting."""

    def __init__(self, path: Path, holder: Holder, ttl: float,
                 broken: Callable[[], bool] = lambda: False) -> None:
        self.path, self.holder, self.ttl, self.broken = path, holder, ttl, broken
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

    def __exit__(self, kind: type[BaseException] | None, *exc: object) -> None:
        self._stop.set()
        # A renewal may be waiting for a store another program locked: not for that.
        failed = self.broken() or (kind is not None and issubclass(kind, StoreError))
        self._thread.join(_ABANDON_JOIN_S if failed else None)


class _Run:
    """One call of :func:`run_suite`: its cells, store, leases and summary."""

    def __init__(self, cells: Sequence[Cell], store: Store, *, force: bool, ttl: float,
                 on_done: Callable[[Cell, str], None] | None,
                 on_wait: Callable[[str], None] | None) -> None:
        self.store, self.force, self.ttl = store, force, ttl
        self.on_done, self.on_wait = on_done, on_wait
        # A callback with a ``seconds`` parameter is also told the cell's own wall time.
        self._timed = on_done is not None and "seconds" in inspect.signature(on_done).parameters
        self.summary = RunSummary(total=len(cells))
        self.holder = Holder()
        self.refused: set[str] = set()  # keys the store refused (reported as unstored)
        # The first error the store gave: from then on nothing is claimed or computed.
        self.broken: StoreError | None = None
        self.withheld: list[Cell] = []  # cells other runs held at this round's claims
        self.since = store.last_cell_id()  # attempts after it were written during the run
        self._waiting_for = ""

    def refuse(self, exc: StoreError) -> None:
        """Note the store's first error, and say on the progress line that the run stops:
        a store that refused one write (locked by another program, full, read-only) would
        make every later claim and write wait its busy timeout and fail the same way."""
        if self.broken is not None:
            return
        self.broken = exc
        if self.on_wait is not None:
            self.on_wait(f"the store refused a write ({exc}): no more cells are claimed or "
                         "run, and the cells left are reported as not stored")

    def unstored(self, cell: Cell, reason: str, wall: float = 0.0) -> None:
        self.refused.add(cell.key)
        self.summary.unstored.append((cell, reason))
        self.report(cell, "unstored", wall)

    def abandon(self, cells: Sequence[Cell], reason: str | None = None) -> None:
        """Once the store has failed: report each of ``cells`` not yet settled as not
        stored, with ``reason`` (by default, the store's first error)."""
        reason = reason or f"not run: the store refused an earlier write ({self.broken})"
        settled = {c.key for c, _, _ in self.summary.by_cell}
        for cell in cells:
            if cell.key not in settled:
                self.unstored(cell, reason)

    def report(self, cell: Cell, status: str, wall: float = 0.0) -> None:
        self.summary.by_cell.append((cell, status, wall))
        if self._timed:
            timed: Callable[..., None] = self.on_done  # type: ignore[assignment]
            timed(cell, status, seconds=wall)
        elif self.on_done is not None:
            self.on_done(cell, status)

    def claim(self, group: Sequence[Cell]) -> list[Cell]:
        if self.broken is not None:
            return []  # the cells are reported by :meth:`abandon`
        try:
            held = set(self.store.claim([c.key for c in group], self.holder, ttl=self.ttl,
                                        force=self.force,
                                        labels={c.key: c.label() for c in group}))
        except StoreError as exc:
            self.refuse(exc)
            for cell in group:
                self.unstored(cell, f"not run: the store refused to lease it: {exc}")
            return []
        self.withheld += [c for c in group if c.key not in held]
        return [c for c in group if c.key in held]

    def settle(self, cells: Sequence[Cell]) -> list[Cell]:
        """Report the cells other runs stored meanwhile; return the others."""
        latest = self.store.latest_attempts([c.key for c in cells])
        left = []
        for cell in cells:
            attempt = latest.get(cell.key)
            if attempt is not None and self._settled(attempt):
                self._stored_elsewhere(cell, attempt)
            else:
                left.append(cell)
        return left

    def _settled(self, attempt: Attempt) -> bool:
        """Whether a cell's latest attempt is all this run wants of it: written during
        the run (by another one), or a success stored before it (unless ``force``)."""
        return attempt.id > self.since or (attempt.status == "ok" and not self.force)

    def _stored_elsewhere(self, cell: Cell, attempt: Attempt) -> None:
        if attempt.status == "ok":
            self.summary.elsewhere += 1
            self.report(cell, "stored by another run")
            return
        self.summary.failures.append(
            (cell, f"failed in another run on this store: {attempt.reason or 'no reason'}"))
        self.report(cell, "failed in another run")

    def wait(self, cells: Sequence[Cell]) -> list[Cell]:
        """Wait while other runs hold every one of ``cells``; return those still to do
        (some now free to claim) or ``[]`` once every one is stored."""
        while True:
            left = self.settle(cells)
            if not left:
                return []
            leases = {lease.key: lease for lease in self.store.leases([c.key for c in left])}
            held = {k: v for k, v in leases.items() if v.live and v.holder != self.holder.name}
            if len(held) < len(left):
                return left
            self._announce(left, held)
            time.sleep(self._pause(held))

    def _pause(self, held: dict[str, Lease]) -> float:
        now = time.time()
        # Leases are capped at claim; the earliest expiry is when one may lapse.
        soonest = min(min(v.expires for v in held.values()),
                      now + LEASE_CAP_FACTOR * self.ttl)
        return max(0.05, min(soonest - now + 0.05, _MAX_POLL_S, self.ttl / 4))

    def _announce(self, left: Sequence[Cell], held: dict[str, Lease]) -> None:
        holders = sorted({f"{v.host}:{v.pid}" for v in held.values()})
        soonest = min(v.expires for v in held.values())
        first = left[0].label()
        more = f" and {len(left) - 1} more" if len(left) > 1 else ""
        cells = f"{len(left)} cell{'s' if len(left) != 1 else ''}"
        message = (f"waiting for {cells} ({first}{more}) held by another run "
                   f"({', '.join(holders)}); next lease expiry in "
                   f"{max(0.0, soonest - time.time()):.0f} s")
        key = f"{len(left)} {holders}"
        if key != self._waiting_for and self.on_wait is not None:
            self.on_wait(message)
        self._waiting_for = key

    def finish(self, cells: Sequence[Cell]) -> None:
        """Note the cells asked for that are neither stored nor in progress, and why."""
        keys = [c.key for c in cells if c.key not in self.refused]
        latest = self.store.latest_attempts(keys)
        leases = {lease.key: lease for lease in self.store.leases(keys)}
        for cell in cells:
            if cell.key in self.refused:
                continue
            attempt = latest.get(cell.key)
            if attempt is not None and self._settled(attempt):
                continue
            lease = leases.get(cell.key)
            if lease is None or lease.holder == self.holder.name:
                reason = "no run computed it"
            elif lease.live:
                reason = f"still being computed by {lease.host}:{lease.pid}"
            else:
                reason = f"held by a runner that stopped ({lease.host}:{lease.pid})"
            self.summary.missing.append((cell, reason))


def run_suite(
    cells: Sequence[Cell],
    store: Store,
    *,
    executor: Executor | None = None,
    force: bool = False,
    unforced: Collection[str] = (),
    on_done: Callable[[Cell, str], None] | None = None,
    on_wait: Callable[[str], None] | None = None,
) -> RunSummary:
    """Run ``cells`` (skipping stored ones unless ``force``), writing each as it finishes.

    ``unforced`` are the keys of cells that ``force`` leaves as they are when stored (the
    reference a run of chosen approximators adds: its row, not its recomputation).

    ``on_done(cell, status)`` is called once per cell, once it is settled (status
    ``"ok"``, ``"failed"``, ``"skipped"``, ``"stored by another run"``, ``"failed in
    another run"`` or ``"unstored"``: the store refused it): the CLI's progress bar.
    A callback that has a ``seconds`` parameter is called as ``on_done(cell, status,
    seconds=wall)``, with the cell's own wall time (its fit excluded; 0 when it did not
    run here).
    ``on_wait(message)`` says what the run waits for, when it waits.

    Each group of cells is claimed in the store (a lease per cell, of
    :func:`lease_ttl` seconds) right before it runs, so two runs of one suite on one
    store split its cells. Cells other runs hold are waited for once this run has no
    other work: each is run here once its holder's lease lapses, or taken as stored
    by the other run. ``force`` recomputes stored cells and first drops every stale
    lease. The store's first refusal (a write lock another program holds past the busy
    timeout, a full disk) ends the run: nothing more is claimed or computed, ``on_wait``
    is told so, and every cell not settled is in :attr:`RunSummary.unstored` with its
    reason (the store's error, or ``"not run: ..."`` after it). An executor that loses
    its workers ends the run with :attr:`RunSummary.lost` set, and nothing is stored for
    the cells it did not finish. Cells left neither stored nor in progress are in
    :attr:`RunSummary.missing`.
    """
    start = time.perf_counter()
    run = _Run(cells, store, force=force, ttl=lease_ttl(), on_done=on_done, on_wait=on_wait)
    done = set(unforced) & store.completed_keys() if force else store.completed_keys()
    todo = [cell for cell in cells if cell.key not in done]
    for cell in cells:
        if cell.key in done:
            run.summary.skipped += 1
            run.report(cell, "skipped")
    if force:
        store.clear_stale_leases()
    chosen = executor or SequentialExecutor()
    try:
        with _Heartbeat(store.path, run.holder, run.ttl, lambda: run.broken is not None):
            _rounds(run, chosen, todo)
            if run.broken is None:
                run.finish(todo)
            else:  # the first refusal stopped the run: each cell left says why
                run.abandon(todo)
    except InfrastructureError as exc:
        run.summary.lost = str(exc)
    except StoreError as exc:
        # The store broke while waiting or checking: the cells not settled are unstored.
        run.broken = run.broken or exc
        run.abandon(todo, str(exc))
    finally:
        # After a store error, releasing would wait the busy timeout once more to fail
        # the same way: the leases lapse on their own once this process is gone.
        if run.broken is None:
            with contextlib.suppress(StoreError):
                store.release(run.holder)
    run.summary.wall_time_s = time.perf_counter() - start
    return run.summary


def _rounds(run: _Run, executor: Executor, todo: list[Cell]) -> None:
    """Run ``todo`` on ``executor``, then, round after round, what other runs held."""
    pending = todo
    while pending and run.broken is None:
        run.withheld = []
        if "claim" in inspect.signature(executor.map).parameters:
            results = executor.map(run_cell, pending, claim=run.claim)
        else:  # an executor written before leases: claim its cells up front
            results = executor.map(run_cell, run.claim(pending))
        try:
            for cell, records in results:
                _store(cell, records, run)
                if run.broken is not None:
                    break  # computing more would only lose it: the store refuses writes
        finally:
            # Closing the executor's iterator stops its workers (run_isolated kills them).
            close = getattr(results, "close", None)
            if close is not None:
                close()
        pending = run.wait(run.withheld) if run.withheld and run.broken is None else []


def _store(cell: Cell, records: list[Record], run: _Run) -> None:
    summary = run.summary
    fit = records[0].provenance.fit_time_s or 0.0
    wall = records[0].provenance.wall_time_s - fit
    try:
        run.store.write_cell(records)
    except StoreError as exc:
        run.refuse(exc)
        run.unstored(cell, str(exc), wall)
        return
    summary.ran += 1
    if fit:
        row = cell.info.row_name
        summary.fit_seconds[row] = summary.fit_seconds.get(row, 0.0) + fit
    failure = next((r for r in records if isinstance(r, FailureRecord)), None)
    if failure is not None:
        summary.failures.append((cell, failure.reason))
    run.report(cell, "failed" if failure is not None else "ok", wall)
