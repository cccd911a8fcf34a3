"""Text that is safe to print on a terminal: control characters shown, never obeyed.

Names, reasons and paths that reach the terminal may come from an imported results
file or a store written by someone else; an escape sequence in them must not move
the cursor, retitle the window or hide text. :func:`escape_controls` writes every C0
and C1 control (except the newline and tab it is told to keep), DEL and the Unicode
bidirectional overrides as visible ``\\xNN`` / ``\\uNNNN`` escapes.
"""

from __future__ import annotations

import re
from collections.abc import Iterable
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from lsbench.storage.records import FailureRecord, MetricRecord

__all__ = ["escape_controls", "safe_records"]

_CONTROLS = re.compile("[\x00-\x08\x0b-\x1f\x7f-\x9f\u202a-\u202e\u2066-\u2069]")
_CONTROLS_ONE_LINE = re.compile("[\x00-\x1f\x7f-\x9f\u202a-\u202e\u2066-\u2069]")


def _visible(match: re.Match[str]) -> str:
    code = ord(match.group())
    return f"\\x{code:02x}" if code < 0x100 else f"\\u{code:04x}"


def escape_controls(text: str, *, one_line: bool = False) -> str:
    """``text`` with control characters escaped; ``one_line`` escapes ``\\n`` and ``\\t`` too."""
    return (_CONTROLS_ONE_LINE if one_line else _CONTROLS).sub(_visible, text)


def safe_records(records: Iterable[MetricRecord | FailureRecord]) -> list[
        MetricRecord | FailureRecord]:
    """``records`` with every name and reason shown to a terminal escaped."""
    from lsbench.storage.records import FailureRecord

    out: list[MetricRecord | FailureRecord] = []
    for record in records:
        cell = record.cell
        cell = cell.model_copy(update={name: escape_controls(getattr(cell, name), one_line=True)
                                       for name in ("suite", "task", "approximator",
                                                    "approximator_version")})
        update: dict[str, object] = {"cell": cell}
        if isinstance(record, FailureRecord):
            update["reason"] = escape_controls(record.reason)
            update["error_type"] = escape_controls(record.error_type, one_line=True)
        else:
            metric = record.metric
            update["metric"] = metric.model_copy(update={
                "name": escape_controls(metric.name, one_line=True),
                "unit": escape_controls(metric.unit, one_line=True),
                "split": None if metric.split is None else escape_controls(metric.split,
                                                                          one_line=True)})
        out.append(record.model_copy(update=update))
    return out
