"""The runner: expands a suite into cells, runs them, stores each one as it finishes.

A :class:`Cell` is pure data (the suite, one approximator spec and its class, one
task spec, one seed, and the cell's :class:`~lsbench.storage.records.CellInfo`); running it
is the module-level function :func:`run_cell`, which returns its records and never
raises for a failure of the approximator or the task: it returns a
:class:`~lsbench.storage.records.FailureRecord` with the reason. An :class:`Executor` maps
:func:`run_cell` over cells and yields them as they finish; the runner writes each
to the store in one transaction, so an interrupted run loses only cells in flight.

Cells whose key is already stored (latest attempt succeeded) are skipped unless
``force`` is set: rerunning a suite resumes it. A key names the data by the identity
of its specification (:func:`lsbench.data.splits.dataset_hash`), never by its floats,
so a suite resumes on another machine and with the JIT on or off.
"""

from __future__ import annotations

import contextlib
import inspect
import threading
import time
import traceback
from collections import OrderedDict
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from functools import cached_property
from pathlib import Path
from typing import Any, Protocol

from pydantic import ValidationError

from lsbench.approximator import (
    Approximator,
    LabelledSet,
    accepted_fit_keywords,
    data_identity,
    fit_approximator,
)
from lsbench.data.splits import build_splits, dataset_hash
from lsbench.errors import InputError, LsbenchError, PluginError, validation_problem
from lsbench.execution.isolation import Lost, run_isolated
from lsbench.execution.limits import check_cell_timeout, check_workers
from lsbench.storage.provenance import environment, providing_distribution, stable_hash
from lsbench.storage.records import (
    CellInfo,
    FailureRecord,
    Metric,
    MetricRecord,
    Provenance,
    options_hash,
)
from lsbench.storage.store import Holder, Store, StoreError
from lsbench.suites import MAX_SEED, ApproximatorSpec, Suite, TaskSpec
from lsbench.tasks import TaskContext, get_task, make_task

__all__ = [
    "ApproximatorRef",
    "Cell",
    "Claim",
    "Executor",
    "InfrastructureError",
    "ProcessExecutor",
    "RunSummary",
    "SequentialExecutor",
    "checkpoint_path",
    "effective_options",
    "expand",
    "failure_records",
    "group_cells",
    "load_plugins",
    "run_cell",
    "run_suite",
]

Record = MetricRecord | FailureRecord
# An approximator given to the runner: a registry name or an Approximator subclass.
ApproximatorRef = str | type[Approximator]
_REASON_MAX = 2000
_TRACEBACK_MAX = 4000
# A lease outlives a crashed holder on another host by at most this; a live runner
# renews its leases every third of it.
LEASE_TTL_S = 120.0
# Called with a group of cells just before it runs; returns those this runner may
# compute (the others are done or being computed by another run).
Claim = Callable[[Sequence["Cell"]], list["Cell"]]


class InfrastructureError(LsbenchError):
    """The machinery lost its workers (a Dask scheduler or worker pool), not a cell."""


