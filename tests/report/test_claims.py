"""The claims table (lsbench.report.claims): verdicts from synthetic records only."""

from __future__ import annotations

from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from lsbench.report.claims import Claim, claims, claims_markdown, decide, holm
from lsbench.report.claims_evidence import OneSided
from lsbench.report.claims_theory import figure6_tolerance, offset_curve
from lsbench.report.leaderboard import board_rows
from lsbench.report.publish import publish_suite
from lsbench.storage.provenance import environment
from lsbench.storage.records import CellInfo, Metric, MetricRecord, PerCase, Provenance
from lsbench.suites import Suite

RESIDUALS = "the FNO's test residuals are concentrated between ±0.001"
MEDIAN = f"{RESIDUALS}: median |e| inside the band"
SHARE = f"{RESIDUALS}: share within ±1e-3 ≥ 0.95"
BAND = f"{RESIDUALS}: band holding 95 % within a factor 2 of ±1e-3"
READINGS = f"{RESIDUALS} (three readings)"
MSE = "the FNO reaches a training MSE of 3.4e-5 (standardised target)"
ADAPTIVE = "the adaptively trained FNO reaches a test error of 2e-4"
FIGURE6 = "the adaptive loop reaches its target (Figure 6)"
BOUND = "practical stability: r(η(t)) ≤ β_c(r0, t) + μ_c(δ) on covered cases"
LAW = "the offset over plants follows |e1 − e2|, not only δ = |e1| + |e2|"
HYPOTHESIS = "Theorem 1's hypothesis on the paper's parameter ranges"
CONSTANT = "Theorem 1's L1 bounds the operator's sensitivity"
INVARIANT = "η(t) stays in Ω_c, c = V1(η(0)), on the suite's covered cases"
EVERY_C = "η(t) stays in Ω_c for every c ∈ (0, c*_δ)"

PAPER_OPTIONS: dict[str, Any] = {"seed": 0, "budget": "paper", "epochs": None}


def cell(name: str, task: str, *, label: str | None = None, seed: int = 0,
         approximator: str | None = None) -> CellInfo:
    return CellInfo(suite="paper", task=task, task_version="3",
                    approximator=approximator or name, approximator_version="1",
                    approximator_kind="learned", options_hash="o", dataset_hash="d",
                    seed=seed, reference=name == "exact", label=label)


def metric(name: str, task: str, metric_name: str, value: float, split: str | None = None,
           *, kind: str | None = None, per_case: np.ndarray | None = None,
           series: dict[str, tuple[float, ...]] | None = None, label: str | None = None,
           seed: int = 0, approximator: str | None = None,
           options: dict[str, Any] | None = None, key_inputs: dict[str, Any] | None = None,
           in_force: dict[str, Any] | None = None) -> MetricRecord:
    pc = None if kind is None or per_case is None else PerCase.encode(kind, per_case)
    provenance = Provenance(environment=environment(), options=options or {},
                            key_inputs=key_inputs, options_in_force=in_force,
                            wall_time_s=0.1, timestamp=datetime(2026, 1, 1, tzinfo=UTC))
    return MetricRecord(cell=cell(name, task, label=label, seed=seed,
                                  approximator=approximator),
                        provenance=provenance,
                        metric=Metric(name=metric_name, value=value, split=split,
                                      better="none", per_case=pc, series=series))


def errors(scale: float, n: int = 1000, seed: int = 0) -> np.ndarray:
    """|e| of n cases, exponential with mean ``scale``: median ``scale`` ln 2."""
    return np.random.default_rng(seed).exponential(scale, n)


def accuracy(name: str, split: str, abs_errors: np.ndarray, **kw: Any) -> list[MetricRecord]:
    return [metric(name, "accuracy", "mae", float(abs_errors.mean()), split,
                   kind="abs_error", per_case=abs_errors, **kw)]


def paper_records(*, scale: float = 1e-4, u_low: float = 0.4, hypothesis: float = 0.36,
                  exact_held: float = 1.0) -> list[MetricRecord]:
    t = tuple(np.linspace(0.0, 10.0, 20))
    trajectory = {"t": t, "x1": t, "x2": t, "u": tuple(u_low + 0.01 * np.asarray(t))}
    exact_trajectory = {**trajectory, "u": tuple(0.83 + 0.0 * np.asarray(t))}
    return [
        *accuracy("fno", "test", errors(scale), options=PAPER_OPTIONS),
        *accuracy("fno", "adaptive", errors(1e-4, 500), options=PAPER_OPTIONS),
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
        metric("fno", "closed-loop", "spearman_ediff", 0.9, "delta"),
        metric("fno", "closed-loop", "trajectory", 1.0, "default-figure5", series=trajectory),
        metric("exact", "closed-loop", "trajectory", 1.0, "default-figure5",
               series=exact_trajectory),
    ]


