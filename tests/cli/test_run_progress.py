"""`lsbench run`'s progress where stderr is no terminal, and the publish command it suggests."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from runnerkit import N, exact_and_broken_plugin

from lsbench.cli import main
from lsbench.cli.run import _CellLines, _publish_hint


@pytest.fixture
def tiny(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> dict[str, Path]:
    monkeypatch.setenv("LSBENCH_PLUGINS", "")
    monkeypatch.setenv("LSBENCH_DATA", str(tmp_path / "data"))
    plugin = tmp_path / "tiny.py"
    plugin.write_text(exact_and_broken_plugin("tiny"))
    suite = tmp_path / "tiny.json"
    suite.write_text(json.dumps({
        "name": "tiny", "reference": "tiny-exact",
        "dataset": {"n": N, "splits": {"test": {"size": 12}}, "train_split": None,
                    "val_split": None},
        "approximators": [{"name": "tiny-exact"}, {"name": "tiny-broken"}],
        "tasks": [{"name": "accuracy"}, {"name": "cost", "options": {"repeats": 2,
                                                                     "throughput_batch": 20}}],
    }))
    return {"plugin": plugin, "suite": suite, "store": tmp_path / "r.sqlite"}


def _args(tiny: dict[str, Path], *extra: str) -> list[str]:
    return ["run", "--suite", str(tiny["suite"]), "--plugin", str(tiny["plugin"]),
            "--store", str(tiny["store"]), "--in-process", *extra]


LINE = re.compile(r"^\[(\d+)/4\] (tiny-\w+) · (accuracy|cost) · seed 0: (ok|failed) in "
                  r"\d+\.\d s \(elapsed \d+ s, (ETA \d+ (min \d\d )?s|done)\)$")


def test_run_prints_a_line_per_cell_with_an_eta_where_stderr_is_no_terminal(
        tiny: dict[str, Path], capsys: pytest.CaptureFixture[str]) -> None:
    assert main(_args(tiny)) == 1  # tiny-broken fails its cells
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.startswith("[")]
    assert len(lines) == 4, err
    matched = [LINE.match(line) for line in lines]
    assert all(matched), lines
    assert [int(m[1]) for m in matched if m] == [1, 2, 3, 4]
    cells = {(m[2], m[3], m[4]) for m in matched if m}
    assert cells == {("tiny-exact", "accuracy", "ok"), ("tiny-exact", "cost", "ok"),
                     ("tiny-broken", "accuracy", "failed"), ("tiny-broken", "cost", "failed")}
    assert "ETA" in lines[0] and lines[-1].endswith("done)")
    # A rerun skips the stored cells and says so, line by line; --quiet prints none.
    assert main(_args(tiny, "--approximator", "tiny-exact")) == 0
    again = [x for x in capsys.readouterr().err.splitlines() if x.startswith("[")]
    assert len(again) == 2 and all(x.endswith(": skipped (elapsed 0 s, ETA unknown)")
                                   or x.endswith(": skipped (elapsed 0 s, done)")
                                   for x in again), again
    assert main(_args(tiny, "--approximator", "tiny-exact", "--quiet")) == 0
    assert not [x for x in capsys.readouterr().err.splitlines() if x.startswith("[")]


def test_run_keeps_the_bar_and_prints_no_lines_on_a_terminal(
        tiny: dict[str, Path], capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch) -> None:
    from rich.console import Console

    monkeypatch.setattr(Console, "is_terminal", property(lambda self: True))
    assert main(_args(tiny, "--approximator", "tiny-exact")) == 0
    assert not [x for x in capsys.readouterr().err.splitlines() if LINE.match(x)]


def test_the_eta_is_the_mean_time_per_cell_run_times_the_cells_left() -> None:
    now = [100.0]
    written: list[str] = []
    lines = _CellLines(written.append, clock=lambda: now[0])
    lines.begin(5)
    lines.done("a · t · seed 0", "skipped", 0.0)  # free: not counted in the rate
    now[0] += 30.0
    lines.done("b · t · seed 0", "ok", 29.5)
    now[0] += 30.0
    lines.done("c · t · seed 0", "failed", 30.0)
    assert written == [
        "[1/5] a · t · seed 0: skipped (elapsed 0 s, ETA unknown)",
        "[2/5] b · t · seed 0: ok in 29.5 s (elapsed 30 s, ETA 1 min 30 s)",
        "[3/5] c · t · seed 0: failed in 30.0 s (elapsed 1 min 00 s, ETA 1 min 00 s)",
    ]


def _out_folder(hint: str) -> Path:
    found = re.search(r"--out (\S+)", hint)
    assert found, hint
    return Path(found[1].rstrip(";"))


def test_the_suggested_board_folder_is_outside_a_checkout_the_store_is_in(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    checkout = tmp_path / "lsbench"
    (checkout / ".git").mkdir(parents=True)
    (checkout / "leaderboards").mkdir()
    monkeypatch.chdir(checkout)
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path / "home-data"))
    for store in (Path("results.sqlite"), checkout / "stores" / "r.sqlite"):
        hint = _publish_hint(store)
        out = _out_folder(hint).resolve()
        assert checkout not in (out, *out.parents), hint
        assert f"--store {store}" in hint and "committed" not in hint


def test_the_suggested_board_folder_is_beside_a_store_outside_any_checkout(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    assert _out_folder(_publish_hint(tmp_path / "r.sqlite")) == tmp_path / "leaderboards"
    assert "--out leaderboards;" in _publish_hint(Path("./r.sqlite"))


def test_a_suggestion_inside_a_checkout_says_it_updates_the_committed_index(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    checkout = tmp_path / "lsbench"
    (checkout / ".git").mkdir(parents=True)
    monkeypatch.setenv("XDG_DATA_HOME", str(checkout / "data"))  # no folder outside it
    hint = _publish_hint(checkout / "r.sqlite")
    assert f"inside the checkout {checkout}" in hint and "committed" in hint, hint
