"""Planning a run: a suite expanded into :class:`Cell` s, every name resolved.

A :class:`Cell` is pure data (the suite, one approximator spec and its class, one task
spec and its class, one seed, the registry's configuration and the cell's
:class:`~lsbench.storage.records.CellInfo`). :func:`expand` resolves every name of a
suite in one registry (approximators, tasks, splits) before any work, and keys each
cell by what determines its result: a key names the data by the identity of its
specification (:func:`lsbench.data.splits.dataset_hash`), never by its floats, so a
suite resumes on another machine and with the JIT on or off.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from lsbench.approximator import (
    Approximator,
    LabelledSet,
    accepted_fit_keywords,
)
from lsbench.data.splits import dataset_hash
from lsbench.errors import InputError, validation_problem
from lsbench.execution.split_workers import plugin_splits, suite_data_hash
from lsbench.learned.in_force import options_in_force, resolved_budget
from lsbench.plugins import Registry
from lsbench.storage.labels import configuration, describe_configuration
from lsbench.storage.provenance import stable_hash
from lsbench.storage.records import (
    CellInfo,
    options_hash,
)
from lsbench.suites import (
    MAX_SEED,
    ApproximatorSpec,
    Suite,
    TaskSpec,
    override_label,
    parse_label,
)
from lsbench.tasks import Task, make_task

__all__ = [
    "DEFAULT_MAX_CELLS",
    "MAX_CELLS_ENV",
    "ApproximatorRef",
    "Cell",
    "effective_options",
    "expand",
    "group_cells",
    "key_inputs",
    "max_cells_cap",
]

# A suite that expands to more cells than this is refused before any work (a typo in a
# grid or the seeds must not queue a month of cells); max_cells or $LSBENCH_MAX_CELLS
# raises the cap.
DEFAULT_MAX_CELLS = 100_000
MAX_CELLS_ENV = "LSBENCH_MAX_CELLS"
# An approximator given to the runner: a registry name or an Approximator subclass.
ApproximatorRef = str | type[Approximator]


@dataclass(frozen=True)
class Cell:
    """One unit of work: approximator × task × seed of a suite (picklable data)."""

    suite: Suite
    approximator: ApproximatorSpec
    factory: type[Approximator]
    options: dict[str, Any]
    task: TaskSpec
    task_class: type[Task]
    seed: int
    info: CellInfo
    # The registry the suite was expanded in (LSBENCH_PLUGINS, local files): where the
    # cell's splits and scenarios are read, in whichever process runs it.
    registry_config: tuple[str | None, tuple[str, ...]] = (None, ())
    cache: bool = True
    checkpoint_dir: Path | None = None
    # Data given to expand() directly (tests, notebooks); otherwise built from the suite.
    splits: Mapping[str, LabelledSet] | None = field(default=None, repr=False, compare=False)
    # The registry itself, in the process that expanded the suite; another process
    # rebuilds it from registry_config (it is not pickled: see __getstate__).
    registry: Registry | None = field(default=None, repr=False, compare=False)
    # The training budget the cell runs with, resolved from its approximator's presets
    # when the suite was expanded (None: an approximator without budgets): in its key
    # and provenance (see key_inputs).
    budget: dict[str, Any] | None = None

    def __getstate__(self) -> dict[str, Any]:
        return {**self.__dict__, "registry": None}

    @cached_property
    def key(self) -> str:
        return self.info.key()

    def label(self) -> str:
        return f"{self.info.row_name} · {self.info.task} · seed {self.seed}"

    def key_inputs(self) -> dict[str, Any]:
        """What the cell's ``options_hash`` covers besides its options (:func:`key_inputs`),
        as its records' provenance keeps them."""
        return key_inputs(self.approximator, self.task, self.budget)

    def options_in_force(self) -> dict[str, Any] | None:
        """The options the cell runs with, its budget applied (the seed aside), as its
        records' provenance keeps them; ``None`` for an approximator without budgets."""
        return None if self.budget is None else options_in_force(self.options, self.budget)


def group_cells(cells: Sequence[Cell]) -> list[list[Cell]]:
    """The cells by (configuration, seed), in order: a group shares one fit."""
    groups: dict[tuple[str, int], list[Cell]] = {}
    for cell in cells:
        groups.setdefault((cell.info.row_name, cell.seed), []).append(cell)
    return list(groups.values())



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


def _resolve(ref: ApproximatorRef, registry: Registry) -> type[Approximator]:
    if isinstance(ref, str):
        return registry.get(ref)
    if isinstance(ref, type) and issubclass(ref, Approximator):
        return ref
    raise InputError(f"not an approximator: {ref!r}", argument="approximator", value=repr(ref))


