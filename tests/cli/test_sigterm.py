"""``cascade run``'s SIGTERM guard (pipeline.cli.sigterm) in this process: the fast tier's check of
what tests/e2e/test_reliability.py checks end to end with a real ``cascade run`` process."""

from __future__ import annotations

import os
import signal

import pytest

from pipeline.cli.sigterm import SigtermGuard, Terminated


def test_a_real_sigterm_raises_terminated_in_the_main_thread() -> None:
    guard = SigtermGuard()
    previous = signal.signal(signal.SIGTERM, guard)
    try:
        with pytest.raises(Terminated):
            os.kill(os.getpid(), signal.SIGTERM)
            for _ in range(1000):  # (Python runs the handler between bytecodes: here)
                pass
    finally:
        signal.signal(signal.SIGTERM, previous)
    assert guard.received


def test_a_lost_sigterm_is_raised_again_at_the_next_progress_event() -> None:
    """The handler's exception can be swallowed (a gc callback); the next event raises it."""
    seen: list[object] = []
    guard = SigtermGuard()
    progress = guard.guarding(seen.append)
    progress("before")
    guard.check()  # nothing received: no-op
    with pytest.raises(Terminated):
        guard(signal.SIGTERM, None)
    with pytest.raises(Terminated):
        progress("after")
    with pytest.raises(Terminated):
        guard.check()
    assert seen == ["before"]


def test_terminated_is_not_an_exception_that_except_exception_swallows() -> None:
    assert issubclass(Terminated, BaseException) and not issubclass(Terminated, Exception)
