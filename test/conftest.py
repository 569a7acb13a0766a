"""Shared fixtures: the repository root on sys.path so tests run from a source checkout."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


@pytest.fixture(autouse=True)
def _allocator_left_alone(monkeypatch: pytest.MonkeyPatch) -> None:
    """In-process CLI runs do not change glibc's allocator for the rest of the test session
    (``allocator.keep_freed_memory`` is tested on its own, in subprocesses)."""
    monkeypatch.setattr("lettuce_harvester.tools.cli.keep_freed_memory", lambda: "set (tests)")


@pytest.fixture(scope="class")
def ctx() -> Any:
    """An initialised rclpy context of its own for the rclpy tests (shut down after them)."""
    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context)
    yield context
    rclpy.try_shutdown(context=context)
