"""Diagnostics content from the components' counters (no rclpy).

Each node publishes ``diagnostics`` (diagnostic_msgs/DiagnosticArray) about once a second:
one ``DiagStatus`` per node, named ``<node name>: <what>``, with level OK / WARN / ERROR and
flat key/value pairs (values as text; times in ms or s as the key says, counters since start).
``conversions.diagnostic_array`` turns these records into the message.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

OK, WARN, ERROR, STALE = 0, 1, 2, 3


@dataclass
class DiagStatus:
    """One diagnostic_msgs/DiagnosticStatus as plain data."""

    name: str
    level: int
    message: str
    hardware_id: str = ""
    values: dict[str, str] = field(default_factory=dict)


def format_value(value: Any) -> str:
    """A counter or measurement as DiagnosticStatus text (floats to 4 significant digits)."""
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return f"{value:.4g}" if math.isfinite(value) else str(value)
    return str(value)


def values_text(values: Mapping[str, Any]) -> dict[str, str]:
    """Every value formatted with ``format_value``."""
    return {str(k): format_value(v) for k, v in values.items()}


class TimeWindow:
    """The last ``size`` durations (ms): mean, max, p99 for diagnostics."""

    def __init__(self, size: int = 250) -> None:
        self._values: deque[float] = deque(maxlen=size)

    def add(self, ms: float) -> None:
        self._values.append(float(ms))

    def summary(self, prefix: str) -> dict[str, float]:
        """``{prefix}_mean_ms``, ``{prefix}_p99_ms``, ``{prefix}_max_ms`` (0 when empty)."""
        if not self._values:
            return {f"{prefix}_mean_ms": 0.0, f"{prefix}_p99_ms": 0.0, f"{prefix}_max_ms": 0.0}
        v = sorted(self._values)
        p99 = v[min(len(v) - 1, math.ceil(0.99 * len(v)) - 1)]
        return {f"{prefix}_mean_ms": sum(v) / len(v), f"{prefix}_p99_ms": p99,
                f"{prefix}_max_ms": v[-1]}


def mpc_status(node_name: str, status: str, command: str, stats: Any, gate_rejected: int,
               rejected: Mapping[str, int], extra: Mapping[str, Any],
               solve: Mapping[str, float]) -> DiagStatus:
    """The controller: ``stats`` is a ``ControllerStats``; ``rejected`` the node's refused
    inputs per reason; ``extra`` the node's own counters (stale periods, overruns ...)."""
    if status.startswith("stale") or status in ("invalid_pose", "row_lost"):
        level = ERROR
    elif status == "waiting" or int(extra.get("recent_problems", 0)) > 0:
        level = WARN  # not started yet, or new deadline misses / refused inputs since last
    else:
        level = OK
    frames = max(1, int(extra.get("frames", 0)))
    values: dict[str, Any] = {
        "status": status, "command": command, "steps": stats.steps, "solves": stats.solves,
        "deadline_misses": stats.deadline_misses, "budget_exceeded": stats.budget_exceeded,
        "timed_out": stats.timed_out,
        "detections_total": stats.detections,
        "detections_per_frame": stats.detections / frames,
        "nonfinite_detections": stats.nonfinite_detections, "invalid_poses": stats.invalid_poses,
        "outside_window": stats.outside_window, "detections_dropped": stats.detections_dropped,
        "row_lost_steps": stats.row_lost_steps,
        "row_gate_rejected": gate_rejected, "rejected_inputs": sum(rejected.values()),
    }
    values.update(solve)
    values.update({f"rejected.{k}": v for k, v in sorted(rejected.items())})
    values.update(extra)
    message = {"tracking": "tracking the row", "blind": "no head in view, following the row",
               "end_of_row": "end of row: STOP", "invalid_pose": "invalid pose: STOP",
               "row_lost": "row lost: heads in view that the row gate refuses: STOP",
               "stale_odom": "odometry stale: STOP", "stale_detections":
               "detections stale: STOP", "waiting": "waiting for odometry and detections: STOP"
               }.get(status, status)
    return DiagStatus(f"{node_name}: controller", level, message, "harvester",
                      values_text(values))


def bridge_status(node_name: str, diag: Mapping[str, Any], lifecycle_state: str,
                  extra: Mapping[str, Any]) -> DiagStatus:
    """The CAN bridge: ``diag`` is ``CanBridge.diagnostics()`` (has ``level`` and ``message``)."""
    values = {k: v for k, v in diag.items() if k not in ("level", "message")}
    values["lifecycle_state"] = lifecycle_state
    values.update(extra)
    level = int(diag.get("level", OK))
    message = str(diag.get("message", ""))
    if lifecycle_state != "active":
        level, message = max(level, WARN), f"{lifecycle_state}: not forwarding commands"
    return DiagStatus(f"{node_name}: CAN bridge", level, message, "can", values_text(values))


def unconfigured_bridge_status(node_name: str, lifecycle_state: str,
                               last_error: str, e_stop_latched: bool = False) -> DiagStatus:
    """The CAN bridge before configure (or after a failed one)."""
    message = last_error or f"{lifecycle_state}: bus closed"
    if e_stop_latched:
        message += "; e-stop latched"
    return DiagStatus(f"{node_name}: CAN bridge", ERROR if last_error else WARN, message, "can",
                      {"lifecycle_state": lifecycle_state, "e_stop_latched": e_stop_latched})


def camera_status(node_name: str, counters: Mapping[str, Any], bad_input: Mapping[str, int],
                  times: Mapping[str, float]) -> DiagStatus:
    """The camera node: frames, heads per frame, refused frames per reason, detector times."""
    frames = int(counters.get("frames", 0))
    refused = sum(bad_input.values()) + int(counters.get("rejected", 0))
    recent = int(counters.get("recent_refused", 0))
    level = WARN if recent else OK
    if frames == 0:
        level, message = WARN, "no image received yet"
    else:
        message = f"{counters.get('last_heads', 0)} heads in the last frame"
    values: dict[str, Any] = dict(counters)
    values["heads_per_frame"] = counters.get("heads", 0) / max(1, frames)
    values["refused_frames"] = refused
    values.update({f"refused.{k}": v for k, v in sorted(bad_input.items())})
    values.update(times)
    return DiagStatus(f"{node_name}: lettuce detector", level, message, "camera",
                      values_text(values))


def sim_status(node_name: str, values: Mapping[str, Any], done: bool) -> DiagStatus:
    """The simulated vehicle: time, pose, progress, CAN/ECU counters."""
    message = "row complete" if done else "driving the row"
    return DiagStatus(f"{node_name}: simulated vehicle", OK, message, "simulator",
                      values_text(values))
