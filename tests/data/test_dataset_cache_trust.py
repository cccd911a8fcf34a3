"""A dataset cache file is checked against the exact solver, not only its own hash; and
``LSBENCH_DATA`` is read as a shell would (``~`` is the home folder)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from lsbench.data.datasets import BUILTIN_SPLITS, data_dir, load_split, save_dataset
from lsbench.errors import InputError

SIZE = 16


def test_a_rewritten_cache_whose_hash_matches_is_rebuilt(tmp_path: Path) -> None:
    first = load_split("test", size=SIZE, n=51, directory=tmp_path, splits=BUILTIN_SPLITS)
    (path,) = tmp_path.glob("*.npz")
    # Labels shifted by 0.01, the hash recomputed: the file verifies as whole.
    forged = dataclasses.replace(first, zeta=first.zeta + 0.01)
    save_dataset(forged, path)
    again = load_split("test", size=SIZE, n=51, directory=tmp_path, splits=BUILTIN_SPLITS)
    assert np.allclose(again.zeta, first.zeta, rtol=0, atol=1e-12)
    assert again.content_hash != forged.content_hash


def test_one_forged_label_is_found_among_the_spot_checks(tmp_path: Path) -> None:
    first = load_split("test", size=4, n=51, directory=tmp_path, splits=BUILTIN_SPLITS)
    (path,) = tmp_path.glob("*.npz")
    zeta = first.zeta.copy()
    zeta[2] += 1e-6
    save_dataset(dataclasses.replace(first, zeta=zeta), path)
    again = load_split("test", size=4, n=51, directory=tmp_path, splits=BUILTIN_SPLITS)
    assert abs(again.zeta[2] - first.zeta[2]) < 1e-12


def test_an_intact_cache_is_used(tmp_path: Path) -> None:
    first = load_split("test", size=SIZE, n=51, directory=tmp_path, splits=BUILTIN_SPLITS)
    (path,) = tmp_path.glob("*.npz")
    stamp = path.stat().st_mtime_ns
    assert load_split("test", size=SIZE, n=51, directory=tmp_path,
                      splits=BUILTIN_SPLITS).content_hash == \
        first.content_hash
    assert path.stat().st_mtime_ns == stamp


def test_lsbench_data_expands_the_home_folder(monkeypatch: pytest.MonkeyPatch,
                                              tmp_path: Path) -> None:
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.setenv("LSBENCH_DATA", "~/cache")
    assert data_dir() == tmp_path / "cache"


def test_lsbench_data_of_an_unknown_user_is_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("LSBENCH_DATA", "~nouser-lsbench/x")
    with pytest.raises(InputError, match="LSBENCH_DATA"):
        data_dir()
