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

What a child starts ends with it. Each child leads a session of its own, and on Linux
is its descendants' subreaper (``PR_SET_CHILD_SUBREAPER``): a plugin's double-forked
``setsid`` daemon, which leaves the session, is re-parented to the child instead of
to init. A child ending kills every descendant it has; a child killed by the parent
(a timeout, the end of the run) is stopped with its whole tree, which is then killed,
and so is its session's group. A child that dies on its own (a crash) cannot: when the
pool ends, every process that inherited the pool's token (:data:`POOL_ENV`, in the
environment the children start with) and is no descendant of the parent is killed.

A child's standard output and error (file descriptors 1 and 2, so a C library's
writes and those of its descendants too) go to a pipe the parent reads: a plugin that
prints never reaches the parent's own output (``lsbench run --format json`` stays
JSON). The parent keeps the last :data:`OUTPUT_TAIL_BYTES` written during each item
and hands them over with the item's result (a :class:`Lost` carries them as
``output``); the rest is dropped as it is read, so no amount of printing fills a disk
or the parent's memory. ``memory`` caps each child's address space (``RLIMIT_AS``,
bytes): an allocation past it fails in the child, which reports it or dies of it.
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
from collections.abc import Callable, Generator, Iterator, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from multiprocessing.connection import Connection, wait
from multiprocessing.process import BaseProcess
from multiprocessing.reduction import ForkingPickler
from typing import Any, Generic, Literal, TypeVar

from lsbench.execution.limits import check_cell_memory, check_cell_timeout, check_workers

__all__ = ["DEFAULT_START_TIMEOUT", "OUTPUT_TAIL_BYTES", "PARENT_POLL_S", "POOL_ENV", "THREAD_ENV",
           "Lost", "child_thread_caps", "run_isolated"]

T = TypeVar("T")
R = TypeVar("R")
# A child imports numpy, torch and the plugins before its first item.
DEFAULT_START_TIMEOUT = 120.0
_STOP_GRACE_S = 5.0
PARENT_POLL_S = 0.5
_PR_SET_PDEATHSIG = 1
_PR_SET_CHILD_SUBREAPER = 36
# What is kept of a child's output per item (its end); the rest is read and dropped.
OUTPUT_TAIL_BYTES = 8192
# One read of a child's output pipe, and how many the parent makes before it looks at
# its other children again (a child printing without end must not starve them).
_READ_BYTES = 1 << 16
_READS_PER_TURN = 64
# How long the parent waits for the mark a child wrote before a message (it is in the
# pipe by then); past it, the child's output is no longer told apart by item.
_MARK_WAIT_S = 2.0
# Rounds of stopping a killed child's tree: each stops what the last one found forking.
_FREEZE_ROUNDS = 32
# How long a child ending waits for its killed descendants to be reaped.
_REAP_S = 1.0
# How often the parent asks whether its children live, whatever their pipes say.
_LIVENESS_S = 1.0
# Set in the environment the children start with, to a token of their pool: whatever
# they start inherits it (a fork the very memory it is read from), so that the processes
# a child that crashed left, re-parented to init, are still found when the pool ends.
POOL_ENV = "LSBENCH_WORKER_POOL"
# The thread pools of the numeric libraries a child loads (OpenMP, which torch uses too,
# OpenBLAS, MKL): each sizes itself to every core when it loads, so ``workers`` children
# would oversubscribe the cores and spin in each other's way (measured on the quick suite,
# 2 workers on 2 cores: 4 % more CPU time in all, and krr-laplace's fit 17 times slower).
THREAD_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


@dataclass(frozen=True)
class Lost:
    """An item that produced no result, and why.

    ``cause`` is ``"timeout"`` (it ran past the limit and its child was killed),
    ``"crash"`` (its child died while running it, or failed to start) or
    ``"unpicklable"`` (it could not be sent to a child); ``wall_time_s`` is how long
    it ran before that was noticed; ``output`` is the end of what its child wrote to
    its standard output and error while running it (at most :data:`OUTPUT_TAIL_BYTES`,
    decoded as UTF-8 with errors replaced; unescaped).
    """

    cause: Literal["timeout", "crash", "unpicklable"]
    reason: str
    started: datetime
    wall_time_s: float
    output: str = ""


