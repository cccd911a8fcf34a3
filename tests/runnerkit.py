"""Test doubles shared by the runner and task tests: splits, approximators, a suite."""

from __future__ import annotations

import hashlib
import json
import textwrap
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar, Self

import numpy as np
from numpy.typing import ArrayLike, NDArray

from lsbench.approximator import Approximator, ApproximatorOptions, LabelledSet
from lsbench.control.scenarios import BUILTIN_SCENARIO_MAP
from lsbench.data.families import sample_paper_family
from lsbench.grid import age_grid
from lsbench.operators import lotka_sharpe
from lsbench.suites import Suite
from lsbench.tasks import TaskContext

FloatArray = NDArray[np.float64]
N = 41


@dataclass(frozen=True)
class Split:
    a: FloatArray
    k: FloatArray
    mu: FloatArray
    zeta: FloatArray
    content_hash: str


def make_split(size: int, seed: int) -> Split:
    grid = age_grid(1.0, N)
    sample = sample_paper_family(size, seed, grid)
    zeta = lotka_sharpe(sample.k, sample.mu, grid)
    digest = hashlib.sha256(sample.k.tobytes() + sample.mu.tobytes() + zeta.tobytes())
    return Split(grid.a, sample.k, sample.mu, zeta, digest.hexdigest())


SPLITS = {"train": make_split(16, 1), "val": make_split(8, 2), "test": make_split(24, 3)}


class Exact(Approximator):
    name = "exact"
    version = "1"

    def predict(self, k: ArrayLike, mu: ArrayLike, a: ArrayLike) -> FloatArray:
        return lotka_sharpe(k, mu, a)


class OffsetOptions(ApproximatorOptions):
    offset: float = 1e-6


class Offset(Approximator):
    """The exact operator shifted by a constant: every error metric is known exactly."""

    name = "offset"
    Options = OffsetOptions

    def predict(self, k: ArrayLike, mu: ArrayLike, a: ArrayLike) -> FloatArray:
        assert isinstance(self.options, OffsetOptions)
        return lotka_sharpe(k, mu, a) + self.options.offset


class MeanOptions(ApproximatorOptions):
    epochs: int = 1
    budget: str = "default"


class Mean(Approximator):
    """A learned approximator that predicts the training mean; counts its fits."""

    name = "mean"
    kind = "learned"
    Options = MeanOptions
    fits: ClassVar[list[tuple[int, int]]] = []
    parameter_count = 1

    def __init__(self, options: ApproximatorOptions | None = None, **kwargs: Any) -> None:
        super().__init__(options, **kwargs)
        self.value: float | None = None

    def fit(self, train: LabelledSet, *, val: LabelledSet | None = None,
            **kwargs: Any) -> Self:
        Mean.fits.append((len(train.zeta), len(val.zeta) if val is not None else 0))
        self.value = float(np.mean(train.zeta))
        return self

    @property
    def is_fitted(self) -> bool:
        return self.value is not None

    def predict(self, k: ArrayLike, mu: ArrayLike, a: ArrayLike) -> FloatArray:
        assert self.value is not None
        return np.full(np.shape(k)[0], self.value)

    def save(self, directory: str | Path) -> Path:
        path = Path(directory)
        path.mkdir(parents=True, exist_ok=True)
        state = {"value": self.value, "options": self.options.model_dump()}
        (path / "state.json").write_text(json.dumps(state))
        return path

    @classmethod
    def load(cls, directory: str | Path) -> Self:
        state = json.loads((Path(directory) / "state.json").read_text())
        loaded = cls(**state["options"])
        loaded.value = state["value"]
        return loaded


class NaNs(Approximator):
    name = "nans"

    def predict(self, k: ArrayLike, mu: ArrayLike, a: ArrayLike) -> FloatArray:
        return np.full(np.shape(k)[0], np.nan)


class Float32(Approximator):
    name = "float32"

    def predict(self, k: ArrayLike, mu: ArrayLike, a: ArrayLike) -> Any:
        return lotka_sharpe(k, mu, a).astype(np.float32)


class Scalar(Approximator):
    name = "scalar"

    def predict(self, k: ArrayLike, mu: ArrayLike, a: ArrayLike) -> Any:
        return np.zeros((np.shape(k)[0], 1))


