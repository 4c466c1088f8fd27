"""Sphinx extension: ``docs/<page>.md#<anchor>`` in a docstring is a link to that page, anchor.

The docstrings cite the documentation the way a reader of the source needs it, by file and
anchor (``(docs/variables.md#probability)``, ``docs/model.md#monte-carlo, #exact-solver``). On the
site, autodoc would show that as plain text. This hook rewrites each such citation in a
docstring's lines into the role ``:docref:`` before the docstring is parsed; the role makes the
same pending cross-reference a MyST link to a page and anchor makes, so MyST
resolves it against the page's heading slugs and HTML anchors (docs/_ext/html_anchors.py) and
warns, an error under ``-W``, when the page or the anchor does not exist. The text shown is the
citation as written. Citations in literal blocks, doctests and inside other inline markup are
left alone.
"""

from __future__ import annotations

import re
from typing import Any

from docutils import nodes
from sphinx import addnodes
from sphinx.application import Sphinx

#: A citation of a documentation page, ``docs/<page>.md`` or ``docs/<page>.md#<anchor>``, then
#: any further anchors of the same page (``, #other``), not inside a longer path or word.
CITATION = re.compile(
    r"(?<![\w/.-])docs/(?P<page>[\w-]+)\.md(?:#(?P<anchor>[\w-]+))?"
    r"(?P<more>(?:,\s#[\w-]+)*)(?![\w/-])"
)
_MORE = re.compile(r"#([\w-]+)")
#: Inline markup: ``literal``, :role:`text`, `text`_, `text` (a citation inside is left alone)
#: and **strong**, *emphasis* (split around a citation inside: roles do not nest).
_INLINE = re.compile(r"``.+?``|(?::[\w:.+-]+:)?`[^`]+`_{0,2}|\*\*[^*\s].*?\*\*|\*[^*\s][^*]*?\*")
#: Characters reStructuredText accepts before and after inline markup without an escape.
_OPEN_OK = set(" \t'\"([{<-/:")
_CLOSE_OK = set(" \t'\")]}>-/:.,;!?\\")


def _role(target: str, code: bool, before: str, after: str) -> str:
    role = f":docref{'-code' if code else ''}:`{target}`"
    if before and before[-1] not in _OPEN_OK:
        role = "\\ " + role
    if after and after[0] not in _CLOSE_OK:
        role += "\\ "
    return role


def _cite(text: str, code: bool, before: str, after: str) -> str:
    """``text``, one whole citation, as roles: the page (and anchor), then each further anchor
    (``#other``, shown as written, linked to ``docs/<page>.md#<other>``)."""
    m = CITATION.fullmatch(text)
    assert m is not None
    page = f"docs/{m['page']}.md"
    first = page + (f"#{m['anchor']}" if m["anchor"] else "")
    more = m["more"]
    out = _role(first, code, before, more or after)
    for extra in _MORE.finditer(more):
        lead = more[: extra.start()]
        lead = lead[len(lead.rstrip(", \t")) :]  # the ", " just before this anchor
        rest = more[extra.end() :]
        out += lead + _role(f"#{extra[1]} <{page}#{extra[1]}>", code, lead, rest or after)
    return out


def _rewrite_plain(text: str, before: str, after: str) -> str:
    out, last = [], 0
    for m in CITATION.finditer(text):
        out.append(text[last : m.start()])
        left = before + text[: m.start()]
        right = text[m.end() :] + after
        out.append(_cite(m.group(0), False, left, right))
        last = m.end()
    out.append(text[last:])
    return "".join(out)


def _split_emphasis(span: str) -> str:
    """``**text (docs/x.md) more**`` as ``**text (**\\ :docref:`docs/x.md`\\ **) more**``."""
    mark = "**" if span.startswith("**") else "*"
    inner = span[len(mark) : -len(mark)]
    out, last = [], 0
    for m in [*CITATION.finditer(inner), None]:
        piece = inner[last : m.start() if m else len(inner)]
        if piece.strip():
            core = piece.strip()
            lead, trail = piece[: len(piece) - len(piece.lstrip())], piece[len(piece.rstrip()) :]
            out.append(f"{lead}{mark}{core}{mark}{trail}")
        else:
            out.append(piece)
        if m:
            before, after = "".join(out), inner[m.end() :] and mark
            out.append(_cite(m.group(0), False, before, after))
            last = m.end()
    return "".join(out)


