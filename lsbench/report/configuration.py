"""The configuration a row ran with: its options in force, and what differs from defaults.

A record keeps an approximator's validated options (:attr:`Provenance.options`), where a
learned approximator's ``epochs``, ``batch_size``, ``patience``, ``grid_stride`` and
``lbfgs_steps`` are ``None`` unless set: its training budget (``budget``, a preset of
:class:`~lsbench.learned.budgets.TrainBudget` per approximator) fills them when it fits.
:func:`in_force` applies the budget as the approximator does (its own ``budget()``), so
that every output shows what ran: ``epochs=8`` when a suite overrode the preset, and
the preset's own epochs when it did not. A preset's numbers are code, and change: a
record of record schema 5 on keeps the options in force of its run
(:attr:`Provenance.options_in_force`), which :func:`configured` shows instead; for an
older record they are derived from the budgets installed now, and the tables of options
in force mark its row (:data:`DERIVED_MARK`, :data:`DERIVED_NOTE`).

:func:`option_info` reads, once per registry, each approximator's default options and
how to resolve them; :func:`configured` gives a board row its ``configuration`` (the
options in force) and ``changed`` (the options set away from the approximator's
defaults, the seed aside), which every board shows beside the row's label
(:func:`changed_note`), with the full list in its configurations table. A
configuration's ``train_size`` (:class:`~lsbench.suites.ApproximatorSpec`: it fits on
the first cases of the train split only) is part of both. Only the standard library
and the registry's classes: nothing here knows the board's row types.
"""

from __future__ import annotations

import functools
import json
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from lsbench.learned.in_force import has_budgets, options_in_force, resolved_budget

if TYPE_CHECKING:
    from lsbench.plugins import Registry

__all__ = ["DERIVED_MARK", "DERIVED_NOTE", "OptionInfo", "Options", "changed_note",
           "changed_options", "configured", "derived", "describe", "in_force", "info_of",
           "marked", "option_info", "record_configurations", "record_derived"]

Options = dict[str, Any]
_SEED_FREE = ("seed",)
# How many non-default options a row's label shows beside it; the rest are in the
# configurations table.
SHOWN_BESIDE_LABEL = 4
# What a table of options in force says of a row whose record does not keep them
# (:func:`derived`), beside the mark (DERIVED_MARK) it puts after that row's options.
DERIVED_MARK = " †"
DERIVED_NOTE = ("† Recorded before records kept the options in force: the training budget "
                "shown is the preset as installed now, which may not be the one that ran.")


@dataclass(frozen=True)
class OptionInfo:
    """One approximator's default options (as stored: unset budget fields ``None``, the
    seed aside) and how to resolve stored options to the options in force."""

    defaults: Options
    resolve: Callable[[Mapping[str, Any]], Options]
    # Whether it trains by a budget preset, whose numbers the installed code sets.
    budgets: bool = False


def _without_seed(options: Mapping[str, Any]) -> Options:
    return {k: v for k, v in options.items() if k not in _SEED_FREE}


def in_force(cls: Any, options: Mapping[str, Any]) -> Options:
    """The options of approximator class ``cls`` that ran, given its stored ``options``,
    derived from the code installed now: validated, and for an approximator with
    training budgets (``budgets`` and a ``budget()`` method, as
    :class:`~lsbench.learned.base.TorchApproximator`) the budget's epochs, batch size,
    patience, grid stride and L-BFGS steps filled in where the options leave them unset
    (:func:`lsbench.learned.in_force.resolved_budget`, as the runner resolves them). The
    seed aside; options that no longer validate are shown as stored. A record made since
    records keep them says what ran itself (:func:`configured`'s ``recorded``)."""
    try:
        validated = cls.Options(**dict(options))
    except Exception:  # a record of another version of the plugin: shown as it was stored
        return _without_seed(options)
    dumped: Options = validated.model_dump(mode="json")
    return options_in_force(dumped, resolved_budget(cls, dumped))


def info_of(cls: Any) -> OptionInfo:
    """:class:`OptionInfo` of approximator class ``cls``."""
    try:
        defaults = _without_seed(cls.Options().model_dump(mode="json"))
    except Exception:  # an Options model with required fields has no defaults
        defaults = {}
    return OptionInfo(defaults, functools.partial(in_force, cls), has_budgets(cls))


def option_info(registry: Registry) -> dict[str, OptionInfo]:
    """:class:`OptionInfo` of every approximator ``registry`` holds, by name."""
    return {name: info_of(registry.get(name)) for name in registry.names()}


