"""Re-running a published board's cells into a scratch store (``lsbench reproduce``).

A published board is a folder ``lsbench publish`` wrote: its ``results.json``
(:class:`~lsbench.storage.records.ResultsFile`) and, when its learned approximators were
published with their weights, ``checkpoints/<row>/seed-<seed>/`` (the layout of
``lsbench run --reuse-checkpoints``). :func:`read_board` reads and validates it;
:func:`plan_reproduction` expands the board's suite into the cells that can run without
training: every numeric cell, and every learned cell whose checkpoint the board ships
(copied into a scratch folder first, so that nothing is ever written into the board).
A learned cell without a checkpoint would need training: it is listed as skipped. A
cell the board published as failed has nothing to compare and is listed too.

Cells are matched to the board by (task, row label, seed), never by cell key: keys
carry the data's identity, which may legitimately differ between the lsbench that made
the board and the one reproducing it. The suite is the one given (``--suite``), else the
board's own ``suite.json`` when the folder has one, else the shipped suite of the
board's name; each cell's approximator options and key inputs must be the ones the
board recorded. Reproducing never trains and never writes into the board's folder.

A board is not trusted: of a checkpoint folder only the regular files its manifest
names are copied (``checkpoint.json`` and the weights it describes; a checkpoint without
a manifest, every file it holds), each opened without following a link; a symbolic
link, FIFO, device or folder there, or a checkpoint folder that is itself a link, is
refused with one line. The scratch folder (``lsbench-reproduce-*`` in the temporary
directory) goes on every way out, a SIGTERM included.
"""

from __future__ import annotations

import contextlib
import signal
import tempfile
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType
from typing import Any

from lsbench.errors import InputError
from lsbench.execution.fitting import checkpoint_path
from lsbench.execution.plan import Cell, expand
from lsbench.execution.runner import ProcessExecutor, RunSummary, SequentialExecutor, run_suite
from lsbench.learned.checkpoint_files import checkpoint_files, copy_checkpoint, real_folder
from lsbench.plugins import get_registry
from lsbench.storage.exchange import read_results_file
from lsbench.storage.records import FailureRecord, Record, ResultsFile
from lsbench.storage.store import Store
from lsbench.suites import Suite, load_suite, shipped_suites

__all__ = ["Board", "Plan", "Reproduction", "Terminated", "board_suite", "cell_id",
           "checkpoint_files", "plan_reproduction", "read_board", "record_id", "reproduce",
           "selected_records"]

# (task, row label, seed): how a reproduced cell finds its published counterpart.
CellId = tuple[str, str, int]


@dataclass(frozen=True)
class Board:
    """A published board: its folder, results and checkpoint folder (``None``: none)."""

    folder: Path
    results: ResultsFile
    checkpoints: Path | None


@dataclass
class Plan:
    """What a reproduction runs: ``cells``, and what it leaves out with the reason."""

    suite: Suite
    cells: list[Cell]
    published: list[Record]
    # (row label, seed, reason): learned cells without a checkpoint, and so on.
    skipped: list[tuple[str, int, str]] = field(default_factory=list)
    published_failed: list[tuple[str, str, int, str]] = field(default_factory=list)


def cell_id(info: Any) -> CellId:
    """(task, row label, seed) of a :class:`~lsbench.storage.records.CellInfo`."""
    return (info.task, info.row_name, int(info.seed))


def record_id(record: Record) -> CellId:
    return cell_id(record.cell)


def read_board(folder: str | Path) -> Board:
    """The board in ``folder``; :class:`InputError` (one line) when it is not one."""
    path = Path(folder)
    try:
        exists, is_dir = path.exists(), path.is_dir()
    except OSError as exc:
        raise InputError(f"cannot read board folder {path}: {exc.strerror or exc}",
                         argument="DIR", value=str(path)) from None
    if not exists:
        raise InputError(f"board folder {path} does not exist", argument="DIR",
                         value=str(path))
    if not is_dir:
        raise InputError(f"{path} is not a folder: give a published board's folder (the "
                         "one holding results.json)", argument="DIR", value=str(path))
    if not (path / "results.json").is_file():
        raise InputError(f"{path} is not a published board: it has no results.json (`lsbench "
                         "publish` writes one per suite folder)", argument="DIR",
                         value=str(path))
    results = read_results_file(path / "results.json")
    checkpoints = path / "checkpoints"
    return Board(folder=path, results=results,
                 checkpoints=checkpoints if checkpoints.is_dir() else None)


