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
from dataclasses import dataclass
from typing import Any

SCHEDULER_SCHEMES = ("tcp", "tls")
"""URL schemes a scheduler address may have (``tls://`` for every non-local scheduler,
docs/README.md#architecture)."""
# ASCII digits only: Python's \d also matches other scripts' digits, which SLURM does not read.
_WALLTIME_RE = re.compile(r"(\d+-)?\d{1,3}:\d{2}:\d{2}\Z", re.ASCII)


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


#: The longest wait for a scheduler or a first worker job accepted (a day): a bound, because
#: Dask's timeouts are text ("inf s" is no duration Dask reads) and a wait must end.
MAX_WAIT_S = 86400.0


def seconds(value: Any) -> float:
    """A number of seconds in (0, :data:`MAX_WAIT_S`]."""
    if (
        isinstance(value, bool)
        or not isinstance(value, int | float)
        or not 0 < value <= MAX_WAIT_S  # NaN fails this too
    ):
        raise SettingValueError(
            f"must be a number of seconds > 0 and <= {MAX_WAIT_S:g}, got {value!r}"
        )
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


# ---------------------------------------------------------------- values that reach a job script
#
# The SLURM settings are written into batch scripts: the #SBATCH lines of each worker job
# (rendered by dask-jobqueue, which neither quotes nor checks them), the worker's command line
# (a shell line, unquoted) and the #SBATCH lines of `cascade sbatch`. A newline there starts a
# line the user never asked for; `;`, `$()`, backticks or quotes in the command line run a
# command. So each such value is checked against an allow-list of the characters its scheduler
# accepts (docs/security.md#job-scripts), not against a list of dangerous ones.

#: The longest partition list, account name or path accepted (SLURM's own names are far shorter;
#: the bound keeps a pasted blob out of a job script and out of the error message).
SCRIPT_VALUE_MAX_LENGTH = 1024
#: Linux's IFNAMSIZ (16) less the terminating NUL.
INTERFACE_MAX_LENGTH = 15

_SLURM_NAME = "A-Za-z0-9_.-"
_INTERFACE_NAME = "A-Za-z0-9_.:-"
# A path in a #SBATCH line and, unquoted, in the worker's shell command: no whitespace, quotes,
# `$`, backticks, `;|&<>()*?[]{}~#!\\` or `%` (SLURM expands %j and the like in -o/-e paths).
_PATH_CHARACTERS = "A-Za-z0-9_.,:@+=/-"

PARTITION_RULE = "SLURM partition names: letters, digits, _ . - (several: comma-separated)"
ACCOUNT_RULE = "a SLURM account name: letters, digits, _ . -"
INTERFACE_RULE = (
    f"a network interface name: letters, digits, _ . : - (at most {INTERFACE_MAX_LENGTH})"
)
PATH_RULE = "a path written into the job script: letters, digits and _ . , : @ + = / -"


@dataclass(frozen=True)
class _Allowed:
    """An allow-list: the characters of one name, and whether a comma separates several."""

    characters: str
    rule: str
    max_length: int = SCRIPT_VALUE_MAX_LENGTH
    comma_list: bool = False

    def whole(self) -> re.Pattern[str]:
        name = f"[{self.characters}]+"
        return re.compile(f"{name}(,{name})*\\Z" if self.comma_list else f"{name}\\Z", re.ASCII)

    def refused(self, value: str) -> str:
        """What a message says of the first thing in ``value`` outside the allow-list."""
        one = re.compile(f"[{self.characters}]", re.ASCII)
        for ch in value:
            if not one.fullmatch(ch) and not (self.comma_list and ch == ","):
                return _character(ch)
        return "an empty name between commas" if self.comma_list else "nothing allowed"


def _character(ch: str) -> str:
    if ch == "\n":
        return "a newline"
    if ch == "\r":
        return "a carriage return"
    if ch == " ":
        return "a space"
    if not ch.isprintable() or ch.isspace():
        return f"a control or space character (U+{ord(ch):04X})"
    return repr(ch)


def _shown(value: str) -> str:
    """``repr`` of ``value``, cut to 160 characters (a 5000-character value is not echoed)."""
    shown = repr(value)
    return shown if len(shown) <= 160 else shown[:157] + "..."


def _script_value(value: Any, allowed: _Allowed) -> str:
    if not isinstance(value, str):
        raise SettingValueError(
            f"must be {allowed.rule}, got {type(value).__name__} {_shown(str(value))}"
        )
    if not value:
        raise SettingValueError(f"must not be empty; must be {allowed.rule}")
    if len(value) > allowed.max_length:
        raise SettingValueError(
            f"must be at most {allowed.max_length} characters, got {len(value)} ({allowed.rule})"
        )
    if not allowed.whole().match(value):
        raise SettingValueError(
            f"{_shown(value)} contains {allowed.refused(value)}; must be {allowed.rule}"
        )
    return value


_PARTITIONS = _Allowed(_SLURM_NAME, PARTITION_RULE, comma_list=True)
_ACCOUNT = _Allowed(_SLURM_NAME, ACCOUNT_RULE)
_INTERFACE = _Allowed(_INTERFACE_NAME, INTERFACE_RULE, INTERFACE_MAX_LENGTH)
_PATH = _Allowed(_PATH_CHARACTERS, PATH_RULE)


def partitions(value: Any) -> str:
    """One SLURM partition or a comma-separated list (``sbatch --partition``)."""
    return _script_value(value, _PARTITIONS)


def account(value: Any) -> str:
    """A SLURM account (``sbatch --account``)."""
    return _script_value(value, _ACCOUNT)


def interface(value: Any) -> str:
    """A network interface name (the worker's ``--interface``, the scheduler's)."""
    return _script_value(value, _INTERFACE)


def script_path(value: Any) -> str:
    """A path that a job script names (``~`` expanded first, as :func:`file_path` does)."""
    if isinstance(value, str | os.PathLike):
        value = os.path.expanduser(os.fspath(value))
    return _script_value(value, _PATH)


def one_line(value: Any) -> str:
    """A value of Dask's own script configuration (a directive, a prologue line): free text by
    design, but exactly one line, so that it is the one line it says it is."""
    if not isinstance(value, str):
        raise SettingValueError(f"must be a string, got {type(value).__name__}")
    for ch in value:
        if not ch.isprintable() and ch != "\t":
            what = "a newline" if ch == "\n" else f"a control character (U+{ord(ch):04X})"
            raise SettingValueError(f"{_shown(value)} contains {what}; must be one line")
    return value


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
    if not value <= MAX_WAIT_S:  # inf and nan too
        raise argparse.ArgumentTypeError(f"must be at most {MAX_WAIT_S:g} seconds, got {text}")
    return value
