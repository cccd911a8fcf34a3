"""The paper's claims, each checked against a suite's records: ``CLAIMS.md``.

:func:`claims` reads only the board rows and records of one suite (never a typed
number, except the paper's own, quoted with where the paper states them, by the labels
of lotka-sharpe-neural-operators.tex) and gives per claim the paper's statement and
number, lsbench's number, a verdict with why, and for a claim decided by a test its
p-value, raw and Holm-adjusted. :func:`claims_markdown` renders them; ``lsbench publish``
writes it beside each suite's README (meaningful for the ``paper`` suite; harmless
elsewhere). The checks live in :mod:`lsbench.report.claims_accuracy` (the FNO's residuals
and training MSE, the adaptive FNO's test error) and :mod:`lsbench.report.claims_theory`
(Figures 5 and 6, Theorem 1, practical stability, invariance).

A claim is tested on the configuration the paper describes: the paper's FNO claims on
the row ``neuralop-fno-paper-protocol`` when the board has it (lsbench's fno beside it as
a "secondary reading"), else on lsbench's fno, said so; a row trained otherwise (another
number of epochs, other data, fewer pairs) reads "not comparable", naming the
difference. Where the paper's words allow several readings, each gets its line.

Verdicts (:data:`RULES`, printed in the file): ``reproduced``, ``refuted``,
``inconclusive``, ``not comparable``, ``secondary reading``, ``vacuous here`` (a check
that held but could not have failed), ``coverage gap`` (a hypothesis the paper's data do
not meet, which the paper does not claim they do), ``finding`` (a pattern of this board
the paper does not state), ``not testable here``. The claims decided by a test form one
family: their p-values are corrected across the table by Holm's step-down (:func:`holm`),
and a verdict is reproduced or refuted only when the adjusted p-value is below
:data:`ALPHA`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from lsbench.render import md_escape, render_md
from lsbench.report.claims_accuracy import (
    ADAPTIVE_PAIRS,
    BAND,
    CONCENTRATED,
    FACTOR,
    adaptive_error,
    fno_residuals,
    fno_training_mse,
)
from lsbench.report.claims_evidence import PAPER_EPOCHS, PAPER_FNO_LABEL, Claim, Verdict
from lsbench.report.claims_theory import (
    constants,
    figure5,
    figure6,
    hypothesis,
    stability,
)
from lsbench.report.format import format_value
from lsbench.report.leaderboard import BoardRow
from lsbench.report.tables import configuration_table
from lsbench.storage.records import MetricRecord, Record
from lsbench.suites import Suite

__all__ = ["ALPHA", "CONCENTRATED", "RULES", "Claim", "Verdict", "claims", "claims_markdown",
           "decide", "holm"]

# The family-wise level of the table's tests (Holm-corrected).
ALPHA = 0.05

RULES = (
    f"configuration: the paper's FNO claims are judged on the row {PAPER_FNO_LABEL} "
    "(neuraloperator's FNO as the paper's code runs it) when the board has it; lsbench's "
    "fno is then a secondary reading (shown, not the verdict), and without that row the "
    f"verdict is lsbench's fno's, said so. A row trained otherwise than {PAPER_EPOCHS} "
    "epochs, on other data, or (the adaptive FNO) on fewer than the paper's "
    f"{ADAPTIVE_PAIRS:,} pairs is not comparable",
    f"residuals (\"concentrated between ±0.001\"), three readings on the paper-test split "
    f"(100 cases, the paper's test size) and the board's test split: the median |e| inside "
    f"the band (sign test), a share ≥ {CONCENTRATED} within ±{BAND:g} (binomial test), "
    f"the band holding 95 % of |e| within a factor {FACTOR:g} of it (binomial test)",
    f"training MSE: the normalised train loss at the epoch kept (standardised target, as "
    f"the paper's), reproduced within a factor {FACTOR:g} of the paper's on every seed",
    f"adaptive test error, read as an MAE and as an MSE: reproduced when the mean is at "
    f"most a factor {FACTOR:g} of 2e-4 (one-sided t-test per seed)",
    "tests: per seed, joined over seeds by an intersection-union test (the claim holds, or "
    "fails, on every seed: the largest seed p-value); the table's tests are one family, "
    f"Holm-corrected; reproduced (refuted) when the adjusted p-value is below {ALPHA:g} "
    "and the evidence leans that way, else inconclusive",
    "Figure 5 positivity: reproduced when u stays > 0 along the stored trajectory",
    "Figure 6: reproduced when every seed's loop ends with |u(T) − u*| within what a "
    "practically stable loop settles at with its own final ζ̂ error (the closed-loop "
    "task's worst offset at δ = 2 × that error on the default plant, delta/mu_c_curve) "
    "plus the exact loop's own final error, with û ≥ 0",
    "Theorem 1's hypothesis: the paper assumes it and never claims its data meet it; H ≤ 1 "
    "on the paper's ranges is a coverage gap of the theory, shown with the pair-local result",
    "Theorem 1's constant: reproduced when the sharp constant is ≤ L1 (a valid bound); "
    "L1/sharp is the task's one estimator, L beside it",
    "practical stability: the verdict is on the bound, per row: refuted when a covered case "
    "breaks it; reproduced when it held and was tighter than its region on some covered "
    "cases; vacuous here when it held but could not have failed; the offset's law over "
    "plants is a finding",
    "invariance: on the covered cases, reproduced when every row's invariance_held is 1; "
    "as printed (every c ∈ (0, c*_δ)), refuted when some row's closed-loop equilibrium "
    "has V1(η∞) > 0, since no Ω_c below it is invariant",
)


def holm(p_values: ArrayLike) -> NDArray[np.float64]:
    """Holm's step-down adjustment of ``p_values`` (shape (m,)): the i-th smallest times
    (m − i + 1), made non-decreasing in that order and capped at 1. It controls the
    family-wise error rate under any dependence between the tests, which the table's
    (several readings of one sample) have."""
    p = np.asarray(p_values, dtype=np.float64).reshape(-1)
    order = np.argsort(p, kind="stable")
    scaled = p[order] * (p.size - np.arange(p.size))
    adjusted = np.empty_like(p)
    adjusted[order] = np.minimum(np.maximum.accumulate(scaled), 1.0)
    return adjusted


def decide(checked: Sequence[Claim]) -> list[Claim]:
    """``checked`` with each tested claim's p-values filled in and its verdict set from
    the Holm-adjusted p-value across the table."""
    tested = [i for i, c in enumerate(checked) if c.test is not None]
    raw = np.array([checked[i].test.p_value for i in tested  # type: ignore[union-attr]
                    ], dtype=np.float64)
    adjusted = holm(raw) if tested else raw
    out = list(checked)
    for i, p, q in zip(tested, raw, adjusted, strict=True):
        test = checked[i].test
        assert test is not None
        verdict: Verdict = test.leaning if q < ALPHA else "inconclusive"
        out[i] = dataclasses.replace(checked[i], verdict=verdict, p_value=float(p),
                                     p_adjusted=float(q))
    return out


def claims(rows: Sequence[BoardRow], records: Sequence[Record], *,
           suite: Suite | None = None) -> list[Claim]:
    """Every claim checked on one suite's board ``rows`` and latest ``records``.
    ``suite`` (the suite the records ran from) sizes the training splits the records do
    not size themselves; without it the shipped suite of the records' name is read."""
    ok = [r for r in records if isinstance(r, MetricRecord)]
    checked = [*fno_residuals(rows, ok), *fno_training_mse(rows, ok), *figure5(rows, ok),
               *adaptive_error(rows, ok, suite), *figure6(rows, ok), *hypothesis(rows, ok),
               *constants(rows, ok), *stability(rows, ok)]
    return decide(checked)