def board_suite(board: Board, suite: str | Path | None = None) -> Suite:
    """The suite that made ``board``: ``suite`` when given, else the board's own
    ``suite.json``, else the shipped suite of the board's name."""
    name = board.results.suite
    if suite is None and (board.folder / "suite.json").is_file():
        suite = board.folder / "suite.json"
    if suite is None:
        if name not in shipped_suites():
            raise InputError(f"board {board.folder} is of suite {name!r}, which is not a "
                             "shipped suite, and the folder has no suite.json: pass --suite "
                             "FILE", argument="--suite", value=name)
        suite = name
    loaded = load_suite(suite)
    if loaded.name != name:
        raise InputError(f"suite {str(suite)!r} is named {loaded.name!r}, the board's suite "
                         f"is {name!r}", argument="--suite", value=str(suite))
    return loaded


def selected_records(board: Board, *, tasks: Sequence[str] | None = None,
                     approximators: Sequence[str] | None = None) -> list[Record]:
    """The board's records of ``tasks`` and ``approximators`` (names or row labels);
    :class:`InputError` when a selection matches nothing."""
    records = list(board.results.records)
    for what, chosen, of in (("task", tasks, lambda r: {r.cell.task}),
                             ("approximator", approximators,
                              lambda r: {r.cell.approximator, r.cell.row_name})):
        if not chosen:
            continue
        present = sorted({name for r in records for name in of(r)})
        unknown = [c for c in chosen if c not in present]
        if unknown:
            raise InputError(f"board has no {what} {unknown[0]!r} (it has "
                             f"{', '.join(present) or 'none'})", argument=f"--{what}",
                             value=unknown[0])
        records = [r for r in records if of(r) & set(chosen)]
    return records


def _checkpoint_of(board: Board, cell: Cell) -> Path | None:
    """The board's checkpoint folder of ``cell``, or None; a folder on the way that is a
    symbolic link (or anything but a folder) is refused, never followed."""
    if board.checkpoints is None:
        return None
    folder = checkpoint_path(board.checkpoints, cell.info.row_name, cell.seed)
    if not all(real_folder(part) for part in (board.checkpoints, folder.parent, folder)):
        return None
    try:
        return folder if any(folder.iterdir()) else None
    except OSError:
        return None


def _same_configuration(cell: Cell, record: Record, task_spec: dict[str, Any]) -> None:
    """Refuse a suite whose cell differs from what the board recorded for it.

    Options are compared where the board recorded them: one a later lsbench adds takes
    its default, which leaves what the approximator computed unchanged (a change of
    what it computes bumps its version, which the checkpoint check compares).
    """
    recorded = record.provenance.key_inputs or {}
    options = {k: cell.options.get(k, _ABSENT) for k in record.provenance.options}
    checks: list[tuple[str, object, object]] = [
        ("options", record.provenance.options, options),
        ("fit", recorded.get("fit", cell.approximator.fit), cell.approximator.fit),
        ("max_cases", recorded.get("max_cases", cell.approximator.max_cases),
         cell.approximator.max_cases),
        ("task", recorded.get("task", task_spec), task_spec),
    ]
    for name, published, suite in checks:
        if published != suite:
            where, got, want = _first_difference(name, published, suite)
            raise InputError(f"the suite does not make this board: {cell.label()} was "
                             f"published with {where} = {str(got)[:80]}, the suite gives "
                             f"{str(want)[:80]}", argument="--suite", value=where,
                             where=cell.label())


def _first_difference(where: str, a: object, b: object) -> tuple[str, object, object]:
    """The first key path at which ``a`` and ``b`` (JSON values) differ, and the values."""
    if isinstance(a, dict) and isinstance(b, dict):
        for key in sorted(set(a) | set(b), key=str):
            if a.get(key, _ABSENT) != b.get(key, _ABSENT):
                return _first_difference(f"{where}.{key}", a.get(key, _ABSENT),
                                         b.get(key, _ABSENT))
    return where, a, b


