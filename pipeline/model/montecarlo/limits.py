"""What the Monte-Carlo kernel supports (numba-free: the spec checks these before a run)."""

from __future__ import annotations

MAX_LIVE_LEVEL = 24  # at most 2^24 live values per cascade (2 x 128 MB of float64)
MAX_LEVELS = 63  # deepest level the kernel supports (64-bit per-level bookkeeping)
