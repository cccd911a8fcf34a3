"""Checkpoints of learned approximators: weights, options and training-data identity.

A checkpoint is a directory with two files:

- ``weights.pt``: a plain ``dict[str, torch.Tensor]`` written by ``torch.save`` and
  read back with ``torch.load(weights_only=True)``, which unpickles tensors and
  containers only and never runs code from the file;
- ``checkpoint.json``: the approximator's name and version, its options (JSON), the
  identity of the training set (``train_spec_hash``: of its specification, what
  ``--reuse-checkpoints`` compares) and its content hash (``train_hash``, information
  only: labels differ in their last bits between machines), the sha256 of
  ``weights.pt`` and free metadata (training history, lsbench and torch versions).

Format 1 checkpoints have no ``train_spec_hash``; they load (with it ``None``), and
``lsbench run --reuse-checkpoints`` refuses them as predating spec identity.

Loading verifies the weights' digest and the approximator's name, so a truncated or
swapped file is an error that names the directory rather than a silent wrong model.
Saving is atomic: both files are written to a temporary sibling directory, which then
replaces ``directory`` by a rename, so a process killed mid-save leaves the previous
checkpoint or none, never half of one.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from pydantic import BaseModel

from lsbench.errors import InputError

__all__ = ["MANIFEST", "WEIGHTS", "Checkpoint", "load_checkpoint", "save_checkpoint"]

WEIGHTS = "weights.pt"
MANIFEST = "checkpoint.json"
# 2 added train_spec_hash.
FORMAT_VERSION = 2


@dataclass(frozen=True)
class Checkpoint:
    """What :func:`load_checkpoint` returns; ``options`` is the JSON dict of the options;
    ``train_spec_hash`` is ``None`` for a checkpoint of format 1."""

    name: str
    version: str
    options: dict[str, Any]
    tensors: dict[str, torch.Tensor]
    train_hash: str
    metadata: dict[str, Any] = field(default_factory=dict)
    train_spec_hash: str | None = None


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def save_checkpoint(directory: str | os.PathLike[str], *, name: str, version: str,
                    options: BaseModel, tensors: dict[str, torch.Tensor], train_hash: str,
                    train_spec_hash: str, metadata: dict[str, Any] | None = None) -> Path:
    """Write a checkpoint to ``directory`` (created if needed); returns the directory.

    ``train_spec_hash`` is the training set's identity
    (:func:`lsbench.approximator.data_identity`), ``train_hash`` its content hash.
    """
    target = Path(directory)
    target.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(dir=target.parent, prefix=f".{target.name}.tmp-"))
    try:
        _write(staging, name=name, version=version, options=options, tensors=tensors,
               train_hash=train_hash, train_spec_hash=train_spec_hash, metadata=metadata)
        _replace_dir(staging, target)
    finally:
        if staging.exists():
            shutil.rmtree(staging, ignore_errors=True)
    return target


def _replace_dir(staging: Path, target: Path) -> None:
    """Put ``staging`` at ``target``; an old ``target`` is moved aside first, since a
    directory cannot be renamed over a non-empty one."""
    if not target.exists():
        os.replace(staging, target)
        return
    old = Path(tempfile.mkdtemp(dir=target.parent, prefix=f".{target.name}.old-"))
    os.replace(target, old / "checkpoint")
    try:
        os.replace(staging, target)
    except OSError:
        os.replace(old / "checkpoint", target)
        raise
    finally:
        shutil.rmtree(old, ignore_errors=True)


def _write(target: Path, *, name: str, version: str, options: BaseModel,
           tensors: dict[str, torch.Tensor], train_hash: str, train_spec_hash: str,
           metadata: dict[str, Any] | None) -> None:
    plain = {key: value.detach().cpu().contiguous().clone() for key, value in tensors.items()}
    torch.save(plain, target / WEIGHTS)
    from lsbench._version import __version__

    manifest = {
        "format": FORMAT_VERSION,
        "name": name,
        "version": version,
        "options": options.model_dump(mode="json"),
        "train_hash": train_hash,
        "train_spec_hash": train_spec_hash,
        "weights_sha256": _sha256(target / WEIGHTS),
        "lsbench_version": __version__,
        "torch_version": torch.__version__,
        "metadata": metadata or {},
    }
    (target / MANIFEST).write_text(json.dumps(manifest, indent=2, sort_keys=True) + "\n")
    # mkdtemp makes the folder private; a checkpoint is as readable as any saved file.
    os.chmod(target, 0o755)


def _spec_hash(manifest: dict[str, Any], source: Path) -> str | None:
    """The manifest's ``train_spec_hash``: a non-empty string, or absent (format 1)."""
    value = manifest.get("train_spec_hash")
    if value is None:
        return None
    if not isinstance(value, str) or not value:
        raise InputError(f"{source / MANIFEST} has a train_spec_hash that is not a "
                         f"non-empty string: {value!r}", argument="directory",
                         value=str(source))
    return value


