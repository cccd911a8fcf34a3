"""`lsbench reproduce DIR`: a published board re-run here, compared within declared tolerances.

One tiny board is made once for the module: a suite of two numeric approximators and a
learned one (krr-laplace, fitted by the runner and saved as checkpoints), every built-in
task at small sizes, published with `lsbench export` and shipped with the checkpoint of
seed 0 only. Each test reproduces a copy of it, some with one published value altered.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import reprokit
from reprokit import SUITE

from lsbench.cli import main
from lsbench.components import (
    DEFAULT_TOLERANCE,
    NOT_JUDGED,
    ZETA_ATOL,
    Metric,
    MetricSpec,
    PerCase,
    metric_tolerance,
)
from lsbench.plugins import get_registry
from lsbench.report.reproduce import compare, summarise
from lsbench.storage.records import MetricRecord, ResultsFile

# The tiny board's fixtures (made once per module), copies of it, its data: reprokit's.
data_dir = reprokit.data_dir
_data = reprokit._data
board = reprokit.board
copy_board = reprokit.copy_board


def reproduce(folder: Path, *flags: str,
              capsys: pytest.CaptureFixture[str]) -> tuple[int, dict[str, Any]]:
    # The board ships krr-laplace's seed 0 only: its seed 1 is skipped, and accepted.
    code = main(["reproduce", str(folder), "--in-process", "--quiet", "--format", "json",
                 "--allow-skip", *flags])
    return code, json.loads(capsys.readouterr().out)


def rows(payload: dict[str, Any], task: str, metric: str, kind: str = "value") -> list[Any]:
    return [r for r in payload["metrics"]
            if (r["task"], r["metric"], r["kind"]) == (task, metric, kind)]


def _is(record: Any, task: str, approximator: str, seed: int, metric: str) -> bool:
    return (isinstance(record, MetricRecord) and record.cell.task == task
            and record.cell.approximator == approximator and record.cell.seed == seed
            and record.metric.name == metric)


def shift_per_case(approximator: str, by: Callable[[np.ndarray], float]) -> Callable[..., Any]:
    """An edit adding ``by(|e|)`` to the third per-case |e| of ``approximator``'s test MAE."""
    def edit(record: Any) -> Any:
        if not _is(record, "accuracy", approximator, 0, "mae"):
            return record
        values = record.metric.per_case.values().copy()
        values[2] += by(values)
        per_case = PerCase.encode(record.metric.per_case.kind, values)
        return record.model_copy(update={"metric": record.metric.model_copy(
            update={"per_case": per_case})})

    return edit


# -- the command -------------------------------------------------------------------------


def _listing(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file()}


