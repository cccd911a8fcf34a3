"""Datasets: exact labels, determinism, hashing, the OOD splits and the verified cache."""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lsbench.cli import main
from lsbench.components import SplitInfo
from lsbench.data.datasets import (
    BUILTIN_SPLITS,
    DATA_ENV,
    Dataset,
    DatasetSpec,
    build_dataset,
    content_hash,
    data_dir,
    from_arrays,
    labelled,
    load_dataset,
    load_split,
    save_dataset,
    spec_grid,
    split_meta,
)
from lsbench.data.families import (
    NEAR_CRITICAL_R0,
    PARAM_NAMES,
    SHIFTED_RANGES,
    noisy_profiles,
    profiles_from_params,
    rescale_fertility,
    sample_paper_family,
)
from lsbench.errors import InputError
from lsbench.grid import age_grid
from lsbench.operators import characteristic, net_reproduction

SIZE = 24


def small(split: str) -> Dataset:
    return load_split(split, size=SIZE, cache=False, splits=BUILTIN_SPLITS)


# -- exact identities ------------------------------------------------------------------

def test_labels_solve_the_lotka_sharpe_condition() -> None:
    data = small("train")
    F = characteristic(data.k, data.mu, data.zeta, data.a)
    assert np.max(np.abs(F - 1.0)) < 1e-12
    np.testing.assert_allclose(data.R0, net_reproduction(data.k, data.mu, data.a), rtol=1e-13)
    assert (data.R0 > 1.2).all() and (data.zeta > 0).all()


def test_parameters_reproduce_the_profiles() -> None:
    data = small("test")
    k, mu, g = profiles_from_params(data.params, data.a)
    np.testing.assert_array_equal(k, data.k)
    np.testing.assert_array_equal(mu, data.mu)
    np.testing.assert_array_equal(g, data.g)
    assert data.meta["param_names"] == list(PARAM_NAMES)


def test_rescaled_fertility_hits_the_target_R0_and_stays_in_the_family() -> None:
    grid = age_grid()
    sample = sample_paper_family(8, 3, grid)
    target = np.linspace(0.9, 1.1, 8)
    scaled = rescale_fertility(sample, target)
    np.testing.assert_allclose(net_reproduction(scaled.k, scaled.mu, grid), target, rtol=1e-12)
    k, _, _ = profiles_from_params(scaled.params, grid)
    np.testing.assert_allclose(k, scaled.k, rtol=1e-13)


def test_content_hash_sees_every_bit_and_the_metadata() -> None:
    arrays = {"x": np.linspace(0.0, 1.0, 5), "y": np.arange(3.0)}
    base = content_hash(arrays, {"split": "s", "size": 3})
    assert base == content_hash(dict(reversed(arrays.items())), {"size": 3, "split": "s"})
    flipped = arrays["x"].copy()
    flipped.view(np.uint64)[2] ^= 1
    assert content_hash({**arrays, "x": flipped}, {"split": "s", "size": 3}) != base
    assert content_hash(arrays, {"split": "s", "size": 4}) != base
    assert content_hash({"x": arrays["x"].reshape(1, 5), "y": arrays["y"]},
                        {"split": "s", "size": 3}) != base


def test_a_dataset_is_deterministic_given_its_spec() -> None:
    spec = DatasetSpec(split="train", size=SIZE, seed=5)
    # One machine and code path, twice: bit for bit.
    assert build_dataset(spec,
                         splits=BUILTIN_SPLITS).content_hash == build_dataset(spec,
                                                             splits=BUILTIN_SPLITS).content_hash
    other = build_dataset(DatasetSpec(split="train", size=SIZE, seed=6), splits=BUILTIN_SPLITS)
    assert other.content_hash != build_dataset(spec, splits=BUILTIN_SPLITS).content_hash
    assert other.spec_hash != build_dataset(spec, splits=BUILTIN_SPLITS).spec_hash


def test_splits_draw_from_distinct_streams() -> None:
    train, val, test = small("train"), small("val"), small("test")
    for a, b in ((train, val), (train, test), (val, test)):
        assert not np.isin(a.params[:, 0], b.params[:, 0]).any()


# -- out-of-distribution splits -----------------------------------------------------------

