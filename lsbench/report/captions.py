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
  when the task declares them and no row has one;
- :func:`delta_findings`: for the suite's notes, which error measure predicts the closed
  loop's per-plant offset, δ = |e1| + |e2| or |e1 − e2| (split ``delta``: Spearman rank
  correlations with their intervals, the fitted slopes, how loose μ_c is).

:func:`task_notes` reads every registered task's notes from a registry, for the faces.
"""

from __future__ import annotations

import string
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING

import numpy as np

from lsbench.components import MetricSpec
from lsbench.report.format import display_name
from lsbench.report.leaderboard import BoardRow, row_title
from lsbench.report.plots import mu_c_curve
from lsbench.storage.records import MetricRecord, Record

if TYPE_CHECKING:
    from lsbench.plugins import Registry

__all__ = [
    "VIOLATIONS",
    "Notes",
    "delta_findings",
    "filled_notes",
    "mu_c_findings",
    "plants_caption",
    "speedup_findings",
    "table_captions",
    "task_notes",
    "violation_captions",
]

# Task name -> its notes (``Task.notes``): sentences with {column:format} placeholders.
Notes = Mapping[str, Sequence[str]]

# The per-case violation metrics the closed loop reports, and how a caption names them.
VIOLATIONS: dict[str, str] = {
    "theorem_violation": "Covered cases where Theorem 2's promise failed (u < 0, or r(η) "
                         "above β_c + μ_c; thm-spas)",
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


# The closed loop's split "delta", and the two error measures it correlates the offset with.
DELTA_SPLIT = "delta"
_MEASURES = (("delta", "δ = |e1| + |e2|"), ("ediff", "|e1 − e2|"))


def _rho(row: BoardRow, measure: str) -> tuple[float, float, float] | None:
    key = f"{DELTA_SPLIT}/spearman_{measure}"
    found = [row.metrics.get(k) for k in (key, f"{key}_lo", f"{key}_hi")]
    if any(v is None for v in found):
        return None
    rho, lo, hi = (float(v) for v in found if v is not None)
    return rho, lo, hi


def _verdict(rhos: dict[str, tuple[float, float, float]]) -> str:
    """Which measure predicts the offset: the one whose interval lies wholly above the
    other's; "not separated" when the intervals overlap (the larger ρ is named)."""
    (a, (ra, la, ha)), (b, (rb, lb, hb)) = rhos.items()
    names = dict(_MEASURES)
    if la > hb:
        return f"{names[a]} predicts the offset better (the intervals do not overlap)"
    if lb > ha:
        return f"{names[b]} predicts the offset better (the intervals do not overlap)"
    larger = names[a] if ra >= rb else names[b]
    return f"the two are not separated (the intervals overlap; ρ is larger for {larger})"


def mu_c_findings(records: Sequence[Record], at: float = 1e-3) -> list[str]:
    """How loose Theorem ``thm-spas``'s gain is on the default plant: μ_c(δ) over the
    worst closed-loop offset r(η∞) over the ℓ1 sphere of radius δ, at δ = ``at`` (read on
    the ``mu_c_curve`` series, log-interpolated; none when it does not span ``at``)."""
    curve = mu_c_curve([r for r in records if isinstance(r, MetricRecord)])
    if curve is None or "offset" not in curve:
        return []
    delta = np.asarray(curve["delta"], dtype=float)
    mu_c, offset = (np.asarray(curve[k], dtype=float) for k in ("mu_c", "offset"))
    keep = (delta > 0) & (mu_c > 0) & (offset > 0)
    if keep.sum() < 2 or not delta[keep].min() <= at <= delta[keep].max():
        return []
    x = np.log(delta[keep])
    mu, r = (float(np.exp(np.interp(np.log(at), x, np.log(v[keep])))) for v in (mu_c, offset))
    return [f"How loose the theorem is: on the default plant at δ = {at:g}, μ_c(δ) = "
            f"{mu:.3g} against a worst closed-loop offset r(η∞) = {r:.3g} over |e1| + |e2| = "
            f"δ, {mu / r:.0f}× the offset the error actually causes"]


_SPEEDUPS = (("speedup_batch1", "at batch 1"), ("speedup_large", "at the large batch"))


def speedup_findings(rows: Sequence[BoardRow]) -> list[str]:
    """One sentence per speed-up column of the cost task: which learned rows beat the
    exact solver on the machine that made the board, said plainly (the reason to learn
    G_LS at all is to be faster than solving for it)."""
    learned = [r for r in rows if r.task == "cost" and r.kind == "learned"]
    out = []
    for column, where in _SPEEDUPS:
        measured = [(r.metrics[column], display_name(row_title(r), r.reference))
                    for r in learned if column in r.metrics]
        if not measured:
            continue
        faster = [name for value, name in measured if value > 1.0]
        best, name = max(measured)
        verdict = (f"{len(faster)} of {len(measured)} learned rows are faster than the exact "
                   f"solver ({', '.join(faster)})" if faster else
                   f"every learned row ({len(measured)}) is slower than the exact solver")
        out.append(f"Speed-up {where}, on the machine above: {verdict}; the best is "
                   f"{best:.3g}× ({name}).")
    return out


def delta_findings(rows: Sequence[BoardRow]) -> list[str]:
    """One sentence per closed-loop approximator row that reports both Spearman
    correlations of split ``delta``: ρ of the per-plant offset with δ and with |e1 − e2|
    and their 95 % intervals (bootstrap over plants), which one predicts the offset, the
    slopes through 0, and μ_c's looseness (``mu_c_looseness``) where measured."""
    out = []
    for row in rows:
        if row.task != "closed-loop" or row.reference:
            continue
        rhos = {m: r for m, _ in _MEASURES if (r := _rho(row, m)) is not None}
        if len(rhos) != len(_MEASURES):
            continue
        said = "; ".join(f"with {label}: ρ = {rhos[m][0]:.2f} [{rhos[m][1]:.2f}, "
                         f"{rhos[m][2]:.2f}]" for m, label in _MEASURES)
        text = (f"Closed loop, {display_name(row_title(row), row.reference)}: Spearman "
                f"correlation of the per-plant offset {said}: {_verdict(rhos)}.")
        slopes = [(label, row.metrics.get(f"{DELTA_SPLIT}/slope_{m}")) for m, label in _MEASURES]
        if all(v is not None for _, v in slopes):
            text += " Slopes through 0: " + ", ".join(
                f"{v:.3g} on {label}" for label, v in slopes) + "."
        loose = row.metrics.get(f"{DELTA_SPLIT}/mu_c_looseness")
        if loose is not None:
            text += (f" The theorem's μ_c(δ_i) is a median {loose:.3g}× the measured "
                     "offset.")
        out.append(text)
    return out
