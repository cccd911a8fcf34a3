"""The claims table's accuracy claims: the FNO's residuals, its training MSE, the
adaptive FNO's test error (sections ``sec-sims`` and ``sec-adaptive``).

Each claim is judged on the configuration the paper describes
(:func:`lsbench.report.claims_evidence.paper_rows`): another configuration reads "not
comparable", naming the difference. Where the paper's words allow several readings,
each gets a line and a verdict. Errors are ζ̂ − ζ in 1/time; the tests are one-sided,
per seed, and joined over seeds (:func:`~lsbench.report.claims_evidence.iut`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from lsbench.report.claims_evidence import (
    PAPER_EPOCHS,
    PAPER_FNO_LABEL,
    Claim,
    OneSided,
    Verdict,
    binomial_test,
    epochs_of,
    iut,
    mean_test,
    missing,
    paper_rows,
    row_records,
    seed_values,
    train_size_of,
    train_split_of,
    who,
)
from lsbench.report.format import format_value
from lsbench.report.leaderboard import BoardRow
from lsbench.storage.records import MetricRecord
from lsbench.suites import Suite

__all__ = ["ADAPTIVE_PAIRS", "ADAPTIVE_TEST_ERROR", "BAND", "CONCENTRATED", "FACTOR",
           "FNO_RESIDUALS", "FNO_TRAIN_MSE", "RESIDUAL_SPLITS", "adaptive_error",
           "fno_residuals", "fno_training_mse"]

# "Concentrated between ±0.001": the band, and the share of cases it must hold on the
# share reading.
BAND = 1e-3
CONCENTRATED = 0.95
# How far a number may lie from the paper's and still count as the same (the boards'
# factor-2 rule): a training MSE within [x/2, 2x], an error at most 2x.
FACTOR = 2.0
# The paper's numbers, as it states them (value, where).
FNO_TRAIN_MSE = (3.4e-5, "sec-sims, FNO training: \"a training mean squared error of "
                         "3.4 × 10^-5 after 100 epochs\"")
FNO_RESIDUALS = (BAND, "sec-sims, fig:fno: \"the error of the FNO residuals remains "
                       "concentrated between ±0.001\"")
ADAPTIVE_TEST_ERROR = (2e-4, "sec-adaptive: \"achieving a test error of 2 × 10^-4\"")
# sec-adaptive: 100 trajectories × 200 sampled times.
ADAPTIVE_PAIRS = 20_000
# The splits the residuals are read on: the paper's 100-case test size first, then the
# board's own test split.
RESIDUAL_SPLITS = ("paper-test", "test")


def _budget_difference(records: Sequence[MetricRecord], row: BoardRow) -> str | None:
    """Why ``row``'s training is not the paper's 100 epochs, or None when it is."""
    epochs, budget = epochs_of(records, row)
    if epochs is not None:
        return (None if epochs == PAPER_EPOCHS else
                f"trained {epochs} epochs (budget {budget or 'as set'}), the paper's "
                f"{PAPER_EPOCHS}")
    if budget not in (None, "paper"):
        return f"trained on budget {budget}, not the paper's {PAPER_EPOCHS} epochs"
    return None


def _not_paper_model(row: BoardRow, rows: Sequence[BoardRow]) -> str:
    """The caveat of a verdict judged on lsbench's own FNO."""
    if row.label == PAPER_FNO_LABEL or any(r.label == PAPER_FNO_LABEL for r in rows):
        return ""
    return (f"; judged on {who(row)}, lsbench's FNO, not the paper's model (no row "
            f"{PAPER_FNO_LABEL} on this board)")


