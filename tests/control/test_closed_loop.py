"""Scores, failure records, and the ``lsbench simulate`` command end to end."""

from __future__ import annotations

import json

import numpy as np
import pytest

from lsbench.cli import main
from lsbench.control import (
    ClosedLoopCase,
    Trajectory,
    compare_with_exact,
    default_plant,
    run_closed_loop,
    score,
    stability_constants,
)
from lsbench.control.metrics import DEFAULT_TOL
from lsbench.grid import age_grid
from lsbench.operators import lotka_sharpe


@pytest.fixture(scope="module")
def plant():
    return default_plant(age_grid(n=101))


def _synthetic(eq, r_values, t):
    """A trajectory whose η gives r(η) = r_values exactly (η1 = 0, φ2 = r)."""
    b = eq.gamma1 * eq.x2star0
    eta = np.stack([np.zeros_like(t), np.log1p(r_values / b)], axis=-1)
    return Trajectory(model="reduced", actuation="raw", horizon=float(t[-1]), t=t,
                      u=np.full(t.size, 0.5), eta=eta)


def test_score_settling_time_and_ultimate_bound(plant):
    eq = plant.steady_state(8.45)
    k = stability_constants(eq)
    t = np.linspace(0, 10, 1001)
    r = 0.5 * np.exp(-t)
    m = score(_synthetic(eq, r, t), eq, k, label="x", ic="manual", tol=1e-2)
    assert m.settling_time == pytest.approx(np.log(50), abs=0.011)
    assert m.ultimate_bound == pytest.approx(0.5 * np.exp(-8.0), rel=1e-9)
    assert m.passed and m.stays_in_omega_c and m.min_u == 0.5 and m.u_violations == 0
    bumped = r.copy()
    bumped[-1] = 0.05
    m = score(_synthetic(eq, bumped, t), eq, k, label="x", ic="manual", tol=1e-2)
    assert m.settling_time is None and not m.passed and m.stays_in_omega_c


def test_negative_dilution_fails_only_in_raw_mode(plant):
    eq = plant.steady_state(8.45)
    k = stability_constants(eq)
    t = np.linspace(0, 10, 101)
    traj = _synthetic(eq, np.zeros_like(t), t)
    u = traj.u.copy()
    u[3] = -0.1
    raw = Trajectory(**{**traj.__dict__, "u": u})
    sat = Trajectory(**{**traj.__dict__, "u": u, "actuation": "saturated"})
    assert not score(raw, eq, k, label="x", ic="m").passed
    m = score(sat, eq, k, label="x", ic="m")
    assert m.passed and m.u_violations == 1 and m.negative_time == pytest.approx(0.1)
    assert m.first_violation == pytest.approx(0.3)


