"""Statistics behind every board number: intervals, paired tests, rank groups.

Intervals (95 % by default, every one seeded so that publishing twice is byte-identical):

- :func:`bootstrap_interval`: percentile bootstrap over the units of evidence (cases,
  plants, pairs; ``scipy.stats.bootstrap``); with several seeds, hierarchical: resample
  seeds, then units within each drawn seed. The boards use it for every statistic,
  shares and pass rates included, so that one column has one method whatever its values;
- :func:`identical_seeds`: whether several seeds' per-unit values are bit-identical (a
  deterministic configuration: one seed's worth of evidence, not several);
- :func:`wilson_interval`: the Wilson score interval of ``successes / trials``
  (``scipy.stats.binomtest(...).proportion_ci(method="wilson")``), for callers that
  count independent 0/1 outcomes; no board column uses it.

Paired tests on the same cases (two-sided p-values):

- :func:`wilcoxon_pvalue`: Wilcoxon signed-rank on per-case values (|e|, quotients);
- :func:`wilcoxon_pvalue_of_squares`: the same on the squared values (the test of an
  RMS), also for values whose squares overflow float64;
- :func:`mcnemar_pvalue`: McNemar's exact test on paired pass/fail (a binomial test on
  the discordant pairs);
- :func:`holm`: Holm's step-down adjustment of a family of p-values.

:func:`rank_groups` turns the adjusted pairwise results into rank intervals: a
contestant's best rank is one plus the number of contestants significantly better
than it, its worst rank the count minus those significantly worse. Contestants not
separated at ``alpha`` share ranks (``"2–3"``); exact ties share a rank.
"""

from __future__ import annotations

import hashlib
import math
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from itertools import combinations
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

# scipy.stats is imported inside the functions that test or resample: it costs most of a
# second, and every command that renders a table (`lsbench list`) imports this module.

__all__ = [
    "ALPHA",
    "CONFIDENCE",
    "RESAMPLES",
    "STATISTICS",
    "Interval",
    "PairTest",
    "RankGroup",
    "bootstrap_interval",
    "format_group",
    "holm",
    "identical_seeds",
    "mcnemar_pvalue",
    "pairwise_tests",
    "rank_groups",
    "safe_rms",
    "wilcoxon_pvalue",
    "wilcoxon_pvalue_of_squares",
    "wilson_interval",
]

FloatArray = NDArray[np.float64]
Better = Literal["lower", "higher"]
Statistic = Callable[[FloatArray], float]
CONFIDENCE = 0.95
ALPHA = 0.05
# The largest magnitude whose square is finite in float64 (about 1.34e154: sqrt(max)
# rounds down, so its square, 1.7976931348623155e308, stays below the limit).
_SQUARE_LIMIT = math.sqrt(sys.float_info.max)
# The smallest magnitude whose square is (about) a normal float64 number, about 1.5e-154:
# below it squares lose precision and distinct values square to equal ones, or to zero.
_SQUARE_FLOOR = math.sqrt(sys.float_info.min)
RESAMPLES = 2000
BOOTSTRAP_METHOD = "percentile bootstrap over units"
HIERARCHICAL_METHOD = f"{BOOTSTRAP_METHOD}, seeds then units"
WILSON_METHOD = "Wilson score interval"


def _quantile(q: float) -> Statistic:
    reduce = _scaled(lambda x, axis: np.quantile(x, q, axis=axis))
    return lambda x: float(reduce(np.asarray(x, dtype=np.float64), -1))


def _scaled(reduce: Callable[[FloatArray, int], object]) -> Callable[[FloatArray, int],
                                                                    FloatArray]:
    """``reduce`` (positively homogeneous: a mean, an RMS, a quantile, a maximum) that
    cannot overflow: where values near float64's limit (1.7e308, in a store an older
    import let in) make it overflow, it is computed on the values over their largest
    magnitude and scaled back. Values that do not overflow take the plain path, bit for
    bit."""
    def apply(x: FloatArray, axis: int = -1) -> FloatArray:
        with np.errstate(over="ignore", invalid="ignore"):
            out = np.asarray(reduce(x, axis), dtype=np.float64)
        if np.all(np.isfinite(out)) or not x.size:
            return out
        scale = float(np.max(np.abs(x)))
        if not (math.isfinite(scale) and scale > 0):
            return out
        with np.errstate(over="ignore", invalid="ignore"):
            return np.asarray(reduce(x / scale, axis), dtype=np.float64) * scale

    return apply


