"""Markdown cells: plugin text inert, comparison signs as written."""

from __future__ import annotations

import pytest

from lsbench.render import md_escape


@pytest.mark.parametrize(("text", "shown"), [
    ("u < 0 samples", "u < 0 samples"),
    ("int (>= 0, < 1.0)", "int (>= 0, < 1.0)"),
    ("x > 3", "x > 3"),
])
def test_a_comparison_sign_is_shown_as_written(text: str, shown: str) -> None:
    assert md_escape(text) == shown


@pytest.mark.parametrize("text", ["<b>x</b>", "a<img src=x>", "<!-- c -->", "<?php",
                                  "<https://example.org>", "a <script>"])
def test_anything_that_could_start_html_is_escaped(text: str) -> None:
    assert "<" not in md_escape(text)
