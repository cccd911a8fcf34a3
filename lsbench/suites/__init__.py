"""Benchmark suites as data: what to run, on which data, with which budgets and seeds.

A suite is a JSON document validated by :class:`Suite`. Those that ship with lsbench
(:func:`shipped_suites`; each one's own ``description`` says what it is) include
``quick`` (every built-in approximator and every task, minutes on a laptop) and
``paper`` (the data of section ``sec-sims``, with each learned approximator's ``paper``
training budget: ``lsbench list --options NAME`` lists its presets).
:func:`load_suite` takes a shipped name or the path of a JSON file.
"""

from __future__ import annotations

import itertools
import json
import math
import re
from collections import Counter
from collections.abc import Iterator
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal, Self

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from lsbench.errors import InputError, input_file_problem, validation_problem

__all__ = [
    "ApproximatorSpec",
    "Budget",
    "SplitSpec",
    "Suite",
    "SuiteData",
    "TaskSpec",
    "load_suite",
    "override_label",
    "parse_label",
    "shipped_suite_text",
    "shipped_suites",
]

# Upper bounds, so that a suite cannot ask for more memory or time than a machine has:
# cases per split, grid nodes, seeds (numpy's 32-bit seeds), list lengths, epochs.
MAX_SIZE = 50_000
MAX_N = 2001
MAX_SEED = 2**32 - 1
MAX_ITEMS = 100
MAX_EPOCHS = 100_000
MAX_SUITE_BYTES = 1 << 20

# Names become folder and file names when published: ASCII letters, digits, "_", ".", "-".
Name = Annotated[str, Field(min_length=1, max_length=100, pattern=r"^[A-Za-z0-9][A-Za-z0-9_.\-]*$")]


