"""The lines under a task's table: its notes, its sample size and the cases it lists.

Every board format (Markdown README, terminal, web page) prints them after the table:

- :func:`filled_notes`: a task's ``notes`` (``Task.notes``, sentences with
  ``{column:format}`` placeholders), filled from the reference row's metrics, else from
  the first row that has every column a sentence names; a sentence no row can fill is
  left out (the metric it quotes was not measured here);
- :func:`plants_caption`: for a task whose rows report ``plants`` and
  ``cases_per_plant`` (the closed loop: the plant is its unit of evidence), how many
  plants and cases per plant the table rests on;
- :func:`violation_captions`: the cases each row reports as ``theorem_violation`` or
  ``invariance_violation`` (one metric per case, the split naming the case), "none"
  when the task declares them and no row has one.

:func:`task_notes` reads every registered task's notes from a registry, for the faces.
"""

from __future__ import annotations

import string
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING

from lsbench.components import MetricSpec
from lsbench.report.format import display_name, row_title
from lsbench.report.leaderboard import BoardRow

if TYPE_CHECKING:
    from lsbench.plugins import Registry

__all__ = [
    "VIOLATIONS",
    "Notes",
    "filled_notes",
    "plants_caption",
    "table_captions",
    "task_notes",
    "violation_captions",
]

# Task name -> its notes (``Task.notes``): sentences with {column:format} placeholders.
Notes = Mapping[str, Sequence[str]]

# The per-case violation metrics the closed loop reports, and how a caption names them.
VIOLATIONS: dict[str, str] = {
    "theorem_violation": "Covered cases where Theorem 1's bound failed (u < 0 or r(η) "
                         "above β_c + μ_c)",
    "invariance_violation": "Covered cases that left Ω_c (η(t) outside the level set of "
                            "V1(η0))",
}
# A caption lists this many case names per row, then says how many more.
_NAMES_SHOWN = 12


def task_notes(registry: Registry) -> dict[str, tuple[str, ...]]:
    """Each registered task's ``notes`` (an optional class attribute), by task name."""
    return {name: tuple(str(n) for n in getattr(registry.task(name), "notes", ()))
            for name in registry.component_names("task")}


def _fields(sentence: str) -> list[str] | None:
    """The field names of ``sentence``'s placeholders; ``None`` when it does not parse."""
    try:
        return [f for _, f, _, _ in string.Formatter().parse(sentence) if f is not None]
    except ValueError:
        return None


def _fill(sentence: str, rows: Sequence[BoardRow]) -> str | None:
    fields = _fields(sentence)
    if fields is None or any(not f for f in fields):
        return None  # a positional placeholder names no column
    for row in sorted(rows, key=lambda r: not r.reference):
        if all(f in row.metrics for f in fields):
            try:
                return sentence.format_map(row.metrics)
            except (ValueError, KeyError, IndexError, AttributeError, TypeError):
                return None
    return None


def filled_notes(notes: Sequence[str], rows: Sequence[BoardRow]) -> list[str]:
    """``notes`` filled from ``rows`` (the reference's first); unfillable ones left out."""
    filled = (_fill(sentence, rows) for sentence in notes)
    return [text for text in filled if text]


def _count(values: Sequence[float]) -> str:
    lo, hi = min(values), max(values)
    return f"{lo:,.0f}" if lo == hi else f"{lo:,.0f}–{hi:,.0f}"


def plants_caption(rows: Sequence[BoardRow]) -> str | None:
    """``N = 21 plants, up to 5 cases per plant.`` from the rows' ``plants`` and
    ``cases_per_plant``; ``None`` when no row reports its plants."""
    plants = [r.metrics["plants"] for r in rows if "plants" in r.metrics]
    if not plants:
        return None
    text = f"N = {_count(plants)} plant" + ("" if plants == [1.0] * len(plants) else "s")
    per = [r.metrics["cases_per_plant"] for r in rows if "cases_per_plant" in r.metrics]
    if per:
        most = max(per)
        text += (f", up to {most:,.0f} cases per plant" if float(most).is_integer()
                 else f", {most:.3g} cases per plant on average")
    return text + "."


def _violations(row: BoardRow, name: str) -> list[str]:
    suffix = f"/{name}"
    return sorted(c[: -len(suffix)] for c in row.metrics if c.endswith(suffix))


def violation_captions(rows: Sequence[BoardRow], declared: Sequence[MetricSpec]) -> list[str]:
    """One line per violation metric the task declares or a row reports: the case names
    per row, or "none"."""
    names = {s.name for s in declared}
    lines = []
    for name, what in VIOLATIONS.items():
        found = [(r, _violations(r, name)) for r in rows]
        found = [(r, cases) for r, cases in found if cases]
        if not found and name not in names:
            continue
        parts = []
        for row, cases in found:
            shown = ", ".join(cases[:_NAMES_SHOWN])
            more = len(cases) - _NAMES_SHOWN
            shown += f" and {more} more" if more > 0 else ""
            parts.append(f"{display_name(row_title(row), row.reference)}: {shown}")
        lines.append(f"{what} ({name}): {'; '.join(parts) if parts else 'none'}.")
    return lines


def table_captions(rows: Sequence[BoardRow], declared: Sequence[MetricSpec],
                   notes: Sequence[str] = ()) -> list[str]:
    """Every line under one task's table, in order: sample size, violations, notes."""
    plants = plants_caption(rows)
    return ([plants] if plants else []) + violation_captions(rows, declared) \
        + filled_notes(notes, rows)
