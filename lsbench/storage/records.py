"""The results schema: one record per (cell, metric), with its provenance.

A *cell* is one (suite, approximator, task, seed) unit of work. A task returns
:class:`Metric` values and knows nothing else; the runner wraps each in a
:class:`MetricRecord` that names the cell (:class:`CellInfo`) and says where and
with what it was measured (:class:`Provenance`). A cell that fails leaves one
:class:`FailureRecord` with the reason instead. Records are validated by pydantic
when written and when read, and carry :data:`SCHEMA_VERSION`.

The *cell key* (:meth:`CellInfo.key`) hashes exactly what determines a result:
suite, task and its version, approximator name, version and options hash, dataset
identity and seed. A rerun whose cells have the same keys can skip them (resume).

The dataset identity (:attr:`CellInfo.dataset_hash`, the field keeps its name) is a
digest of the specification of the suite's data
(:func:`lsbench.data.splits.dataset_hash`), so a cell has one key on every machine and
code path. Records of schema 1 and 2 hashed the splits' float content instead, which
another CPU or ``LSBENCH_NO_JIT=1`` changes in the last bits: they stay readable, but
their keys are not the ones a run computes now.

The options of a learned approximator name a training budget preset (``budget``) whose
numbers (epochs, batch size, ...) are code that may change between two runs. From record
schema 5 on, such a cell's key inputs carry the budget it ran with
(``key_inputs.budget``), so that the key changes with the preset's numbers and a store
never serves a cell trained under the old ones as this run's, and its provenance keeps
the options in force (:attr:`Provenance.options_in_force`) for the boards. Learned
cells of older records stay readable; their keys lack the budget, so a run computes them
again, and their boards derive the options in force from the presets installed now.

Per-case values
---------------
A metric that aggregates over cases (|e| over a split's test cases, pass/fail and
the ultimate bound over closed-loop cases, Lipschitz quotients over pairs) carries
its per-case values in :attr:`Metric.per_case` (a :class:`PerCase`: float64
little-endian, base64), so that boards recompute every statistic and interval from
them. Record schema 2 added it; records of schema 1 have none and still parse.
"""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any, Final, Literal

from pydantic import (
    AfterValidator,
    Field,
    SerializationInfo,
    SerializerFunctionWrapHandler,
    TypeAdapter,
    model_serializer,
)

from lsbench.approximator import Kind
from lsbench.components import FrozenModel, Identifier, Metric, Name, PerCase, finite
from lsbench.errors import escape_text
from lsbench.storage.provenance import Environment, stable_hash
from lsbench.suites import MAX_SEED, Suite

__all__ = [
    "RECORD_SCHEMA_VERSION",
    "SCHEMA_VERSION",
    "SPEC_IDENTITY_SCHEMA",
    "AnyRecord",
    "CellInfo",
    "FailureRecord",
    "Metric",
    "MetricRecord",
    "PerCase",
    "Provenance",
    "Record",
    "ResultsFile",
    "options_hash",
    "parse_record",
    "suite_hash",
]