def _load_failure(exc: BaseException) -> str:
    """torch's reason in one line, without its advice to retry with ``weights_only=False``
    or to allowlist the file's globals: either would run the file's code."""
    text = str(exc)
    refused = re.search(r"WeightsUnpickler error: ([^.\n]*)", text)
    if refused:
        return (f"it holds more than plain tensors ({refused.group(1).strip()[:200]}); "
                "lsbench never unpickles anything else")
    first = " ".join(text.split("\n", 1)[0].split())
    if "weights_only" in first or "safe_globals" in first:
        return type(exc).__name__
    return first[:300] or type(exc).__name__


def load_checkpoint(directory: str | os.PathLike[str], *, name: str | None = None) -> Checkpoint:
    """Read a checkpoint written by :func:`save_checkpoint`, executing no code from it.

    Raises :class:`InputError` (argument ``directory``) when a file is missing or
    unreadable, when the weights do not match their recorded digest, or when the
    checkpoint belongs to another approximator than ``name``.
    """
    source = Path(directory)
    manifest_path, weights_path = source / MANIFEST, source / WEIGHTS
    for path in (manifest_path, weights_path):
        if not path.is_file():
            raise InputError(f"checkpoint {source} has no {path.name}", argument="directory",
                             value=str(source))
    try:
        manifest = json.loads(manifest_path.read_text())
        keys = ("name", "version", "options", "train_hash", "weights_sha256")
        missing = [key for key in keys if key not in manifest]
    except (OSError, ValueError) as exc:
        raise InputError(f"{manifest_path} is not valid JSON: {exc}", argument="directory",
                         value=str(source)) from None
    if missing:
        raise InputError(f"{manifest_path} lacks {', '.join(missing)}", argument="directory",
                         value=str(source))
    if name is not None and manifest["name"] != name:
        raise InputError(
            f"checkpoint {source} holds a {manifest['name']!r} approximator, not {name!r}",
            argument="directory", value=str(source))
    if _sha256(weights_path) != manifest["weights_sha256"]:
        raise InputError(f"{weights_path} does not match the digest in {MANIFEST}: corrupt",
                         argument="directory", value=str(source))
    try:
        tensors = torch.load(weights_path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises several unrelated types on bad files
        raise InputError(f"{weights_path} is not a readable weights file: "
                         f"{_load_failure(exc)}", argument="directory",
                         value=str(source)) from None
    if not (isinstance(tensors, dict)
            and all(isinstance(k, str) and isinstance(v, torch.Tensor)
                    for k, v in tensors.items())):
        raise InputError(f"{weights_path} is not a dict of named tensors",
                         argument="directory", value=str(source))
    return Checkpoint(name=manifest["name"], version=str(manifest["version"]),
                      options=dict(manifest["options"]), tensors=tensors,
                      train_hash=str(manifest["train_hash"]),
                      metadata=dict(manifest.get("metadata", {})),
                      train_spec_hash=_spec_hash(manifest, source))
