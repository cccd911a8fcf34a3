"""Identity by specification: datasets, cells and checkpoints are named by what defines
them, never by the bits of their labels (which move with the CPU and the JIT switch)."""

from __future__ import annotations

import json
import os
import shutil
import sqlite3
import subprocess
import sys
from dataclasses import dataclass, replace
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from numpy.typing import NDArray
from runnerkit import SPLITS, Exact, Mean, suite
from storeutil import content_keyed_cells

from lsbench import jit
from lsbench.approximator import data_identity
from lsbench.data import datasets
from lsbench.data.datasets import (
    BUILTIN_SPLITS,
    Dataset,
    DatasetSpec,
    SplitInfo,
    build_dataset,
    from_arrays,
    load_dataset,
    load_split,
    spec_identity,
)
from lsbench.data.splits import build_splits, dataset_hash
from lsbench.errors import InputError, PluginError
from lsbench.execution.cells import run_cell
from lsbench.execution.fitting import FIT_CACHE, check_checkpoint
from lsbench.execution.plan import expand
from lsbench.execution.runner import run_suite
from lsbench.plugins import clear_registry_cache, get_registry
from lsbench.report.leaderboard import board_rows
from lsbench.storage.exchange import verify_records
from lsbench.storage.provenance import environment
from lsbench.storage.records import (
    CellInfo,
    FailureRecord,
    Metric,
    MetricRecord,
    Provenance,
    ResultsFile,
)
from lsbench.storage.store import STORE_VERSION, Store
from lsbench.suites import Suite

FloatArray = NDArray[np.float64]
N = 41
ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class SpecSplit:
    a: FloatArray
    k: FloatArray
    mu: FloatArray
    zeta: FloatArray
    content_hash: str
    spec_hash: str


def nudged(data: Dataset) -> Dataset:
    """``data`` with every label moved by one ulp, as another CPU or code path may give."""
    return Dataset(a=data.a, k=data.k, mu=data.mu, g=data.g,
                   zeta=np.nextafter(data.zeta, np.inf), R0=data.R0, params=data.params,
                   meta=data.meta)


# -- datasets -------------------------------------------------------------------------------

def test_the_identity_is_the_spec_not_the_bits() -> None:
    data = load_split("val", size=12, n=N, cache=False, splits=BUILTIN_SPLITS)
    other = nudged(data)
    assert other.content_hash != data.content_hash
    assert other.spec_hash == data.spec_hash == data.meta["spec_hash"]
    assert data.spec_hash == spec_identity(DatasetSpec(split="val", size=12, n=N),
                                           BUILTIN_SPLITS["val"])
    assert dataset_hash({"val": other}) == dataset_hash({"val": data})


def test_the_identity_changes_with_every_part_of_the_spec(
        monkeypatch: pytest.MonkeyPatch) -> None:
    base = DatasetSpec(split="test", size=10, seed=0, n=N, A=1.0)
    variants = [base.model_copy(update=change) for change in (
        {"split": "val"}, {"size": 11}, {"seed": 1}, {"n": N + 2}, {"A": 2.0})]
    identities = {spec_identity(s, BUILTIN_SPLITS[s.split]) for s in [base, *variants]}
    assert len(identities) == 6
    info = BUILTIN_SPLITS["test"]
    assert spec_identity(base, replace(info, version="2")) != spec_identity(base, info)
    assert spec_identity(base, replace(info, options={**info.options, "r0_min": 1.3})
                         ) != spec_identity(base, info)
    with pytest.raises(PluginError, match="must hold JSON values"):
        spec_identity(base, replace(info, options={"ranges": np.ones(2)}))
    before = spec_identity(base, info)
    monkeypatch.setattr(datasets, "GENERATOR_VERSION", datasets.GENERATOR_VERSION + 1)
    assert spec_identity(base, info) != before


def test_labels_of_the_numpy_path_have_the_identity_of_the_compiled_ones() -> None:
    spec = DatasetSpec(split="test", size=64, n=101)
    compiled = build_dataset(spec, splits=BUILTIN_SPLITS)
    with jit.hidden("lsbench._compiled"):
        numpy_path = build_dataset(spec, splits=BUILTIN_SPLITS)
    # Across paths the labels agree within the solver's tolerance, not bit for bit.
    np.testing.assert_allclose(numpy_path.zeta, compiled.zeta, rtol=1e-12, atol=1e-13)
    assert numpy_path.spec_hash == compiled.spec_hash


