"""``lsbench run``: run a suite's cells, storing each as it finishes (resumable)."""

from __future__ import annotations

import argparse
from collections import Counter, defaultdict
from pathlib import Path
from typing import TYPE_CHECKING, Any

from lsbench.cli.options import add_plugin_argument
from lsbench.errors import InputError

if TYPE_CHECKING:
    from lsbench.execution.runner import (
        Cell,
        Executor,
        RunSummary,
    )


__all__ = ["register"]


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "run", help="run a benchmark suite and store the results",
        description="Run every (approximator × task × seed) cell of a suite. Cells already "
        "stored with the same provenance keys are skipped (use --force to recompute them). "
        "Exit code 1 if any cell failed; the other cells are stored all the same.")
    parser.add_argument("--suite", default="quick",
                        help="a shipped suite (quick, paper) or a suite JSON file [quick]")
    parser.add_argument("--approximator", dest="approximators", action="append",
                        metavar="NAME", help="run only this approximator (repeatable); the "
                        "suite's reference always runs")
    parser.add_argument("--task", dest="tasks", action="append", metavar="NAME",
                        help="run only this task (repeatable)")
    parser.add_argument("--seed", dest="seeds", action="append", type=int, metavar="N",
                        help="run only this seed (repeatable)")
    parser.add_argument("--store", metavar="PATH",
                        help="results store (default: $LSBENCH_STORE, else the user data dir)")
    add_plugin_argument(parser)
    parser.add_argument("--workers", type=int, default=1, metavar="N",
                        help="worker processes; each (approximator, seed) runs in one of "
                             "them, fitted once, so a crash fails only its cell [1]")
    parser.add_argument("--cell-timeout", type=float, metavar="SECONDS",
                        help="run each cell in a child process under this wall-time limit "
                        "(the fit included, for the first cell of an approximator and seed); "
                        "a cell that runs past it, or whose process dies, is recorded as "
                        "failed and the others go on [no limit]")
    parser.add_argument("--executor", choices=("local", "dask"), default="local",
                        help="local: this machine (in process, or --workers processes); "
                             "dask: a Dask distributed cluster [local]")
    parser.add_argument("--scheduler", metavar="ADDRESS",
                        help="with --executor dask: an existing scheduler (tcp://host:port); "
                             "without it a LocalCluster of --workers processes is started")
    parser.add_argument("--in-process", action="store_true",
                        help="run the cells in this process, unisolated (for debugging)")
    parser.add_argument("--force", action="store_true", help="recompute stored cells")
    parser.add_argument("--reuse-checkpoints", type=Path, metavar="DIR",
                        help="load learned approximators from DIR/<name>/seed-<seed> when "
                        "present, and save there after fitting otherwise")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.set_defaults(handler=handle)


def _summary_table(summary: RunSummary) -> Any:
    from rich.table import Table
    from rich.text import Text

    counts: dict[tuple[str, str], Counter[str]] = defaultdict(Counter)
    seconds: dict[tuple[str, str], float] = defaultdict(float)
    for cell, status, wall in summary.by_cell:
        key = (cell.info.approximator, cell.info.task)
        counts[key][status] += 1
        seconds[key] += wall
    table = Table(title=f"{summary.total} cells: {summary.ran} ran, {summary.skipped} "
                  f"already stored, {summary.failed} failed ({summary.wall_time_s:.1f} s)",
                  title_justify="left")
    for title in ("approximator", "task", "ok", "failed", "skipped", "time (s)"):
        table.add_column(title, justify="left" if title in ("approximator", "task") else "right")
    for (name, task), count in counts.items():
        table.add_row(Text(name), Text(task), str(count["ok"]),
                      Text(str(count["failed"]), style="red" if count["failed"] else ""),
                      str(count["skipped"]), f"{seconds[(name, task)]:.2f}")
    return table


def _executor(args: argparse.Namespace) -> Executor:
    from lsbench.execution.runner import ProcessExecutor, SequentialExecutor

    if args.scheduler is not None and args.executor != "dask":
        raise InputError("--scheduler needs --executor dask", argument="--scheduler",
                         value=args.scheduler)
    if args.executor == "dask":
        if args.cell_timeout is not None:
            raise InputError("--cell-timeout is for the local executor; Dask has its own "
                             "worker lifetimes", argument="--cell-timeout",
                             value=args.cell_timeout)
        from lsbench.execution.dask import DaskExecutor

        return DaskExecutor(args.scheduler, workers=max(args.workers, 2),
                            plugin_paths=args.plugins)
    if args.in_process:
        if args.workers > 1 or args.cell_timeout is not None:
            raise InputError("--in-process runs one cell at a time with no time limit: "
                             "drop --workers and --cell-timeout", argument="--in-process",
                             value=True)
        return SequentialExecutor()
    return ProcessExecutor(args.workers, args.plugins, cell_timeout=args.cell_timeout)


def handle(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
    from rich.text import Text

    from lsbench.execution.limits import check_cell_timeout, check_workers
    from lsbench.execution.runner import expand, run_suite
    from lsbench.results.store import Store, resolve_store_path
    from lsbench.suites import load_suite

    check_workers(args.workers, "--workers")
    check_cell_timeout(args.cell_timeout, "--cell-timeout")
    executor = _executor(args)
    suite = load_suite(args.suite)
    cells: list[Cell] = expand(suite, approximators=args.approximators, tasks=args.tasks,
                               seeds=args.seeds, plugin_paths=args.plugins,
                               checkpoint_dir=args.reuse_checkpoints)
    path = resolve_store_path(args.store)
    console, errors = Console(), Console(stderr=True)
    progress = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                        TimeElapsedColumn(), console=errors, disable=args.no_progress,
                        transient=False)
    with Store(path) as store, progress:
        bar = progress.add_task(f"suite {suite.name}", total=len(cells))

        def done(cell: Cell, status: str) -> None:
            progress.update(bar, advance=1, description=f"{cell.label()}: {status}")

        summary = run_suite(cells, store, executor=executor, force=args.force, on_done=done)
        progress.update(bar, description=f"suite {suite.name}")
    console.print(_summary_table(summary))
    for cell, reason in summary.failures:
        errors.print(Text(f"failed: {cell.label()}: {reason}", style="red"))
    console.print(Text(f"results in {path}"))
    return summary.exit_code
