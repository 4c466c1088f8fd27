"""Sphinx extension: the project's numpy-style docstrings rendered as written.

The docstrings use numpy's section layout (``Parameters`` underlined by dashes) but put a
sentence, not a type, after ``name :``, and continue it on indented lines. Napoleon would read
that sentence as a type; plain reStructuredText reads the section as a broken definition list.
This hook turns each such section into a rubric and a definition list (the name, then its
description), leaving every other line of a docstring untouched.
"""

from __future__ import annotations

import re
from typing import Any

from sphinx.application import Sphinx

_SECTIONS = {"Parameters", "Returns", "Raises", "Yields", "Attributes", "Other Parameters"}
_ENTRY = re.compile(r"^(\*{0,2}[A-Za-z_][\w, *]*?)\s+:\s*(.*)$")


def rewrite_sections(lines: list[str]) -> list[str]:
    """The docstring's lines with every numpy-style section as a rubric and definition list."""
    out: list[str] = []
    i = 0
    while i < len(lines):
        line = lines[i]
        underline = lines[i + 1] if i + 1 < len(lines) else ""
        if line.strip() in _SECTIONS and underline.strip() and set(underline.strip()) == {"-"}:
            out += [f".. rubric:: {line.strip()}", ""]
            i += 2
            while i < len(lines) and lines[i].strip():
                entry = _ENTRY.match(lines[i])
                if entry and not lines[i].startswith(" "):
                    out.append(f"``{entry.group(1).strip()}``")
                    if entry.group(2):
                        out.append(f"    {entry.group(2)}")
                elif lines[i].startswith(" "):
                    out.append(lines[i])
                else:  # a sentence at the section's indent: a description without a name
                    out.append(lines[i])
                i += 1
            out.append("")
            continue
        out.append(line)
        i += 1
    return out


def _process(app: Sphinx, what: str, name: str, obj: Any, options: Any, lines: list[str]) -> None:
    lines[:] = rewrite_sections(lines)


def setup(app: Sphinx) -> dict[str, Any]:
    app.connect("autodoc-process-docstring", _process)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
