"""Comparing results with the check values docs/model.md prints."""

from __future__ import annotations

import pytest


def tolerance(printed: str) -> float:
    """1e-4 relative, or half a unit in the last printed digit when docs/model.md gives fewer
    digits."""
    value = float(printed)
    mantissa = printed.lower().split("e")[0]
    exponent = int(printed.lower().split("e")[1]) if "e" in printed.lower() else 0
    decimals = len(mantissa.split(".")[1]) if "." in mantissa else 0
    return max(1e-4 * abs(value), 0.5 * 10.0 ** (exponent - decimals))


def assert_printed(actual: float, printed: str) -> None:
    """``actual`` equals the value docs/model.md prints as ``printed``, to its tolerance."""
    assert float(actual) == pytest.approx(float(printed), abs=tolerance(printed))
