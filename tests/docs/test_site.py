"""The documentation site as a reader sees it (issue 38): a citation ``docs/<page>.md#<anchor>``
in a docstring is a link (docs/_ext/docstring_links.py), every page has a sidebar that reaches
every page and one with its own sections, and the header is one row at 1280 px.

The built-site tests check the site ``make docs`` has just built when ``DOCS_SITE`` names it,
else they build one (strictly, as ``make docs`` does) into a temporary directory. Sphinx is the
``docs`` extra: without it these tests skip (``make docs`` installs it and runs them).
"""

from __future__ import annotations

import ast
import contextlib
import io
import os
import re
import shutil
import sys
import tempfile
import textwrap
import warnings
from pathlib import Path

import pytest

pytest.importorskip("sphinx")
pytest.importorskip("myst_parser")
bs4 = pytest.importorskip("bs4")

from sphinx.cmd.build import build_main  # noqa: E402
from sphinx.util.docstrings import prepare_docstring  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "docs" / "_ext"))
from docstring_links import CITATION, rewrite_citations  # noqa: E402

STRICT = ["-E", "-W", "--keep-going", "-n", "-q"]
#: A role the rewrite made (the citation it holds is a link once built).
_ROLE = re.compile(r":docref(?:-code)?:`[^`]*`")


def _build(source: Path, conf: Path, out: Path) -> tuple[int, str]:
    """The strict HTML build of ``source`` with the conf.py in ``conf``: (status, its warnings)."""
    err = io.StringIO()
    with warnings.catch_warnings(), contextlib.redirect_stderr(err):
        # the libraries' deprecations of each other's API (MyST of Sphinx's) are not this
        # project's warnings, and sphinx-build does not stop on them; Sphinx's own warnings
        # are what -W makes errors
        warnings.simplefilter("ignore", DeprecationWarning)
        warnings.simplefilter("ignore", PendingDeprecationWarning)
        status = build_main([*STRICT, "-c", str(conf), "-b", "html", str(source), str(out)])
    return status, err.getvalue()


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    """The built site's root (docs pages are under ``docs/``)."""
    given = os.environ.get("DOCS_SITE")
    if given:
        return Path(given).resolve()
    out = tmp_path_factory.mktemp("site")
    status, log = _build(ROOT, ROOT / "docs", out)
    assert status == 0, log
    return out


def _html(path: Path):
    return bs4.BeautifulSoup(path.read_text(encoding="utf-8"), "html.parser")


def _pages(site: Path) -> list[Path]:
    """The site's pages: one per markdown page of the source (docs/conf.py include_patterns)."""
    found = [
        p
        for p in site.rglob("*.html")
        if not p.relative_to(site).parts[0].startswith("_")
        and p.name not in {"genindex.html", "search.html", "py-modindex.html"}
    ]
    assert len(found) >= 15, found
    return sorted(found)


# -------------------------------------------------------------- the rewrite (no build needed)


@pytest.mark.parametrize(
    ("line", "expected"),
    [
        (
            "the method (docs/variables.md#probability).",
            "the method (:docref:`docs/variables.md#probability`).",
        ),
        (
            "(docs/model.md#monte-carlo, #exact-solver)",
            "(:docref:`docs/model.md#monte-carlo`, "
            ":docref:`#exact-solver <docs/model.md#exact-solver>`)",
        ),
        ("see ``docs/spec.md``.", "see :docref-code:`docs/spec.md`."),
        ("docs/model.md's thing", ":docref:`docs/model.md`'s thing"),
        (
            "**Decision (docs/model.md#imf)**: x",
            "**Decision (**\\ :docref:`docs/model.md#imf`\\ **)**: x",
        ),
        ('a"docs/model.md#imf"b', 'a":docref:`docs/model.md#imf`"b'),
        # not citations of a page of the site, or inside markup that stays as it is
        ("mydocs/model.md, docs/model.md/x, sweeps/README.md", None),
        (":func:`docs/a.md` and ``python docs/a.md --x``", None),
        (">>> open('docs/model.md')", None),
    ],
)
def test_the_rewrite_turns_citations_into_roles(line, expected):
    assert rewrite_citations([line]) == [line if expected is None else expected]