def _p_text(claim: Claim) -> str:
    if claim.p_value is None or claim.p_adjusted is None:
        return "–"
    return f"{format_value(claim.p_value)}; {format_value(claim.p_adjusted)}"


def claims_markdown(suite: str, checked: Sequence[Claim],
                    rows: Sequence[BoardRow] = ()) -> str:
    """``CLAIMS.md`` of ``suite``: the table of ``checked`` claims, the verdict rules and
    the options in force of the configurations of ``rows`` (its board rows) the claims
    were checked on."""
    tests = sum(c.p_adjusted is not None for c in checked)
    family = (f"The table's {tests} tests are one family: the p column gives each raw "
              f"p-value and its Holm-adjusted one (family-wise level {ALPHA:g}), and the "
              "verdicts of tested claims follow the adjusted one." if tests else
              "No claim of this table is decided by a statistical test here (those that "
              "would be are not comparable or not testable), so no p-value is shown.")
    lines = [f"# The paper's claims, checked on suite {md_escape(suite)}\n",
             "Generated by `lsbench publish` from this suite's records only; the paper's "
             "numbers are quoted from its text, where the source column says (labels of "
             "lotka-sharpe-neural-operators.tex). Intervals are 95 %, as on the boards. "
             f"{family}\n",
             "| claim | the paper | source | lsbench | verdict | why | p (raw; Holm) |",
             "|---|---|---|---|---|---|---|"]
    for c in checked:
        cells = (c.statement, c.paper, c.source, c.measured, c.verdict, c.why, _p_text(c))
        lines.append("| " + " | ".join(md_escape(x) for x in cells) + " |")
    lines += ["", "Verdict rules:", "", *[f"- {md_escape(rule)}" for rule in RULES],
              "- inconclusive: the evidence does not decide at the family-wise level; not "
              "testable here: no record holds the metric, or the number is no independent "
              "evidence.", ""]
    if rows:
        lines += ["## Configurations\n", render_md(configuration_table(rows, title=""))]
    return "\n".join(lines)