@dataclass(frozen=True)
class Cell:
    """One unit of work: approximator × task × seed of a suite (picklable data)."""

    suite: Suite
    approximator: ApproximatorSpec
    factory: type[Approximator]
    options: dict[str, Any]
    task: TaskSpec
    seed: int
    info: CellInfo
    cache: bool = True
    checkpoint_dir: Path | None = None
    # Data given to expand() directly (tests, notebooks); otherwise built from the suite.
    splits: Mapping[str, LabelledSet] | None = field(default=None, repr=False, compare=False)

    @cached_property
    def key(self) -> str:
        return self.info.key()

    def label(self) -> str:
        return f"{self.info.row_name} · {self.info.task} · seed {self.seed}"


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
    the path), so the cells' approximator classes unpickle in the workers.
    """
    from lsbench.plugins import get_registry

    get_registry(plugin_paths)


def group_cells(cells: Sequence[Cell]) -> list[list[Cell]]:
    """The cells by (configuration, seed), in order: a group shares one fit."""
    groups: dict[tuple[str, int], list[Cell]] = {}
    for cell in cells:
        groups.setdefault((cell.info.row_name, cell.seed), []).append(cell)
    return list(groups.values())


def failure_records(cells: Sequence[Cell], exc: BaseException, started: datetime, *,
                    prefix: str = "") -> Iterator[tuple[Cell, list[Record]]]:
    """Each of ``cells`` as failed with the reason ``exc`` (a group that never ran)."""
    for cell in cells:
        yield cell, [_failure(cell, exc, started, 0.0, prefix=prefix)]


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
            yield cell, (_lost(cell, result) if isinstance(result, Lost) else result)


_LOST_TYPES = {"timeout": "TimeoutError", "crash": "WorkerCrash",
               "unpicklable": "PicklingError"}


def _lost(cell: Cell, lost: Lost) -> list[Record]:
    return [FailureRecord(cell=cell.info, provenance=_provenance(cell, lost.started,
                                                                  lost.wall_time_s),
                          error_type=_LOST_TYPES[lost.cause], reason=lost.reason[:_REASON_MAX])]


# -- expansion -------------------------------------------------------------------


def effective_options(cls: type[Approximator], spec: ApproximatorSpec, suite: Suite,
                       seed: int) -> dict[str, Any]:
    """The validated options of ``spec`` for ``seed``, as JSON-ready values."""
    options = dict(spec.options)
    fields = cls.Options.model_fields
    if "seed" in options:
        raise InputError(f"approximator {spec.name!r} sets options.seed; seeds come from the "
                         "suite's seeds", argument="options.seed", value=options["seed"],
                         where=spec.name)
    if "seed" in fields:
        options["seed"] = seed
    for option, value in (("budget", suite.budget.preset), ("epochs", suite.budget.epochs),
                          ("device", suite.budget.device)):
        if value is not None and option in fields and option not in options:
            options[option] = value
    try:
        return cls.Options(**options).model_dump(mode="json")
    except ValidationError as exc:
        problem = validation_problem(exc, fallback="options")
        raise InputError(f"approximator {spec.name!r} has an invalid option {problem.where!r}: "
                         f"{problem.message} (got {problem.value!r})",
                         argument=f"options.{problem.where}", value=problem.value,
                         where=spec.name) from None


def _resolve(ref: ApproximatorRef, plugin_paths: Sequence[str | Path]) -> type[Approximator]:
    if isinstance(ref, str):
        from lsbench.plugins import get_registry

        return get_registry(plugin_paths).get(ref)
    if isinstance(ref, type) and issubclass(ref, Approximator):
        return ref
    raise InputError(f"not an approximator: {ref!r}", argument="approximator", value=repr(ref))


def _configurations(suite: Suite, refs: Sequence[ApproximatorRef] | None,
                    plugin_paths: Sequence[str | Path]
                    ) -> list[tuple[ApproximatorSpec, type[Approximator]]]:
    configurations = suite.configurations()
    if refs is None:
        chosen = list(configurations)
    else:
        chosen = []
        for ref in refs:
            name = ref if isinstance(ref, str) else getattr(ref, "name", None)
            matches = [c for c in configurations if name in (c.label, c.name)]
            chosen += matches or [ApproximatorSpec(name=_resolve(ref, plugin_paths).name,
                                                   label=_resolve(ref, plugin_paths).name)]
    if suite.reference not in {c.label for c in chosen}:
        chosen.insert(0, suite.approximator(suite.reference))
    out: dict[str, tuple[ApproximatorSpec, type[Approximator]]] = {}
    for spec in chosen:
        ref = next((r for r in refs or () if not isinstance(r, str)
                    and getattr(r, "name", None) == spec.name), spec.name)
        out.setdefault(str(spec.label), (spec, _resolve(ref, plugin_paths)))
    return list(out.values())


def _override(spec: ApproximatorSpec, overrides: Mapping[str, Mapping[str, Any]]
              ) -> ApproximatorSpec:
    extra = {**overrides.get(spec.name, {}), **overrides.get(str(spec.label), {})}
    return spec.model_copy(update={"options": {**spec.options, **extra}}) if extra else spec


def _check_fit_keywords(spec: ApproximatorSpec, cls: type[Approximator]) -> None:
    accepted = accepted_fit_keywords(cls)
    unknown = sorted(set(spec.fit) - accepted) if accepted is not None else []
    if unknown:
        raise InputError(f"approximator {spec.label!r}: fit does not accept {unknown[0]!r} "
                         f"(its keywords: {', '.join(sorted(accepted or ())) or 'none'})",
                         argument=f"fit.{unknown[0]}", value=spec.fit[unknown[0]],
                         where=str(spec.label))


def _refuse_identical(configurations: Sequence[tuple[ApproximatorSpec, type[Approximator]]],
                      suite: Suite) -> None:
    # Two labels with the same options share cell keys: the second would silently read
    # the first one's results as its own.
    seen: dict[str, str] = {}
    for spec, cls in configurations:
        key = stable_hash([cls.name, effective_options(cls, spec, suite, 0), spec.fit,
                           spec.max_cases])
        if key in seen:
            raise InputError(f"approximators {seen[key]!r} and {spec.label!r} have the same "
                             "options: one configuration is one board row, list it once",
                             argument="approximators", value=spec.label)
        seen[key] = str(spec.label)


def expand(
    suite: Suite,
    *,
    approximators: Sequence[ApproximatorRef] | None = None,
    tasks: Sequence[str] | None = None,
    seeds: Sequence[int] | None = None,
    plugin_paths: Sequence[str | Path] = (),
    splits: Mapping[str, LabelledSet] | None = None,
    cache: bool = True,
    checkpoint_dir: Path | None = None,
    overrides: Mapping[str, Mapping[str, Any]] | None = None,
) -> list[Cell]:
    """The cells of ``suite``: configurations × seeds × tasks, in that nesting order.

    Learned approximators run on every seed; numeric ones, deterministic, on the first
    seed only.

    ``approximators`` (labels, names or classes; default: the suite's) selects or adds
    approximators: a label selects that configuration, a name every configuration of
    that name, and a name the suite does not list gets the default spec. The suite's
    reference is always included, so every board has its reference row. ``overrides``
    maps a name or label to options that replace the suite's (``--option
    NAME.KEY=VALUE``). ``tasks`` and ``seeds`` select among the suite's. ``splits``
    replaces the suite's data (tests); otherwise it is built by
    :func:`lsbench.data.splits.build_splits`.
    """
    configurations = [(_override(spec, overrides or {}), cls)
                      for spec, cls in _configurations(suite, approximators, plugin_paths)]
    task_specs = _select(suite.tasks, tasks, "task")
    chosen_seeds = list(seeds) if seeds is not None else list(suite.seeds)

    for seed in chosen_seeds:
        if not 0 <= seed <= MAX_SEED:
            raise InputError(f"a seed is between 0 and {MAX_SEED}, got {seed}",
                             argument="seed", value=seed)
    for task in task_specs:
        make_task(task)  # validate names and options before any work
    for spec, cls in configurations:
        _check_fit_keywords(spec, cls)
    _refuse_identical(configurations, suite)
    data = splits if splits is not None else build_splits(suite.dataset, cache=cache)
    data_hash = dataset_hash(data)
    cells: list[Cell] = []
    for spec, cls in configurations:
        # A numeric approximator is deterministic: one seed per suite, not one per seed.
        for seed in chosen_seeds if cls.kind == "learned" else chosen_seeds[:1]:
            options = effective_options(cls, spec, suite, seed)
            for task in task_specs:
                configuration = {
                    "options": {k: v for k, v in options.items() if k != "seed"},
                    "fit": spec.fit, "max_cases": spec.max_cases,
                    "task": task.model_dump(mode="json"),
                    "versions": [str(cls.version), get_task(task.name).version],
                    "data": data_hash}
                info = CellInfo(
                    suite=suite.name, task=task.name, task_version=get_task(task.name).version,
                    approximator=cls.name, approximator_version=str(cls.version),
                    approximator_kind=cls.kind,
                    options_hash=options_hash(options, _key_inputs(spec, task)),
                    dataset_hash=data_hash, seed=seed,
                    reference=(spec.label == suite.reference),
                    config_hash=stable_hash(configuration),
                    label=spec.label if spec.label != cls.name else None,
                )
                cells.append(Cell(suite=suite, approximator=spec, factory=cls, options=options,
                                  task=task, seed=seed, info=info, cache=cache,
                                  checkpoint_dir=checkpoint_dir, splits=splits))
    return cells


def _select(specs: Iterable[TaskSpec], names: Sequence[str] | None, what: str) -> list[TaskSpec]:
    available = {spec.name: spec for spec in specs}
    if names is None:
        return list(available.values())
    unknown = [n for n in names if n not in available]
    if unknown:
        raise InputError(f"unknown {what} {unknown[0]!r} for this suite (it has "
                         f"{', '.join(available)})", argument=what, value=unknown[0])
    return [available[n] for n in names]


# -- running one cell ------------------------------------------------------------

@dataclass
class _Fitted:
    approximator: Approximator | None
    fit_time_s: float | None
    error: BaseException | None = None
    checkpoint: str | None = None


def _predates_spec_identity(directory: Path, loaded: Approximator, cell: Cell) -> None:
    """Refuse a checkpoint that names its training set by content only (``train_hash``
    without ``train_spec_hash``): written before spec identity, it cannot be matched."""
    if (getattr(loaded, "train_spec_hash", None) is None
            and getattr(loaded, "train_hash", None) is not None):
        raise InputError(f"checkpoint {directory} predates specification identity: it "
                         "records its training set's content hash only (train_hash), no "
                         "train_spec_hash; re-fit it (delete that folder, or `lsbench fit`)",
                         argument="checkpoint.train_spec_hash", value=str(directory),
                         where=cell.label())


def check_checkpoint(directory: Path, loaded: Approximator, cell: Cell,
                     train_identity: str | None) -> None:
    """Refuse a checkpoint trained for another cell: the first of its approximator
    version, options or training set that differs is named in a one-line error.

    The version is read from ``checkpoint.json`` when the checkpoint has one; the
    training set's identity from the loaded model's ``train_spec_hash`` when it records
    one, compared with ``train_identity`` (:func:`~lsbench.approximator.data_identity`
    of the suite's train split): the identity of a specification, so a checkpoint
    trained on the same spec on another machine or code path is accepted. A checkpoint
    that records only the content ``train_hash`` predates that identity and is refused.
    """
    import json

    version: object = None
    manifest = directory / "checkpoint.json"
    if manifest.is_file():
        try:
            version = json.loads(manifest.read_text(encoding="utf-8")).get("version")
        except (OSError, ValueError, AttributeError):
            version = "unreadable"
    checks: list[tuple[str, object, object]] = [
        ("version", None if version is None else str(version),
         str(cell.info.approximator_version)),
        ("options", loaded.options.model_dump(mode="json"), cell.options),
        ("train_spec_hash", getattr(loaded, "train_spec_hash", None), train_identity),
    ]
    for field_name, got, want in checks:
        if field_name == "train_spec_hash":
            _predates_spec_identity(directory, loaded, cell)
        if got is None and field_name != "options":
            continue  # not recorded by this checkpoint format
        if got != want:
            def shown(v: object) -> str:
                return json.dumps(v, sort_keys=True, default=str)[:120]

            raise InputError(f"checkpoint {directory} does not match the cell: {field_name} "
                             f"is {shown(got)}, the suite needs {shown(want)}",
                             argument=f"checkpoint.{field_name}", value=str(directory),
                             where=cell.label())


def checkpoint_path(directory: str | Path, name: str, seed: int) -> Path:
    """Where ``--reuse-checkpoints DIR`` (and ``lsbench fit --out DIR``) keeps a checkpoint:
    ``DIR/<name>/seed-<seed>``, ``name`` the configuration's label in a sweep."""
    return Path(directory) / name / f"seed-{seed}"


class FitCache:
    """Fitted approximators of this process, by (approximator, options, data).

    The tasks of one approximator and seed share one fit; a fit that failed fails
    each of those cells with the same reason instead of being retried. With a
    checkpoint directory, a learned approximator is loaded from
    ``DIR/<name>/seed-<seed>`` when that exists and saved there after fitting.
    """

    def __init__(self, size: int = 2) -> None:
        self.size = size
        self._entries: OrderedDict[str, _Fitted] = OrderedDict()

    def clear(self) -> None:
        self._entries.clear()

    def get(self, cell: Cell, splits: Mapping[str, LabelledSet]) -> _Fitted:
        key = stable_hash([cell.info.approximator, cell.info.approximator_version,
                           cell.options, cell.approximator.fit, cell.info.dataset_hash,
                           str(cell.checkpoint_dir)])
        entry = self._entries.get(key)
        if entry is None:
            entry = self._fit(cell, splits)
            self._entries[key] = entry
            while len(self._entries) > self.size:
                self._entries.popitem(last=False)
        self._entries.move_to_end(key)
        return entry

    def _fit(self, cell: Cell, splits: Mapping[str, LabelledSet]) -> _Fitted:
        cls = cell.factory
        checkpoint = (checkpoint_path(cell.checkpoint_dir, cell.info.row_name, cell.seed)
                      if cell.checkpoint_dir is not None and cls.kind == "learned" else None)
        try:
            dataset = cell.suite.dataset
            train = splits[dataset.train_split] if dataset.train_split else None
            if checkpoint is not None and checkpoint.is_dir():
                loaded = _load_checkpoint(cls, checkpoint)
                if loaded is not None:
                    check_checkpoint(checkpoint, loaded, cell,
                                     data_identity(train) if train else None)
                    return _Fitted(loaded, None, checkpoint=str(checkpoint))
            approximator = cls(options=cls.Options(**cell.options))
            val = splits[dataset.val_split] if dataset.val_split else None
            if train is None and cls.kind == "learned":
                raise InputError(f"{cls.name} is learned but the suite has no train_split",
                                 argument="dataset.train_split", value=None)
            start = time.perf_counter()
            if train is not None:
                # Unwrapped: the failure record keeps the plugin's own exception type.
                approximator = fit_approximator(approximator, train, val=val,
                                                extra=cell.approximator.fit)
            elapsed = time.perf_counter() - start
            if not isinstance(approximator, Approximator) or not approximator.is_fitted:
                raise PluginError(f"{cls.name}.fit did not return a fitted approximator")
            if checkpoint is not None:
                approximator.save(checkpoint)
                (checkpoint / _OWN_CHECKPOINT).write_text("written by lsbench run\n")
            return _Fitted(approximator, elapsed)
        except Exception as exc:
            return _Fitted(None, None, exc)


FIT_CACHE = FitCache()
# Marks a checkpoint the runner saved itself: when it is corrupt, the runner refits it.
_OWN_CHECKPOINT = ".lsbench-run"


def _load_checkpoint(cls: type[Approximator], checkpoint: Path) -> Approximator | None:
    """The approximator saved in ``checkpoint``, or None to refit over a corrupt one the
    runner wrote; a corrupt checkpoint from elsewhere is a one-line InputError."""
    try:
        return cls.load(checkpoint)
    except Exception as exc:
        if (checkpoint / _OWN_CHECKPOINT).is_file():
            return None  # the runner's own: refit, and the save replaces it atomically
        reason = " ".join(str(exc).split())[:300]
        raise InputError(f"checkpoint {checkpoint} cannot be loaded ({type(exc).__name__}: "
                         f"{reason}); delete that folder to refit it, or pass another "
                         "--reuse-checkpoints DIR", argument="checkpoint",
                         value=str(checkpoint)) from None


def _key_inputs(spec: ApproximatorSpec, task: TaskSpec) -> dict[str, Any]:
    return {"fit": spec.fit, "max_cases": spec.max_cases, "task": task.model_dump(mode="json")}


def _provenance(cell: Cell, started: datetime, wall: float,
                checkpoint: str | None = None) -> Provenance:
    return Provenance(environment=environment(),
                      plugin=providing_distribution(cell.factory.__module__),
                      options=cell.options, key_inputs=_key_inputs(cell.approximator, cell.task),
                      timestamp=started, wall_time_s=wall, checkpoint=checkpoint)


def _failure(cell: Cell, exc: BaseException, started: datetime, wall: float,
             prefix: str = "") -> FailureRecord:
    text = f"{prefix}{type(exc).__name__}: {exc}"
    tb = "".join(traceback.format_exception(type(exc), exc, exc.__traceback__))
    return FailureRecord(cell=cell.info, provenance=_provenance(cell, started, wall),
                         error_type=type(exc).__name__, reason=text[:_REASON_MAX],
                         traceback=tb[-_TRACEBACK_MAX:])


def run_cell(cell: Cell) -> list[Record]:
    """Run one cell: fit (or reuse the fit), run the task, wrap its metrics as records.

    Any exception of the approximator or the task becomes one failure record with
    the reason; ``KeyboardInterrupt`` and ``SystemExit`` propagate.
    """
    started = datetime.now(UTC)
    start = time.perf_counter()
    try:
        splits = cell.splits if cell.splits is not None else build_splits(
            cell.suite.dataset, cache=cell.cache)
        fitted = FIT_CACHE.get(cell, splits)
        if fitted.error is not None:
            return [_failure(cell, fitted.error, started, time.perf_counter() - start,
                             prefix="fit failed: ")]
        assert fitted.approximator is not None
        context = TaskContext(suite=cell.suite, task=cell.task, approximator=cell.approximator,
                              splits=splits, fit_time_s=fitted.fit_time_s)
        metrics = make_task(cell.task).run(fitted.approximator, context, cell.seed)
        if not metrics or not all(isinstance(m, Metric) for m in metrics):
            raise PluginError(f"task {cell.task.name!r} returned no metrics or a non-Metric")
        names = [m.column for m in metrics]
        if len(set(names)) != len(names):
            raise PluginError(f"task {cell.task.name!r} returned a metric twice")
    except Exception as exc:
        return [_failure(cell, exc, started, time.perf_counter() - start)]
    provenance = _provenance(cell, started, time.perf_counter() - start, fitted.checkpoint)
    return [MetricRecord(cell=cell.info, provenance=provenance, metric=m) for m in metrics]


# -- running a suite -------------------------------------------------------------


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
