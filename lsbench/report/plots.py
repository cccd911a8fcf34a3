"""Leaderboard figures, drawn from stored records with matplotlib's Agg backend.

Each function takes the latest records of one suite and a PNG path, draws only
what the records hold, and returns whether it wrote a figure. The files are
reproducible: inputs are sorted, text a plugin supplies is never parsed as mathtext
(a name with ``$`` is shown as it is), and the PNG carries no software or date metadata.

- :func:`pareto_figure`: test max |e| against batch-1 latency, with the Pareto front;
- :func:`ecdf_figure`: COCO-style fraction of cases solved to precision ε;
- :func:`delta_figure`: the closed loop's per-plant offset against δ = |e1| + |e2| and
  against |e1 − e2|, with the theorem's μ_c(δ) and the fitted slopes;
- :func:`trajectory_figure`: closed-loop x1, x2 and u over time for one plant (the
  reference's trajectory against each approximator's, like the paper's Figure 5);
- :func:`lipschitz_figure`: distribution of empirical Lipschitz quotients against
  Theorem 1's constant;
- :func:`rank_figure`: each task's rank intervals (the groups of the paired tests of
  :mod:`lsbench.report.stats`), one panel per task with tested ranks.

Axis labels of metrics are their tasks' declarations (titles and units,
:func:`lsbench.report.format.metric_label`), handed in as ``declarations`` (task name
to its declared metrics) by the figures that label a metric.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from lsbench.components import Declarations
from lsbench.report.format import metric_label, metric_spec, unit_suffix
from lsbench.storage.records import MetricRecord, Record

if TYPE_CHECKING:
    from lsbench.report.configuration import OptionInfo

__all__ = [
    "DELTA_METRIC",
    "MU_C_METRIC",
    "TRAJECTORY_METRIC",
    "delta_figure",
    "ecdf_figure",
    "lipschitz_figure",
    "pareto_figure",
    "rank_figure",
    "trajectory_figure",
]

# Conventions for tasks that report curves (the metric's series):
# closed-loop: metric "trajectory", split naming the plant, series t, x1, x2, u;
# lipschitz: any metric whose series has "quotient" (raw, or quantiles at levels "q")
# and optionally "exact" (the exact operator on the same pairs); metric "L1".
TRAJECTORY_METRIC = "trajectory"
_STYLE: dict[str, Any] = {
    "font.family": "DejaVu Sans",
    "font.size": 9,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "figure.dpi": 100,
    "savefig.dpi": 100,
}
_REFERENCE = {"color": "black", "linewidth": 2.2, "linestyle": "--", "zorder": 5}


@contextmanager
def _figure(path: Path, *shape: int, size: tuple[float, float]) -> Iterator[Any]:
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    with matplotlib.rc_context(_STYLE):  # type: ignore[arg-type]
        fig, axes = plt.subplots(*shape, figsize=size, squeeze=False, layout="constrained")
        try:
            yield fig, axes
            path.parent.mkdir(parents=True, exist_ok=True)
            fig.savefig(path, format="png", metadata={"Software": None})
        finally:
            plt.close(fig)


def _legend(ax: Any, **kwargs: Any) -> None:
    legend = ax.legend(**kwargs)
    for text in legend.get_texts():
        text.set_parse_math(False)


def _colors(records: Sequence[Record]) -> dict[str, Any]:
    """One colour per approximator, the same in every figure of a suite; black for the
    reference."""
    import matplotlib

    cmap = matplotlib.colormaps["tab10"]
    palette = [cmap(i) for i in range(cmap.N)]
    names = sorted({r.cell.row_name for r in records if not r.cell.reference})
    colors: dict[str, Any] = {n: palette[i % len(palette)] for i, n in enumerate(names)}
    colors.update({r.cell.row_name: "black" for r in records if r.cell.reference})
    return colors


def _ok(records: Sequence[Record]) -> list[MetricRecord]:
    return sorted((r for r in records if isinstance(r, MetricRecord)),
                  key=lambda r: (r.cell.row_name, r.cell.seed, r.metric.column))


def _first_seed(records: list[MetricRecord]) -> list[MetricRecord]:
    """Curves are drawn for each approximator's lowest stored seed."""
    lowest: dict[str, int] = {}
    for r in records:
        lowest[r.cell.row_name] = min(lowest.get(r.cell.row_name, r.cell.seed),
                                          r.cell.seed)
    return [r for r in records if r.cell.seed == lowest[r.cell.row_name]]