def changed_options(options: Mapping[str, Any], defaults: Mapping[str, Any]) -> Options:
    """The ``options`` (stored, seed aside) whose value is not the default's, by name."""
    return {k: v for k, v in _without_seed(options).items()
            if k not in defaults or defaults[k] != v}


def _value(value: Any) -> str:
    return value if isinstance(value, str) else json.dumps(value, sort_keys=True)


def describe(options: Mapping[str, Any], limit: int | None = None) -> str:
    """``epochs=8, lr=0.001``: ``options`` in order, JSON-like values; the first
    ``limit`` of them and ``…`` when there are more."""
    items = [f"{k}={_value(v)}" for k, v in options.items()]
    if limit is not None and len(items) > limit:
        items = [*items[:limit], "…"]
    return ", ".join(items)


def changed_note(title: str, changed: Mapping[str, Any]) -> str:
    """What a board writes beside row name ``title``: ``non-default: epochs=8`` (the
    first :data:`SHOWN_BESIDE_LABEL` options set away from the defaults), leaving out
    those the name shows already (``chebyshev[degree=8]``); "" when there are none."""
    shown = {k: v for k, v in changed.items() if f"{k}={_value(v)}" not in title}
    return f"non-default: {describe(shown, limit=SHOWN_BESIDE_LABEL)}" if shown else ""


def record_configurations(records: Iterable[Any], info: Mapping[str, OptionInfo]
                          ) -> dict[str, tuple[Options, Options]]:
    """Per configuration label (:attr:`~lsbench.storage.records.CellInfo.row_name`) of
    ``records``: its options in force and those set away from the defaults
    (:func:`configured`), from the last record of it (store order: the latest run)."""
    out: dict[str, tuple[Options, Options]] = {}
    for record in records:
        out[record.cell.row_name] = configured(
            record.cell.approximator, record.provenance.options, info,
            record.provenance.key_inputs, record.provenance.options_in_force)
    return out


def record_derived(records: Iterable[Any], info: Mapping[str, OptionInfo]) -> set[str]:
    """The configuration labels of ``records`` whose options in force :func:`configured`
    derives from the budgets installed now (:func:`derived`), judged by the last record
    of each label, as :func:`record_configurations` reads them."""
    last = {record.cell.row_name: record for record in records}
    return {label for label, record in last.items()
            if derived(record.cell.approximator, record.provenance.options_in_force, info)}


def derived(approximator: str, recorded: Mapping[str, Any] | None,
            info: Mapping[str, OptionInfo]) -> bool:
    """Whether the options in force shown for a record of ``approximator`` are derived
    from the training budgets installed now rather than read from the record: it trains
    by a budget preset and the record predates record schema 5, which keeps them
    (:attr:`~lsbench.storage.records.Provenance.options_in_force`; ``recorded`` is
    that field, ``None`` when absent). A preset changed since then shows its new
    numbers for such a record, which may not be those it ran with."""
    known = info.get(approximator)
    return recorded is None and known is not None and known.budgets


def marked(title: str, changed: Mapping[str, Any]) -> str:
    """Row name ``title`` as the boards write it: with :func:`changed_note` beside it
    (``fno (non-default: epochs=8)``) when it set options away from the defaults."""
    note = changed_note(title, changed)
    return f"{title} ({note})" if note else title


def configured(approximator: str, options: Mapping[str, Any],
               info: Mapping[str, OptionInfo],
               key_inputs: Mapping[str, Any] | None = None,
               recorded: Mapping[str, Any] | None = None) -> tuple[Options, Options]:
    """The ``configuration`` (the options in force) and ``changed`` (the options set away
    from the approximator's defaults) of a row of ``approximator`` that stored
    ``options``; for an approximator ``info`` does not know, its stored options and
    nothing changed. ``recorded`` (the record's
    :attr:`~lsbench.storage.records.Provenance.options_in_force`) is what ran, and is the
    configuration when given: a record made before a preset's numbers changed shows its
    own; without it (older records) the configuration is derived from the budgets
    installed now (:func:`derived` says when that is so). ``key_inputs`` (the record's
    :attr:`~lsbench.storage.records.Provenance.key_inputs`) adds a configuration's
    ``train_size`` to both."""
    known = info.get(approximator)
    if recorded is not None:
        configuration = _without_seed(recorded)
        changed = changed_options(options, known.defaults) if known is not None else {}
    elif known is None:
        configuration, changed = _without_seed(options), {}
    else:
        configuration = known.resolve(options)
        changed = changed_options(options, known.defaults)
    size = (key_inputs or {}).get("train_size")
    if size is not None:
        configuration, changed = ({**configuration, "train_size": size},
                                  {**changed, "train_size": size})
    return configuration, changed
