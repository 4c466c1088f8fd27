"""Sphinx configuration of the documentation site (``make docs``).

The site is built from the repository root, not from docs/ alone, so that the pages GitHub
shows (README.md, sweeps/README.md, catalog/README.md) are pages of the site too and every
relative link between them is checked by the build: ``sphinx-build -c docs . build/docs``.
Markdown is parsed by MyST; pages keep GitHub-compatible ``<a id="..."></a>`` anchors, which
``docs/_ext/html_anchors.py`` turns into Sphinx labels (so ``model.md#thresholds`` resolves, and
a link to an anchor that does not exist is a warning, which ``-W`` makes an error).
"""

from __future__ import annotations

import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
sys.path.insert(0, str(DOCS / "_ext"))
sys.path.insert(0, str(ROOT))

from pipeline import __version__  # noqa: E402

project = "cascade-pipeline"
author = "the cascade-pipeline developers"
copyright = "2026, the cascade-pipeline developers"  # noqa: A001
release = __version__
version = __version__

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "html_anchors",
    "prose_docstrings",
    "docstring_links",
]

root_doc = "docs/index"
# Only the documentation pages: everything else in the tree (sources, tests, results, the
# virtual environment) is not part of the site.
include_patterns = [
    "README.md",
    "CHANGELOG.md",
    "docs/*.md",
    "sweeps/README.md",
    "catalog/README.md",
]
exclude_patterns = ["build", ".venv*", "results", "docs/_build"]

source_suffix = {".md": "markdown"}
myst_heading_anchors = 6  # GitHub-style heading slugs, as GitHub renders the same files
myst_enable_extensions = ["colon_fence", "dollarmath"]
# A link to a file of the repository that is not a page (a .py or .toml file) is a link to the
# file on disk, not a broken cross-reference.
myst_url_schemes = ["http", "https", "mailto"]

nitpicky = True
# Types of other libraries in signatures: there is no network at build time, so no intersphinx
# inventories; they are shown as text.
nitpick_ignore_regex = [
    ("py:.*", r"(xr|xarray|np|numpy|pd|pandas|matplotlib|dask|zarr|os|pathlib|collections)\..*"),
    ("py:.*", r"(Path|Figure|Axes|PathLike|Sequence|Mapping|Iterable|Any|Callable)"),
    ("py:.*", r"(DataTree|Dataset|DataArray|DataFrame|ndarray|ArrayLike)"),
    # Internal types that public signatures mention; they are not part of the public API.
    ("py:.*", r"pipeline\.(model|figures\.kinds|analysis\.sensitivity|store\.lock)\..*"),
    ("py:.*", r"(SELECTORS|SelectionError|Drawn|Region|BinGrid)"),
]

autodoc_typehints = "signature"
autodoc_member_order = "bysource"

html_theme = "pydata_sphinx_theme"
#: Header links before the "More" dropdown.
HEADER_LINKS = 5
html_title = f"cascade-pipeline {__version__}"
html_theme_options = {
    "navigation_with_keys": False,
    # The secondary sidebar ("On this page", the theme's page-toc) shows the page's sections
    # two levels deep.
    "show_toc_level": 2,
    # The header: the first pages of the toctree (docs/index.md, short titles), the others
    # under "More", so that the header is one row at 1280 px (tests/docs/test_site.py).
    "header_links_before_dropdown": HEADER_LINKS,
}
# The primary sidebar: every page of the site under its toctree caption
# (docs/_templates/site-nav.html), on every page.
templates_path = ["_templates"]
html_sidebars = {"**": ["site-nav.html"]}
html_static_path: list[str] = []
# The build must not reach the network (no icons, fonts or analytics from elsewhere).
html_theme_options["icon_links"] = []
suppress_warnings: list[str] = []