def rewrite_line(line: str) -> str:
    """One docstring line with every citation outside inline markup as a ``:docref:`` role (a
    citation that is a whole ``literal`` becomes ``:docref-code:``, shown as code)."""
    out, last = [], 0
    for m in _INLINE.finditer(line):
        out.append(_rewrite_plain(line[last : m.start()], line[:last], line[m.start() :]))
        span = m.group(0)
        inner = span[2:-2] if span.startswith("``") else None
        if inner is not None and CITATION.fullmatch(inner):
            out.append(_cite(inner, True, line[: m.start()], line[m.end() :]))
        elif span.startswith("*") and CITATION.search(span):
            out.append(_split_emphasis(span))
        else:
            out.append(span)
        last = m.end()
    out.append(_rewrite_plain(line[last:], line[:last], ""))
    return "".join(out)


def rewrite_citations(lines: list[str]) -> list[str]:
    """The docstring's lines with the citations of documentation pages as roles; literal blocks
    (after a line ending in ``::``) and doctest lines (``>>>``) unchanged."""
    out: list[str] = []
    block_indent: int | None = None  # the indent of the paragraph that opened a literal block
    opening = False
    for line in lines:
        indent = len(line) - len(line.lstrip())
        if block_indent is not None:
            if not line.strip() or indent > block_indent:
                out.append(line)
                continue
            block_indent = None
        if opening and line.strip():
            opening = False
        stripped = line.strip()
        if stripped.startswith(">>>") or stripped.startswith("..."):
            out.append(line)
            continue
        out.append(rewrite_line(line))
        if stripped.endswith("::") and not stripped.startswith(".. "):
            block_indent = indent
    return out


def _docref(
    name: str,
    rawtext: str,
    text: str,
    lineno: int,
    inliner: Any,
    options: dict[str, Any] | None = None,
    content: list[str] | None = None,
) -> tuple[list[nodes.Node], list[nodes.system_message]]:
    """``:docref:`docs/<page>.md#<anchor>``` (or ``#<anchor> <docs/<page>.md#<anchor>>``, shown
    as the text before `` <``): a MyST page reference, resolved and checked by MyST later."""
    env = inliner.document.settings.env
    shown, _, target = text.partition(" <")
    shown, target = shown.strip(), (target.rstrip(">").strip() or shown.strip())
    m = CITATION.fullmatch(target)
    if m is None or m["more"]:
        msg = inliner.reporter.error(f"not a documentation citation: {text!r}", line=lineno)
        return [inliner.problematic(rawtext, rawtext, msg)], [msg]
    anchor = m["anchor"]
    xref = addnodes.pending_xref(
        rawtext,
        refdomain="doc",
        reftype="myst",
        reftarget=f"docs/{m['page']}",
        reftargetid=anchor or None,
        refdoc=env.docname,
        refexplicit=True,
        classes=["xref", "myst", "docstring-citation"],
    )
    # MyST's resolver shows the children of the reference's first child as the link text.
    inner = nodes.literal(shown, shown) if name.endswith("-code") else nodes.Text(shown)
    xref += nodes.inline("", "", inner)
    xref.source, xref.line = inliner.reporter.get_source_and_line(lineno)
    return [xref], []


def _process(app: Sphinx, what: str, name: str, obj: Any, options: Any, lines: list[str]) -> None:
    lines[:] = rewrite_citations(lines)


def setup(app: Sphinx) -> dict[str, Any]:
    app.add_role("docref", _docref)
    app.add_role("docref-code", _docref)
    app.connect("autodoc-process-docstring", _process)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
