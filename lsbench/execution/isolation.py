"""Work in child processes that a misbehaving plugin cannot take down with it.

:func:`run_isolated` maps a function over *groups* of items (for the runner: the
cells of one approximator and seed, which share one fit) in at most ``workers``
``spawn``ed child processes. Each child reports every item as it starts and as it
finishes, over its own pipe, so the parent always knows which item is in flight.
When a child dies (a segfault, ``os._exit``, the kernel's OOM killer) or an item
runs past ``timeout`` seconds (the child is then killed), only the item in flight
is lost: it comes back as a :class:`Lost` with the reason, and the rest of its
group runs again in a fresh child. Children are reused from group to group, so a
healthy run pays the process start-up once per worker, not once per group.

Children die with their parent, whatever kills it and whatever they are doing (a
fit included): on Linux the kernel sends them ``SIGKILL`` when the parent dies
(``PR_SET_PDEATHSIG``), and everywhere a watchdog thread in each child exits it
within :data:`PARENT_POLL_S` seconds of the parent's death.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import math
import multiprocessing
import os
import pickle
import signal
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from multiprocessing.connection import Connection, wait
from multiprocessing.process import BaseProcess
from typing import Any, Generic, Literal, TypeVar

from lsbench.execution.limits import check_cell_timeout, check_workers

__all__ = ["DEFAULT_START_TIMEOUT", "PARENT_POLL_S", "Lost", "run_isolated"]

T = TypeVar("T")
R = TypeVar("R")
# A child imports numpy, torch and the plugins before its first item.
DEFAULT_START_TIMEOUT = 120.0
_STOP_GRACE_S = 5.0
PARENT_POLL_S = 0.5
_PR_SET_PDEATHSIG = 1


@dataclass(frozen=True)
class Lost:
    """An item that produced no result, and why.

    ``cause`` is ``"timeout"`` (it ran past the limit and its child was killed),
    ``"crash"`` (its child died while running it, or failed to start) or
    ``"unpicklable"`` (it could not be sent to a child); ``wall_time_s`` is how long
    it ran before that was noticed.
    """

    cause: Literal["timeout", "crash", "unpicklable"]
    reason: str
    started: datetime
    wall_time_s: float


def _exit_description(code: int | None) -> str:
    if code is None:
        return "is unresponsive"
    if code < 0:
        try:
            return f"was killed by signal {signal.Signals(-code).name}"
        except ValueError:
            return f"was killed by signal {-code}"
    return f"exited with code {code}"


def _die_with_parent(parent: int) -> None:
    """Exit this child when process ``parent`` dies (kernel signal, then a watchdog)."""
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)

    def watch() -> None:
        # Also covers the parent dying before prctl ran (we are then re-parented).
        while os.getppid() == parent:
            time.sleep(PARENT_POLL_S)
        os._exit(70)

    threading.Thread(target=watch, name="lsbench-parent-watch", daemon=True).start()


def _child_main(conn: Connection, fn: Callable[[Any], Any],
                initializer: Callable[..., object] | None, initargs: tuple[Any, ...],
                parent: int | None = None) -> None:
    # Ctrl-C reaches the whole process group; the parent alone decides what stops.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if parent is not None:
        _die_with_parent(parent)
    try:
        if initializer is not None:
            initializer(*initargs)
    except Exception as exc:
        conn.send(("broken", f"{type(exc).__name__}: {exc}"))
        return
    try:
        conn.send(("ready",))
        _serve(conn, fn)
    except (EOFError, BrokenPipeError, ConnectionResetError):
        pass  # the parent is gone: nobody wants the results


def _serve(conn: Connection, fn: Callable[[Any], Any]) -> None:
    while True:
        blob = conn.recv()
        if blob is None:
            return
        try:
            items = pickle.loads(blob)
        except Exception as exc:
            conn.send(("unloadable", f"{type(exc).__name__}: {exc}"))
            continue
        for index, item in enumerate(items):
            conn.send(("start", index))
            result = fn(item)
            try:
                conn.send(("done", index, result))
            except (pickle.PicklingError, TypeError, AttributeError) as exc:
                conn.send(("unsendable", index, f"{type(exc).__name__}: {exc}"))
        conn.send(("idle",))


@dataclass
class _Worker(Generic[T]):
    process: BaseProcess
    conn: Connection
    spawned: float
    ready: bool = False
    group: list[T] = field(default_factory=list)
    finished: int = 0  # items of `group` that came back
    started_at: float | None = None  # monotonic start of the item in flight
    started_wall: datetime | None = None
    waiting_since: float = 0.0  # monotonic time the group was sent or an item came back

    def in_flight(self) -> T | None:
        return self.group[self.finished] if self.started_at is not None else None

    def kill(self) -> None:
        if self.process.is_alive():
            self.process.kill()
        self.process.join()
        self.conn.close()


class _Pool(Generic[T, R]):
    def __init__(self, fn: Callable[[T], R], workers: int, timeout: float | None,
                 start_timeout: float, initializer: Callable[..., object] | None,
                 initargs: tuple[Any, ...],
                 claim: Callable[[list[T]], list[T]] | None = None) -> None:
        self.fn = fn
        self.size = workers
        self.timeout = timeout
        self.start_timeout = start_timeout
        self.initializer = initializer
        self.initargs = initargs
        self.claim = claim
        self.context = multiprocessing.get_context("spawn")
        self.workers: list[_Worker[T]] = []
        self.pending: deque[list[T]] = deque()

    # -- worker lifetime -------------------------------------------------------

    def _spawn(self, group: list[T]) -> None:
        parent, child = self.context.Pipe(duplex=True)
        process = self.context.Process(target=_child_main, daemon=True,
                                       args=(child, self.fn, self.initializer, self.initargs,
                                             os.getpid()))
        process.start()
        child.close()  # so that the parent sees EOF when the child dies
        self.workers.append(_Worker(process, parent, time.monotonic(), group=group))

    def _retire(self, worker: _Worker[T]) -> None:
        worker.kill()
        self.workers.remove(worker)

    def _lose(self, item: T, cause: Literal["timeout", "crash", "unpicklable"], reason: str,
              worker: _Worker[T] | None = None) -> tuple[T, Lost]:
        started = (worker.started_wall if worker is not None and worker.started_wall
                   else datetime.now(UTC))
        began = worker.started_at if worker is not None and worker.started_at else None
        wall = time.monotonic() - began if began is not None else 0.0
        return item, Lost(cause, reason, started, wall)

    def _send(self, worker: _Worker[T]) -> Iterator[tuple[T, Lost]]:
        """Hand a ready worker its group; a group that does not pickle is lost whole."""
        try:
            blob = pickle.dumps(worker.group)
        except Exception as exc:
            reason = f"cannot be sent to a worker process: {type(exc).__name__}: {exc}"
            for item in worker.group:
                yield self._lose(item, "unpicklable", reason)
            worker.group, worker.finished = [], 0
            return
        try:
            worker.conn.send(blob)
            worker.waiting_since = time.monotonic()
        except OSError:
            pass  # it died: the sentinel says so on the next turn

    # -- the event loop ----------------------------------------------------------

    def run(self, groups: Sequence[Sequence[T]]) -> Iterator[tuple[T, R | Lost]]:
        self.pending.extend(list(g) for g in groups if g)
        try:
            while self.pending or any(w.group for w in self.workers):
                yield from self._assign()
                if not any(w.group for w in self.workers):
                    # Nothing in flight (claim withheld the groups, or one did not
                    # pickle): hand out the rest, or end; no worker will report.
                    continue
                self._wait()
                for worker in list(self.workers):
                    yield from self._service(worker)
            self._stop()
        finally:
            for worker in list(self.workers):
                self._retire(worker)

    def _next_group(self) -> list[T] | None:
        """The next pending group, less what ``claim`` withholds (None: nothing left)."""
        while self.pending:
            group = self.pending.popleft()
            if self.claim is not None:
                group = self.claim(group)
            if group:
                return group
        return None

    def _assign(self) -> Iterator[tuple[T, Lost]]:
        for worker in self.workers:
            if worker.ready and not worker.group and self.pending:
                group = self._next_group()
                if group is None:
                    break
                worker.group, worker.finished = group, 0
                yield from self._send(worker)
        while len(self.workers) < self.size and self.pending:
            group = self._next_group()
            if group is None:
                break
            self._spawn(group)

    def _deadline(self, worker: _Worker[T]) -> float:
        if not worker.ready:
            return worker.spawned + self.start_timeout
        if worker.started_at is not None:
            return worker.started_at + self.timeout if self.timeout is not None else math.inf
        if worker.group:
            # Between items the child only unpickles and reports: allow a start-up's time.
            return worker.waiting_since + self.start_timeout
        return math.inf

    def _wait(self) -> None:
        deadline = min((self._deadline(w) for w in self.workers), default=math.inf)
        delay = None if deadline == math.inf else max(0.0, deadline - time.monotonic())
        handles: list[Any] = [w.conn for w in self.workers]
        handles += [w.process.sentinel for w in self.workers]
        wait(handles, timeout=delay)

    def _service(self, worker: _Worker[T]) -> Iterator[tuple[T, R | Lost]]:
        """Read what ``worker`` sent; then fail its item if it died or ran too long."""
        try:
            while worker.conn.poll():
                yield from self._handle(worker, worker.conn.recv())
        except (EOFError, OSError):
            pass
        if worker not in self.workers:
            return
        dead = not worker.process.is_alive()
        late = time.monotonic() >= self._deadline(worker)
        if not (dead or late):
            return
        if late and not dead:
            worker.kill()
        if not worker.ready:
            what = (f"did not start within {self.start_timeout:g} s" if late and not dead
                    else _exit_description(worker.process.exitcode) + " while starting")
            reason = f"the worker process {what}"
            for item in worker.group:
                yield self._lose(item, "crash", reason)
        elif (current := worker.in_flight()) is not None:
            if late and not dead:
                yield self._lose(current, "timeout", f"timed out: ran past the time limit of "
                                 f"{self.timeout:g} s (its worker process was killed)", worker)
            else:
                description = _exit_description(worker.process.exitcode)
                yield self._lose(current, "crash", f"the worker process {description} while "
                                 "running this cell", worker)
            rest = worker.group[worker.finished + 1:]
            if rest:
                self.pending.appendleft(rest)  # the fit happens again in a fresh child
        elif worker.group:
            # It died loading the group, not running a cell: retrying could loop forever.
            what = (f"did not respond within {self.start_timeout:g} s" if late and not dead
                    else _exit_description(worker.process.exitcode))
            for item in worker.group[worker.finished:]:
                yield self._lose(item, "crash", f"the worker process {what} before running "
                                 "this cell")
        self._retire(worker)

    def _handle(self, worker: _Worker[T], message: tuple[Any, ...]) -> Iterator[
            tuple[T, R | Lost]]:
        kind = message[0]
        if kind == "ready":
            worker.ready = True
            yield from self._send(worker)
        elif kind == "broken":
            reason = f"the worker process could not start: {message[1]}"
            for item in worker.group:
                yield self._lose(item, "crash", reason)
            worker.group = []
            self._retire(worker)
        elif kind == "unloadable":
            reason = f"the worker process could not load this cell: {message[1]}"
            for item in worker.group:
                yield self._lose(item, "unpicklable", reason)
            worker.group, worker.finished = [], 0
        elif kind == "start":
            worker.started_at, worker.started_wall = time.monotonic(), datetime.now(UTC)
        elif kind in ("done", "unsendable"):
            item = worker.group[message[1]]
            if kind == "done":
                yield item, message[2]
            else:
                yield self._lose(item, "unpicklable", "its result cannot be sent back: "
                                 f"{message[2]}", worker)
            worker.finished += 1
            worker.started_at = worker.started_wall = None
            worker.waiting_since = time.monotonic()
        elif kind == "idle":
            worker.group, worker.finished = [], 0

    def _stop(self) -> None:
        for worker in self.workers:
            with contextlib.suppress(OSError):
                worker.conn.send(None)
        end = time.monotonic() + _STOP_GRACE_S
        for worker in self.workers:
            worker.process.join(max(0.0, end - time.monotonic()))


def run_isolated(
    fn: Callable[[T], R],
    groups: Sequence[Sequence[T]],
    *,
    workers: int = 1,
    timeout: float | None = None,
    initializer: Callable[..., object] | None = None,
    initargs: tuple[Any, ...] = (),
    start_timeout: float = DEFAULT_START_TIMEOUT,
    claim: Callable[[list[T]], list[T]] | None = None,
) -> Iterator[tuple[T, R | Lost]]:
    """Yield ``(item, fn(item))`` for every item of ``groups``, or ``(item, Lost)``.

    The items of a group run in order in one child process (``spawn``; ``fn``, the
    items and the results must pickle), so state the child builds for the first
    item (a fit) serves the next. ``timeout`` limits each item's wall time in
    seconds, from the moment the child starts it; ``start_timeout`` limits a child's
    start-up (``initializer(*initargs)`` runs in each child before its first group:
    the runner loads local plugin files there). Results come in completion order.
    A child that dies loses only the item it was running; closing the iterator early
    kills every child, and so does the death of this process. ``claim``, when given,
    is called with each group right before it is handed to a child; only the items
    it returns run (the runner's leases); the rest of a group sent again after a
    crash is claimed again, which its own claimant is granted. Once every group is
    handed out or withheld and no child has work, the iterator ends: waiting for
    withheld items is the caller's business.
    """
    check_workers(workers)
    check_cell_timeout(timeout, "timeout")
    pool: _Pool[T, R] = _Pool(fn, workers, timeout, start_timeout, initializer, initargs,
                              claim)
    return pool.run(groups)
