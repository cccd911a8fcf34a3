"""Checkpoints that would do harm are refused: a malicious pickle, with no advice to lower
the guard, and a manifest naming a network too big to build, before it is built."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from lsbench.errors import InputError


def test_the_malicious_pickle_error_does_not_advise_weights_only_false(tmp_path: Path) -> None:
    import hashlib
    import pickle

    import torch

    from lsbench.learned.checkpoints import MANIFEST, WEIGHTS, load_checkpoint, save_checkpoint

    class _Payload:
        def __reduce__(self) -> tuple[object, tuple[str]]:
            return (print, ("code ran",))

    from pydantic import BaseModel

    class _Options(BaseModel):
        seed: int = 0

    directory = save_checkpoint(tmp_path / "ck", name="demo", version="1", options=_Options(),
                                tensors={"w": torch.zeros(2)}, train_hash="h",
                                train_spec_hash="s")
    (directory / WEIGHTS).write_bytes(pickle.dumps({"w": _Payload()}, protocol=2))
    manifest = json.loads((directory / MANIFEST).read_text())
    manifest["weights_sha256"] = hashlib.sha256((directory / WEIGHTS).read_bytes()).hexdigest()
    (directory / MANIFEST).write_text(json.dumps(manifest))
    with pytest.raises(InputError) as info:
        load_checkpoint(directory)
    message = str(info.value)
    assert "not a readable weights file" in message and "print" in message
    assert "weights_only" not in message and "safe_globals" not in message
    assert "\n" not in message and "\x1b" not in message


def test_a_manifest_naming_a_bigger_network_is_refused_before_it_is_built(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import torch
    from lsbench_plugins.laplace_mlp import LaplaceMLP

    from lsbench.learned.checkpoints import MANIFEST
    from lsbench.testing import tiny_labelled_set

    model = LaplaceMLP(budget="test", queries=4, hidden=8, depth=1)
    model.fit(tiny_labelled_set(size=16, n=41)).save(tmp_path / "ck")
    manifest = json.loads((tmp_path / "ck" / MANIFEST).read_text())
    manifest["options"]["hidden"] = 100000  # tens of GB, were it allocated
    (tmp_path / "ck" / MANIFEST).write_text(json.dumps(manifest))
    devices: list[str] = []
    original = LaplaceMLP._make_core

    def recording(self: Any, grid: Any, inputs: Any) -> Any:
        devices.append(torch.empty(0).device.type)
        if devices[-1] != "meta":
            raise AssertionError("the network was built for real before the check")
        return original(self, grid, inputs)

    monkeypatch.setattr(LaplaceMLP, "_make_core", recording)
    with pytest.raises(InputError, match=r"does not fit laplace-mlp's network with its "
                                         r"recorded options"):
        LaplaceMLP.load(tmp_path / "ck")
    assert devices == ["meta"]


def _forged(tmp_path: Path, **options: Any) -> Path:
    """A small fitted laplace-mlp checkpoint whose manifest is edited to ``options``."""
    from lsbench_plugins.laplace_mlp import LaplaceMLP

    from lsbench.learned.checkpoints import MANIFEST
    from lsbench.testing import tiny_labelled_set

    LaplaceMLP(budget="test", queries=4, hidden=8, depth=1).fit(
        tiny_labelled_set(size=16, n=41)).save(tmp_path / "ck")
    manifest = json.loads((tmp_path / "ck" / MANIFEST).read_text())
    manifest["options"].update(options)
    (tmp_path / "ck" / MANIFEST).write_text(json.dumps(manifest))
    return tmp_path / "ck"


def test_a_manifest_past_an_options_bound_is_refused_by_the_bound(tmp_path: Path) -> None:
    import time

    from lsbench_plugins.laplace_mlp import LaplaceMLP

    directory = _forged(tmp_path, depth=5_000_000)
    start = time.monotonic()
    with pytest.raises(InputError, match=r"has invalid options: depth: Input should be less "
                                         r"than or equal to 64"):
        LaplaceMLP.load(directory)
    assert time.monotonic() - start < 5


def test_a_deep_network_an_unbounded_option_describes_is_stopped_while_it_is_built(
        tmp_path: Path) -> None:
    """A plugin whose options set no bound: the shape check stops the build on the meta
    device once it registers more than its weights could fit, in well under a second
    per thousand stored tensors (five million layers took 130 s and 4 GB before)."""
    import time

    from lsbench_plugins.laplace_mlp import LaplaceMLP, LaplaceMLPOptions
    from pydantic import Field

    class Unbounded(LaplaceMLPOptions):
        depth: int = Field(default=3, gt=0)

    class Deep(LaplaceMLP):
        Options = Unbounded

    directory = _forged(tmp_path, depth=5_000_000)
    start = time.monotonic()
    with pytest.raises(InputError, match=r"does not fit laplace-mlp's network with its "
                                         r"recorded options: they describe a network of more "
                                         r"than \d+ parameters.*depth=5000000"):
        Deep.load(directory)
    assert time.monotonic() - start < 5
    # Within the limit, a network that fits its weights still loads.
    (tmp_path / "ok").mkdir()
    assert Deep.load(_forged(tmp_path / "ok")).options.depth == 1
