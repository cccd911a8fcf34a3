"""A sweep's configurations keep their labels: in every output, in compare, under --option,
and a label naming two configurations is refused at run, import and publish."""

from __future__ import annotations

import csv
import io
import json
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

import lsbench
from lsbench.cli import main
from lsbench.execution.plan import expand
from lsbench.plugins import clear_registry_cache, get_registry
from lsbench.render import md_escape
from lsbench.storage.store import Store
from lsbench.suites import Suite

PLUGIN = '''
from typing import Any

import numpy as np
from pydantic import Field

from lsbench.approximator import Approximator, ApproximatorOptions
from lsbench.hookspecs import hookimpl
from lsbench.operators import lotka_sharpe


class GPOptions(ApproximatorOptions):
    nu: float = Field(2.5, gt=0, description="smoothness")
    points: int = Field(8, ge=1, description="inducing points")


class GPProfile(Approximator):
    """The exact operator, off by an error that depends on both options."""

    name = "gp-profile"
    version = "1"
    kind = "numeric"
    Options = GPOptions

    def predict(self, k: Any, mu: Any, a: Any) -> Any:
        zeta = lotka_sharpe(k, mu, a)
        scale = self.options.nu * 1e-3 / self.options.points
        return np.asarray(zeta + scale * (1.0 + np.cos(np.arange(zeta.shape[0]))))


@hookimpl
def register_approximators(register: Any) -> None:
    register(GPProfile)
'''
NUS = (0.5, 1.5, 2.5)
LABELS = [f"gp-profile[nu={nu}]" for nu in NUS]


def tiny_suite(approximators: list[dict[str, Any]] | None = None) -> dict[str, Any]:
    return {"name": "tiny", "dataset": {"n": 101, "splits": {
        "train": {"size": 16}, "val": {"size": 8}, "test": {"size": 40}}},
        "approximators": [{"name": "newton"}, {"name": "chebyshev"},
                          *(approximators or [{"name": "gp-profile",
                                               "grid": {"nu": list(NUS)}}])],
        "tasks": [{"name": "accuracy", "splits": ["test"]}]}


class Env:
    def __init__(self, root: Path) -> None:
        self.root = root
        self.plugin = root / "gp_profile.py"
        self.plugin.write_text(PLUGIN)

    def run(self, store: Path, suite: dict[str, Any], *argv: str) -> int:
        path = self.root / f"suite-{store.stem}.json"
        path.write_text(json.dumps(suite))
        return main(["run", "--suite", str(path), "--store", str(store), "--in-process",
                     "--quiet", "--plugin", str(self.plugin), *argv])

    def lsbench(self, *argv: str) -> int:
        return main(list(argv))


@pytest.fixture(scope="module")
def env(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Env]:
    root = tmp_path_factory.mktemp("sweep")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("LSBENCH_DATA", str(root / "data"))
        mp.setenv("LSBENCH_PLUGINS", "newton,chebyshev")
        clear_registry_cache()
        yield Env(root)
    clear_registry_cache()


@pytest.fixture(scope="module")
def swept(env: Env) -> Path:
    """A store of newton, an unswept chebyshev and gp-profile swept over nu."""
    store = env.root / "swept.sqlite"
    assert env.run(store, tiny_suite()) == 0
    return store


@pytest.fixture(scope="module")
def published(env: Env, swept: Path) -> Path:
    out = env.root / "board"
    contributed = env.root / "contributed"
    contributed.mkdir()
    assert env.lsbench("publish", "--store", str(swept), "--out", str(out),
                       "--contributed", str(contributed)) == 0
    return out


# -- every output names a row by its label ----------------------------------------------


def _headline(text: str) -> str:
    return text.split("## Headline", 1)[1].split("## Tasks", 1)[0]