def _labelled_configuration(label: str, suite: Suite, registry: Registry) -> ApproximatorSpec:
    """The configuration a label the suite does not list names, ``HEAD[KEY=VALUE,...]``
    (:func:`~lsbench.suites.parse_label`): the suite's configuration labelled HEAD, or
    named HEAD when the suite lists that name once, else the registry's defaults of
    approximator HEAD; with those options set as ``--option`` sets them
    (:func:`_override`), so that ``--approximator 'chebyshev[degree=8]'`` and
    ``--approximator chebyshev --option chebyshev.degree=8`` are one board row."""
    head, options = parse_label(label)
    configurations = suite.configurations()
    base = [c for c in configurations if c.label == head] or [
        c for c in configurations if c.name == head]
    spec = (base[0] if len(base) == 1
            else ApproximatorSpec(name=registry.get(head).name, label=head))
    return _override(spec, registry.get(spec.name), suite, {str(spec.label): options})


def _configurations(suite: Suite, refs: Sequence[ApproximatorRef] | None,
                    registry: Registry) -> list[tuple[ApproximatorSpec, type[Approximator]]]:
    configurations = suite.configurations()
    if refs is None:
        chosen = list(configurations)
    else:
        chosen = []
        for ref in refs:
            name = ref if isinstance(ref, str) else getattr(ref, "name", None)
            matches = [c for c in configurations if name in (c.label, c.name)]
            if not matches and isinstance(ref, str) and "[" in ref:
                matches = [_labelled_configuration(ref, suite, registry)]
            chosen += matches or [ApproximatorSpec(name=_resolve(ref, registry).name,
                                                   label=_resolve(ref, registry).name)]
    if suite.reference not in {c.label for c in chosen}:
        chosen.insert(0, suite.approximator(suite.reference))
    out: dict[str, tuple[ApproximatorSpec, type[Approximator]]] = {}
    for spec in chosen:
        ref = next((r for r in refs or () if not isinstance(r, str)
                    and getattr(r, "name", None) == spec.name), spec.name)
        out.setdefault(str(spec.label), (spec, _resolve(ref, registry)))
    return list(out.values())


def _check_override_targets(
        configurations: Sequence[tuple[ApproximatorSpec, type[Approximator]]],
        overrides: Mapping[str, Mapping[str, Any]]) -> None:
    # A misspelt target (--option chebychev.degree=3) would otherwise run the defaults.
    known = sorted({str(spec.label) for spec, _ in configurations}
                   | {spec.name for spec, _ in configurations})
    for target in overrides:
        if target not in known:
            raise InputError(f"--option {target}.KEY=VALUE: no approximator {target!r} in this "
                             f"run (its approximators and labels: {', '.join(known)})",
                             argument="--option", value=target)


def max_cells_cap(max_cells: int | None = None) -> int:
    """The cap on a run's cells: ``max_cells``, else ``$LSBENCH_MAX_CELLS``, else
    :data:`DEFAULT_MAX_CELLS`."""
    if max_cells is None:
        raw = os.environ.get(MAX_CELLS_ENV, "").strip()
        if not raw:
            return DEFAULT_MAX_CELLS
        try:
            max_cells = int(raw)
        except ValueError:
            raise InputError(f"{MAX_CELLS_ENV} must be a positive integer, got {raw!r}",
                             argument=MAX_CELLS_ENV, value=raw) from None
    if isinstance(max_cells, bool) or max_cells < 1:
        raise InputError(f"max_cells must be a positive integer, got {max_cells!r}",
                         argument="max_cells", value=max_cells)
    return max_cells


def _seeds_of(spec: ApproximatorSpec, cls: type[Approximator], chosen: Sequence[int],
              suite_seeds: Sequence[int], *, reference: bool = False) -> list[int]:
    """The seeds a configuration runs: the chosen ones it keeps (its own ``seeds``, when
    it sets them, are a subset). A numeric approximator is deterministic, so it runs once,
    at its first seed of the suite's, and only when that seed is chosen; the reference
    runs there whatever is chosen, so that ``--seed 2`` adds no cell the suite lacks."""
    own = [s for s in (chosen if cls.kind == "learned" else suite_seeds)
           if spec.seeds is None or s in spec.seeds]
    if cls.kind == "learned":
        return own
    return own[:1] if own and (reference or own[0] in chosen) else []


