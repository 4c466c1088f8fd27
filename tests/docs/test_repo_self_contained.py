"""The repository explains itself (docs/README.md): no file cites a path outside it, and every
citation of a documentation page and anchor (``docs/model.md#thresholds``, markdown links)
resolves to a file and an anchor that exist.

The scanned files are those git tracks (every file when the tree is not a git checkout, minus
virtual environments, caches and results). This file is skipped: it has to spell the patterns.
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
THIS = Path(__file__).resolve()

#: Anchors of docs/model.md that docstrings, help texts and other pages cite.
MODEL_ANCHORS = (
    "constants",
    "levels",
    "multipliers",
    "anticorrelation",
    "monte-carlo",
    "exact-solver",
    "nebula",
    "mass-budget",
    "thresholds",
    "imf",
    "drag",
    "concentration",
    "figures",
)

# Paths outside the repository: the team's private notes and absolute machine paths.
OUTSIDE_PATTERNS = (
    re.compile(r"\.\./shared\b"),
    re.compile(r"\bshared/docs\b"),
    re.compile(r"\bMODEL\.md\b"),
    re.compile(r"\bDESIGN\.md\b"),
    re.compile(r"\bSTYLE\.md\b"),
    re.compile(r"(?<![\w.])/work/"),
    re.compile(r"(?<![\w.])/home/\w"),
    re.compile(r"(?<![\w.])/Users/\w"),
)

_SKIP_DIRS = {".git", ".venv", "venv", "__pycache__", "results", "build", "dask-worker-space"}
_FENCE = re.compile(r"^\s*(```|~~~)")
_HEADING = re.compile(r"^ {0,3}(#{1,6})\s+(.*?)\s*#*\s*$")
_EXPLICIT_ANCHOR = re.compile(r"<a\s+(?:id|name)=\"([^\"]+)\"")
_MD_LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")
# A textual citation such as docs/model.md#imf or README.md#command-line (not a URL or ../path).
_TEXT_CITATION = re.compile(r"(?<![\w./-])((?:[\w-]+/)*[\w.-]+\.md)#([\w-]+)")


def tracked_files(root: Path = ROOT) -> list[Path]:
    """Files git tracks under ``root``, or every ordinary file if it is not a git checkout."""
    try:
        out = subprocess.run(
            ["git", "ls-files", "-z"], cwd=root, capture_output=True, check=True, timeout=60
        ).stdout.decode()
        files = [root / p for p in out.split("\0") if p]
        if files:
            return [f for f in files if f.is_file()]
    except (OSError, subprocess.SubprocessError):
        pass
    return [
        p
        for p in root.rglob("*")
        if p.is_file()
        and not any(part in _SKIP_DIRS or part.endswith(".egg-info") for part in p.parts)
        and ".zarr" not in str(p)
    ]


def read_text(path: Path) -> str | None:
    """The file's text, or None for a binary file."""
    data = path.read_bytes()
    if b"\0" in data:
        return None
    return data.decode("utf-8", errors="replace")


def outside_citations(text: str) -> list[tuple[int, str]]:
    """``(line number, matched text)`` of every citation of a path outside the repository."""
    hits = []
    for n, line in enumerate(text.splitlines(), start=1):
        for pattern in OUTSIDE_PATTERNS:
            for m in pattern.finditer(line):
                hits.append((n, m.group(0)))
    return hits


def github_slug(heading: str) -> str:
    """The anchor GitHub gives a heading: markup and punctuation dropped, lower case, spaces to
    hyphens (letters, digits, ``_`` and ``-`` are kept)."""
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", heading)  # a link's text only
    text = re.sub(r"<[^>]+>", "", text)  # inline HTML such as <a id=...></a>
    text = text.strip().lower()
    text = re.sub(r"[^\w\- ]", "", text)
    return text.replace(" ", "-")


def markdown_anchors(text: str) -> set[str]:
    """Anchors a markdown page defines: heading slugs (with GitHub's -1, -2 for repeats) and
    explicit ``<a id="...">`` / ``<a name="...">``."""
    anchors: set[str] = set()
    seen: dict[str, int] = {}
    in_code = False
    for line in text.splitlines():
        if _FENCE.match(line):
            in_code = not in_code
            continue
        if in_code:
            continue
        anchors.update(_EXPLICIT_ANCHOR.findall(line))
        m = _HEADING.match(line)
        if m:
            slug = github_slug(m.group(2))
            k = seen.get(slug, 0)
            anchors.add(slug if k == 0 else f"{slug}-{k}")
            seen[slug] = k + 1
    return anchors


def _outside_code(text: str) -> str:
    """Markdown text with fenced code blocks blanked (their lines kept for numbering)."""
    out, in_code = [], False
    for line in text.splitlines():
        if _FENCE.match(line):
            in_code = not in_code
            out.append("")
        else:
            out.append("" if in_code else line)
    return "\n".join(out)