def test_a_board_reproduces_within_tolerance(board: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    before = _listing(board)
    code, payload = reproduce(board, capsys=capsys)
    assert code == 0 and payload["exit_code"] == 0, payload["failed_cells"]
    # Every task and both kinds ran: numeric cells directly, the learned one from its
    # checkpoint; the learned seed without a checkpoint is skipped, not failed.
    assert {r["task"] for r in payload["metrics"]} == {t["name"] for t in SUITE["tasks"]}
    assert payload["skipped"] == [{"approximator": "krr-laplace", "seed": 1, "reason":
                                   "learned, no checkpoint in the board: it would need "
                                   "training"}]
    assert not payload["failed_cells"]
    learned = [c for c in payload["checks"] if c["approximator"] == "krr-laplace"]
    assert learned and {c["seed"] for c in learned} == {0}
    per_case = rows(payload, "accuracy", "mae", "abs_error")
    assert per_case and per_case[0]["values"] == 3 * 24 and per_case[0]["status"] == "ok"
    assert all(r["ok"] for r in payload["metrics"])
    assert {m["role"] for m in payload["machines"]} == {"board", "reproduction"}
    assert _listing(board) == before  # nothing is written into the board


def test_an_altered_per_case_value_fails_and_names_the_metric(
        copy_board: Callable[..., Path], capsys: pytest.CaptureFixture[str]) -> None:
    # Ten times krr-laplace's tolerance: 2e-3 of its own max |e| (and the label floor).
    folder = copy_board(shift_per_case("krr-laplace",
                                       lambda e: 10 * (ZETA_ATOL + 2e-3 * e.max())))
    code = main(["reproduce", str(folder), "--in-process", "--quiet", "--task", "accuracy",
                 "--format", "md"])
    out = capsys.readouterr().out
    assert code == 1
    failing = [line for line in out.splitlines() if "| FAIL |" in line]
    assert len(failing) == 1, out
    assert "mae · abs\\_error (per case)" in failing[0]
    assert "krr-laplace · seed 0 · test" in failing[0]
    heading = next(line for line in out.splitlines() if line.startswith("## reproduce"))
    assert "1 of " in heading and "metrics out of tolerance" in heading


@pytest.mark.parametrize(("approximator", "factor", "code"), [
    ("krr-laplace", 0.5, 0), ("krr-laplace", 2.0, 1),
    # A numeric approximator's |e| is held to the label floor, ZETA_ATOL.
    ("chebyshev", 0.5, 0), ("chebyshev", 2.0, 1),
])
def test_a_declared_tolerance_is_honoured(approximator: str, factor: float, code: int,
                                          copy_board: Callable[..., Path],
                                          capsys: pytest.CaptureFixture[str]) -> None:
    learned = approximator == "krr-laplace"

    def tolerance(e: np.ndarray) -> float:
        return ZETA_ATOL + (2e-3 * float(e.max()) if learned else 1e-12 * float(e.max()))

    shifts: list[float] = []

    def shift(e: np.ndarray) -> float:
        shifts.append(factor * tolerance(e))
        return shifts[-1]

    folder = copy_board(shift_per_case(approximator, shift))
    got, payload = reproduce(folder, "--task", "accuracy", "--approximator", approximator,
                             capsys=capsys)
    assert got == code
    (row,) = rows(payload, "accuracy", "mae", "abs_error")
    # The shift is what it reports, within the rounding of the values' own noise.
    assert row["deviation"] == pytest.approx(shifts[0], rel=1e-3, abs=ZETA_ATOL / 100)
    assert row["allowed"] == pytest.approx(shifts[0] / factor, rel=1e-9)
    assert row["status"] == ("ok" if code == 0 else "FAIL")


def test_timings_and_memory_are_reported_never_judged(
        copy_board: Callable[..., Path], capsys: pytest.CaptureFixture[str]) -> None:
    def slower(record: Any) -> Any:
        if not isinstance(record, MetricRecord) or record.cell.task != "cost":
            return record
        if record.metric.name in ("latency_batch1_s", "throughput_per_s",
                                  "peak_traced_memory_bytes", "throughput_batch"):
            metric = record.metric.model_copy(update={"value": record.metric.value * 1e3 + 1})
            return record.model_copy(update={"metric": metric})
        return record

    code, payload = reproduce(copy_board(slower), "--task", "cost", capsys=capsys)
    assert code == 0
    for name in ("latency_batch1_s", "throughput_per_s", "peak_traced_memory_bytes",
                 "throughput_batch"):
        (row,) = rows(payload, "cost", name)
        assert row["status"] == "not judged" and row["deviation"] > 0, row


def test_a_kept_store_holds_the_reproduction_and_the_scratch_goes(
        board: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    import tempfile

    from lsbench.storage.store import Store

    scratch = tmp_path / "tmp"
    scratch.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))
    store = tmp_path / "kept.sqlite"
    code, _ = reproduce(board, "--task", "accuracy", "--approximator", "newton", "--store",
                        str(store), capsys=capsys)
    assert code == 0
    assert not list(scratch.iterdir())
    with Store(store) as opened:
        assert {(r.cell.task, r.cell.approximator) for r in opened.records()} == {
            ("accuracy", "newton")}


def _not_a_board(root: Path, what: str) -> Path:
    """A path that is not a board: missing, a file, an empty folder, a bad results.json."""
    path = root / what
    if what == "file":
        path.write_text("x")
    elif what != "missing":
        path.mkdir()
    if what == "schema":
        (path / "results.json").write_text('{"suite": "x", "records": 3}')
    return path


@pytest.mark.parametrize(("what", "message"), [
    ("missing", "does not exist"), ("file", "is not a folder"),
    ("empty", "no results.json"), ("schema", "does not match the results schema"),
])
def test_bad_input_exits_2_with_one_line(what: str, message: str, tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["reproduce", str(_not_a_board(tmp_path, what))]) == 2
    err = capsys.readouterr().err
    assert message in err and err.startswith("lsbench reproduce: error:")
    assert len(err.strip().splitlines()) == 1


def test_a_board_of_an_unknown_suite_needs_its_suite_and_selections_must_exist(
        copy_board: Callable[..., Path], capsys: pytest.CaptureFixture[str]) -> None:
    folder = copy_board()
    suite = (folder / "suite.json").rename(folder.parent / "elsewhere.json")
    assert main(["reproduce", str(folder), "--quiet"]) == 2
    assert "pass --suite FILE" in capsys.readouterr().err
    given = ["reproduce", str(folder), "--suite", str(suite), "--quiet", "--in-process"]
    assert main([*given, "--task", "nope"]) == 2
    assert "board has no task 'nope'" in capsys.readouterr().err
    assert main([*given, "--task", "accuracy", "--split", "nope"]) == 2
    assert "task 'accuracy' evaluates none of them" in capsys.readouterr().err
    assert main([*given, "--task", "accuracy", "--approximator", "newton"]) == 0