class _Absent:
    def __repr__(self) -> str:
        return "(absent)"

    __str__ = __repr__


_ABSENT = _Absent()


def _copy_checkpoint(source: Path, scratch: Path, cell: Cell) -> None:
    target = checkpoint_path(scratch, cell.info.row_name, cell.seed)
    if not target.exists():
        copy_checkpoint(source, target)


def _narrowed(suite: Suite, splits: Sequence[str] | None, tasks: Sequence[str] | None
              ) -> tuple[Suite, dict[str, set[str]]]:
    """``suite`` with the splits of each of ``tasks`` (default: all) cut to ``splits``, and
    the splits each task lost; :class:`InputError` for a task left with none."""
    if not splits:
        return suite, {}
    specs, dropped = [], {}
    for task in suite.tasks:
        if tasks and task.name not in tasks:
            specs.append(task)
            continue
        kept = tuple(s for s in task.splits if s in splits)
        if not kept:
            raise InputError(f"--split {', '.join(splits)}: task {task.name!r} evaluates none "
                             f"of them (it evaluates {', '.join(task.splits)}); pick its "
                             "splits or leave the task out with --task", argument="--split",
                             value=splits[0], where=task.name)
        specs.append(task.model_copy(update={"splits": kept}))
        dropped[task.name] = set(task.splits) - set(kept)
    return suite.model_copy(update={"tasks": tuple(specs)}), dropped


def _compared(record: Record, dropped: dict[str, set[str]]) -> bool:
    """Whether ``record`` is of a split the reproduction runs."""
    split = getattr(getattr(record, "metric", None), "split", None)
    return split is None or split not in dropped.get(record.cell.task, set())


def plan_reproduction(board: Board, suite: Suite, scratch: Path, *,
                      tasks: Sequence[str] | None = None,
                      approximators: Sequence[str] | None = None,
                      splits: Sequence[str] | None = None,
                      plugin_paths: Iterable[str | Path] = ()) -> Plan:
    """The cells of ``board`` that run without training (see the module docstring).

    Checkpoints are copied to ``scratch/<row>/seed-<seed>`` and the learned cells load
    them from there (:func:`lsbench.execution.plan.expand`'s ``checkpoint_dir``).
    ``splits``: each task evaluates only those of its splits, and only their records
    are compared.
    """
    narrowed, dropped = _narrowed(suite, splits, tasks)
    published = [r for r in selected_records(board, tasks=tasks, approximators=approximators)
                 if _compared(r, dropped)]
    by_cell: dict[CellId, list[Record]] = {}
    for record in published:
        by_cell.setdefault(record_id(record), []).append(record)
    cells = expand(narrowed, registry=get_registry(tuple(plugin_paths)),
                   tasks=sorted({task for task, _, _ in by_cell}), checkpoint_dir=scratch)
    expanded = {cell_id(c.info): c for c in cells}
    missing = sorted(set(by_cell) - set(expanded))
    if missing:
        task, row, seed = missing[0]
        raise InputError(f"the board holds {row} · {task} · seed {seed}, which the suite does "
                         "not define: pass the --suite that made it", argument="--suite",
                         value=row)
    plan = Plan(suite=suite, cells=[], published=published)
    specs = {t.name: t.model_dump(mode="json") for t in suite.tasks}
    for identity, records in sorted(by_cell.items()):
        _place(plan, board, expanded[identity], records, scratch, specs[identity[0]])
    plan.skipped = sorted(set(plan.skipped))
    return plan


