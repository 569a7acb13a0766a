"""``allocator.keep_freed_memory``: glibc's thresholds set, or left alone with a reason."""

from __future__ import annotations

import ctypes
import os
import platform
import subprocess
import sys
import textwrap

import pytest

from lettuce_harvester import allocator
from lettuce_harvester.allocator import keep_freed_memory

GLIBC = platform.libc_ver()[0] == "glibc"


class _Libc:
    """A C library whose ``mallopt`` records its calls and answers ``result``."""

    def __init__(self, result: int) -> None:
        self.calls: list[tuple[int, int]] = []
        self.result = result
        outer = self

        class _Mallopt:
            argtypes: tuple = ()
            restype: object = None

            def __call__(self, param: int, value: int) -> int:
                outer.calls.append((param, value))
                return outer.result

        self.mallopt = _Mallopt()


@pytest.mark.parametrize("name", allocator.USER_SETTINGS)
def test_a_user_setting_of_the_allocator_is_left_alone(monkeypatch: pytest.MonkeyPatch,
                                                       name: str) -> None:
    libc = _Libc(1)
    monkeypatch.setattr(ctypes, "CDLL", lambda _name: libc)
    assert keep_freed_memory({name: "1", "PATH": "/bin"}) == f"left to the user ({name})"
    assert libc.calls == []


def test_both_thresholds_are_set_and_a_refusal_is_reported(monkeypatch: pytest.MonkeyPatch
                                                           ) -> None:
    libc = _Libc(1)
    monkeypatch.setattr(ctypes, "CDLL", lambda _name: libc)
    assert keep_freed_memory({}) == "set"
    assert libc.calls == [(allocator.M_MMAP_THRESHOLD, allocator.MMAP_THRESHOLD_BYTES),
                          (allocator.M_TRIM_THRESHOLD, allocator.TRIM_THRESHOLD_BYTES)]
    monkeypatch.setattr(ctypes, "CDLL", lambda _name: _Libc(0))
    assert keep_freed_memory({}) == "mallopt refused the thresholds"


def test_a_c_library_without_mallopt_is_left_alone(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(ctypes, "CDLL", lambda _name: object())  # musl, macOS: no mallopt
    assert keep_freed_memory({}) == "no mallopt in this C library"


@pytest.mark.skipif(not GLIBC, reason="glibc's mallopt and mallinfo2 only")
def test_with_glibc_a_freed_frame_sized_block_stays_in_the_heap() -> None:
    """In a fresh process: an 8 MB array is an mmap of its own by default (glibc's threshold
    starts at 128 kB), and comes from the heap once ``keep_freed_memory`` has run."""
    script = textwrap.dedent("""
        import ctypes, sys
        import numpy as np
        from lettuce_harvester.allocator import keep_freed_memory

        class MallInfo2(ctypes.Structure):
            _fields_ = [(n, ctypes.c_size_t) for n in ("arena", "ordblks", "smblks", "hblks",
                        "hblkhd", "usmblks", "fsmblks", "uordblks", "fordblks", "keepcost")]

        libc = ctypes.CDLL(None)
        libc.mallinfo2.restype = MallInfo2

        def mapped_while_alive() -> int:
            a = np.ones(8 << 20, np.uint8)
            n = libc.mallinfo2().hblkhd
            del a
            return n

        before = mapped_while_alive()
        status = keep_freed_memory({})
        after = mapped_while_alive()
        print(status, before >= 8 << 20, after < 8 << 20)
        """)
    env = {k: v for k, v in os.environ.items() if k not in allocator.USER_SETTINGS}
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         check=True, env=env)
    assert out.stdout.split() == ["set", "True", "True"], out.stdout + out.stderr