def test_the_identity_follows_the_split_registration() -> None:
    from lsbench.control.adaptive_split import ADAPTIVE_SPLIT

    spec = DatasetSpec(split="adaptive", size=4, n=N)
    default = spec_identity(spec, ADAPTIVE_SPLIT)
    other = SplitInfo(ADAPTIVE_SPLIT.size, ADAPTIVE_SPLIT.build,
                      options={**ADAPTIVE_SPLIT.options, "provider": "elsewhere"})
    assert spec_identity(spec, other) != default
    bumped = SplitInfo(ADAPTIVE_SPLIT.size, ADAPTIVE_SPLIT.build, version="2",
                       options=ADAPTIVE_SPLIT.options)
    assert spec_identity(spec, bumped) != default
    assert spec_identity(spec, ADAPTIVE_SPLIT) == default


def test_a_subset_derives_its_identity_from_its_parent_and_the_index() -> None:
    data = load_split("test", size=12, n=N, cache=False, splits=BUILTIN_SPLITS)
    part = data.subset(np.arange(0, 12, 3))
    assert part.spec_hash == data.subset(slice(0, 12, 3)).spec_hash
    assert part.spec_hash == nudged(data).subset([0, 3, 6, 9]).spec_hash
    assert part.spec_hash != data.subset([0, 3, 6, 10]).spec_hash
    assert part.spec_hash != data.subset([3, 0, 6, 9]).spec_hash
    other = load_split("test", size=12, seed=1, n=N, cache=False, splits=BUILTIN_SPLITS)
    assert part.spec_hash != other.subset([0, 3, 6, 9]).spec_hash
    assert part.meta["parent"] == data.spec_hash


def test_arrays_without_a_spec_are_identified_by_their_content() -> None:
    data = load_split("test", size=6, n=N, cache=False, splits=BUILTIN_SPLITS)
    custom = from_arrays(data.a, data.k, data.mu)
    assert custom.spec_hash == custom.content_hash
    assert data_identity(custom) == custom.content_hash


def test_a_set_without_spec_hash_enters_by_content() -> None:
    assert data_identity(SPLITS["train"]) == SPLITS["train"].content_hash
    with_spec = {name: SpecSplit(s.a, s.k, s.mu, s.zeta, s.content_hash, f"spec-{name}")
                 for name, s in SPLITS.items()}
    assert dataset_hash(with_spec) != dataset_hash(SPLITS)
    assert data_identity(with_spec["train"]) == "spec-train"


def test_the_cache_is_keyed_by_identity_and_verified(tmp_path: Path) -> None:
    data = load_split("val", size=8, n=N, directory=tmp_path, splits=BUILTIN_SPLITS)
    (path,) = tmp_path.glob("val-*.npz")
    assert data.spec_hash[:16] in path.name
    assert load_dataset(path).spec_hash == data.spec_hash
    with np.load(path) as stored:
        payload = dict(stored)
    payload["zeta"] = np.nextafter(payload["zeta"], np.inf)
    np.savez(path, **payload)
    with pytest.raises(InputError, match="corrupt"):
        load_dataset(path)  # the content hash still checks the file


SPLIT_PLUGIN = '''
from lsbench.data.datasets import BUILTIN_SPLITS, SplitInfo
from lsbench.hookspecs import hookimpl


@hookimpl
def register_splits(register):
    register(SplitInfo(7, BUILTIN_SPLITS["test"].build, version="{version}",
                       options={{"family": "paper", "note": "seven test cases"}}), "sevens")
'''


@pytest.fixture
def fresh_registry() -> Any:
    clear_registry_cache()
    yield
    clear_registry_cache()


