"""pipeline.sweep.worker_memory.retain_freed_memory: on glibc the allocator takes both settings
(once per process); elsewhere nothing is attempted."""

from __future__ import annotations

import platform
import subprocess
import sys

import pytest

from pipeline.sweep import worker_memory


@pytest.mark.skipif(
    not sys.platform.startswith("linux") or platform.libc_ver()[0] != "glibc",
    reason="glibc's mallopt is what is tested",
)
def test_glibc_takes_the_settings_once_per_process() -> None:
    # in a process of its own: the settings stay for the life of the process that takes them
    code = (
        "from pipeline.sweep.worker_memory import retain_freed_memory as r\n"
        "print(r(), r(), r.cache_info().misses)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["True", "True", "1"]


def test_other_platforms_are_left_alone(monkeypatch: pytest.MonkeyPatch) -> None:
    def no_libc(*args: object) -> object:
        raise AssertionError("no C library may be loaded off Linux")

    worker_memory.retain_freed_memory.cache_clear()
    monkeypatch.setattr(worker_memory.sys, "platform", "darwin")
    monkeypatch.setattr(worker_memory.ctypes, "CDLL", no_libc)
    try:
        assert worker_memory.retain_freed_memory() is False
    finally:
        worker_memory.retain_freed_memory.cache_clear()


def test_a_libc_without_mallopt_is_not_an_error(monkeypatch: pytest.MonkeyPatch) -> None:
    class NoMallopt:
        def __init__(self, name: str) -> None:
            self.name = name

    worker_memory.retain_freed_memory.cache_clear()
    monkeypatch.setattr(worker_memory.sys, "platform", "linux")
    monkeypatch.setattr(worker_memory.ctypes, "CDLL", NoMallopt)
    try:
        assert worker_memory.retain_freed_memory() is False
    finally:
        worker_memory.retain_freed_memory.cache_clear()
