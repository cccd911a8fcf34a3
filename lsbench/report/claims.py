"""The paper's claims, each checked against a suite's records: ``CLAIMS.md``.

:func:`claims` reads only the board rows and records of one suite (never a typed
number, except the paper's own, quoted with where the paper states them, by the labels
of lotka-sharpe-neural-operators.tex) and gives per claim
the paper's statement and number, lsbench's number with its 95 % interval, and a verdict
with why. :func:`claims_markdown` renders them; ``lsbench publish`` writes it beside each
suite's README (meaningful for the ``paper`` suite; harmless elsewhere).

Verdicts, decided by the rules below (:data:`RULES`, printed in the file):

- ``reproduced``: the claim's inequality holds on lsbench's measurement, judged on its
  interval where it has one (a share's lower end at or above the threshold, an error's
  lower end at or below the paper's, a rank correlation's lower end above 0);
- ``refuted``: the inequality fails on the whole interval (or on the value);
- ``inconclusive``: the interval straddles the threshold (more data would decide);
- ``not testable here``: no record holds the metric (then "no record of <metric>"), or
  the number is not independent evidence (the default plant was fitted to Figure 5).

A claim with several rows (two fno configurations, several splits) gets one line each.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Literal

from lsbench.render import md_escape, render_md
from lsbench.report.configuration import marked
from lsbench.report.format import display_name, format_value
from lsbench.report.leaderboard import BoardRow, row_title
from lsbench.report.tables import configuration_table
from lsbench.storage.records import MetricRecord, Record

__all__ = ["CONCENTRATED", "RULES", "Claim", "claims", "claims_markdown"]

Verdict = Literal["reproduced", "refuted", "inconclusive", "not testable here"]

# "Concentrated between ±0.001" read as: at least this share of the test cases has
# |e| <= 1e-3.
CONCENTRATED = 0.95
# The paper's numbers, as it states them (value, where).
FNO_TRAIN_MSE = (3.4e-5, "sec-sims, FNO training: \"a training mean squared error of "
                         "3.4 × 10^-5 after 100 epochs\"")
FNO_RESIDUALS = (1e-3, "sec-sims, fig:fno: \"the error of the FNO residuals remains "
                       "concentrated between ±0.001\"")
FIGURE5 = ("u* = 0.83, x1*(0) = 8.45, x2*(0) = 7.42",
           "fig:simple-sim (Figure 5) caption")
ADAPTIVE_TEST_ERROR = (2e-4, "sec-adaptive: \"achieving a test error of 2 × 10^-4\"")
HYPOTHESIS = (1.0, "thm-LS-Lip, eq-int>1: ∫ k_min e^{−∫μ_max} da > 1")
# How far a training MSE may lie from the paper's and still count as the same.
MSE_FACTOR = 2.0

RULES = (
    f"residuals: reproduced when the share of test cases with |e| ≤ 1e-3 has its 95 % "
    f"interval at or above {CONCENTRATED} (\"concentrated\"), refuted when wholly below",
    f"training MSE: reproduced within a factor {MSE_FACTOR:g} of the paper's",
    "adaptive test error: reproduced when the lower end of the MAE's interval is at or "
    "below 2e-4, refuted when it lies above",
    "Figure 5 positivity: reproduced when u stays > 0 along the stored trajectory",
    "Theorem 1's hypothesis: holds (reproduced) when H > 1 on the paper's ranges, refuted "
    "when H ≤ 1",
    "Theorem 1's constant: reproduced when the sharp constant is ≤ L1 (a valid bound)",
    "practical stability: reproduced when the exact controller's theorem_held is 1 and "
    "when the Spearman correlation of the per-plant offset with δ has its interval above "
    "0; refuted when theorem_held < 1 or the interval lies below 0",
    "invariance: on the covered cases, reproduced when every row's invariance_held is 1; "
    "as printed (every c ∈ (0, c*_δ)), refuted when some row's closed-loop equilibrium "
    "has V1(η∞) > 0, since no Ω_c below it is invariant",
)


@dataclass(frozen=True)
class Claim:
    """One checked claim: the paper's ``statement`` and ``paper`` number (``source``:
    where it says so), lsbench's ``measured`` number with its interval, the
    ``verdict`` and ``why``."""

    statement: str
    paper: str
    source: str
    measured: str
    verdict: Verdict
    why: str


@dataclass(frozen=True)
class _Found:
    row: BoardRow
    column: str
    value: float
    interval: tuple[float, float] | None


def _who(row: BoardRow) -> str:
    # As the boards name it: with the options it set away from the defaults beside it.
    return display_name(marked(row_title(row), row.changed), row.reference)


def _shown(found: _Found, style: str = "sci") -> str:
    text = format_value(found.value, style)
    if found.interval is not None:
        lo, hi = (format_value(v, style) for v in found.interval)
        text += f" [{lo}, {hi}]"
    return f"{text} ({_who(found.row)})"


def _find(rows: Sequence[BoardRow], task: str, column: str | Callable[[str], bool],
          approximator: str | None = None) -> list[_Found]:
    """Every (row, column) of ``task`` whose column is ``column`` (or matches it), the
    reference first, then by row name."""
    match = column if callable(column) else (lambda c: c == column)
    out = []
    for row in sorted(rows, key=lambda r: (not r.reference, row_title(r))):
        if row.task != task or (approximator is not None and row.approximator != approximator):
            continue
        out += [_Found(row, c, v, row.intervals.get(c))
                for c, v in sorted(row.metrics.items()) if match(c)]
    return out


def _missing(statement: str, paper: str, source: str, what: str) -> Claim:
    return Claim(statement, paper, source, "–", "not testable here", f"no record of {what}")


def _at_least(found: _Found, threshold: float) -> Verdict:
    lo, hi = found.interval or (found.value, found.value)
    return "reproduced" if lo >= threshold else "refuted" if hi < threshold else "inconclusive"


def _fno_residuals(rows: Sequence[BoardRow], _: Sequence[MetricRecord]) -> list[Claim]:
    statement = "fno's test residuals are concentrated within ±0.001"
    paper, source = "|e| ≤ 1e-3 (most cases)", FNO_RESIDUALS[1]
    found = _find(rows, "accuracy", "test/frac_within_1e-3", "fno")
    if not found:
        return [_missing(statement, paper, source, "accuracy test/frac_within_1e-3 of fno")]
    out = []
    for f in found:
        verdict = _at_least(f, CONCENTRATED)
        why = f"share of test cases with |e| ≤ 1e-3 against {CONCENTRATED}" + (
            "; the interval straddles it" if verdict == "inconclusive" else "")
        out.append(Claim(statement, paper, source, _shown(f, "fraction"), verdict, why))
    return out


def _fno_training_mse(rows: Sequence[BoardRow], _: Sequence[MetricRecord]) -> list[Claim]:
    statement = "fno reaches a training MSE of 3.4e-5"
    paper, source = format_value(FNO_TRAIN_MSE[0]), FNO_TRAIN_MSE[1]
    names = ("train_mse", "training_mse")
    found = [f for task in sorted({r.task for r in rows})
             for f in _find(rows, task, lambda c: c.rpartition("/")[2] in names, "fno")]
    if not found:
        return [Claim(statement, paper, source, "–", "not testable here",
                      "no record holds a training MSE (lsbench records no training loss; "
                      "no record of train_mse)")]
    out = []
    for f in found:
        ratio = f.value / FNO_TRAIN_MSE[0]
        close = 1 / MSE_FACTOR <= ratio <= MSE_FACTOR
        out.append(Claim(statement, paper, source, _shown(f), "reproduced" if close
                         else "refuted", f"{ratio:.3g}× the paper's ({f.column})"))
    return out


def _trajectories(records: Sequence[MetricRecord]) -> list[MetricRecord]:
    """The closed loop's stored trajectories of the Figure 5 case (split naming a
    ``figure5`` case, else the first case), lowest seed first."""
    traces = [r for r in records if r.cell.task == "closed-loop"
              and r.metric.name == "trajectory" and r.metric.series
              and "u" in r.metric.series]
    splits = sorted({r.metric.split or "" for r in traces})
    chosen = next((s for s in splits if "figure5" in s), splits[0] if splits else None)
    return sorted((r for r in traces if (r.metric.split or "") == chosen),
                  key=lambda r: (not r.cell.reference, r.cell.row_name, r.cell.seed))


def _figure5(rows: Sequence[BoardRow], records: Sequence[MetricRecord]) -> list[Claim]:
    paper, source = FIGURE5
    traces = _trajectories(records)
    reference = next((r for r in traces if r.cell.reference), None)
    end = (f"u(T) = {format_value(reference.metric.series['u'][-1])} (reference)"
           if reference is not None and reference.metric.series else "–")
    out = [Claim("Figure 5's equilibrium", paper, source, end, "not testable here",
                 "the default plant was fitted to these values (lsbench.control), so "
                 "matching them is by construction, not evidence")]
    statement = "the control stays positive throughout (Figure 5)"
    fno = [r for r in traces if r.cell.approximator == "fno"]
    if not fno:
        return [*out, _missing(statement, "u(t) > 0", source,
                               "a closed-loop trajectory of fno")]
    seen: set[str] = set()
    for r in fno:
        if r.cell.row_name in seen or r.metric.series is None:
            continue
        seen.add(r.cell.row_name)
        low = min(r.metric.series["u"])
        out.append(Claim(statement, "u(t) > 0", source,
                         f"min u = {format_value(low)} ({r.cell.row_name}, "
                         f"{r.metric.split}, seed {r.cell.seed})",
                         "reproduced" if low > 0 else "refuted",
                         "minimum of u along the stored trajectory"))
    return out


def _adaptive(rows: Sequence[BoardRow], _: Sequence[MetricRecord]) -> list[Claim]:
    statement = "the adaptively trained fno reaches a test error of 2e-4"
    paper, source = format_value(ADAPTIVE_TEST_ERROR[0]), ADAPTIVE_TEST_ERROR[1]
    found = _find(rows, "accuracy", "adaptive/mae", "fno")
    out = [Claim(statement, paper, source, _shown(f), _at_most(f, ADAPTIVE_TEST_ERROR[0]),
                 "MAE on the adaptive split against the paper's test error (the paper "
                 "does not say which error; lsbench's is the MAE)") for f in found] or [
        _missing(statement, paper, source, "accuracy adaptive/mae of fno")]
    statement = "the adaptive loop reaches its target (Figure 6)"
    target = _find(rows, "adaptive", "figure6/passed", "fno")
    out += [Claim(statement, "u → u*, η → 0", "sec-adaptive, fig:adaptive",
                  _shown(f, "fraction"), "reproduced" if f.value >= 1.0 else "refuted",
                  "whether the Figure 6 case ends within tol of u* and η = 0 (1: it does)"
                  + _cases_share(rows, f.row)) for f in target]
    if not target:
        out.append(_missing(statement, "u → u*, η → 0", "sec-adaptive, fig:adaptive",
                            "adaptive figure6/passed of fno"))
    return out


def _cases_share(rows: Sequence[BoardRow], row: BoardRow) -> str:
    share = [f for f in _find(rows, "adaptive", "cases/passed", row.approximator)
             if f.row.config == row.config]
    return f"; over the task's cases: {_shown(share[0], 'fraction')}" if share else ""


def _at_most(found: _Found, bound: float) -> Verdict:
    lo, _ = found.interval or (found.value, found.value)
    return "reproduced" if lo <= bound else "refuted"


def _hypothesis(rows: Sequence[BoardRow], _: Sequence[MetricRecord]) -> list[Claim]:
    statement = "Theorem 1's hypothesis holds on the paper's parameter ranges"
    paper, source = "H > 1", HYPOTHESIS[1]
    found = _find(rows, "lipschitz",
                  lambda c: c.rpartition("/")[2] == "paper_hypothesis_value")[:1]
    if not found:
        return [_missing(statement, paper, source, "lipschitz paper_hypothesis_value")]
    f = found[0]
    holds = f.value > HYPOTHESIS[0]
    return [Claim(statement, paper, source, f"H = {_shown(f)}",
                  "reproduced" if holds else "refuted",
                  "the hypothesis holds" if holds else
                  "refuted as stated for the paper's data: H ≤ 1 on the paper's own "
                  "ranges, so Theorem 1 as stated does not cover them")]


def _constant(rows: Sequence[BoardRow], _: Sequence[MetricRecord]) -> list[Claim]:
    statement = "Theorem 1's L1 bounds the operator's sensitivity"
    source = "thm-LS-Lip"
    out: list[Claim] = []
    seen: set[str] = set()  # one line per split: the reference's, else the first row's
    for f in _find(rows, "lipschitz", lambda c: c.rpartition("/")[2] == "L1"):
        split = f.column.rpartition("/")[0]
        sharp = f.row.metrics.get(f"{split}/sharp_constant" if split else "sharp_constant")
        if sharp is None or split in seen:
            continue
        seen.add(split)
        ratio = f.value / sharp if sharp > 0 else float("inf")
        out.append(Claim(statement, "L1 ≥ the sharp constant", source,
                         f"L1 = {format_value(f.value)}, sharp constant = "
                         f"{format_value(sharp)}, L1/sharp = {ratio:.3g}× on "
                         f"{split or 'its pairs'} ({_who(f.row)})",
                         "reproduced" if sharp <= f.value else "refuted",
                         f"a valid bound, {ratio:.3g}× the sharp constant" if sharp <= f.value
                         else "the sharp constant exceeds L1"))
    return out or [_missing(statement, "L1 ≥ the sharp constant", source,
                            "lipschitz L1 with sharp_constant")]


def _stability(rows: Sequence[BoardRow], _: Sequence[MetricRecord]) -> list[Claim]:
    source = "thm-spas, eq:cdelta-star"
    statement = "the exact controller keeps the theorem's promise on covered cases"
    held = [f for f in _find(rows, "closed-loop", "theorem_held") if f.row.reference]
    out = [Claim(statement, "theorem_held = 1", source, _shown(f, "fraction"),
                 "reproduced" if f.value >= 1.0 else "refuted",
                 "share of covered cases where u ≥ 0 and r(η) ≤ β_c + μ_c(δ)"
                 + _violations(f.row, "theorem_violation")) for f in held] or [
        _missing(statement, "theorem_held = 1", source, "closed-loop theorem_held")]
    statement = "practical stability: the offset shrinks with δ = |e1| + |e2|"
    rho = [f for f in _find(rows, "closed-loop", "delta/spearman_delta") if not f.row.reference]
    for f in rho:
        lo, hi = (f.row.metrics.get(f"delta/spearman_delta_{e}", f.value) for e in ("lo", "hi"))
        slope = f.row.metrics.get("delta/slope_delta")
        found = _Found(f.row, f.column, f.value, (lo, hi))
        verdict: Verdict = ("reproduced" if lo > 0 else "refuted" if hi < 0
                            else "inconclusive")
        ediff = f.row.metrics.get("delta/spearman_ediff")
        out.append(Claim(statement, "offset ≤ μ_c(δ), μ_c increasing", source,
                         f"Spearman ρ(offset, δ) = {_shown(found)}"
                         + (f", slope {format_value(slope)}" if slope is not None else ""),
                         verdict, "rank correlation over plants"
                         + (f"; ρ with |e1 − e2| is {ediff:.2f}" if ediff is not None
                            else "")))
    if not rho:
        out.append(_missing(statement, "offset ≤ μ_c(δ)", source,
                            "closed-loop delta/spearman_delta"))
    return out + _invariance(rows, source)


def _invariance(rows: Sequence[BoardRow], source: str) -> list[Claim]:
    """Two readings: on the suite's covered cases (invariance_held), and as printed, for
    *every* c ∈ (0, c*_δ): with e ≠ 0 the loop settles at η∞ ≠ 0, so no Ω_c with
    c < V1(η∞) is invariant (delta/equilibrium_level_max > 0 is a counterexample)."""
    statement = "η(t) stays in Ω_c for every c ∈ (0, c*_δ)"
    found = _find(rows, "closed-loop", "invariance_held")
    if not found:
        return [_missing(statement, "invariance_held = 1", source,
                         "closed-loop invariance_held")]
    failing = [f for f in found if f.value < 1.0]
    measured = "; ".join(_shown(f, "fraction") for f in (failing or found)[:4])
    out = [Claim("η(t) stays in Ω_c, c = V1(η(0)), on the suite's covered cases",
                 "invariance_held = 1", source, measured,
                 "refuted" if failing else "reproduced",
                 ("false for some starts: "
                  + "; ".join(f"{_who(f.row)}{_violations(f.row, 'invariance_violation')}"
                              for f in failing)) if failing
                 else "every covered case stayed in its level set")]
    floors = [f for f in _find(rows, "closed-loop", "delta/equilibrium_level_max")
              if not f.row.reference and f.value > 0]
    if floors:
        worst = max(floors, key=lambda f: f.value)
        least = worst.row.metrics.get("delta/min_covered_level")
        below = int(sum(f.row.metrics.get("delta/invariance_counterexamples", 0)
                        for f in floors))
        out.append(Claim(
            statement, "for every c ∈ (0, c*_δ)", source,
            f"V1(η∞) up to {_shown(worst)}",
            "refuted",
            "with e ≠ 0 the loop settles at η∞ ≠ 0, so Ω_c with c < V1(η∞) cannot hold it "
            "although c < c*_δ; the statement needs c above V1(η∞) (of order δ²). "
            + (f"The suite's least covered start has V1(η0) = {format_value(least)}; "
               f"{below} covered case(s) over the rows start below their plant's V1(η∞)"
               if least is not None else "")))
    return out


def _violations(row: BoardRow, name: str) -> str:
    cases = sorted(c.rpartition("/")[0] for c in row.metrics if c.endswith(f"/{name}"))
    if not cases:
        return ""
    shown = ", ".join(cases[:6]) + (f" and {len(cases) - 6} more" if len(cases) > 6 else "")
    return f" (cases: {shown})"


_CLAIMS = (_fno_residuals, _fno_training_mse, _figure5, _adaptive, _hypothesis, _constant,
           _stability)


def claims(rows: Sequence[BoardRow], records: Sequence[Record]) -> list[Claim]:
    """Every claim checked on one suite's board ``rows`` and latest ``records``."""
    ok = [r for r in records if isinstance(r, MetricRecord)]
    return [claim for check in _CLAIMS for claim in check(rows, ok)]