# -- the comparison ------------------------------------------------------------------------

QUICK = Path(__file__).resolve().parents[2] / "leaderboards" / "quick" / "results.json"


@pytest.fixture(scope="module")
def declarations() -> dict[str, tuple[MetricSpec, ...]]:
    return get_registry().metric_declarations()


@pytest.fixture(scope="module")
def closed_loop_record() -> MetricRecord:
    """A per-case 0/1 share of 500 cases, 450 of them 1: the accuracy task's
    ``frac_within_1e-3`` of the test split, on a cell of the quick board."""
    results = ResultsFile.model_validate_json(QUICK.read_text())
    base = next(r for r in results.records
                if _is(r, "accuracy", "newton", 0, "max_abs") and r.metric.split == "test")
    values = np.ones(500)
    values[::10] = 0.0
    metric = Metric(name="frac_within_1e-3", value=float(values.mean()), unit="1",
                    split="test", better="higher", per_case=PerCase.encode("share", values))
    return base.model_copy(update={"metric": metric})


def _with_cases(record: MetricRecord, values: np.ndarray) -> MetricRecord:
    kind = record.metric.per_case.kind if record.metric.per_case else "share"
    metric = record.metric.model_copy(update={"value": float(np.nanmean(values)),
                                              "per_case": PerCase.encode(kind, values)})
    return record.model_copy(update={"metric": metric})


@pytest.mark.parametrize(("flipped", "ok"), [(0, True), (10, True), (11, False)])
def test_pass_fail_flips_are_allowed_up_to_the_declared_fraction(
        closed_loop_record: MetricRecord, flipped: int, ok: bool,
        declarations: dict[str, tuple[MetricSpec, ...]]) -> None:
    published = closed_loop_record.metric.per_case.values()  # type: ignore[union-attr]
    assert published.size == 500  # 2 % of 500: ten flips allowed
    moved = published.copy()
    moved[np.flatnonzero(published == 1.0)[:flipped]] = 0.0  # cases now outside
    checks = compare([closed_loop_record], [_with_cases(closed_loop_record, moved)],
                     declarations)
    assert [c.ok for c in checks] == [ok, ok]
    assert checks[1].beyond == flipped and checks[1].allowed_beyond == 10


def test_a_nan_where_a_number_was_published_is_beyond(
        closed_loop_record: MetricRecord, declarations: dict[str, tuple[MetricSpec, ...]]) -> None:
    moved = closed_loop_record.metric.per_case.values().copy()  # type: ignore[union-attr]
    moved[0] = np.nan
    (_, per_case) = compare([closed_loop_record], [_with_cases(closed_loop_record, moved)],
                            declarations)
    assert per_case.beyond == 1 and per_case.ok  # one of ten allowed flips


def test_without_its_declarations_a_metric_gets_the_default_tolerance(
        closed_loop_record: MetricRecord) -> None:
    # No flips are allowed by default: one flip is beyond, though the task allows two.
    moved = closed_loop_record.metric.per_case.values().copy()  # type: ignore[union-attr]
    moved[np.flatnonzero(moved == 1.0)[:1]] = 0.0
    checks = compare([closed_loop_record], [_with_cases(closed_loop_record, moved)], {})
    assert [c.ok for c in checks] == [False, False]


def test_a_metric_the_reproduction_lacks_is_missing(
        closed_loop_record: MetricRecord, declarations: dict[str, tuple[MetricSpec, ...]]) -> None:
    (check,) = compare([closed_loop_record], [], declarations)
    assert check.problem == "missing" and not check.ok
    (row,) = summarise([check])
    assert row.status == "missing"


def test_every_built_in_metric_declares_its_tolerance_and_why(
        declarations: dict[str, tuple[MetricSpec, ...]]) -> None:
    for task in ("accuracy", "cost", "lipschitz", "closed-loop", "adaptive"):
        assert declarations[task], task
        for spec in declarations[task]:
            assert spec.tolerance is not None, (task, spec.name)
            assert spec.tolerance.why, (task, spec.name)
            if spec.unit in ("s", "1/s", "bytes"):
                assert not spec.tolerance.judged, (task, spec.name)


def test_an_undeclared_metric_gets_the_documented_default(
        declarations: dict[str, tuple[MetricSpec, ...]]) -> None:
    assert metric_tolerance((), "score") == DEFAULT_TOLERANCE
    assert metric_tolerance((), "wall", unit="s") == NOT_JUDGED
    assert metric_tolerance(declarations["accuracy"], "no_such_metric", unit="bytes") == NOT_JUDGED