def _mean(records: list[MetricRecord], task: str, column: str) -> dict[str, float]:
    values: dict[str, list[float]] = defaultdict(list)
    for r in records:
        if r.cell.task == task and r.metric.column == column:
            values[r.cell.row_name].append(r.metric.value)
    return {name: sum(v) / len(v) for name, v in sorted(values.items())}


def _references(records: list[MetricRecord]) -> set[str]:
    return {r.cell.row_name for r in records if r.cell.reference}


def pareto_figure(records: Sequence[Record], path: Path, declarations: Declarations, *,
                  split: str = "test") -> bool:
    """Accuracy against cost: mean test max |e| vs median batch-1 latency, log–log.

    Squares mark the reference, triangles learned approximators, circles numeric ones;
    the legend beside the axes names each point. The approximators on the Pareto front
    (no other is both faster and more accurate; the exact reference aside) are joined
    by a dashed step line. Written only when both tasks have results.
    """
    ok = _ok(records)
    error = _mean(ok, "accuracy", f"{split}/max_abs")
    latency = _mean(ok, "cost", "latency_batch1_s")
    names = sorted(set(error) & set(latency))
    if not names:
        return False
    references = _references(ok)
    colors = _colors(records)
    kinds = {r.cell.row_name: r.cell.approximator_kind for r in ok}
    floor = 1e-17  # exact estimates have |e| = 0, which a log axis cannot show
    points = sorted((latency[n], max(error[n], floor), n) for n in names)
    # The front of the approximators: the exact reference would dominate every point and
    # leave a front of one point, which draws no line.
    front, best = [], float("inf")
    for x, y, n in points:
        if n not in references and y < best:
            front.append((x, y))
            best = y
    with _figure(path, 1, 1, size=(7.6, 4.4)) as (_, axes):
        ax = axes[0][0]
        # Named in a legend beside the axes, not by labels at the points: points of
        # close cost and accuracy would print their names over each other.
        for x, y, n in points:
            marker = "s" if n in references else ("^" if kinds[n] == "learned" else "o")
            ax.scatter([x], [y], s=40, color=colors[n], marker=marker, zorder=3,
                       label=f"{n} (|e| = 0)" if y <= floor else n)
        ax.step([p[0] for p in front], [p[1] for p in front], where="post", color="grey",
                linestyle="--", linewidth=1.5, label="Pareto front (reference aside)", zorder=2)
        ax.margins(x=0.2, y=0.1)
        ax.set(xscale="log", yscale="log",
               xlabel=metric_label(declarations.get("cost", ()), "latency_batch1_s"),
               ylabel=metric_label(declarations.get("accuracy", ()), "max_abs", split=split),
               title="Accuracy against cost")
        _legend(ax, loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8,
                borderaxespad=0.0)
    return True


def ecdf_figure(records: Sequence[Record], path: Path, declarations: Declarations, *,
                split: str = "test") -> bool:
    """Fraction of cases with |e| <= ε against ε, one curve per approximator."""
    curves = [r for r in _first_seed(_ok(records))
              if r.cell.task == "accuracy" and r.metric.column == f"{split}/ecdf_abs_error"
              and r.metric.series]
    if not curves:
        return False
    references = _references(curves)
    colors = _colors(records)
    with _figure(path, 1, 1, size=(6.4, 4.4)) as (_, axes):
        ax = axes[0][0]
        for r in curves:
            assert r.metric.series is not None
            style = (_REFERENCE if r.cell.row_name in references
                     else {"linewidth": 1.4, "color": colors[r.cell.row_name]})
            ax.step(r.metric.series["eps"], r.metric.series["fraction"], where="post",
                    label=r.cell.row_name, **style)
        error = metric_spec(declarations.get("accuracy", ()), "max_abs")
        ax.set(xscale="log", ylim=(-0.02, 1.02),
               xlabel="precision ε" + unit_suffix(error.unit if error else None),
               ylabel="fraction of cases with |e| ≤ ε", title=f"ECDF of |e| on {split}")
        _legend(ax, loc="best", fontsize=7)
    return True