def broken_references(path: Path, text: str, root: Path = ROOT) -> list[str]:
    """Every citation in ``text`` (of the file ``path``) whose file or anchor does not exist:
    textual ``page.md#anchor`` citations in any file, and relative links in markdown files,
    which must also stay inside ``root``."""
    problems: list[str] = []
    cache: dict[Path, set[str]] = {}

    def anchors_of(page: Path) -> set[str]:
        if page not in cache:
            cache[page] = markdown_anchors(page.read_text(encoding="utf-8", errors="replace"))
        return cache[page]

    rel = path.relative_to(root) if path.is_relative_to(root) else path
    for n, line in enumerate(text.splitlines(), start=1):
        for m in _TEXT_CITATION.finditer(line):
            page, anchor = m.group(1), m.group(2)
            candidates = [root / page, path.parent / page]
            found = [c for c in candidates if c.is_file()]
            if not found:
                problems.append(f"{rel}:{n}: {page}#{anchor}: no such file")
            elif not any(anchor in anchors_of(c) for c in found):
                problems.append(f"{rel}:{n}: {page}#{anchor}: no such anchor")
    if path.suffix.lower() != ".md":
        return problems
    own = markdown_anchors(text)
    for n, line in enumerate(_outside_code(text).splitlines(), start=1):
        for m in _MD_LINK.finditer(line):
            target = m.group(1)
            if re.match(r"[a-z][a-z0-9+.-]*:", target):  # http:, https:, mailto:
                continue
            page, _, anchor = target.partition("#")
            if not page:
                if anchor not in own:
                    problems.append(f"{rel}:{n}: #{anchor}: no such anchor in this page")
                continue
            dest = (path.parent / page).resolve()
            if not dest.is_relative_to(root.resolve()):
                problems.append(f"{rel}:{n}: {target}: points outside the repository")
            elif not dest.exists():
                problems.append(f"{rel}:{n}: {target}: no such file")
            elif anchor and dest.suffix.lower() == ".md" and anchor not in anchors_of(dest):
                problems.append(f"{rel}:{n}: {target}: no such anchor")
    return problems


def _scanned() -> list[tuple[Path, str]]:
    out = []
    for p in tracked_files():
        if p.resolve() == THIS:
            continue
        text = read_text(p)
        if text is not None:
            out.append((p, text))
    return out


# ------------------------------------------------------------------------------------- tests


def test_no_file_cites_a_path_outside_the_repository() -> None:
    hits = [
        f"{p.relative_to(ROOT)}:{n}: {what}"
        for p, text in _scanned()
        for n, what in outside_citations(text)
    ]
    assert not hits, f"{len(hits)} citations of paths outside the repository:\n" + "\n".join(
        hits[:50]
    )


def test_every_documentation_citation_resolves() -> None:
    problems = [msg for p, text in _scanned() for msg in broken_references(p, text)]
    assert not problems, "\n".join(problems)


def test_model_page_defines_the_cited_anchors() -> None:
    anchors = markdown_anchors((ROOT / "docs" / "model.md").read_text(encoding="utf-8"))
    missing = [a for a in MODEL_ANCHORS if a not in anchors]
    assert not missing, f"docs/model.md lacks the anchors {missing}"


def test_docs_index_lists_every_page() -> None:
    index = (ROOT / "docs" / "README.md").read_text(encoding="utf-8")
    pages = sorted(p.name for p in (ROOT / "docs").glob("*.md") if p.name != "README.md")
    assert pages, "docs/ has no pages"
    assert [p for p in pages if f"]({p})" not in index] == []


def test_checkers_find_what_they_look_for(tmp_path: Path) -> None:
    """The checkers themselves: each kind of bad citation is reported, good ones are not."""
    # The bad citation is assembled at run time so that this file does not cite it itself.
    up = ".." + "/"
    assert outside_citations(f"see {up}shared/docs/MODEL.md §4\nfine\n(DESIGN.md)") == [
        (1, up + "shared"),
        (1, "shared/docs"),
        (1, "MODEL.md"),
        (3, "DESIGN.md"),
    ]
    assert outside_citations("open /work/main/x and /home/me") == [(1, "/work/"), (1, "/home/m")]
    assert outside_citations("docs/model.md#imf, https://example.org/work/x") == []

    assert github_slug("5. Monte-Carlo cascade (HC20 §2.2, Table 2)") == (
        "5-monte-carlo-cascade-hc20-22-table-2"
    )
    assert github_slug("Group `imf`: IMFs, peaks") == "group-imf-imfs-peaks"
    page = '# Title\n<a id="x-y"></a>\n## Same\n## Same\n```\n# not a heading\n```\n'
    assert markdown_anchors(page) == {"title", "x-y", "same", "same-1"}

    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "a.md").write_text(page)
    good = tmp_path / "mod.py"
    text = "cites docs/a.md#x-y and docs/a.md#same-1"
    assert broken_references(good, text, tmp_path) == []
    bad = "docs/a.md#nope and docs/b.md#title"
    assert broken_references(good, bad, tmp_path) == [
        "mod.py:1: docs/a.md#nope: no such anchor",
        "mod.py:1: docs/b.md#title: no such file",
    ]
    md = tmp_path / "docs" / "c.md"
    links = "[a](a.md#same) [b](../../outside.md) [c](#here) [d](missing.md) [e](https://x.org)"
    assert broken_references(md, links, tmp_path) == [
        "docs/c.md:1: ../../outside.md: points outside the repository",
        "docs/c.md:1: #here: no such anchor in this page",
        "docs/c.md:1: missing.md: no such file",
    ]
