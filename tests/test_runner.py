"""The runner and the tasks it drives: expansion, failures, resume, metrics, CLI."""

from __future__ import annotations

import hashlib
import json
import pickle
import textwrap
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar, Self

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from numpy.typing import ArrayLike, NDArray
from storeutil import count_attempts

from lsbench.approximator import Approximator, ApproximatorOptions, LabelledSet
from lsbench.cli import main
from lsbench.data.families import sample_paper_family
from lsbench.errors import InputError, PluginError
from lsbench.execution.runner import FIT_CACHE, expand, run_cell, run_suite
from lsbench.grid import age_grid
from lsbench.operators import lotka_sharpe
from lsbench.results.records import FailureRecord, MetricRecord
from lsbench.results.store import Store
from lsbench.suites import Suite
from lsbench.tasks import TaskContext, checked_predict
from lsbench.tasks.accuracy import AccuracyOptions, AccuracyTask, ecdf_grid, solved_fraction
from lsbench.tasks.cost import CostOptions, CostTask, parameter_count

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


@pytest.fixture(autouse=True)
def _fresh_fits() -> None:
    FIT_CACHE.clear()
    Mean.fits.clear()


def context(approximator: str = "exact", splits: Any = SPLITS) -> TaskContext:
    s = suite()
    return TaskContext(suite=s, task=s.tasks[0], approximator=s.approximator(approximator),
                       splits=splits, fit_time_s=0.25)


# -- the accuracy task: closed forms -----------------------------------------------------


def test_constant_offset_gives_every_error_metric_exactly() -> None:
    c = 3e-5
    metrics = {m.name: m for m in AccuracyTask(AccuracyOptions()).run(
        Offset(offset=c), context("offset"), seed=0)}
    zeta = SPLITS["test"].zeta
    for name in ("mae", "rmse", "max_abs_error", "p95_abs_error", "mean_error"):
        assert metrics[name].value == pytest.approx(c, rel=1e-9), name
    assert metrics["max_rel_error"].value == pytest.approx(c / np.abs(zeta).min(), rel=1e-9)
    assert metrics["mean_rel_error"].value == pytest.approx(np.mean(c / np.abs(zeta)), rel=1e-9)
    assert metrics["n_cases"].value == zeta.size
    series = metrics["ecdf_abs_error"].series
    assert series is not None
    eps, fraction = np.array(series["eps"]), np.array(series["fraction"])
    # A constant error c: nothing solved below c (with rounding), everything above it.
    assert (fraction[eps < c * 0.99] == 0).all() and (fraction[eps > c * 1.01] == 1).all()
    assert metrics["ecdf_abs_error"].value == pytest.approx(fraction.mean())
    assert all(m.split == "test" for m in metrics.values())


def test_exact_estimates_have_zero_error_and_rounding_residual() -> None:
    metrics = {m.name: m.value for m in AccuracyTask(AccuracyOptions()).run(
        Exact(), context(), seed=0)}
    assert metrics["max_abs_error"] == 0.0
    assert metrics["ecdf_abs_error"] == 1.0
    assert metrics["max_residual"] < 1e-12


def test_residual_is_label_free_and_grows_with_the_error() -> None:
    small = {m.name: m.value for m in AccuracyTask(AccuracyOptions()).run(
        Offset(offset=1e-6), context("offset"), seed=0)}
    large = {m.name: m.value for m in AccuracyTask(AccuracyOptions()).run(
        Offset(offset=1e-3), context("offset"), seed=0)}
    assert 0 < small["mean_residual"] < large["mean_residual"]
    # F is smooth and decreasing: |F(ζ+c) - 1| ≈ c |F'(ζ)|, linear in small c.
    assert large["mean_residual"] / small["mean_residual"] == pytest.approx(1000, rel=0.01)


def test_ecdf_grid_and_fraction() -> None:
    eps = ecdf_grid(1e-12, 1e-1, 4)
    assert eps.size == 45 and eps[0] == pytest.approx(1e-12) and eps[-1] == pytest.approx(0.1)
    np.testing.assert_allclose(np.diff(np.log10(eps)), 0.25)
    errors = np.array([0.0, 1e-9, 1e-3, 1e-3, 0.5])
    np.testing.assert_array_equal(solved_fraction(errors, np.array([1e-12, 1e-9, 1e-3, 1.0])),
                                  [0.2, 0.4, 0.8, 1.0])


@settings(max_examples=50, deadline=None)
@given(errors=arrays(np.float64, st.integers(1, 40),
                     elements=st.floats(-1.0, 1.0, allow_subnormal=False)))
