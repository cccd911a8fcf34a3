"""docs/paper.md maps every paper label the code cites to its published number."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# The prefixes of the paper's LaTeX labels (eq-eta-cont, eq:L1, thm-spas, subsec-..., app-...),
# and eq:Lotkasharpe, which the docstrings cite without its prefix.
CITED = re.compile(r"\b(?:eq|thm|sec|subsec|lem|prop|fig|figure|cor|app)[-:][A-Za-z0-9_>+-]*"
                   r"[A-Za-z0-9_>+]|\bLotkasharpe\b")
ROW = re.compile(r"^\| (.+?) \| (.+?) \| .+ \|$")


def documented() -> dict[str, str]:
    """Each label of the table in docs/paper.md (and the names it is cited by), with the
    number given for it."""
    labels: dict[str, str] = {}
    for line in (ROOT / "docs" / "paper.md").read_text(encoding="utf-8").splitlines():
        row = ROW.match(line)
        if row is None:
            continue
        for label in re.findall(r"`([^`]+)`", row.group(1)):
            labels[label] = row.group(2)
    return labels


def cited() -> dict[str, str]:
    """Each label cited anywhere in lsbench/ and plugins/, with one file citing it."""
    found: dict[str, str] = {}
    for folder in ("lsbench", "plugins"):
        for path in sorted((ROOT / folder).rglob("*.py")):
            for label in CITED.findall(path.read_text(encoding="utf-8")):
                found.setdefault(label, str(path.relative_to(ROOT)))
    return found


def test_every_cited_label_has_its_published_number() -> None:
    labels = documented()
    missing = {label: where for label, where in cited().items() if label not in labels}
    assert not missing, f"labels cited but not in docs/paper.md: {missing}"


def test_the_table_gives_a_number_for_each_label() -> None:
    labels = documented()
    assert len(labels) > 60  # the whole table is read, not a part of it
    number = re.compile(r"(Eq\. \(\d+[a-d]?\)|Theorem \d|Corollary \d|Lemma \d|Proposition \d|"
                        r"Fig\. \d|Section [IVX]+(-[A-Z])?|Appendix [A-C])")
    for label, published in labels.items():
        assert number.match(published), (label, published)
    assert labels["thm-spas"] == "Theorem 2" and labels["thm-LS-Lip"] == "Theorem 1"
    assert labels["Lotkasharpe"] == labels["eq:Lotkasharpe"] == "Eq. (1)"


def test_readme_names_theorems_by_number_and_label() -> None:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    assert "Theorem thm-" not in text and "Theorem 2 (thm-spas)" in text


# The paper's title as its LaTeX source gives it (\title{...}, the line break dropped).
TITLE = "Lotka-Sharpe Neural Operators for Control of Population PDEs"
PAPER = ROOT.parent / "shared" / "paper" / "lotka-sharpe-neural-operators.tex"


def _prose(path: Path) -> str:
    return " ".join(path.read_text(encoding="utf-8").split())


def test_the_paper_is_cited_by_its_title() -> None:
    for name in ("README.md", "docs/paper.md"):
        assert f"*{TITLE}*" in _prose(ROOT / name), name
    pages = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md")),
             *sorted((ROOT / "lsbench").rglob("*.py"))]
    old = [str(p.relative_to(ROOT)) for p in pages
           if "neural operators for control of age-structured" in _prose(p).lower()]
    assert not old
    if PAPER.exists():  # the LaTeX source, where a checkout has it beside the repository
        title = re.search(r"\\title\{(.*?)\}", PAPER.read_text(encoding="utf-8"), re.S)
        assert title is not None
        assert " ".join(title.group(1).replace("\\\\", " ").split()) == TITLE

