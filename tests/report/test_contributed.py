"""Contributed results: every committed file verifies; a bad file stops the publish."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

import lsbench
from lsbench.cli import main
from lsbench.plugins import get_registry
from lsbench.report.contributed import verify_contributed
from lsbench.storage.exchange import read_results_file

ROOT = Path(__file__).resolve().parents[2]
CONTRIBUTED = ROOT / "leaderboards" / "contributed"
TINY = ROOT / "docs" / "tutorial" / "tiny.json"


def test_every_contributed_file_verifies_as_an_import_does() -> None:
    files = sorted(CONTRIBUTED.rglob("*.json"))
    assert files, "leaderboards/contributed/ ships at least the example plugin's file"
    contributions = verify_contributed(CONTRIBUTED,
                                       declarations=get_registry().metric_declarations(),
                                       splits=get_registry().splits())
    assert [c.path for c in contributions] == files
    for c in contributions:
        assert c.who == c.path.parent.name
        assert read_results_file(c.path) == c.results


def test_the_example_contribution_comes_from_the_installed_plugin() -> None:
    registry = get_registry()
    verified = verify_contributed(CONTRIBUTED, declarations=registry.metric_declarations(),
                                  splits=registry.splits())
    (example,) = [c for c in verified if c.who == "lsbench-example"]
    plugins = {r.cell.approximator: r.provenance.plugin for r in example.results.records}
    assert plugins["example-ridge"] == "lsbench-example 0.1.0"


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("contrib") / "s.sqlite"
    assert lsbench.run_suite(TINY, store=path, in_process=True).exit_code == 0
    return path


def test_publish_merges_contributions_with_who_and_hardware(store: Path, tmp_path: Path,
                                                            capsys: pytest.CaptureFixture[str]
                                                            ) -> None:
    folder = tmp_path / "contributed"
    assert main(["export", "--suite", str(TINY), "--store", str(store), "--out",
                 str(folder / "alice" / "tiny.json")]) == 0
    shutil.copytree(CONTRIBUTED / "lsbench-example", folder / "lsbench-example")
    assert main(["publish", "--store", str(store), "--out", str(tmp_path / "out"),
                 "--contributed", str(folder)]) == 0
    board = json.loads((tmp_path / "out" / "community" / "board.json").read_text())
    who = {(row["who"], row["approximator"]) for row in board}
    assert ("alice", "chebyshev") in who and ("this store", "chebyshev") in who
    assert ("lsbench-example", "example-ridge") in who
    assert all("cores" in row["hardware"] for row in board)
    readme = (tmp_path / "out" / "community" / "README.md").read_text()
    assert "| tiny | example-ridge | learned | lsbench-example |" in readme


@pytest.mark.parametrize("damage", ["schema", "suite", "layout"])
def test_a_failing_file_stops_the_publish_with_its_name_and_reason(
        store: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], damage: str) -> None:
    folder = tmp_path / "contributed"
    good = folder / "alice" / "tiny.json"
    assert main(["export", "--suite", str(TINY), "--store", str(store), "--out",
                 str(good)]) == 0
    data = json.loads(good.read_text())
    if damage == "schema":
        data["records"][0]["metric"]["value"] = "0.0"
        bad = folder / "bob" / "tiny.json"
        reason = "does not match the results schema"
    elif damage == "suite":
        data["records"][0]["cell"]["suite"] = "other"
        bad = folder / "bob" / "tiny.json"
        reason = "belongs to suite 'other'"
    else:
        bad = folder / "loose.json"
        reason = "in a folder named after its contributor"
    bad.parent.mkdir(parents=True, exist_ok=True)
    bad.write_text(json.dumps(data))
    out = tmp_path / "out"
    code = main(["publish", "--store", str(store), "--out", str(out),
                 "--contributed", str(folder)])
    err = capsys.readouterr().err
    assert code == 2 and str(bad) in err and reason in err, err
    assert len(err.strip().splitlines()) == 1
    assert not out.exists()  # nothing is written before every file verifies
