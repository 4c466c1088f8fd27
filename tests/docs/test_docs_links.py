"""Section references by name resolve: a document that sends readers to a section of README.md
or of a docs page by its title (``README, "Error bars"``, ``docs/spec.md "Identity"``,
``(README: Security)``, ``see "Store layout" below``) names a heading that exists.

Anchored citations (``docs/model.md#imf``) and markdown links are checked by
tests/docs/test_repo_self_contained.py and by the strict Sphinx build (``make docs``); a reference
by name is what neither sees, and how half of README's user guide disappeared unnoticed: the
sections were deleted while a dozen files still sent readers to them by name.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from tests.docs.test_repo_self_contained import ROOT, read_text, tracked_files

THIS = Path(__file__).resolve()
_FENCE = re.compile(r"^\s*(```|~~~)")
_HEADING = re.compile(r"^ {0,3}#{1,6}\s+(.*?)\s*#*\s*$")
# a page name, not inside a string literal ("README.md") or a longer path
_PAGE = r"""(?<!["'\w/.-])(README(?:\.md)?|(?:[\w-]+/)*[\w-]+\.md)"""
# README "Title", README, "Title", README.md ("Title"), docs/spec.md: "Title", README's "Title"
_QUOTED = re.compile(_PAGE + r"""(?:'s)?\s*[,:]?\s*\(?\s*["“]([^"”\n]{2,80})["”]""")
# (README: Title), (x; README, Title), see README, Title): a title without quotes, up to the
# closing parenthesis
_BARE = re.compile(
    r"(?:[(;]\s*(?:see\s+)?|\bsee\s+)"
    + _PAGE
    + r"\s*[,:]\s+([A-Z][^()\n\"]{1,60}?(?:\([^()\n]*\))?)\)"
)
# in a markdown page: (see "Title") or "Title" below/above, a section of the same page
_SAME_PAGE = re.compile(
    r"""\(see\s+["“]([^"”\n]{2,80})["”]"""  # (see "Title")
    r"""|["“]([^"”\n]{2,80})["”]\s+(?:below|above)"""  # "Title" below
)


def normalise(title: str) -> str:
    """A heading or a cited title reduced to what a reader would type: no markup, no section
    number, lower case, single spaces."""
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", title)
    text = re.sub(r"<[^>]+>", "", text)
    text = text.replace("`", "").replace("*", "")
    text = re.sub(r"^\d+(\.\d+)*\.?\s+", "", text.strip())
    return re.sub(r"\s+", " ", text).strip(" .:").lower()


def headings(text: str) -> set[str]:
    """The normalised headings of a markdown text (fenced code skipped)."""
    out, in_code = set(), False
    for line in text.splitlines():
        if _FENCE.match(line):
            in_code = not in_code
            continue
        m = None if in_code else _HEADING.match(line)
        if m:
            out.add(normalise(m.group(1)))
    return out


def _resolves(name: str, titles: set[str]) -> bool:
    """A cited name resolves when it is a heading, or the start of one (``Running on HPC`` for
    ``Running on HPC (SLURM)``)."""
    want = normalise(name)
    return any(t == want or t.startswith(want + " ") for t in titles)


def _page_file(page: str, citing: Path, root: Path) -> Path | None:
    name = "README.md" if page == "README" else page
    for candidate in (root / name, citing.parent / name):
        if candidate.is_file():
            return candidate
    return None


def dangling_section_references(path: Path, text: str, root: Path = ROOT) -> list[str]:
    """``path:line: reference`` for every reference by name to a section that does not exist."""
    problems: list[str] = []
    cache: dict[Path, set[str]] = {}

    def titles_of(page: Path) -> set[str]:
        if page not in cache:
            cache[page] = headings(page.read_text(encoding="utf-8", errors="replace"))
        return cache[page]

    rel = path.relative_to(root) if path.is_relative_to(root) else path
    is_md = path.suffix.lower() == ".md"
    for n, line in enumerate(text.splitlines(), start=1):
        for pattern in (_QUOTED, _BARE):
            for m in pattern.finditer(line):
                page, name = m.group(1), m.group(2)
                target = _page_file(page, path, root)
                if target is None:
                    problems.append(f"{rel}:{n}: {page} {name!r}: no such file")
                elif not _resolves(name, titles_of(target)):
                    problems.append(f"{rel}:{n}: {page} {name!r}: no such section")
        if is_md:
            for m in _SAME_PAGE.finditer(line):
                name = m.group(1) or m.group(2)
                if not _resolves(name, headings(text)):
                    problems.append(f"{rel}:{n}: {name!r}: no such section in this page")
    return problems


def test_every_section_reference_by_name_resolves() -> None:
    problems = []
    for path in tracked_files():
        if path.resolve() == THIS:
            continue
        text = read_text(path)
        if text is not None:
            problems += dangling_section_references(path, text)
    assert not problems, "references to sections that do not exist:\n" + "\n".join(problems)


def test_the_checker_finds_what_it_looks_for(tmp_path: Path) -> None:
    (tmp_path / "docs").mkdir()
    (tmp_path / "README.md").write_text("# Tool\n## Running on HPC (SLURM)\n## 3. Error bars\n")
    (tmp_path / "docs" / "spec.md").write_text("# Spec\n## Identity\n```\n## Fenced\n```\n")
    good = (
        'README, "Error bars"; README.md "Running on HPC (SLURM)"; (README: Running on HPC)\n'
        'docs/spec.md ("Identity"); README\'s "error bars"'
    )
    assert dangling_section_references(tmp_path / "a.py", good, tmp_path) == []
    bad = (
        'README, "Security"\n(README: Layout)\ndocs/spec.md "Fenced"\ndocs/none.md "Identity"\n'
        "(jobs; README: Running on a cluster)\nsee README, Security)\n"
        'not a title: (README, and more); Path("README.md").read_text(encoding="utf-8")'
    )
    assert dangling_section_references(tmp_path / "a.py", bad, tmp_path) == [
        "a.py:1: README 'Security': no such section",
        "a.py:2: README 'Layout': no such section",
        "a.py:3: docs/spec.md 'Fenced': no such section",
        "a.py:4: docs/none.md 'Identity': no such file",
        "a.py:5: README 'Running on a cluster': no such section",
        "a.py:6: README 'Security': no such section",
    ]
    page = tmp_path / "docs" / "guide.md"
    text = '# Guide\n## Store layout\nsee "Store layout" below; (see "Security")\n'
    assert dangling_section_references(page, text, tmp_path) == [
        "docs/guide.md:3: 'Security': no such section in this page"
    ]


def test_site_extensions_keep_anchors_and_docstrings(tmp_path: Path) -> None:
    """The two Sphinx extensions of docs/_ext: in-page links to HTML anchors become page links
    (which the strict build resolves or rejects), and numpy-style sections whose 'type' is a
    sentence become a rubric and a definition list, every other line unchanged."""
    import sys

    # the extensions import docutils, which comes with the docs extra: `make docs` (and so CI)
    # runs this file with it; `make test` installs the test extra only
    pytest.importorskip("docutils")
    sys.path.insert(0, str(ROOT / "docs" / "_ext"))
    import html_anchors
    import prose_docstrings

    page = '<a id="peak"></a>\n## Peak\nsee [the peak](#peak) and [a heading](#other)\n'
    # the page link is assembled so that the repository-wide citation check does not read it
    page_link = "](model" + ".md#peak)"
    assert html_anchors._local_links_to_page_links("docs/model", page) == page.replace(
        "](#peak)", page_link
    )
    lines = [
        "Draw it.",
        "",
        "Parameters",
        "----------",
        "peaks : ``D_peak_km`` over",
        "    the combinations.",
        "panels : ``alpha`` or ``St_L``.",
        "",
        "Done.",
    ]
    assert prose_docstrings.rewrite_sections(lines) == [
        "Draw it.",
        "",
        ".. rubric:: Parameters",
        "",
        "``peaks``",
        "    ``D_peak_km`` over",
        "    the combinations.",
        "``panels``",
        "    ``alpha`` or ``St_L``.",
        "",
        "",
        "Done.",
    ]
