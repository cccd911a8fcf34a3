"""Benchmark suites as data: what to run, on which data, with which budgets and seeds.

A suite is a JSON document validated by :class:`Suite`. Two ship with lsbench:
``quick`` (every built-in approximator and every task, minutes on a laptop) and
``paper`` (the budgets of section ``sec-sims``: 1,000 training families, 100
epochs). :func:`load_suite` takes a shipped name or the path of a JSON file.
"""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal, Self

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from lsbench.errors import InputError, validation_problem

__all__ = [
    "ApproximatorSpec",
    "Budget",
    "SplitSpec",
    "Suite",
    "SuiteData",
    "TaskSpec",
    "load_suite",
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
    """An approximator of the suite: its registry name and options.

    ``max_cases`` caps the cases each task evaluates (and the batch the cost task
    times), for baselines that exist to be slow; ``fit`` holds extra keyword
    arguments of ``fit``.
    """

    name: Annotated[str, Field(min_length=1, max_length=100)]
    options: dict[str, Any] = Field(default_factory=dict)
    fit: dict[str, Any] = Field(default_factory=dict)
    max_cases: Annotated[int, Field(ge=1, le=MAX_SIZE)] | None = None


class TaskSpec(_Spec):
    """A task of the suite: its name, the splits it evaluates and its options."""

    name: Name
    splits: tuple[str, ...] = ("test",)
    options: dict[str, Any] = Field(default_factory=dict)


class Budget(_Spec):
    """Budgets shared by every approximator of the suite.

    ``preset``, ``epochs`` and ``device`` fill the ``budget``, ``epochs`` and ``device``
    options of learned approximators whose options have them and whose spec does not set
    them (see :class:`lsbench.learned.training.TrainBudget`; ``device`` is ``cpu``,
    ``cuda`` or ``auto``, CUDA when present).
    """

    preset: str | None = None
    epochs: Annotated[int, Field(ge=1, le=MAX_EPOCHS)] | None = None
    device: Literal["cpu", "cuda", "auto"] | None = None


class Suite(_Spec):
    """A benchmark suite: the cells are approximators × tasks × seeds."""

    name: Name
    description: str = Field(default="", max_length=10_000)
    reference: str = "newton"
    dataset: SuiteData
    approximators: tuple[ApproximatorSpec, ...] = Field(min_length=1, max_length=MAX_ITEMS)
    tasks: tuple[TaskSpec, ...] = Field(min_length=1, max_length=MAX_ITEMS)
    seeds: tuple[Annotated[int, Field(ge=0, le=MAX_SEED)], ...] = Field(
        default=(0,), min_length=1, max_length=MAX_ITEMS)
    budget: Budget = Budget()

    @model_validator(mode="after")
    def _consistent(self) -> Self:
        for kind, names in (("approximator", [a.name for a in self.approximators]),
                            ("task", [t.name for t in self.tasks])):
            duplicates = sorted({n for n in names if names.count(n) > 1})
            if duplicates:
                raise ValueError(f"{kind} {duplicates[0]!r} is listed twice")
        if len(set(self.seeds)) != len(self.seeds):
            raise ValueError("seeds has a repeated value")
        if self.reference not in {a.name for a in self.approximators}:
            raise ValueError(f"the reference {self.reference!r} is not one of the approximators")
        for task in self.tasks:
            for split in task.splits:
                if split not in self.dataset.splits:
                    raise ValueError(f"task {task.name!r} names an unknown split {split!r}")
        return self

    def approximator(self, name: str) -> ApproximatorSpec:
        """The spec of approximator ``name``."""
        for spec in self.approximators:
            if spec.name == name:
                return spec
        raise InputError(f"suite {self.name!r} has no approximator {name!r}; it has "
                         f"{', '.join(a.name for a in self.approximators)}",
                         argument="approximator", value=name)


def shipped_suites() -> list[str]:
    """Names of the suites shipped with lsbench, sorted."""
    folder = resources.files(__name__)
    return sorted(p.name.removesuffix(".json") for p in folder.iterdir()
                  if p.name.endswith(".json"))


def load_suite(name_or_path: str | Path) -> Suite:
    """A shipped suite by name (``"quick"``, ``"paper"``) or a suite JSON file by path."""
    text: str
    source = str(name_or_path)
    if source in shipped_suites():
        text = resources.files(__name__).joinpath(f"{source}.json").read_text(encoding="utf-8")
    else:
        path = Path(source)
        if not path.is_file():
            raise InputError(
                f"no suite {source!r}: not a shipped suite ({', '.join(shipped_suites())}) "
                "and not a file", argument="suite", value=source)
        if path.stat().st_size > MAX_SUITE_BYTES:
            raise InputError(f"suite file {source!r} is larger than {MAX_SUITE_BYTES} bytes",
                             argument="suite", value=source)
        try:
            text = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise InputError(f"cannot read suite {source!r}: {exc}", argument="suite",
                             value=source) from None
    try:
        return Suite.model_validate(json.loads(text))
    except RecursionError:
        raise InputError(f"suite {source!r} nests too deeply to be a suite", argument="suite",
                         value=source) from None
    except json.JSONDecodeError as exc:
        raise InputError(f"suite {source!r} is not valid JSON: {exc}", argument="suite",
                         value=source, where=f"line {exc.lineno}") from exc
    except ValidationError as exc:
        raise InputError(f"suite {source!r} is invalid at {validation_problem(exc).describe()}",
                         argument="suite", value=source) from exc
