"""The real Chromium the browser tests drive (Debian's package; .ci/run installs it)."""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Iterator
from typing import Any

import pytest

#: Chromium's flags for a test run: no sandbox (root in a container), no GPU, and nothing that
#: reaches the network or writes outside the test's own profile directory.
CHROMIUM_ARGS = (
    "--no-sandbox",
    "--disable-gpu",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
)


def chromium_binary() -> str:
    """The chromium executable; in CI a missing one fails the test, elsewhere it skips."""
    found = shutil.which("chromium") or shutil.which("chromium-browser")
    if found:
        return found
    if os.environ.get("CI", "").lower() in ("1", "true", "yes"):
        pytest.fail("chromium is not installed; .ci/run installs Debian's chromium package")
    pytest.skip("chromium is not installed (apt-get install chromium)")


@contextlib.contextmanager
def playwright_context(binary: str, viewport: dict[str, int]) -> Iterator[Any]:
    """A Playwright browser context of ``binary`` (the system's Chromium, headless, a fresh
    profile directory); closed, and the profile removed, when the block ends."""
    from playwright.sync_api import sync_playwright

    profile = tempfile.mkdtemp(prefix="cascade-test-chromium-")
    try:
        with sync_playwright() as pw:
            context = pw.chromium.launch_persistent_context(
                profile, executable_path=binary, headless=True, args=CHROMIUM_ARGS,
                viewport=viewport,
            )  # fmt: skip
            try:
                yield context
            finally:
                context.close()
    finally:
        shutil.rmtree(profile, ignore_errors=True)
