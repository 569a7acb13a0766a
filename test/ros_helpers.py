"""Helpers of the rclpy tests (``test_ros_nodes.py``, ``test_ros_tf_views.py``; the ``ctx``
fixture is in conftest.py). Import only after ``pytest.importorskip("rclpy")``."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any


def params(**values: Any) -> list[Any]:
    """parameter_overrides (rclpy Parameters) from keyword arguments (``__`` stands for
    ``.``)."""
    from rclpy.parameter import Parameter

    return [Parameter(k.replace("__", "."), value=v) for k, v in values.items()]


def spin_until(executor: Any, done: Callable[[], bool], timeout_s: float) -> bool:
    """spin_once until ``done()`` or ``timeout_s`` of wall time; the final ``done()``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if done():
            return True
        executor.spin_once(timeout_sec=0.02)
    return done()