def test_grid_splits_are_the_test_functions_at_other_resolutions() -> None:
    test, coarse, fine = small("test"), small("grid-251"), small("grid-1001")
    assert coarse.a.shape == (251,) and fine.a.shape == (1001,)
    np.testing.assert_array_equal(coarse.params, test.params)
    np.testing.assert_array_equal(fine.params, test.params)
    # The 251-point ages are every other 501-point age, and the 501-point ages every
    # other 1001-point age: the same function values, up to the rounding of the ages.
    np.testing.assert_allclose(coarse.k, test.k[:, ::2], rtol=1e-12)
    np.testing.assert_allclose(fine.mu[:, ::2], test.mu, rtol=1e-12)
    # Same functions, so the same ζ up to the quadrature's O(h^6) error.
    assert np.max(np.abs(coarse.zeta - test.zeta)) < 1e-8
    assert np.max(np.abs(fine.zeta - test.zeta)) < 1e-9


def test_near_critical_split_has_R0_near_one_and_zeta_near_zero() -> None:
    data = small("near-critical")
    lo, hi = NEAR_CRITICAL_R0
    assert ((lo < data.R0) & (hi > data.R0)).all()
    # ζ and ln R0 share their sign (F is decreasing and F(0) = R0).
    assert (np.sign(data.zeta) == np.sign(np.log(data.R0))).all()
    assert np.max(np.abs(data.zeta)) < 0.5


def test_shifted_split_draws_from_the_shifted_ranges() -> None:
    data = small("shifted")
    for name, (lo, hi) in SHIFTED_RANGES.items():
        column = data.params[:, PARAM_NAMES.index(name)]
        assert ((column >= lo) & (column <= hi)).all(), name
    assert (data.R0 > 1.2).all()


def test_noisy_split_is_the_test_profiles_times_smooth_nonnegative_noise() -> None:
    test, noisy = small("test"), small("noisy")
    np.testing.assert_array_equal(noisy.params, test.params)
    ratio = noisy.k / test.k
    assert (noisy.k >= 0).all() and (noisy.mu >= 0).all()
    assert not np.allclose(ratio, 1.0)
    # Smooth: the ratio changes little from one age to the next.
    assert np.max(np.abs(np.diff(ratio, axis=-1))) < 0.05
    F = characteristic(noisy.k, noisy.mu, noisy.zeta, noisy.a)
    assert np.max(np.abs(F - 1.0)) < 1e-12


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), amplitude=st.floats(0.0, 3.0))
def test_noise_is_nonnegative_and_vanishes_at_zero_amplitude(seed: int, amplitude: float) -> None:
    grid = age_grid(1.0, 51)
    k = sample_paper_family(2, 0, grid).k
    out = noisy_profiles(k, grid, seed, amplitude=amplitude)
    assert (out >= 0).all()
    np.testing.assert_array_equal(noisy_profiles(k, grid, seed, amplitude=0.0), k)


def test_a_registered_split_is_built_from_the_mapping_it_is_given() -> None:
    # No ambient registry: a split outside BUILTIN_SPLITS exists only where it is passed.
    def build(spec: DatasetSpec) -> Dataset:
        sample = sample_paper_family(spec.size, spec.seed, spec_grid(spec))
        return labelled(sample.a, 0.9 * sample.k, sample.mu, sample.g, sample.params,
                        split_meta(spec, "scaled"))

    splits = {"scaled": SplitInfo(SIZE, build, options={"scale": 0.9})}
    with pytest.raises(InputError, match="unknown split 'scaled'"):
        small("scaled")
    data = load_split("scaled", size=SIZE, cache=False, splits=splits)
    assert len(data) == SIZE and data.meta["family"] == "scaled"
    assert np.max(np.abs(characteristic(data.k, data.mu, data.zeta, data.a) - 1)) < 1e-12


def test_the_adaptive_split_is_registered_by_the_core_plugin() -> None:
    from lsbench.control.adaptive_split import ADAPTIVE_SPLIT
    from lsbench.data.datasets import BUILTIN_SPLITS
    from lsbench.plugins import load_registry

    assert "adaptive" not in BUILTIN_SPLITS  # data/ does not run the closed loop
    assert load_registry(warn=False).split("adaptive") is ADAPTIVE_SPLIT


def test_user_arrays_are_validated_and_labelled() -> None:
    grid = age_grid(1.0, 101)
    sample = sample_paper_family(3, 0, grid)
    data = from_arrays(grid.a, sample.k, sample.mu)
    assert np.max(np.abs(characteristic(data.k, data.mu, data.zeta, grid) - 1)) < 1e-12
    bad = sample.k.copy()
    bad[1, 7] = -0.5
    with pytest.raises(InputError, match="index 7 of sample 1"):
        from_arrays(grid.a, bad, sample.mu)


