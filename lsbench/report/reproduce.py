"""Comparing a reproduction with the published board, within declared tolerances.

Each published metric record is matched to the reproduced one by (task, row label, seed,
metric name, split) and compared as its task declares (a
:class:`~lsbench.components.Tolerance`, read from the task's declared metrics by
:func:`~lsbench.components.metric_tolerance`): the value, and, where the record carries
one, its per-case array (:class:`~lsbench.components.PerCase`), case by case, of the
same kind and count. One :class:`Check` per compared record and array;
:func:`summarise` folds them into one :class:`MetricRow` per task × metric (× per-case
kind): the largest deviation relative to its tolerance, that tolerance, and whether every
value is within it. Series (ECDF curves, trajectories) are drawn from the same values
and are not compared.

:func:`machines` says where the board was made and where it is reproduced: every
field each record's :class:`~lsbench.storage.provenance.Environment` holds, and, for
this process, what decides its bits that the environment may not record (the JIT, the
SIMD targets, torch's CPU capability, thread counts, the variables that steer them).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from lsbench.components import Metric, MetricSpec, PerCase, Tolerance, metric_tolerance
from lsbench.render import Field, Table
from lsbench.report.format import format_value
from lsbench.storage.records import MetricRecord, Record

__all__ = ["Check", "MetricRow", "compare", "comparison_table", "machine_table",
           "machines", "summarise"]

# (task, row label, seed, metric name, split)
MetricId = tuple[str, str, int, str, str | None]


@dataclass(frozen=True)
class Check:
    """One compared value or per-case array of one record.

    ``kind`` is ``"value"`` or the per-case kind; ``deviation`` the largest ``|x − p|``
    (in the metric's unit), ``allowed`` the tolerance at that value (:class:`Tolerance`);
    ``beyond`` counts the values past their tolerance (NaN where a NaN should not be,
    or the reverse, included) and ``allowed_beyond`` those a ``flips`` rule admits;
    ``count`` the values compared; ``problem`` a reason it could not be compared
    (missing, another per-case kind or count).
    """

    task: str
    metric: str
    kind: str
    row: str
    seed: int
    split: str | None
    deviation: float
    allowed: float
    judged: bool
    count: int = 1
    beyond: int = 0
    allowed_beyond: int = 0
    problem: str = ""
    why: str = ""

    @property
    def ok(self) -> bool:
        return not self.judged or (not self.problem and self.beyond <= self.allowed_beyond)

    @property
    def ratio(self) -> float:
        """``deviation / allowed`` (0 when both are 0, inf past a zero tolerance)."""
        if self.problem:
            return math.inf
        if self.deviation == 0.0:
            return 0.0
        return self.deviation / self.allowed if self.allowed > 0 else math.inf

    @property
    def where(self) -> str:
        return " · ".join([self.row, f"seed {self.seed}", *([self.split] if self.split else [])])

    def record(self) -> dict[str, Any]:
        """JSON-ready fields (an infinite deviation, of a value not compared, as None)."""
        return {"task": self.task, "metric": self.metric, "kind": self.kind,
                "approximator": self.row, "seed": self.seed, "split": self.split,
                "deviation": _finite_or_none(self.deviation), "allowed": self.allowed,
                "count": self.count, "beyond": self.beyond,
                "allowed_beyond": self.allowed_beyond, "judged": self.judged, "ok": self.ok,
                "problem": self.problem or None}


@dataclass(frozen=True)
class MetricRow:
    """One task × metric (× per-case kind): its checks folded, the worst one shown."""

    task: str
    metric: str
    kind: str
    values: int
    records: int
    beyond: int
    worst: Check
    judged: bool
    ok: bool

    @property
    def status(self) -> str:
        if not self.judged:
            return "not judged"
        return "ok" if self.ok else ("missing" if self.worst.problem == "missing" else "FAIL")


def _metric_id(record: MetricRecord) -> MetricId:
    c, m = record.cell, record.metric
    return (c.task, c.row_name, int(c.seed), m.name, m.split)


def _scale(tolerance: Tolerance, metric: Metric, cell_values: Mapping[str, float]) -> float | None:
    """``S`` of :class:`Tolerance` named by ``scale``: that metric's published |value| in
    the cell, ``None`` when the tolerance names none or the cell lacks it."""
    if tolerance.scale is not None:
        column = tolerance.scale.format(split=metric.split or "").lstrip("/")
        if column in cell_values:
            return abs(cell_values[column])
    return None


def _allowed_flips(tolerance: Tolerance, count: int) -> int:
    return math.floor(tolerance.flips * count + 1e-9)


def _value_check(base: dict[str, Any], tolerance: Tolerance, published: Metric,
                 reproduced: Metric, learned: bool, cell_values: Mapping[str, float]) -> Check:
    scale = _scale(tolerance, published, cell_values)
    allowed = tolerance.atol + tolerance.relative(learned) * (
        abs(published.value) if scale is None else scale)
    if tolerance.flips and published.per_case is not None:
        count = published.per_case.count
        allowed += _allowed_flips(tolerance, count) / count
    deviation = abs(reproduced.value - published.value)
    return Check(**base, kind="value", deviation=deviation, allowed=allowed,
                 beyond=int(deviation > allowed))


def _per_case_check(base: dict[str, Any], tolerance: Tolerance, published: PerCase,
                    reproduced: PerCase | None, learned: bool, scale: float | None) -> Check:
    if reproduced is None or reproduced.kind != published.kind \
            or reproduced.count != published.count:
        got = "none" if reproduced is None else f"{reproduced.kind} × {reproduced.count}"
        return Check(**base, kind=published.kind, deviation=math.inf, allowed=0.0,
                     count=published.count, beyond=published.count,
                     problem=f"per-case values {got}, published {published.kind} × "
                             f"{published.count}")
    p, x = published.values(), reproduced.values()
    return _arrays_check(base, tolerance, published.kind, p, x, learned, scale)


def _arrays_check(base: dict[str, Any], tolerance: Tolerance, kind: str,
                  p: NDArray[np.float64], x: NDArray[np.float64], learned: bool,
                  scale: float | None) -> Check:
    measured = ~np.isnan(p) & ~np.isnan(x)
    nan_moved = int(np.sum(np.isnan(p) != np.isnan(x)))
    if scale is None:
        finite = np.abs(p[~np.isnan(p)])
        scale = float(finite.max()) if finite.size else 0.0
    allowed = tolerance.atol + tolerance.relative(learned) * scale
    deviations = np.abs(x[measured] - p[measured])
    deviation = float(deviations.max()) if deviations.size else 0.0
    beyond = int(np.sum(deviations > allowed)) + nan_moved
    # A NaN (not measured) against a number is as far as a value can be.
    return Check(**base, kind=kind, deviation=math.inf if nan_moved else deviation,
                 allowed=allowed, count=int(p.size), beyond=beyond,
                 allowed_beyond=_allowed_flips(tolerance, int(p.size)))


def _learned(record: Record) -> bool:
    return record.cell.approximator_kind == "learned"


def compare(published: Sequence[Record], reproduced: Sequence[Record],
            declarations: Mapping[str, Sequence[MetricSpec]]) -> list[Check]:
    """A :class:`Check` of every published metric record (and per-case array) against
    the reproduced record of the same id, within the tolerance its task declares in
    ``declarations`` (task name to its declared metrics; a task missing from it gets the
    defaults of :func:`~lsbench.components.metric_tolerance`); published failures are
    not compared, and a published metric the reproduction lacks is a check with the
    problem ``missing``."""
    found = {_metric_id(r): r for r in reproduced if isinstance(r, MetricRecord)}
    values: dict[tuple[str, str, int], dict[str, float]] = {}
    for r in published:
        if isinstance(r, MetricRecord):
            values.setdefault(_metric_id(r)[:3], {})[r.metric.column] = r.metric.value
    checks: list[Check] = []
    for record in published:
        if not isinstance(record, MetricRecord):
            continue
        identity = _metric_id(record)
        metric = record.metric
        tolerance = metric_tolerance(declarations.get(identity[0], ()), metric.name,
                                     metric.unit)
        base: dict[str, Any] = {"task": identity[0], "metric": metric.name, "row": identity[1],
                                "seed": identity[2], "split": metric.split,
                                "judged": tolerance.judged, "why": tolerance.why}
        twin = found.get(identity)
        if twin is None:
            checks.append(Check(**base, kind="value", deviation=math.inf, allowed=0.0,
                                beyond=1, problem="missing"))
            continue
        learned = _learned(record)
        checks.append(_value_check(base, tolerance, metric, twin.metric, learned,
                                   values[identity[:3]]))
        if metric.per_case is not None:
            checks.append(_per_case_check(base, tolerance, metric.per_case,
                                          twin.metric.per_case, learned,
                                          _scale(tolerance, metric, values[identity[:3]])))
    return checks


def _worst(checks: Sequence[Check]) -> Check:
    return max(checks, key=lambda c: (c.judged and not c.ok, c.ratio if c.judged
                                      else c.deviation))


def summarise(checks: Sequence[Check]) -> list[MetricRow]:
    """One :class:`MetricRow` per (task, metric, kind), in the order first seen."""
    groups: dict[tuple[str, str, str], list[Check]] = {}
    for check in checks:
        groups.setdefault((check.task, check.metric, check.kind), []).append(check)
    rows = []
    for (task, metric, kind), group in groups.items():
        judged = any(c.judged for c in group)
        rows.append(MetricRow(task=task, metric=metric, kind=kind,
                              values=sum(c.count for c in group), records=len(group),
                              beyond=sum(c.beyond for c in group), worst=_worst(group),
                              judged=judged, ok=all(c.ok for c in group)))
    return sorted(rows, key=lambda r: (r.task, r.metric, r.kind != "value", r.kind))


# -- machines ------------------------------------------------------------------------


def _versions(env: Any) -> str:
    commit = (env.git_commit or "no commit")[:12] + ("+dirty" if str(
        env.git_commit).endswith("+dirty") else "")
    return (f"python {env.python}, numpy {env.numpy}, torch {env.torch or 'none'}, "
            f"lsbench {env.lsbench_version} ({commit})")


def machines(published: Sequence[Record], reproduced: Sequence[Record]) -> list[dict[str, Any]]:
    """The machines that made the board (``role`` ``board``) and the one reproducing it
    (``role`` ``reproduction``): CPU, cores, what decides the bits (SIMD, BLAS, numba's
    CPU, torch's capability, the JIT, threads, the variables that steer them, as the
    records' environments hold them), the versions, and the whole environment."""
    from lsbench.storage.provenance import environment
    from lsbench.storage.provenance import machines as grouped

    out: list[dict[str, Any]] = []
    for role, records in (("board", published), ("reproduction", reproduced)):
        envs = [r.provenance.environment for r in records]
        if role == "reproduction" and not envs:
            envs = [environment()]
        for env, isa in grouped(envs):
            out.append({"role": role, "cpu": env.cpu, "cores": env.cpu_count,
                        "machine": env.machine, "isa": isa or "not recorded",
                        "versions": _versions(env),
                        "environment": env.model_dump(mode="json")})
    return out


def machine_table(entries: Sequence[Mapping[str, Any]]) -> Table:
    """The machines of :func:`machines` as a :class:`Table`."""
    table = Table(title="machines: the board was made on, and is reproduced on", fields=[
        Field("role", "made / reproduced"), Field("cpu", "CPU"), Field("cores", "cores", True),
        Field("isa", "what decides the bits"), Field("versions", "versions", False, 40)])
    for e in entries:
        table.add(["made the board" if e["role"] == "board" else "reproduces it", e["cpu"],
                   str(e["cores"]), e["isa"], e["versions"]], dict(e))
    return table


# -- the comparison table --------------------------------------------------------------


def comparison_table(rows: Sequence[MetricRow], title: str, note: str = "") -> Table:
    """One row per task × metric: the worst deviation, its tolerance, the verdict."""
    table = Table(title=title, note=note, fields=[
        Field("task", "task"), Field("metric", "metric"),
        Field("values", "values", True, 30), Field("deviation", "largest deviation", True),
        Field("allowed", "tolerance", True), Field("ratio", "dev / tol", True, 20),
        Field("beyond", "beyond", True, 25), Field("where", "where", False, 35),
        Field("status", "ok")])
    for row in rows:
        w = row.worst
        metric = row.metric if row.kind == "value" else f"{row.metric} · {row.kind} (per case)"
        flips = "–" if not row.judged else f"{row.beyond}" + (
            f" ({w.allowed_beyond} allowed)" if w.allowed_beyond else "")
        table.add([row.task, metric, str(row.values),
                   w.problem or format_value(w.deviation),
                   "–" if not row.judged else format_value(w.allowed),
                   "–" if not row.judged else format_value(w.ratio), flips, w.where,
                   row.status],
                  {"task": row.task, "metric": row.metric, "kind": row.kind,
                   "values": row.values, "records": row.records,
                   "deviation": _finite_or_none(w.deviation),
                   "allowed": w.allowed if row.judged else None,
                   "ratio": _finite_or_none(w.ratio) if row.judged else None,
                   "beyond": row.beyond, "allowed_beyond": w.allowed_beyond,
                   "where": w.where, "problem": w.problem or None, "judged": row.judged,
                   "ok": row.ok, "status": row.status, "why": w.why})
    return table


def _finite_or_none(value: float) -> float | None:
    return value if math.isfinite(value) else None
