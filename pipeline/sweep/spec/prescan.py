"""Bounds a spec's TOML is held to before it is parsed, so that no file can make parsing hang.

Python's ``tomllib`` handles a dotted key in time quadratic in its number of parts: one 200 KB
line ``a.a.a...a = 1`` takes minutes. A spec's own keys are at most four parts deep
(``nebula.restrict[0].when.A_ratio``) and a spec has a few dozen of them, so the bounds below
are generous for any spec and keep the parser's work linear in the file's size:

* :data:`MAX_KEY_PARTS` parts in one key (``a.b.c`` has 3; a table header's key counts too),
* :data:`MAX_KEY_CHARS` characters in one key as written,
* :data:`MAX_KEYS` keys and table headers in the whole file.

:func:`check_toml_shape` finds the keys with one linear pass that follows TOML's grammar just
far enough to tell a key from a value (strings, multi-line strings, arrays, inline tables,
comments). Where the text stops being TOML it stops looking: ``tomllib`` reports that syntax
error itself, at or before that point, so every key it reads before is within the bounds.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

MAX_KEY_PARTS = 16
MAX_KEY_CHARS = 1024
MAX_KEYS = 10_000

_BARE_KEY = frozenset("ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789_-")
_SCALAR_END = frozenset(" \t\r\n,]}#")
_DATE = re.compile(r"\d{4}-\d{2}-\d{2}\Z", re.ASCII)
_TIME_AFTER_SPACE = re.compile(r" \d{2}:", re.ASCII)


class TomlShapeError(ValueError):
    """A key beyond the bounds: ``line`` (1-based) and ``reason``."""

    def __init__(self, line: int, reason: str) -> None:
        super().__init__(f"line {line}: {reason}")
        self.line = line
        self.reason = reason


class _NotTomlError(Exception):
    """The text stops being TOML here: tomllib reports it, the pre-scan stops."""


@dataclass
class _Scanner:
    text: str
    keys: int = 0

    # ------------------------------------------------------------ lexical pieces

    def _char(self, i: int) -> str:
        return self.text[i] if i < len(self.text) else ""

    def _skip_blank(self, i: int, newlines: bool) -> int:
        """Past spaces and tabs; with ``newlines`` also past line ends and comments (inside an
        array, where values may be spread over lines)."""
        text, n = self.text, len(self.text)
        while i < n:
            c = text[i]
            if c in " \t" or (newlines and c in "\r\n"):
                i += 1
            elif newlines and c == "#":
                end = text.find("\n", i)
                i = n if end < 0 else end
            else:
                break
        return i

    def _string(self, i: int) -> int:
        """The index after the string that starts at ``i`` (any of TOML's four kinds)."""
        text, n = self.text, len(self.text)
        quote = text[i]
        basic = quote == '"'
        multi = text.startswith(quote * 3, i)
        j = i + 3 if multi else i + 1
        while j < n:
            c = text[j]
            if basic and c == "\\":
                j += 2
            elif multi and text.startswith(quote * 3, j):
                # up to two more quotes before the closing three are content
                end = j + 3
                while end < n and text[end] == quote and end - j < 5:
                    end += 1
                return end
            elif not multi and c == quote:
                return j + 1
            elif not multi and c == "\n":
                raise _NotTomlError
            else:
                j += 1
        raise _NotTomlError

    def _key(self, i: int) -> int:
        """Read the (possibly dotted) key at ``i``; count and bound it; return the index after."""
        text = self.text
        start, parts = i, 0
        while True:
            i = self._skip_blank(i, newlines=False)
            c = self._char(i)
            if c in ('"', "'"):
                i = self._string(i)
            elif c in _BARE_KEY:
                while i < len(text) and text[i] in _BARE_KEY:
                    i += 1
            else:
                raise _NotTomlError
            parts += 1
            if parts > MAX_KEY_PARTS:
                raise TomlShapeError(
                    self.line(start), f"a key of more than {MAX_KEY_PARTS} dotted parts"
                )
            if i - start > MAX_KEY_CHARS:
                raise TomlShapeError(
                    self.line(start), f"a key longer than {MAX_KEY_CHARS} characters"
                )
            i = self._skip_blank(i, newlines=False)
            if self._char(i) != ".":
                break
            i += 1
        self.keys += 1
        if self.keys > MAX_KEYS:
            raise TomlShapeError(self.line(start), f"more than {MAX_KEYS} keys in the file")
        return i

    def _scalar(self, i: int) -> int:
        text, n = self.text, len(self.text)
        while i < n and text[i] not in _SCALAR_END:
            i += 1
        return i

    def _expect(self, i: int, c: str) -> int:
        if self._char(i) != c:
            raise _NotTomlError
        return i + 1

    # ------------------------------------------------------------ structure

    def _value(self, i: int) -> int:
        """Past one value (with everything nested in it), without recursion."""
        stack: list[str] = []
        while True:
            # one value
            i = self._skip_blank(i, newlines=bool(stack) and stack[-1] == "[")
            c = self._char(i)
            if c in ('"', "'"):
                i = self._string(i)
            elif c == "[":
                stack.append("[")
                i += 1
                continue
            elif c == "{":
                stack.append("{")
                i = self._skip_blank(i + 1, newlines=False)
                if self._char(i) == "}":
                    stack.pop()
                    i += 1
                else:
                    i = self._expect(self._key(i), "=")
                    continue
            elif c == "]" and stack and stack[-1] == "[":  # [] or a trailing comma
                stack.pop()
                i += 1
            else:
                start = i
                i = self._scalar(i)
                # a date-time may have a space for its T: 1979-05-27 07:32:00Z
                if _DATE.match(self.text, start, i) and _TIME_AFTER_SPACE.match(self.text, i):
                    i = self._scalar(i + 1)
                if i == start:
                    raise _NotTomlError
            # after a value: a separator, or the end of the arrays and tables it closes
            while True:
                if not stack:
                    return i
                i = self._skip_blank(i, newlines=stack[-1] == "[")
                c = self._char(i)
                if c == ",":
                    i += 1
                    if stack[-1] == "{":
                        i = self._expect(self._key(i), "=")
                    break
                if (c == "]" and stack[-1] == "[") or (c == "}" and stack[-1] == "{"):
                    stack.pop()
                    i += 1
                    continue
                raise _NotTomlError

    def scan(self) -> bool:
        """Check every key; ``True`` when the scan reached the end of the text."""
        text, n, i = self.text, len(self.text), 0
        try:
            while i < n:
                i = self._skip_blank(i, newlines=True)
                if i >= n:
                    break
                if text[i] == "[":
                    i += 2 if text.startswith("[[", i) else 1
                    i = self._skip_blank(self._key(i), newlines=False)
                    i = self._expect(i, "]")
                    if self._char(i) == "]":
                        i += 1
                else:
                    i = self._expect(self._key(i), "=")
                    i = self._value(i)
        except _NotTomlError:
            return False
        return True

    def line(self, i: int) -> int:
        return self.text.count("\n", 0, i) + 1


def check_toml_shape(text: str) -> bool:
    """Raise :class:`TomlShapeError` (naming the line) for a key beyond the bounds; return
    whether the whole text was scanned (``False``: it stops being TOML somewhere, and
    ``tomllib`` will say where)."""
    return _Scanner(text).scan()