def _check_cell_count(configurations: Sequence[tuple[ApproximatorSpec, type[Approximator]]],
                      seeds: Sequence[int], tasks: int, max_cells: int | None) -> None:
    count = sum(len(_seeds_of(spec, cls, seeds, seeds, reference=True))
                for spec, cls in configurations) * tasks
    cap = max_cells_cap(max_cells)
    if count > cap:
        raise InputError(f"the run expands to {count:,} cells, over the cap of {cap:,}: "
                         f"select fewer approximators, tasks or seeds, or raise the cap "
                         f"({MAX_CELLS_ENV}={count}, or max_cells)",
                         argument="max_cells", value=count)


def _override(spec: ApproximatorSpec, cls: type[Approximator], suite: Suite,
              overrides: Mapping[str, Mapping[str, Any]]) -> ApproximatorSpec:
    """``spec`` with its ``--option`` overrides, labelled by what they change
    (:func:`lsbench.suites.override_label`): another configuration, another label."""
    extra = {**overrides.get(spec.name, {}), **overrides.get(str(spec.label), {})}
    if not extra:
        return spec
    overridden = spec.model_copy(update={"options": {**spec.options, **extra}})
    after = effective_options(cls, overridden, suite, 0)
    try:
        before = effective_options(cls, spec, suite, 0)
    except InputError:  # the suite's own value is invalid and the override replaces it
        before = {}
    # An override that sets an option to the value it has changes nothing, not the label.
    changed = {k: after.get(k, v) for k, v in extra.items() if before.get(k) != after.get(k)}
    return overridden.model_copy(update={"label": override_label(spec, changed)})


def _refuse_label_clash(configurations: Sequence[tuple[ApproximatorSpec, type[Approximator]]],
                        suite: Suite) -> None:
    # After overrides two configurations may share a label: one row, two configurations.
    seen: dict[str, dict[str, Any]] = {}
    for spec, cls in configurations:
        config = configuration(cls.name, effective_options(cls, spec, suite, 0),
                               spec.key_inputs())
        first = seen.setdefault(str(spec.label), config)
        if first != config:
            raise InputError(f"label {spec.label!r} names two configurations: "
                             f"{describe_configuration(first)} and "
                             f"{describe_configuration(config)}; give one another label",
                             argument="approximators", value=spec.label)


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
        key = stable_hash([cls.name, effective_options(cls, spec, suite, 0),
                           *spec.key_inputs().values()])
        if key in seen:
            raise InputError(f"approximators {seen[key]!r} and {spec.label!r} have the same "
                             "options: one configuration is one board row, list it once",
                             argument="approximators", value=spec.label)
        seen[key] = str(spec.label)