_MEAN = _scaled(lambda x, axis: np.mean(x, axis=axis))
_RMS = _scaled(lambda x, axis: np.sqrt(np.mean(np.square(x), axis=axis)))


def safe_mean(values: Sequence[float]) -> float:
    """The exactly rounded mean of ``values`` (``math.fsum``), also for values whose sum
    overflows float64 (then summed over their largest magnitude and scaled back)."""
    try:
        return math.fsum(values) / len(values)
    except OverflowError:
        scale = max(abs(v) for v in values)
        return math.fsum(v / scale for v in values) / len(values) * scale


# Statistics of per-case values the boards show, by name (|e|, per-plant offsets, ratios).
STATISTICS: dict[str, Statistic] = {
    "mean": lambda x: float(_MEAN(x, -1)),
    "rms": lambda x: float(_RMS(x, -1)),
    "median": _quantile(0.5),
    "p5": _quantile(0.05),
    "p95": _quantile(0.95),
    "p99": _quantile(0.99),
    "max": lambda x: float(np.max(x)),
}


@dataclass(frozen=True)
class Interval:
    """A point estimate with its ``confidence`` interval ``[lo, hi]`` and how it was made."""

    estimate: float
    lo: float
    hi: float
    method: str
    confidence: float = CONFIDENCE


def _clean(values: ArrayLike) -> FloatArray:
    arr = np.asarray(values, dtype=np.float64).reshape(-1)
    return arr[np.isfinite(arr)]


def _vectorised(statistic: Statistic) -> Callable[..., FloatArray]:
    # scipy.stats.bootstrap calls the statistic on (..., n) batches with axis=-1.
    def apply(x: FloatArray, axis: int = -1) -> FloatArray:
        moved = np.moveaxis(np.asarray(x), axis, -1)
        flat = moved.reshape(-1, moved.shape[-1])
        out = np.array([statistic(row) for row in flat])
        return out.reshape(moved.shape[:-1])

    return apply


def bootstrap_interval(
    samples: Sequence[ArrayLike], statistic: Statistic | str = "mean", *,
    confidence: float = CONFIDENCE, resamples: int = RESAMPLES, seed: int = 0,
) -> Interval:
    """Interval of ``statistic`` of the pooled per-unit values of one or more seeds.

    ``samples`` holds one (n_s,) array per seed (NaN entries are dropped), one value per
    unit of evidence (a case, a plant, a pair). With one seed: ``scipy.stats.bootstrap``
    (percentile) over its units. With several: a hierarchical bootstrap that draws seeds
    with replacement and then units within each drawn seed, pooling them, so that the
    spread between seeds (retraining) counts as well as the spread between units. The
    same for a share of 0/1 outcomes (``"mean"``): its seeds are not pooled as one
    sample of independent outcomes. Where every value is equal the interval is that
    value (no spread was seen). The estimate is ``statistic`` of all values pooled.
    Results are memoised by content: a publish asks for the same interval from the
    README, the web page and the figures.
    """
    groups = tuple(g for g in (_clean(s) for s in samples) if g.size)
    if not groups:
        raise ValueError("bootstrap_interval needs at least one finite value")
    if not isinstance(statistic, str):
        return _bootstrap(groups, statistic, statistic, confidence, resamples, seed)
    digest = hashlib.sha256()
    for g in groups:
        digest.update(len(g).to_bytes(8, "little") + g.astype("<f8").tobytes())
    key = (digest.hexdigest(), statistic, confidence, resamples, seed)
    found = _MEMO.get(key)
    if found is None:
        if len(_MEMO) >= _MEMO_SIZE:
            _MEMO.clear()
        found = _MEMO[key] = _bootstrap(groups, STATISTICS[statistic], statistic,
                                        confidence, resamples, seed)
    return found


_MEMO: dict[tuple[str, str, float, int, int], Interval] = {}
_MEMO_SIZE = 4096
# Resamples drawn per block of the stratified bootstrap: bounds its (block, seeds, n) array.
_BLOCK = 250


