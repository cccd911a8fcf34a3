"""lsbench.data.npz closes the file of an unreadable .npz (numpy's np.load leaks its own)."""

from __future__ import annotations

import gc
import io
import warnings
from pathlib import Path

import numpy as np
import pytest

from lsbench.data.npz import load_arrays
from lsbench.errors import InputError


def test_a_truncated_npz_is_refused_and_its_file_closed(tmp_path: Path) -> None:
    buffer = io.BytesIO()
    np.savez(buffer, k=np.ones((4, 8)), mu=np.ones((4, 8)))
    path = tmp_path / "truncated.npz"
    path.write_bytes(buffer.getvalue()[: len(buffer.getvalue()) // 2])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with pytest.raises(InputError, match=r"truncated\.npz is not a readable \.npz"):
            load_arrays(path, ("k", "mu"))
        gc.collect()
    assert [w for w in caught if issubclass(w.category, ResourceWarning)] == []
