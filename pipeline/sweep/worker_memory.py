"""Let a worker process reuse the memory it frees instead of handing it back to the kernel.

The exact solver and the cube writer allocate and free arrays of 10-50 MB at every level (the
working lattice, its convolution buffers, the grid plane, its float32 encoding). glibc serves
allocations that large with a fresh ``mmap`` and unmaps them on ``free``, so every new array
page-faults once per 4 KiB page while the kernel zeroes it: 160,000 faults and 2 s of system
time for one St_L of paper-inner solved alone. Dask's nanny also sets ``MALLOC_TRIM_THRESHOLD_``
to 64 KiB, so heap memory goes back to the kernel as soon as it is free.

:func:`retain_freed_memory` turns both off for the process (``mallopt``): allocations come
from the heap and freed blocks stay there for the next level's arrays. The resident size then
stays at the task's peak working set instead of falling between levels; nothing else changes
(no value computed depends on where memory comes from). ``benchmarks/sweep_e2e.py paper-inner``
measured the effect (docs/benchmarks.md#table). Only glibc has these knobs; elsewhere it does
nothing.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
import logging
import sys

log = logging.getLogger(__name__)

# glibc's malloc.h
_M_TRIM_THRESHOLD = -1
_M_MMAP_MAX = -4
#: free memory at the top of the heap is returned to the kernel only beyond this [bytes]
TRIM_THRESHOLD = 2**31 - 1  # mallopt takes an int


@functools.cache
def retain_freed_memory() -> bool:
    """Keep freed memory in this process for reuse (once per process; see the module
    docstring). Returns whether the allocator took the settings."""
    if not sys.platform.startswith("linux"):
        return False
    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    mallopt.restype = ctypes.c_int
    # (mallopt returns 1 on success; a non-glibc libc may not have these parameters)
    ok = mallopt(_M_MMAP_MAX, 0) == 1 and mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD) == 1
    log.debug("retain freed memory: %s", "on" if ok else "not supported by this libc")
    return ok
