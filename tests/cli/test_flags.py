"""One meaning per flag: the three seeds have three names (``run --seed``, ``fit
--data-seed``, ``evaluate``/``simulate --checkpoint-seed``, the old ``--seed`` of the last
three still working with a warning), configuration labels wherever an approximator is
chosen, NAME or ``-a`` alike, ``--format`` for ``fit``, ``solve`` and ``dataset``, short flags
without clashes, and help that lists every shipped suite."""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from lsbench.cli import build_parser, main
from lsbench.errors import InputError
from lsbench.plugins import clear_registry_cache
from lsbench.suites import ApproximatorSpec, load_suite, override_label, parse_label, shipped_suites
from lsbench.testing import tiny_labelled_set

ROOT = Path(__file__).resolve().parents[2]
TINY = ROOT / "docs" / "tutorial" / "tiny.json"


@pytest.fixture(autouse=True)
def _isolated(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Any:
    monkeypatch.setenv("LSBENCH_DATA", str(tmp_path / "data"))
    monkeypatch.delenv("LSBENCH_PLUGINS", raising=False)
    clear_registry_cache()
    yield
    clear_registry_cache()


def _parse(*argv: str) -> argparse.Namespace:
    return build_parser().parse_args(list(argv))


def _cases(tmp_path: Path) -> Path:
    data = tiny_labelled_set(8)
    path = tmp_path / "cases.npz"
    np.savez(path, a=data.a, k=data.k, mu=data.mu, zeta=data.zeta)
    return path


# --- the seeds ---------------------------------------------------------------------


def test_fit_takes_data_seed_and_the_old_seed_warns(capsys: pytest.CaptureFixture[str]) -> None:
    assert _parse("fit", "fno", "--out", "d", "--data-seed", "3").data_seed == 3
    assert capsys.readouterr().err == ""
    assert _parse("fit", "fno", "--out", "d", "--seed", "4").data_seed == 4
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--seed is deprecated" in err[0] and "--data-seed" in err[0]


@pytest.mark.parametrize("command", [["evaluate", "fno", "--data", "x.npz"], ["simulate"]])
def test_a_checkpoint_seed_has_its_own_name(command: list[str],
                                            capsys: pytest.CaptureFixture[str]) -> None:
    assert _parse(*command, "--checkpoint-seed", "2").checkpoint_seed == 2
    assert capsys.readouterr().err == ""
    assert _parse(*command, "--seed", "5").checkpoint_seed == 5
    err = capsys.readouterr().err
    assert "--seed is deprecated" in err and "--checkpoint-seed" in err


def test_dataset_names_its_base_seed_as_fit_does(capsys: pytest.CaptureFixture[str]) -> None:
    assert _parse("dataset", "build", "train", "--data-seed", "3").seed == 3
    # The same meaning as before: --seed stays, silently.
    assert _parse("dataset", "info", "train", "--seed", "4").seed == 4
    assert capsys.readouterr().err == ""


def test_run_keeps_seed_as_its_filter(capsys: pytest.CaptureFixture[str]) -> None:
    assert _parse("run", "--seed", "1", "--seed", "2").seeds == [1, 2]
    assert capsys.readouterr().err == ""


def test_the_old_seed_is_not_in_the_help(capsys: pytest.CaptureFixture[str]) -> None:
    for command in ("fit", "evaluate", "simulate"):
        with pytest.raises(SystemExit):
            main([command, "--help"])
        text = capsys.readouterr().out
        assert "--seed " not in text and ("--data-seed" in text or "--checkpoint-seed" in text)


def test_fit_data_seed_names_the_folder_evaluate_checkpoint_seed_loads(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "ck"
    assert main(["fit", "krr-laplace", "--budget", "test", "--data", str(tmp_path / "data"),
                 "-o", str(out), "--data-seed", "3", "--quiet", "--format", "json"]) == 0
    fitted = json.loads(capsys.readouterr().out)
    assert Path(fitted["checkpoint"]) == out / "krr-laplace" / "seed-3"
    code = main(["evaluate", "krr-laplace", "--checkpoint", str(out), "--checkpoint-seed", "3",
                 "--data", str(_cases(tmp_path)), "--format", "json"])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert json.loads(captured.out)["count"] == 8


# --- configuration labels ------------------------------------------------------------


def test_parse_label_reads_back_the_labels_suites_write() -> None:
    spec = ApproximatorSpec(name="gp-profile", grid={"nu": [2.5], "points": [16]})
    (swept,) = spec.configurations()
    assert parse_label(str(swept.label)) == ("gp-profile", {"nu": 2.5, "points": 16})
    label = override_label(ApproximatorSpec(name="x"), {"a": [1, 2], "b": "c,d"})
    assert parse_label(label) == ("x", {"a": [1, 2], "b": "c,d"})
    assert parse_label("fno") == ("fno", {})


@pytest.mark.parametrize("label", ["x[a]", "x[a=1", "[a=1]", "x[a=1,a=2]"])
def test_a_malformed_label_is_an_input_error(label: str) -> None:
    with pytest.raises(InputError, match="NAME\\[KEY=VALUE"):
        parse_label(label)


def _run(store: Path, capsys: pytest.CaptureFixture[str], *argv: str) -> dict[str, Any]:
    code = main(["run", "-s", str(TINY), "--store", str(store), "--in-process", "--quiet",
                 "--format", "json", *argv])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    payload: dict[str, Any] = json.loads(captured.out)
    return payload


def _cells(payload: dict[str, Any]) -> dict[tuple[str, str], tuple[int, int]]:
    return {(c["approximator"], c["task"]): (c["ok"], c["skipped"])
            for c in payload["cells"] if c["task"] != "(fit)"}


def test_run_selects_a_configuration_label(tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    store = tmp_path / "s.sqlite"
    first = _run(store, capsys, "-a", "chebyshev[degree=8]", "-t", "accuracy")
    assert _cells(first) == {("newton", "accuracy"): (1, 0),
                             ("chebyshev[degree=8]", "accuracy"): (1, 0)}
    from lsbench.api import results

    frame = results(store)
    options = frame.loc[frame["label"] == "chebyshev[degree=8]", "options"].iloc[0]
    assert json.loads(options)["degree"] == 8
    # The label and the override it stands for are one row: nothing runs again.
    again = _run(store, capsys, "-a", "chebyshev", "--option", "chebyshev.degree=8",
                 "-t", "accuracy")
    assert _cells(again) == {("newton", "accuracy"): (0, 1),
                             ("chebyshev[degree=8]", "accuracy"): (0, 1)}


def test_store_prune_reads_a_label_given_as_an_approximator(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    store = tmp_path / "s.sqlite"
    _run(store, capsys, "-a", "chebyshev[degree=8]", "-a", "chebyshev", "-t", "accuracy")
    assert main(["store", "prune", "--store", str(store), "-a", "chebyshev[degree=8]",
                 "--dry-run"]) == 0
    first = capsys.readouterr().out.splitlines()[0]
    assert first.startswith("1 cell attempts (") and "label=chebyshev[degree=8]" in first


def test_force_with_an_approximator_leaves_the_reference_as_stored(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    store = tmp_path / "s.sqlite"
    _run(store, capsys, "-a", "chebyshev", "-t", "accuracy")
    forced = _run(store, capsys, "-a", "chebyshev", "-t", "accuracy", "--force")
    assert _cells(forced) == {("newton", "accuracy"): (0, 1), ("chebyshev", "accuracy"): (1, 0)}
    named = _run(store, capsys, "-a", "chebyshev", "-a", "newton", "-t", "accuracy", "--force")
    assert _cells(named) == {("newton", "accuracy"): (1, 0), ("chebyshev", "accuracy"): (1, 0)}
    everything = _run(store, capsys, "-t", "accuracy", "--force")
    assert all(ok == 1 for ok, _ in _cells(everything).values())


def _evaluate(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, Any, str]:
    code = main(["evaluate", *argv, "--format", "json"])
    out = capsys.readouterr()
    return code, (json.loads(out.out) if code == 0 else None), out.err


def test_evaluate_reads_a_label_as_its_options(tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    cases = str(_cases(tmp_path))
    code, labelled, err = _evaluate(capsys, "chebyshev[degree=4]", "--data", cases)
    assert code == 0, err
    code, optioned, err = _evaluate(capsys, "chebyshev", "--option", "degree=4", "--data", cases)
    assert code == 0, err
    code, default, err = _evaluate(capsys, "chebyshev", "--data", cases)
    assert code == 0, err
    assert labelled == optioned and labelled["mae"] > default["mae"]


def test_a_label_finds_its_checkpoint_and_refuses_another(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out, cases = tmp_path / "ck", str(_cases(tmp_path))
    assert main(["fit", "krr-laplace[queries=8]", "--budget", "test", "--data",
                 str(tmp_path / "data"), "-o", str(out), "--quiet", "--json"]) == 0
    leaf = Path(json.loads(capsys.readouterr().out)["checkpoint"])
    assert leaf.parent.parent == out and leaf.parent.name != "krr-laplace"
    code, _, err = _evaluate(capsys, "krr-laplace[queries=8]", "--checkpoint", str(out),
                             "--data", cases)
    assert code == 0, err
    code, _, err = _evaluate(capsys, "krr-laplace[queries=6]", "--checkpoint", str(leaf),
                             "--data", cases)
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "queries=8, not the 6" in err


def test_check_and_simulate_take_a_label(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["check", "-a", "chebyshev[degree=8]", "--json"]) == 0
    assert all(r["passed"] for r in json.loads(capsys.readouterr().out))
    assert main(["simulate", "chebyshev[degree=8]", "--model", "reduced", "--horizon", "1",
                 "--json"]) in (0, 2)
    assert json.loads(capsys.readouterr().out)["label"] == "chebyshev[degree=8]"


# --- NAME or -a ----------------------------------------------------------------------


@pytest.mark.parametrize("command", [["check"], ["evaluate", "--data", "x.npz"],
                                     ["fit", "--out", "d"], ["simulate"]])
def test_the_approximator_is_name_or_a(command: list[str]) -> None:
    positional = _parse(command[0], "fno", *command[1:])
    flag = _parse(command[0], "-a", "fno", *command[1:])
    long = _parse(command[0], "--approximator", "fno", *command[1:])
    assert (positional.name, flag.approximator_flag, long.approximator_flag) == ("fno",) * 3


@pytest.mark.parametrize("argv", [["evaluate", "newton", "-a", "chebyshev", "--data", "x.npz"],
                                  ["evaluate", "--data", "x.npz"],
                                  ["fit", "--out", "d"],
                                  ["check", "fno", "-a", "newton"],
                                  ["simulate", "fno", "-a", "newton"]])
def test_two_approximators_or_none_is_one_line_exit_2(
        argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "approximator" in err[0]


def test_simulate_without_an_approximator_is_exact(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulate", "--model", "reduced", "--horizon", "1", "--json"]) in (0, 2)
    assert json.loads(capsys.readouterr().out)["label"] == "exact"


# --- --format for fit, solve and dataset ---------------------------------------------


def test_solve_takes_format(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cases = str(_cases(tmp_path))
    assert main(["solve", cases, "--format", "json"]) == 0
    as_json = json.loads(capsys.readouterr().out)
    assert as_json["count"] == 8
    assert main(["solve", cases, "--json"]) == 0
    assert json.loads(capsys.readouterr().out).keys() == as_json.keys()
    assert main(["solve", cases, "--format", "csv"]) == 0
    rows = dict(line.split(",", 1) for line in capsys.readouterr().out.splitlines()[1:])
    assert rows["count"] == "8" and set(rows) == set(as_json)
    assert main(["solve", cases]) == 0
    assert capsys.readouterr().out.startswith("solved 8 profiles")


def test_fit_takes_format_and_spaces_its_keys(tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    base = ["fit", "krr-laplace", "--budget", "test", "--data", str(tmp_path / "data"),
            "-o", str(tmp_path / "ck"), "--quiet"]
    assert main(base) == 0
    text = capsys.readouterr().out
    assert re.search(r"^  train_spec_hash +[0-9a-f]{8}", text, re.MULTILINE), text
    assert re.search(r"^  test_mae +\d", text, re.MULTILINE), text
    assert main([*base, "--format", "md"]) == 0
    md = capsys.readouterr().out
    assert "| train\\_spec\\_hash |" in md and "| test\\_mae |" in md
    assert main([*base, "--format", "json"]) == 0
    assert json.loads(capsys.readouterr().out)["name"] == "krr-laplace"


def test_dataset_takes_format(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "t.npz"
    base = ["--size", "8", "--n", "41", "--data", str(tmp_path / "data")]
    assert main(["dataset", "build", "train", *base, "-o", str(out), "--format", "json"]) == 0
    as_json = json.loads(capsys.readouterr().out)
    assert as_json["size"] == 8 and as_json["path"] == str(out)
    assert main(["dataset", "info", str(out), "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == as_json
    assert main(["dataset", "info", str(out), "--format", "csv"]) == 0
    rows = dict(line.split(",", 1) for line in capsys.readouterr().out.splitlines()[1:])
    assert set(rows) == set(as_json) and rows["content_hash"] == as_json["content_hash"]
    assert main(["dataset", "info", "train", *base, "--format", "md"]) == 0
    md = capsys.readouterr().out
    assert "| spec\\_hash |" in md and f"| {as_json['spec_hash']} |" in md, md
    assert main(["dataset", "info", str(out)]) == 0
    assert capsys.readouterr().out.startswith("train: 8 samples on n = 41")
    # Without a target: the splits, one row each.
    assert main(["dataset", "info", "--format", "csv"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == "split,size,n,description"
    assert any(line.startswith("train,1000,501,") for line in lines[1:]), lines
    assert main(["dataset", "info", "--json"]) == 0
    assert "train" in json.loads(capsys.readouterr().out)["splits"]


# --- short flags and help ------------------------------------------------------------


@pytest.mark.parametrize(("argv", "expected"), [
    (["run", "-s", "paper", "-a", "fno", "-a", "newton", "-t", "accuracy", "-j", "3"],
     {"suite": "paper", "approximators": ["fno", "newton"], "tasks": ["accuracy"],
      "workers": 3}),
    (["reproduce", "DIR", "-s", "quick", "-a", "fno", "-t", "cost", "-j", "2"],
     {"suite": "quick", "approximators": ["fno"], "tasks": ["cost"], "workers": 2}),
    (["leaderboard", "-s", "quick", "-t", "accuracy"], {"suite": "quick", "task": "accuracy"}),
    (["compare", "A", "B", "-s", "quick", "-t", "accuracy"],
     {"suite": "quick", "task": "accuracy"}),
    (["export", "-s", "quick", "-o", "x.json"], {"suite": "quick", "out": Path("x.json")}),
    (["publish", "-s", "quick", "-o", "boards"], {"suites": ["quick"], "out": Path("boards")}),
    (["fit", "-a", "fno", "-o", "ck"], {"approximator_flag": "fno", "out": "ck"}),
    (["solve", "x.npz", "-o", "o.npz"], {"out": Path("o.npz")}),
    (["simulate", "-a", "fno", "-o", "t.npz"], {"approximator_flag": "fno", "out": Path("t.npz")}),
    (["dataset", "build", "train", "-o", "t.npz"], {"out": "t.npz"}),
    (["store", "prune", "-s", "quick", "-a", "fno"],
     {"suites": ["quick"], "approximators": ["fno"]}),
])
def test_short_flags(argv: list[str], expected: dict[str, Any]) -> None:
    args = _parse(*argv)
    assert {key: getattr(args, key) for key in expected} == expected


def test_compare_has_no_a_beside_its_a_and_b() -> None:
    with pytest.raises(SystemExit):
        _parse("compare", "A", "B", "-a", "fno")
    assert _parse("compare", "STORE", "--a", "x", "--b", "y").a_label == "x"


@pytest.mark.parametrize("argv", [["run"], ["export"], ["suite", "show"]])
def test_help_lists_every_shipped_suite(argv: list[str],
                                        capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main([*argv, "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert len(shipped_suites()) >= 3
    listed = ", ".join(shipped_suites())
    assert f"({listed})" in text, text
    for name in shipped_suites():
        load_suite(name)


def test_force_help_says_what_it_recomputes(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["run", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "the reference" in text[text.index("--force"):]
