"""Sphinx extension: GitHub-style ``<a id="NAME"></a>`` anchors are link targets of the site.

The documentation pages are read on GitHub and on the site. GitHub needs an HTML anchor to
give a section a short stable name (``docs/model.md#thresholds``). MyST resolves a link
``<page>.md#<name>`` against the page's heading slugs (``myst_slugs``); this extension adds every
raw ``<a id="NAME"></a>`` of a page to them, pointing at the anchor itself (the HTML builder
writes the raw anchor unchanged). So one source serves both, and the strict build resolves a
``<page>.md#<name>`` link exactly when the page defines NAME, and warns (an error under ``-W``)
when it does not.
"""

from __future__ import annotations

import re
from typing import Any

from docutils import nodes
from sphinx.application import Sphinx

_ANCHOR = re.compile(r'<a\s+(?:id|name)="([^"]+)"\s*>')
_LOCAL_LINK = re.compile(r"\]\(#([\w-]+)\)")


def _local_links_to_page_links(docname: str, text: str) -> str:
    """``[text](#NAME)`` becomes ``[text](<page>.md#<name>)`` where NAME is an HTML anchor of the
    page: MyST resolves an in-page ``#NAME`` only against heading slugs, a page link also
    against the anchors registered below. Other in-page links are left for MyST to check."""
    names = set(_ANCHOR.findall(text))
    page = docname.rsplit("/", 1)[-1] + ".md"

    def repl(m: re.Match[str]) -> str:
        return f"]({page}#{m.group(1)})" if m.group(1) in names else m.group(0)

    return _LOCAL_LINK.sub(repl, text)


def _source_read(app: Sphinx, docname: str, source: list[str]) -> None:
    source[0] = _local_links_to_page_links(docname, source[0])


def _next_title(node: nodes.Node) -> str:
    """The text of the first section title after ``node`` in document order ("" if none)."""
    for later in node.findall(nodes.title, include_self=False, descend=True, siblings=True):
        return later.astext()
    return ""


def _register_anchors(app: Sphinx, doctree: nodes.document) -> None:
    env = app.env
    slugs = env.metadata[env.docname].setdefault("myst_slugs", {})
    for raw in doctree.findall(nodes.raw):
        if raw.get("format") != "html":
            continue
        for name in _ANCHOR.findall(raw.astext()):
            slugs.setdefault(name, (raw.line, name, _next_title(raw)))


def setup(app: Sphinx) -> dict[str, Any]:
    app.connect("source-read", _source_read)
    app.connect("doctree-read", _register_anchors)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
