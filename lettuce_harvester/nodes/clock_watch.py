"""Jumps of ROS time, seen against a monotonic clock (no rclpy).

ROS time is not monotonic: sim time restarts (a new simulation, a bag replayed from the start),
and the system clock can be stepped (NTP, a GPS fix, an operator). The nodes therefore keep two
clocks apart:

* "when did I last receive X" (watchdogs, staleness) runs on a monotonic clock
  (``time.monotonic()``), which never jumps;
* stamps and ROS time are only compared with each other, and a *jump* of ROS time is detected
  here and answered with STOP until inputs stamped after the jump arrive (see ``MpcCore`` and
  ``BridgeCore``).

``ClockWatch.observe(ros_s, mono_s)`` compares how far ROS time moved since the previous call
with how far the monotonic clock moved:

* ROS time went back by more than ``BACKWARD_TOLERANCE_S``: a backward jump (ROS time never
  legitimately runs backwards, in sim time or wall time);
* ROS time ran ahead of the monotonic clock by more than ``forward_s``: a forward jump. Sim
  time faster than real time also runs ahead, but only by ``(factor - 1) * dt`` between two
  callbacks (about 40 ms apart), far below the default ``forward_s`` of 1 s.

rclpy's own clock jump callbacks (``Clock.create_jump_callback``) report sim-time jumps at the
moment ``/clock`` jumps; the nodes register one and call the cores' ``on_clock_jump`` too, so a
jump is seen whichever comes first. All times are seconds.
"""

from __future__ import annotations

from dataclasses import dataclass

BACKWARD_TOLERANCE_S = 0.001
"""ROS time moving back by less than this between two readings is reading noise, seconds."""


@dataclass(frozen=True)
class ClockJump:
    """A jump of ROS time: ``delta_s`` beyond the elapsed monotonic time (negative: back),
    detected at ROS time ``at_ros_s`` (inputs stamped before it belong to the old timeline)."""

    delta_s: float
    at_ros_s: float


class ClockWatch:
    """Detects jumps of a ROS clock between consecutive readings of it and a monotonic clock."""

    def __init__(self, forward_s: float) -> None:
        if not forward_s > 0.0:
            raise ValueError(f"forward_s = {forward_s} must be > 0")
        self.forward_s = forward_s
        self._last: tuple[float, float] | None = None  # (ros_s, mono_s)
        self.jumps = 0

    def observe(self, ros_s: float, mono_s: float) -> ClockJump | None:
        """Record a reading of both clocks; the jump since the previous reading, if any."""
        last, self._last = self._last, (ros_s, mono_s)
        if last is None:
            return None
        d_ros = ros_s - last[0]
        d_mono = max(0.0, mono_s - last[1])
        if d_ros < -BACKWARD_TOLERANCE_S:
            jump = ClockJump(d_ros - d_mono, ros_s)
        elif d_ros - d_mono > self.forward_s:
            jump = ClockJump(d_ros - d_mono, ros_s)
        else:
            return None
        self.jumps += 1
        return jump

    def rebase(self, ros_s: float, mono_s: float) -> None:
        """Start comparing from this reading (after a jump reported by someone else)."""
        self._last = (ros_s, mono_s)
