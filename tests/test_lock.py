"""The committed lock (requirements/lock.txt) and the checks `make lock` runs on it."""

from __future__ import annotations

import importlib.util
import sys
import tomllib
from pathlib import Path
from types import ModuleType

import pytest

ROOT = Path(__file__).resolve().parent.parent
LOCK = ROOT / "requirements" / "lock.txt"
HASH = "--hash=sha256:" + "0" * 64


def _checker() -> ModuleType:
    spec = importlib.util.spec_from_file_location("check_lock", ROOT / "scripts/check_lock.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses resolve the module's annotations by name
    spec.loader.exec_module(module)
    return module


check_lock = _checker()
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())


def test_the_committed_lock_passes_its_checks() -> None:
    pins = check_lock.read_lock(LOCK.read_text())
    wheels = Path("/opt/wheels")
    assert check_lock.problems(pins, PYPROJECT, wheels if wheels.is_dir() else None) == []
    assert pins["torch"].version.endswith("+cpu")
    assert not [name for name in pins if name.startswith("nvidia-")]


def test_the_lock_pins_the_dev_tools() -> None:
    """The dev extra pins each tool exactly, and the lock holds the same versions."""
    pins = check_lock.read_lock(LOCK.read_text())
    _, dev = check_lock.requirements(PYPROJECT)
    assert dev and all(v is not None for v in dev.values()), dev
    assert {name: pins[name].version for name in dev} == dev


def _lock(*lines: str) -> str:
    return "\n".join(f"{line} \\\n    {HASH}" for line in lines) + "\n"


def _pyproject(*dependencies: str, dev: tuple[str, ...] = ()) -> dict:
    return {"project": {"name": "lsbench", "dependencies": list(dependencies),
                        "optional-dependencies": {"dev": list(dev),
                                                  "all": ["lsbench[dev]"]}}}


def test_a_cuda_resolution_is_refused() -> None:
    """What a plain resolution of torch from the index gives: the CUDA build and nvidia-*."""
    pins = check_lock.read_lock(_lock("torch==2.13.0", "nvidia-cublas==13.1.0.3",
                                      "triton==3.6.0"))
    found = check_lock.problems(pins, _pyproject("torch>=2.13"), None)
    assert any(p.startswith("torch==2.13.0: not a +cpu build") for p in found), found
    assert any(p.startswith("nvidia-cublas==13.1.0.3: a CUDA package") for p in found), found
    assert any(p.startswith("triton==3.6.0: a CUDA package") for p in found), found


def test_torch_must_carry_the_local_cpu_wheels_hash(tmp_path: Path) -> None:
    wheel = tmp_path / "torch-2.13.0+cpu-cp311-cp311-manylinux_2_28_x86_64.whl"
    wheel.write_bytes(b"not the index's torch")
    pins = check_lock.read_lock(_lock("torch==2.13.0+cpu"))
    found = check_lock.problems(pins, _pyproject("torch>=2.13"), tmp_path)
    assert len(found) == 1 and "are not those of" in found[0], found
    import hashlib

    digest = hashlib.sha256(wheel.read_bytes()).hexdigest()
    pins["torch"].hashes = [digest]
    assert check_lock.problems(pins, _pyproject("torch>=2.13"), tmp_path) == []


@pytest.mark.parametrize(("lock", "dev", "expected"), [
    ("numpy==2.4.6\n", (), "numpy==2.4.6: no --hash"),
    (_lock("numpy==2.4.6"), ("mypy==2.5.0",), "mypy: required by pyproject.toml, missing"),
    (_lock("numpy==2.4.6", "mypy==2.4.1"), ("mypy==2.5.0",),
     "mypy: the dev extra pins 2.5.0, the lock has 2.4.1"),
    (_lock("numpy==2.4.6", "mypy==2.5.0"), ("mypy>=2.5",),
     "mypy: a dev tool, not pinned exactly"),
])
def test_lock_problems(lock: str, dev: tuple[str, ...], expected: str) -> None:
    found = check_lock.problems(check_lock.read_lock(lock), _pyproject("numpy>=1.26", dev=dev),
                                None)
    assert any(p.startswith(expected) for p in found), found


def test_dev_tools_are_printed_unpinned(capsys: pytest.CaptureFixture[str]) -> None:
    """`make test-latest` installs these names at their newest versions."""
    assert check_lock.main(["--dev-tools"]) == 0
    names = capsys.readouterr().out.split()
    assert "mypy" in names and "ruff" in names and not [n for n in names if "=" in n]
