"""The generic checks of a spec's values: each returns the value typed or raises one
:class:`~pipeline.sweep.spec.SpecError` naming the file, the dotted key and the reason.
:mod:`pipeline.sweep.spec.validation` walks the tables with them."""

from __future__ import annotations

import difflib
import math
from collections.abc import Callable
from typing import Any, NoReturn

from pipeline.sweep.spec.canonical import toml_key
from pipeline.sweep.spec.types import NAME_MAX_LENGTH, NAME_RE, SpecError


def type_name(value: object) -> str:
    """Type name for messages: Python's (``str``, ``int``...) but ``table``/``list`` for TOML."""
    if isinstance(value, dict):
        return "table"
    if isinstance(value, list | tuple):
        return "list"
    return type(value).__name__


def describe(value: object) -> str:
    """Type and (short) value for messages, e.g. ``float 30.0``, ``bool true``, ``table``."""
    if isinstance(value, bool):
        return f"bool {'true' if value else 'false'}"
    if isinstance(value, int | float):
        return f"{type(value).__name__} {value!r}"
    if isinstance(value, str):
        shown = value if len(value) <= 40 else value[:37] + "..."
        return f"str {shown!r}"
    return type_name(value)


def format_list(values: tuple[float, ...] | list[float]) -> str:
    return "[" + ", ".join(repr(v) for v in values) + "]"


def join_key(parent: str, name: str) -> str:
    seg = toml_key(name)
    return f"{parent}.{seg}" if parent else seg


class Checks:
    """The generic checks; every one raises a SpecError bound to ``path``."""

    def __init__(self, path: str) -> None:
        self.path = path

    def fail(self, key: str, reason: str) -> NoReturn:
        raise SpecError(self.path, key, reason)

    def table(self, value: object, key: str, allowed: tuple[str, ...]) -> dict[str, Any]:
        if not isinstance(value, dict):
            self.fail(key, f"must be a table, got {describe(value)}")
        for name in value:
            if name not in allowed:
                reason = f"unknown key {name!r} (allowed: {', '.join(allowed)})"
                close = difflib.get_close_matches(name, allowed, n=1)
                if close:
                    reason += f"; did you mean {close[0]!r}?"
                self.fail(join_key(key, name), reason)
        return value

    def required(self, table: dict[str, Any], parent: str, name: str, why: str = "") -> Any:
        if name not in table:
            self.fail(join_key(parent, name), "required key missing" + why)
        return table[name]

    def number(self, value: object, key: str) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            self.fail(key, f"must be a number, got {describe(value)}")
        try:
            x = float(value)
        except OverflowError:
            self.fail(key, f"must be finite, got an integer of {len(str(value))} digits")
        if not math.isfinite(x):
            self.fail(key, f"must be finite, got {x!r}")
        return x + 0.0  # -0.0 -> 0.0 so equal values render (and hash) identically

    def integer(self, value: object, key: str, lo: int, hi: int | None = None) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            self.fail(key, f"must be an integer, got {describe(value)}")
        if hi is None and value < lo:
            self.fail(key, f"must be >= {lo}, got {value}")
        if hi is not None and not lo <= value <= hi:
            self.fail(key, f"must be between {lo} and {hi}, got {value}")
        return int(value)

    def string(self, value: object, key: str) -> str:
        if not isinstance(value, str):
            self.fail(key, f"must be a string, got {describe(value)}")
        return value

    def choice(self, value: object, key: str, options: tuple[str, ...]) -> str:
        s = self.string(value, key)
        if s not in options:
            self.fail(key, f"must be one of {', '.join(map(repr, options))}, got {s!r}")
        return s

    def name(self, value: object, key: str) -> str:
        s = self.string(value, key)
        if not NAME_RE.match(s):
            self.fail(key, f"must match [A-Za-z0-9][A-Za-z0-9_.-]*, got {s!r}")
        if len(s) > NAME_MAX_LENGTH:
            self.fail(key, f"must be at most {NAME_MAX_LENGTH} characters, got {len(s)}")
        return s

    def nonempty_list(self, value: object, key: str, what: str) -> list[Any]:
        if not isinstance(value, list):
            self.fail(key, f"must be a list of {what}, got {describe(value)}")
        if not value:
            self.fail(key, f"must be a non-empty list of {what}, got an empty list")
        return value

    def number_list(
        self,
        value: object,
        key: str,
        check: Callable[[float, str], None] | None = None,
    ) -> tuple[float, ...]:
        """A non-empty list of finite numbers without duplicates (duplicates would make two
        identical coordinates along a results dimension)."""
        out: list[float] = []
        first_index: dict[float, int] = {}  # linear time: 1e5 values validate in well under 1 s
        for i, item in enumerate(self.nonempty_list(value, key, "numbers")):
            k = f"{key}[{i}]"
            x = self.number(item, k)
            if check is not None:
                check(x, k)
            if x in first_index:
                self.fail(k, f"duplicate value {x!r} (already at {key}[{first_index[x]}])")
            first_index[x] = i
            out.append(x)
        return tuple(out)

    def positive(self, x: float, key: str) -> None:
        if not x > 0:
            self.fail(key, f"must be > 0, got {x!r}")
