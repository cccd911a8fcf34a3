"""``lsbench new approximator NAME [--kind numeric|learned|torch] --dir DIR``: a plugin.

Writes an installable distribution (``pyproject.toml`` with the ``lsbench`` entry
point, the module, a README and a pytest file using
:func:`lsbench.testing.parametrize_with_checks`) that passes ``lsbench check`` as
written, for the author to change, and says what it wrote and the command to run next.
``--kind learned`` writes the example plugin's approximator (``example-ridge``, JSON
state through :class:`lsbench.learned.json_state.DictStateMixin`) under the new name;
``--kind torch`` a small network on :class:`lsbench.learned.base.TorchApproximator`
(it needs ``lsbench[learned]``).
"""

from __future__ import annotations

import argparse
import re
from importlib import resources
from pathlib import Path

from lsbench.errors import InputError

__all__ = ["KINDS", "learned_module", "register", "rename_example", "scaffold"]

_NAME = re.compile(r"[a-z][a-z0-9-]*")
# Longest name: test_lsbench_<name>.py must fit in a file name (255 bytes) with room to
# spare, and the name is typed on command lines and shown in every board.
MAX_NAME = 64

PYPROJECT = '''[build-system]
requires = ["setuptools>=68"]
build-backend = "setuptools.build_meta"

[project]
name = "lsbench-{name}"
version = "0.1.0"
description = "An lsbench plugin: the {kind} approximator {name}"
requires-python = ">=3.11"
dependencies = ["{requirement}", "numpy>=1.26"]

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

# The learned scaffold is the example plugin's approximator module
# (plugins/example/lsbench_example/ridge.py), shipped verbatim as package data so that an
# installed lsbench writes it too, and renamed: one source, tested to be that file.
LEARNED_TEMPLATE = "approximator_learned.py.tmpl"
EXAMPLE_NAME, EXAMPLE_CLASS = "example-ridge", "ExampleRidge"
TORCH_TEMPLATE = "approximator_torch.py.tmpl"
KINDS = ("learned", "numeric", "torch")


def rename_example(text: str, name: str, cls: str) -> str:
    """``text`` with the example's names replaced in one pass: ``example-ridge`` by
    ``name``, ``ExampleRidge`` (and so ``ExampleRidgeOptions``) by ``cls``, and
    ``example_ridge`` (the state file's) by ``name`` in snake case."""
    names = {EXAMPLE_NAME: name, EXAMPLE_CLASS: cls,
             EXAMPLE_NAME.replace("-", "_"): name.replace("-", "_")}
    pattern = "|".join(re.escape(old) for old in names)
    return re.sub(pattern, lambda found: names[found.group()], text)


def learned_module(name: str, cls: str) -> str:
    """The example's approximator module, renamed to ``name`` and ``cls``."""
    template = resources.files("lsbench.cli") / LEARNED_TEMPLATE
    return rename_example(template.read_text(encoding="utf-8"), name, cls)


def module_source(kind: str, values: dict[str, str]) -> str:
    """The plugin module of a ``kind`` approximator named by ``values``."""
    if kind == "learned":
        return learned_module(values["name"], values["cls"])
    if kind == "torch":
        template = resources.files("lsbench.cli") / TORCH_TEMPLATE
        # Placeholders, not str.format: the module's own braces stay as written.
        return (template.read_text(encoding="utf-8").replace("__NAME__", values["name"])
                .replace("__CLASS__", values["cls"]))
    return NUMERIC.format(**values)


def scaffold(name: str, kind: str, directory: Path) -> list[Path]:
    """Write the distribution of approximator ``name`` into ``directory``; the files."""
    if len(name) > MAX_NAME:
        raise InputError(f"approximator name {name[:40]!r}... is {len(name)} characters long, "
                         f"more than {MAX_NAME}", argument="NAME", value=name)
    if not _NAME.fullmatch(name):
        raise InputError(f"approximator name {name!r} must be lower-case letters, digits and "
                         "'-', starting with a letter", argument="NAME", value=name)
    if kind not in KINDS:
        raise InputError(f"--kind {kind!r} is not one of {list(KINDS)}",
                         argument="--kind", value=kind)
    if directory.exists() and any(directory.iterdir()):
        raise InputError(f"--dir {directory} exists and is not empty", argument="--dir",
                         value=str(directory))
    module = "lsbench_" + name.replace("-", "_")
    cls = "".join(part.capitalize() for part in name.split("-"))
    values = {"name": name, "kind": kind, "module": module, "cls": cls,
              "requirement": "lsbench[learned]" if kind == "torch" else "lsbench"}
    files = {
        directory / "pyproject.toml": PYPROJECT.format(**values),
        directory / "README.md": README.format(**values),
        directory / module / "__init__.py": module_source(kind, values),
        directory / "tests" / f"test_{module}.py": TESTS.format(**values),
    }
    _write_all(files)
    return list(files)


def _write_all(files: dict[Path, str]) -> None:
    """Write ``files``, all or none: when one cannot be written (a full disk, a name the
    file system refuses), what was written already is removed."""
    made: list[Path] = []
    try:
        for path, text in files.items():
            for folder in reversed(path.parents):
                if not folder.exists():
                    folder.mkdir()
                    made.append(folder)
            made.append(path)
            path.write_text(text, encoding="utf-8")
    except OSError:
        for written in reversed(made):
            if written.is_dir() and not written.is_symlink():
                written.rmdir()
            else:
                written.unlink(missing_ok=True)
        raise


def run(args: argparse.Namespace) -> int:
    directory = Path(args.dir)
    files = scaffold(args.name, args.kind, directory)
    print(f"wrote the {args.kind} approximator plugin {args.name!r} to {directory}/:")
    for path in files:
        print(f"  {path.relative_to(directory)}")
    print(f"next: pip install -e {directory} && lsbench check {args.name}")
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
    approximator.add_argument("--kind", choices=KINDS, default="numeric",
                              help="numeric (no training), learned (a ridge regression "
                              "with JSON state) or torch (a small network on "
                              "TorchApproximator)")
    approximator.add_argument("--dir", required=True, metavar="DIR",
                              help="where to write the distribution (new or empty)")
    approximator.set_defaults(handler=run)