def test_a_literal_block_is_left_as_written():
    lines = ["Example::", "", "    docs/model.md#imf", "", "then docs/model.md"]
    assert rewrite_citations(lines) == [*lines[:4], "then :docref:`docs/model.md`"]


def _docstrings() -> list[tuple[str, str]]:
    """(``file:line``, docstring) of every module, class and function under pipeline/."""
    out = []
    for path in sorted((ROOT / "pipeline").rglob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in [tree, *ast.walk(tree)]:
            if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef):
                doc = ast.get_docstring(node, clean=False)
                if doc:
                    line = getattr(node, "lineno", 1)
                    out.append((f"{path.relative_to(ROOT)}:{line}", doc))
    return out


def test_every_citation_in_the_docstrings_becomes_a_link():
    """What the rewrite leaves of pipeline/'s docstrings, roles removed, cites no page: a
    citation written in a way the rewrite does not see would stay plain text on the site."""
    docs = _docstrings()
    assert sum(bool(CITATION.search(d)) for _, d in docs) > 50  # the scan sees them
    plain = []
    for where, doc in docs:
        rewritten = "\n".join(rewrite_citations(prepare_docstring(doc)))
        for m in CITATION.finditer(_ROLE.sub("", rewritten)):
            plain.append(f"{where}: {m.group(0)}")
    assert not plain, "citations left as plain text:\n" + "\n".join(plain)


# ----------------------------------------------------------- the extension in a tiny project

_CONF = """
import sys
sys.path.insert(0, {ext!r})
sys.path.insert(0, {root!r})
extensions = ["myst_parser", "sphinx.ext.autodoc", "html_anchors", "docstring_links"]
root_doc = "docs/index"
exclude_patterns = ["out"]
html_theme = "basic"
myst_heading_anchors = 6
"""


#: The tiny project's page (assembled here so that the repository-wide check of citations,
#: tests/docs/test_repo_self_contained.py, does not read its citations as the repository's).
PAGE = "docs/page" + ".md"


def _tiny(tmp_path: Path, docstring: str) -> tuple[int, str, Path]:
    """A project of two pages and a module with ``docstring``, built strictly."""
    proj = tmp_path / "proj"
    (proj / "docs").mkdir(parents=True)
    module = "tinymod_" + re.sub(r"\W", "_", tmp_path.name)  # one per test: imported by name
    (proj / "docs" / "conf.py").write_text(
        _CONF.format(ext=str(ROOT / "docs" / "_ext"), root=str(proj))
    )
    (proj / "docs" / "index.md").write_text(
        f"# Index\n\n```{{toctree}}\npage\n```\n\n```{{eval-rst}}\n.. automodule:: {module}\n```\n"
    )
    (proj / "docs" / "page.md").write_text('# Page\n\n## Real section\n\n<a id="named"></a>\nx\n')
    (proj / f"{module}.py").write_text(f'"""{docstring}"""\n')
    try:
        status, log = _build(proj, proj / "docs", proj / "out")
    finally:
        sys.modules.pop(module, None)
    return status, log, proj / "out"


def test_a_citation_of_a_real_anchor_is_a_link(tmp_path):
    status, log, out = _tiny(tmp_path, f"See {PAGE}#real-section, #named and {PAGE}.")
    assert status == 0, log
    links = {
        a.get_text(): a["href"] for a in _html(out / "docs" / "index.html").select("a.reference")
    }
    assert links[f"{PAGE}#real-section"] == "page.html#real-section"
    assert links["#named"] == "page.html#named"
    assert links[PAGE] == "page.html"


@pytest.mark.parametrize(
    ("docstring", "named"), [(f"{PAGE}#nope", "nope"), ("docs/gone" + ".md#x", "gone")]
)
def test_a_citation_of_a_missing_page_or_anchor_fails_the_build(tmp_path, docstring, named):
    status, log, _ = _tiny(tmp_path, f"See {docstring}.")
    assert status != 0
    assert named in log


# -------------------------------------------------------------------------- the built site