class FitFails(Mean):
    name = "fit-fails"

    def fit(self, train: LabelledSet, *, val: LabelledSet | None = None,
            **kwargs: Any) -> Self:
        raise RuntimeError("diverged")


def suite(**overrides: Any) -> Suite:
    data: dict[str, Any] = {
        "name": "t", "reference": "exact",
        "dataset": {"n": N, "splits": {"train": {}, "val": {}, "test": {}}},
        "approximators": [{"name": "exact"}, {"name": "offset", "options": {"offset": 1e-6}},
                          {"name": "mean"}],
        "tasks": [{"name": "accuracy"},
                  {"name": "cost", "options": {"repeats": 3, "warmup": 1,
                                               "throughput_batch": 50}}],
        "seeds": [0, 1],
        "budget": {"epochs": 7, "preset": "quick"},
    }
    data.update(overrides)
    return Suite.model_validate(data)


def bare_context() -> TaskContext:
    """A context for tasks that build their own cases and read no split."""
    suite = Suite.model_validate({
        "name": "tasks",
        "dataset": {"splits": {"test": {"size": 8}}, "train_split": None, "val_split": None},
        "approximators": [{"name": "newton"}], "tasks": [{"name": "accuracy"}],
    })
    return TaskContext(suite=suite, task=suite.tasks[0], approximator=suite.approximators[0],
                       splits={}, scenarios=BUILTIN_SCENARIO_MAP)


def context(approximator: str = "exact", splits: Any = SPLITS) -> TaskContext:
    s = suite()
    return TaskContext(suite=s, task=s.tasks[0], approximator=s.approximator(approximator),
                       splits=splits, scenarios=BUILTIN_SCENARIO_MAP, fit_time_s=0.25)


def exact_and_broken_plugin(prefix: str) -> str:
    """A plugin file registering ``<prefix>-exact`` (the exact solver) and ``<prefix>-broken``."""
    return textwrap.dedent('''
        from lsbench.approximator import Approximator
        from lsbench.hookspecs import hookimpl
        from lsbench.operators import lotka_sharpe

        class Exact(Approximator):
            name = "{prefix}-exact"
            def predict(self, k, mu, a):
                return lotka_sharpe(k, mu, a)

        class Broken(Approximator):
            name = "{prefix}-broken"
            def predict(self, k, mu, a):
                raise ZeroDivisionError("no luck")

        @hookimpl
        def register_approximators(register):
            register(Exact)
            register(Broken)
    ''').format(prefix=prefix)


# A plugin of three fast exact approximators and ``gate``, which (with $GATE_DIR set) marks
# that it started and blocks until $GATE_DIR holds a file ``open``: a run held mid-cell.
GATE_PLUGIN = textwrap.dedent('''
    import os, time
    from pathlib import Path
    from lsbench.approximator import Approximator
    from lsbench.hookspecs import hookimpl
    from lsbench.operators import lotka_sharpe

    class FastA(Approximator):
        name = "fast-a"
        def predict(self, k, mu, a):
            return lotka_sharpe(k, mu, a)

    class FastB(FastA):
        name = "fast-b"

    class FastC(FastA):
        name = "fast-c"

    class Gate(FastA):
        """Blocks while $GATE_DIR holds no file `open`, once it has said so."""
        name = "gate"
        def predict(self, k, mu, a):
            gate = os.environ.get("GATE_DIR")
            if gate:
                Path(gate, f"started-{os.getppid()}").write_text("")
                deadline = time.monotonic() + 120
                while not Path(gate, "open").exists() and time.monotonic() < deadline:
                    time.sleep(0.05)
            return lotka_sharpe(k, mu, a)

    @hookimpl
    def register_approximators(register):
        for cls in (FastA, FastB, FastC, Gate):
            register(cls)
''')
# A suite of the gate plugin's four approximators, the gate first.
GATE_SUITE = {
    "name": "cc", "reference": "fast-a",
    "dataset": {"n": 41, "splits": {"test": {"size": 8}}, "train_split": None,
                "val_split": None},
    "approximators": [{"name": "gate"}, {"name": "fast-a"}, {"name": "fast-b"},
                      {"name": "fast-c"}],
    "tasks": [{"name": "accuracy"}],
}
