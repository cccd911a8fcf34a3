"""Running a suite's cells on a Dask distributed cluster (``lsbench run --executor dask``).

The cells of one (approximator, seed) form one Dask task, so each fit is done once and
shared by its tasks, as with the local executors; results come back a group at a time
and the runner writes each cell to the store as before, so the store holds the same
records as a local run (timing fields aside). Cells travel pickled: a worker first
loads the run's local plugin files (their module names derive from their paths), then
unpickles its group. A group whose worker dies is retried by Dask and, when it keeps
dying, recorded as failed cell by cell with the reason.
"""

from __future__ import annotations

import pickle
from collections.abc import Callable, Iterator, Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from lsbench.errors import InputError
from lsbench.execution.limits import check_workers
from lsbench.execution.runner import Cell, Record, failure_records, group_cells, load_plugins

__all__ = ["DaskExecutor"]

_CONNECT_TIMEOUT_S = 10


def _run_group(fn: Callable[[Cell], list[Record]], payload: bytes,
               plugin_paths: tuple[str, ...]) -> list[tuple[Cell, list[Record]]]:
    load_plugins(plugin_paths)
    cells: list[Cell] = pickle.loads(payload)
    return [(cell, fn(cell)) for cell in cells]


class DaskExecutor:
    """Runs cell groups on an existing scheduler (``scheduler``) or on a LocalCluster.

    Without a scheduler address a LocalCluster of ``workers`` worker processes (one
    thread each) is started on 127.0.0.1 for the run and closed after it.
    """

    def __init__(self, scheduler: str | None = None, *, workers: int = 2,
                 plugin_paths: Sequence[str | Path] = ()) -> None:
        check_workers(workers)
        self.scheduler = scheduler
        self.workers = workers
        self.plugin_paths = tuple(str(p) for p in plugin_paths)

    def _client(self) -> tuple[Any, Any]:
        try:
            from distributed import Client, LocalCluster
        except ImportError:  # pragma: no cover - distributed is a dependency
            raise InputError("--executor dask needs the distributed package",
                             argument="--executor", value="dask") from None
        if self.scheduler is not None:
            try:
                return Client(self.scheduler, timeout=_CONNECT_TIMEOUT_S), None
            except OSError as exc:
                raise InputError(f"cannot reach the Dask scheduler at {self.scheduler}: {exc}",
                                 argument="--scheduler", value=self.scheduler) from None
        cluster = LocalCluster(n_workers=self.workers, threads_per_worker=1, processes=True,
                               host="127.0.0.1", dashboard_address=None)
        return Client(cluster), cluster

    def map(
        self, fn: Callable[[Cell], list[Record]], cells: Sequence[Cell]
    ) -> Iterator[tuple[Cell, list[Record]]]:
        from distributed import as_completed

        groups = group_cells(cells)
        if not groups:
            return
        client, cluster = self._client()
        try:
            futures = {
                client.submit(_run_group, fn, pickle.dumps(group), self.plugin_paths,
                              pure=False): group
                for group in groups
            }
            for future in as_completed(futures):
                try:
                    results = future.result()
                except Exception as exc:  # a worker that kept dying: KilledWorker, ...
                    yield from failure_records(futures[future], exc, datetime.now(UTC),
                                               prefix="dask worker failed: ")
                    continue
                yield from results
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