@pytest.mark.slow
def test_the_api_page_shows_every_citation_as_a_link_that_resolves(site):
    page = site / "docs" / "api.html"
    main = _html(page).select_one("main")
    plain = [
        str(t).strip()[:100]
        for t in main.find_all(string=CITATION)
        if t.find_parent("a") is None and t.find_parent("pre") is None
    ]
    assert not plain, f"plain-text citations on {page.name}: {plain}"
    links = main.select("a.docstring-citation")
    assert len(links) >= 10
    for a in links:
        target, _, anchor = a["href"].partition("#")
        dest = (page.parent / target).resolve()
        assert dest.is_file(), a
        if anchor:
            assert _html(dest).find(id=anchor) is not None, a


@pytest.mark.slow
def test_every_page_has_a_sidebar_that_reaches_every_page(site):
    """The primary sidebar links every page (the front page of the site, docs/index, is the
    header's title link)."""
    pages = _pages(site)
    for page in pages:
        soup = _html(page)
        nav = soup.select_one("nav.site-nav")
        assert nav is not None, page
        links = [*nav.select("a[href]"), *soup.select(".bd-header a.navbar-brand[href]")]
        hrefs = {a["href"].partition("#")[0] for a in links}
        reached = {(page.parent / h).resolve() for h in hrefs if h} | {page.resolve()}
        missing = [str(p.relative_to(site)) for p in pages if p.resolve() not in reached]
        assert not missing, f"{page.relative_to(site)}: the sidebar does not link {missing}"


@pytest.mark.slow
def test_every_page_shows_its_own_sections(site):
    """The secondary sidebar ("On this page") links each top-level section of the page."""
    for page in _pages(site):
        soup = _html(page)
        top = [s["id"] for s in soup.select("main article > section > section[id]")]
        if not top:
            continue
        toc = soup.select_one("nav#pst-page-toc-nav")
        assert toc is not None, page
        linked = {a["href"].lstrip("#") for a in toc.select("a[href^='#']")}
        missing = [s for s in top if s not in linked]
        assert not missing, f"{page.relative_to(site)}: 'On this page' lacks {missing}"


#: The header's items that must share one row (the title, the links, the search button, the theme
#: switch), each with its text and vertical extent in the page.
_HEADER_ITEMS = """() => {
  const header = document.querySelector('.bd-header');
  const items = [
    header.querySelector('.navbar-brand'),
    ...header.querySelectorAll('.navbar-header-items .bd-navbar-elements > li'),
    header.querySelector('.search-button-field'),
    header.querySelector('.theme-switch-button'),
  ].filter((e) => e && e.offsetParent !== null);
  return items.map((e) => {
    const r = e.getBoundingClientRect();
    return {text: e.textContent.trim().slice(0, 40), top: r.top, bottom: r.bottom};
  });
}"""


@pytest.mark.slow
@pytest.mark.parametrize("page", ["docs/index.html", "docs/variables.html", "docs/api.html"])
def test_the_header_is_one_row_at_1280_px(site, chromium, page, tmp_path):
    from playwright.sync_api import sync_playwright

    from tests.chromium import CHROMIUM_ARGS

    profile = tempfile.mkdtemp(prefix="cascade-docs-chromium-")
    try:
        with sync_playwright() as pw:
            context = pw.chromium.launch_persistent_context(
                profile,
                executable_path=chromium,
                headless=True,
                args=CHROMIUM_ARGS,
                viewport={"width": 1280, "height": 900},
            )
            try:
                tab = context.new_page()
                tab.goto((site / page).as_uri())
                items = tab.evaluate(_HEADER_ITEMS)
                tab.screenshot(path=str(tmp_path / "header.png"))
            finally:
                context.close()
    finally:
        shutil.rmtree(profile, ignore_errors=True)
    assert len(items) >= 5, items  # the title, the links, the search button, the theme switch
    shared = min(i["bottom"] for i in items) - max(i["top"] for i in items)
    assert shared > 0, f"{page}: the header items are not on one row at 1280 px: " + (
        textwrap.shorten(str(items), 400)
    )