def claims_markdown(suite: str, checked: Sequence[Claim],
                    rows: Sequence[BoardRow] = ()) -> str:
    """``CLAIMS.md`` of ``suite``: the table of ``checked`` claims, the verdict rules and
    the options in force of the configurations of ``rows`` (its board rows) the claims
    were checked on."""
    lines = [f"# The paper's claims, checked on suite {md_escape(suite)}\n",
             "Generated by `lsbench publish` from this suite's records only; the paper's "
             "numbers are quoted from its text, where the source column says (labels of "
             "lotka-sharpe-neural-operators.tex). Intervals are 95 %, as on the "
             "boards.\n",
             "| claim | the paper | source | lsbench | verdict | why |",
             "|---|---|---|---|---|---|"]
    for c in checked:
        cells = (c.statement, c.paper, c.source, c.measured, c.verdict, c.why)
        lines.append("| " + " | ".join(md_escape(x) for x in cells) + " |")
    lines += ["", "Verdict rules:", "", *[f"- {md_escape(rule)}" for rule in RULES],
              "- inconclusive: the interval straddles the threshold; not testable here: no "
              "record holds the metric, or the number is no independent evidence.", ""]
    if rows:
        lines += ["## Configurations\n", render_md(configuration_table(rows, title=""))]
    return "\n".join(lines)