def test_a_plugin_split_is_identified_by_its_registration(
        tmp_path: Path, fresh_registry: None) -> None:
    identities = []
    for version in ("1", "2"):
        plugin = tmp_path / f"sevens_v{version}.py"
        plugin.write_text(SPLIT_PLUGIN.format(version=version))
        registry = get_registry([str(plugin)])
        info = registry.component("split", "sevens")
        assert isinstance(info, SplitInfo) and info.version == version
        data = load_split("sevens", n=N, directory=tmp_path / "cache",
                          splits=registry.splits())
        assert len(data) == 7
        assert data.spec_hash == spec_identity(DatasetSpec(split="sevens", size=7, n=N), info)
        identities.append(data.spec_hash)
    assert identities[0] != identities[1]
    # One cache file per identity: the new version does not read the old one's file.
    assert len(list((tmp_path / "cache").glob("sevens-*.npz"))) == 2


# -- cells ------------------------------------------------------------------------------------

def test_cell_keys_do_not_move_with_the_labels_last_bits() -> None:
    data = build_splits(suite().dataset, cache=False, splits=BUILTIN_SPLITS)
    moved = {name: nudged(d) for name, d in data.items()}  # type: ignore[arg-type]
    first = expand(suite(), approximators=[Exact, Mean], splits=data, registry=get_registry())
    second = expand(suite(), approximators=[Exact, Mean], splits=moved, registry=get_registry())
    assert [c.key for c in first] == [c.key for c in second]
    assert {c.info.config_hash for c in first} == {c.info.config_hash for c in second}
    assert {c.info.dataset_hash for c in first} == {dataset_hash(data)}


# -- checkpoints ------------------------------------------------------------------------------

def krr_suite() -> Suite:
    return Suite.model_validate({
        "name": "ident", "reference": "newton",
        "dataset": {"n": N, "splits": {"train": {"size": 30}, "val": {"size": 10},
                                       "test": {"size": 10}}},
        "approximators": [{"name": "newton"},
                          {"name": "krr-laplace",
                           "options": {"length_scales": [2.0], "alphas": [1e-8]}}],
        "tasks": [{"name": "accuracy"}], "seeds": [0],
    })


def _krr_cell(tmp_path: Path) -> tuple[Any, Path]:
    checkpoints = tmp_path / "checkpoints"
    cells = expand(krr_suite(), cache=False, checkpoint_dir=checkpoints, registry=get_registry())
    with Store(tmp_path / "r.sqlite") as store:
        assert run_suite(cells, store).exit_code == 0
    state = checkpoints / "krr-laplace" / "seed-0" / "krr_laplace.json"
    assert state.is_file()
    return next(c for c in cells if c.info.approximator == "krr-laplace"), state


def _rewrite(state: Path, **changes: Any) -> None:
    record = json.loads(state.read_text())
    for key, value in changes.items():
        if value is None:
            record.pop(key)
        else:
            record[key] = value
    state.write_text(json.dumps(record))


def test_a_checkpoint_of_the_same_spec_with_another_content_hash_is_accepted(
        tmp_path: Path) -> None:
    cell, state = _krr_cell(tmp_path)
    train = build_splits(krr_suite().dataset, cache=False, splits=BUILTIN_SPLITS)["train"]
    recorded = json.loads(state.read_text())
    assert recorded["train_spec_hash"] == train.spec_hash  # type: ignore[attr-defined]
    assert recorded["train_hash"] == train.content_hash
    _rewrite(state, train_hash="0" * 64)  # its labels hashed on another machine
    FIT_CACHE.clear()
    records = run_cell(cell)
    assert all(isinstance(r, MetricRecord) for r in records), records
    assert {r.provenance.checkpoint for r in records} == {str(state.parent)}


def test_a_checkpoint_of_another_spec_is_refused_in_one_line(tmp_path: Path) -> None:
    cell, state = _krr_cell(tmp_path)
    _rewrite(state, train_spec_hash="f" * 32)
    FIT_CACHE.clear()
    (failure,) = run_cell(cell)
    assert isinstance(failure, FailureRecord)
    assert f'does not match the cell: train_spec_hash is "{"f" * 32}"' in failure.reason
    assert "\n" not in failure.reason


def test_a_checkpoint_from_before_spec_identity_is_refused_in_one_line(tmp_path: Path) -> None:
    cell, state = _krr_cell(tmp_path)
    _rewrite(state, train_spec_hash=None)  # only the content train_hash, as format 1
    FIT_CACHE.clear()
    (failure,) = run_cell(cell)
    assert isinstance(failure, FailureRecord)
    assert "predates specification identity" in failure.reason
    assert "re-fit it" in failure.reason and "\n" not in failure.reason


