"""What the four rclpy nodes share: message factory, QoS profiles, clock helpers, ``main``.

Imported only by the node modules (it imports rclpy). Verified against rclpy (jazzy):
``rclpy.init(args=...)``, ``rclpy.spin``, ``rclpy.try_shutdown``,
``rclpy.executors.ExternalShutdownException``, ``rclpy.qos.qos_profile_sensor_data``,
``QoSProfile(depth=..., reliability=..., durability=...)``, ``Node.get_clock().now()``,
``rclpy.clock.Clock(clock_type=ClockType.STEADY_TIME)`` with ``ClockType`` in
``rclpy.clock_type`` since Iron.
"""

from __future__ import annotations

import array
import gc
import importlib
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import rclpy
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_sensor_data,
)

from ..allocator import keep_freed_memory
from ..params import ParamError
from ..stop_signals import StopSignals

try:  # Iron and later
    from rclpy.clock_type import ClockType
except ImportError:  # pragma: no cover - Humble
    from rclpy.clock import ClockType  # type: ignore[attr-defined,no-redef]

SENSOR_QOS = qos_profile_sensor_data
"""Images, camera_info, detections, odometry subscriptions: best effort, keep last 5."""

COMMAND_QOS = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST,
                         reliability=ReliabilityPolicy.RELIABLE)
"""track_command, e_stop, tracks/state: reliable, keep last 10."""

E_STOP_QOS = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)
"""e_stop: reliable, transient local, keep last 1: a bridge that starts (or restarts) after the
button was pressed still gets its current state. Publishers must be reliable + transient local
(``ros2 topic pub`` picks a compatible profile by itself)."""

DEFAULT_QOS = QoSProfile(depth=10)
"""odom publisher, paths, diagnostics, /clock: reliable, volatile, keep last 10."""

LATCHED_QOS = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
"""sim/lettuce_truth: late joiners (RViz) get the last one."""


class RclpyFactory:
    """``conversions.MessageFactory`` over the generated rclpy message classes."""

    def __init__(self) -> None:
        self._classes: dict[str, type] = {}

    def cls(self, name: str) -> type:
        found = self._classes.get(name)
        if found is None:
            pkg, kind, msg = name.split("/")
            found = getattr(importlib.import_module(f"{pkg}.{kind}"), msg)
            self._classes[name] = found
        return found

    def new(self, type_name: str, /, **fields: Any) -> Any:
        return self.cls(type_name)(**fields)

    def byte_sequence(self, data: np.ndarray) -> Any:
        # uint8[] fields are array.array('B') in rclpy; one copy, no per-element check.
        out = array.array("B")
        out.frombytes(np.ascontiguousarray(data, dtype=np.uint8).reshape(-1).data)
        return out


class StaticFrames:
    """Static transforms of one node on ``/tf_static`` (what tf2_ros'
    StaticTransformBroadcaster does: reliable, transient local, depth 1, all of the node's
    transforms in one TFMessage), except that sending a child frame again *replaces* its
    transform (a live change of the camera mounting or of the harvest offset)."""

    def __init__(self, node: Node) -> None:
        from tf2_msgs.msg import TFMessage

        self._msg_type = TFMessage
        self._pub = node.create_publisher(TFMessage, "/tf_static", LATCHED_QOS)
        self._by_child: dict[str, Any] = {}

    def send(self, transforms: list[Any]) -> None:
        for t in transforms:
            self._by_child[t.child_frame_id] = t
        self._pub.publish(self._msg_type(transforms=list(self._by_child.values())))


def now_s(node: Node) -> float:
    """The node's clock (ROS time: /clock when use_sim_time) in seconds."""
    return node.get_clock().now().nanoseconds * 1e-9


def mono_s() -> float:
    """The monotonic clock in seconds: every watchdog and "last received" age runs on it."""
    return time.monotonic()


