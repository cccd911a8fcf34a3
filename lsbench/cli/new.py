"""``lsbench new approximator NAME [--kind numeric|learned] --dir DIR``: a plugin distribution.

Writes an installable distribution (``pyproject.toml`` with the ``lsbench`` entry
point, the module, a README and a pytest file using
:func:`lsbench.testing.parametrize_with_checks`) that passes ``lsbench check`` as
written, for the author to change.
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path

from lsbench.errors import InputError

__all__ = ["TEMPLATES", "register", "scaffold"]

_NAME = re.compile(r"[a-z][a-z0-9-]*")

PYPROJECT = '''[build-system]
requires = ["setuptools>=68"]
build-backend = "setuptools.build_meta"

[project]
name = "lsbench-{name}"
version = "0.1.0"
description = "An lsbench plugin: the {kind} approximator {name}"
requires-python = ">=3.11"
dependencies = ["lsbench", "numpy>=1.26"]

# This entry point in the group "lsbench" is what makes the distribution a plugin.
[project.entry-points.lsbench]
{name} = "{module}"

[tool.setuptools]
packages = ["{module}"]
'''

README = '''# lsbench-{name}

A {kind} approximator of the Lotka–Sharpe operator for lsbench.

```console
$ pip install -e .
$ lsbench check {name}
$ python -m pytest tests
$ lsbench run --suite quick --approximator {name} --store results.sqlite
$ lsbench publish --store results.sqlite --out board
```
'''

TESTS = '''"""The lsbench conformance kit, run by this plugin's own test suite."""

from lsbench.testing import parametrize_with_checks

from {module} import {cls}


@parametrize_with_checks([{cls}])
def test_lsbench_conformance(approximator, check):
    check(approximator)
'''

NUMERIC = '''"""``{name}``: the Euler–Lotka estimate ln R0 / T refined by Newton steps on F = 1."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import Field

from lsbench.approximator import Approximator, ApproximatorOptions
from lsbench.hookspecs import hookimpl
from lsbench.operators import characteristic, kappa, net_reproduction


class {cls}Options(ApproximatorOptions):
    steps: int = Field(2, ge=0, le=20, description="Newton steps after the Euler-Lotka start")


class {cls}(Approximator):
    name = "{name}"
    version = "1"
    kind = "numeric"
    tags = frozenset({{"resolution-independent"}})
    Options = {cls}Options
    options: {cls}Options

    def predict(self, k: ArrayLike, mu: ArrayLike, a: ArrayLike) -> NDArray[np.float64]:
        R0 = net_reproduction(k, mu, a)
        zeta = np.log(R0) * R0 / kappa(k, mu, np.zeros_like(R0), a)
        for _ in range(self.options.steps):
            zeta = zeta + (characteristic(k, mu, zeta, a) - 1.0) / kappa(k, mu, zeta, a)
        return np.asarray(zeta, dtype=np.float64)


@hookimpl
def register_approximators(register: Any) -> None:
    register({cls})
'''

LEARNED = '''"""``{name}``: ridge regression of ζ on log-Laplace features ln F(ζ_q) (numpy only)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Self

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import Field

from lsbench.approximator import (
    Approximator,
    ApproximatorOptions,
    LabelledSet,
    NotFittedError,
    data_identity,
)
from lsbench.errors import InputError
from lsbench.grid import as_grid
from lsbench.hookspecs import hookimpl
from lsbench.operators import characteristic
from lsbench.validation import as_profile

STATE_FILE = "{module}.json"


class {cls}Options(ApproximatorOptions):
    alpha: float = Field(1e-8, ge=0.0, description="ridge penalty")
    queries: int = Field(8, ge=2, le=64, description="query points zeta_q on [-1, 4]")