def test_failures_are_recorded_and_the_batch_runs_on(plant):
    good = ClosedLoopCase("good", plant, 8.45, ic="perturbed")
    infeasible = ClosedLoopCase("infeasible", plant, 1.0)

    def flaky(k, mu, a):
        return np.tile([np.nan, 1.0], len(k) // 2)

    def raising(k, mu, a):
        raise RuntimeError("model file corrupt")

    def huge(k, mu, a):
        return np.tile([-5000.0, 1.0], len(k) // 2)

    for fn, reason in [(flaky, "non-finite"), (raising, "model file corrupt"),
                       (huge, "unusable")]:
        out = compare_with_exact([good, infeasible], fn, label="bad", horizon=1.0)
        assert not out[0].approx.completed and reason in out[0].approx.failure
        assert out[0].exact.completed
        assert "infeasible" in out[1].approx.failure and "infeasible" in out[1].exact.failure
        json.dumps([c.to_dict() for c in out])


def test_near_exact_approximator_scores_like_exact(plant):
    case = ClosedLoopCase("fig5", plant, 8.45)
    [cmp] = compare_with_exact([case], lambda k, mu, a: lotka_sharpe(k, mu, a) - 1e-4,
                               label="biased", horizon=25.0)
    assert cmp.exact.passed and cmp.approx.passed
    assert cmp.approx.e1 == pytest.approx(1e-4, rel=1e-6)
    assert cmp.approx.ultimate_bound > cmp.exact.ultimate_bound
    assert abs(cmp.approx.min_u - cmp.exact.min_u) < 1e-2
    reduced = run_closed_loop(case, model="reduced", horizon=25.0)
    assert reduced.metrics.passed and reduced.metrics.final_rel_l2 is None


def test_cli_json_and_trajectory(tmp_path, capsys):
    out, fig = tmp_path / "traj.npz", tmp_path / "fig.png"
    code = main(["simulate", "--horizon", "3", "--error", "0.001", "-0.001", "--json",
                 "--out", str(out), "--plot", str(fig)])
    assert code == 0
    report = json.loads(capsys.readouterr().out)
    for key in ("min_u", "ultimate_bound", "settling_time", "stays_in_omega_c", "passed",
                "final_rel_l2", "c_star"):
        assert key in report
    assert report["e1"] == pytest.approx(0.001) and report["e2"] == pytest.approx(-0.001)
    with np.load(out) as data:
        assert data["eta"].shape == (data["t"].size, 2) and data["u"].shape == data["t"].shape
        assert data["x1"].shape[1] == 501 and data["x2"].shape == data["x1"].shape
    assert fig.stat().st_size > 1000


def test_cli_reduced_with_plant_file(tmp_path, capsys, plant):
    path = plant.save(tmp_path / "plant.npz")
    code = main(["simulate", "--model", "reduced", "--plant", str(path), "--eta0", "0.2",
                 "-0.1", "--horizon", "20", "--json"])
    assert code == 0
    report = json.loads(capsys.readouterr().out)
    assert report["passed"] and report["final_rel_l2"] is None


@pytest.mark.parametrize("argv, message", [
    (["--x1star0", "1.0"], "infeasible"),
    (["--error", "0", "-1.5", "--horizon", "30"], "blew up"),
    (["--beta", "0.001"], "beta"),
    (["--plant", "missing.npz"], "cannot read plant"),
    (["--ic", "sideways"], "unknown initial condition"),
])
def test_cli_bad_input_exits_2(argv, message, capsys):
    assert main(["simulate", "--horizon", "2", *argv]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_default_tolerance_is_documented():
    assert DEFAULT_TOL == 1e-2


def test_cli_with_a_registered_approximator(capsys):
    """A numeric plugin's ζ̂ agrees with the exact operator, so it scores like exact."""
    code = main(["simulate", "--approximator", "bisection", "--model", "reduced",
                 "--horizon", "20", "--json"])
    assert code == 0
    report = json.loads(capsys.readouterr().out)
    assert report["label"] == "bisection" and report["passed"]
    assert abs(report["e1"]) < 1e-4 and abs(report["e2"]) < 1e-4


def test_cli_unknown_approximator_exits_2(capsys):
    assert main(["simulate", "--approximator", "no-such-thing", "--horizon", "1"]) == 2
    assert "no-such-thing" in capsys.readouterr().err


def test_cli_adaptive(tmp_path, capsys):
    out = tmp_path / "adaptive.npz"
    code = main(["simulate", "--model", "adaptive", "--horizon", "0.2", "--json", "--out",
                 str(out)])
    assert code == 0
    report = json.loads(capsys.readouterr().out)
    assert report["model"] == "adaptive" and report["completed"]
    with np.load(out) as data:
        assert data["zeta_hat"].shape == (data["t"].size, 2)


def test_cli_initial_condition_file(tmp_path, capsys, plant):
    eq = default_plant().steady_state(8.45)
    path = tmp_path / "ic.npz"
    np.savez(path, x1=1.5 * eq.x1star, x2=0.7 * eq.x2star)
    assert main(["simulate", "--ic", str(path), "--horizon", "20", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["ic"] == str(path) and report["passed"]
    np.savez(path, x1=eq.x1star, x2=-eq.x2star)
    assert main(["simulate", "--ic", str(path), "--horizon", "1"]) == 2
    assert "x2 has a negative value" in capsys.readouterr().err


def test_the_batched_loop_matches_the_per_case_loop():
    """The batch (PDE by characteristics, reduced model by fixed-step RK4) against the
    case-by-case path (reduced model by LSODA at rtol 1e-8): same pass/fail, and scores
    within 1e-6 relative (PDE: the same scheme, so to rounding)."""
    from oracles import compare_with_exact_per_case

    from lsbench.tasks.closed_loop import closed_loop_cases

    cases = closed_loop_cases(2, 7, 101, 1.0, 2)

    def fn(k, mu, a):
        return lotka_sharpe(k, mu, a) - 0.05

    for model, rtol in (("reduced", 1e-6), ("pde", 1e-10)):
        batch = compare_with_exact(cases, fn, label="x", model=model, horizon=15.0)
        loop = compare_with_exact_per_case(cases, fn, label="x", model=model, horizon=15.0)
        for b, s in zip(batch, loop, strict=True):
            for one, two in ((b.approx, s.approx), (b.exact, s.exact)):
                assert one.passed == two.passed and one.completed == two.completed
                if one.completed:
                    assert one.min_u == pytest.approx(two.min_u, rel=rtol, abs=1e-9)
                    assert one.ultimate_bound == pytest.approx(two.ultimate_bound, rel=rtol,
                                                               abs=1e-9)


def test_the_batched_reduced_model_stops_a_blow_up_like_lsoda(plant):
    from lsbench.control import approximate_controller, simulate_reduced
    from lsbench.control.reduced import simulate_reduced_batch

    eq = plant.steady_state(8.45)
    law = approximate_controller(plant, 8.45, [eq.zeta1 + 0.9, eq.zeta2 - 0.9]).reduced(eq)
    good = approximate_controller(plant, 8.45, [eq.zeta1, eq.zeta2]).reduced(eq)
    bad, fine = simulate_reduced_batch([eq, eq], [law, good], [[0.3, -0.2], [0.3, -0.2]], 25.0)
    single = simulate_reduced(eq, law, [0.3, -0.2], 25.0)
    assert (bad.failure is None) == (single.failure is None)
    assert fine.completed and fine.t.size == 2501