def watch_clock_jumps(node: Node, forward_s: float,
                      callback: Callable[[float, float], None]) -> Any:
    """Call ``callback(now_s, mono_s)`` (ROS time after the jump, monotonic time) when the
    node's clock jumps back by more than 1 ms, forward by more than ``forward_s``, or when ROS
    time is switched on or off (``use_sim_time``); the handle must be kept alive.

    rclpy fires these when ``/clock`` sets the time (sim time); a stepped system clock is seen
    by the cores' own ``ClockWatch`` instead.
    """
    from rclpy.clock import JumpThreshold
    from rclpy.duration import Duration

    def on_jump(jump: Any) -> None:
        callback(now_s(node), mono_s())

    threshold = JumpThreshold(min_forward=Duration(nanoseconds=round(forward_s * 1e9)),
                              min_backward=Duration(nanoseconds=-1_000_000),
                              on_clock_change=True)
    return node.get_clock().create_jump_callback(threshold, post_callback=on_jump)


def steady_clock() -> Any:
    """A steady (monotonic) rclpy clock, for wall-time timers that ignore /clock."""
    from rclpy.clock import Clock

    return Clock(clock_type=ClockType.STEADY_TIME)


def run(make_node: Callable[[], Node], args: list[str] | None = None,
        before_spin: Callable[[Node], None] | None = None,
        on_exit: Callable[[Node], None] | None = None) -> None:
    """The demo_nodes_py main pattern, with an exit that cannot be interrupted.

    init, node, spin, after telling glibc's allocator to keep freed memory (``allocator``);
    ``before_spin`` runs after construction (e.g. lifecycle autostart); ``on_exit`` runs
    before ``destroy_node`` on every way out (a signal, a lifecycle shutdown, an exception
    from a callback), e.g. to put STOP on the CAN bus. SIGINT and SIGTERM only end the spin
    (``stop_signals.StopSignals``): repeated Ctrl-C cannot interrupt the cleanup, and the
    process exits 0. A node with a ``finished`` future (``rclpy.task.Future``) also stops
    when it is done (can_bridge after a lifecycle shutdown). Bad parameters exit 1 with the
    reason; an exception from a callback is re-raised after the cleanup.
    """
    stop = StopSignals().install()
    allocator = keep_freed_memory()  # per-frame arrays reuse the heap's pages (allocator.py)
    rclpy.init(args=args)
    node: Node | None = None
    failed = ""
    try:
        node = make_node()
        log = node.get_logger()
        (log.debug if allocator == "set" else log.info)(f"allocator: {allocator}")
        if before_spin is not None:
            before_spin(node)
        # what start-up made (modules, parameters, the node) lives as long as the process:
        # out of the collector's view, a full collection scans only what came after, so its
        # pause stays short against the control period
        gc.collect()
        gc.freeze()
        finished = getattr(node, "finished", None)
        if stop.requested:
            pass  # Ctrl-C during start-up: straight to the cleanup
        elif finished is not None:
            rclpy.spin_until_future_complete(node, finished)
        else:
            rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ParamError, InvalidParameterTypeException, InvalidParameterValueException) as exc:
        failed = str(exc)  # a bad params file: say which key and range, exit non-zero
    except Exception:
        # A signal shuts the context down from rclpy's signal thread while the executor may
        # be building a wait set or running a callback that publishes: rclpy then raises
        # RCLError ("context is not valid") out of spin. Requested stop: a normal exit.
        if not (stop.requested or not rclpy.ok()):
            raise
    finally:
        if node is not None:
            if on_exit is not None:
                try:
                    on_exit(node)
                except Exception as exc:  # report, and still destroy the node
                    print(f"[ERROR] {node.get_name()}: exit action failed: {exc!r}",
                          file=sys.stderr)
            try:
                node.destroy_node()
            except Exception as exc:
                print(f"[WARN] destroy_node failed: {exc!r}", file=sys.stderr)
        rclpy.try_shutdown()
        stop.ignore_from_now()  # the cleanup is done: nothing may kill the exit now
    if failed:
        print(f"[FATAL] invalid parameters: {failed}", file=sys.stderr)
        raise SystemExit(1)
