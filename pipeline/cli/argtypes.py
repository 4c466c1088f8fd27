"""Argument types of the parser: each turns one option's text into its value or says why not
(argparse prints the reason as the one-line error)."""

from __future__ import annotations

import argparse
from collections.abc import Callable


def positive_int(option: str) -> Callable[[str], int]:
    """The ``type=`` of an option whose value is an integer >= 1."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
        if value < 1:
            raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
        return value

    return parse


def positive_seconds(text: str) -> float:
    """Seconds > 0, e.g. ``--connect-timeout``."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number of seconds: {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be > 0 seconds, got {text}")
    return value
