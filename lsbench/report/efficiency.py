"""Data efficiency: the test MAE of each learned approximator against its training size.

A suite measures it by listing an approximator several times with ``train_size`` set
(the shipped ``data-efficiency`` suite: N_train = 250 … 4,000). :func:`efficiency_points`
reads the accuracy records, one point per configuration: N_train (from the cell's key
inputs), the test MAE recomputed from the per-case |e| and its 95 % bootstrap interval
(:func:`lsbench.report.stats.bootstrap_interval`). :func:`efficiency_fits` fits
``log MAE = log C + s log N`` per approximator (``scipy.stats.linregress``), with the
slope's 95 % interval from its standard error and Student's t: ``s = −1/2`` is the
Monte Carlo rate, ``s = 0`` no gain from more data. Units: MAE in 1/time (|ζ̂ − ζ|).
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy import stats as scipy_stats

from lsbench.report import stats
from lsbench.report.plots import _figure, _legend
from lsbench.storage.records import MetricRecord, Record

__all__ = ["EfficiencyFit", "EfficiencyPoint", "efficiency_drawn", "efficiency_figure",
           "efficiency_findings", "efficiency_fits", "efficiency_points", "efficiency_table"]

_COLUMN = "test/mae"


@dataclass(frozen=True)
class EfficiencyPoint:
    """One configuration: its approximator, row name, N_train and test MAE [lo, hi]."""

    approximator: str
    row: str
    train_size: int
    mae: float
    lo: float
    hi: float


@dataclass(frozen=True)
class EfficiencyFit:
    """``log MAE = intercept + slope log N`` over ``points`` sizes; slope's 95 % interval."""

    approximator: str
    slope: float
    lo: float
    hi: float
    points: int


def efficiency_points(records: Sequence[Record]) -> list[EfficiencyPoint]:
    """Points of every learned configuration whose cell sets ``train_size``, sorted by
    approximator and N (seeds of one configuration pooled, as the boards do), for the
    approximators swept over at least two sizes: one size alone (a row trained on a
    subset, as the paper's protocol is) is no curve."""
    arrays: dict[tuple[str, str, int], list[np.ndarray]] = defaultdict(list)
    for r in records:
        if not (isinstance(r, MetricRecord) and r.cell.task == "accuracy"
                and r.metric.column == _COLUMN and r.metric.per_case is not None):
            continue
        size = (r.provenance.key_inputs or {}).get("train_size")
        if isinstance(size, int) and r.cell.approximator_kind == "learned":
            arrays[(r.cell.approximator, r.cell.row_name, size)].append(r.metric.per_case.values())
    out = []
    for (name, row, size), values in sorted(arrays.items(), key=lambda kv: (kv[0][0], kv[0][2])):
        ci = stats.bootstrap_interval(values, "mean")
        out.append(EfficiencyPoint(name, row, size, ci.estimate, ci.lo, ci.hi))
    sizes: dict[str, set[int]] = defaultdict(set)
    for point in out:
        sizes[point.approximator].add(point.train_size)
    return [p for p in out if len(sizes[p.approximator]) >= 2]


def efficiency_fits(points: Sequence[EfficiencyPoint]) -> list[EfficiencyFit]:
    """The log–log slope of MAE on N per approximator with at least three sizes."""
    by_name: dict[str, list[EfficiencyPoint]] = defaultdict(list)
    for p in points:
        if p.mae > 0:
            by_name[p.approximator].append(p)
    fits = []
    for name, group in sorted(by_name.items()):
        if len({p.train_size for p in group}) < 3:
            continue
        x = np.log([p.train_size for p in group])
        y = np.log([p.mae for p in group])
        fit = scipy_stats.linregress(x, y)
        half = float(scipy_stats.t.ppf(0.975, len(group) - 2) * fit.stderr)
        fits.append(EfficiencyFit(name, float(fit.slope), float(fit.slope) - half,
                                  float(fit.slope) + half, len(group)))
    return fits


def efficiency_findings(records: Sequence[Record]) -> list[str]:
    """One sentence per approximator with a fitted slope: how its test MAE scales with
    N_train, the slope's interval and the sizes it spans."""
    points = efficiency_points(records)
    out = []
    for fit in efficiency_fits(points):
        mine = [p for p in points if p.approximator == fit.approximator]
        sizes = sorted(p.train_size for p in mine)
        first, last = (next(p for p in mine if p.train_size == n) for n in (sizes[0], sizes[-1]))
        out.append(f"Data efficiency, {fit.approximator}: test MAE ∝ N_train^s with s = "
                   f"{fit.slope:.2f} [{fit.lo:.2f}, {fit.hi:.2f}] over N_train = "
                   f"{sizes[0]:,} … {sizes[-1]:,} (MAE {first.mae:.3g} → {last.mae:.3g}; "
                   "s = −0.5 is the Monte Carlo rate, 0 no gain from more data)")
    return out


def efficiency_table(points: Sequence[EfficiencyPoint]) -> str:
    """A Markdown table: per approximator, MAE [lo, hi] at each N and the fitted slope."""
    if not points:
        return ""
    sizes = sorted({p.train_size for p in points})
    fits = {f.approximator: f for f in efficiency_fits(points)}
    head = ["approximator", *(f"N = {n:,}" for n in sizes), "slope of log MAE on log N"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name in sorted({p.approximator for p in points}):
        cells = {p.train_size: f"{p.mae:.3g} [{p.lo:.3g}, {p.hi:.3g}]" for p in points
                 if p.approximator == name}
        fit = fits.get(name)
        slope = f"{fit.slope:.2f} [{fit.lo:.2f}, {fit.hi:.2f}]" if fit else "–"
        lines.append("| " + " | ".join([name, *(cells.get(n, "–") for n in sizes), slope])
                     + " |")
    return "\n".join(lines)


def efficiency_figure(records: Sequence[Record], path: Path) -> Path | None:
    """Test MAE against N_train, log–log, with 95 % intervals and the fitted slopes in the
    legend; ``None`` (nothing written) when no configuration sets ``train_size``."""
    points = efficiency_points(records)
    if not points:
        return None
    import matplotlib

    fits = {f.approximator: f for f in efficiency_fits(points)}
    names = sorted({p.approximator for p in points})
    cmap = matplotlib.colormaps["tab10"]
    with _figure(path, 1, 1, size=(6.4, 4.4)) as (_, axes):
        ax = axes[0][0]
        for i, name in enumerate(names):
            mine = [p for p in points if p.approximator == name]
            n = np.array([p.train_size for p in mine], dtype=float)
            mae = np.array([p.mae for p in mine])
            err = np.array([[p.mae - p.lo for p in mine], [p.hi - p.mae for p in mine]])
            fit = fits.get(name)
            label = name if fit is None else f"{name} (slope {fit.slope:.2f})"
            ax.errorbar(n, mae, yerr=np.maximum(err, 0.0), marker="o", capsize=3,
                        color=cmap(i % cmap.N), label=label)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("training families N_train")
        ax.set_ylabel("test MAE (1/time)")
        ax.set_title("data efficiency: test MAE against N_train (95 % intervals)")
        _legend(ax, fontsize=8)
    return path


def efficiency_drawn(records: Sequence[Record], path: Path, _: object = None) -> bool:
    """:func:`efficiency_figure` as a publish figure: whether it drew one."""
    return efficiency_figure(records, path) is not None
