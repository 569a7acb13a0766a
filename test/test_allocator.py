"""``allocator.keep_freed_memory``: glibc's thresholds set, or left alone with a reason."""

from __future__ import annotations

import ctypes
import os
import platform
import subprocess
import sys
import textwrap
from pathlib import Path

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


@pytest.mark.parametrize("name, value", [
    *((name, "131072") for name in allocator.USER_SETTINGS),
    ("GLIBC_TUNABLES", "glibc.pthread.rseq=0:glibc.malloc.trim_threshold=1"),
])
def test_a_user_setting_of_the_allocator_is_left_alone(monkeypatch: pytest.MonkeyPatch,
                                                       name: str, value: str) -> None:
    libc = _Libc(1)
    monkeypatch.setattr(ctypes, "CDLL", lambda _name: libc)
    assert keep_freed_memory({name: value, "PATH": "/bin"}) == f"left to the user ({name})"
    assert libc.calls == []


def test_tunables_of_other_parts_of_glibc_are_not_the_users_allocator_setting(
        monkeypatch: pytest.MonkeyPatch) -> None:
    libc = _Libc(1)
    monkeypatch.setattr(ctypes, "CDLL", lambda _name: libc)
    monkeypatch.setattr(sys, "platform", "linux")
    assert keep_freed_memory({"GLIBC_TUNABLES": "glibc.pthread.rseq=0"}) == "set"
    assert len(libc.calls) == 2


def test_the_mallopt_parameters_are_glibcs() -> None:
    """malloc.h: M_TRIM_THRESHOLD -1, M_TOP_PAD -2, M_MMAP_THRESHOLD -3."""
    assert (allocator.M_TRIM_THRESHOLD, allocator.M_MMAP_THRESHOLD) == (-1, -3)


def test_other_systems_are_left_alone(monkeypatch: pytest.MonkeyPatch) -> None:
    """On Windows ``ctypes.CDLL(None)`` itself fails (TypeError): no C library is opened."""
    def no_cdll(_name: object) -> object:
        raise TypeError("not on this system")

    monkeypatch.setattr(ctypes, "CDLL", no_cdll)
    for platform_name in ("win32", "darwin"):
        monkeypatch.setattr(sys, "platform", platform_name)
        assert keep_freed_memory({}) == f"not set on {platform_name} (glibc's mallopt only)"


def test_both_thresholds_are_set_and_a_refusal_is_reported(monkeypatch: pytest.MonkeyPatch
                                                           ) -> None:
    monkeypatch.setattr(sys, "platform", "linux")
    libc = _Libc(1)
    monkeypatch.setattr(ctypes, "CDLL", lambda _name: libc)
    assert keep_freed_memory({}) == "set"
    assert libc.calls == [(allocator.M_MMAP_THRESHOLD, allocator.MMAP_THRESHOLD_BYTES),
                          (allocator.M_TRIM_THRESHOLD, allocator.TRIM_THRESHOLD_BYTES)]
    monkeypatch.setattr(ctypes, "CDLL", lambda _name: _Libc(0))
    assert keep_freed_memory({}) == "mallopt refused the thresholds"


def test_a_c_library_without_mallopt_is_left_alone(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(sys, "platform", "linux")
    monkeypatch.setattr(ctypes, "CDLL", lambda _name: object())  # musl, macOS: no mallopt
    assert keep_freed_memory({}) == "no mallopt in this C library"


@pytest.mark.skipif(not GLIBC, reason="glibc's mallopt and mallinfo2 only")
def test_with_glibc_freed_frame_sized_blocks_stay_in_the_process() -> None:
    """In a fresh process: an 8 MB array is an mmap of its own by default (glibc's threshold
    starts at 128 kB), and comes from the heap once ``keep_freed_memory`` has run; and 2 MB of
    blocks freed at the top of the heap are given back to the kernel by default (the heap
    shrinks), and kept once it has run."""
    script = textwrap.dedent("""
        import ctypes
        import numpy as np
        from lettuce_harvester.allocator import keep_freed_memory

        class MallInfo2(ctypes.Structure):
            _fields_ = [(n, ctypes.c_size_t) for n in ("arena", "ordblks", "smblks", "hblks",
                        "hblkhd", "usmblks", "fsmblks", "uordblks", "fordblks", "keepcost")]

        libc = ctypes.CDLL(None)
        libc.mallinfo2.restype = MallInfo2

        def mapped_while_alive() -> bool:
            a = np.ones(8 << 20, np.uint8)
            n = libc.mallinfo2().hblkhd
            del a
            return n >= 8 << 20

        def heap_kept_after_free() -> bool:
            blocks = [np.ones(100 << 10, np.uint8) for _ in range(20)]  # below 128 kB: heap
            grown = libc.mallinfo2().arena
            del blocks
            return libc.mallinfo2().arena >= grown

        # the heap first: freeing the mmapped 8 MB block raises glibc's own thresholds
        kept = heap_kept_after_free()
        before = mapped_while_alive(), kept
        status = keep_freed_memory({})
        kept = heap_kept_after_free()
        after = mapped_while_alive(), kept
        print(status, *before, *after)
        """)
    root = str(Path(__file__).resolve().parents[1])
    env = {k: v for k, v in os.environ.items() if k not in allocator.USER_SETTINGS
           and k != "GLIBC_TUNABLES"}
    env["PYTHONPATH"] = os.pathsep.join(filter(None, (root, env.get("PYTHONPATH"))))
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         check=True, env=env)
    assert out.stdout.split() == ["set", "True", "False", "False", "True"], (
        out.stdout + out.stderr)
