"""mpc_controller's core: odometry + detections -> ``RowController.step`` each period; no rclpy.

``MpcCore`` holds the input buffers and the stale-input rules (see ``MpcCore``).
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..control.commands import TrackCommand
from ..control.config import GROUPS as MPC_GROUPS
from ..control.config import ControllerConfig, config_from_flat, make_controller
from ..control.controller import ControlOutput
from ..control.detections import Detections
from ..control.geometry import Pose, tip_position
from ..control.harvest_log import HarvestLog, HarvestRecord, JsonlWriter
from ..control.kinematics import advance
from ..params import build
from . import diagnostics as diag
from .clock_watch import ClockWatch
from .conversions import vehicle_to_rep103
from .node_params import (
    MpcNodeParams,
)


def _finite(v: float) -> bool:
    try:
        return math.isfinite(v)
    except TypeError:
        return False


@dataclass(frozen=True)
class MpcNodeConfig:
    """Everything mpc_controller is configured with."""

    controller: ControllerConfig
    node: MpcNodeParams


def mpc_groups() -> dict[str, type]:
    """mpc_controller's parameter groups: config/mpc.yaml's plus ``node``."""
    return {**MPC_GROUPS, "node": MpcNodeParams}


def mpc_config_from_flat(flat: dict[str, Any]) -> MpcNodeConfig:
    """Validate mpc_controller's flat parameters (ParamError names key and range)."""
    ctrl = config_from_flat({k: v for k, v in flat.items() if not k.startswith("node.")},
                            "mpc_controller")
    return MpcNodeConfig(ctrl, build(MpcNodeParams, flat, "node"))


@dataclass(frozen=True)
class MpcStep:
    """One control period's outcome, for the node to publish.

    ``status``: the controller's (tracking, blind, end_of_row, invalid_pose) or the node's
    (waiting, stale_odom, stale_detections); ``reference`` / ``predicted`` are (N+1, 2) field
    frame centre paths (None without an MPC plan), pose k at ``t_s + k * path_dt_s``.
    """

    t_s: float
    command: TrackCommand
    status: str
    output: ControlOutput | None
    reference: np.ndarray | None = None
    predicted: np.ndarray | None = None
    path_dt_s: float = 0.0
    refused: np.ndarray | None = None  # (n, 2) field frame: confirmed tracks the gate refused
    harvested: tuple[HarvestRecord, ...] = ()  # heads the tip passed since the last step

    @property
    def heads(self) -> np.ndarray | None:
        """Accepted heads ahead of the tip (field frame), None without a controller step."""
        return None if self.output is None else self.output.heads

    @property
    def target(self) -> np.ndarray | None:
        """The next head the harvest unit is steered to (the nearest accepted one ahead)."""
        heads = self.heads
        return None if heads is None or not len(heads) else heads[:1]