def test_markdown_names_each_configuration_in_the_headline_and_the_tables(
        published: Path) -> None:
    readme = (published / "tiny" / "README.md").read_text()
    tasks = readme.split("## Tasks", 1)[1].split("## Configurations", 1)[0]
    for part in (_headline(readme), tasks):
        rows = re.findall(r"^\| [^|]+ \| ([^|]+) \|", part, re.M)
        assert [r.strip() for r in rows if "gp" in r] and sorted(
            r.strip() for r in rows if "gp" in r) == sorted(md_escape(x) for x in LABELS)
        assert "| chebyshev |" in part


def _html_rows(page: str, table_id: str) -> list[list[str]]:
    table = page.split(f'id="{table_id}"', 1)[1].split("</table>", 1)[0]
    body = table.split("<tbody>", 1)[1]
    return [re.findall(r"<td[^>]*>([^<]*)</td>", row) for row in body.split("</tr>")
            if "<td" in row]


def test_html_headlines_name_each_configuration_with_its_intervals(published: Path) -> None:
    for page, table_id in ((published / "tiny" / "index.html", "headline"),
                           (published / "index.html", "headline-tiny")):
        rows = _html_rows(page.read_text(), table_id)
        names = [r[1] for r in rows]
        assert sorted(n for n in names if "gp" in n) == sorted(LABELS)
        assert "chebyshev" in names
        # The MAE cell keeps its [lo, hi] interval, as the Markdown headline does (the
        # reference's self-comparisons read "by construction" instead).
        assert all(re.search(r"\[[^,]+, [^\]]+\]|by construction", " ".join(r))
                   for r in rows), rows


def test_results_csv_has_the_label_and_the_options(published: Path) -> None:
    rows = list(csv.DictReader(io.StringIO((published / "tiny" / "results.csv").read_text())))
    assert {"label", "options"} <= set(rows[0])
    by_label = {r["label"]: json.loads(r["options"]) for r in rows}
    assert {label: by_label[label]["nu"] for label in LABELS} == dict(zip(LABELS, NUS,
                                                                          strict=True))
    assert by_label["chebyshev"] == {"degree": 24}
    assert by_label["newton"] is not None and "seed" not in by_label["chebyshev"]


