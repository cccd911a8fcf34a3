"""The leaderboard web pages: escaping, sortable and filterable markup, determinism."""

from __future__ import annotations

import base64
import hashlib
import threading
import urllib.request
from dataclasses import dataclass, field
from datetime import UTC, datetime
from html.parser import HTMLParser
from pathlib import Path
from typing import ClassVar

import pytest

from lsbench.cli import main
from lsbench.cli.serve import make_server
from lsbench.errors import InputError
from lsbench.plugins import get_registry
from lsbench.report.html import read_published, render_suite_page
from lsbench.report.leaderboard import board_rows
from lsbench.report.publish import publish
from lsbench.report.tables import headline_table
from lsbench.storage.provenance import environment
from lsbench.storage.records import CellInfo, FailureRecord, Metric, MetricRecord, Provenance
from lsbench.storage.store import Store

PROVENANCE = Provenance(environment=environment(), options={}, wall_time_s=0.1,
                        timestamp=datetime(2026, 1, 1, tzinfo=UTC))
HOSTILE = "<script>alert(1)</script>"
HOSTILE_REASON = '"><img src=x onerror=alert(2)> & more'
Record = MetricRecord | FailureRecord


def cell(name: str, task: str, kind: str = "numeric", version: str = "1") -> CellInfo:
    return CellInfo(suite="s", task=task, task_version="1", approximator=name,
                    approximator_version=version, approximator_kind=kind,  # type: ignore[arg-type]
                    options_hash="o", dataset_hash="d", seed=0, reference=name == "ref")


def metric(c: CellInfo, name: str, value: float, split: str | None = None,
           better: str = "lower") -> MetricRecord:
    return MetricRecord(cell=c, provenance=PROVENANCE, metric=Metric.model_validate(
        {"name": name, "value": value, "split": split, "better": better}))


def sample_records() -> list[Record]:
    records: list[Record] = []
    for name, kind, err, latency in (("ref", "numeric", 0.0, 2e-4),
                                     ("cheb", "numeric", 1e-13, 3e-4),
                                     (HOSTILE, "learned", 2e-3, 1e-3),
                                     ("net", "learned", 5e-2, 9e-5)):
        version = HOSTILE if name == HOSTILE else "1"
        records += [metric(cell(name, "accuracy", kind, version), "max_abs", err, "test"),
                    metric(cell(name, "accuracy", kind, version), "mae", err / 3, "test"),
                    metric(cell(name, "cost", kind, version), "latency_batch1_s", latency),
                    metric(cell(name, "cost", kind, version), "throughput_per_s", 1 / latency,
                           better="higher")]
    records.append(FailureRecord(cell=cell("broken", "accuracy", "learned"),
                                 provenance=PROVENANCE, error_type="PluginError",
                                 reason=HOSTILE_REASON))
    return records


@dataclass
class Element:
    tag: str
    attrs: dict[str, str]
    text: str = ""
    children: list[Element] = field(default_factory=list)

    def find(self, tag: str) -> list[Element]:
        found = [c for c in self.children if c.tag == tag]
        for c in self.children:
            found += c.find(tag)
        return found

    def all_text(self) -> str:
        return self.text + "".join(c.all_text() for c in self.children)


class Tree(HTMLParser):
    """A small DOM: enough to inspect what a browser would build."""

    VOID: ClassVar[frozenset[str]] = frozenset({"meta", "link", "img", "br", "input"})

    def __init__(self, text: str) -> None:
        super().__init__(convert_charrefs=True)
        self.root = Element("#root", {})
        self.stack = [self.root]
        self.feed(text)
        self.close()

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        element = Element(tag, {k: v or "" for k, v in attrs})
        self.stack[-1].children.append(element)
        if tag not in self.VOID:
            self.stack.append(element)

    def handle_endtag(self, tag: str) -> None:
        while len(self.stack) > 1 and self.stack.pop().tag != tag:
            pass

    def handle_data(self, data: str) -> None:
        self.stack[-1].text += data


def page() -> tuple[str, Tree, list[Record]]:
    records = sample_records()
    declarations = get_registry().metric_declarations()
    text = render_suite_page("s", records, board_rows(records, declarations, suite="s"),
                             ["fig.png"], declarations)
    return text, Tree(text), records


def test_plugin_strings_render_inert_and_only_the_page_script_runs() -> None:
    text, tree, _ = page()
    scripts = tree.root.find("script")
    assert len(scripts) == 1  # the page's own; the plugin's name is text, not a tag
    assert not [e for e in tree.root.find("img") if "onerror" in e.attrs]
    assert "<script>alert" not in text and "&lt;script&gt;alert(1)&lt;/script&gt;" in text
    body_text = tree.root.all_text()
    assert HOSTILE in body_text and HOSTILE_REASON in body_text  # shown as written
    # The policy admits exactly that script, by hash, and no other source.
    policy = next(m.attrs["content"] for m in tree.root.find("meta")
                  if m.attrs.get("http-equiv") == "Content-Security-Policy")
    digest = base64.b64encode(hashlib.sha256(scripts[0].text.encode()).digest()).decode()
    assert f"script-src 'sha256-{digest}'" in policy and "unsafe-inline" not in policy