def trajectory_figure(records: Sequence[Record], path: Path) -> bool:
    """x1, x2 and u over time for the first plant that has trajectories."""
    traces = [r for r in _first_seed(_ok(records)) if r.metric.name == TRAJECTORY_METRIC
              and r.metric.series and {"t", "x1", "x2", "u"} <= set(r.metric.series)]
    if not traces:
        return False
    plant = min(r.metric.split or "" for r in traces)
    traces = [r for r in traces if (r.metric.split or "") == plant]
    references = _references(traces)
    colors = _colors(records)
    with _figure(path, 1, 3, size=(11.0, 3.6)) as (fig, axes):
        for ax, key, label in zip(axes[0], ("x1", "x2", "u"),
                                  ("x1(t)", "x2(t)", "dilution u(t)"), strict=True):
            for r in traces:
                assert r.metric.series is not None
                style = (_REFERENCE if r.cell.row_name in references
                         else {"linewidth": 1.2, "color": colors[r.cell.row_name]})
                ax.plot(r.metric.series["t"], r.metric.series[key], label=r.cell.row_name,
                        **style)
            ax.set(xlabel="t", ylabel=label)
        _legend(axes[0][0], loc="best", fontsize=7)
        fig.suptitle(f"Closed loop, {plant or 'plant'}: reference against each approximator",
                     parse_math=False)
    return True


# Closed loop, split "delta": one point per plant, and the theorem's μ_c on a δ grid.
DELTA_METRIC, MU_C_METRIC = "delta_effect", "mu_c_curve"
_DELTA_PANELS = (("delta", "slope_delta", "δ = |e1| + |e2|"),
                 ("e_diff", "slope_ediff", "|e1 − e2|"))


def _positive(xs: Sequence[float], ys: Sequence[float]) -> tuple[list[float], list[float]]:
    """The points a log–log axis can show (both coordinates > 0)."""
    kept = [(x, y) for x, y in zip(xs, ys, strict=True) if x > 0 and y > 0]
    return [x for x, _ in kept], [y for _, y in kept]


def mu_c_curve(ok: list[MetricRecord]) -> dict[str, tuple[float, ...]] | None:
    """The ``mu_c_curve`` series of the reference's row, else of the first that has one."""
    curves = sorted((r for r in ok if r.cell.task == "closed-loop"
                     and r.metric.name == MU_C_METRIC and r.metric.series
                     and {"delta", "mu_c"} <= set(r.metric.series)),
                    key=lambda r: (not r.cell.reference, r.cell.row_name))
    return curves[0].metric.series if curves else None


def delta_figure(records: Sequence[Record], path: Path) -> bool:
    """The closed loop's offset against the approximator's errors, per plant (practical
    stability, Theorem 2, thm-spas, with δ = |e1| + |e2|): two log–log panels, the
    per-plant offset (the
    tail of r(η) under the approximate controller minus the exact one's, 1/time) against
    δ_i = |e1| + |e2| (left) and against |e1 − e2| (right), one colour per approximator
    row (the reference has δ = 0 and is left out), each with its least-squares slope
    through 0 (``slope_delta``, ``slope_ediff``) drawn and named in the legend. The left
    panel overlays the theorem's μ_c(δ) on the default plant (``mu_c_curve``) and, dotted,
    the offset predicted there from the closed-loop equilibrium. Points with a
    coordinate <= 0 cannot be drawn on a log axis and are left out."""
    ok = _first_seed(_ok(records))
    points = [r for r in ok if r.cell.task == "closed-loop" and not r.cell.reference
              and r.metric.name == DELTA_METRIC and r.metric.series
              and {"delta", "e_diff", "offset"} <= set(r.metric.series)]
    if not any(_positive(r.metric.series["delta"], r.metric.series["offset"])[0]
               for r in points if r.metric.series):
        return False
    slopes = {key: _mean(_ok(records), "closed-loop", f"delta/{key}")
              for _, key, _ in _DELTA_PANELS}
    colors = _colors(records)
    curve = mu_c_curve(ok)
    with _figure(path, 1, 2, size=(11.0, 4.4)) as (fig, axes):
        for ax, (x_key, slope_key, label) in zip(axes[0], _DELTA_PANELS, strict=True):
            for r in points:
                series = r.metric.series
                assert series is not None
                xs, ys = _positive(series[x_key], series["offset"])
                name = r.cell.row_name
                slope = slopes[slope_key].get(name)
                ax.scatter(xs, ys, s=14, color=colors[name], alpha=0.8, zorder=3,
                           label=name if slope is None else f"{name} (slope {slope:.3g})")
                if slope is not None and slope > 0 and xs:
                    ends = [min(xs), max(xs)]
                    ax.plot(ends, [slope * x for x in ends], color=colors[name],
                            linewidth=1.0, zorder=2)
            if x_key == "delta" and curve is not None:
                xs, ys = _positive(curve["delta"], curve["mu_c"])
                ax.plot(xs, ys, label="μ_c(δ) of Theorem 2 (default plant)", **_REFERENCE)
                if "offset" in curve:
                    xs, ys = _positive(curve["delta"], curve["offset"])
                    ax.plot(xs, ys, color="grey", linestyle=":", linewidth=1.6,
                            label="predicted offset (default plant)")
            ax.set(xscale="log", yscale="log", xlabel=f"{label} (1/time)",
                   ylabel="offset: tail r(η), approximate − exact (1/time)",
                   title=f"offset against {label}")
            _legend(ax, loc="best", fontsize=7)
        fig.suptitle("Closed loop: offset per plant against the approximation error",
                     parse_math=False)
    return True