def _bootstrap(groups: tuple[FloatArray, ...], fn: Statistic, name: Statistic | str,
               confidence: float, resamples: int, seed: int) -> Interval:
    pooled = np.concatenate(groups)
    estimate = fn(pooled)
    rng = np.random.default_rng(seed)
    if len(groups) == 1:
        x = groups[0]
        if x.size < 2 or np.all(x == x[0]):
            return Interval(estimate, estimate, estimate, BOOTSTRAP_METHOD, confidence)
        from scipy import stats

        res = stats.bootstrap((x,), _vectorised_fast(fn, name), vectorized=True,
                              n_resamples=resamples, confidence_level=confidence,
                              method="percentile", random_state=rng)
        lo, hi = float(res.confidence_interval.low), float(res.confidence_interval.high)
        return Interval(estimate, min(lo, estimate), max(hi, estimate), BOOTSTRAP_METHOD,
                        confidence)
    draws = _stratified_draws(groups, _vectorised_fast(fn, name), resamples, rng)
    tail = 50.0 * (1.0 - confidence)
    lo, hi = (float(v) for v in np.percentile(draws, [tail, 100.0 - tail]))
    return Interval(estimate, min(lo, estimate), max(hi, estimate), HIERARCHICAL_METHOD,
                    confidence)


def _stratified_draws(groups: tuple[FloatArray, ...], reduce: Callable[..., FloatArray],
                      resamples: int, rng: np.random.Generator) -> FloatArray:
    """``resamples`` statistics of seeds drawn with replacement, then units within each.

    Hand-written: scipy.stats.bootstrap has no hierarchical (seeds, then units)
    resampling. Groups of one size are drawn as whole (block, seeds, n) arrays; others
    one resample at a time.
    """
    count = len(groups)
    sizes = {g.size for g in groups}
    if len(sizes) == 1:
        (n,) = sizes
        stacked = np.stack(groups)
        out = []
        for start in range(0, resamples, _BLOCK):
            block = min(_BLOCK, resamples - start)
            picked = rng.integers(count, size=(block, count, 1))
            cases = rng.integers(n, size=(block, count, n))
            out.append(reduce(stacked[picked, cases].reshape(block, count * n), axis=-1))
        return np.concatenate(out)
    draws = np.empty(resamples)
    for r in range(resamples):
        picked = rng.integers(count, size=count)
        draws[r] = reduce(np.concatenate([groups[i][rng.integers(groups[i].size,
                                                                 size=groups[i].size)]
                                          for i in picked])[None, :], axis=-1)[0]
    return draws


def _vectorised_fast(fn: Statistic, name: Statistic | str) -> Callable[..., FloatArray]:
    """numpy's own axis-aware reductions for the named statistics (thousands of
    resamples in one call), a Python loop over rows otherwise."""
    reductions: dict[str, Callable[[FloatArray, int], object]] = {
        "mean": _MEAN,
        "rms": _RMS,
        "max": lambda x, axis: np.max(x, axis=axis),
        "median": _scaled(lambda x, axis: np.quantile(x, 0.5, axis=axis)),
        "p5": _scaled(lambda x, axis: np.quantile(x, 0.05, axis=axis)),
        "p95": _scaled(lambda x, axis: np.quantile(x, 0.95, axis=axis)),
        "p99": _scaled(lambda x, axis: np.quantile(x, 0.99, axis=axis)),
    }
    if isinstance(name, str) and name in reductions:
        reduce = reductions[name]
        return lambda x, axis=-1: np.asarray(reduce(x, axis), dtype=np.float64)
    return _vectorised(fn)


def identical_seeds(samples: Sequence[ArrayLike]) -> bool:
    """Whether two or more seeds' per-unit values (one (n,) array each, NaN where not
    measured) are bit-identical: a deterministic configuration, whose seeds repeat one
    run and so carry the evidence of one seed. False for a single seed."""
    arrays = [np.ascontiguousarray(np.asarray(s, dtype="<f8").reshape(-1)) for s in samples]
    if len(arrays) < 2:
        return False
    first = arrays[0].tobytes()
    # Bytes, not ==: NaN marks the same unmeasured case in both, and -0.0 is not 0.0.
    return all(a.tobytes() == first for a in arrays[1:])


def wilson_interval(successes: int, trials: int, *, confidence: float = CONFIDENCE) -> Interval:
    """The Wilson score interval of ``successes / trials``."""
    if trials < 1 or not 0 <= successes <= trials:
        raise ValueError(f"need 0 <= successes <= trials and trials >= 1, got "
                         f"{successes} of {trials}")
    from scipy import stats

    ci = stats.binomtest(int(successes), int(trials)).proportion_ci(
        confidence_level=confidence, method="wilson")
    return Interval(successes / trials, float(ci.low), float(ci.high), WILSON_METHOD,
                    confidence)