def _place(plan: Plan, board: Board, cell: Cell, records: list[Record], scratch: Path,
           task_spec: dict[str, Any]) -> None:
    """Put ``cell`` in ``plan``: to run, skipped (learned, no checkpoint) or published as
    failed; ``task_spec`` is the suite's own, which the board's records must name."""
    failure = next((r for r in records if isinstance(r, FailureRecord)), None)
    if failure is not None:
        plan.published_failed.append((*cell_id(cell.info), failure.reason))
        return
    source = _checkpoint_of(board, cell) if cell.factory.kind == "learned" else None
    if cell.factory.kind == "learned" and source is None:
        plan.skipped.append((cell.info.row_name, cell.seed,
                             "learned, no checkpoint in the board: it would need training"))
        return
    _same_configuration(cell, records[0], task_spec)
    if source is not None:
        _copy_checkpoint(source, scratch, cell)
    plan.cells.append(cell)


@dataclass
class Reproduction:
    """A reproduction's plan, run summary, reproduced records and wall time."""

    plan: Plan
    summary: RunSummary
    records: list[Record]
    seconds: float

    @property
    def published(self) -> list[Record]:
        """The board's records of the cells that ran (what the reproduction compares)."""
        ran = {cell_id(c.info) for c in self.plan.cells}
        return [r for r in self.plan.published if record_id(r) in ran]

    @property
    def failed(self) -> bool:
        """Whether a cell failed here, or the store or the workers gave out."""
        s = self.summary
        return bool(s.failures or s.unstored or s.lost)


def reproduce(folder: str | Path | Board, *, suite: str | Path | Suite | None = None,
              tasks: Sequence[str] | None = None,
              approximators: Sequence[str] | None = None,
              splits: Sequence[str] | None = None, workers: int = 1,
              in_process: bool = False, store: str | Path | None = None,
              plugin_paths: Sequence[str | Path] = (),
              on_start: Callable[[Plan], None] | None = None,
              on_done: Callable[[Cell, str], None] | None = None) -> Reproduction:
    """Re-run the board in ``folder`` (or a :class:`Board` read already) into a scratch
    store, deleted afterwards (``store``: kept there, its cells recomputed), in
    ``workers`` processes (``in_process``: in this one); ``suite`` as :func:`board_suite`
    takes it, or a :class:`~lsbench.suites.Suite`; ``tasks``, ``approximators`` and
    ``splits`` select (:func:`plan_reproduction`). Raises :class:`InputError` for a folder
    that is not a board or a suite that did not make it; a cell that fails here is in the
    summary."""
    start = time.perf_counter()
    board = folder if isinstance(folder, Board) else read_board(folder)
    made_by = suite if isinstance(suite, Suite) else board_suite(board, suite)
    executor = SequentialExecutor() if in_process else ProcessExecutor(workers, plugin_paths)
    with _terminated_as_exit(), tempfile.TemporaryDirectory(
            prefix="lsbench-reproduce-") as scratch:
        plan = plan_reproduction(board, made_by, Path(scratch) / "checkpoints", tasks=tasks,
                                 approximators=approximators, splits=splits,
                                 plugin_paths=plugin_paths)
        if on_start is not None:
            on_start(plan)
        path = Path(store) if store is not None else Path(scratch) / "reproduced.sqlite"
        keys = {cell.key for cell in plan.cells}
        with Store(path) as opened:
            # force: a kept store recomputes, so what is compared was computed here, now.
            summary = run_suite(plan.cells, opened, executor=executor, force=True,
                                on_done=on_done)
            records = [r for r in opened.records(suite=made_by.name) if r.cell.key() in keys]
    return Reproduction(plan=plan, summary=summary, records=records,
                        seconds=time.perf_counter() - start)


class Terminated(BaseException):
    """A SIGTERM delivered while reproducing. Not an :class:`Exception`, nor the
    ``SystemExit`` a plugin's failure is recognised by, so that no handler of plugin
    failures takes it for one: it unwinds to the command, which exits 143."""

    code = 128 + signal.SIGTERM


@contextlib.contextmanager
def _terminated_as_exit() -> Iterator[None]:
    """While reproducing, a SIGTERM unwinds (:class:`Terminated`), so that the scratch
    folder and the workers are cleaned up as on any other way out; the previous handler
    is restored after. Only the main thread can set a handler: off it, nothing changes."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def terminate(signum: int, frame: FrameType | None) -> None:
        raise Terminated

    previous = signal.signal(signal.SIGTERM, terminate)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)