def _distribution(series: dict[str, tuple[float, ...]], key: str
                  ) -> tuple[list[float], list[float]] | None:
    """(values, cumulative levels) of a quotient sample or of its quantiles ``q``."""
    values = list(series.get(key, ()))
    if not values:
        return None
    if "q" in series:
        pairs = sorted(zip(values, series["q"], strict=True))
        return [v for v, _ in pairs], [q for _, q in pairs]
    ordered = sorted(values)
    return ordered, [(i + 1) / len(ordered) for i in range(len(ordered))]


_RATIO_METRIC = "sensitivity_ratio"


def _ratio_figure(ok: list[MetricRecord], path: Path) -> bool:
    """One panel per split: the ECDF of per-pair q̂/q (kind ``median`` of
    ``sensitivity_ratio``) of every contestant, 1 (G_LS's own) marked."""
    samples = [r for r in ok if r.cell.task == "lipschitz" and r.metric.name == _RATIO_METRIC
               and r.metric.per_case is not None and not r.cell.reference]
    if not samples:
        return False
    splits = sorted({r.metric.split or "" for r in samples})
    colors = _colors(ok)
    with _figure(path, 1, len(splits), size=(5.2 * len(splits), 4.2)) as (_, axes):
        for ax, split in zip(axes[0], splits, strict=True):
            for r in (r for r in samples if (r.metric.split or "") == split):
                assert r.metric.per_case is not None
                values = np.sort(r.metric.per_case.values())
                values = values[np.isfinite(values) & (values > 0)]
                if not values.size:
                    continue
                ax.step(values, np.arange(1, values.size + 1) / values.size, where="post",
                        linewidth=1.4, color=colors[r.cell.row_name], label=r.cell.row_name)
            ax.axvline(1.0, label="1: as sensitive as G_LS", **_REFERENCE)
            ax.set(xscale="log", ylim=(-0.02, 1.02), xlabel="q̂ / q per pair",
                   ylabel="fraction of pairs", title=f"sensitivity ratio, {split or 'pairs'}")
            _legend(ax, loc="best", fontsize=7)
    return True