def adaptive_fno(size: int | None = None, scale: float = 1e-4) -> list[MetricRecord]:
    """fno-adaptive: lsbench's fno fitted on split adaptive-train (of ``size`` cases when
    its configuration says so)."""
    inputs: dict[str, Any] = {"fit": {}, "max_cases": None, "train_split": "adaptive-train"}
    if size is not None:
        inputs["train_size"] = size
    kw: dict[str, Any] = {"label": "fno-adaptive", "approximator": "fno",
                          "options": PAPER_OPTIONS, "key_inputs": inputs}
    return [*accuracy("fno-adaptive", "adaptive", errors(scale, 500, seed=3), **kw),
            *accuracy("fno-adaptive", "test", errors(5e-3, 500, seed=4), **kw)]


def checked(records: list[MetricRecord], suite: Suite | None = None) -> dict[str, list[Claim]]:
    out: dict[str, list[Claim]] = {}
    for claim in claims(board_rows(records, {}), records, suite=suite):
        out.setdefault(claim.statement, []).append(claim)
    return out


def verdicts(records: list[MetricRecord], suite: Suite | None = None) -> dict[str, list[str]]:
    return {k: [c.verdict for c in v] for k, v in checked(records, suite).items()}


def test_the_claims_of_the_paper_get_verdicts_from_the_records() -> None:
    found = verdicts(paper_records())
    # |e| ~ Exp(1e-4): all three readings of "concentrated" hold.
    assert found[MEDIAN] == found[SHARE] == found[BAND] == ["reproduced"]
    assert found[MSE] == ["not testable here"]
    assert found["Figure 5's equilibrium"] == ["not testable here"]
    assert found["the control stays positive throughout (Figure 5)"] == ["reproduced"]
    # The family-trained fno is no adaptive FNO.
    assert found[f"{ADAPTIVE}, read as an MAE"] == ["not comparable"]
    assert found[HYPOTHESIS] == ["coverage gap"]
    assert found[CONSTANT] == ["reproduced"]
    assert found[INVARIANT] == ["refuted"]
    # As printed, for every c: the shifted equilibrium's level is a counterexample.
    assert found[EVERY_C] == ["refuted"]
    assert found[LAW] == ["finding"]


def test_the_numbers_and_their_sources_are_shown() -> None:
    found = checked(paper_records())
    (share,) = found[SHARE]
    assert share.measured.startswith("share within ±1e-3 = 1.000") and "fno" in share.measured
    assert "sec-sims" in share.source
    (hypothesis,) = found[HYPOTHESIS]
    assert "0.36" in hypothesis.measured and "gap in the theory's coverage" in hypothesis.why
    (constant,) = found[CONSTANT]
    assert "L1/sharp = 176×" in constant.measured
    (figure5,) = found["Figure 5's equilibrium"]
    assert "fitted" in figure5.why and "u(T) = 0.83" in figure5.measured
    (invariance,) = found[INVARIANT]
    assert "plant-2/ic-4" in invariance.why
    (printed,) = found[EVERY_C]
    assert "3.06e-06" in printed.measured and "V1(η0) = 0.002" in printed.why
    (law,) = found[LAW]
    assert "ρ(offset, |e1 − e2|) = 0.9" in law.measured


def test_claims_that_fail_are_refuted() -> None:
    found = verdicts(paper_records(scale=5e-3, u_low=-0.2, hypothesis=1.4, exact_held=0.95))
    # |e| ~ Exp(5e-3): median 3.5e-3, outside the band on every reading.
    assert found[MEDIAN] == found[SHARE] == found[BAND] == ["refuted"]
    assert found["the control stays positive throughout (Figure 5)"] == ["refuted"]
    assert found[HYPOTHESIS] == ["reproduced"]
    assert "refuted" in found[BOUND]


