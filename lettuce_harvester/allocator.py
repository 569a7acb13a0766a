"""Keep freed memory in the process for reuse (glibc's ``mallopt``), set once at start-up.

Each camera frame makes a few dozen temporary arrays of 75-300 kB (one 320 x 240 plane in
float32 is 300 kB) and frees them again. glibc serves blocks above its mmap threshold with a
fresh ``mmap`` and gives them back with ``munmap`` on free, and gives the freed top of its heap
back to the kernel once it exceeds its trim threshold. Either way the next frame's arrays land
on pages the kernel must map and zero again: one page fault per 4 kB. glibc raises the mmap
threshold by itself after the first such block is freed, so how much of this a process pays
depends on what it did before. On the shared machines this package is developed on a fault is
slow: in fresh processes that give the detector a new copy of each frame, as the camera node
does, ``LettuceDetector.detect`` took 0.65-0.85x the time per frame with the settings below
(median 0.77x over four pairs, ``benchmarks/bench_alloc.py``), and the gain lasted over
hundreds of frames.

``keep_freed_memory`` sets both thresholds high, so blocks of up to ``MMAP_THRESHOLD_BYTES`` come
from the heap and up to ``TRIM_THRESHOLD_BYTES`` of freed heap stay mapped. The process then
keeps the peak of its per-frame temporaries (a few MB) mapped instead of returning it between
frames (over 1500 frames the resident memory of a detecting process stayed within 4 MB). A
threshold set by the user (the ``MALLOC_*_`` environment variables or a ``glibc.malloc``
tunable) is left alone, and so is a system without glibc's ``mallopt`` (Windows, macOS,
musl).
"""

from __future__ import annotations

import ctypes
import os
import sys
from collections.abc import Mapping

M_TRIM_THRESHOLD = -1
M_MMAP_THRESHOLD = -3
"""glibc's ``mallopt`` parameter numbers (malloc.h: M_TRIM_THRESHOLD -1, M_TOP_PAD -2,
M_MMAP_THRESHOLD -3, M_MMAP_MAX -4)."""

MMAP_THRESHOLD_BYTES = 16 << 20
"""Blocks up to this size (bytes) come from the heap: a 1920 x 1080 BGR frame is 6 MB (glibc
refuses more than 32 MiB on 64-bit systems)."""
TRIM_THRESHOLD_BYTES = 64 << 20
"""Freed memory at the top of the heap is given back to the kernel only beyond this (bytes)."""

USER_SETTINGS = ("MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_", "MALLOC_TOP_PAD_")
"""Environment variables through which a user tunes glibc's allocator (and ``GLIBC_TUNABLES``
when it names a ``glibc.malloc.`` tunable): then ours stay off."""


def user_settings(environ: Mapping[str, str]) -> list[str]:
    """The names of the allocator settings the user made in ``environ``."""
    tuned = [k for k in USER_SETTINGS if k in environ]
    if "glibc.malloc." in environ.get("GLIBC_TUNABLES", ""):
        tuned.append("GLIBC_TUNABLES")
    return tuned


def keep_freed_memory(environ: Mapping[str, str] | None = None) -> str:
    """Set glibc's mmap and trim thresholds (see the module's docstring) unless the user has
    tuned the allocator or the C library has no ``mallopt``. Returns what was done, one line
    for a log: "set", or why not. (With another allocator preloaded, such as jemalloc or
    tcmalloc, glibc's ``mallopt`` still answers "set" but serves no allocation.)"""
    tuned = user_settings(os.environ if environ is None else environ)
    if tuned:
        return f"left to the user ({', '.join(tuned)})"
    if not sys.platform.startswith("linux"):
        return f"not set on {sys.platform} (glibc's mallopt only)"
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