def _exit_description(code: int | None) -> str:
    if code is None:
        return "is unresponsive"
    if code < 0:
        try:
            return f"was killed by signal {signal.Signals(-code).name}"
        except ValueError:
            return f"was killed by signal {-code}"
    return f"exited with code {code}"


def _prctl(option: int, value: int) -> None:
    """Linux's prctl(2) through ctypes: the standard library has no binding for it, and a
    compiled helper would be one more thing to build; elsewhere (or failing) a no-op."""
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
            libc.prctl(option, value, 0, 0, 0)


def _die_with_parent(parent: int) -> None:
    """Exit this child when process ``parent`` dies (kernel signal, then a watchdog)."""
    _prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)

    def watch() -> None:
        # Also covers the parent dying before prctl ran (we are then re-parented).
        while os.getppid() == parent:
            time.sleep(PARENT_POLL_S)
        _end_descendants()
        os._exit(70)

    threading.Thread(target=watch, name="lsbench-parent-watch", daemon=True).start()


def _descendants(root: int) -> list[int]:
    """Every live descendant of process ``root``, parents before children (Linux's
    ``/proc``; elsewhere none are found)."""
    children: dict[int, list[int]] = {}
    try:
        entries = os.listdir("/proc")
    except OSError:
        return []
    for entry in entries:
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat", "rb") as stat:
                # "pid (comm) state ppid ...": comm may hold spaces and parentheses.
                ppid = int(stat.read().rpartition(b")")[2].split()[1])
        except (OSError, ValueError, IndexError):
            continue  # it ended meanwhile
        children.setdefault(ppid, []).append(int(entry))
    found: list[int] = []
    queue = deque([root])
    while queue:
        for child in children.get(queue.popleft(), ()):
            found.append(child)
            queue.append(child)
    return found


def _kill_tree(root: int, *, with_root: bool) -> None:
    """SIGKILL every descendant of ``root`` (and ``root`` itself, ``with_root``).

    Each process is stopped first (SIGSTOP), round after round, until a round finds no
    new one: a stopped process forks no more, so a plugin forking as fast as it can is
    caught whole; killing first would re-parent the survivors out of reach.
    """
    _stop_then_kill(lambda: ([root] if with_root else []) + _descendants(root))


def _stop_then_kill(found: Callable[[], list[int]]) -> None:
    """SIGSTOP what ``found()`` lists, round after round until a round finds no new
    process, then SIGKILL every one stopped (see :func:`_kill_tree` for why)."""
    seen: set[int] = set()
    for _ in range(_FREEZE_ROUNDS):
        new = [pid for pid in found() if pid not in seen]
        if not new:
            break
        for pid in new:
            with contextlib.suppress(OSError):
                os.kill(pid, signal.SIGSTOP)
        seen.update(new)
    for pid in seen:
        with contextlib.suppress(OSError):
            os.kill(pid, signal.SIGKILL)


def _marked(needle: bytes) -> list[int]:
    """The processes (but this one) whose starting environment holds ``needle``, an
    entry ``NAME=VALUE`` (Linux's ``/proc``; elsewhere, or another user's, none)."""
    found = []
    try:
        entries = os.listdir("/proc")
    except OSError:
        return []
    for entry in entries:
        if not entry.isdigit() or int(entry) == os.getpid():
            continue
        try:
            with open(f"/proc/{entry}/environ", "rb") as environ:
                if needle in environ.read().split(b"\0"):
                    found.append(int(entry))
        except OSError:
            continue
    return found


