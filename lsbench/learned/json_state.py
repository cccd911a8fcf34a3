"""Save and load for approximators whose fitted state is a small JSON-able dict.

:class:`JsonStateMixin` gives an :class:`~lsbench.approximator.Approximator` subclass
``save`` and ``load`` through one JSON file, ``directory / state_file``, holding

    {"format": 1, "name": ..., "version": ..., "options": {...}, **state}

where ``state`` is what the subclass's :meth:`~JsonStateMixin.json_state` returns (lists,
floats, strings: ``json`` writes floats exactly, so a loaded model predicts bit for bit
what the saved one did). Loading parses JSON only, so it executes no code from the file.

This module imports no torch: a numeric or numpy-only plugin uses it as it is.
"""

from __future__ import annotations

import json
from abc import ABC, abstractmethod
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar, NoReturn, Self

from pydantic import ValidationError

from lsbench.approximator import NotFittedError
from lsbench.atomic import write_atomic
from lsbench.errors import InputError, validation_problem

if TYPE_CHECKING:
    from lsbench.approximator import ApproximatorOptions

__all__ = ["JSON_STATE_FORMAT", "DictStateMixin", "JsonStateMixin"]

# The layout of the file; a file without "format" (written before it was recorded) is 1.
JSON_STATE_FORMAT = 1
_ENVELOPE = ("format", "name", "version", "options")


class JsonStateMixin(ABC):
    """``save``/``load`` through ``directory / state_file`` (see the module docstring).

    Put it before :class:`~lsbench.approximator.Approximator` in the bases
    (``class Mine(JsonStateMixin, Approximator)``) and provide:

    - ``state_file``: the file's name inside the checkpoint directory;
    - :meth:`json_state`: the fitted state as a JSON-able dict (called only when
      ``is_fitted``), without the keys ``format``, ``name``, ``version`` and ``options``;
    - :meth:`restore_json_state`: set the fitted state from that dict as read back.

    ``load`` raises :class:`~lsbench.errors.InputError` (argument ``checkpoint``, naming
    the file) for a missing or damaged file, another approximator's or another
    version's checkpoint, a newer format, invalid options, or a state that
    :meth:`restore_json_state` cannot read (a ``KeyError``, ``TypeError`` or
    ``ValueError`` from it).
    """

    state_file: ClassVar[str]

    if TYPE_CHECKING:
        name: ClassVar[str]
        version: ClassVar[str]
        Options: ClassVar[type[ApproximatorOptions]]
        options: ApproximatorOptions

        def __init__(self, options: ApproximatorOptions | None = None,
                     **kwargs: Any) -> None: ...

        @property
        def is_fitted(self) -> bool: ...

    @abstractmethod
    def json_state(self) -> dict[str, Any]:
        """The fitted state, JSON-able; ``save`` calls it only on a fitted model."""

    @abstractmethod
    def restore_json_state(self, state: Mapping[str, Any]) -> None:
        """Set the fitted state from ``state``, the dict :meth:`json_state` gave, read back."""

    def save(self, directory: str | Path) -> Path:
        """Write ``directory / state_file`` atomically (the directory is created); returns
        the directory."""
        if not self.is_fitted:
            raise NotFittedError(f"{self.name} is not fitted: nothing to save")
        state = self.json_state()
        clash = sorted(set(state) & set(_ENVELOPE))
        if clash:
            raise ValueError(f"{type(self).__name__}.json_state() returned reserved keys "
                             f"{clash}")
        record = {"format": JSON_STATE_FORMAT, "name": self.name, "version": self.version,
                  "options": self.options.model_dump(mode="json"), **state}
        target = Path(directory)
        write_atomic(target / self.state_file, json.dumps(record) + "\n")
        return target

    @classmethod
    def load(cls, directory: str | Path) -> Self:
        """Rebuild the model :meth:`save` wrote to ``directory``; reads JSON only."""
        path = Path(directory) / cls.state_file
        record = _read_record(path, cls.name, directory)
        _check_envelope(record, path, cls.name, cls.version, directory)
        try:
            options = cls.Options.model_validate(record["options"])
        except ValidationError as exc:
            problem = validation_problem(exc, fallback="options")
            raise InputError(f"{path} has invalid options: {problem.describe()}",
                             argument="checkpoint", value=str(directory),
                             where=problem.where) from None
        model = cls(options)
        state = {key: value for key, value in record.items() if key not in _ENVELOPE}
        try:
            model.restore_json_state(state)
        except KeyError as exc:
            _unreadable(path, cls.name, directory, f"it lacks the key {exc}")
        except (TypeError, ValueError) as exc:
            _unreadable(path, cls.name, directory, str(exc))
        return model