def test_every_column_is_sortable_with_raw_values() -> None:
    _, tree, records = page()
    tables = [t for t in tree.root.find("table") if "board" in t.attrs.get("class", "")]
    assert {t.attrs["id"] for t in tables} == {"headline", "task-accuracy", "task-cost"}
    declarations = get_registry().metric_declarations()
    rows = {(r.task, r.approximator): r for r in board_rows(records, declarations, suite="s")}
    for table in tables:
        heads = table.find("th")
        assert heads and all(h.find("button") and h.attrs["data-type"] in ("num", "text")
                             and h.attrs["aria-sort"] == "none" for h in heads)
        titles = [h.all_text() for h in heads]
        for tr in table.find("tbody")[0].find("tr"):
            cells = tr.find("td")
            assert len(cells) == len(heads)
            if table.attrs["id"] != "task-accuracy":
                continue
            name = cells[titles.index("approximator")].all_text().removesuffix(" (reference)")
            sort = cells[titles.index("max |e|")].attrs["data-sort"]
            expected = rows[("accuracy", name)].metrics.get("test/max_abs")
            # The full float64 sorts, not the 3 digits shown; a failed row sorts last.
            assert (float(sort) if sort else None) == expected


def test_rows_carry_their_kind_for_the_filter() -> None:
    _, tree, records = page()
    select = next(s for s in tree.root.find("select") if s.attrs.get("id") == "kind-filter")
    assert [o.attrs["value"] for o in select.find("option")] == ["all", "learned", "numeric"]
    kinds = {r.cell.approximator: r.cell.approximator_kind for r in records}
    body_rows = [tr for tb in tree.root.find("tbody") for tr in tb.find("tr")]
    assert len(body_rows) == 5 + 5 + 4  # headline and accuracy (both with the failure), cost
    for tr in body_rows:
        name = tr.find("td")[1].all_text().removesuffix(" (reference)")
        assert tr.attrs["data-kind"] == kinds[name]


def test_figures_and_explanations_are_on_the_page() -> None:
    _, tree, _ = page()
    assert [i.attrs["src"] for i in tree.root.find("img")] == ["fig.png"]
    terms = [dt.all_text() for dt in tree.root.find("dt")]
    assert {"max |e|", "MAE", "latency (batch 1)", "throughput"} <= set(terms)
    assert "higher is better" in tree.root.all_text()


def store_of(tmp_path: Path) -> Path:
    path = tmp_path / "r.sqlite"
    by_cell: dict[CellInfo, list[Record]] = {}
    for r in sample_records():
        by_cell.setdefault(r.cell, []).append(r)
    with Store(path) as s:
        for group in by_cell.values():
            s.write_cell(group)
    return path


def test_publish_writes_pages_byte_identically(tmp_path: Path) -> None:
    with Store(store_of(tmp_path), readonly=True) as s:
        publish(s, tmp_path / "one", registry=get_registry())
        publish(s, tmp_path / "two", registry=get_registry())
        publish(s, tmp_path / "one", registry=get_registry())
    for name in ("index.html", "s/index.html"):
        one, two = (tmp_path / d / name for d in ("one", "two"))
        assert one.read_bytes() == two.read_bytes(), name
    index = Tree((tmp_path / "one" / "index.html").read_text())
    assert "s/index.html" in [a.attrs["href"] for a in index.root.find("a")]
    suite_page = (tmp_path / "one" / "s" / "index.html").read_text()
    for img in Tree(suite_page).root.find("img"):
        assert (tmp_path / "one" / "s" / img.attrs["src"]).is_file()


def test_a_broken_results_file_is_named(tmp_path: Path) -> None:
    (tmp_path / "x").mkdir()
    (tmp_path / "x" / "results.json").write_text("{}")
    with pytest.raises(InputError, match=r"results\.json is not a readable results file"):
        read_published(tmp_path)


def test_serve_answers_on_loopback_and_rejects_bad_folders(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "index.html").write_text("<p>hello</p>")
    server = make_server(tmp_path, 0, quiet=True)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        host, port = server.server_address[:2]
        assert host == "127.0.0.1"
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/index.html", timeout=5) as reply:
            assert reply.read() == b"<p>hello</p>"
    finally:
        server.shutdown()
        server.server_close()
    assert main(["serve", "--dir", str(tmp_path / "missing")]) == 2
    assert "is not a folder" in capsys.readouterr().err
    assert main(["serve", "--dir", str(tmp_path), "--port", "70000"]) == 2
    assert "between 0 and 65535" in capsys.readouterr().err


def test_the_headline_on_the_page_reads_as_in_the_readme() -> None:
    _, tree, records = page()
    declarations = get_registry().metric_declarations()
    table = headline_table(board_rows(records, declarations, suite="s"), "s", declarations)
    headline = next(t for t in tree.root.find("table") if t.attrs.get("id") == "headline")
    cells = [[td.all_text() for td in tr.find("td")]
             for tr in headline.find("tbody")[0].find("tr")]
    assert cells == table.cells
    assert cells[0][0] == "ref"  # the reference, as the README marks it
    assert headline.find("th")[0].all_text() == "accuracy rank"