def test_the_concentration_claim_shows_three_readings_with_their_numbers() -> None:
    # Median 8e-4 (inside the band) but only ~60 % within it: the readings disagree.
    found = checked([*accuracy("fno", "test", errors(8e-4 / np.log(2), 3000),
                               options=PAPER_OPTIONS)])
    (median,), (share,), (band,) = found[MEDIAN], found[SHARE], found[BAND]
    assert median.verdict == "reproduced" and "(inside ±1e-3)" in median.measured
    assert share.verdict == "refuted" and "share within ±1e-3 = 0.5" in share.measured
    assert band.verdict == "refuted" and "95 % of |e| within ±0.003" in band.measured
    for c in (median, share, band):
        assert c.p_value is not None and c.p_adjusted is not None


def test_the_paper_test_split_is_read_beside_the_board_s_test_split() -> None:
    records = [*accuracy("fno", "test", errors(1e-4), options=PAPER_OPTIONS),
               *accuracy("fno", "paper-test", errors(1e-4, 100), options=PAPER_OPTIONS)]
    (first, second) = checked(records)[SHARE]
    assert "paper-test, 100 cases" in first.measured and "test, 1000 cases" in second.measured


def test_an_eight_epoch_run_is_not_comparable_and_names_its_budget() -> None:
    quick = {"seed": 0, "budget": "quick", "epochs": 8}
    records = [*accuracy("fno", "test", errors(1e-4), options=quick,
                         in_force={"budget": "quick", "epochs": 8, "batch_size": 64}),
               metric("fno", "cost", "train_loss", 3.4e-5, options=quick,
                      in_force={"epochs": 8})]
    found = checked(records)
    (residuals,) = found[READINGS]
    assert residuals.verdict == "not comparable"
    assert "trained 8 epochs (budget quick), the paper's 100" in residuals.why
    (mse,) = found[MSE]
    assert mse.verdict == "not comparable" and "8 epochs" in mse.why
    # Without epochs in the records, the budget preset names the difference.
    found = checked(accuracy("fno", "test", errors(1e-4), options={"budget": "quick"}))
    assert "budget quick, not the paper's 100 epochs" in found[READINGS][0].why


def _suite(pairs: int) -> Suite:
    return Suite.model_validate({
        "name": "paper",
        "dataset": {"splits": {"train": {"size": 10}, "val": {"size": 5}, "test": {"size": 5},
                               "adaptive-train": {"size": pairs}}},
        "approximators": [{"name": "newton"},
                          {"name": "fno", "label": "fno-adaptive",
                           "train_split": "adaptive-train"}],
        "tasks": [{"name": "accuracy"}]})


def test_the_adaptive_fno_on_fewer_pairs_than_the_paper_is_not_comparable() -> None:
    found = checked(adaptive_fno(), suite=_suite(1000))
    for reading in ("MAE", "MSE"):
        (claim,) = found[f"{ADAPTIVE}, read as an {reading}"]
        assert claim.verdict == "not comparable"
        assert claim.why.startswith(
            "not comparable: trained on 1,000 of the paper's 20,000 pairs")
        assert claim.measured.startswith(f"{reading} = ")
    # Trained on fno-adaptive's split, it is no family-trained FNO either.
    assert found[READINGS][0].verdict == "not comparable"
    assert "adaptive-train" in found[READINGS][0].why
    # The configuration's own train_size is read first.
    assert "1,000 of the paper's 20,000" in checked(adaptive_fno(size=1000))[
        f"{ADAPTIVE}, read as an MAE"][0].why


def test_the_adaptive_fno_on_the_paper_s_pairs_is_judged_by_mae_and_mse() -> None:
    # |e| ~ Exp(1e-4): MAE 1e-4 and MSE 2e-8, both within a factor 2 of 2e-4.
    for found in (checked(adaptive_fno(), suite=_suite(20_000)),
                  checked(adaptive_fno(size=20_000))):
        (mae,), (mse,) = found[f"{ADAPTIVE}, read as an MAE"], found[f"{ADAPTIVE}, read as an MSE"]
        assert mae.verdict == mse.verdict == "reproduced"
        assert mae.p_adjusted is not None and mse.p_adjusted is not None
    # Read as an MSE, an MAE of 1e-2 (MSE 2e-4) is within the factor; as an MAE it is not.
    found = checked(adaptive_fno(size=20_000, scale=1e-2))
    assert found[f"{ADAPTIVE}, read as an MAE"][0].verdict == "refuted"
    assert found[f"{ADAPTIVE}, read as an MSE"][0].verdict == "reproduced"