def child_thread_caps(workers: int) -> dict[str, str]:
    """The thread caps a pool of ``workers`` children starts them with: the cores this
    process may use, shared out (at least 1 each), as joblib's loky does, for each of
    :data:`THREAD_ENV` the user has not set."""
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cores = os.cpu_count() or 1
    share = str(max(1, cores // max(1, workers)))
    return {name: share for name in THREAD_ENV if name not in os.environ}


def _kill_marked(token: str) -> None:
    """SIGKILL every process started in a pool of token ``token`` (see :data:`POOL_ENV`)
    that is no descendant of this process, each stopped first, as :func:`_kill_tree`
    does. This process's own children (the multiprocessing resource tracker, what the
    caller started meanwhile) inherit the token too, and are spared: a dead child's
    leftovers are re-parented to init, out of this process's tree."""
    needle = f"{POOL_ENV}={token}".encode()

    def leftovers() -> list[int]:
        spared = set(_descendants(os.getpid()))
        return [pid for pid in _marked(needle) if pid not in spared]

    _stop_then_kill(leftovers)


def _end_descendants() -> None:
    """Kill what this child started (its whole tree: orphans were re-parented to it, their
    subreaper, daemons that left its session included), then reap them for a moment."""
    _kill_tree(os.getpid(), with_root=False)
    end = time.monotonic() + _REAP_S
    while time.monotonic() < end:
        try:
            pid, _ = os.waitpid(-1, os.WNOHANG)
        except ChildProcessError:
            return
        if pid == 0:
            time.sleep(0.01)


def _own_session() -> None:
    """Lead a session of its own, so that the parent can kill this child's group; and be
    the subreaper of its descendants, so that a daemon that leaves the group is still
    this child's to kill when it ends."""
    with contextlib.suppress(OSError):
        os.setsid()
    _prctl(_PR_SET_CHILD_SUBREAPER, 1)


def _limit_memory(size: int) -> None:
    """Cap this process's address space (and its descendants') at ``size`` bytes: soft and
    hard, so that plugin code cannot raise it again; an existing lower cap is kept."""
    try:
        import resource
    except ImportError:  # not a Unix: no RLIMIT_AS
        return
    _, hard = resource.getrlimit(resource.RLIMIT_AS)
    if hard != resource.RLIM_INFINITY:
        size = min(size, hard)
    resource.setrlimit(resource.RLIMIT_AS, (size, size))


_LIBC_FFLUSH: Callable[[Any], object] | None = None


def _flush_output() -> None:
    """Flush Python's and the C library's buffers of standard output and error, so that
    what plugin code printed is in the pipe before the message that follows it."""
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):  # plugin code may have replaced them
            if stream is not None:
                stream.flush()
    if _LIBC_FFLUSH is not None:
        with contextlib.suppress(Exception):
            _LIBC_FFLUSH(None)


class _Channel:
    """A child's side of its pipe to the parent. Before each message it writes ``mark``
    to the output pipe (on a descriptor of its own, whatever plugin code does to 1 and
    2): the parent reads the child's output up to the mark of each message, so it knows
    which item printed what."""

    def __init__(self, conn: Connection, marks: int | None, mark: bytes) -> None:
        self.conn, self.marks, self.mark = conn, marks, mark

    def send(self, message: tuple[Any, ...]) -> None:
        # Pickled before the mark is written: a result that does not pickle (the caller
        # then sends another message) must leave no mark without its message.
        payload = ForkingPickler.dumps(message)
        _flush_output()
        if self.marks is not None:
            try:
                os.write(self.marks, self.mark)  # shorter than PIPE_BUF: never split
            except OSError:
                self.marks = None  # the parent stops telling items apart: mark-wait ends
        self.conn.send_bytes(payload)


def _capture_output(output: Connection) -> int:
    """Send file descriptors 1 and 2 (and what inherits them) to the parent's pipe;
    return the descriptor the marks go to."""
    global _LIBC_FFLUSH
    _flush_output()
    os.dup2(output.fileno(), 1)
    os.dup2(output.fileno(), 2)
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            _LIBC_FFLUSH = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6").fflush
    return output.fileno()


def _child_main(conn: Connection, fn: Callable[[Any], Any],
                initializer: Callable[..., object] | None, initargs: tuple[Any, ...],
                parent: int | None = None, output: Connection | None = None,
                mark: bytes = b"", memory: int | None = None) -> None:
    # Ctrl-C reaches the whole process group; the parent alone decides what stops.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _own_session()
    channel = _Channel(conn, _capture_output(output) if output is not None else None, mark)
    if parent is not None:
        _die_with_parent(parent)
    try:
        try:
            if memory is not None:
                _limit_memory(memory)
            if initializer is not None:
                initializer(*initargs)
        except Exception as exc:
            channel.send(("broken", f"{type(exc).__name__}: {exc}"))
            return
        try:
            channel.send(("ready",))
            _serve(channel, fn)
        except (EOFError, BrokenPipeError, ConnectionResetError):
            pass  # the parent is gone: nobody wants the results
    finally:
        _end_descendants()


def _serve(channel: _Channel, fn: Callable[[Any], Any]) -> None:
    while True:
        blob = channel.conn.recv()
        if blob is None:
            return
        try:
            items = pickle.loads(blob)
        except Exception as exc:
            channel.send(("unloadable", f"{type(exc).__name__}: {exc}"))
            continue
        for index, item in enumerate(items):
            channel.send(("start", index))
            result = fn(item)
            try:
                channel.send(("done", index, result))
            except (pickle.PicklingError, TypeError, AttributeError) as exc:
                channel.send(("unsendable", index, f"{type(exc).__name__}: {exc}"))
        channel.send(("idle",))


class _Output:
    """The parent's side of a child's output pipe: reads it without blocking, splits it
    at the child's marks (one per message, in order) and keeps the end of each part."""

    def __init__(self, conn: Connection, mark: bytes) -> None:
        self.conn, self.mark = conn, mark
        os.set_blocking(conn.fileno(), False)
        self.open = True
        self.marked = True  # False once a mark failed to come: parts are then a guess
        self.parts: deque[bytes] = deque()  # what came before each mark not yet taken
        self.current = bytearray()  # since the last mark
        self._unparsed = b""  # a tail that may be the start of a mark

    def fileno(self) -> int:
        return self.conn.fileno()

    def _keep(self, data: bytes) -> None:
        self.current += data
        if len(self.current) > OUTPUT_TAIL_BYTES:
            del self.current[:-OUTPUT_TAIL_BYTES]

    def _feed(self, chunk: bytes) -> None:
        data = self._unparsed + chunk
        while (at := data.find(self.mark)) >= 0:
            self._keep(data[:at])
            self.parts.append(bytes(self.current))
            self.current.clear()
            data = data[at + len(self.mark):]
        keep = len(self.mark) - 1
        self._keep(data[:len(data) - keep] if len(data) > keep else b"")
        self._unparsed = data[len(data) - keep:] if len(data) > keep else data

    def read(self, reads: int = _READS_PER_TURN) -> None:
        """Read what is there (at most ``reads`` reads); note the end of the pipe."""
        for _ in range(reads):
            if not self.open:
                return
            try:
                chunk = os.read(self.conn.fileno(), _READ_BYTES)
            except BlockingIOError:
                return
            except OSError:
                chunk = b""
            if not chunk:
                self.open = False
                self._keep(self._unparsed)
                self._unparsed = b""
                return
            self._feed(chunk)

    def take(self) -> str:
        """What the child wrote between its last message and the one just received."""
        if self.marked and not self.parts:
            deadline = time.monotonic() + _MARK_WAIT_S
            while self.open and not self.parts and time.monotonic() < deadline:
                wait([self.conn], timeout=max(0.0, deadline - time.monotonic()))
                self.read()
            self.marked = bool(self.parts)
        if self.parts:
            return _decode(self.parts.popleft())
        return ""  # unmarked: the output since goes to whatever is in flight next

    def rest(self) -> str:
        """What came after the last message (the item in flight when its child died)."""
        self.read(reads=_READS_PER_TURN * 4)
        rest = b"".join(self.parts) + bytes(self.current) + self._unparsed
        self.parts.clear()
        self.current.clear()
        self._unparsed = b""
        return _decode(rest[-OUTPUT_TAIL_BYTES:])

    def close(self) -> None:
        self.conn.close()


def _decode(data: bytes) -> str:
    return data.decode("utf-8", errors="replace")


@dataclass
class _Worker(Generic[T]):
    process: BaseProcess
    conn: Connection
    spawned: float
    output: _Output | None = None
    ready: bool = False
    group: list[T] = field(default_factory=list)
    finished: int = 0  # items of `group` that came back
    started_at: float | None = None  # monotonic start of the item in flight
    started_wall: datetime | None = None
    waiting_since: float = 0.0  # monotonic time the group was sent or an item came back
    said: str = ""  # what it wrote before its last message (startup's, an item's)
    stopped: bool = False

    def in_flight(self) -> T | None:
        return self.group[self.finished] if self.started_at is not None else None

    def stop_tree(self) -> None:
        """Kill this child, its descendants and its session's group (see the module)."""
        pid = self.process.pid
        if pid is None or self.stopped:
            return
        self.stopped = True
        if self.process.exitcode is None:
            _kill_tree(pid, with_root=True)
        # Its group outlives it while a member lives, and Linux hands pids out in a
        # cycle: the pid names no other process's group.
        with contextlib.suppress(OSError):
            os.killpg(pid, signal.SIGKILL)

    def kill(self) -> None:
        self.stop_tree()
        self.process.join()
        self.conn.close()
        if self.output is not None:
            self.output.close()


class _Pool(Generic[T, R]):
    def __init__(self, fn: Callable[[T], R], workers: int, timeout: float | None,
                 start_timeout: float, initializer: Callable[..., object] | None,
                 initargs: tuple[Any, ...],
                 claim: Callable[[list[T]], list[T]] | None = None, *,
                 memory: int | None = None,
                 annotate: Callable[[R, str], R] | None = None) -> None:
        self.fn = fn
        self.size = workers
        self.timeout = timeout
        self.start_timeout = start_timeout
        self.initializer = initializer
        self.initargs = initargs
        self.claim = claim
        self.memory = memory
        self.annotate = annotate
        self.context = multiprocessing.get_context("spawn")
        self.workers: list[_Worker[T]] = []
        self.pending: deque[list[T]] = deque()
        self.token = os.urandom(16).hex()

    # -- worker lifetime -------------------------------------------------------

    def _spawn(self, group: list[T]) -> None:
        parent, child = self.context.Pipe(duplex=True)
        reader, writer = self.context.Pipe(duplex=False)
        # Unguessable, so that output cannot end an item's part by accident.
        mark = b"\x00lsbench-" + os.urandom(16).hex().encode() + b"\x00"
        process = self.context.Process(target=_child_main, daemon=True,
                                       args=(child, self.fn, self.initializer, self.initargs,
                                             os.getpid(), writer, mark, self.memory))
        process.start()
        child.close()  # so that the parent sees EOF when the child dies
        writer.close()
        self.workers.append(_Worker(process, parent, time.monotonic(),
                                    output=_Output(reader, mark), group=group))

    def _retire(self, worker: _Worker[T]) -> None:
        worker.kill()
        self.workers.remove(worker)

    def _lose(self, item: T, cause: Literal["timeout", "crash", "unpicklable"], reason: str,
              worker: _Worker[T] | None = None, output: str = "") -> tuple[T, Lost]:
        started = (worker.started_wall if worker is not None and worker.started_wall
                   else datetime.now(UTC))
        began = worker.started_at if worker is not None and worker.started_at else None
        wall = time.monotonic() - began if began is not None else 0.0
        return item, Lost(cause, reason, started, wall, output)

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

    def run(self, groups: Sequence[Sequence[T]]) -> Generator[tuple[T, R | Lost], None, None]:
        self.pending.extend(list(g) for g in groups if g)
        # The children start with the pool's token (see POOL_ENV) and their thread caps.
        previous = {name: os.environ.get(name) for name in (POOL_ENV, *THREAD_ENV)}
        os.environ.update({POOL_ENV: self.token, **child_thread_caps(self.size)})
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
            for name, value in previous.items():
                if value is None:
                    os.environ.pop(name, None)
                else:
                    os.environ[name] = value
            # What a child that died left behind (a daemon of a crashed cell) ends here.
            _kill_marked(self.token)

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
        # At most _LIVENESS_S: a process a child forked holds its pipes and sentinel open,
        # so that its death is seen only by asking (is_alive in _service).
        delay = max(0.0, min(deadline - time.monotonic(), _LIVENESS_S))
        handles: list[Any] = [w.conn for w in self.workers]
        handles += [w.process.sentinel for w in self.workers]
        handles += [w.output for w in self.workers if w.output is not None and w.output.open]
        wait(handles, timeout=delay)

    def _service(self, worker: _Worker[T]) -> Iterator[tuple[T, R | Lost]]:
        """Read what ``worker`` sent; then fail its item if it died or ran too long."""
        if worker.output is not None:
            worker.output.read()
        try:
            while worker.conn.poll():
                message = worker.conn.recv()
                # What it printed before this message (up to its mark) is the message's.
                worker.said = worker.output.take() if worker.output is not None else ""
                yield from self._handle(worker, message)
        except (EOFError, OSError):
            pass
        if worker not in self.workers:
            return
        dead = not worker.process.is_alive()
        late = time.monotonic() >= self._deadline(worker)
        if not (dead or late):
            return
        if late and not dead:
            worker.stop_tree()
            worker.process.join()
        # What it printed since its last message: the item in flight's, or its start's.
        said = worker.output.rest() if worker.output is not None else ""
        if not worker.ready:
            what = (f"did not start within {self.start_timeout:g} s" if late and not dead
                    else _exit_description(worker.process.exitcode) + " while starting")
            reason = f"the worker process {what}"
            for item in worker.group:
                yield self._lose(item, "crash", reason, output=said)
        elif (current := worker.in_flight()) is not None:
            if late and not dead:
                yield self._lose(current, "timeout", f"timed out: ran past the time limit of "
                                 f"{self.timeout:g} s (its worker process was killed)", worker,
                                 said)
            else:
                description = _exit_description(worker.process.exitcode)
                yield self._lose(current, "crash", f"the worker process {description} while "
                                 "running this cell", worker, said)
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
                yield self._lose(item, "crash", reason, output=worker.said)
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
                result = message[2]
                if self.annotate is not None and worker.said:
                    result = self.annotate(result, worker.said)
                yield item, result
            else:
                yield self._lose(item, "unpicklable", "its result cannot be sent back: "
                                 f"{message[2]}", worker, worker.said)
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
    memory: int | None = None,
    annotate: Callable[[R, str], R] | None = None,
) -> Generator[tuple[T, R | Lost], None, None]:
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

    ``memory`` caps each child's address space in bytes (``RLIMIT_AS``, set before
    ``initializer`` runs; none by default). What a child writes to its standard output
    and error never reaches this process's: the end of what it wrote while running an
    item goes to ``annotate(result, output)`` (its return value is yielded instead of
    the result; called only when there was output), or to a :class:`Lost`'s ``output``.
    Every process a child starts is killed when the child ends or is killed, a
    ``setsid`` daemon's included (see the module).
    """
    check_workers(workers)
    check_cell_timeout(timeout, "timeout")
    check_cell_memory(memory, "memory")
    pool: _Pool[T, R] = _Pool(fn, workers, timeout, start_timeout, initializer, initargs,
                              claim, memory=memory, annotate=annotate)
    return pool.run(groups)
