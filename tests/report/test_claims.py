"""The claims table (lsbench.report.claims): verdicts from synthetic records only."""

from __future__ import annotations

from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from lsbench.report.claims import Claim, claims, claims_markdown
from lsbench.report.leaderboard import board_rows
from lsbench.report.publish import publish_suite
from lsbench.storage.provenance import environment
from lsbench.storage.records import CellInfo, Metric, MetricRecord, PerCase, Provenance

PROVENANCE = Provenance(environment=environment(), options={}, wall_time_s=0.1,
                        timestamp=datetime(2026, 1, 1, tzinfo=UTC))


def cell(name: str, task: str) -> CellInfo:
    return CellInfo(suite="paper", task=task, task_version="3", approximator=name,
                    approximator_version="1", approximator_kind="learned",
                    options_hash="o", dataset_hash="d", seed=0, reference=name == "exact")


def metric(name: str, task: str, metric_name: str, value: float, split: str | None = None,
           *, kind: str | None = None, per_case: np.ndarray | None = None,
           series: dict[str, tuple[float, ...]] | None = None) -> MetricRecord:
    pc = None if kind is None or per_case is None else PerCase.encode(kind, per_case)
    return MetricRecord(cell=cell(name, task), provenance=PROVENANCE,
                        metric=Metric(name=metric_name, value=value, split=split,
                                      better="none", per_case=pc, series=series))


def paper_records(*, within: int = 990, u_low: float = 0.4, hypothesis: float = 0.36,
                  exact_held: float = 1.0) -> list[MetricRecord]:
    rng = np.random.default_rng(0)
    outcomes = np.r_[np.ones(within), np.zeros(1000 - within)]
    t = tuple(np.linspace(0.0, 10.0, 20))
    trajectory = {"t": t, "x1": t, "x2": t, "u": tuple(u_low + 0.01 * np.asarray(t))}
    exact_trajectory = {**trajectory, "u": tuple(0.83 + 0.0 * np.asarray(t))}
    return [
        metric("fno", "accuracy", "frac_within_1e-3", 0.0, "test", kind="share",
               per_case=outcomes),
        metric("fno", "accuracy", "mae", 0.0, "adaptive", kind="abs_error",
               per_case=rng.exponential(1e-4, 500)),
        metric("fno", "adaptive", "passed", 1.0, "figure6"),
        metric("exact", "lipschitz", "paper_hypothesis_value", hypothesis,
               "out-of-distribution"),
        metric("exact", "lipschitz", "L1", 300.0, "out-of-distribution"),
        metric("exact", "lipschitz", "sharp_constant", 1.7, "out-of-distribution"),
        metric("exact", "closed-loop", "theorem_held", exact_held),
        metric("exact", "closed-loop", "invariance_held", 1.0),
        metric("fno", "closed-loop", "invariance_held", 0.9),
        metric("fno", "closed-loop", "invariance_violation", 1.0, "plant-2/ic-4"),
        metric("fno", "closed-loop", "equilibrium_level_max", 3.06e-6, "delta"),
        metric("fno", "closed-loop", "min_covered_level", 0.002, "delta"),
        metric("fno", "closed-loop", "invariance_counterexamples", 0.0, "delta"),
        metric("fno", "closed-loop", "spearman_delta", 0.3, "delta"),
        metric("fno", "closed-loop", "spearman_delta_lo", 0.05, "delta"),
        metric("fno", "closed-loop", "spearman_delta_hi", 0.5, "delta"),
        metric("fno", "closed-loop", "slope_delta", 1.2, "delta"),
        metric("fno", "closed-loop", "trajectory", 1.0, "default-figure5", series=trajectory),
        metric("exact", "closed-loop", "trajectory", 1.0, "default-figure5",
               series=exact_trajectory),
    ]


def checked(records: list[MetricRecord]) -> dict[str, list[Claim]]:
    out: dict[str, list[Claim]] = {}
    for claim in claims(board_rows(records, {}), records):
        out.setdefault(claim.statement, []).append(claim)
    return out


def verdicts(records: list[MetricRecord]) -> dict[str, list[str]]:
    return {k: [c.verdict for c in v] for k, v in checked(records).items()}