def test_the_paper_protocol_row_gives_the_verdict_and_fno_a_secondary_reading() -> None:
    records = [*accuracy("fno", "test", errors(5e-3), options=PAPER_OPTIONS),
               *accuracy("neuralop-fno-paper-protocol", "test", errors(1e-4),
                         label="neuralop-fno-paper-protocol", approximator="neuralop-fno",
                         options=PAPER_OPTIONS)]
    found = checked(records)
    assert [c.verdict for c in found[SHARE]] == ["reproduced"]
    assert "neuralop-fno" in found[SHARE][0].measured
    (secondary,) = found[READINGS]
    assert secondary.verdict == "secondary reading" and "fno" in secondary.measured
    assert "leans refuted" not in secondary.why and "refuted" in secondary.why
    # Without the paper-protocol row the fno row's verdict says it is not the paper's model.
    alone = checked(records[:1])[SHARE][0]
    assert alone.verdict == "refuted" and "not the paper's model" in alone.why


def test_the_training_mse_is_compared_on_the_standardised_target_with_its_raw_value() -> None:
    records = [*accuracy("fno", "test", errors(1e-4), options=PAPER_OPTIONS),
               *(metric("fno", "cost", "train_loss", v, seed=s, options=PAPER_OPTIONS)
                 for s, v in enumerate((3e-5, 4e-5, 5e-5))),
               *(metric("fno", "cost", "target_std", 0.5, seed=s, options=PAPER_OPTIONS)
                 for s in range(3))]
    (mse,) = checked(records)[MSE]
    assert mse.verdict == "reproduced"
    assert "3.00e-05 to 5.00e-05 over 3 seeds" in mse.measured
    assert "raw 7.50e-06 to 1.25e-05" in mse.measured  # × 0.5²
    records[1:] = [metric("fno", "cost", "train_loss", 8e-6, options=PAPER_OPTIONS)]
    (mse,) = checked(records)[MSE]
    assert mse.verdict == "refuted" and "raw not recorded" in mse.measured
    assert "8.00e-06, 0.235× the paper's" in mse.measured
    (missing,) = checked([])[MSE]
    assert "records no training loss" not in missing.why


def _figure6(final_u: float, zeta_error: float, passed: float) -> list[MetricRecord]:
    # The closed loop's worst offset on the default plant: r(η∞) = 2.29 δ, as measured.
    delta = tuple(np.geomspace(1e-5, 1e-2, 13))
    curve = {"delta": delta, "mu_c": delta, "offset": tuple(2.29 * np.asarray(delta))}
    return [metric("exact", "closed-loop", "mu_c_curve", 13.0, "delta", series=curve),
            *(metric("fno", "adaptive", name, value, "figure6")
              for name, value in (("final_u_error", final_u), ("final_eta", final_u),
                                  ("final_zeta_error", zeta_error), ("min_u", 0.5),
                                  ("passed", passed)))]


def test_figure_6_is_judged_against_the_offset_its_own_error_predicts() -> None:
    records = _figure6(0.0139, 8e-3, passed=0.0)
    curve = offset_curve(records)
    assert curve is not None
    tol = figure6_tolerance(curve, 8e-3)  # 2.29 × 1.6e-2 / √2, past the curve's end
    assert tol == pytest.approx(2.29 * 1.6e-2 / np.sqrt(2)) and tol > 1e-2
    assert figure6_tolerance(curve, 1e-3) == pytest.approx(2.29 * 2e-3 / np.sqrt(2))
    # Missing u* by 0.0139 (the fixed 1e-2 failed it) with a final ζ̂ error of 8e-3.
    (claim,) = checked(records)[FIGURE6]
    assert claim.verdict == "reproduced" and f"against {tol:.3g}" in claim.measured
    # Within the fixed 1e-2 but far beyond what a 1e-5 error can explain.
    (claim,) = checked(_figure6(5e-3, 1e-5, passed=1.0))[FIGURE6]
    assert claim.verdict == "refuted"
    # Without the curve there is no tolerance to judge by.
    (claim,) = checked(_figure6(5e-3, 1e-5, passed=1.0)[1:])[FIGURE6]
    assert claim.verdict == "not testable here" and "mu_c_curve" in claim.why