# -- the cache ----------------------------------------------------------------------------

def test_cache_round_trip_and_rebuild_of_a_corrupt_file(
        tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    first = load_split("val", size=SIZE, directory=tmp_path, splits=BUILTIN_SPLITS)
    (path,) = tmp_path.glob("val-*.npz")
    assert load_split("val", size=SIZE, directory=tmp_path,
                      splits=BUILTIN_SPLITS).content_hash == first.content_hash
    with np.load(path) as stored:
        payload = dict(stored)
    payload["zeta"] = payload["zeta"] + 1e-15
    np.savez(path, **payload)
    with pytest.raises(InputError, match="corrupt"):
        load_dataset(path)
    with caplog.at_level(logging.WARNING, logger="lsbench.data.datasets"):
        again = load_split("val", size=SIZE, directory=tmp_path, splits=BUILTIN_SPLITS)
    assert "rebuilding" in caplog.text
    assert again.content_hash == first.content_hash
    assert again.spec_hash == first.spec_hash == first.meta["spec_hash"]
    path.write_bytes(b"not a zip file")
    assert load_split("val", size=SIZE, directory=tmp_path,
                      splits=BUILTIN_SPLITS).content_hash == first.content_hash
    assert load_dataset(path).content_hash == first.content_hash


def test_a_truncated_dataset_file_is_an_input_error(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    load_split("val", size=SIZE, directory=tmp_path, splits=BUILTIN_SPLITS)
    (path,) = tmp_path.glob("val-*.npz")
    cut = tmp_path / "cut.npz"
    cut.write_bytes(path.read_bytes()[:200])  # a zip whose directory is cut off
    with pytest.raises(InputError, match="not a readable lsbench dataset"):
        load_dataset(cut)
    assert main(["dataset", "info", str(cut)]) == 2
    err = capsys.readouterr().err
    assert "internal error" not in err and str(cut) in err


def test_data_dir_prefers_the_argument_then_the_environment(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(DATA_ENV, str(tmp_path / "env"))
    assert data_dir() == tmp_path / "env"
    assert data_dir(tmp_path / "arg") == tmp_path / "arg"
    load_split("test", size=8, splits=BUILTIN_SPLITS)
    assert list((tmp_path / "env").glob("test-*.npz"))
    monkeypatch.delenv(DATA_ENV)
    assert data_dir().name == "datasets"


def test_bad_split_arguments_are_input_errors() -> None:
    with pytest.raises(InputError, match="unknown split"):
        load_split("nope", cache=False, splits=BUILTIN_SPLITS)
    with pytest.raises(InputError, match="n = 251"):
        load_split("grid-251", n=501, cache=False, splits=BUILTIN_SPLITS)


# -- the CLI ----------------------------------------------------------------------------

def test_cli_build_then_info(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "test.npz"
    assert main(["dataset", "build", "test", "--size", "16", "--data", str(tmp_path),
                 "--out", str(out), "--json"]) == 0
    built = json.loads(capsys.readouterr().out)
    assert built["content_hash"] == load_dataset(out).content_hash
    assert built["spec_hash"] == load_dataset(out).spec_hash != built["content_hash"]
    assert built["size"] == 16
    assert main(["dataset", "info", str(out), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["content_hash"] == built["content_hash"]
    assert main(["dataset", "info"]) == 0
    assert "near-critical" in capsys.readouterr().out


def test_cli_rejects_a_corrupt_file_in_one_line(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = save_dataset(small("val"), tmp_path / "val.npz")
    with np.load(path) as stored:
        payload = dict(stored)
    payload["k"] = payload["k"] * 1.0001
    np.savez(path, **payload)
    assert main(["dataset", "info", str(path)]) == 2
    err = capsys.readouterr().err
    assert "corrupt" in err and len(err.strip().splitlines()) == 1


def test_subset_keeps_rows_and_records_its_parent() -> None:
    data = small("test")
    part = data.subset(np.arange(0, SIZE, 3))
    np.testing.assert_array_equal(part.zeta, data.zeta[::3])
    assert part.meta["parent"] == data.spec_hash and part.meta["size"] == len(part)
    assert part.content_hash != data.content_hash
    assert part.spec_hash not in (data.spec_hash, part.content_hash)