def wilcoxon_pvalue(a: ArrayLike, b: ArrayLike) -> float:
    """Two-sided Wilcoxon signed-rank p-value of the paired values ``a``, ``b`` (n,).

    Pairs with a NaN are dropped; 1.0 when every remaining difference is zero (the
    two are identical on these cases, nothing to separate).
    """
    x, y = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    keep = np.isfinite(x) & np.isfinite(y)
    with np.errstate(over="ignore"):
        d = x[keep] - y[keep]
    # Values near float64's limit: their difference overflows; halved, it cannot.
    if not np.all(np.isfinite(d)):
        d = x[keep] / 2 - y[keep] / 2
    if not d.size or not np.any(d != 0):
        return 1.0
    from scipy import stats

    return float(stats.wilcoxon(d, zero_method="wilcox").pvalue)


def wilcoxon_pvalue_of_squares(a: ArrayLike, b: ArrayLike) -> float:
    """Two-sided Wilcoxon signed-rank p-value of the paired squares ``a**2``, ``b**2``
    (n,): the paired test of an RMS (the mean of the squares orders as the RMS does).

    Pairs with a NaN or an infinity are dropped, as :func:`wilcoxon_pvalue` drops them.
    Values whose squares are normal float64 numbers (zero, or about 1.5e-154 to 1.34e154
    in magnitude) are squared in float64 and tested as :func:`wilcoxon_pvalue` tests
    them. Past that their squares overflow (values near float64's limit, 1.7e308, are
    legal stored values) or underflow (distinct tiny values would square to equal
    zeros), and the test is made on what it depends on alone: the sign of each
    difference a_i**2 - b_i**2 and the ranks of their magnitudes, computed exactly in
    rationals. (Scaling every value down before squaring would avoid the overflow but
    turn the small differences into ties.)
    """
    x, y = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if x.shape != y.shape or x.ndim != 1:
        raise ValueError(f"wilcoxon_pvalue_of_squares: a and b must be paired 1-D samples "
                         f"of one length, got shapes {x.shape} and {y.shape}")
    keep = np.isfinite(x) & np.isfinite(y)
    x, y = x[keep], y[keep]
    magnitudes = np.abs(np.concatenate([x, y]))
    nonzero = magnitudes[magnitudes > 0]
    if not nonzero.size or (float(np.max(nonzero)) <= _SQUARE_LIMIT
                            and float(np.min(nonzero)) >= _SQUARE_FLOOR):
        return wilcoxon_pvalue(np.square(x), np.square(y))
    from fractions import Fraction

    # Exact differences of the squares (a float is a dyadic rational: no rounding).
    diffs = [Fraction(u) ** 2 - Fraction(v) ** 2
             for u, v in zip(x.tolist(), y.tolist(), strict=True)]
    # The signed-rank test sees only the signs and the ranks of |d| (ties included), so
    # each difference is replaced by its sign times its dense rank among the nonzero
    # magnitudes: equal magnitudes stay equal, zeros stay zero (dropped by the test).
    rank = {m: float(i + 1) for i, m in enumerate(sorted({abs(d) for d in diffs if d}))}
    # (The sign is read off the rational: converting it to a float would overflow.)
    signed = np.array([rank[d] if d > 0 else -rank[-d] if d < 0 else 0.0 for d in diffs],
                      dtype=np.float64)
    return wilcoxon_pvalue(signed, np.zeros_like(signed))


def safe_rms(values: Sequence[float]) -> float:
    """The root mean square of the finite ``values`` (``math.fsum`` of the squares), also
    where their squares would overflow float64 (values near 1.7e308) or underflow (values
    below about 1.5e-154, whose squares are zero or lose digits).

    Computed on the values over a power of two near their largest magnitude (an exact
    division that leaves them below 2 in magnitude) and scaled back: for values whose
    squares are normal numbers this is the plain sqrt(fsum(v*v) / n), bit for bit, since
    scaling by a power of two changes no digit. Terms that underflow after scaling are
    below 2**-1000 of the largest square: beneath float64's resolution of the sum.
    """
    if not values:
        raise ValueError("safe_rms: values is empty; the RMS needs at least one value")
    largest = max(abs(v) for v in values)
    if largest == 0.0:
        return 0.0
    # largest = m * 2**e with 0.5 <= m < 1; 2**(e - 1) is finite even for e = 1024.
    scale = math.ldexp(1.0, math.frexp(largest)[1] - 1)
    return math.sqrt(math.fsum((v / scale) * (v / scale) for v in values)
                     / len(values)) * scale