def test_a_theorem_check_that_cannot_fail_is_never_reproduced() -> None:
    vacuous = [metric("exact", "closed-loop", "theorem_held", 1.0),
               metric("exact", "closed-loop", "theorem_informative", 0.0),
               metric("exact", "closed-loop", "theorem_bound_ratio", 25.0)]
    (claim,) = checked(vacuous)[BOUND]
    assert claim.verdict == "vacuous here" and "theorem_bound_ratio = 25" in claim.why
    (claim,) = checked(vacuous[:1])[BOUND]  # informativeness not recorded
    assert claim.verdict != "reproduced"
    informative = [vacuous[0], metric("exact", "closed-loop", "theorem_informative", 0.4)]
    (claim,) = checked(informative)[BOUND]
    assert claim.verdict == "reproduced" and "0.400" in claim.why


def test_holm_adjusts_upward_and_the_verdicts_use_the_adjusted_p() -> None:
    raw = np.array([0.01, 0.04, 0.03, 0.5])
    assert holm(raw) == pytest.approx([0.04, 0.09, 0.09, 0.5])
    assert (holm(raw) >= raw).all()
    # Raw p 0.03 and 0.04 (each "reproduced" alone); Holm over two: 0.06, 0.06.
    claims_in = [Claim("a", "", "", "", "inconclusive", "", test=OneSided(0.015, 0.99)),
                 Claim("b", "", "", "", "inconclusive", "", test=OneSided(0.02, 0.99)),
                 Claim("c", "", "", "", "finding", "")]
    a, b, c = decide(claims_in)
    assert (a.p_value, b.p_value) == pytest.approx((0.03, 0.04))
    assert (a.p_adjusted, b.p_adjusted) == pytest.approx((0.06, 0.06))
    assert a.verdict == b.verdict == "inconclusive" and c.verdict == "finding"
    assert decide(claims_in[:1])[0].verdict == "reproduced"
    # On a whole table: every tested claim's adjusted p is at least its raw one.
    table = claims(board_rows(paper_records(), {}), paper_records())
    tested = [t for t in table if t.p_value is not None]
    assert len(tested) == 3
    assert all(t.p_adjusted is not None and t.p_value is not None
               and t.p_adjusted >= t.p_value for t in tested)


def test_without_records_every_claim_says_what_is_missing() -> None:
    found = checked([])
    assert found and all(c.verdict == "not testable here" for v in found.values() for c in v)
    (residuals,) = found[RESIDUALS]
    assert residuals.why.startswith("no record of accuracy test/mae per case of fno")
    (bound,) = found[BOUND]
    assert bound.why == "no record of closed-loop theorem_held"


def test_publish_writes_claims_md_linked_from_the_readme(tmp_path: Path) -> None:
    folder = tmp_path / "paper"
    written = publish_suite(paper_records(), "paper", folder, {})
    assert folder / "CLAIMS.md" in written
    text = (folder / "CLAIMS.md").read_text()
    assert text.startswith("# The paper's claims, checked on suite paper")
    assert "| reproduced |" in text and "| refuted |" in text and "Verdict rules:" in text
    assert "Holm-adjusted" in text and "The table's 3 tests are one family" in text
    assert "(CLAIMS.md)" in (folder / "README.md").read_text()
    assert 'href="CLAIMS.md"' in (folder / "index.html").read_text()
    empty = claims_markdown("paper", [])
    assert "| claim | the paper | source | lsbench | verdict | why | p (raw; Holm) |" in empty
    assert "| reproduced |" not in empty
    assert "no p-value is shown" in empty and "0 tests" not in empty


def test_theorem_1_s_constants_show_l_beside_l1_with_the_task_s_one_estimator() -> None:
    base = [metric("exact", "lipschitz", name, value, "in-distribution")
            for name, value in (("L1", 4.2), ("sharp_constant", 2.75), ("L", 1.05e5))]
    (constant,) = checked(base)[CONSTANT]  # older records: L1 and L over the sharp constant
    assert "L1/sharp = 1.53×" in constant.measured and "L = 1.05e+05 (3.82e+04× sharp)" in (
        constant.measured)
    estimators = [metric("exact", "lipschitz", name, value, "in-distribution")
                  for name, value in (("L1_over_sharp", 2.18), ("L_over_sharp", 3.8e4))]
    (constant,) = checked(base + estimators)[CONSTANT]
    assert "L1/sharp = 2.18×" in constant.measured and "(3.8e+04× sharp)" in constant.measured
    assert "(L1_over_sharp)" in constant.why
