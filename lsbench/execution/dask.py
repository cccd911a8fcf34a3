"""Running a suite's cells on a Dask distributed cluster (``lsbench run --executor dask``).

The cells of one (approximator, seed) form one Dask task, so each fit is done once and
shared by its tasks, as with the local executors; results come back a group at a time
and the runner writes each cell to the store as before, so the store holds the same
records as a local run (timing fields aside). Cells travel pickled: a worker first
loads the run's local plugin files (their module names derive from their paths), then
unpickles its group. A group whose worker dies is retried by Dask and, when it keeps
dying, recorded as failed cell by cell with the reason. Losing the scheduler, or every
worker for :data:`POOL_GRACE_S` seconds, is the cluster's failure, not the cells': the
run stops with :class:`~lsbench.execution.runner.InfrastructureError` and nothing is
stored for the unfinished cells (they run again next time).

Groups are submitted a few at a time, each claimed (the runner's leases) as it is
submitted, so two runs on one store split the cells here too.

Workers outlive runs: each run has an id of its own, and a worker forgets the fits of
any other run before it runs a group (:meth:`~lsbench.execution.fitting.FitCache.begin_run`),
so a second run (``--force`` or not) fits again and records its own fit time. A worker
that leaves the cluster during the run is said through ``on_notice`` (``lsbench run``'s
progress line), with the groups Dask retries elsewhere.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import pickle
import sys
import time
import uuid
from collections.abc import Callable, Iterator, Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from lsbench.errors import InputError
from lsbench.execution.cells import failure_records
from lsbench.execution.limits import check_workers
from lsbench.execution.plan import Cell, group_cells
from lsbench.execution.runner import Claim, InfrastructureError, load_plugins
from lsbench.extras import missing_extra
from lsbench.storage.records import Record

__all__ = ["POOL_GRACE_S", "DaskExecutor"]

_CONNECT_TIMEOUT_S = 10
_POLL_S = 2.0
POOL_GRACE_S = 30.0


def _run_group(fn: Callable[[Cell], list[Record]], payload: bytes,
               plugin_paths: tuple[str, ...], run: str) -> list[tuple[Cell, list[Record]]]:
    from lsbench.execution.fitting import FIT_CACHE

    load_plugins(plugin_paths)
    FIT_CACHE.begin_run(run)
    cells: list[Cell] = pickle.loads(payload)
    return [(cell, fn(cell)) for cell in cells]


class DaskExecutor:
    """Runs cell groups on an existing scheduler (``scheduler``) or on a LocalCluster.

    Without a scheduler address a LocalCluster of ``workers`` worker processes (one
    thread each) is started on 127.0.0.1 for the run and closed after it.
    """

    def __init__(self, scheduler: str | None = None, *, workers: int = 2,
                 plugin_paths: Sequence[str | Path] = (),
                 on_notice: Callable[[str], None] | None = None) -> None:
        check_workers(workers)
        self.scheduler = scheduler
        self.workers = workers
        self.plugin_paths = tuple(str(p) for p in plugin_paths)
        self.on_notice = on_notice
        self.run = ""  # this run's id, set by map()
        self._seen: set[str] = set()

    def _client(self) -> tuple[Any, Any]:
        try:
            from distributed import Client, LocalCluster
        except ImportError as exc:  # distributed is the optional extra [dask]
            missing = missing_extra(exc, "--executor dask")
            if missing is None:
                raise
            raise missing from None
        if self.scheduler is not None:
            try:
                return Client(self.scheduler, timeout=_CONNECT_TIMEOUT_S), None
            except (OSError, ValueError, TypeError) as exc:
                # distributed raises ValueError/TypeError for an address it cannot parse.
                raise InputError(f"cannot reach the Dask scheduler at {self.scheduler!r}: "
                                 f"{exc}", argument="--scheduler",
                                 value=self.scheduler) from None
        with _stdout_to_stderr():
            cluster = LocalCluster(n_workers=self.workers, threads_per_worker=1,
                                   processes=True, host="127.0.0.1", dashboard_address=None)
        return Client(cluster), cluster

    def map(
        self, fn: Callable[[Cell], list[Record]], cells: Sequence[Cell], *,
        claim: Claim | None = None,
    ) -> Iterator[tuple[Cell, list[Record]]]:
        groups = group_cells(cells)
        if not groups:
            return
        self.run = uuid.uuid4().hex
        self._seen = set()
        client, cluster = self._client()
        try:
            yield from self._run(client, fn, groups, claim)
        finally:
            client.close()
            if cluster is not None:
                cluster.close()

    def _run(self, client: Any, fn: Callable[[Cell], list[Record]],
             groups: list[list[Cell]], claim: Claim | None) -> Iterator[
                 tuple[Cell, list[Record]]]:
        from distributed import wait

        queue = list(reversed(groups))
        futures: dict[Any, list[Cell]] = {}
        no_workers_since: float | None = None
        window = 2 * self.workers  # enough to keep every worker busy
        while queue or futures:
            while queue and len(futures) < window:
                group = queue.pop()
                group = claim(group) if claim is not None else group
                if group:
                    future = client.submit(_run_group, fn, pickle.dumps(group),
                                           self.plugin_paths, self.run, pure=False)
                    futures[future] = group
            if not futures:
                continue
            try:
                done, _ = wait(list(futures), timeout=_POLL_S, return_when="FIRST_COMPLETED")
            except TimeoutError:
                done = set()
            except (Exception, asyncio.CancelledError) as exc:
                raise self._lost(client, exc) from None
            for future in done:
                group = futures.pop(future)
                yield from self._collect(client, future, group)
            no_workers_since = self._check_pool(client, no_workers_since)

    def _collect(self, client: Any, future: Any, group: list[Cell]) -> Iterator[
            tuple[Cell, list[Record]]]:
        from distributed.scheduler import KilledWorker

        try:
            yield from future.result()
        except KilledWorker as exc:  # the group's own cells kept killing its workers
            yield from failure_records(group, exc, datetime.now(UTC),
                                       prefix="dask worker failed: ")
        except (Exception, asyncio.CancelledError) as exc:
            if client.status != "running" or _is_comm_error(exc):
                raise self._lost(client, exc) from None
            yield from failure_records(group, exc, datetime.now(UTC),
                                       prefix="dask worker failed: ")

    def _check_pool(self, client: Any, since: float | None) -> float | None:
        """Raise when the scheduler is gone or has had no worker for POOL_GRACE_S."""
        if client.status != "running":
            raise self._lost(client, None)
        try:
            workers = client.scheduler_info().get("workers", {})
        except Exception as exc:
            raise self._lost(client, exc) from None
        self._say_lost(set(workers))
        if workers:
            return None
        now = time.monotonic()
        if since is not None and now - since > POOL_GRACE_S:
            raise InfrastructureError(
                f"the Dask cluster {self._where(client)} has had no worker for "
                f"{POOL_GRACE_S:g} s: the worker pool was lost; the unfinished cells were "
                "not stored and run again next time")
        return since if since is not None else now

    def _say_lost(self, workers: set[str]) -> None:
        """Say, once each, the workers that left the cluster since the last poll."""
        gone = sorted(self._seen - workers)
        self._seen = workers
        if gone and self.on_notice is not None:
            left = len(workers)
            self.on_notice(f"dask: lost worker {', '.join(gone)}; {left} worker"
                           f"{'' if left == 1 else 's'} left, its cells are retried "
                           "on the others")

    def _where(self, client: Any) -> str:
        return self.scheduler or str(getattr(client, "scheduler", None) and
                                     client.scheduler.address)

    def _lost(self, client: Any, exc: BaseException | None) -> InfrastructureError:
        cause = f" ({type(exc).__name__}: {exc})" if exc is not None else ""
        return InfrastructureError(
            f"lost the Dask scheduler {self._where(client)}{cause}; the unfinished cells "
            "were not stored and run again next time")


@contextlib.contextmanager
def _stdout_to_stderr() -> Iterator[None]:
    """Point this process's file descriptor 1 at its stderr while the LocalCluster starts:
    its worker processes inherit it, so that what plugin code prints there reaches this
    command's stderr, never its own output (``lsbench run --format json`` stays JSON).
    Workers on a cluster started elsewhere print to their own terminals or logs."""
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        os.dup2(2, 1)
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)


def _is_comm_error(exc: BaseException) -> bool:
    from distributed.comm.core import CommClosedError

    return isinstance(exc, CommClosedError | OSError | TimeoutError)