def mcnemar_pvalue(a: ArrayLike, b: ArrayLike) -> float:
    """McNemar's exact two-sided p-value of paired pass/fail ``a``, ``b`` (n,) of 0/1.

    Only discordant pairs count: ``binomtest(#(a & ~b), #(a != b), 0.5)``; 1.0 when
    there are none.
    """
    x, y = np.asarray(a) > 0.5, np.asarray(b) > 0.5
    only_a, only_b = int(np.sum(x & ~y)), int(np.sum(~x & y))
    if only_a + only_b == 0:
        return 1.0
    from scipy import stats

    return float(stats.binomtest(only_a, only_a + only_b, 0.5).pvalue)


def holm(pvalues: Sequence[float]) -> list[float]:
    """Holm's step-down adjusted p-values, in the input order.

    Written by hand: statsmodels (``multipletests``) is not a dependency of lsbench and
    Holm's procedure is five lines.
    """
    m = len(pvalues)
    order = sorted(range(m), key=lambda i: pvalues[i])
    adjusted = [1.0] * m
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * pvalues[i]))
        adjusted[i] = running
    return adjusted


@dataclass(frozen=True)
class PairTest:
    """One paired comparison: ``winner`` is the better of ``a``, ``b`` by the mean
    per-case value (``None`` when equal), ``p`` raw and ``p_holm`` adjusted."""

    a: str
    b: str
    p: float
    p_holm: float
    winner: str | None
    cases: int

    def separated(self, alpha: float = ALPHA) -> bool:
        return self.winner is not None and self.p_holm < alpha


def pairwise_tests(
    per_case: Mapping[str, ArrayLike], *, better: Better = "lower",
    test: Literal["wilcoxon", "mcnemar"] = "wilcoxon",
) -> list[PairTest]:
    """Every pair of ``per_case`` (name → per-case values on the same cases, in case
    order) tested with ``test``, Holm-adjusted over the family of all pairs.

    Contestants evaluated on different numbers of cases are compared on their common
    leading cases (a suite's ``max_cases`` evaluates a prefix).
    """
    names = sorted(per_case)
    raw: list[tuple[str, str, float, str | None, int]] = []
    fn = wilcoxon_pvalue if test == "wilcoxon" else mcnemar_pvalue
    for a, b in combinations(names, 2):
        x, y = np.asarray(per_case[a], float), np.asarray(per_case[b], float)
        n = min(x.size, y.size)
        x, y = x[:n], y[:n]
        keep = np.isfinite(x) & np.isfinite(y)
        mx, my = (float(_MEAN(v[keep], -1)) if keep.any() else math.nan for v in (x, y))
        winner = None
        if keep.any() and mx != my:
            first = (mx < my) if better == "lower" else (mx > my)
            winner = a if first else b
        raw.append((a, b, fn(x, y), winner, n))
    adjusted = holm([r[2] for r in raw])
    return [PairTest(a, b, p, q, w, n) for (a, b, p, w, n), q in zip(raw, adjusted, strict=True)]


@dataclass(frozen=True)
class RankGroup:
    """A contestant's rank interval ``[best, worst]`` (1 is best)."""

    best: int
    worst: int

    def __str__(self) -> str:
        return format_group(self.best, self.worst)


def format_group(best: int, worst: int) -> str:
    """``"1"`` or ``"2–3"`` (en dash)."""
    return str(best) if best == worst else f"{best}–{worst}"


def rank_groups(names: Sequence[str], tests: Sequence[PairTest], *,
                alpha: float = ALPHA) -> dict[str, RankGroup]:
    """Rank intervals of ``names`` from Holm-adjusted pairwise ``tests`` (see module doc)."""
    above = dict.fromkeys(names, 0)  # contestants significantly better than it
    below = dict.fromkeys(names, 0)  # contestants it is significantly better than
    for t in tests:
        if t.a in above and t.b in above and t.separated(alpha):
            loser = t.b if t.winner == t.a else t.a
            assert t.winner is not None
            above[loser] += 1
            below[t.winner] += 1
    count = len(names)
    return {n: RankGroup(1 + above[n], count - below[n]) for n in names}