def test_the_claims_of_the_paper_get_verdicts_from_the_records() -> None:
    found = verdicts(paper_records())
    assert found["fno's test residuals are concentrated within ±0.001"] == ["reproduced"]
    assert found["fno reaches a training MSE of 3.4e-5"] == ["not testable here"]
    assert found["Figure 5's equilibrium"] == ["not testable here"]
    assert found["the control stays positive throughout (Figure 5)"] == ["reproduced"]
    assert found["the adaptively trained fno reaches a test error of 2e-4"] == ["reproduced"]
    assert found["the adaptive loop reaches its target (Figure 6)"] == ["reproduced"]
    assert found["Theorem 1's hypothesis holds on the paper's parameter ranges"] == [
        "refuted"]
    assert found["Theorem 1's L1 bounds the operator's sensitivity"] == ["reproduced"]
    assert found["the exact controller keeps the theorem's promise on covered cases"] == [
        "reproduced"]
    assert found["practical stability: the offset shrinks with δ = |e1| + |e2|"] == [
        "reproduced"]
    assert found["η(t) stays in Ω_c, c = V1(η(0)), on the suite's covered cases"] == [
        "refuted"]
    # As printed, for every c: the shifted equilibrium's level is a counterexample.
    assert found["η(t) stays in Ω_c for every c ∈ (0, c*_δ)"] == ["refuted"]


def test_the_numbers_and_their_sources_are_shown() -> None:
    found = checked(paper_records())
    (residuals,) = found["fno's test residuals are concentrated within ±0.001"]
    assert residuals.measured.startswith("0.990 [") and "fno" in residuals.measured
    assert "sec-sims" in residuals.source
    (hypothesis,) = found["Theorem 1's hypothesis holds on the paper's parameter ranges"]
    assert "0.36" in hypothesis.measured and "refuted as stated" in hypothesis.why
    (constant,) = found["Theorem 1's L1 bounds the operator's sensitivity"]
    assert "L1/sharp = 176×" in constant.measured
    (figure5,) = found["Figure 5's equilibrium"]
    assert "fitted" in figure5.why and "u(T) = 0.83" in figure5.measured
    (invariance,) = found["η(t) stays in Ω_c, c = V1(η(0)), on the suite's covered cases"]
    assert "plant-2/ic-4" in invariance.why
    (printed,) = found["η(t) stays in Ω_c for every c ∈ (0, c*_δ)"]
    assert "3.06e-06" in printed.measured and "V1(η0) = 0.002" in printed.why


def test_a_claim_that_fails_is_refuted_and_a_straddling_one_inconclusive() -> None:
    found = verdicts(paper_records(within=800, u_low=-0.2, hypothesis=1.4, exact_held=0.95))
    assert found["fno's test residuals are concentrated within ±0.001"] == ["refuted"]
    assert found["the control stays positive throughout (Figure 5)"] == ["refuted"]
    assert found["Theorem 1's hypothesis holds on the paper's parameter ranges"] == [
        "reproduced"]
    assert found["the exact controller keeps the theorem's promise on covered cases"] == [
        "refuted"]
    straddling = verdicts(paper_records(within=950))
    assert straddling["fno's test residuals are concentrated within ±0.001"] == [
        "inconclusive"]


def test_without_records_every_claim_says_what_is_missing() -> None:
    found = checked([])
    assert found and all(c.verdict == "not testable here" for v in found.values() for c in v)
    (residuals,) = found["fno's test residuals are concentrated within ±0.001"]
    assert residuals.why == "no record of accuracy test/frac_within_1e-3 of fno"
    (delta,) = found["practical stability: the offset shrinks with δ = |e1| + |e2|"]
    assert delta.why == "no record of closed-loop delta/spearman_delta"


def test_publish_writes_claims_md_linked_from_the_readme(tmp_path: Path) -> None:
    folder = tmp_path / "paper"
    written = publish_suite(paper_records(), "paper", folder, {})
    assert folder / "CLAIMS.md" in written
    text = (folder / "CLAIMS.md").read_text()
    assert text.startswith("# The paper's claims, checked on suite paper")
    assert "| reproduced |" in text and "| refuted |" in text and "Verdict rules:" in text
    assert "(CLAIMS.md)" in (folder / "README.md").read_text()
    assert 'href="CLAIMS.md"' in (folder / "index.html").read_text()
    empty = claims_markdown("paper", [])
    assert "| claim | the paper | source | lsbench | verdict | why |" in empty
    assert "| reproduced |" not in empty