def _residual_lines(statement: str, row: BoardRow, split: str,
                    errors: dict[int, NDArray[np.float64]], verdict: Verdict | None,
                    note: str) -> list[Claim]:
    """The three readings of "concentrated between ±0.001" on one row and split: the
    median |e| inside the band, the share within it, the band holding 95 %."""
    paper, source = "|e| ≤ 1e-3", FNO_RESIDUALS[1]
    pooled = np.concatenate(list(errors.values()))
    seeds = f", {len(errors)} seeds" if len(errors) > 1 else ""
    where = f"{split}, {pooled.size} cases{seeds}, {who(row)}"
    median = float(np.median(pooled))
    share = float(np.mean(pooled <= BAND))
    p95 = float(np.quantile(pooled, 0.95))
    per_seed = {s: (float(np.median(e)), float(np.mean(e <= BAND)),
                    float(np.quantile(e, 0.95))) for s, e in errors.items()}

    def spread(i: int, style: str = "sci") -> str:
        if len(per_seed) < 2:
            return ""
        values = [v[i] for v in per_seed.values()]
        return (f"; seeds {format_value(min(values), style)} to "
                f"{format_value(max(values), style)}")

    readings = [
        ("median |e| inside the band",
         f"median |e| = {format_value(median)} ({'inside' if median <= BAND else 'outside'} "
         f"±1e-3){spread(0)} ({where})",
         [binomial_test(int(np.sum(e <= BAND)), e.size, 0.5) for e in errors.values()],
         "sign test of median |e| ≤ 1e-3"),
        (f"share within ±1e-3 ≥ {CONCENTRATED}",
         f"share within ±1e-3 = {format_value(share, 'fraction')}{spread(1, 'fraction')} "
         f"({where})",
         [binomial_test(int(np.sum(e <= BAND)), e.size, CONCENTRATED)
          for e in errors.values()],
         f"binomial test of a share ≥ {CONCENTRATED} within the band"),
        (f"band holding 95 % within a factor {FACTOR:g} of ±1e-3",
         f"95 % of |e| within ±{format_value(p95)}{spread(2)} ({where})",
         [binomial_test(int(np.sum(e <= FACTOR * BAND)), e.size, 0.95)
          for e in errors.values()],
         f"binomial test of 95 % within ±{format_value(FACTOR * BAND)}"),
    ]
    if verdict is not None:
        # Not a verdict: the three readings on one line, each with the way it leans.
        leanings = ", ".join(f"{name}: {iut(tests).leaning}" for name, _, tests, _ in readings)
        return [Claim(f"{statement} (three readings)", paper, source,
                      "; ".join(measured for _, measured, _, _ in readings), verdict,
                      f"{note.lstrip('; ')}; the readings lean: {leanings} (not a verdict)")]
    return [Claim(f"{statement}: {name}", paper, source, measured, "inconclusive",
                  how + (" per seed, joined over seeds" if seeds else "") + note,
                  test=iut(tests))
            for name, measured, tests, how in readings]


def fno_residuals(rows: Sequence[BoardRow], records: Sequence[MetricRecord]) -> list[Claim]:
    """"Concentrated between ±0.001" (sec-sims, fig:fno), three readings per split
    (:data:`RESIDUAL_SPLITS`) from the per-case |e| of the accuracy task's ``mae``."""
    statement = "the FNO's test residuals are concentrated between ±0.001"
    primary, secondary = paper_rows(rows, "accuracy")
    out: list[Claim] = []
    for row in [*primary, *secondary]:
        for split in RESIDUAL_SPLITS:
            errors = seed_values(records, row, split, "mae")
            if not errors:
                continue
            adaptive = train_split_of(records, row)
            difference = (f"trained on split {adaptive}, not on the paper's families"
                          if adaptive is not None else _budget_difference(records, row))
            if difference is not None:
                out += _residual_lines(statement, row, split, errors, "not comparable",
                                       f"not comparable: {difference}")
            elif row in secondary:
                out += _residual_lines(statement, row, split, errors, "secondary reading",
                                       f"secondary reading: the verdict is "
                                       f"{PAPER_FNO_LABEL}'s")
            else:
                out += _residual_lines(statement, row, split, errors, None,
                                       _not_paper_model(row, rows))
    return out or [missing(statement, "|e| ≤ 1e-3", FNO_RESIDUALS[1],
                           "accuracy test/mae per case of fno or " + PAPER_FNO_LABEL)]


def fno_training_mse(rows: Sequence[BoardRow], records: Sequence[MetricRecord]) -> list[Claim]:
    """"A training mean squared error of 3.4e-5" (sec-sims): the cost task's
    ``train_loss``, the epoch-kept training MSE on the standardised target, as the paper's
    (its code's loss is the MSE of the target standardised by the training split's mean
    and standard deviation); the raw value is that times the target's variance, when a
    record gives it (``train_loss_raw`` or ``target_std``)."""
    statement = "the FNO reaches a training MSE of 3.4e-5 (standardised target)"
    paper, source = format_value(FNO_TRAIN_MSE[0]), FNO_TRAIN_MSE[1]
    primary, secondary = paper_rows(rows, "accuracy")
    out: list[Claim] = []
    for row in [*primary, *secondary]:
        cost = row_records(records, row, "cost")
        losses = {r.cell.seed: r.metric.value for r in cost if r.metric.name == "train_loss"}
        if not losses:
            continue
        raw = _raw_losses(cost, losses)
        values = list(losses.values())
        ratios = [v / FNO_TRAIN_MSE[0] for v in values]
        close = [1 / FACTOR <= q <= FACTOR for q in ratios]
        shown_values = (format_value(values[0]) if len(values) == 1 else
                        f"{format_value(min(values))} to {format_value(max(values))} over "
                        f"{len(values)} seeds")
        measured = (f"{shown_values}, {_span(ratios, '{:.3g}', '–')}× the paper's; raw "
                    + (_span(raw, '{:.2e}', ' to ') if raw
                       else "not recorded (the training target's σ is not in the records)")
                    + f" ({who(row)})")
        difference = (f"trained on split {split}" if (split := train_split_of(records, row))
                      else _budget_difference(records, row))
        verdict: Verdict
        if difference is not None:
            verdict, why = "not comparable", f"not comparable: {difference}"
        elif row in secondary:
            verdict, why = ("secondary reading",
                            f"secondary reading: the verdict is {PAPER_FNO_LABEL}'s")
        else:
            verdict = ("reproduced" if all(close) else "refuted" if not any(close)
                       else "inconclusive")
            why = (f"normalised train loss at the epoch kept against the paper's, within "
                   f"a factor {FACTOR:g} on {sum(close)} of {len(close)} seeds"
                   + _not_paper_model(row, rows))
        out.append(Claim(statement, paper, source, measured, verdict, why))
    return out or [missing(statement, paper, source,
                           "cost train_loss of fno or " + PAPER_FNO_LABEL + " (records "
                           "before the cost task kept the training history: its "
                           "checkpoint.json has it; re-run the cost task)")]