class {cls}(Approximator):
    name = "{name}"
    version = "1"
    kind = "learned"
    tags = frozenset({{"resolution-independent"}})
    Options = {cls}Options
    options: {cls}Options

    def __init__(self, options: ApproximatorOptions | None = None, **kwargs: Any) -> None:
        super().__init__(options, **kwargs)
        self.state: dict[str, Any] | None = None

    @property
    def is_fitted(self) -> bool:
        return self.state is not None

    @property
    def train_spec_hash(self) -> str | None:
        """The training set's identity: `lsbench run --reuse-checkpoints` compares it."""
        return None if self.state is None else self.state.get("train_spec_hash")

    def features(self, k: ArrayLike, mu: ArrayLike, a: ArrayLike) -> NDArray[np.float64]:
        grid = as_grid(a)
        k_ = as_profile("k", k, grid.n, nonzero=True)
        mu_ = as_profile("mu", mu, grid.n)
        if k_.ndim != 2 or k_.shape != mu_.shape:
            raise InputError(f"k {{k_.shape}} and mu {{mu_.shape}} must both be (B, {{grid.n}})",
                             argument="mu", value=mu_.shape)
        queries = np.linspace(-1.0, 4.0, self.options.queries)
        return np.stack([np.log(characteristic(k_, mu_, np.full(len(k_), q), grid.a))
                         for q in queries], axis=-1)

    def fit(self, train: LabelledSet, *, val: LabelledSet | None = None,
            **kwargs: Any) -> Self:
        x = self.features(train.k, train.mu, train.a)
        y = np.asarray(train.zeta, dtype=np.float64)
        mean, scale = x.mean(axis=0), x.std(axis=0) + 1e-12
        z = np.column_stack([(x - mean) / scale, np.ones(len(y))])
        penalty = self.options.alpha * np.diag([1.0] * x.shape[1] + [0.0])
        weights = np.linalg.solve(z.T @ z + penalty, z.T @ y)
        self.state = {{"mean": mean.tolist(), "scale": scale.tolist(),
                      "weights": weights.tolist(), "train_hash": train.content_hash,
                      "train_spec_hash": data_identity(train)}}
        return self

    def predict(self, k: ArrayLike, mu: ArrayLike, a: ArrayLike) -> NDArray[np.float64]:
        if self.state is None:
            raise NotFittedError(f"{{self.name}} is not fitted: call fit() or load() first")
        x = (self.features(k, mu, a) - np.array(self.state["mean"])) / np.array(
            self.state["scale"])
        weights = np.array(self.state["weights"])
        return np.asarray(x @ weights[:-1] + weights[-1], dtype=np.float64)

    def save(self, directory: str | Path) -> Path:
        if self.state is None:
            raise NotFittedError(f"{{self.name}} is not fitted: nothing to save")
        target = Path(directory)
        target.mkdir(parents=True, exist_ok=True)
        record = {{"name": self.name, "version": self.version,
                  "options": self.options.model_dump(mode="json"), **self.state}}
        (target / STATE_FILE).write_text(json.dumps(record, indent=2) + "\\n")
        return target

    @classmethod
    def load(cls, directory: str | Path) -> Self:
        path = Path(directory) / STATE_FILE
        try:
            record = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise InputError(f"{{path}} is not a readable {{cls.name}} checkpoint: {{exc}}",
                             argument="checkpoint", value=str(directory)) from None
        model = cls(cls.Options.model_validate(record["options"]))
        model.state = {{key: record[key] for key in ("mean", "scale", "weights", "train_hash")}}
        # None for a checkpoint saved before spec identity: --reuse-checkpoints refuses it.
        model.state["train_spec_hash"] = record.get("train_spec_hash")
        return model


@hookimpl
def register_approximators(register: Any) -> None:
    register({cls})
'''

TEMPLATES = {"numeric": NUMERIC, "learned": LEARNED}


def scaffold(name: str, kind: str, directory: Path) -> list[Path]:
    """Write the distribution of approximator ``name`` into ``directory``; the files."""
    if not _NAME.fullmatch(name):
        raise InputError(f"approximator name {name!r} must be lower-case letters, digits and "
                         "'-', starting with a letter", argument="NAME", value=name)
    if kind not in TEMPLATES:
        raise InputError(f"--kind {kind!r} is not one of {sorted(TEMPLATES)}",
                         argument="--kind", value=kind)
    if directory.exists() and any(directory.iterdir()):
        raise InputError(f"--dir {directory} exists and is not empty", argument="--dir",
                         value=str(directory))
    module = "lsbench_" + name.replace("-", "_")
    cls = "".join(part.capitalize() for part in name.split("-"))
    values = {"name": name, "kind": kind, "module": module, "cls": cls}
    files = {
        directory / "pyproject.toml": PYPROJECT.format(**values),
        directory / "README.md": README.format(**values),
        directory / module / "__init__.py": TEMPLATES[kind].format(**values),
        directory / "tests" / f"test_{module}.py": TESTS.format(**values),
    }
    for path, text in files.items():
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding="utf-8")
    return list(files)


def run(args: argparse.Namespace) -> int:
    for path in scaffold(args.name, args.kind, Path(args.dir)):
        print(path)
    return 0


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    parser = subparsers.add_parser(
        "new", help="scaffold a plugin distribution",
        description="Write an installable plugin distribution: pyproject.toml with the "
        "lsbench entry point, the module, a README and a pytest file running the "
        "conformance kit.")
    what = parser.add_subparsers(dest="what", required=True, metavar="WHAT",
                                 help="what to scaffold (approximator)")
    approximator = what.add_parser("approximator", help="a new approximator plugin")
    approximator.add_argument("name", help="registry name (lower-case, digits, '-')")
    approximator.add_argument("--kind", choices=sorted(TEMPLATES), default="numeric",
                              help="numeric (no training) or learned [numeric]")
    approximator.add_argument("--dir", required=True, metavar="DIR",
                              help="where to write the distribution (new or empty)")
    approximator.set_defaults(handler=run)
