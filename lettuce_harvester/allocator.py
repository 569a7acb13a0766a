"""Keep freed memory in the process for reuse (glibc's ``mallopt``), set once at start-up.

Each camera frame makes a few dozen temporary arrays of 75-300 kB (one 320 x 240 plane in
float32 is 300 kB) and frees them again. glibc serves blocks above its mmap threshold with a
fresh ``mmap`` and gives them back with ``munmap`` on free, and gives the freed top of its heap
back to the kernel once it exceeds its trim threshold. Either way the next frame's arrays land
on pages the kernel must map and zero again: one page fault per 4 kB. glibc raises the mmap
threshold by itself after the first such block is freed, so how much of this a process pays
depends on what it did before. On the shared machines this package is developed on a fault is
slow: in fresh processes that give the detector a new copy of each frame, as the camera node
does, ``LettuceDetector.detect`` took 0.72x the time per frame with the settings below
(``benchmarks/bench_alloc.py``).

``keep_freed_memory`` sets both thresholds high, so blocks of up to ``MMAP_THRESHOLD_BYTES`` come
from the heap and up to ``TRIM_THRESHOLD_BYTES`` of freed heap stay mapped. The process then
keeps the peak of its per-frame temporaries (a few MB) mapped instead of returning it between
frames. A threshold set by the user (the ``MALLOC_*_`` environment variables or
``GLIBC_TUNABLES``) is left alone, and so is a C library without ``mallopt`` (musl, macOS).
"""

from __future__ import annotations

import ctypes
import os

M_TRIM_THRESHOLD = -1
M_MMAP_THRESHOLD = -3
"""glibc's ``mallopt`` parameter numbers (malloc.h)."""

MMAP_THRESHOLD_BYTES = 16 << 20
"""Blocks up to this size (bytes) come from the heap: a 1920 x 1080 BGR frame is 6 MB."""
TRIM_THRESHOLD_BYTES = 64 << 20
"""Freed memory at the top of the heap is given back to the kernel only beyond this (bytes)."""

USER_SETTINGS = ("MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_", "MALLOC_TOP_PAD_",
                 "GLIBC_TUNABLES")
"""Environment variables through which a user tunes glibc's allocator: then ours stay off."""


def keep_freed_memory(environ: dict[str, str] | None = None) -> str:
    """Set glibc's mmap and trim thresholds (see the module's docstring) unless the user has
    tuned the allocator or the C library has no ``mallopt``. Returns what was done, one line
    for a log: "set", or why not."""
    env = os.environ if environ is None else environ
    tuned = [k for k in USER_SETTINGS if k in env]
    if tuned:
        return f"left to the user ({', '.join(tuned)})"
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return "no mallopt in this C library"
    mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    mallopt.restype = ctypes.c_int
    if not (mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES)
            and mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES)):
        return "mallopt refused the thresholds"
    return "set"
