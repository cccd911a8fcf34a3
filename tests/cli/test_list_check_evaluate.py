"""``lsbench list``, ``check`` and ``evaluate``, and the scores they print."""

from __future__ import annotations

import json
import math
import re
import textwrap
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from lsbench_plugins.euler_lotka import EulerLotka

from lsbench.cli import main
from lsbench.errors import InputError
from lsbench.operators import lotka_sharpe
from lsbench.plugins import clear_registry_cache
from lsbench.tasks.evaluate import Scores, load_evaluation_data, residuals, score
from lsbench.testing import tiny_labelled_set

DATA = tiny_labelled_set(24, n=101, seed=7)
BROKEN = """
    import numpy as np
    from lsbench.approximator import Approximator
    from lsbench.hookspecs import hookimpl

    class Sloppy(Approximator):
        name = "sloppy"
        def predict(self, k, mu, a):
            return np.asarray(k, dtype=np.float32).sum(axis=-1)  # float32: fails the kit

    @hookimpl
    def register_approximators(register):
        register(Sloppy)
"""


@pytest.fixture(autouse=True)
def _registry(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("LSBENCH_PLUGINS", "newton,chebyshev,euler-lotka,fno")
    clear_registry_cache()


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def npz(path: Path, **arrays: object) -> Path:
    np.savez(path, **arrays)  # type: ignore[arg-type]
    return path


# -- the scores ---------------------------------------------------------------------------

def test_scores_closed_form() -> None:
    zeta = DATA.zeta[:4]
    errors = np.array([0.1, -0.2, 0.3, -0.4])
    got = score(zeta + errors, zeta, DATA.k[:4], DATA.mu[:4], DATA.a)
    assert got.mae == pytest.approx(0.25) and got.max_abs == pytest.approx(0.4)
    assert got.rmse == pytest.approx(math.sqrt((0.01 + 0.04 + 0.09 + 0.16) / 4))
    # 95th percentile of (0.1, 0.2, 0.3, 0.4), linear: 0.3 + 0.85 * (0.4 - 0.3).
    assert got.p95_abs == pytest.approx(0.385) and got.count == 4
    assert got.mean_residual > 0 and got.max_residual >= got.mean_residual


def test_residual_is_zero_at_the_root_and_inf_when_unrepresentable() -> None:
    exact = score(DATA.zeta, DATA.zeta, DATA.k, DATA.mu, DATA.a)
    assert exact.mae == 0.0 and exact.max_residual < 1e-12
    wild = residuals(DATA.k[:2], DATA.mu[:2], np.array([DATA.zeta[0], -1e4]), DATA.a)
    assert wild[0] < 1e-12 and wild[1] == np.inf


@settings(max_examples=30, deadline=None)
@given(errors=st.lists(st.floats(-1.0, 1.0), min_size=1, max_size=24))
def test_score_orderings(errors: list[float]) -> None:
    e = np.array(errors)
    n = e.size
    got = score(DATA.zeta[:n] + e, DATA.zeta[:n], DATA.k[:n], DATA.mu[:n], DATA.a)
    assert got.mae <= got.rmse * (1 + 1e-12) + 1e-300
    assert got.rmse <= got.max_abs * (1 + 1e-12) + 1e-300
    assert got.p95_abs <= got.max_abs and got.count == n
    assert got.max_abs == pytest.approx(np.abs(e).max(), abs=1e-15)


def test_score_rejects_mismatched_shapes() -> None:
    with pytest.raises(InputError, match="zeta_hat has shape \\(3,\\) and zeta shape \\(4,\\)"):
        score(DATA.zeta[:3], DATA.zeta[:4], DATA.k[:4], DATA.mu[:4], DATA.a)


def test_missing_zeta_is_labelled_by_the_exact_operator(tmp_path: Path) -> None:
    data = load_evaluation_data(npz(tmp_path / "d.npz", a=DATA.a, k=DATA.k, mu=DATA.mu))
    assert not data.labelled
    np.testing.assert_array_equal(data.zeta, lotka_sharpe(DATA.k, DATA.mu, DATA.a))
    single = load_evaluation_data(npz(tmp_path / "s.npz", a=DATA.a, k=DATA.k[0], mu=DATA.mu[0],
                                      zeta=DATA.zeta[:1]))
    assert single.k.shape == (1, DATA.a.size) and single.labelled


# -- lsbench list ---------------------------------------------------------------------------

def test_list_json_has_the_documented_keys(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(capsys, "list", "--json")
    assert code == 0
    rows = {row["name"]: row for row in json.loads(out)}
    assert set(rows) == {"newton", "chebyshev", "euler-lotka", "fno"}
    for row in rows.values():
        assert {"name", "version", "kind", "tags", "provider", "distribution"} <= set(row)
        assert row["status"] == "ok" and row["distribution"] == "lsbench"
    assert rows["fno"]["kind"] == "learned" and rows["newton"]["kind"] == "numeric"
    assert rows["newton"]["tags"] == ["differentiable", "resolution-independent"]
    assert rows["euler-lotka"]["provider"] == "euler-lotka"


def test_list_shows_failed_plugins(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    broken = tmp_path / "broken.py"
    broken.write_text("raise RuntimeError('this plugin is broken')\n")
    code, out, err = run(capsys, "list", "--json", "--plugin", str(broken))
    assert code == 0
    failed = [row for row in json.loads(out) if row["status"] == "failed"]
    assert [(r["provider"], r["path"], r["name"]) for r in failed] == [
        ("broken.py", str(broken), None)]
    assert "RuntimeError: this plugin is broken" in failed[0]["error"]
    assert "this plugin is broken" in err
    code, out, _ = run(capsys, "list", "--plugin", str(broken))
    assert "failed" in out and "this plugin is broken" in out and "chebyshev" in out


# -- lsbench check --------------------------------------------------------------------------

def test_check_passes_a_conforming_approximator(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(capsys, "check", "chebyshev", "--option", "degree=12", "--format",
                       "table")
    assert code == 0
    assert re.search(r"^PASS\s+check_batch_invariance", out, re.M) and "FAIL" not in out


def test_check_fails_a_broken_plugin(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "sloppy.py"
    path.write_text(textwrap.dedent(BROKEN))
    code, out, _ = run(capsys, "check", "sloppy", "--plugin", str(path), "--json")
    assert code == 1
    results = {r["check"]: r for r in json.loads(out)}
    assert not results["check_output_shape_dtype_finite"]["passed"]
    assert "float32" in results["check_output_shape_dtype_finite"]["error"]
    assert results["check_class_attributes"]["passed"]


@pytest.mark.parametrize(("argv", "message"), [
    (["check", "nope"], "unknown approximator 'nope'"),
    (["check", "chebyshev", "--option", "degree=1"], "invalid option 'degree'"),
    (["check", "chebyshev", "--plugin", "/no/such/file.py"], "no such file"),
])
def test_check_bad_input_exits_2(capsys: pytest.CaptureFixture[str], argv: list[str],
                                 message: str) -> None:
    code, _, err = run(capsys, *argv)
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1


# -- lsbench evaluate -----------------------------------------------------------------------

def test_evaluate_json_scores(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = npz(tmp_path / "cases.npz", a=DATA.a, k=DATA.k, mu=DATA.mu, zeta=DATA.zeta)
    code, out, _ = run(capsys, "evaluate", "euler-lotka", "--data", str(path), "--json",
                       "--option", "order=1")
    assert code == 0
    scores = json.loads(out)
    assert set(Scores.model_fields) == set(scores)
    zeta1 = EulerLotka(order=1).predict(DATA.k, DATA.mu, DATA.a)
    errors = np.abs(zeta1 - DATA.zeta)
    assert scores["count"] == 24
    assert scores["mae"] == pytest.approx(errors.mean(), rel=1e-12)
    assert scores["max_abs"] == pytest.approx(errors.max(), rel=1e-12)
    assert scores["p95_abs"] == pytest.approx(np.percentile(errors, 95), rel=1e-12)


def test_evaluate_without_zeta_uses_exact_labels(tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    path = npz(tmp_path / "cases.npz", a=DATA.a, k=DATA.k, mu=DATA.mu)
    code, out, _ = run(capsys, "evaluate", "newton", "--data", str(path), "--format", "table")
    assert code == 0
    assert "labels: exact operator" in out and "24 cases" in out
    values = dict(line.split() for line in out.splitlines()[3:])
    assert set(values) == {"mae", "rmse", "max_abs", "p95_abs", "mean_residual", "max_residual",
                           "count"}
    assert float(values["mae"]) == 0.0 and float(values["max_residual"]) < 1e-12


def test_evaluate_learned_needs_a_checkpoint(tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    path = npz(tmp_path / "cases.npz", a=DATA.a, k=DATA.k, mu=DATA.mu)
    code, _, err = run(capsys, "evaluate", "fno", "--data", str(path))
    assert code == 2 and "pass --checkpoint" in err


@pytest.mark.parametrize(("arrays", "message"), [
    ({"a": DATA.a, "k": DATA.k}, "lacks mu"),
    ({"a": DATA.a, "k": np.where(np.arange(101) == 5, np.nan, DATA.k), "mu": DATA.mu},
     "k has a non-finite value nan at index 5 of sample 0"),
    ({"a": DATA.a, "k": DATA.k, "mu": -DATA.mu}, "mu has a negative value"),
    ({"a": DATA.a, "k": DATA.k, "mu": DATA.mu, "zeta": DATA.zeta[:5]},
     "zeta has 5 labels for 24 cases"),
    ({"a": DATA.a[::-1], "k": DATA.k, "mu": DATA.mu}, "must start at age 0"),
    ({"a": DATA.a, "k": DATA.k, "mu": DATA.mu[:3]}, "k has shape (24, 101) but mu has shape"),
])
def test_evaluate_bad_data_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                   arrays: dict[str, object], message: str) -> None:
    path = npz(tmp_path / "bad.npz", **arrays)
    code, out, err = run(capsys, "evaluate", "newton", "--data", str(path))
    assert code == 2 and out == ""
    assert message in err and len(err.strip().splitlines()) == 1


def test_evaluate_unreadable_or_missing_file_exits_2(tmp_path: Path,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    junk = tmp_path / "junk.npz"
    junk.write_text("not a zip")
    code, _, err = run(capsys, "evaluate", "newton", "--data", str(junk))
    assert code == 2 and "not a readable .npz" in err
    code, _, err = run(capsys, "evaluate", "newton", "--data", str(tmp_path / "absent.npz"))
    assert code == 2 and "no such file" in err
    objects = tmp_path / "objects.npz"
    np.savez(objects, a=DATA.a, k=np.array([object()] * 3), mu=DATA.mu)
    code, _, err = run(capsys, "evaluate", "newton", "--data", str(objects))
    assert code == 2 and "without pickled objects" in err