def lipschitz_figure(records: Sequence[Record], path: Path) -> bool:
    """The Lipschitz task's figure: per split, the distribution over pairs of the
    sensitivity ratio q̂/q (the approximator's difference quotient over the exact
    operator's on the same pair; 1 marked), from the per-pair values of
    ``sensitivity_ratio``. Records from before it (per-pair quotients in a series
    ``quotient``) draw the quotients' distribution, with the exact operator's and
    Theorem 1's ``L1``."""
    ok = _first_seed(_ok(records))
    if _ratio_figure(ok, path):
        return True
    samples = [r for r in ok if r.cell.task == "lipschitz" and r.metric.series
               and "quotient" in r.metric.series]
    if not samples:
        return False
    bounds = sorted({r.metric.value for r in ok if r.cell.task == "lipschitz"
                     and r.metric.name == "L1"})
    colors = _colors(records)
    with _figure(path, 1, 1, size=(6.4, 4.4)) as (_, axes):
        ax = axes[0][0]
        exact_drawn = False
        for r in samples:
            assert r.metric.series is not None
            curve = _distribution(r.metric.series, "quotient")
            if curve is not None:
                ax.step(*curve, where="post", linewidth=1.4, color=colors[r.cell.row_name],
                        label=f"{r.cell.row_name} ({r.metric.split or 'pairs'})")
            exact = _distribution(r.metric.series, "exact")
            if exact is not None and not exact_drawn:
                ax.step(*exact, where="post", label="exact operator", **_REFERENCE)
                exact_drawn = True
        for bound in bounds[:1]:
            ax.axvline(bound, color="red", linewidth=1.2, linestyle=":",
                       label=f"L1 = {bound:.3g} (Theorem 1)")
        ax.set(xscale="log", ylim=(-0.02, 1.02), xlabel="|ΔG| / distance of the pair",
               ylabel="fraction of pairs", title="Empirical Lipschitz quotients")
        _legend(ax, loc="best", fontsize=7)
    return True


def _rank_label(row: Any) -> str:
    """A row's name on the rank figure: as the boards write it, the options it set away
    from the defaults (``non-default: epochs=8``) on lines of their own below the name."""
    import textwrap

    from lsbench.report.configuration import changed_note
    from lsbench.report.leaderboard import row_title

    title = row_title(row)
    note = changed_note(title, row.changed)
    return f"{title}\n" + textwrap.fill(f"({note})", 30) if note else title


def rank_figure(records: Sequence[Record], path: Path, declarations: Declarations, *,
                approximators: Mapping[str, OptionInfo] | None = None) -> bool:
    """Rank intervals per task: a bar from each contestant's best to worst rank; bars
    that overlap are not separated by the paired tests (Holm, α = 0.05). ``approximators``
    (:func:`lsbench.report.configuration.option_info` of the registry) marks a row's
    non-default options beside its name, as the boards do."""
    from lsbench.report.leaderboard import board_rows, ranking_test

    rows = [r for r in board_rows(records, declarations, approximators=approximators)
            if r.rank_test]
    tests = {t: ranking_test([r for r in rows if r.task == t], t, declarations)
             for t in {r.task for r in rows}}
    tasks = sorted(t for t, spec in tests.items() if spec is not None)
    rows = [r for r in rows if r.task in tasks]
    if not tasks:
        return False
    colors = _colors(records)
    names = {id(r): _rank_label(r) for r in rows}
    # Room for the names: a row per line of each, the axes widened for the longest line.
    lines = max(sum(names[id(r)].count("\n") + 1 for r in rows if r.task == t) for t in tasks)
    longest = max(len(line) for name in names.values() for line in name.splitlines())
    height = max(2.0, 0.32 * lines + 1.0)
    width = 4.2 + 0.07 * max(0, longest - 20)
    with _figure(path, 1, len(tasks), size=(width * len(tasks), height)) as (_, axes):
        for ax, task in zip(axes[0], tasks, strict=True):
            group = [r for r in rows if r.task == task]
            count = len(group)
            for y, row in enumerate(reversed(group)):
                best, _, worst = (row.rank_group or "").partition("–")
                lo, hi = int(best), int(worst or best)
                # Padded so that a single rank still shows as a bar.
                color = colors.get(row.label or row.approximator, "grey")
                ax.plot([lo - 0.2, hi + 0.2], [y, y], color=color, linewidth=6,
                        solid_capstyle="butt")
            labels = [names[id(r)] for r in reversed(group)]
            ax.set_yticks(range(count), labels)
            for tick in ax.get_yticklabels():
                tick.set_parse_math(False)
            ax.set_xlim(0.5, count + 0.5)
            ax.set_xticks(range(1, count + 1))
            ax.set_xlabel("rank (1 = best)")
            spec = tests[task]
            assert spec is not None
            how = spec.description.replace(" on ", "\non ", 1)
            title = ax.set_title(f"{task}: {how}", fontsize=8)
            title.set_parse_math(False)
    return True
