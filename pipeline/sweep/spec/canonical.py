"""The spec's canonical form: a tiny TOML serializer (no dependency; only what the spec needs).

:meth:`pipeline.sweep.spec.SweepSpec.canonical_toml` renders with it, and its sha256 is the
run's identity, so the rendering of a value must never change: floats via ``repr`` (they round
trip exactly), fixed key quoting, inline tables in insertion order.
"""

from __future__ import annotations

import math
import re

_BARE_KEY_RE = re.compile(r"[A-Za-z0-9_-]+\Z")


def toml_string(s: str) -> str:
    """TOML basic string; escapes quote, backslash and the control characters TOML forbids."""
    out = ['"']
    for ch in s:
        if ch == '"':
            out.append('\\"')
        elif ch == "\\":
            out.append("\\\\")
        elif ch == "\n":
            out.append("\\n")
        elif ch == "\t":
            out.append("\\t")
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04X}")
        else:
            out.append(ch)
    out.append('"')
    return "".join(out)


def toml_key(name: str) -> str:
    """A TOML key: bare when it may be, else a quoted string."""
    return name if _BARE_KEY_RE.match(name) else toml_string(name)


def toml_value(value: object) -> str:
    """Render a str, bool, int, finite float, list/tuple or dict (as an inline table)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"canonical TOML holds only finite floats, got {value!r}")
        return repr(value)  # shortest string that round-trips; always valid TOML (1.0, 1e-05)
    if isinstance(value, str):
        return toml_string(value)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        if not value:
            return "{}"
        items = ", ".join(f"{toml_key(k)} = {toml_value(v)}" for k, v in value.items())
        return "{ " + items + " }"
    raise TypeError(f"cannot render {type(value).__name__} as TOML")