def test_leaderboard_formats_name_each_configuration(
        env: Env, swept: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert env.lsbench("leaderboard", "--store", str(swept), "--format", "json") == 0
    rows = json.loads(capsys.readouterr().out)
    labels = {r["label"]: r["options"] for r in rows}
    assert set(labels) == {"newton", "chebyshev", *LABELS}
    assert labels["gp-profile[nu=0.5]"] == {"nu": 0.5, "points": 8}
    assert env.lsbench("leaderboard", "--store", str(swept), "--format", "csv") == 0
    table = list(csv.DictReader(io.StringIO(capsys.readouterr().out)))
    assert {r["label"] for r in table} == {"newton", "chebyshev", *LABELS}
    assert {json.loads(r["options"]).get("nu") for r in table if "gp" in r["label"]} == set(NUS)
    assert env.lsbench("leaderboard", "--store", str(swept), "--format", "table") == 0
    out = capsys.readouterr().out
    assert all(label in out for label in LABELS)


def test_the_frames_have_a_label_never_nan_and_the_options(env: Env, swept: Path) -> None:
    tidy = lsbench.results(swept)
    assert set(tidy["label"]) == {"newton", "chebyshev", *LABELS}
    nu = tidy[tidy["label"] == "gp-profile[nu=1.5]"]["options"].map(lambda o: json.loads(o)["nu"])
    assert set(nu) == {1.5}
    frame = lsbench.board(swept)
    assert not frame["label"].isna().any()
    assert set(frame["label"]) == {"newton", "chebyshev", *LABELS}
    options = dict(zip(frame["label"], frame["options"].map(json.loads), strict=True))
    assert options["gp-profile[nu=2.5]"] == {"nu": 2.5, "points": 8}


def test_the_community_board_names_each_configuration(published: Path) -> None:
    readme = (published / "community" / "README.md").read_text()
    for label in LABELS:
        assert f"| {md_escape(label)} |" in readme
    board = json.loads((published / "community" / "board.json").read_text())
    assert sorted(r["label"] for r in board if r["approximator"] == "gp-profile") == sorted(
        LABELS)


def test_the_figures_draw_each_configuration(swept: Path) -> None:
    from lsbench.report.sweeps import sweeps

    with Store(swept) as s:
        found = sweeps(s.records())
    assert found["gp-profile"] == ("nu", dict(zip(LABELS, NUS, strict=True)))


# -- compare per configuration ----------------------------------------------------------


def _compared(capsys: pytest.CaptureFixture[str]) -> list[dict[str, Any]]:
    return json.loads(capsys.readouterr().out)


def test_compare_keeps_every_configuration_of_a_sweep(
        env: Env, swept: Path, capsys: pytest.CaptureFixture[str]) -> None:
    again = env.root / "again.sqlite"
    assert env.run(again, tiny_suite()) == 0
    capsys.readouterr()
    assert env.lsbench("compare", str(swept), str(again), "--json") == 0
    rows = [r for r in _compared(capsys) if r["metric"] == "test/mae"]
    assert sorted(r["label"] for r in rows) == sorted(["newton", "chebyshev", *LABELS])
    assert env.lsbench("compare", str(swept), str(again), "--json",
                       "--approximator", "gp-profile[nu=0.5]") == 0
    rows = _compared(capsys)
    assert rows and {r["label"] for r in rows} == {"gp-profile[nu=0.5]"}


def test_compare_two_configurations_of_one_store(
        env: Env, swept: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert env.lsbench("compare", str(swept), "--a", "gp-profile[nu=0.5]",
                       "--b", "gp-profile[nu=2.5]", "--json") == 0
    rows = {r["metric"]: r for r in _compared(capsys)}
    mae = rows["test/mae"]
    # nu scales the error: B (nu = 2.5) is five times A's, on every paired case.
    assert mae["ratio"] == pytest.approx(5.0, rel=1e-6)
    assert mae["pairs"] == 40 and mae["verdict"] == "B worse"


def test_an_unknown_label_is_exit_2_listing_the_known_ones(
        env: Env, swept: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert env.lsbench("compare", str(swept), "--a", "gp-profile[nu=9]",
                       "--b", "chebyshev") == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1
    assert "gp-profile[nu=9]" in err and all(label in err for label in LABELS)
    assert env.lsbench("compare", str(swept), str(swept), "--approximator", "gp") == 2
    assert "gp-profile[nu=0.5]" in capsys.readouterr().err


# -- --option changes the label ---------------------------------------------------------


def _labels(env: Env, suite: dict[str, Any], **overrides: dict[str, Any]) -> list[str]:
    cells = expand(Suite.model_validate(suite), registry=get_registry([env.plugin]),
                   overrides=overrides, splits=None)
    return [str(c.info.row_name) for c in cells]


def test_an_override_changes_the_label(env: Env) -> None:
    suite = tiny_suite([{"name": "gp-profile", "grid": {"nu": [2.5]}}])
    assert _labels(env, suite, **{"gp-profile": {"points": 16}}) == [
        "newton", "chebyshev", "gp-profile[nu=2.5,points=16]"]
    assert _labels(env, suite, **{"gp-profile[nu=2.5]": {"nu": 0.5}})[-1] == "gp-profile[nu=0.5]"
    assert _labels(env, suite, chebyshev={"degree": 8})[1] == "chebyshev[degree=8]"
    # Setting an option to the value it has is no other configuration.
    assert _labels(env, suite, chebyshev={"degree": 24})[1] == "chebyshev"
    own = tiny_suite([{"name": "gp-profile", "label": "gp-8", "options": {"points": 8}}])
    assert _labels(env, own, **{"gp-8": {"points": 16}})[-1] == "gp-8[points=16]"


def test_an_override_keeps_the_reference_and_the_keys_of_the_rest(env: Env) -> None:
    suite = Suite.model_validate(tiny_suite())
    plain = expand(suite, registry=get_registry([env.plugin]))
    overridden = expand(suite, registry=get_registry([env.plugin]),
                        overrides={"newton": {"tol": 1e-12}})
    assert overridden[0].info.reference and overridden[0].info.row_name != "newton"
    assert [c.key for c in plain[1:]] == [c.key for c in overridden[1:]]
    assert [c.info.label for c in plain] == [None, None, *LABELS]


def test_run_with_an_override_stores_the_new_label(
        env: Env, capsys: pytest.CaptureFixture[str]) -> None:
    store = env.root / "override.sqlite"
    suite = tiny_suite([{"name": "gp-profile", "grid": {"nu": [2.5]}}])
    assert env.run(store, suite, "--option", "gp-profile.points=16",
                   "--option", "chebyshev.degree=8") == 0
    with Store(store) as s:
        labels = {r.cell.row_name for r in s.records()}
    assert labels == {"newton", "chebyshev[degree=8]", "gp-profile[nu=2.5,points=16]"}


# -- a label naming two configurations is refused ---------------------------------------


def _relabelled(results: dict[str, Any], old: str, new: str) -> dict[str, Any]:
    for record in results["records"]:
        if record["cell"].get("label") == old:
            record["cell"]["label"] = new
    return results


def _mislabelled_export(env: Env, capsys: pytest.CaptureFixture[str]) -> Path:
    """An export whose points=16 configuration is labelled as the points=8 one, as runs
    with --option were labelled before the label followed the options."""
    store = env.root / "points16.sqlite"
    suite = tiny_suite([{"name": "gp-profile", "grid": {"nu": [2.5]}}])
    assert env.run(store, suite, "--option", "gp-profile.points=16") == 0
    exported = env.root / "points16.json"
    assert env.lsbench("export", "--store", str(store), "--suite", "tiny",
                       "--out", str(exported)) == 0
    capsys.readouterr()
    text = json.loads(exported.read_text())
    exported.write_text(json.dumps(_relabelled(text, "gp-profile[nu=2.5,points=16]",
                                               "gp-profile[nu=2.5]")))
    return exported


def test_import_refuses_a_label_of_another_configuration(
        env: Env, swept: Path, capsys: pytest.CaptureFixture[str]) -> None:
    exported = _mislabelled_export(env, capsys)
    target = env.root / "target.sqlite"
    assert env.run(target, tiny_suite()) == 0
    capsys.readouterr()
    assert env.lsbench("import", str(exported), "--store", str(target)) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert "'gp-profile[nu=2.5]'" in err
    assert '{"nu": 2.5, "points": 8}' in err and '{"nu": 2.5, "points": 16}' in err
    with Store(target) as s:
        assert {r.provenance.options["points"] for r in s.records()
                if r.cell.approximator == "gp-profile"} == {8}


def test_run_and_publish_refuse_a_store_whose_label_names_two_configurations(
        env: Env, swept: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from lsbench.storage.exchange import read_results_file

    mislabelled = [r for r in read_results_file(_mislabelled_export(env, capsys)).records
                   if r.cell.approximator == "gp-profile"]
    store = env.root / "clash.sqlite"
    with Store(store) as s:
        s.write_cell(mislabelled)
    suite = tiny_suite([{"name": "gp-profile", "grid": {"nu": [2.5]}}])
    assert env.run(store, suite) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "'gp-profile[nu=2.5]' of suite 'tiny'" in err
    assert '"points": 16' in err and '"points": 8' in err
    # A store written before the check can hold both: publish refuses it, writing nothing.
    with Store(swept) as s:
        points8 = [r for r in s.records() if r.cell.row_name == "gp-profile[nu=2.5]"]
    with Store(store) as s:
        s.write_cell(points8)
    out = env.root / "clash-board"
    assert env.lsbench("publish", "--store", str(store), "--out", str(out)) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "names two configurations" in err
    assert not out.exists()