def _span(values: Sequence[float], style: str, joint: str) -> str:
    """``lo<joint>hi`` of ``values`` in ``style``, or the one value when they agree."""
    lo, hi = style.format(min(values)), style.format(max(values))
    return lo if lo == hi else f"{lo}{joint}{hi}"


def _raw_losses(cost: Sequence[MetricRecord], losses: dict[int, float]) -> list[float]:
    """The unstandardised training MSEs: a recorded ``train_loss_raw``, else the
    standardised loss times ``target_std``², per seed; empty when neither is recorded."""
    raw = {r.cell.seed: r.metric.value for r in cost if r.metric.name == "train_loss_raw"}
    std = {r.cell.seed: r.metric.value for r in cost if r.metric.name == "target_std"}
    return [raw[s] if s in raw else losses[s] * std[s] ** 2
            for s in losses if s in raw or s in std]


def adaptive_error(rows: Sequence[BoardRow], records: Sequence[MetricRecord],
                   suite: Suite | None) -> list[Claim]:
    """"A test error of 2 × 10^-4" (sec-adaptive) of the FNO trained on adaptive-loop
    pairs, read as an MAE and as an MSE over the ``adaptive`` split's per-case errors,
    each at most :data:`FACTOR` times the paper's. Judged on a row trained on as many
    pairs as the paper's :data:`ADAPTIVE_PAIRS` for its 100 epochs; a row trained on the
    families, or on fewer pairs, is "not comparable"."""
    statement = "the adaptively trained FNO reaches a test error of 2e-4"
    paper, source = format_value(ADAPTIVE_TEST_ERROR[0]), ADAPTIVE_TEST_ERROR[1]
    bound = FACTOR * ADAPTIVE_TEST_ERROR[0]
    out: list[Claim] = []
    candidates = sorted((r for r in rows if r.task == "accuracy"
                         and (r.approximator in ("fno", "neuralop-fno"))),
                        key=lambda r: r.label or r.approximator)
    for row in candidates:
        errors = seed_values(records, row, "adaptive", "mae")
        if not errors:
            continue
        split = train_split_of(records, row)
        difference: str | None
        if split is None:
            difference = "trained on the paper's families, not on adaptive-loop pairs"
        else:
            size, where = train_size_of(records, row, suite)
            difference = (f"trained on split {split}, whose size is not recorded"
                          if size is None else
                          f"trained on {size:,} of the paper's {ADAPTIVE_PAIRS:,} pairs "
                          f"({where})" if size < ADAPTIVE_PAIRS else
                          _budget_difference(records, row))
        for name, short, values, how in (
                ("read as an MAE", "MAE", errors, "t-test of mean |e|"),
                ("read as an MSE", "MSE", {s: e ** 2 for s, e in errors.items()},
                 "t-test of mean e²")):
            pooled = np.concatenate(list(values.values()))
            measured = (f"{short} = {format_value(float(pooled.mean()))} on adaptive, "
                        f"{pooled.size} cases ({who(row)})")
            if difference is not None:
                out.append(Claim(f"{statement}, {name}", paper, source, measured,
                                 "not comparable", f"not comparable: {difference}"))
                continue
            tests: list[OneSided] = [mean_test(v, bound) for v in values.values()]
            out.append(Claim(f"{statement}, {name}", paper, source, measured, "inconclusive",
                             f"{how} ≤ {format_value(bound)} (a factor {FACTOR:g} of the "
                             "paper's)" + (", per seed, joined" if len(values) > 1 else "")
                             + ("" if row.approximator == "neuralop-fno" else
                                "; lsbench's FNO, not the paper's model"),
                             test=iut(tests)))
    return out or [missing(statement, paper, source, "accuracy adaptive/mae per case of fno")]
