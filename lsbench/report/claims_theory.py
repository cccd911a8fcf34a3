"""The claims table's control and theory claims: Figures 5 and 6, Theorem 1's hypothesis
and constants (``thm-LS-Lip``), practical stability and invariance (``thm-spas``).

A theorem's check counts as evidence only when it could have failed: a bound that held
but allowed the whole region it lives in reads "vacuous here", with the ratio that shows
it. A pattern the paper does not state (the offset following |e1 − e2|) is a "finding".
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from lsbench.report.claims_evidence import (
    Claim,
    Found,
    Verdict,
    find,
    missing,
    row_records,
    shown,
    who,
)
from lsbench.report.format import format_value
from lsbench.report.leaderboard import BoardRow
from lsbench.storage.records import MetricRecord

__all__ = ["FIGURE5", "HYPOTHESIS", "INFORMATIVE", "INVARIANT_MULTIPLE", "VACUITY_RATIOS",
           "constants", "figure5", "figure6", "figure6_tolerance", "hypothesis", "offset_curve",
           "stability"]

FIGURE5 = ("u* = 0.83, x1*(0) = 8.45, x2*(0) = 7.42", "fig:simple-sim (Figure 5) caption")
HYPOTHESIS = (1.0, "thm-LS-Lip, eq-int>1: ∫ k_min e^{−∫μ_max} da > 1")
# The FNO rows of the control claims (lsbench's and the paper's model).
_FNO = ("fno", "neuralop-fno")
# The closed-loop metrics that say whether a theorem column could have failed, read when
# the records have them: the share of covered cases where the bound is tighter than the
# region it lives in, and ratios of the bound to that region (the closed-loop task's
# per-plant medians of the least (β_c + μ_c)/R(c) at the run's end and μ_c/R(c) over a
# plant's covered cases; above 1: vacuous).
INFORMATIVE = "theorem_informative"
VACUITY_RATIOS = ("theorem_bound_ratio", "mu_c_ratio")
# Per plant, the smallest invariant level found as a multiple of V1(η∞).
INVARIANT_MULTIPLE = "invariant_level_multiple"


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


def figure5(rows: Sequence[BoardRow], records: Sequence[MetricRecord]) -> list[Claim]:
    """Figure 5: its equilibrium (by construction), and u > 0 along the FNO rows' loops."""
    paper, source = FIGURE5
    traces = _trajectories(records)
    reference = next((r for r in traces if r.cell.reference), None)
    end = (f"u(T) = {format_value(reference.metric.series['u'][-1])} (reference)"
           if reference is not None and reference.metric.series else "–")
    out = [Claim("Figure 5's equilibrium", paper, source, end, "not testable here",
                 "the default plant was fitted to these values (lsbench.control), so "
                 "matching them is by construction, not evidence")]
    statement = "the control stays positive throughout (Figure 5)"
    fno = [r for r in traces if r.cell.approximator in _FNO]
    if not fno:
        return [*out, missing(statement, "u(t) > 0", source,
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


def offset_curve(records: Sequence[MetricRecord]) -> tuple[NDArray[np.float64],
                                                           NDArray[np.float64]] | None:
    """The closed-loop task's ``delta/mu_c_curve`` of the reference (the default plant:
    the worst closed-loop offset r(η∞) over the errors with |e1| + |e2| = δ, from the
    closed-form equilibrium of eq. ``eq-eta-sys``): δ and that offset, shapes (m,),
    1/time, by increasing δ; None when no record holds it."""
    for r in sorted(records, key=lambda r: not r.cell.reference):
        series = r.metric.series or {}
        if (r.cell.task == "closed-loop" and r.metric.name == "mu_c_curve"
                and "delta" in series and "offset" in series):
            delta, offset = (np.asarray(series[k], dtype=np.float64) for k in ("delta", "offset"))
            keep = np.isfinite(delta) & np.isfinite(offset) & (delta > 0) & (offset > 0)
            order = np.argsort(delta[keep])
            if order.size:
                return delta[keep][order], offset[keep][order]
    return None


def figure6_tolerance(curve: tuple[NDArray[np.float64], NDArray[np.float64]],
                      error: float) -> float:
    """The |u∞ − u*| (1/time) a practically stable loop on the default plant settles at
    when its final ζ̂ errors are at most ``error`` on both species (|e1| + |e2| ≤ 2 error):
    the worst offset r(η∞) of ``curve`` (:func:`offset_curve`) at δ = 2 error, over √2,
    since at the equilibrium r(η∞) = √2 b |e^{η2} − 1| and |u∞ − u*| = b |e^{η2} − 1|.
    Interpolated in log δ and log r, and proportional to δ beyond the curve's ends (the
    offset is linear in δ to first order)."""
    delta, offset = curve
    at = 2.0 * float(error)
    if at <= 0:
        return 0.0
    if at <= delta[0] or at >= delta[-1] or delta.size == 1:
        end = 0 if at <= delta[0] else -1
        worst = float(offset[end] / delta[end] * at)
    else:
        worst = float(np.exp(np.interp(np.log(at), np.log(delta), np.log(offset))))
    return worst / float(np.sqrt(2.0))


def _figure6_values(records: Sequence[MetricRecord], row: BoardRow) -> dict[int, dict[str, float]]:
    out: dict[int, dict[str, float]] = {}
    for r in row_records(records, row, "adaptive"):
        if r.metric.split == "figure6":
            out.setdefault(r.cell.seed, {})[r.metric.name] = r.metric.value
    return out


def figure6(rows: Sequence[BoardRow], records: Sequence[MetricRecord]) -> list[Claim]:
    """"The adaptive loop reaches its target" (Figure 6), judged against the offset its
    own final ζ̂ error predicts (:func:`figure6_tolerance`) plus what the exact loop itself
    leaves at the horizon (the reference's final |u(T) − u*|), per seed: û ≥ 0 throughout
    and |u(T) − u*| within it (max |η(T)| shown beside)."""
    statement = "the adaptive loop reaches its target (Figure 6)"
    paper, source = "u → u*, η → 0", "sec-adaptive, fig:adaptive"
    adaptive = [r for r in rows if r.task == "adaptive"]
    reference = next((r for r in adaptive if r.reference), None)
    floor = (_figure6_values(records, reference) if reference is not None else {})
    rest = max((v.get("final_u_error", 0.0) for v in floor.values()), default=0.0)
    curve = offset_curve(records)
    out: list[Claim] = []
    for row in sorted((r for r in adaptive if r.approximator in _FNO),
                      key=lambda r: r.label or r.approximator):
        seeds = _figure6_values(records, row)
        judged = {s: v for s, v in seeds.items()
                  if {"final_u_error", "final_eta", "final_zeta_error"} <= v.keys()}
        if not judged:
            continue
        if curve is None:
            out.append(missing(statement, paper, source, "closed-loop delta/mu_c_curve "
                               "(the offset a practically stable loop has at an error)"))
            continue
        parts, within = [], []
        for seed, v in sorted(judged.items()):
            tol = figure6_tolerance(curve, v["final_zeta_error"]) + rest
            within.append(v.get("min_u", 0.0) >= 0 and v["final_u_error"] <= tol)
            parts.append(f"seed {seed}: |u(T) − u*| = {format_value(v['final_u_error'])} "
                         f"against {format_value(tol)} (final ζ̂ error "
                         f"{format_value(v['final_zeta_error'])}), max |η(T)| = "
                         f"{format_value(v['final_eta'])}")
        verdict: Verdict = ("reproduced" if all(within) else "refuted" if not any(within)
                            else "inconclusive")
        out.append(Claim(
            statement, paper, source, "; ".join(parts) + f" ({who(row)})", verdict,
            f"{sum(within)} of {len(within)} seeds end within the |u − u*| a practically "
            "stable loop settles at with their final ζ̂ error (the closed loop's worst "
            "offset at δ = 2 × that error on the default plant, delta/mu_c_curve) plus the "
            "exact loop's own final error, with û ≥ 0 throughout" + _cases_share(rows, row)))
    return out or [missing(statement, paper, source,
                           "adaptive figure6 final errors of fno")]


def _cases_share(rows: Sequence[BoardRow], row: BoardRow) -> str:
    share = [f for f in find(rows, "adaptive", "cases/passed", row.approximator)
             if f.row.config == row.config]
    return (f"; the task's own fixed-tolerance pass over its cases: "
            f"{shown(share[0], 'fraction')}" if share else "")


def hypothesis(rows: Sequence[BoardRow], _: Sequence[MetricRecord]) -> list[Claim]:
    """Theorem 1's hypothesis (eq-int>1) on the paper's ranges: the paper never claims its
    data meet it, so H ≤ 1 is a gap in the theory's coverage, shown beside the share of
    pairs the pair-local hypothesis covers (``local_hypothesis_share``)."""
    statement = "Theorem 1's hypothesis on the paper's parameter ranges"
    paper, source = "H > 1 (assumed, not claimed of the data)", HYPOTHESIS[1]
    found = find(rows, "lipschitz",
                 lambda c: c.rpartition("/")[2] == "paper_hypothesis_value")[:1]
    if not found:
        return [missing(statement, paper, source, "lipschitz paper_hypothesis_value")]
    f = found[0]
    local = find(rows, "lipschitz", lambda c: c.rpartition("/")[2] == "local_hypothesis_share")
    local_text = (f"; the pair-local hypothesis holds on {shown(local[0], 'fraction')} of "
                  f"the {local[0].column.rpartition('/')[0] or 'task'} pairs, where the "
                  "theorem's bound applies pair by pair" if local else "")
    if f.value > HYPOTHESIS[0]:
        return [Claim(statement, paper, source, f"H = {shown(f)}", "reproduced",
                      "the hypothesis holds on the paper's ranges" + local_text)]
    return [Claim(statement, paper, source, f"H = {shown(f)}", "coverage gap",
                  "H ≤ 1 on the paper's own ranges: Theorem 1 as stated does not cover "
                  "the paper's data, a gap in the theory's coverage (the paper does not "
                  "claim it does)" + local_text)]


def _metric(row: BoardRow, split: str, name: str) -> float | None:
    return row.metrics.get(f"{split}/{name}" if split else name)


def constants(rows: Sequence[BoardRow], _: Sequence[MetricRecord]) -> list[Claim]:
    """Theorem 1's constants against the sharp constant, per split (the reference's row):
    L1 with one estimator of L1/sharp (the task's ``L1_over_sharp`` where recorded, else
    L1 over ``sharp_constant``), and L beside it (with ``L_over_sharp``, else L over the
    sharp constant)."""
    statement = "Theorem 1's L1 bounds the operator's sensitivity"
    source = "thm-LS-Lip"
    out: list[Claim] = []
    seen: set[str] = set()  # one line per split: the reference's, else the first row's
    for f in find(rows, "lipschitz", lambda c: c.rpartition("/")[2] == "L1"):
        split = f.column.rpartition("/")[0]
        sharp = _metric(f.row, split, "sharp_constant")
        if sharp is None or split in seen:
            continue
        seen.add(split)
        estimator = _metric(f.row, split, "L1_over_sharp")
        ratio = (estimator if estimator is not None
                 else f.value / sharp if sharp > 0 else float("inf"))
        how = ("L1_over_sharp" if estimator is not None else "L1 / sharp_constant")
        big_l = _metric(f.row, split, "L")
        l_ratio = _metric(f.row, split, "L_over_sharp")
        if l_ratio is None and big_l is not None and sharp > 0:
            l_ratio = big_l / sharp
        l_text = (f", L = {format_value(big_l)}"
                  + (f" ({l_ratio:.3g}× sharp)" if l_ratio is not None else "")
                  if big_l is not None else "")
        out.append(Claim(statement, "L1 ≥ the sharp constant", source,
                         f"L1 = {format_value(f.value)}, sharp constant = "
                         f"{format_value(sharp)}, L1/sharp = {ratio:.3g}×{l_text} on "
                         f"{split or 'its pairs'} ({who(f.row)})",
                         "reproduced" if ratio >= 1 else "refuted",
                         (f"a valid bound, {ratio:.3g}× the sharp constant ({how})"
                          if ratio >= 1 else f"the sharp constant exceeds L1 ({how})")))
    return out or [missing(statement, "L1 ≥ the sharp constant", source,
                           "lipschitz L1 with sharp_constant")]


def _vacuity(row: BoardRow) -> tuple[float | None, str]:
    """The row's informative share (:data:`INFORMATIVE`) and the ratios that say how
    loose its bound is (:data:`VACUITY_RATIOS`), as text."""
    informative = row.metrics.get(INFORMATIVE)
    ratios = [f"{name} = {format_value(row.metrics[name])}" for name in VACUITY_RATIOS
              if name in row.metrics]
    return informative, ", ".join(ratios)


def stability(rows: Sequence[BoardRow], records: Sequence[MetricRecord]) -> list[Claim]:
    """Practical stability (thm-spas): per closed-loop row, whether the bound
    ``r(η(t)) ≤ β_c + μ_c(δ)`` held on the covered cases and whether it could have
    failed; the offset's law over plants as a finding; then invariance."""
    source = "thm-spas, eq:cdelta-star"
    statement = "practical stability: r(η(t)) ≤ β_c(r0, t) + μ_c(δ) on covered cases"
    out: list[Claim] = []
    for f in find(rows, "closed-loop", "theorem_held"):
        informative, ratios = _vacuity(f.row)
        held = f.value >= 1.0
        verdict: Verdict
        measured = (f"held on {shown(f, 'fraction')}"
                    + (f"; informative on {format_value(informative, 'fraction')}"
                       if informative is not None else "") + (f"; {ratios}" if ratios else ""))
        if not held:
            verdict, why = "refuted", ("a covered case broke the bound"
                                       + _violations(f.row, "theorem_violation"))
        elif informative is None:
            verdict, why = "inconclusive", (
                "held, but these records do not say whether the bound could have failed "
                f"(no {INFORMATIVE}: re-run the closed-loop task); a check that may not be "
                "able to fail is no reproduction")
        elif informative > 0:
            verdict, why = "reproduced", (
                f"held, and tighter than the region it lives in on "
                f"{format_value(informative, 'fraction')} of the covered cases")
        else:
            verdict, why = "vacuous here", (
                "held, but on no covered case is the bound tighter than the region it "
                "lives in, so it could not have failed" + (f" ({ratios})" if ratios else ""))
        out.append(Claim(statement, "the bound holds", source, measured, verdict, why))
    if not out:
        out.append(missing(statement, "the bound holds", source, "closed-loop theorem_held"))
    law = "the offset over plants follows |e1 − e2|, not only δ = |e1| + |e2|"
    for f in find(rows, "closed-loop", "delta/spearman_delta"):
        if f.row.reference:
            continue
        lo, hi = (f.row.metrics.get(f"delta/spearman_delta_{e}", f.value) for e in ("lo", "hi"))
        ediff = f.row.metrics.get("delta/spearman_ediff")
        elo, ehi = (f.row.metrics.get(f"delta/spearman_ediff_{e}") for e in ("lo", "hi"))
        measured = f"Spearman ρ(offset, δ) = {shown(Found(f.row, f.column, f.value, (lo, hi)))}"
        if ediff is not None:
            measured += (f"; ρ(offset, |e1 − e2|) = {ediff:.3g}"
                         + (f" [{elo:.3g}, {ehi:.3g}]" if elo is not None and ehi is not None
                            else ""))
        out.append(Claim(law, "offset ≤ μ_c(δ), μ_c increasing in δ", source, measured,
                         "finding", "a finding of this board, beside the bound: the theorem "
                         "bounds the offset, it states no correlation"))
    return out + _invariance(rows, source)


def _invariance(rows: Sequence[BoardRow], source: str) -> list[Claim]:
    """Two readings: on the suite's covered cases (invariance_held), and as printed, for
    *every* c ∈ (0, c*_δ): with e ≠ 0 the loop settles at η∞ ≠ 0, so no Ω_c with
    c < V1(η∞) is invariant (delta/equilibrium_level_max > 0 is a counterexample)."""
    statement = "η(t) stays in Ω_c for every c ∈ (0, c*_δ)"
    found = find(rows, "closed-loop", "invariance_held")
    if not found:
        return [missing(statement, "invariance_held = 1", source,
                        "closed-loop invariance_held")]
    failing = [f for f in found if f.value < 1.0]
    measured = "; ".join(shown(f, "fraction") for f in (failing or found)[:4])
    out = [Claim("η(t) stays in Ω_c, c = V1(η(0)), on the suite's covered cases",
                 "invariance_held = 1", source, measured,
                 "refuted" if failing else "reproduced",
                 ("false for some starts: "
                  + "; ".join(f"{who(f.row)}{_violations(f.row, 'invariance_violation')}"
                              for f in failing)) if failing
                 else "every covered case stayed in its level set")]
    multiples = [f for f in find(rows, "closed-loop",
                                 lambda c: c.rpartition("/")[2] == INVARIANT_MULTIPLE)]
    floors = [f for f in find(rows, "closed-loop", "delta/equilibrium_level_max")
              if not f.row.reference and f.value > 0]
    if floors:
        worst = max(floors, key=lambda f: f.value)
        least = worst.row.metrics.get("delta/min_covered_level")
        below = int(sum(f.row.metrics.get("delta/invariance_counterexamples", 0)
                        for f in floors))
        out.append(Claim(
            statement, "for every c ∈ (0, c*_δ)", source,
            f"V1(η∞) up to {shown(worst)}"
            + ("; smallest invariant level found: "
               + ", ".join(f"{format_value(m.value)}× V1(η∞) ({who(m.row)})"
                           for m in multiples[:4]) if multiples else ""),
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
    shown_cases = ", ".join(cases[:6]) + (f" and {len(cases) - 6} more" if len(cases) > 6
                                          else "")
    return f" (cases: {shown_cases})"
