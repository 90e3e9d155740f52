"""The documentation is self-contained: what users get points only to files they have.

Every reference to the reading of the paper points to docs/reading-of-the-paper.md with an
anchor that exists there; nothing points to reading notes outside the repository.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
READING = REPO / "docs" / "reading-of-the-paper.md"

#: What users get: the package, its data, the docs, the examples and the tools.
PRODUCT = [
    "src",
    "scenarios",
    "sweeps",
    "tunes",
    "examples",
    "benchmarks",
    "docs",
    "scripts",
    ".ci",
]
PRODUCT_FILES = ["README.md", "pyproject.toml"]

#: Names of files that users do not have: the outside reading notes and their folder.
FORBIDDEN = [re.compile(r"reading\.md", re.IGNORECASE), re.compile(r"\.\./shared|shared/paper")]

REF = re.compile(r"reading-of-the-paper\.md#([A-Za-z0-9_-]*)")
ANCHOR = re.compile(r"""<a id="([^"]+)"></a>""")


def text_files(roots, files=()):
    """Every UTF-8 text file under the roots (no caches, no binaries), and the files."""
    out = [REPO / f for f in files]
    for root in roots:
        for path in sorted((REPO / root).rglob("*")):
            if not path.is_file() or "__pycache__" in path.parts or path.suffix in (".pyc",):
                continue
            out.append(path)
    texts = {}
    for path in out:
        try:
            texts[path] = path.read_text(encoding="utf-8")
        except UnicodeDecodeError:
            continue
    return texts


def anchors(text: str) -> list[str]:
    """The explicit anchors <a id="..."></a> of a Markdown page, in order."""
    return ANCHOR.findall(text)


def dangling(texts: dict, known: set[str]) -> list[str]:
    """'file:line: #anchor' for every reference whose anchor is not in ``known``."""
    bad = []
    for path, text in texts.items():
        for n, line in enumerate(text.splitlines(), 1):
            for anchor in REF.findall(line):
                if anchor not in known:
                    bad.append(f"{path}:{n}: #{anchor}")
    return bad


@pytest.fixture(scope="module")
def product():
    return text_files(PRODUCT, PRODUCT_FILES)


def test_the_product_names_no_outside_reading_notes(product):
    assert len(product) > 40  # the scan found the files
    hits = [
        f"{path.relative_to(REPO)}:{n}: {line.strip()}"
        for path, text in product.items()
        for n, line in enumerate(text.splitlines(), 1)
        if any(p.search(line) for p in FORBIDDEN)
    ]
    assert not hits, "references to files users do not have:\n" + "\n".join(hits)


def test_every_reference_points_to_an_anchor_that_exists(product):
    known = set(anchors(READING.read_text(encoding="utf-8")))
    tests = {p: t for p, t in text_files(["tests"]).items() if p != Path(__file__).resolve()}
    texts = {**product, **tests}
    refs = sum(len(REF.findall(t)) for t in texts.values())
    assert refs >= 30  # messages, docstrings, scenario files and tests point there
    assert not dangling(texts, known)


def test_the_checker_catches_a_dangling_anchor():
    texts = {Path("x.py"): "ok docs/reading-of-the-paper.md#cbar\nbad reading-of-the-paper.md#nope"}
    assert dangling(texts, {"cbar"}) == ["x.py:2: #nope"]
    assert dangling(texts, {"cbar", "nope"}) == []
    # an empty anchor is a dangling one too
    assert dangling({Path("y"): "docs/reading-of-the-paper.md#"}, {"cbar"}) == ["y:1: #"]


def test_the_reading_page_covers_every_point_with_numbered_stable_anchors():
    text = READING.read_text(encoding="utf-8")
    found = anchors(text)
    assert len(found) == len(set(found)), "an anchor is defined twice"
    for required in [
        "cbar", "plant-scale", "eso-gains", "fal", "theta-hat", "hgo", "baselines",
        "actuator-limits", "leader-heading", "metrics", "claims",
    ]:  # fmt: skip
        assert required in found, required
    # every section is numbered in order and carries an anchor just before its heading
    sections = re.findall(r'<a id="([^"]+)"></a>\n## (\d+)\. ', text)
    assert [int(n) for _, n in sections] == list(range(1, len(sections) + 1))
    assert len(sections) >= 13
    # the contents table lists every section's anchor, and its links work
    for anchor, _ in sections:
        assert f"(#{anchor})" in text, anchor
    assert set(re.findall(r"\]\(#([^)]+)\)", text)) <= set(found)


def test_the_docs_links_resolve_and_readme_points_to_them():
    index = (REPO / "docs" / "index.md").read_text(encoding="utf-8")
    for target in re.findall(r"\]\(([^)#]+)", index):
        assert (REPO / "docs" / target).is_file(), target
    assert "reading-of-the-paper.md" in index
    readme = (REPO / "README.md").read_text(encoding="utf-8")
    assert "docs/reading-of-the-paper.md" in readme and "docs/index.md" in readme
    for target in re.findall(r"\]\((docs/[^)#]+)", readme):
        assert (REPO / target).is_file(), target
