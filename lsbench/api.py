"""The Python API of the results: run a suite, read the store as pandas tables.

- :func:`run_suite`: ``lsbench run`` as a function (the same options, the same store);
- :func:`results`: the store as a tidy DataFrame, one row per (cell, metric, split),
  with the cell's configuration and provenance columns;
- :func:`board`: the leaderboard rows as a DataFrame (one row per suite, task and
  approximator, one column per metric), the rows ``lsbench leaderboard`` prints;
- :func:`per_case`: the per-case values the aggregates rest on, one row per case (a
  long frame, for a per-case plot or a test of one's own);
- :func:`board_rows` and :func:`load_records`: the same, as the library's objects.

pandas is imported inside the functions that return DataFrames: ``import lsbench``
stays light.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

from lsbench.errors import InputError

if TYPE_CHECKING:
    import pandas as pd

    from lsbench.execution.plan import Cell
    from lsbench.execution.runner import Executor, RunSummary
    from lsbench.plugins import Registry
    from lsbench.report.leaderboard import BoardRow
    from lsbench.storage.records import FailureRecord, MetricRecord
    from lsbench.storage.store import Store
    from lsbench.suites import Suite

    Record = MetricRecord | FailureRecord

__all__ = ["board", "board_rows", "check_run_options", "load_records", "make_executor",
           "per_case", "results", "run_suite", "series"]


@contextmanager
def _opened(store: Store | str | Path | None, *, readonly: bool = True) -> Iterator[Store]:
    from lsbench.storage.store import Store, resolve_store_path

    if isinstance(store, Store):
        yield store
        return
    path = resolve_store_path(store)
    if readonly and not path.exists():
        raise InputError(f"no results store at {path} (run `lsbench run` first, or pass "
                         "--store PATH)", argument="store", value=str(path))
    with Store(path, readonly=readonly) as opened:
        yield opened


def load_records(store: Store | str | Path | None = None, *, suite: str | None = None,
                 task: str | None = None) -> list[Record]:
    """The latest records of ``store`` (a :class:`Store`, a path, or ``None``: the default)."""
    with _opened(store) as opened:
        return opened.records(suite=suite, task=task)


def board_rows(store: Store | str | Path | None = None, *, suite: str | None = None,
               task: str | None = None, latest: bool = False,
               registry: Registry | None = None,
               plugins: Sequence[str | Path] = ()) -> list[BoardRow]:
    """The leaderboard rows of ``store`` (what ``lsbench leaderboard`` shows).

    ``latest`` keeps, per approximator, only the configuration run last. Each task's
    board is the one its declared metrics describe, read from ``registry``; without one,
    from the registry of the installed plugins and the ``plugins`` files, as
    ``lsbench leaderboard --plugin`` builds it (:func:`lsbench.plugins.get_registry`).
    Each row's ``configuration`` is its options in force (the training budget applied)
    and ``changed`` those set away from the approximator's defaults.
    """
    from lsbench.plugins import get_registry
    from lsbench.report.configuration import option_info
    from lsbench.report.leaderboard import board_rows as rows_of

    chosen = registry if registry is not None else get_registry(plugins)
    return rows_of(load_records(store, suite=suite, task=task),
                   chosen.metric_declarations(), latest=latest,
                   approximators=option_info(chosen))


_CELL_COLUMNS = ("suite", "task", "task_version", "approximator", "approximator_version",
                 "approximator_kind", "reference", "seed", "options_hash", "dataset_hash")
_ENVIRONMENT_COLUMNS = ("lsbench_version", "git_commit", "python", "numpy", "torch",
                        "platform", "machine", "cpu", "cpu_count")


def _tidy_row(record: Record) -> dict[str, Any]:
    from lsbench.storage.records import MetricRecord

    cell, prov = record.cell, record.provenance
    row: dict[str, Any] = {name: getattr(cell, name) for name in _CELL_COLUMNS}
    row["label"] = cell.row_name
    row["cell_key"] = cell.key()
    row["status"] = record.status
    if isinstance(record, MetricRecord):
        m = record.metric
        row |= {"split": m.split, "metric": m.name, "value": m.value, "unit": m.unit,
                "better": m.better, "reason": None}
    else:
        row |= {"split": None, "metric": None, "value": math.nan, "unit": None,
                "better": None, "reason": record.reason}
    env = prov.environment
    row |= {name: getattr(env, name) for name in _ENVIRONMENT_COLUMNS}
    row |= {"plugin": prov.plugin, "options": json.dumps(prov.options, sort_keys=True),
            "timestamp": prov.timestamp, "wall_time_s": prov.wall_time_s}
    return row


TIDY_COLUMNS: tuple[str, ...] = (
    *_CELL_COLUMNS[:4], "label", *_CELL_COLUMNS[4:], "cell_key", "status", "split",
    "metric", "value", "unit", "better",
    "reason", *_ENVIRONMENT_COLUMNS, "plugin", "options", "timestamp", "wall_time_s")


def results(store: Store | str | Path | None = None, *, suite: str | None = None,
            task: str | None = None) -> pd.DataFrame:
    """The latest results as a tidy DataFrame: one row per (cell, metric, split).

    Columns: the cell's configuration (suite, task, approximator, its ``label``: the
    suite's configuration label, the name for an unswept approximator; versions, kind,
    reference, seed, hashes, ``cell_key``), the metric (``status``, ``split``,
    ``metric``, ``value`` float64, ``unit``, ``better``) and the provenance (the
    environment's versions and hardware, ``plugin``, ``options`` as JSON,
    ``timestamp``, ``wall_time_s``). A failed cell is one row with ``status``
    ``"failed"``, no metric, ``value`` NaN and its ``reason``.
    """
    import pandas as pd

    frame = pd.DataFrame([_tidy_row(r) for r in load_records(store, suite=suite, task=task)],
                         columns=list(TIDY_COLUMNS))
    return frame.astype({"value": "float64"})


def series(store: Store | str | Path | None = None, *, metric: str = "train_loss",
           suite: str | None = None, task: str | None = None) -> pd.DataFrame:
    """The series of metric ``metric`` (default ``train_loss``: the cost task's per-epoch
    training history) as a tidy DataFrame: one row per point, with the cell's ``suite``,
    ``task``, ``approximator``, ``label``, ``seed`` and ``split``, then one column per
    named array of the series (for ``train_loss``: ``epoch``, ``train_loss`` and
    ``val_loss``, normalised MSEs). Records of the metric without a series give no rows.
    """
    import pandas as pd

    from lsbench.storage.records import MetricRecord

    rows: list[dict[str, Any]] = []
    for record in load_records(store, suite=suite, task=task):
        if not isinstance(record, MetricRecord) or record.metric.name != metric:
            continue
        arrays = record.metric.series or {}
        cell = record.cell
        head = {"suite": cell.suite, "task": cell.task, "approximator": cell.approximator,
                "label": cell.row_name, "seed": cell.seed, "split": record.metric.split}
        length = len(next(iter(arrays.values()), ()))
        rows.extend(head | {name: values[i] for name, values in arrays.items()}
                    for i in range(length))
    return pd.DataFrame(rows, columns=None if rows else
                        ["suite", "task", "approximator", "label", "seed", "split"])


def per_case(store: Store | str | Path | None = None, *, suite: str | None = None,
             task: str | None = None, split: str | None = None,
             metric: str | None = None) -> pd.DataFrame:
    """The per-case values of the latest results as a long DataFrame: one row per case.

    A task stores the values each aggregate rests on with one metric per kind (the
    accuracy task: ``abs_error`` = |ζ̂ − ζ| per case, in 1/time, on ``mae``; the signed
    error on ``bias``; 0/1 on ``frac_within_1e-3``). Columns: ``suite``, ``task``,
    ``label`` (the configuration's row name), ``approximator``, ``reference``, ``seed``,
    ``split``, ``metric`` (the name it is stored on), ``kind``, ``case`` (the case's
    index in its split, int64), ``value`` (float64, NaN where the case was not measured),
    ``unit`` and ``cell_key``. ``split`` and ``metric`` select, like ``suite`` and
    ``task``; records without per-case values give no rows.
    """
    import numpy as np
    import pandas as pd

    from lsbench.storage.records import MetricRecord

    parts = []
    for record in load_records(store, suite=suite, task=task):
        if not isinstance(record, MetricRecord) or record.metric.per_case is None:
            continue
        m, cell, cases = record.metric, record.cell, record.metric.per_case
        if (split is not None and m.split != split) or (metric is not None
                                                        and m.name != metric):
            continue
        values = cases.values()
        parts.append(pd.DataFrame({
            "suite": cell.suite, "task": cell.task, "label": cell.row_name,
            "approximator": cell.approximator, "reference": cell.reference,
            "seed": cell.seed, "split": m.split, "metric": m.name, "kind": cases.kind,
            "case": np.arange(values.size, dtype=np.int64), "value": values,
            "unit": m.unit, "cell_key": cell.key()}))
    if not parts:
        dtypes = {"reference": "bool", "seed": "int64", "case": "int64", "value": "float64"}
        return pd.DataFrame({name: pd.Series(dtype=dtypes.get(name, "object"))
                             for name in PER_CASE_COLUMNS})
    return pd.concat(parts, ignore_index=True)


PER_CASE_COLUMNS: tuple[str, ...] = (
    "suite", "task", "label", "approximator", "reference", "seed", "split", "metric",
    "kind", "case", "value", "unit", "cell_key")


def board(store: Store | str | Path | None = None, *, suite: str | None = None,
          task: str | None = None, latest: bool = False,
          registry: Registry | None = None,
          plugins: Sequence[str | Path] = ()) -> pd.DataFrame:
    """The leaderboard rows as a DataFrame, ranked as on the leaderboard.

    One row per (suite, task, configuration): the row's fields (``rank``, ``label``:
    the row's name, the approximator's for an unswept one; ``kind``, ``status``,
    ``seeds``, ``failure`` …, ``options`` as JSON, like :func:`results`'s, and as JSON
    too ``configuration``, the options in force, and ``changed``, those set away from
    the approximator's defaults) then one
    float64 column per metric (``split/name``), NaN where a row lacks it. ``registry``
    and ``plugins`` as for :func:`board_rows`.
    """
    import pandas as pd

    rows = board_rows(store, suite=suite, task=task, latest=latest, registry=registry,
                      plugins=plugins)
    flat = []
    for row in rows:
        data = row.model_dump(mode="python")
        metrics = data.pop("metrics")
        data.pop("better")
        for name in ("options", "configuration", "changed"):
            data[name] = json.dumps(data[name], sort_keys=True)
        flat.append({**data, **metrics})
    metric_names = sorted({k for row in rows for k in row.metrics})
    from lsbench.report.leaderboard import BoardRow

    fixed = [n for n in BoardRow.model_fields if n not in ("metrics", "better")]
    frame = pd.DataFrame(flat, columns=[*fixed, *metric_names])
    return frame.astype(dict.fromkeys(metric_names, "float64"))


# -- running -----------------------------------------------------------------------


def check_run_options(*, workers: int = 1, cell_timeout: float | None = None,
                      executor: str = "local", scheduler: str | None = None,
                      in_process: bool = False, cell_memory: int | None = None) -> None:
    """Refuse options of ``lsbench run`` that do not go together (:class:`InputError`)."""
    from lsbench.execution.limits import check_cell_memory, check_cell_timeout, check_workers

    check_workers(workers, "--workers")
    check_cell_timeout(cell_timeout, "--cell-timeout")
    check_cell_memory(cell_memory, "--cell-memory")
    if executor not in ("local", "dask"):
        raise InputError(f"--executor is local or dask, got {executor!r}",
                         argument="--executor", value=executor)
    if scheduler is not None and executor != "dask":
        raise InputError("--scheduler needs --executor dask", argument="--scheduler",
                         value=scheduler)
    if executor == "dask" and cell_timeout is not None:
        raise InputError("--cell-timeout is for the local executor; Dask has its own "
                         "worker lifetimes", argument="--cell-timeout", value=cell_timeout)
    if executor == "dask" and cell_memory is not None:
        raise InputError("--cell-memory is for the local executor; Dask has its own "
                         "worker memory limits", argument="--cell-memory", value=cell_memory)
    if in_process and (workers > 1 or cell_timeout is not None):
        raise InputError("--in-process runs one cell at a time with no time limit: "
                         "drop --workers and --cell-timeout", argument="--in-process",
                         value=True)
    if in_process and cell_memory is not None:
        raise InputError("--in-process runs the cells in this process, with no memory "
                         "limit of their own: drop --cell-memory", argument="--in-process",
                         value=True)


def make_executor(*, workers: int = 1, cell_timeout: float | None = None,
                  executor: str = "local", scheduler: str | None = None,
                  in_process: bool = False, plugins: Sequence[str | Path] = (),
                  on_notice: Callable[[str], None] | None = None,
                  cell_memory: int | None = None) -> Executor:
    """The executor ``lsbench run``'s options describe (checked; :class:`InputError`).
    ``on_notice(message)``: what the executor says as it runs (a lost Dask worker)."""
    from lsbench.execution.runner import ProcessExecutor, SequentialExecutor

    check_run_options(workers=workers, cell_timeout=cell_timeout, executor=executor,
                      scheduler=scheduler, in_process=in_process, cell_memory=cell_memory)
    if executor == "dask":
        from lsbench.execution.dask import DaskExecutor

        return DaskExecutor(scheduler, workers=max(workers, 2), plugin_paths=plugins,
                            on_notice=on_notice)
    if in_process:
        return SequentialExecutor()
    return ProcessExecutor(workers, plugins, cell_timeout=cell_timeout,
                           cell_memory=cell_memory)


def run_suite(
    suite: str | Path = "quick",
    *,
    store: Store | str | Path | None = None,
    approximators: Sequence[str] | None = None,
    tasks: Sequence[str] | None = None,
    seeds: Sequence[int] | None = None,
    plugins: Sequence[str | Path] = (),
    workers: int = 1,
    cell_timeout: float | None = None,
    executor: str = "local",
    scheduler: str | None = None,
    in_process: bool = False,
    force: bool = False,
    reuse_checkpoints: str | Path | None = None,
    options: Mapping[str, Mapping[str, Any]] | None = None,
    on_start: Callable[[Sequence[Cell]], None] | None = None,
    on_done: Callable[[Cell, str], None] | None = None,
    on_wait: Callable[[str], None] | None = None,
    cell_memory: int | None = None,
) -> RunSummary:
    """Run a suite into a store, as ``lsbench run`` does, with the same options.

    ``suite`` is a shipped suite's name or a suite JSON file; ``store`` a
    :class:`Store`, a path, or ``None`` (``$LSBENCH_STORE``, else the user data
    directory). ``approximators`` are names, labels of the suite's or configuration
    labels such as ``chebyshev[degree=8]`` (:func:`lsbench.execution.plan.expand`).
    ``options`` maps an approximator name or label to options replacing the
    suite's (``--option NAME.KEY=VALUE``). Cells already stored are skipped unless
    ``force``; with ``approximators`` that do not name the reference, ``force``
    recomputes theirs only: the reference, added for its board row, is run only where
    it is not stored (name it to recompute it too). Returns the
    :class:`~lsbench.execution.runner.RunSummary` (``exit_code`` 1 when a cell
    failed). ``on_start(cells)`` is called once the suite is expanded and
    ``on_done(cell, status)`` after each cell is stored (a progress bar);
    ``on_wait(message)`` when the run waits for cells another run holds, or loses a
    Dask worker. ``cell_timeout`` (seconds) and ``cell_memory`` (bytes of address space,
    RLIMIT_AS) bound each cell's worker process, and the worker that builds the suite's
    plugin splits; unless ``in_process``, plugin code runs only in worker processes,
    whose output is kept out of this one's and whose every process is killed when it
    ends. The
    low-level runner over explicit cells is :func:`lsbench.execution.runner.run_suite`.
    """
    from lsbench.execution import runner
    from lsbench.execution.plan import expand
    from lsbench.plugins import get_registry
    from lsbench.suites import load_suite

    plugin_paths = tuple(str(p) for p in plugins)
    chosen = make_executor(workers=workers, cell_timeout=cell_timeout, executor=executor,
                           scheduler=scheduler, in_process=in_process, plugins=plugin_paths,
                           on_notice=on_wait, cell_memory=cell_memory)
    loaded = load_suite(suite)
    checkpoints = Path(reuse_checkpoints) if reuse_checkpoints is not None else None
    cells = expand(loaded, registry=get_registry(plugin_paths), approximators=approximators,
                   tasks=tasks, seeds=seeds, checkpoint_dir=checkpoints, overrides=options,
                   split_timeout=cell_timeout, split_memory=cell_memory,
                   isolate_splits=not in_process)
    if on_start is not None:
        on_start(cells)
    with _opened(store, readonly=False) as opened:
        _refuse_label_clash(cells, opened)
        return runner.run_suite(cells, opened, executor=chosen, force=force,
                                unforced=_added_reference(cells, loaded, approximators),
                                on_done=on_done, on_wait=on_wait)


def _added_reference(cells: Sequence[Cell], suite: Suite,
                     approximators: Sequence[str] | None) -> set[str]:
    """The keys of the reference's cells when the run chose approximators that do not
    name it (its label or its name): the run adds the reference for its board row, and
    ``force`` leaves those cells as stored."""
    if approximators is None:
        return set()
    reference = suite.approximator(suite.reference)
    if {str(reference.label), reference.name} & {str(a) for a in approximators}:
        return set()
    return {cell.key for cell in cells if cell.info.reference}


def _refuse_label_clash(cells: Sequence[Cell], store: Store) -> None:
    """Refuse a run whose label the store holds for another configuration (a suite entry
    whose options were edited under its old label): one board row, two configurations;
    or whose suite name the store holds on another dataset (two suite files of one name,
    or a suite whose data was edited): one board, two references
    (:func:`lsbench.storage.labels.dataset_clash`). Both before any cell runs."""
    from lsbench.execution.plan import key_inputs
    from lsbench.storage.labels import (
        configuration,
        dataset_clash,
        first_clash,
        record_configuration,
    )

    suites = {cell.info.suite for cell in cells}
    records = {suite: store.records(suite=suite) for suite in sorted(suites)}
    for suite, of_suite in records.items():
        problem = dataset_clash(suite, of_suite, {cell.info.dataset_hash for cell in cells
                                                  if cell.info.suite == suite},
                                store=str(store.path), what="this run's suite")
        if problem is not None:
            raise InputError(problem, argument="--store", value=str(store.path),
                             where=f"suite {suite!r}")
    stored = [(r.cell, record_configuration(r)) for of_suite in records.values()
              for r in of_suite]
    clash = first_clash(((cell.info, configuration(cell.info.approximator, cell.options,
                                                   key_inputs(cell.approximator, cell.task)))
                         for cell in cells), before=stored)
    if clash is not None:
        raise InputError(f"{clash} (the second is this run's, the first in the store "
                         f"{store.path}): give the configuration another label, or drop "
                         "the stored one from the store", argument="--store",
                         value=str(store.path))