# The store's layout version (lsbench.storage.store and its migrations): per-case values
# live inside the record JSON, so schema 2 records need no change of the tables.
SCHEMA_VERSION: Final = 1
# The version of one record's JSON: 2 added Metric.per_case and the cell's config_hash;
# 3 made cell.dataset_hash the specification identity of the data (was: its content).
# 4 added provenance.fit_time_s; 5 provenance.options_in_force and, in the key inputs of
# an approximator with training budgets, the budget it ran with (key_inputs.budget).
RECORD_SCHEMA_VERSION: Final = 5
RecordVersion = Literal[1, 2, 3, 4, 5]
# The first record schema whose dataset_hash is a specification identity.
SPEC_IDENTITY_SCHEMA: Final = 3
# Fields of CellInfo that identify a result; the others describe it.
KEY_FIELDS: tuple[str, ...] = (
    "suite", "task", "task_version", "approximator", "approximator_version",
    "options_hash", "dataset_hash", "seed",
)
class CellInfo(FrozenModel):
    """Which cell a record belongs to; :data:`KEY_FIELDS` identify it.

    ``dataset_hash`` is the identity of the suite's data: in records of schema
    :data:`SPEC_IDENTITY_SCHEMA` and later a digest of its specification, in older
    records a digest of its float content (see the module docstring).
    """

    suite: Identifier
    task: Identifier
    task_version: str
    approximator: Name
    approximator_version: str
    approximator_kind: Kind
    options_hash: str
    dataset_hash: str
    # Bounded as a suite's seeds are (numpy's 32-bit seeds), so an imported seed fits
    # the store's integer column and every seed a run can be given.
    seed: Annotated[int, Field(ge=0, le=MAX_SEED)]
    reference: bool = False
    # Hash of the configuration without the seed (version, options, fit, max_cases, task
    # spec, data): the seeds of one board row share it. None in schema 1 records.
    config_hash: str | None = None
    # The configuration's board row name (suite sweeps); None means the approximator's name.
    label: Name | None = None

    @property
    def row_name(self) -> str:
        """The board row this cell belongs to: its configuration's label, else its name."""
        return self.label or self.approximator

    def key(self) -> str:
        """The cell key: a stable hash of :data:`KEY_FIELDS`."""
        return stable_hash({name: getattr(self, name) for name in KEY_FIELDS}, length=32)


class Provenance(FrozenModel):
    """Where, when and with what a cell was computed.

    ``plugin`` is the distribution (``"name version"``) that provides the
    approximator, or ``None`` for one loaded from a local file; ``options`` are the
    approximator's full options (defaults included), whose hash is in the cell key;
    ``key_inputs`` the rest of what that hash covers (the spec's ``fit`` and
    ``max_cases``, the task spec), so that an imported record's hash can be
    recomputed (:func:`options_hash`); ``wall_time_s`` is the cell's own wall time,
    the fit included when this cell was the one that triggered it, and ``fit_time_s``
    that fit's part of it (``None``: this cell fitted nothing; records before schema 4
    do not say); ``fit_reused`` is true when the cell ran on a fit an earlier cell of the
    same run and process made (the other tasks of its approximator and seed), never a
    fit of an earlier run; ``checkpoint`` is the checkpoint directory the
    model was loaded from instead of being fitted (``None``: fitted in this run, or
    nothing to fit).

    ``options_in_force`` are the options that ran, for an approximator with training
    budgets (:func:`lsbench.learned.in_force.options_in_force`): ``options`` with the
    epochs, batch size, patience, grid stride and L-BFGS steps of its budget preset
    filled in, as resolved when the cell ran (the seed aside); ``None`` for an
    approximator without budgets (its options are what ran) and in records before schema
    5, whose boards derive them from the presets installed now. The budget itself is in
    ``key_inputs`` (``budget``), so the cell key covers it.
    """

    environment: Environment
    plugin: str | None = None
    options: dict[str, Any]
    key_inputs: dict[str, Any] | None = None
    options_in_force: dict[str, Any] | None = None
    timestamp: datetime
    wall_time_s: Annotated[float, Field(ge=0.0), AfterValidator(finite)]
    fit_time_s: Annotated[float, Field(ge=0.0), AfterValidator(finite)] | None = None
    checkpoint: str | None = None
    fit_reused: bool = False

    @model_serializer(mode="wrap")
    def _without_unsaid_fit_time(self, handler: SerializerFunctionWrapHandler) -> Any:
        # A record that fitted nothing (or predates schema 4) is written without the
        # field, so re-publishing older records leaves their JSON as it was.
        data = handler(self)
        if isinstance(data, dict) and data.get("fit_time_s") is None:
            data.pop("fit_time_s", None)
        if isinstance(data, dict) and data.get("options_in_force") is None:
            data.pop("options_in_force", None)  # likewise: before schema 5, or no budget
        if isinstance(data, dict) and not data.get("fit_reused"):
            data.pop("fit_reused", None)  # likewise: only a reused fit says so
        return data