class _Spec(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class SplitSpec(_Spec):
    """One split of the suite, drawn from a split of :mod:`lsbench.data.datasets`.

    ``split`` names the :data:`lsbench.data.datasets.SPLITS` entry (default: the name the
    suite gives it); ``size`` its number of cases (default: that split's own);
    ``n`` its grid size (default: the dataset's; the ``grid-*`` splits fix their own).
    """

    split: str | None = None
    size: Annotated[int, Field(ge=1, le=MAX_SIZE)] | None = None
    n: Annotated[int, Field(ge=7, le=MAX_N)] | None = None


class SuiteData(_Spec):
    """The suite's data section: named splits on the uniform grid ``[0, A]`` with ``n`` nodes.

    Each split becomes one :class:`lsbench.data.datasets.DatasetSpec` (split, size, seed,
    grid) when it is built; this class only names and sizes them.

    Every split derives from the base ``seed`` (each with a stream of its own), and is
    labelled by the exact operator. ``train_split`` and ``val_split`` are what learned
    approximators fit on.
    """

    seed: Annotated[int, Field(ge=0, le=MAX_SEED)] = 0
    n: Annotated[int, Field(ge=7, le=MAX_N)] = 501
    A: Annotated[float, Field(gt=0.0, le=1e3)] = 1.0
    splits: dict[Name, SplitSpec] = Field(min_length=1, max_length=MAX_ITEMS)
    train_split: str | None = "train"
    val_split: str | None = "val"

    @model_validator(mode="after")
    def _named_splits_exist(self) -> Self:
        for role in ("train_split", "val_split"):
            name = getattr(self, role)
            if name is not None and name not in self.splits:
                raise ValueError(f"{role} {name!r} is not one of the splits {sorted(self.splits)}")
        return self


class ApproximatorSpec(_Spec):
    """An approximator of the suite: its registry name and options (one configuration).

    The same ``name`` may be listed many times with different options (a sweep); each
    configuration is one board row, shown by its ``label``. ``grid`` is the compact
    form of a sweep: ``{"degree": [8, 12]}`` expands (:meth:`configurations`) to one
    configuration per combination, labelled ``chebyshev[degree=8]`` and so on.
    ``max_cases`` caps the cases each task evaluates (and the batch the cost task
    times), for baselines that exist to be slow; ``fit`` holds extra keyword
    arguments of ``fit``.
    """

    name: Annotated[str, Field(min_length=1, max_length=100,
                               description="registry name of the approximator")]
    label: Name | None = Field(default=None, description=(
        "the configuration's board row name (default: the name, or name[key=value,...] of "
        "its options when the name is listed more than once)"))
    options: dict[str, Any] = Field(default_factory=dict,
                                    description="options of the approximator's Options model")
    grid: dict[str, Annotated[list[Any], Field(min_length=1, max_length=MAX_ITEMS)]] | None = Field(
        default=None, description="option -> values: one configuration per combination")
    fit: dict[str, Any] = Field(default_factory=dict,
                                description="extra keyword arguments of fit")
    max_cases: Annotated[int, Field(ge=1, le=MAX_SIZE)] | None = Field(
        default=None, description="cap on the cases each task evaluates")
    train_split: Name | None = Field(default=None, description=(
        "the split this configuration fits on (default: the suite's train_split), e.g. "
        "the adaptive split for an operator trained on adaptive trajectories"))
    seeds: tuple[Annotated[int, Field(ge=0, le=MAX_SEED)], ...] | None = Field(
        default=None, min_length=1, max_length=MAX_ITEMS, description=(
            "the suite's seeds this configuration runs (default: all of them), e.g. one "
            "seed of a configuration that is costly to train"))
    train_size: Annotated[int, Field(ge=1, le=MAX_SIZE)] | None = Field(
        default=None, description="fit on the first train_size cases of the train split "
                                  "only (a data-efficiency sweep)")

    @model_validator(mode="after")
    def _grid_apart_from_options(self) -> Self:
        both = sorted(set(self.grid or {}) & set(self.options))
        if both:
            raise ValueError(f"option {both[0]!r} is both in options and in grid")
        if "seed" in (self.grid or {}):
            raise ValueError("grid.seed: seeds come from the suite's seeds")
        combinations = math.prod(len(v) for v in (self.grid or {}).values())
        if combinations > MAX_ITEMS:
            raise ValueError(f"grid gives {combinations} configurations, more than {MAX_ITEMS}")
        return self

    def key_inputs(self) -> dict[str, Any]:
        """What, besides its options, makes this configuration's cells what they are:
        ``fit``, ``max_cases`` and, when set, ``train_split`` and ``train_size`` (left out
        when unset, so that configurations without them keep their keys)."""
        out: dict[str, Any] = {"fit": self.fit, "max_cases": self.max_cases}
        if self.train_split is not None:
            out["train_split"] = self.train_split
        if self.train_size is not None:
            out["train_size"] = self.train_size
        return out

    def configurations(self) -> list[ApproximatorSpec]:
        """This spec without its grid: one spec per combination, each with its label."""
        if not self.grid:
            return [self]
        keys = sorted(self.grid)
        out = []
        for values in itertools.product(*(self.grid[k] for k in keys)):
            combo = dict(zip(keys, values, strict=True))
            label = f"{self.label or self.name}[{_describe(combo)}]"
            out.append(self.model_copy(update={"options": {**self.options, **combo},
                                               "grid": None, "label": label}))
        return out


def _describe(options: dict[str, Any]) -> str:
    return ",".join(f"{key}={json.dumps(value) if not isinstance(value, str) else value}"
                    for key, value in sorted(options.items()))


def override_label(spec: ApproximatorSpec, changed: dict[str, Any]) -> str:
    """The label of ``spec`` once the options ``changed`` override its own (``--option``).

    The options a label already shows are kept and the changed ones added or replaced:
    ``gp-profile[nu=2.5]`` with ``points=16`` is ``gp-profile[nu=2.5,points=16]``, an
    unswept ``chebyshev`` with ``degree=8`` is ``chebyshev[degree=8]``, and a label of the
    suite's own (``cheb-12``) gains them in brackets: a label never names options that
    the configuration does not have.
    """
    label = str(spec.label or spec.name)
    if not changed:
        return label
    prefix, shown = label, {}
    if label.endswith("]") and "[" in label:
        head, _, inner = label[:-1].partition("[")
        keys = [item.partition("=")[0] for item in inner.split(",")]
        candidate = {k: spec.options[k] for k in keys if k in spec.options}
        if _describe(candidate) == inner:
            prefix, shown = head, candidate
    return f"{prefix}[{_describe({**shown, **changed})}]"


def _top_level_items(inner: str) -> list[str]:
    """``inner`` split at the commas outside brackets, braces and quotes (a JSON value
    such as ``[1,2]`` or ``"a,b"`` keeps its commas)."""
    items, depth, quote, start = [], 0, False, 0
    for index, char in enumerate(inner):
        if char == '"' and (index == 0 or inner[index - 1] != "\\"):
            quote = not quote
        elif not quote and char in "[{":
            depth += 1
        elif not quote and char in "]}":
            depth -= 1
        elif not quote and depth == 0 and char == ",":
            items.append(inner[start:index])
            start = index + 1
    items.append(inner[start:])
    return items


def parse_label(label: str) -> tuple[str, dict[str, Any]]:
    """A configuration label read back: ``chebyshev[degree=8]`` -> ``("chebyshev",
    {"degree": 8})``; a plain name -> ``(name, {})``.

    The inverse of the labels :meth:`ApproximatorSpec.configurations` and
    :func:`override_label` write: ``NAME[KEY=VALUE,...]``, each VALUE read as JSON when
    it parses, else as a string (a string may hold commas: ``b=c,d`` is ``"c,d"``). The
    head may be a registry name or a suite's own label
    (``cheb-12[degree=10]``). A label with a ``[`` that is not of this form is an
    :class:`InputError` naming it.
    """
    text = label.strip()
    if "[" not in text and "]" not in text:
        return text, {}
    head, _, rest = text.partition("[")

    def refuse(why: str) -> InputError:
        return InputError(f"approximator {label!r} is not NAME or NAME[KEY=VALUE,...]: {why}",
                          argument="approximator", value=label)

    if not head.strip():
        raise refuse("no name before '['")
    if not rest.endswith("]"):
        raise refuse("no closing ']'")
    items: list[str] = []
    for item in _top_level_items(rest[:-1]):
        # A string value is written as it is (``b=c,d``): a piece without "=" continues it.
        if "=" not in item and items:
            items[-1] += f",{item}"
        else:
            items.append(item)
    options: dict[str, Any] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        if not sep or not key.strip():
            raise refuse(f"{item.strip()!r} is not KEY=VALUE")
        try:
            value: Any = json.loads(raw)
        except json.JSONDecodeError:
            value = raw.strip()
        if key.strip() in options:
            raise refuse(f"option {key.strip()!r} is given twice")
        options[key.strip()] = value
    return head.strip(), options


def _labelled(specs: tuple[ApproximatorSpec, ...]) -> list[ApproximatorSpec]:
    """Every configuration of ``specs``, each with its label set."""
    expanded = [c for spec in specs for c in spec.configurations()]
    counts = Counter(c.name for c in expanded)
    out = []
    for c in expanded:
        if c.label is None:
            label = c.name if counts[c.name] == 1 or not c.options else (
                f"{c.name}[{_describe(c.options)}]")
            c = c.model_copy(update={"label": label})
        out.append(c)
    return out


class TaskSpec(_Spec):
    """A task of the suite: its name, the splits it evaluates and its options."""

    name: Name
    splits: tuple[str, ...] = ("test",)
    options: dict[str, Any] = Field(
        default_factory=dict, json_schema_extra={"x-lsbench-type": "task options"},
        description="fields of the task's Options model (Task options above; "
                    "lsbench list --options TASK)")


class Budget(_Spec):
    """Budgets shared by every approximator of the suite.

    ``preset``, ``epochs`` and ``device`` fill the ``budget``, ``epochs`` and ``device``
    options of learned approximators whose options have them and whose spec does not set
    them (see :class:`lsbench.learned.training.TrainBudget`; ``device`` is ``cpu``,
    ``cuda`` or ``auto``, CUDA when present).
    """

    preset: str | None = Field(default=None, description=(
        "the budget option of every learned approximator that leaves it unset (test, "
        "quick or paper: each approximator's presets are listed under lsbench list "
        "--options NAME)"))
    epochs: Annotated[int, Field(ge=1, le=MAX_EPOCHS)] | None = Field(default=None, description=(
        "the epochs option of every learned approximator that leaves it unset, in place "
        "of its preset's"))
    device: Literal["cpu", "cuda", "auto"] | None = Field(default=None, description=(
        "the device option of every learned approximator that leaves it unset"))


# C0 and C1 control characters, DEL and the bidirectional overrides and isolates; free
# text may break lines with a newline or a tab.
_CONTROL = re.compile("[\x00-\x1f\x7f-\x9f\u202a-\u202e\u2066-\u2069]")
_CONTROL_IN_TEXT = re.compile("[\x00-\x08\x0b-\x1f\x7f-\x9f\u202a-\u202e\u2066-\u2069]")


def _texts(value: Any, where: tuple[str, ...] = ()) -> Iterator[tuple[tuple[str, ...], str]]:
    """Every string of a suite's fields (keys included), with its field path."""
    if isinstance(value, str):
        yield where, value
    elif isinstance(value, dict):
        for key, item in value.items():
            yield (*where, str(key)), str(key)
            yield from _texts(item, (*where, str(key)))
    elif isinstance(value, list | tuple):
        for index, item in enumerate(value):
            yield from _texts(item, (*where, str(index)))


class Suite(_Spec):
    """A benchmark suite: the cells are approximators × tasks × seeds."""

    name: Name = Field(description="the suite's name (a folder name when published)")
    description: str = Field(default="", max_length=10_000)
    reference: str = Field(default="newton", description=(
        "label of the configuration every error is measured against (default: the built-in "
        "exact solver newton)"))
    dataset: SuiteData
    approximators: tuple[ApproximatorSpec, ...] = Field(min_length=1, max_length=MAX_ITEMS)
    tasks: tuple[TaskSpec, ...] = Field(min_length=1, max_length=MAX_ITEMS)
    seeds: tuple[Annotated[int, Field(ge=0, le=MAX_SEED)], ...] = Field(
        default=(0,), min_length=1, max_length=MAX_ITEMS)
    budget: Budget = Budget()

    @model_validator(mode="after")
    def _printable(self) -> Self:
        # One rule for every consumer (run, boards, export, import): no control or
        # bidirectional character in any text, but a tab or a newline in the description.
        for where, text in _texts(self.model_dump()):
            pattern = _CONTROL_IN_TEXT if where == ("description",) else _CONTROL
            if (bad := pattern.search(text)) is not None:
                raise ValueError(f"{'.'.join(where) or 'a key'} holds the control character "
                                 f"U+{ord(bad.group()):04X}")
        return self

    @model_validator(mode="after")
    def _consistent(self) -> Self:
        labels = [str(c.label) for c in self.configurations()]
        for kind, names in (("approximator label", labels),
                            ("task", [t.name for t in self.tasks])):
            duplicates = sorted({n for n in names if names.count(n) > 1})
            if duplicates:
                raise ValueError(f"{kind} {duplicates[0]!r} is listed twice (give each "
                                 "configuration a distinct label)" if kind != "task"
                                 else f"{kind} {duplicates[0]!r} is listed twice")
        if len(set(self.seeds)) != len(self.seeds):
            raise ValueError("seeds has a repeated value")
        if self.reference not in labels:
            raise ValueError(f"the reference {self.reference!r} is not one of the approximators' "
                             f"labels ({', '.join(str(x) for x in labels)})")
        for spec in self.approximators:
            if spec.seeds is not None and not set(spec.seeds) <= set(self.seeds):
                raise ValueError(f"approximator {spec.label or spec.name!r} names seeds "
                                 f"{sorted(set(spec.seeds) - set(self.seeds))} that are not "
                                 f"the suite's ({list(self.seeds)})")
            if spec.train_split is not None and spec.train_split not in self.dataset.splits:
                raise ValueError(f"approximator {spec.label or spec.name!r} names an unknown "
                                 f"train_split {spec.train_split!r}")
        for task in self.tasks:
            for split in task.splits:
                if split not in self.dataset.splits:
                    raise ValueError(f"task {task.name!r} names an unknown split {split!r}")
        return self

    def configurations(self) -> list[ApproximatorSpec]:
        """Every configuration (grids expanded), each with its ``label`` set, in order."""
        return _labelled(self.approximators)

    def approximator(self, label: str) -> ApproximatorSpec:
        """The configuration labelled ``label`` (a name listed once is its own label)."""
        configurations = self.configurations()
        for spec in configurations:
            if spec.label == label:
                return spec
        raise InputError(f"suite {self.name!r} has no approximator {label!r}; it has "
                         f"{', '.join(str(c.label) for c in configurations)}",
                         argument="approximator", value=label)


def shipped_suites() -> list[str]:
    """Names of the suites shipped with lsbench, sorted."""
    folder = resources.files(__name__)
    return sorted(p.name.removesuffix(".json") for p in folder.iterdir()
                  if p.name.endswith(".json"))


def shipped_suite_text(name: str) -> str | None:
    """The JSON text of shipped suite ``name`` as it ships, or ``None``."""
    if name not in shipped_suites():
        return None
    return resources.files(__name__).joinpath(f"{name}.json").read_text(encoding="utf-8")


class DuplicateKeyError(ValueError):
    """A JSON object of a suite file names one key twice."""

    def __init__(self, key: str) -> None:
        super().__init__(f"duplicate key {key!r}")
        self.key = key


def _unique_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise DuplicateKeyError(key)
        out[key] = value
    return out


def load_suite(name_or_path: str | Path) -> Suite:
    """A shipped suite by name (``"quick"``, ``"paper"``) or a suite JSON file by path."""
    text: str
    source = str(name_or_path)
    if source in shipped_suites():
        text = resources.files(__name__).joinpath(f"{source}.json").read_text(encoding="utf-8")
    else:
        path = Path(source)
        if (problem := input_file_problem(path)) is not None:
            what = "not a file" if problem == "no such file" else f"{problem}"
            raise InputError(
                f"no suite {source!r}: not a shipped suite ({', '.join(shipped_suites())}) "
                f"and {what}", argument="suite", value=source)
        if path.stat().st_size > MAX_SUITE_BYTES:
            raise InputError(f"suite file {source!r} is larger than {MAX_SUITE_BYTES} bytes",
                             argument="suite", value=source)
        try:
            text = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise InputError(f"cannot read suite {source!r}: {exc}", argument="suite",
                             value=source) from None
    try:
        return Suite.model_validate(json.loads(text, object_pairs_hook=_unique_keys))
    except DuplicateKeyError as exc:
        raise InputError(f"suite {source!r} has the key {exc.key!r} twice in one object "
                         "(JSON would keep the last silently): remove one", argument="suite",
                         value=source, where=exc.key) from None
    except RecursionError:
        raise InputError(f"suite {source!r} nests too deeply to be a suite", argument="suite",
                         value=source) from None
    except json.JSONDecodeError as exc:
        raise InputError(f"suite {source!r} is not valid JSON: {exc}", argument="suite",
                         value=source, where=f"line {exc.lineno}") from exc
    except ValidationError as exc:
        raise InputError(f"suite {source!r} is invalid at {validation_problem(exc).describe()}",
                         argument="suite", value=source) from exc
    except ValueError as exc:  # json's own limits, e.g. an integer of 100,000 digits
        raise InputError(f"suite {source!r} cannot be read as a suite: {exc}",
                         argument="suite", value=source) from None