def expand(
    suite: Suite,
    *,
    registry: Registry,
    approximators: Sequence[ApproximatorRef] | None = None,
    tasks: Sequence[str] | None = None,
    seeds: Sequence[int] | None = None,
    splits: Mapping[str, LabelledSet] | None = None,
    cache: bool = True,
    checkpoint_dir: Path | None = None,
    overrides: Mapping[str, Mapping[str, Any]] | None = None,
    max_cells: int | None = None,
    split_timeout: float | None = None,
    split_memory: int | None = None,
    isolate_splits: bool = False,
) -> list[Cell]:
    """The cells of ``suite``: configurations × seeds × tasks, in that nesting order.

    Learned approximators run on every seed; numeric ones, deterministic, on the first
    seed only.

    ``approximators`` (labels, names or classes; default: the suite's) selects or adds
    approximators: a label selects that configuration, a name every configuration of
    that name, a name the suite does not list gets the default spec, and a label it
    does not list, ``NAME[KEY=VALUE,...]``, is NAME's configuration with those options
    (:func:`_labelled_configuration`). The suite's
    reference is always included, so every board has its reference row. ``overrides``
    maps a name or label to options that replace the suite's (``--option
    NAME.KEY=VALUE``). ``tasks`` and ``seeds`` select among the suite's. ``splits``
    replaces the suite's data (tests); otherwise it is built by
    :func:`lsbench.data.splits.build_splits`.

    Every name is resolved here, in ``registry`` (the face's: ``lsbench run`` builds it
    from ``--plugin`` and ``LSBENCH_PLUGINS``, :func:`~lsbench.plugins.get_registry`):
    approximators, tasks and splits, so that an unknown or
    conflicting one fails the expansion before any work. Each cell carries the classes
    and the registry's configuration, where its worker reads splits and scenarios.

    An ``overrides`` target that names no approximator or label of the run is refused,
    as is a run of more than ``max_cells`` cells (:func:`max_cells_cap`). The splits are
    built here, each within ``split_timeout`` seconds (a run's ``--cell-timeout``; none
    by default): in this process, or, with ``isolate_splits``, those of plugins in a
    worker process (within ``split_memory`` bytes of address space, a run's
    ``--cell-memory``) that is killed past the limit, whatever the builder does
    (:func:`lsbench.execution.split_workers.suite_data_hash`).
    """
    chosen = _configurations(suite, approximators, registry)
    _check_override_targets(chosen, overrides or {})
    configurations = [(_override(spec, cls, suite, overrides or {}), cls)
                      for spec, cls in chosen]
    # The reference is the configuration the suite names, overridden or not.
    references = {id(new) for (new, _), (old, _) in zip(configurations, chosen, strict=True)
                  if old.label == suite.reference}
    task_specs = _select(suite.tasks, tasks, "task")
    chosen_seeds = list(seeds) if seeds is not None else list(suite.seeds)

    for seed in chosen_seeds:
        if not 0 <= seed <= MAX_SEED:
            raise InputError(f"a seed is between 0 and {MAX_SEED}, got {seed}",
                             argument="seed", value=seed)
    _check_cell_count(configurations, chosen_seeds, len(task_specs), max_cells)
    task_classes = {task.name: registry.task(task.name) for task in task_specs}
    for task in task_specs:
        make_task(task, task_classes[task.name])  # validate options before any work
    for spec, cls in configurations:
        _check_fit_keywords(spec, cls)
    _refuse_identical(configurations, suite)
    _refuse_label_clash(configurations, suite)
    # The splits are built now, once, so that a broken one fails the run before any cell,
    # and the cells find them in the cache; a plugin's in a worker process, when isolated.
    data_hash = dataset_hash(splits) if splits is not None else suite_data_hash(
        suite.dataset, registry, cache=cache, timeout=split_timeout, memory=split_memory,
        isolated=plugin_splits(suite.dataset, registry) if isolate_splits else ())
    cells: list[Cell] = []
    for spec, cls in configurations:
        # A numeric approximator is deterministic: one seed per suite, not one per seed.
        for seed in _seeds_of(spec, cls, chosen_seeds, suite.seeds,
                              reference=id(spec) in references):
            options = effective_options(cls, spec, suite, seed)
            # The budget preset's numbers are code, not options: resolved now, they enter
            # the cell's key and configuration hash, so that a preset resized since a
            # store's cells ran recomputes them instead of serving the old ones as cached,
            # and a board keeps the two apart.
            budget = resolved_budget(cls, options)
            for task in task_specs:
                inputs = key_inputs(spec, task, budget)
                configuration = {
                    "options": {k: v for k, v in options.items() if k != "seed"},
                    **inputs,
                    "versions": [str(cls.version), task_classes[task.name].version],
                    "data": data_hash}
                info = CellInfo(
                    suite=suite.name, task=task.name,
                    task_version=task_classes[task.name].version,
                    approximator=cls.name, approximator_version=str(cls.version),
                    approximator_kind=cls.kind,
                    options_hash=options_hash(options, inputs),
                    dataset_hash=data_hash, seed=seed,
                    reference=id(spec) in references,
                    config_hash=stable_hash(configuration),
                    label=spec.label if spec.label != cls.name else None,
                )
                cells.append(Cell(suite=suite, approximator=spec, factory=cls, options=options,
                                  task=task, task_class=task_classes[task.name], seed=seed,
                                  info=info, registry_config=registry.config, cache=cache,
                                  checkpoint_dir=checkpoint_dir, splits=splits,
                                  registry=registry, budget=budget))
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


def key_inputs(spec: ApproximatorSpec, task: TaskSpec,
               budget: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """What a cell's ``options_hash`` covers besides the options: ``fit``, ``max_cases``,
    the training data when a configuration chooses its own, the task spec, and the
    training budget ``budget`` (:func:`lsbench.learned.in_force.resolved_budget`) of an
    approximator with budget presets.

    The budget is here because a learned approximator's stored options name its preset
    (``budget="quick"``) but leave the preset's epochs, batch size, ... unset, and those
    numbers are code that changes: without them the key of a cell trained at 50 epochs
    would be the key of the same cell at 16, and a store would serve the first as the
    second's, cached. Absent (None) for other approximators, so their keys are the ones
    they had before (record schema 5)."""
    inputs = {**spec.key_inputs(), "task": task.model_dump(mode="json")}
    if budget is not None:
        inputs["budget"] = dict(budget)
    return inputs


