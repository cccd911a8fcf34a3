"""One reader of user .npz files: `lsbench evaluate`'s whole reads and `lsbench solve`'s
chunked ones open, check and refuse a file the same way, in the same words."""

from __future__ import annotations

import importlib.util
import io
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from lsbench.data.npz import iter_profiles, load_arrays
from lsbench.errors import InputError

A = np.linspace(0.0, 1.0, 11)


def _whole(path: Path) -> Any:
    return load_arrays(path, ("a", "k", "mu"))


def _streamed(path: Path) -> Any:
    a, shape, chunks = iter_profiles(path)
    return a, shape, list(chunks)


def _missing(path: Path) -> None:
    pass


def _corrupt(path: Path) -> None:
    path.write_bytes(b"not a zip file")


def _lacks_mu(path: Path) -> None:
    np.savez(path, a=A, k=np.ones(11))


def _objects(path: Path) -> None:
    np.savez(path, a=A, k=np.array([object()] * 11), mu=np.ones(11))


def _text(path: Path) -> None:
    np.savez(path, a=A, k=np.array(["x"] * 11), mu=np.ones(11))


def _truncated_member(path: Path) -> None:
    # mu's header promises 11 values; the member holds 6.
    buffer = io.BytesIO()
    np.lib.format.write_array(buffer, np.ones(11))
    with zipfile.ZipFile(path, "w") as archive:
        for name, values in (("a", A), ("k", np.ones(11))):
            with archive.open(f"{name}.npy", "w") as member:
                np.lib.format.write_array(member, values)
        archive.writestr("mu.npy", buffer.getvalue()[:-40])


@pytest.mark.parametrize(("make", "words"), [
    (_missing, "no such file"), (_corrupt, "is not a readable .npz file"),
    (_lacks_mu, "lacks mu (it has: a, k)"),
    (_objects, "field k is not a numeric array without pickled objects"),
    (_text, "field k is not a numeric array without pickled objects"),
    (_truncated_member, "field mu is truncated"),
])
def test_both_readers_refuse_a_bad_file_in_the_same_words(
        tmp_path: Path, make: Callable[[Path], None], words: str) -> None:
    path = tmp_path / "bad.npz"
    make(path)
    messages = []
    for read in (_whole, _streamed):
        with pytest.raises(InputError) as caught:
            read(path)
        messages.append(str(caught.value))
    assert messages[0] == messages[1]
    assert messages[0].startswith(f"data file {path}") and words in messages[0]


def test_both_readers_read_the_same_values(tmp_path: Path) -> None:
    path = tmp_path / "good.npz"
    k = np.arange(33, dtype=np.int32).reshape(3, 11)
    np.savez_compressed(path, a=A, k=k, mu=np.asfortranarray(np.ones((3, 11))) * 0.5)
    whole = _whole(path)
    assert {name: arr.dtype for name, arr in whole.items()} == dict.fromkeys(
        ("a", "k", "mu"), np.dtype(np.float64))
    np.testing.assert_array_equal(whole["k"], k)
    path_c = tmp_path / "c.npz"
    np.savez(path_c, a=A, k=k, mu=np.full((3, 11), 0.5))
    a, shape, chunks = _streamed(path_c)
    np.testing.assert_array_equal(a, A)
    assert shape == (3,)
    np.testing.assert_array_equal(np.concatenate([c[1] for c in chunks]), whole["k"])
    np.testing.assert_array_equal(np.concatenate([c[2] for c in chunks]), whole["mu"])


def test_there_is_one_reader() -> None:
    assert importlib.util.find_spec("lsbench.cli.npz") is None