def test_check_checkpoint_compares_the_spec_identity(tmp_path: Path) -> None:
    cells = expand(suite(), approximators=[Exact, Mean], splits=SPLITS, seeds=[0],
                   tasks=["accuracy"], registry=get_registry())
    mean = next(c for c in cells if c.info.approximator == "mean")
    loaded = Mean(**mean.options).fit(SPLITS["train"])
    loaded.train_spec_hash = "spec-a"  # type: ignore[attr-defined]
    loaded.train_hash = "content-1"  # type: ignore[attr-defined]
    check_checkpoint(tmp_path, loaded, mean, "spec-a")
    with pytest.raises(InputError, match='train_spec_hash is "spec-a", the suite needs '
                                         '"spec-b"'):
        check_checkpoint(tmp_path, loaded, mean, "spec-b")
    loaded.train_spec_hash = None  # type: ignore[attr-defined]
    with pytest.raises(InputError, match="predates specification identity"):
        check_checkpoint(tmp_path, loaded, mean, "spec-a")


def test_a_torch_checkpoint_of_format_1_loads_without_a_spec_identity(tmp_path: Path) -> None:
    torch = pytest.importorskip("torch")
    from pydantic import BaseModel

    from lsbench.learned.checkpoints import MANIFEST, load_checkpoint, save_checkpoint

    class Options(BaseModel):
        width: int = 3

    target = save_checkpoint(tmp_path / "ck", name="net", version="1", options=Options(),
                             tensors={"w": torch.ones(3)}, train_hash="c", train_spec_hash="s")
    assert load_checkpoint(target).train_spec_hash == "s"
    manifest = json.loads((target / MANIFEST).read_text())
    del manifest["train_spec_hash"]
    (target / MANIFEST).write_text(json.dumps({**manifest, "format": 1}))
    old = load_checkpoint(target)
    assert old.train_spec_hash is None and old.train_hash == "c"
    (target / MANIFEST).write_text(json.dumps({**manifest, "train_spec_hash": 7}))
    with pytest.raises(InputError, match="train_spec_hash"):
        load_checkpoint(target)


# -- the store, boards and imports --------------------------------------------------------------

PROVENANCE = Provenance(environment=environment(), options={}, wall_time_s=0.1,
                        timestamp=datetime(2026, 1, 1, tzinfo=UTC),
                        key_inputs={"task": {"name": "t"}})


def cell_info(dataset: str, seed: int = 0, approximator: str = "a") -> CellInfo:
    from lsbench.storage.records import options_hash

    return CellInfo(suite="s", task="t", task_version="1", approximator=approximator,
                    approximator_version="1", approximator_kind="numeric",
                    options_hash=options_hash({}, {"task": {"name": "t"}}),
                    dataset_hash=dataset, seed=seed, config_hash=f"config-{dataset}")


def metric(info: CellInfo, schema: int = 3) -> MetricRecord:
    return MetricRecord(schema_version=schema, cell=info, provenance=PROVENANCE,  # type: ignore[arg-type]
                        metric=Metric(name="m", value=1.0))


def test_an_old_store_is_migrated_and_keeps_its_records(tmp_path: Path) -> None:
    path = tmp_path / "old.sqlite"
    shutil.copy(ROOT / "tests" / "fixtures" / "store_v1.sqlite", path)
    with Store(path, readonly=True) as store:
        old_records = store.records()
        assert content_keyed_cells(store) == store.count_cells() > 0
    with Store(path) as store:
        assert store.version == STORE_VERSION >= 3
        assert store.records() == old_records  # readable, unchanged
        old_cells = store.count_cells()
        assert content_keyed_cells(store) == old_cells
        store.write_cell([metric(cell_info("ab" * 16))])
        assert store.count_cells() == old_cells + 1
        assert content_keyed_cells(store) == old_cells
    db = sqlite3.connect(path)
    meta = dict(db.execute("SELECT name, value FROM meta").fetchall())
    db.close()
    assert meta["cell_identity"] == "spec" and meta["content_keyed_through"] == str(old_cells)
    with Store(tmp_path / "new.sqlite") as store:
        store.write_cell([metric(cell_info("ab" * 16))])
        assert content_keyed_cells(store) == 0