class MetricRecord(FrozenModel):
    """One stored result: a metric of a cell, with its provenance."""

    schema_version: RecordVersion = RECORD_SCHEMA_VERSION
    status: Literal["ok"] = "ok"
    cell: CellInfo
    provenance: Provenance
    metric: Metric


class FailureRecord(FrozenModel):
    """A cell that did not complete, with the reason (and the exception's type)."""

    schema_version: RecordVersion = RECORD_SCHEMA_VERSION
    status: Literal["failed"] = "failed"
    cell: CellInfo
    provenance: Provenance
    # Free text of plugin code, escaped whenever a record is made or read (a store written
    # by an older lsbench): a control character reaches no board, terminal or page raw.
    error_type: Annotated[str, AfterValidator(escape_text)]
    reason: Annotated[str, Field(min_length=1), AfterValidator(escape_text)]
    traceback: Annotated[str, AfterValidator(escape_text)] = ""


# Either kind of stored record: what the store, the exchange and every report read.
Record = MetricRecord | FailureRecord


# Key inputs present only for some cells: the training data when a configuration chooses
# its own, and the resolved training budget of an approximator with budget presets
# (record schema 5; lsbench.execution.plan.key_inputs). Present, they enter the hash;
# absent, the hash is the one cells had before they existed.
_OPTIONAL_INPUTS = ("train_split", "train_size", "budget")


def options_hash(options: dict[str, Any], key_inputs: dict[str, Any]) -> str:
    """The ``options_hash`` of a cell: approximator options, ``fit``, ``max_cases``, task,
    ``train_split``/``train_size`` when the configuration sets them, and the training
    budget it ran with (``budget``) when its approximator has budget presets."""
    hashed = {"options": options, "fit": key_inputs.get("fit"),
              "max_cases": key_inputs.get("max_cases"), "task": key_inputs.get("task")}
    hashed.update({k: key_inputs[k] for k in _OPTIONAL_INPUTS if key_inputs.get(k) is not None})
    return stable_hash(hashed)


AnyRecord = Annotated[MetricRecord | FailureRecord, Field(discriminator="status")]
_RECORD = TypeAdapter(AnyRecord)


def parse_record(data: str | bytes | dict[str, Any]) -> MetricRecord | FailureRecord:
    """Validate one stored record (JSON text or a dict); raises pydantic's ValidationError."""
    if isinstance(data, dict):
        return _RECORD.validate_python(data)
    return _RECORD.validate_json(data)


def suite_hash(suite: Suite) -> str:
    """The hash of a suite's definition (32 hex digits): :func:`stable_hash` of its
    validated JSON without the fields at their defaults, so that two spellings of one
    suite hash alike, and a field the suite schema gains later (with a default) leaves
    the hash of an earlier file as it was."""
    return stable_hash(suite.model_dump(mode="json", exclude_defaults=True), length=32)


# The optional fields of a results file, left out of its JSON when absent, so that a file
# without them (every ``lsbench publish`` results.json) keeps its bytes.
_OPTIONAL_FIELDS: Final = ("suite_hash", "suite_definition")


class ResultsFile(FrozenModel):
    """The ``results.json`` of a published suite: every latest record of the suite.

    ``lsbench export`` also embeds the suite's definition (``suite_definition``, the
    validated :class:`~lsbench.suites.Suite`) and its hash (``suite_hash``, see
    :func:`suite_hash`), so that a file of a suite that is not shipped can be checked
    against the suite it was run from. Both are optional: a file without them (as
    ``lsbench publish`` writes) reads as before.
    """

    schema_version: RecordVersion = RECORD_SCHEMA_VERSION
    suite: Identifier
    suite_hash: str | None = None
    suite_definition: Suite | None = None
    records: tuple[AnyRecord, ...]

    @model_serializer(mode="wrap")
    def _without_absent(self, handler: SerializerFunctionWrapHandler,
                        info: SerializationInfo) -> dict[str, Any]:
        data: dict[str, Any] = handler(self)
        for name in _OPTIONAL_FIELDS:
            if data.get(name, ...) is None:
                del data[name]
        return data
