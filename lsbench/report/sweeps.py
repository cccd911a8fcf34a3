"""The sweep figure: an accuracy metric against the option a suite sweeps.

A *sweep* is one approximator listed with several configurations (board rows) that
differ in options (``grid`` or repeated entries of a suite). For each swept
approximator, the figure plots the mean over seeds of the test MAE and max |e| (in
1/time, log scale) against the first numeric option that varies, one point per
configuration. The configurations also appear one by one on the accuracy–cost Pareto
plot (:func:`lsbench.report.plots.pareto_figure`), which draws board rows.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from lsbench.components import Declarations
from lsbench.report.format import metric_spec, unit_suffix
from lsbench.report.plots import _figure, _legend
from lsbench.storage.records import MetricRecord, Record

__all__ = ["sweep_figure", "sweeps"]

_METRICS = ("mae", "max_abs")  # accuracy metrics; titles and unit as the task declares


def sweeps(records: Sequence[Record]) -> dict[str, tuple[str, dict[str, float]]]:
    """Swept approximators: name -> (the varying numeric option, {row: option value})."""
    options: dict[str, dict[str, dict[str, Any]]] = defaultdict(dict)
    for r in records:
        if isinstance(r, MetricRecord) and r.cell.task == "accuracy":
            options[r.cell.approximator][r.cell.row_name] = r.provenance.options
    out = {}
    for name, rows in sorted(options.items()):
        if len(rows) < 2:
            continue
        keys = sorted({key for o in rows.values() for key in o} - {"seed"})
        for key in keys:
            values = {row: o.get(key) for row, o in rows.items()}
            numeric = all(isinstance(v, int | float) and not isinstance(v, bool)
                          for v in values.values())
            if numeric and len(set(values.values())) > 1:
                out[name] = (key, {row: float(v) for row, v in values.items()})  # type: ignore[arg-type]
                break
    return out


def sweep_figure(records: Sequence[Record], path: Path, declarations: Declarations, *,
                 split: str = "test") -> bool:
    """One panel per swept approximator: MAE and max |e| on ``split`` against the option,
    titled as the accuracy task declares them in ``declarations``."""
    found = sweeps(records)
    if not found:
        return False
    means: dict[tuple[str, str], list[float]] = defaultdict(list)
    for r in records:
        if isinstance(r, MetricRecord) and r.cell.task == "accuracy" and r.metric.split == split:
            means[(r.cell.row_name, r.metric.name)].append(r.metric.value)
    floor = 1e-17  # an exact estimate has |e| = 0, which a log axis cannot show
    specs = {m: metric_spec(declarations.get("accuracy", ()), m) for m in _METRICS}
    unit = unit_suffix(specs["mae"].unit if specs["mae"] else None)
    with _figure(path, 1, len(found), size=(4.4 * len(found), 3.6)) as (_, axes):
        for ax, (name, (key, values)) in zip(axes[0], found.items(), strict=True):
            rows = sorted(values, key=lambda row: values[row])
            for metric in _METRICS:
                spec = specs[metric]
                title = spec.title if spec is not None else metric
                ys = [max(sum(v) / len(v), floor) if (v := means.get((row, metric))) else
                      float("nan") for row in rows]
                ax.plot([values[row] for row in rows], ys, marker="o", label=title)
            ax.set(yscale="log", xlabel=key, ylabel=f"error on {split}{unit}",
                   title=f"{name}: sweep over {key}")
            _legend(ax, loc="best")
    return True