def test_a_board_marks_a_row_whose_data_is_named_by_content() -> None:
    records = [metric(cell_info("12345678" * 4), schema=2),
               metric(cell_info("abcdef01" * 4), schema=3)]
    labels = sorted(str(row.label) for row in board_rows(records, {}))  # labels need no ranks
    assert labels == ["a (data=12345678 (content))", "a (data=abcdef01)"]


def test_an_import_takes_one_dataset_per_kind_of_identity(tmp_path: Path) -> None:
    old, new = "12345678" * 4, "abcdef01" * 4
    mixed = ResultsFile(suite="s", records=(metric(cell_info(old), schema=2),
                                            metric(cell_info(new, seed=1))))
    verify_records(mixed, tmp_path / "results.json",
                   declarations={}, splits=BUILTIN_SPLITS)  # a migrated store publishes both
    two = ResultsFile(suite="s", records=(metric(cell_info(new)),
                                          metric(cell_info("ff" * 16, seed=1))))
    with pytest.raises(InputError, match="one suite has one dataset"):
        verify_records(two, tmp_path / "results.json", declarations={}, splits=BUILTIN_SPLITS)


# -- the JIT switch: a suite resumes --------------------------------------------------------

RESUME_SUITE = {
    "name": "resume", "reference": "newton",
    "dataset": {"n": N, "splits": {"train": {"size": 30}, "val": {"size": 10},
                                   "test": {"size": 16}}},
    "approximators": [{"name": "newton"}, {"name": "bisection"},
                      {"name": "krr-laplace",
                       "options": {"length_scales": [2.0], "alphas": [1e-8]}}],
    "tasks": [{"name": "accuracy"}], "seeds": [0, 1],
}


def _run(tmp_path: Path, data: str, *extra: str, no_jit: bool) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "LSBENCH_DATA": str(tmp_path / data)}
    env.pop("LSBENCH_NO_JIT", None)
    if no_jit:
        env["LSBENCH_NO_JIT"] = "1"
    args = [sys.executable, "-m", "lsbench.cli", "run", "--suite", str(tmp_path / "s.json"),
            "--store", str(tmp_path / "r.sqlite"), "--in-process", "--no-progress", *extra]
    return subprocess.run(args, env=env, capture_output=True, text=True, timeout=600,
                          check=False)


def _identities(folder: Path) -> set[str]:
    return {load_dataset(p).spec_hash for p in folder.glob("*.npz")}


@pytest.mark.slow  # a whole subprocess run: `make test-slow`, in CI
def test_a_suite_run_with_the_jit_resumes_whole_with_it_off(tmp_path: Path) -> None:
    (tmp_path / "s.json").write_text(json.dumps(RESUME_SUITE))
    checkpoints = ["--reuse-checkpoints", str(tmp_path / "checkpoints")]
    first = _run(tmp_path, "data-jit", *checkpoints, no_jit=False)
    assert first.returncode == 0, first.stderr
    with Store(tmp_path / "r.sqlite") as store:
        cells = store.count_cells()
    assert cells == 4  # newton and bisection on one seed (numeric), krr-laplace on two
    # Another data cache, so that the labels are computed again, on the numpy path (on
    # the machine this was written on, 52 of the 56 labels then differ, by up to 2e-15).
    second = _run(tmp_path, "data-nojit", no_jit=True)
    assert second.returncode == 0, second.stderr
    with Store(tmp_path / "r.sqlite") as store:
        assert store.count_cells() == cells  # nothing computed: every cell resumed
    assert "already stored" in second.stdout
    assert len(_identities(tmp_path / "data-jit")) == 3
    assert _identities(tmp_path / "data-jit") == _identities(tmp_path / "data-nojit")
    # The checkpoints fitted with the JIT's labels are reused on the numpy path's.
    third = _run(tmp_path, "data-nojit", *checkpoints, "--force", no_jit=True)
    assert third.returncode == 0, third.stderr
    with Store(tmp_path / "r.sqlite") as store:
        krr = [r for r in store.records() if r.cell.approximator == "krr-laplace"]
    assert krr and all(isinstance(r, MetricRecord) for r in krr)
    assert {r.provenance.checkpoint for r in krr} == {
        str(tmp_path / "checkpoints" / "krr-laplace" / f"seed-{s}") for s in (0, 1)}
