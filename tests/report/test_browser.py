"""The published leaderboard page in headless Chromium: loads clean, sorts, filters.

Needs Debian's ``chromium`` at /usr/bin/chromium and Playwright for Python (driven
with that executable; Playwright's own browsers are not used).
"""

from __future__ import annotations

import os
import shutil
import threading
from collections.abc import Iterator
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import pytest
from playwright.sync_api import Page, sync_playwright

from lsbench.cli.serve import make_server
from lsbench.plugins import get_registry
from lsbench.report.publish import publish
from lsbench.storage.provenance import environment
from lsbench.storage.records import CellInfo, Metric, MetricRecord, Provenance
from lsbench.storage.store import Store

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]
PROVENANCE = Provenance(environment=environment(), options={}, wall_time_s=0.1,
                        timestamp=datetime(2026, 1, 1, tzinfo=UTC))
# (name, kind, test max |e|, test MAE): MAE orders the rows differently from max |e|,
# and as text "1e-10" < "2e-3" < "5e-2" < "9e-4" would differ from numeric order too.
APPROXIMATORS = (("ref", "numeric", 0.0, 0.0), ("cheb", "numeric", 1e-13, 1e-10),
                 ("bisect", "numeric", 1e-5, 9e-4), ("mlp", "learned", 2e-3, 5e-2),
                 ("fno", "learned", 9e-3, 2e-3), ("<b>net</b>", "learned", 4e-2, 1e-6))


def records_of(name: str, kind: str, err: float, mae: float) -> list[MetricRecord]:
    c = CellInfo(suite="web", task="accuracy", task_version="1", approximator=name,
                 approximator_version="1", approximator_kind=kind,  # type: ignore[arg-type]
                 options_hash="o", dataset_hash="d", seed=0, reference=name == "ref")
    return [MetricRecord(cell=c, provenance=PROVENANCE, metric=Metric(
        name=metric, value=value, split="test", unit="1/time"))
        for metric, value in (("max_abs", err), ("mae", mae))]


@pytest.fixture
def site(tmp_path: Path) -> Iterator[str]:
    with Store(tmp_path / "r.sqlite") as store:
        for entry in APPROXIMATORS:
            store.write_cell(records_of(*entry))
        publish(store, tmp_path / "site", registry=get_registry())
    server = make_server(tmp_path / "site", 0, quiet=True)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{server.server_address[1]}"
    finally:
        server.shutdown()
        server.server_close()


def names(page: Page, table: str, *, visible_only: bool = False) -> list[str]:
    selector = f"#{table} tbody tr" + (":visible" if visible_only else "")
    cells = page.locator(f"{selector} td:nth-child(2)").all_inner_texts()
    return [c.removesuffix(" (reference)") for c in cells]


def header(page: Page, table: str, title: str) -> Any:
    return page.locator(f"#{table} thead th").filter(has_text=title).locator("button")


def test_leaderboard_page_in_chromium(site: str, tmp_path: Path) -> None:
    problems: list[str] = []
    with sync_playwright() as playwright:
        context = playwright.chromium.launch_persistent_context(
            str(tmp_path / "profile"), executable_path=CHROMIUM, args=ARGS, headless=True,
            viewport={"width": 1280, "height": 900})
        try:
            page = context.new_page()
            page.set_default_timeout(10_000)
            page.on("console", lambda m: problems.append(m.text) if m.type == "error" else None)
            page.on("pageerror", lambda e: problems.append(str(e)))
            page.on("requestfailed", lambda r: problems.append(f"request failed: {r.url}"))
            page.goto(f"{site}/web/index.html", wait_until="load")

            by_error = [a[0] for a in sorted(APPROXIMATORS, key=lambda a: a[2])]
            assert names(page, "task-accuracy") == by_error  # every row, in rank order
            assert sorted(names(page, "headline")) == sorted(a[0] for a in APPROXIMATORS)

            header(page, "task-accuracy", "MAE").click()
            by_mae = [a[0] for a in sorted(APPROXIMATORS, key=lambda a: a[3])]
            assert by_mae != by_error and names(page, "task-accuracy") == by_mae
            header(page, "task-accuracy", "MAE").click()
            assert names(page, "task-accuracy") == by_mae[::-1]
            header(page, "task-accuracy", "approximator").click()
            assert names(page, "task-accuracy") == sorted(a[0] for a in APPROXIMATORS)

            page.select_option("#kind-filter", "learned")
            learned = {a[0] for a in APPROXIMATORS if a[1] == "learned"}
            for table in ("headline", "task-accuracy"):
                assert set(names(page, table, visible_only=True)) == learned
                assert len(names(page, table)) == len(APPROXIMATORS)  # hidden, not removed
            page.select_option("#kind-filter", "numeric")
            assert set(names(page, "task-accuracy", visible_only=True)) == (
                {a[0] for a in APPROXIMATORS} - learned)
            page.select_option("#kind-filter", "all")
            assert len(names(page, "task-accuracy", visible_only=True)) == len(APPROXIMATORS)

            shot = tmp_path / "leaderboard.png"
            page.screenshot(path=str(shot), full_page=True)
            page.goto(f"{site}/index.html", wait_until="load")
            page.locator("a[href='web/index.html']").click()
            page.wait_for_url(f"{site}/web/index.html")
        finally:
            context.close()
    assert shot.read_bytes().startswith(b"\x89PNG")
    if os.environ.get("LSBENCH_ARTIFACTS"):
        target = Path(os.environ["LSBENCH_ARTIFACTS"])
        target.mkdir(parents=True, exist_ok=True)
        shutil.copy(shot, target / shot.name)
    assert problems == []