class DictStateMixin(JsonStateMixin):
    """A :class:`JsonStateMixin` whose fitted state is one dict, ``self.state`` (``None``
    until ``fit`` sets it): the common case, written once.

    Provide ``state_file`` and ``state_keys`` (what a checkpoint must hold, besides the
    optional ``train_spec_hash``); ``fit`` sets ``self.state`` to a JSON-able dict with
    those keys (and ``train_hash``/``train_spec_hash`` from
    :attr:`~lsbench.approximator.LabelledSet.content_hash` and
    :func:`~lsbench.approximator.data_identity`, which ``--reuse-checkpoints`` compares).
    """

    state_keys: ClassVar[tuple[str, ...]]

    def __init__(self, options: ApproximatorOptions | None = None, **kwargs: Any) -> None:
        super().__init__(options, **kwargs)
        self.state: dict[str, Any] | None = None

    @property
    def is_fitted(self) -> bool:
        return self.state is not None

    @property
    def train_hash(self) -> str | None:
        """Content hash of the training set (information: it moves with the machine)."""
        value = None if self.state is None else self.state.get("train_hash")
        return None if value is None else str(value)

    @property
    def train_spec_hash(self) -> str | None:
        """Identity of the training set (what ``--reuse-checkpoints`` checks); ``None``
        for a checkpoint saved before spec identity, which that refuses."""
        value = None if self.state is None else self.state.get("train_spec_hash")
        return None if value is None else str(value)

    def json_state(self) -> dict[str, Any]:
        assert self.state is not None  # save() asks only a fitted model
        return self.state

    def restore_json_state(self, state: Mapping[str, Any]) -> None:
        restored = {key: state[key] for key in self.state_keys}
        restored["train_spec_hash"] = state.get("train_spec_hash")
        self.state = restored

def _unreadable(path: Path, name: str, directory: str | Path, why: str) -> NoReturn:
    raise InputError(f"{path} is not a readable {name} checkpoint: {why}",
                     argument="checkpoint", value=str(directory))


def _read_record(path: Path, name: str, directory: str | Path) -> dict[str, Any]:
    """The file's JSON object; a missing, unreadable or non-object file is an error."""
    if not path.is_file():
        _unreadable(path, name, directory, "no such file")
    try:
        record = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        _unreadable(path, name, directory, str(exc))
    if not isinstance(record, dict):
        _unreadable(path, name, directory, f"a JSON {type(record).__name__}, not an object")
    return record


def _check_envelope(record: dict[str, Any], path: Path, name: str, version: str,
                    directory: str | Path) -> None:
    """The record's format, name, version and options belong to this approximator."""
    missing = [key for key in ("name", "version", "options") if key not in record]
    if missing:
        _unreadable(path, name, directory, f"it lacks {', '.join(missing)}")
    fmt = record.get("format", 1)
    if not isinstance(fmt, int) or isinstance(fmt, bool) or not 1 <= fmt <= JSON_STATE_FORMAT:
        _unreadable(path, name, directory,
                    f"state format {fmt!r}; this lsbench reads formats 1 to "
                    f"{JSON_STATE_FORMAT}")
    if record["name"] != name:
        _unreadable(path, name, directory, f"it holds a {record['name']!r} approximator")
    if str(record["version"]) != version:
        _unreadable(path, name, directory,
                    f"it holds version {record['version']!r} of {name}, this is version "
                    f"{version!r}: fit it again")
    if not isinstance(record["options"], dict):
        _unreadable(path, name, directory, "its options are not a JSON object")
