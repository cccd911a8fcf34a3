"""What the claims table reads from a board: rows, their records, and how each row ran.

Shared by :mod:`lsbench.report.claims_accuracy` and :mod:`lsbench.report.claims_theory`
(the checks of :mod:`lsbench.report.claims`): the :class:`Claim` type and its verdicts,
finding (row, column) values (:func:`find`), a row's per-seed records
(:func:`row_records`), the configuration a row ran (:func:`epochs_of`,
:func:`train_split_of`, :func:`train_size_of`), which row stands for the paper's FNO
(:func:`paper_rows`), and the one-sided tests whose p-values
:func:`lsbench.report.claims.claims` corrects across the table (Holm).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray
from scipy import stats

from lsbench.report.configuration import marked
from lsbench.report.format import display_name, format_value
from lsbench.report.leaderboard import BoardRow, row_title
from lsbench.storage.records import MetricRecord
from lsbench.suites import Suite, load_suite, shipped_suites

__all__ = ["PAPER_EPOCHS", "PAPER_FNO_LABEL", "Claim", "Found", "OneSided", "Verdict",
           "binomial_test", "epochs_of", "find", "iut", "mean_test", "missing",
           "paper_rows", "row_records", "seed_values", "shown", "train_size_of",
           "train_split_of", "who"]

Verdict = Literal["reproduced", "refuted", "inconclusive", "not comparable",
                  "not testable here", "vacuous here", "coverage gap", "secondary reading",
                  "finding"]

# The row that runs the paper's FNO as its released code does (plugin neuralop-fno,
# lsbench_plugins.neuralop_fno.PAPER_PROTOCOL_ENTRY): the paper's FNO claims are judged on it.
PAPER_FNO_LABEL = "neuralop-fno-paper-protocol"
# sec-sims: "... after 100 epochs"; sec-adaptive trains "for 100 epochs" too.
PAPER_EPOCHS = 100


@dataclass(frozen=True)
class OneSided:
    """A claim's two one-sided p-values over its evidence: ``p_holds`` under the null
    "the claim's inequality fails", ``p_fails`` under "it holds"."""

    p_holds: float
    p_fails: float

    @property
    def p_value(self) -> float:
        """The two-sided p-value of "the inequality is decided": twice the smaller."""
        return min(1.0, 2.0 * min(self.p_holds, self.p_fails))

    @property
    def leaning(self) -> Verdict:
        """The verdict the smaller one-sided p-value points to."""
        return "reproduced" if self.p_holds <= self.p_fails else "refuted"


@dataclass(frozen=True)
class Claim:
    """One checked claim: the paper's ``statement`` and ``paper`` number (``source``:
    where it says so), lsbench's ``measured`` number, the ``verdict`` and ``why``.

    A claim decided by a test carries it (``test``); ``p_value`` and ``p_adjusted``
    (Holm across the table, :func:`lsbench.report.claims.claims`) are filled in then, and
    the verdict follows the adjusted p-value."""

    statement: str
    paper: str
    source: str
    measured: str
    verdict: Verdict
    why: str
    test: OneSided | None = None
    p_value: float | None = None
    p_adjusted: float | None = None


@dataclass(frozen=True)
class Found:
    """One (row, column) value of a board, with its 95 % interval when it has one."""

    row: BoardRow
    column: str
    value: float
    interval: tuple[float, float] | None


def who(row: BoardRow) -> str:
    """The row as the boards name it: with the options it set away from the defaults."""
    return display_name(marked(row_title(row), row.changed), row.reference)


def shown(found: Found, style: str = "sci") -> str:
    """``value [lo, hi] (row)``."""
    text = format_value(found.value, style)
    if found.interval is not None:
        lo, hi = (format_value(v, style) for v in found.interval)
        text += f" [{lo}, {hi}]"
    return f"{text} ({who(found.row)})"


def find(rows: Sequence[BoardRow], task: str, column: str | Callable[[str], bool],
         approximator: str | None = None) -> list[Found]:
    """Every (row, column) of ``task`` whose column is ``column`` (or matches it), the
    reference first, then by row name."""
    match = column if callable(column) else (lambda c: c == column)
    out = []
    for row in sorted(rows, key=lambda r: (not r.reference, row_title(r))):
        if row.task != task or (approximator is not None and row.approximator != approximator):
            continue
        out += [Found(row, c, v, row.intervals.get(c))
                for c, v in sorted(row.metrics.items()) if match(c)]
    return out


def missing(statement: str, paper: str, source: str, what: str) -> Claim:
    """The claim when no record holds ``what``."""
    return Claim(statement, paper, source, "–", "not testable here", f"no record of {what}")


def _row_name(row: BoardRow) -> str:
    return row.label or row.approximator


def row_records(records: Sequence[MetricRecord], row: BoardRow, task: str | None = None,
                ) -> list[MetricRecord]:
    """The records of ``row``'s configuration (by its label, the cell's row name) in
    ``task`` (default: the row's own), lowest seed first."""
    task = task or row.task
    name = _row_name(row)
    return sorted((r for r in records if r.cell.task == task and r.cell.row_name == name
                   and r.cell.approximator == row.approximator),
                  key=lambda r: r.cell.seed)


def seed_values(records: Sequence[MetricRecord], row: BoardRow, split: str | None,
                name: str, task: str | None = None) -> dict[int, NDArray[np.float64]]:
    """Per seed, the per-case values of metric ``name`` on ``split`` of ``row``'s
    configuration (only finite values; seeds without per-case values left out)."""
    out: dict[int, NDArray[np.float64]] = {}
    for r in row_records(records, row, task):
        if r.metric.name == name and r.metric.split == split and r.metric.per_case:
            values = np.asarray(r.metric.per_case.values(), dtype=np.float64)
            out[r.cell.seed] = values[np.isfinite(values)]
    return out


def _provenance(records: Sequence[MetricRecord], row: BoardRow) -> list[MetricRecord]:
    name = _row_name(row)
    return [r for r in records if r.cell.row_name == name
            and r.cell.approximator == row.approximator]


def epochs_of(records: Sequence[MetricRecord], row: BoardRow) -> tuple[int | None, str | None]:
    """The epochs ``row`` trained (None: not said) and its budget preset: from what ran
    (the records' options in force), else the row's configuration, else its options."""
    epochs: Any = None
    budget: Any = None
    for r in _provenance(records, row):
        ran = r.provenance.options_in_force or {}
        epochs = ran.get("epochs", epochs)
        budget = r.provenance.options.get("budget", budget)
    if epochs is None:
        epochs = row.configuration.get("epochs", row.options.get("epochs"))
    if budget is None:
        budget = row.configuration.get("budget", row.options.get("budget"))
    return (int(epochs) if isinstance(epochs, int | float) else None,
            str(budget) if budget is not None else None)


def _key_inputs(records: Sequence[MetricRecord], row: BoardRow) -> Mapping[str, Any]:
    for r in _provenance(records, row):
        if r.provenance.key_inputs is not None:
            return r.provenance.key_inputs
    return {}


def train_split_of(records: Sequence[MetricRecord], row: BoardRow) -> str | None:
    """The split ``row`` fitted on when it is not the suite's own (``train_split`` of its
    configuration), else None."""
    split = _key_inputs(records, row).get("train_split")
    return str(split) if split is not None else None


def _suite_of(records: Sequence[MetricRecord], suite: Suite | None) -> tuple[Suite | None, str]:
    """The suite that defines the records' splits: ``suite`` when given, else the shipped
    suite of the records' name; and how it was found."""
    if suite is not None:
        return suite, "the suite's configuration"
    names = {r.cell.suite for r in records}
    if len(names) == 1 and (name := next(iter(names))) in shipped_suites():
        return load_suite(name), f"the shipped suite {name!r}"
    return None, ""


def train_size_of(records: Sequence[MetricRecord], row: BoardRow, suite: Suite | None
                  ) -> tuple[int | None, str]:
    """How many training examples ``row`` fitted on, and where that number was read:
    its configuration's ``train_size`` (records), else the size of its train split in
    the suite's configuration (``suite``, else the shipped suite of the records' name,
    when it lists the row's configuration with the same train split). None: not said."""
    inputs = _key_inputs(records, row)
    if inputs.get("train_size") is not None:
        return int(inputs["train_size"]), "the configuration's train_size"
    found, where = _suite_of(_provenance(records, row), suite)
    if found is None:
        return None, ""
    split = inputs.get("train_split")
    label = _row_name(row)
    specs = [c for c in found.configurations() if str(c.label) == label
             and c.name == row.approximator]
    if not specs or specs[0].train_split != split:
        return None, ""
    if specs[0].train_size is not None:
        return specs[0].train_size, where
    name = split if split is not None else found.dataset.train_split
    spec = found.dataset.splits.get(str(name)) if name is not None else None
    if spec is None or spec.size is None:
        return None, ""
    return spec.size, f"split {name}'s size in {where}"


def paper_rows(rows: Sequence[BoardRow], task: str) -> tuple[list[BoardRow], list[BoardRow]]:
    """The rows of ``task`` that stand for the paper's family-trained FNO: the primary
    ones (the paper-protocol row when the board has it, else lsbench's own fno rows) and
    the secondary ones (lsbench's fno rows beside a paper-protocol row)."""
    on_task = sorted((r for r in rows if r.task == task), key=row_title)
    paper = [r for r in on_task if r.label == PAPER_FNO_LABEL]
    fno = [r for r in on_task if r.approximator == "fno"]
    return (paper, fno) if paper else (fno, [])


def binomial_test(hits: int, n: int, share: float) -> OneSided:
    """Exact binomial test of "at least ``share`` of the ``n`` cases are hits" on
    ``hits`` hits (:func:`scipy.stats.binomtest`)."""
    return OneSided(p_holds=float(stats.binomtest(hits, n, share, alternative="greater").pvalue),
                p_fails=float(stats.binomtest(hits, n, share, alternative="less").pvalue))


def mean_test(values: NDArray[np.float64], bound: float) -> OneSided:
    """One-sample t-tests of "the mean of ``values`` is at most ``bound``"
    (:func:`scipy.stats.ttest_1samp`); a constant sample is decided exactly."""
    if values.size < 2 or np.ptp(values) == 0:
        holds = float(values.mean()) <= bound
        return OneSided(p_holds=0.0 if holds else 1.0, p_fails=1.0 if holds else 0.0)
    return OneSided(
        p_holds=float(stats.ttest_1samp(values, bound, alternative="less").pvalue),
        p_fails=float(stats.ttest_1samp(values, bound, alternative="greater").pvalue))


def iut(tests: Sequence[OneSided]) -> OneSided:
    """One test over several seeds, each a trained model: the claim holds (fails) when it
    holds (fails) on every seed, so each p-value is the largest of the seeds'
    (an intersection-union test: valid at the level of each without correction)."""
    return OneSided(p_holds=max(t.p_holds for t in tests), p_fails=max(t.p_fails for t in tests))