def test_error_metrics_are_ordered_and_the_ecdf_is_monotone(errors: FloatArray) -> None:
    zeta = np.linspace(0.5, 2.0, errors.size)
    metrics = {m.name: m for m in AccuracyTask(AccuracyOptions()).split_metrics(
        "test", zeta + errors, zeta, np.zeros_like(zeta))}
    abs_e = np.abs((zeta + errors) - zeta)
    value = {name: m.value for name, m in metrics.items()}
    assert value["mae"] <= value["rmse"] * (1 + 1e-12) + 1e-300
    assert value["rmse"] <= value["max_abs_error"] * (1 + 1e-12) + 1e-300
    assert value["p95_abs_error"] <= value["max_abs_error"]
    assert value["max_abs_error"] == abs_e.max()
    series = metrics["ecdf_abs_error"].series
    assert series is not None
    fraction = np.array(series["fraction"])
    assert (np.diff(fraction) >= 0).all() and fraction[0] >= 0 and fraction[-1] <= 1
    assert fraction[-1] == np.mean(abs_e <= series["eps"][-1])


def test_max_cases_caps_evaluated_cases() -> None:
    s = suite(approximators=[{"name": "exact", "max_cases": 5}])
    ctx = TaskContext(suite=s, task=s.tasks[0], approximator=s.approximators[0], splits=SPLITS)
    metrics = {m.name: m.value for m in AccuracyTask(AccuracyOptions()).run(Exact(), ctx, 0)}
    assert metrics["n_cases"] == 5


@pytest.mark.parametrize(("cls", "message"), [
    (NaNs, "non-finite"), (Float32, "dtype float32"), (Scalar, r"shape \(3, 1\)")])
def test_checked_predict_refuses_bad_outputs(cls: type[Approximator], message: str) -> None:
    split = SPLITS["test"]
    with pytest.raises(PluginError, match=message):
        checked_predict(cls(), split.k[:3], split.mu[:3], split.a)


# -- the cost task -----------------------------------------------------------------------


def test_cost_task_reports_timings_memory_and_parameters() -> None:
    options = CostOptions(repeats=3, warmup=1, throughput_batch=40)
    learned = Mean().fit(SPLITS["train"])
    metrics = {m.name: m for m in CostTask(options).run(learned, context("mean"), seed=0)}
    assert metrics["latency_batch1_s"].value > 0
    assert metrics["throughput_per_s"].better == "higher"
    assert metrics["throughput_batch"].value == 40
    assert metrics["fit_time_s"].value == 0.25
    assert metrics["parameter_count"].value == 1
    assert metrics["peak_traced_memory_bytes"].value > 0
    assert metrics["max_rss_bytes"].value > 0
    assert parameter_count(Exact()) is None


def test_cost_throughput_batch_respects_max_cases() -> None:
    s = suite(approximators=[{"name": "exact", "max_cases": 7}])
    ctx = TaskContext(suite=s, task=s.tasks[1], approximator=s.approximators[0], splits=SPLITS)
    metrics = {m.name: m.value for m in CostTask(CostOptions(repeats=1)).run(Exact(), ctx, 0)}
    assert metrics["throughput_batch"] == 7


# -- expansion -----------------------------------------------------------------------------


def test_expansion_is_approximators_by_seeds_by_tasks() -> None:
    cells = expand(suite(), approximators=[Exact, Offset, Mean], splits=SPLITS)
    assert len(cells) == 3 * 2 * 2
    assert len({c.key for c in cells}) == len(cells)
    assert [c.info.approximator for c in cells[:4]] == ["exact"] * 4
    assert [c.info.reference for c in cells] == [c.info.approximator == "exact" for c in cells]
    mean_cell = next(c for c in cells if c.info.approximator == "mean" and c.seed == 1)
    # The suite's seed, epochs and preset reach the options; the spec's own options stay.
    assert mean_cell.options == {"seed": 1, "epochs": 7, "budget": "quick"}
    assert next(c for c in cells if c.info.approximator == "offset").options["offset"] == 1e-6


