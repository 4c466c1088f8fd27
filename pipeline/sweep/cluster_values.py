"""The validators and flag parsers of the cluster settings (:mod:`pipeline.sweep.cluster_settings`
names which setting uses which).

A validator takes a value from any source (a flag's parsed value, a TOML value, a Dask
configuration value) and returns it normalised, or raises :class:`SettingValueError` with the
reason; the resolution prefixes the value's source. A flag parser turns a flag's text into a
value first, and argparse reports its refusal as a usage error.
"""

from __future__ import annotations

import argparse
import os
import re
from typing import Any

SCHEDULER_SCHEMES = ("tcp", "tls")
"""URL schemes a scheduler address may have (``tls://`` for every non-local scheduler,
docs/README.md#architecture)."""
_WALLTIME_RE = re.compile(r"(\d+-)?\d{1,3}:\d{2}:\d{2}\Z")


class SettingValueError(ValueError):
    """A validator's refusal: ``reason`` is the sentence after the value's source."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


# ---------------------------------------------------------------- validators


def positive_integer(value: Any) -> int:
    """An integer >= 1 (a string of digits, as Dask's environment variables give, is read)."""
    if isinstance(value, str) and value.strip().isdigit():
        value = int(value)
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise SettingValueError(f"must be an integer >= 1, got {value!r}")
    return value


def scheduler_address(value: Any) -> str:
    """A ``scheme://host:port`` URL of a scheme in :data:`SCHEDULER_SCHEMES`."""
    address = str(value)
    scheme, sep, rest = address.partition("://")
    if not sep or not rest:
        raise SettingValueError(
            f"{address!r} is not a scheduler address; expected e.g. tcp://HOST:8786"
        )
    if scheme not in SCHEDULER_SCHEMES:
        raise SettingValueError(
            f"unsupported scheme {scheme + '://'!r} in {address!r}; use "
            + " or ".join(f"{s}://" for s in SCHEDULER_SCHEMES)
        )
    return address


def memory_limit(value: Any) -> str:
    """A per-worker memory limit parsed by Dask's own parser (what is accepted here is what
    Dask accepts), or ``auto`` (Dask's default: the machine's memory shared by the workers)."""
    from dask.utils import parse_bytes

    text = str(value)
    if text.strip().lower() == "auto":
        return text
    try:
        n = parse_bytes(text)
    except (ValueError, TypeError):
        raise SettingValueError(
            f"cannot read {text!r} as a memory size (e.g. 4GB, 3.5GiB, auto)"
        ) from None
    if n <= 0:
        raise SettingValueError(f"must be a positive size, got {text!r}")
    return text


def memory_size(value: Any) -> str:
    """A positive memory size such as ``4GB`` (a SLURM job's memory)."""
    from dask.utils import parse_bytes

    try:
        if parse_bytes(value) <= 0:
            raise ValueError
    except (TypeError, ValueError):
        raise SettingValueError(f"not a memory size such as 4GB, got {value!r}") from None
    return str(value)


def seconds(value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not value > 0:
        raise SettingValueError(f"must be a number of seconds > 0, got {value!r}")
    return float(value)


def walltime(value: Any) -> str:
    if not isinstance(value, str) or not _WALLTIME_RE.match(value):
        raise SettingValueError(f"must look like HH:MM:SS or D-HH:MM:SS, got {value!r}")
    return value


#: The adaptive range's rule, written once: MIN >= ADAPT_LOWEST_MIN, MAX >= adapt_lowest_max(MIN)
#: (the spec's ``[cluster] adapt`` checks each element against these; :func:`adapt_bounds`, the
#: setting's validator, the pair).
ADAPT_LOWEST_MIN = 0


def adapt_lowest_max(lo: int) -> int:
    """The smallest MAX the range allows with this MIN: at least MIN, and at least one job."""
    return max(lo, 1)


def adapt_bounds(value: Any) -> tuple[int, int]:
    """``"MIN,MAX"`` (flag) or ``[MIN, MAX]`` (TOML) -> ``(MIN, MAX)``, 0 <= MIN <= MAX >= 1."""
    parts = value.split(",") if isinstance(value, str) else value
    try:
        lo, hi = (int(str(p).strip()) for p in parts)
    except (TypeError, ValueError):
        raise SettingValueError(f"must be MIN,MAX (two integers), got {value!r}") from None
    if lo < ADAPT_LOWEST_MIN or hi < adapt_lowest_max(lo):
        raise SettingValueError(f"need 0 <= MIN <= MAX and MAX >= 1, got {lo},{hi}")
    return lo, hi


def file_path(value: Any) -> str:
    return os.path.expanduser(str(value))


def text(value: Any) -> str:
    return str(value)


# ---------------------------------------------------------------- flag parsers


def positive_int_argument(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def positive_seconds_argument(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number of seconds: {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be > 0 seconds, got {text}")
    return value