class MpcCore:
    """The controller with its input buffers and stale-input rules.

    Two clocks, both in seconds: ``now_s`` is ROS time (``/clock`` with use_sim_time), only
    compared with message stamps; ``mono_s`` is a monotonic clock (``time.monotonic()``), used
    for every "how long since I last received" question, so that no jump of ROS time can keep
    an input fresh. Defined behaviour (documented in docs/ros_interface.md):

    * no odometry yet, or no detections message yet -> STOP, status ``waiting``;
    * no odometry received for ``node.odom_timeout_s`` (monotonic), or the newest odometry
      stamped more than that before ``now_s`` -> STOP, ``stale_odom``;
    * no detections message received for ``node.detections_timeout_s`` (monotonic; camera or
      detector down) -> STOP, ``stale_detections``. An *empty* detections message is fresh: the
      controller's own rule applies (follow the fitted row, STOP after
      ``mpc.max_blind_distance_m``);
    * a jump of ROS time (``ClockWatch``: back by more than 1 ms, or ahead of the monotonic
      clock by more than ``node.clock_jump_s``; or ``on_clock_jump`` from rclpy's jump
      callback) -> STOP, ``clock_jump``, until odometry and detections stamped at or after the
      jump have arrived. Everything learnt on the old timeline (odometry, frame, head map,
      command history) is dropped; inputs stamped before the jump are refused and counted;
    * otherwise ``RowController.step`` with the pose extrapolated to the control time and the
      newest frame's heads (with the pose at the frame's stamp, interpolated from odometry);
      a frame superseded before a step is counted (``superseded_frames``), never replayed.

    STOP is never a held turn: every stale case sends STOP each period until the inputs are
    fresh again, then control resumes. Inputs stamped in the future (beyond
    ``node.max_future_s``) or out of order are refused and counted.

    Nothing raises on bad numbers: an input whose stamp, ROS time or monotonic time is not
    finite (or odometry whose pose is not) is refused and counted (``*_nonfinite_stamp``,
    ``*_nonfinite_time``, ``odom_nonfinite_pose``); a step at a non-finite time is STOP,
    status ``invalid_time`` (counted as ``step_nonfinite_time``), and changes no state. A frame
    stamped before the oldest buffered odometry by more than ``node.odom_timeout_s`` has no
    pose to be placed with: it is refused and counted (``detections_older_than_odometry``),
    never placed with the current pose.
    """

    def __init__(self, config: MpcNodeConfig) -> None:
        self.config = config
        self.rejected: dict[str, int] = {}
        self.counters: dict[str, int] = {
            "frames": 0, "superseded_frames": 0, "stale_odom_periods": 0,
            "stale_detections_periods": 0, "waiting_periods": 0, "missed_periods": 0,
            "overruns": 0, "param_updates": 0, "clock_jumps": 0, "clock_jump_periods": 0}
        self.step_times = diag.TimeWindow()
        self.solve_times = diag.TimeWindow()
        self._problems_reported = 0
        self.last: MpcStep | None = None
        self.clock = ClockWatch(config.node.clock_jump_s)
        self.jump_at_s: float | None = None  # ROS time of the last jump
        self._after_jump = False  # STOP (clock_jump) until inputs stamped after it arrive
        self.last_rejection = ""  # the reason of the newest refused input
        self.harvest = HarvestLog(config.node.harvest_tolerance_m)
        self.harvest_writer: JsonlWriter | None = None
        self._open_harvest_file(config.node.harvest_log_file)
        self._forget()

    def _open_harvest_file(self, path: str) -> None:
        if self.harvest_writer is not None:
            self.harvest_writer.close()
        self.harvest_writer = JsonlWriter(path) if path else None

    def _forget(self) -> None:
        """Drop every input and the controller's state (start, or a jump of ROS time)."""
        self.controller = make_controller(self.config.controller, keep_solve_times=False)
        self._odom: deque[tuple[float, Pose]] = deque(maxlen=400)
        self._odom_rx_mono: float | None = None
        self._frame: Detections | None = None
        self._last_frame_stamp: float | None = None
        self._last_frame_rx_mono: float | None = None
        self._sent: deque[tuple[float, TrackCommand]] = deque(maxlen=256)
        self._last_step_s: float | None = None
        self._harvest_fed_s: float | None = None  # newest odometry stamp given to the log
        if hasattr(self, "harvest"):
            self.harvest.reset_motion()

    # -- parameters ------------------------------------------------------------------------
    def set_config(self, config: MpcNodeConfig) -> None:
        """Apply new (validated) parameters between two steps; the head map is kept."""
        c = config.controller
        self.controller.set_params(mpc=c.mpc, vehicle=c.vehicle, window=c.window)
        self.controller.tracker.params = c.tracking
        self.controller.gate.params = c.row_gate
        self.clock.forward_s = config.node.clock_jump_s
        self.harvest.tolerance_m = config.node.harvest_tolerance_m
        if config.node.harvest_log_file != self.config.node.harvest_log_file:
            self._open_harvest_file(config.node.harvest_log_file)
        self.config = config
        self.counters["param_updates"] += 1

    # -- time ------------------------------------------------------------------------------
    def on_clock_jump(self, now_s: float, mono_s: float) -> None:
        """ROS time jumped (rclpy's jump callback, or detected here): STOP until odometry and
        detections stamped at or after ``now_s`` (the new timeline) arrive."""
        self.counters["clock_jumps"] += 1
        if _finite(now_s) and _finite(mono_s):
            self.clock.rebase(now_s, mono_s)
            self.jump_at_s = now_s
        else:  # a jump to an unusable time: still a jump (forget, STOP), but no new timeline
            self.reject("clock_jump_nonfinite_time")
        self._after_jump = True
        self._forget()

    def _watch_clock(self, now_s: float, mono_s: float) -> None:
        if self.clock.observe(now_s, mono_s) is not None:
            self.on_clock_jump(now_s, mono_s)

    def _before_jump(self, stamp_s: float) -> bool:
        return self.jump_at_s is not None and stamp_s < self.jump_at_s

    # -- inputs ----------------------------------------------------------------------------
    def reject(self, reason: str) -> None:
        """Count a refused input (conversion errors included)."""
        self.rejected[reason] = self.rejected.get(reason, 0) + 1
        self.last_rejection = reason

    def _finite_input(self, what: str, stamp_s: float, now_s: float, mono_s: float) -> bool:
        """False (counted) when an input's clocks or stamp are not finite numbers."""
        if not (_finite(now_s) and _finite(mono_s)):
            self.reject(f"{what}_nonfinite_time")
            return False
        if not _finite(stamp_s):
            self.reject(f"{what}_nonfinite_stamp")
            return False
        return True

    def on_odom(self, stamp_s: float, pose: Pose, now_s: float, mono_s: float) -> bool:
        """An odometry pose (core field frame) received at ``now_s`` / ``mono_s``; False if
        refused."""
        if not self._finite_input("odom", stamp_s, now_s, mono_s):
            return False
        if not all(_finite(v) for v in pose):
            self.reject("odom_nonfinite_pose")
            return False
        self._watch_clock(now_s, mono_s)
        if stamp_s > now_s + self.config.node.max_future_s:
            self.reject("odom_future_stamp")
            return False
        if self._before_jump(stamp_s):
            self.reject("odom_before_clock_jump")
            return False
        if self._odom and stamp_s < self._odom[-1][0]:
            self.reject("odom_out_of_order")
            return False
        self._odom.append((stamp_s, pose))
        self._odom_rx_mono = mono_s
        return True

    def on_detections(self, stamp_s: float, points: np.ndarray, now_s: float,
                      mono_s: float) -> bool:
        """One frame's head centres (core vehicle frame) received at ``now_s`` / ``mono_s``;
        False if refused."""
        if not self._finite_input("detections", stamp_s, now_s, mono_s):
            return False
        self._watch_clock(now_s, mono_s)
        if stamp_s > now_s + self.config.node.max_future_s:
            self.reject("detections_future_stamp")
            return False
        if self._before_jump(stamp_s):
            self.reject("detections_before_clock_jump")
            return False
        if self._last_frame_stamp is not None and stamp_s < self._last_frame_stamp:
            self.reject("detections_out_of_order")
            return False
        # stamped after the newest odometry: that odometry is still on its way (through DDS
        # the executor may run a frame before the odometry of the same stamp), so the frame
        # is placed at the next step, not with the older pose
        ahead = bool(self._odom) and stamp_s > self._odom[-1][0]
        at = None if ahead else self.pose_at(stamp_s)
        if at is None and self._older_than_odometry(stamp_s):
            self.reject("detections_older_than_odometry")
            return False
        if self._frame is not None:
            self.counters["superseded_frames"] += 1
        self.counters["frames"] += 1
        self._frame = Detections(stamp_s, np.asarray(points, dtype=float).reshape(-1, 2), at)
        self._last_frame_stamp = stamp_s
        self._last_frame_rx_mono = mono_s
        return True

    def _older_than_odometry(self, stamp_s: float) -> bool:
        """Stamped before the oldest buffered odometry by more than the odometry timeout."""
        return bool(self._odom) and \
            self._odom[0][0] - stamp_s > self.config.node.odom_timeout_s

    def pose_at(self, t_s: float) -> Pose | None:
        """Odometry pose at ``t_s`` (linear interpolation; the nearest end within the odometry
        timeout outside the buffer; None when there is none)."""
        if not self._odom:
            return None
        tol = self.config.node.odom_timeout_s
        first, last = self._odom[0], self._odom[-1]
        if t_s <= first[0]:
            return first[1] if first[0] - t_s <= tol else None
        if t_s >= last[0]:
            return last[1] if t_s - last[0] <= tol else None
        for (t0, p0), (t1, p1) in zip(reversed(list(self._odom)[:-1]), reversed(self._odom),
                                      strict=True):
            if t0 <= t_s <= t1:
                f = 0.0 if t1 == t0 else (t_s - t0) / (t1 - t0)
                return Pose(p0.x + f * (p1.x - p0.x), p0.y + f * (p1.y - p0.y),
                            p0.theta + f * (p1.theta - p0.theta))
        return last[1]

    def _command_at(self, t_s: float) -> TrackCommand:
        active = TrackCommand.STOP
        for ts, cmd in self._sent:
            if ts <= t_s:
                active = cmd
            else:
                break
        return active

    def _current_pose(self, now_s: float) -> Pose:
        stamp, pose = self._odom[-1]
        age = now_s - stamp
        if not self.config.node.extrapolate_odom or age <= 0.0:
            return pose
        geo = self.config.controller.vehicle
        delay = self.config.controller.mpc.actuator_delay_s
        cmd = self._command_at(stamp - delay)
        return advance(pose, cmd, age, geo.track_gauge_m, geo.v_on_mps)

    # -- the control period ----------------------------------------------------------------
    def step(self, now_s: float, mono_s: float) -> MpcStep:
        """Decide the command for the period starting at ROS time ``now_s`` (``mono_s`` on the
        monotonic clock)."""
        wall0 = time.perf_counter()
        if not (_finite(now_s) and _finite(mono_s)):
            self.reject("step_nonfinite_time")  # no state changes: the clocks are unusable
            self.last = MpcStep(now_s, TrackCommand.STOP, "invalid_time", None)
            return self.last
        self._watch_clock(now_s, mono_s)
        period = self.config.controller.mpc.control_period_s
        gap = None if self._last_step_s is None else (now_s - self._last_step_s) / period
        if gap is not None and math.isfinite(gap) and gap > 1.5:
            self.counters["missed_periods"] += round(gap) - 1
        self._last_step_s = now_s
        node = self.config.node
        if self._after_jump and self._odom and self._last_frame_rx_mono is not None:
            self._after_jump = False  # both inputs stamped on the new timeline
        if self._after_jump:
            self.counters["clock_jump_periods"] += 1
            out = MpcStep(now_s, TrackCommand.STOP, "clock_jump", None)
        elif not self._odom or self._last_frame_rx_mono is None:
            self.counters["waiting_periods"] += 1
            out = MpcStep(now_s, TrackCommand.STOP, "waiting", None)
        elif (mono_s - (self._odom_rx_mono or 0.0) > node.odom_timeout_s
              or now_s - self._odom[-1][0] > node.odom_timeout_s):
            self.counters["stale_odom_periods"] += 1
            out = MpcStep(now_s, TrackCommand.STOP, "stale_odom", None)
        elif mono_s - self._last_frame_rx_mono > node.detections_timeout_s:
            self.counters["stale_detections_periods"] += 1
            out = MpcStep(now_s, TrackCommand.STOP, "stale_detections", None)
        else:
            frame, self._frame = self._frame, None
            if frame is not None and frame.pose is None and self._odom:
                # received before the odometry around its stamp: place it now (interpolated,
                # or extrapolated from the newest odometry with the commands sent), or refuse it
                at = (self._current_pose(frame.stamp_s) if frame.stamp_s > self._odom[-1][0]
                      else self.pose_at(frame.stamp_s))
                if at is not None:
                    frame = Detections(frame.stamp_s, frame.points, at)
                elif self._older_than_odometry(frame.stamp_s):
                    self.reject("detections_older_than_odometry")
                    frame = None
            ctl = self.controller.step(now_s, self._current_pose(now_s), frame)
            ref = pred = None
            dt = 0.0
            if ctl.plan is not None:
                ref, pred = ctl.plan.reference.centre, ctl.plan.predicted
                mpc = self.config.controller.mpc
                dt = mpc.horizon_s / mpc.horizon_steps
                self.solve_times.add(ctl.plan.solve_time_ms)
            refused = np.array([(t.x, t.y) for t in self.controller.gate.last_rejected]
                               ).reshape(-1, 2)
            out = MpcStep(now_s, ctl.command, ctl.status, ctl, ref, pred, dt, refused)
        harvested = self._log_harvest(out.status)
        if harvested:
            out = dataclasses.replace(out, harvested=harvested)
        self._sent.append((now_s, out.command))
        self.last = out
        ms = 1e3 * (time.perf_counter() - wall0)
        self.step_times.add(ms)
        if ms > 1e3 * period:
            self.counters["overruns"] += 1
        return out

    # -- the harvest log ---------------------------------------------------------------------
    def _log_harvest(self, status: str) -> tuple[HarvestRecord, ...]:
        """Give the odometry received since the last step (tip positions) and the gate's
        accepted heads to the harvest log; write the heads passed (JSON Lines)."""
        fed = self._harvest_fed_s
        new = [(t, p) for t, p in self._odom if fed is None or t > fed]
        if not new:
            return ()
        self._harvest_fed_s = new[-1][0]
        d_h = self.config.controller.vehicle.harvest_offset_m
        heads = self.controller.gate.accepted_heads()
        out: list[HarvestRecord] = []
        for t, pose in new:
            out.extend(self.harvest.update(t, tip_position(pose, d_h), heads, status))
            heads = None  # remembered by the log
        if self.harvest_writer is not None:
            for rec in out:
                self.harvest_writer.write(harvest_json(rec, self.config.node.odom_frame))
        return tuple(out)

    def close(self) -> None:
        """Close the harvest log file."""
        if self.harvest_writer is not None:
            self.harvest_writer.close()

    def diagnostics(self, node_name: str) -> diag.DiagStatus:
        st = self.controller.stats
        problems = (st.deadline_misses + sum(self.rejected.values()) + st.nonfinite_detections
                    + self.counters["overruns"])
        extra: dict[str, Any] = dict(self.counters)
        extra["recent_problems"] = problems - self._problems_reported
        extra["tracks"] = len(self.controller.tracker.tracks)
        hs = self.harvest.summary
        extra.update({"harvested_heads": hs.count, "harvest_off_centre": hs.off_centre,
                      "harvest_mean_abs_d_lc_mm": round(1e3 * hs.mean_abs_m, 2),
                      "harvest_max_abs_d_lc_mm": round(1e3 * hs.max_abs_m, 2)})
        if self.harvest_writer is not None:
            extra["harvest_log_written"] = self.harvest_writer.written
            extra["harvest_log_errors"] = self.harvest_writer.errors
        self._problems_reported = problems
        last = self.last
        solve = {**self.solve_times.summary("solve"), **self.step_times.summary("step")}
        return diag.mpc_status(node_name, last.status if last else "waiting",
                               last.command.name if last else TrackCommand.STOP.name, st,
                               self.controller.gate.rejected, self.rejected, extra, solve)


def harvest_json(rec: HarvestRecord, frame: str = "odom") -> str:
    """One harvest-log line: the head in the REP-103 ``frame`` (``x_m`` along the row, ``y_m``
    to the left, as on the wire) and in the core's field frame (``field_x_m`` right,
    ``field_y_m`` along the row); ``d_lc_m`` signed, positive = the harvest unit passed to the
    right of the head."""
    (ox, oy), = vehicle_to_rep103(np.array([[rec.x_m, rec.y_m]]))
    return json.dumps({"head_id": rec.head_id, "t_s": round(rec.t_s, 6), "frame": frame,
                       "x_m": round(float(ox), 6), "y_m": round(float(oy), 6),
                       "field_x_m": round(rec.x_m, 6), "field_y_m": round(rec.y_m, 6),
                       "d_lc_m": round(rec.d_lc_m, 6), "status": rec.status,
                       "controller_status": rec.controller_status})