def test_the_reference_is_always_expanded(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("LSBENCH_PLUGINS", "")
    with pytest.raises(InputError, match="unknown approximator 'exact'"):
        # 'exact' is the reference but no plugin registers it under that name.
        expand(suite(), approximators=[Offset], splits=SPLITS)
    cells = expand(suite(reference="offset"), approximators=[Offset], splits=SPLITS,
                   tasks=["accuracy"], seeds=[0])
    assert [c.info.approximator for c in cells] == ["offset"]


def test_expansion_rejects_bad_specs() -> None:
    with pytest.raises(InputError, match=r"sets options\.seed"):
        expand(suite(approximators=[{"name": "exact", "options": {"seed": 3}}]),
               approximators=[Exact], splits=SPLITS)
    with pytest.raises(InputError, match="invalid option 'offset'"):
        expand(suite(approximators=[{"name": "exact"}, {"name": "offset",
                                                         "options": {"offset": "x"}}]),
               approximators=[Exact, Offset], splits=SPLITS)
    with pytest.raises(InputError, match="unknown task 'nope'"):
        expand(suite(), approximators=[Exact], tasks=["nope"], splits=SPLITS)
    with pytest.raises(InputError, match="unknown task 'nope'"):
        expand(suite(tasks=[{"name": "nope"}]), approximators=[Exact], splits=SPLITS)
    with pytest.raises(InputError, match="invalid option"):
        expand(suite(tasks=[{"name": "cost", "options": {"repeats": 0}}]),
               approximators=[Exact], splits=SPLITS)


def test_keys_change_with_data_and_options() -> None:
    base = {c.key for c in expand(suite(), approximators=[Exact], splits=SPLITS)}
    other_data = {**SPLITS, "test": make_split(24, 4)}
    assert base.isdisjoint(c.key for c in expand(suite(), approximators=[Exact],
                                                 splits=other_data))
    again = {c.key for c in expand(suite(), approximators=[Exact], splits=SPLITS)}
    assert again == base


# -- running -----------------------------------------------------------------------------


def test_failures_are_recorded_and_other_cells_survive(tmp_path: Path) -> None:
    s = suite(approximators=[{"name": "exact"}, {"name": "nans"}, {"name": "fit-fails"}])
    cells = expand(s, approximators=[Exact, NaNs, FitFails], splits=SPLITS, seeds=[0])
    with Store(tmp_path / "r.sqlite") as store:
        summary = run_suite(cells, store)
        records = store.records()
    assert summary.exit_code == 1 and summary.failed == 4 and summary.ran == 6
    failures = [r for r in records if isinstance(r, FailureRecord)]
    assert {(f.cell.approximator, f.cell.task) for f in failures} == {
        ("nans", "accuracy"), ("nans", "cost"), ("fit-fails", "accuracy"), ("fit-fails", "cost")}
    assert all("fit failed: RuntimeError: diverged" in f.reason
               for f in failures if f.cell.approximator == "fit-fails")
    assert any("non-finite" in f.reason for f in failures)
    assert all(f.traceback for f in failures)
    exact = [r for r in records if isinstance(r, MetricRecord)]
    assert {r.cell.task for r in exact} == {"accuracy", "cost"}


def test_resume_skips_stored_cells_and_force_recomputes(tmp_path: Path) -> None:
    cells = expand(suite(), approximators=[Exact, Offset, Mean], splits=SPLITS)
    with Store(tmp_path / "r.sqlite") as store:
        first = run_suite(cells, store)
        assert (first.ran, first.skipped, first.exit_code) == (12, 0, 0)
        second = run_suite(cells, store)
        assert (second.ran, second.skipped) == (0, 12)
        assert count_attempts(store) == 12
        forced = run_suite(cells[:2], store, force=True)
        assert (forced.ran, forced.skipped) == (2, 0)
        assert count_attempts(store) == 14
        assert len({r.cell.key() for r in store.records()}) == 12


def test_a_fit_is_shared_by_the_tasks_of_one_seed(tmp_path: Path) -> None:
    cells = expand(suite(), approximators=[Exact, Mean], splits=SPLITS)
    with Store(tmp_path / "r.sqlite") as store:
        run_suite(cells, store)
    # Two seeds, two tasks each: two fits, each on the train split with the val split.
    assert Mean.fits == [(16, 8), (16, 8)]


def test_checkpoints_are_saved_then_reused(tmp_path: Path) -> None:
    checkpoints = tmp_path / "checkpoints"
    cells = expand(suite(), approximators=[Exact, Mean], splits=SPLITS, seeds=[0],
                   checkpoint_dir=checkpoints)
    with Store(tmp_path / "r.sqlite") as store:
        run_suite(cells, store)
        assert (checkpoints / "mean" / "seed-0" / "state.json").is_file()
        assert len(Mean.fits) == 1
        FIT_CACHE.clear()
        run_suite(cells, store, force=True)
        assert len(Mean.fits) == 1  # loaded, not refitted
        latest = [r for r in store.records() if isinstance(r, MetricRecord)
                  and r.cell.approximator == "mean"]
    names = {r.metric.name for r in latest if r.cell.task == "cost"}
    assert "fit_time_s" not in names and "latency_batch1_s" in names
    accuracy = {r.metric.column: r.metric.value for r in latest if r.cell.task == "accuracy"}
    expected = np.abs(SPLITS["test"].zeta - SPLITS["train"].zeta.mean()).max()
    assert accuracy["test/max_abs_error"] == pytest.approx(expected, rel=1e-12)


def test_a_checkpoint_with_other_options_is_refused(tmp_path: Path) -> None:
    checkpoints = tmp_path / "checkpoints"
    Mean(epochs=99, seed=0).fit(SPLITS["train"]).save(checkpoints / "mean" / "seed-0")
    cells = expand(suite(), approximators=[Exact, Mean], splits=SPLITS, seeds=[0],
                   tasks=["accuracy"], checkpoint_dir=checkpoints)
    records = run_cell(cells[-1])
    assert isinstance(records[0], FailureRecord)
    assert "trained with other options" in records[0].reason


def test_cells_are_picklable_data() -> None:
    cells = expand(suite(), approximators=[Exact, Offset], splits=SPLITS, seeds=[0])
    for cell in cells:
        clone = pickle.loads(pickle.dumps(cell))
        assert clone.key == cell.key and clone.options == cell.options
    direct = run_cell(cells[2])
    cloned = run_cell(pickle.loads(pickle.dumps(cells[2])))
    values = [(r.metric.column, r.metric.value) for r in direct if isinstance(r, MetricRecord)]
    assert values == [(r.metric.column, r.metric.value) for r in cloned
                      if isinstance(r, MetricRecord)]


class ReversedExecutor:
    """Finishes cells in reverse order, as a pool may: the store must not care."""

    def map(self, fn: Any, cells: Any) -> Any:
        for cell in reversed(list(cells)):
            yield cell, fn(cell)


def test_any_executor_order_stores_the_same_results(tmp_path: Path) -> None:
    cells = expand(suite(), approximators=[Exact, Offset], splits=SPLITS)
    with Store(tmp_path / "a.sqlite") as a, Store(tmp_path / "b.sqlite") as b:
        run_suite(cells, a)
        summary = run_suite(cells, b, executor=ReversedExecutor())
        assert summary.ran == len(cells) and summary.exit_code == 0

        def accuracy(store: Store) -> dict[tuple[str, int, str], float]:
            return {(r.cell.approximator, r.cell.seed, r.metric.column): r.metric.value
                    for r in store.records(task="accuracy") if isinstance(r, MetricRecord)}

        assert accuracy(a) == accuracy(b) and len(accuracy(a)) == 2 * 2 * 11
        assert a.completed_keys() == b.completed_keys()


def test_progress_callback_sees_every_cell(tmp_path: Path) -> None:
    cells = expand(suite(), approximators=[Exact], splits=SPLITS)
    seen: list[str] = []
    with Store(tmp_path / "r.sqlite") as store:
        run_suite(cells, store, on_done=lambda cell, status: seen.append(status))
        run_suite(cells, store, on_done=lambda cell, status: seen.append(status))
    assert seen == ["ok"] * 4 + ["skipped"] * 4


# -- the command line ----------------------------------------------------------------------

PLUGIN = textwrap.dedent('''
    import numpy as np
    from lsbench.approximator import Approximator
    from lsbench.hookspecs import hookimpl
    from lsbench.operators import lotka_sharpe

    class Exact(Approximator):
        name = "tiny-exact"
        def predict(self, k, mu, a):
            return lotka_sharpe(k, mu, a)

    class Broken(Approximator):
        name = "tiny-broken"
        def predict(self, k, mu, a):
            raise ZeroDivisionError("no luck")

    @hookimpl
    def register_approximators(register):
        register(Exact)
        register(Broken)
''')


@pytest.fixture
def cli_env(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> dict[str, Path]:
    monkeypatch.setenv("LSBENCH_PLUGINS", "")  # only the local plugin file loads
    monkeypatch.setenv("LSBENCH_DATA", str(tmp_path / "data"))
    plugin = tmp_path / "tiny.py"
    plugin.write_text(PLUGIN)
    definition = {
        "name": "tiny", "reference": "tiny-exact",
        "dataset": {"n": N, "splits": {"test": {"size": 12}}, "train_split": None,
                    "val_split": None},
        "approximators": [{"name": "tiny-exact"}, {"name": "tiny-broken"}],
        "tasks": [{"name": "accuracy"}, {"name": "cost", "options": {"repeats": 2,
                                                                     "throughput_batch": 20}}],
    }
    path = tmp_path / "tiny.json"
    path.write_text(json.dumps(definition))
    return {"plugin": plugin, "suite": path, "store": tmp_path / "r.sqlite"}


def test_cli_run_stores_failures_and_exits_nonzero(cli_env: dict[str, Path],
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    args = ["run", "--suite", str(cli_env["suite"]), "--plugin", str(cli_env["plugin"]),
            "--store", str(cli_env["store"]), "--no-progress"]
    assert main(args) == 1
    out, err = capsys.readouterr()
    assert "ZeroDivisionError: no luck" in err and "4 cells" in out
    assert main([*args, "--approximator", "tiny-exact"]) == 0  # stored: skipped
    assert "already stored" in capsys.readouterr().out
    with Store(cli_env["store"]) as store:
        assert count_attempts(store) == 4


def test_cli_run_rejects_bad_input_with_exit_2(cli_env: dict[str, Path],
                                               capsys: pytest.CaptureFixture[str]) -> None:
    base = ["run", "--plugin", str(cli_env["plugin"]), "--store", str(cli_env["store"])]
    assert main([*base, "--suite", "no-such-suite"]) == 2
    assert "no suite 'no-such-suite'" in capsys.readouterr().err
    assert main([*base, "--suite", str(cli_env["suite"]), "--approximator", "nope"]) == 2
    assert "unknown approximator 'nope'" in capsys.readouterr().err
    assert main([*base, "--suite", str(cli_env["suite"]), "--workers", "0"]) == 2
    assert not cli_env["store"].exists()


def store_contents(path: Path) -> list[tuple[str, ...]]:
    """A store's records without their timing: keys, statuses, metrics and reasons."""
    with Store(path) as store:
        return sorted(
            (r.cell.key(), r.status, getattr(r, "metric", None) and r.metric.name,
             repr(getattr(r, "metric", None) and r.metric.value),
             getattr(r, "reason", ""))
            for r in store.records())


def test_cli_run_with_worker_processes_stores_what_in_process_stores(
        cli_env: dict[str, Path], tmp_path: Path) -> None:
    base = ["run", "--suite", str(cli_env["suite"]), "--plugin", str(cli_env["plugin"]),
            "--no-progress", "--task", "accuracy"]
    pooled = tmp_path / "pooled.sqlite"
    assert main([*base, "--store", str(cli_env["store"])]) == 1
    assert main([*base, "--store", str(pooled), "--workers", "2"]) == 1

    assert store_contents(pooled) == store_contents(cli_env["store"])


def test_cli_run_on_a_dask_local_cluster_stores_what_in_process_stores(
        cli_env: dict[str, Path], tmp_path: Path) -> None:
    # A real LocalCluster on loopback: a scheduler and two worker processes.
    base = ["run", "--suite", str(cli_env["suite"]), "--plugin", str(cli_env["plugin"]),
            "--no-progress", "--task", "accuracy"]
    on_dask = tmp_path / "dask.sqlite"
    assert main([*base, "--store", str(cli_env["store"])]) == 1
    assert main([*base, "--store", str(on_dask), "--executor", "dask", "--workers", "2"]) == 1

    assert store_contents(on_dask) == store_contents(cli_env["store"])


def test_cli_run_rejects_a_scheduler_without_dask(cli_env: dict[str, Path]) -> None:
    args = ["run", "--suite", str(cli_env["suite"]), "--plugin", str(cli_env["plugin"]),
            "--store", str(cli_env["store"]), "--scheduler", "tcp://127.0.0.1:1"]
    assert main(args) == 2
    assert main([*args, "--executor", "dask", "--cell-timeout", "5"]) == 2


def test_cli_run_on_an_existing_dask_scheduler(cli_env: dict[str, Path], tmp_path: Path) -> None:
    from distributed import LocalCluster

    base = ["run", "--suite", str(cli_env["suite"]), "--plugin", str(cli_env["plugin"]),
            "--no-progress", "--task", "accuracy"]
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster:
        assert main([*base, "--store", str(tmp_path / "s.sqlite"), "--executor", "dask",
                     "--scheduler", cluster.scheduler_address]) == 1
    with Store(tmp_path / "s.sqlite") as store:
        statuses = sorted(r.status for r in store.records())
    assert "failed" in statuses and "ok" in statuses  # tiny-broken fails, tiny-exact passes
