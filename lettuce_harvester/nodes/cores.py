"""The pure-Python core behind each node: plain inputs in, plain outputs out (no rclpy).

Each rclpy node in this package is a thin shell: it converts messages (``conversions``),
calls one of these cores from its callbacks and timers, and publishes what comes back. The
same cores are driven in a loop with the simulator in ``test/test_node_wiring.py``, so the
wiring of components is tested without ROS.

* ``CameraCore`` (camera_node): image -> ``LettuceDetector`` -> head centres in the vehicle
  frame. Tracking is *not* done here: the ``HeadTracker`` runs inside the controller, which
  has the odometry needed to move each frame's heads into the field frame.
* ``MpcCore`` (mpc_controller): odometry + detections -> ``RowController.step`` at a fixed
  period, with the defined behaviour for missing and stale inputs (see ``MpcCore.step``).
* ``BridgeCore`` (can_bridge): track commands and e-stop -> ``CanBridge`` with the lifecycle
  states of the managed node (configure opens the bus, activate forwards commands,
  deactivate and cleanup put STOP on the bus first).
* ``SimCore`` (sim_vehicle): the true vehicle (``Plant`` with the field's slip), the actuator
  ECU emulator on a CAN bus (or direct actuators), and an ideal or rendered camera.

All times are seconds (float) on the node's clock, except ``SimCore``'s integer nanoseconds.
"""

from __future__ import annotations

import dataclasses
import os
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
from ..control.geometry import Pose, VehicleGeometry, tip_position
from ..control.kinematics import advance, body_rates, track_speeds
from ..params import ParamError, build
from ..sim.actuators import DirectActuators, drain_segments
from ..sim.config import GROUPS as SIM_GROUPS
from ..sim.config import SimParams
from ..sim.field import Field
from ..sim.plant import Plant, SlipProcess
from ..tools.metrics import run_metrics
from . import diagnostics as diag
from .node_params import (
    BridgeNodeParams,
    CameraNodeParams,
    MpcNodeParams,
    SimNodeParams,
)

# ================================================================================ camera


@dataclass(frozen=True)
class CameraNodeConfig:
    """Everything camera_node is configured with."""

    camera: Any  # perception.camera_model.CameraModel
    detector: Any  # perception.detector.DetectorParams
    node: CameraNodeParams


def camera_groups() -> dict[str, type]:
    """camera_node's parameter groups: config/camera.yaml's plus ``node``."""
    from ..perception.detector import CONFIG_GROUPS

    return {**CONFIG_GROUPS, "node": CameraNodeParams}


def camera_config_from_flat(flat: dict[str, Any]) -> CameraNodeConfig:
    """Validate camera_node's flat parameters (ParamError names key and range)."""
    from ..params import config_dir
    from ..perception.camera_model import camera_model_from_flat
    from ..perception.detector import detector_params_from_flat

    camera = camera_model_from_flat(flat, "camera_node", config_dir())
    detector = detector_params_from_flat(flat, "camera_node")
    return CameraNodeConfig(camera, detector, build(CameraNodeParams, flat, "node"))


@dataclass
class CameraFrame:
    """One processed frame: heads (vehicle frame, metres), or ``error`` when refused."""

    stamp_s: float
    points: np.ndarray  # (n, 2) core vehicle frame
    heads: list[Any]  # perception.detector.Head
    error: str | None
    total_ms: float


class CameraCore:
    """Image in, head centres out; keeps one detector per image size (scaled intrinsics)."""

    def __init__(self, config: CameraNodeConfig) -> None:
        self.config = config
        self._detectors: dict[tuple[int, int], Any] = {}
        self.counters: dict[str, int] = {"frames": 0, "heads": 0, "last_heads": 0,
                                         "rejected": 0, "mono_frames": 0, "resized_models": 0}
        self.rejected: dict[str, int] = {}
        self.times = diag.TimeWindow()
        self._last_problems = 0

    def set_config(self, config: CameraNodeConfig) -> None:
        """New parameters: detectors are rebuilt lazily on the next frame."""
        self.config = config
        self._detectors.clear()

    def set_camera_info(self, info: dict[str, Any]) -> None:
        """Replace the intrinsics by a camera_info's (mounting kept). Raises ParamError."""
        from ..perception.camera_model import intrinsics_from_camera_info

        intr = intrinsics_from_camera_info(info, "camera/camera_info")
        if intr == self.config.camera.intrinsics:
            return
        cam = dataclasses.replace(self.config.camera, intrinsics=intr)
        self.set_config(dataclasses.replace(self.config, camera=cam))

    def reject(self, reason: str) -> None:
        """Count a frame refused before detection (conversion error)."""
        self.rejected[reason] = self.rejected.get(reason, 0) + 1
        self.counters["rejected"] += 1

    def _detector(self, width: int, height: int) -> Any:
        from ..perception.detector import LettuceDetector

        key = (width, height)
        det = self._detectors.get(key)
        if det is None:
            cam = self.config.camera
            if key != cam.size:
                cam = cam.scaled(width, height)
                self.counters["resized_models"] += 1
            det = LettuceDetector(self.config.detector, cam)
            self._detectors[key] = det
        return det

    @property
    def bad_input_counts(self) -> dict[str, int]:
        """Frames the detectors refused, per reason (encoding, black, saturated ...)."""
        out: dict[str, int] = {}
        for det in self._detectors.values():
            for k, v in det.bad_input_counts.items():
                out[k] = out.get(k, 0) + v
        return out

    def process(self, image: np.ndarray, encoding: str, stamp_s: float) -> CameraFrame:
        """Detect heads in one frame (``encoding`` one of conversions.IMAGE_ENCODINGS)."""
        self.counters["frames"] += 1
        if encoding == "mono8":  # no colour: the ExG segmentation will find no vegetation
            self.counters["mono_frames"] += 1
        image, encoding = as_bgr8(image, encoding), "bgr8"
        h, w = image.shape[:2]
        result = self._detector(w, h).detect(image, encoding)
        pts = np.array([[hd.x, hd.y] for hd in result.heads], dtype=float).reshape(-1, 2)
        self.counters["heads"] += len(pts)
        self.counters["last_heads"] = len(pts)
        total = float(result.times_ms.get("total", 0.0))
        self.times.add(total)
        return CameraFrame(stamp_s, pts, list(result.heads), result.error, total)

    def diagnostics(self, node_name: str) -> diag.DiagStatus:
        bad = self.bad_input_counts
        problems = sum(bad.values()) + self.counters["rejected"]
        counters = dict(self.counters)
        counters["recent_refused"] = problems - self._last_problems
        self._last_problems = problems
        merged = dict(bad)
        for k, v in self.rejected.items():
            merged[k] = merged.get(k, 0) + v
        return diag.camera_status(node_name, counters, merged, self.times.summary("detect"))


_TO_BGR = {"rgb8": "COLOR_RGB2BGR", "bgra8": "COLOR_BGRA2BGR", "rgba8": "COLOR_RGBA2BGR",
           "mono8": "COLOR_GRAY2BGR"}


def as_bgr8(image: np.ndarray, encoding: str) -> np.ndarray:
    """Any accepted encoding -> contiguous BGR uint8 with OpenCV (about 15x faster than a
    numpy channel flip plus copy for 640x480 rgb8)."""
    import cv2

    if encoding == "bgr8":
        return image
    code = _TO_BGR.get(encoding)
    if code is None:
        from .conversions import ConversionError

        raise ConversionError("encoding", f"image encoding {encoding!r} is not supported")
    return cv2.cvtColor(image, getattr(cv2, code))


def debug_overlay(image_bgr: np.ndarray, heads: list[Any]) -> np.ndarray:
    """A copy of the frame with each detected head's centre and ball circle drawn (BGR)."""
    import cv2

    out = np.ascontiguousarray(image_bgr).copy()
    for hd in heads:
        c = (round(hd.u), round(hd.v))
        cv2.drawMarker(out, c, (0, 0, 255), cv2.MARKER_CROSS, 20, 2)
        cv2.putText(out, f"{hd.confidence:.2f}", (c[0] + 8, c[1] - 8),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 255), 1)
    return out


# ================================================================================ MPC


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


class MpcCore:
    """The controller with its input buffers and stale-input rules.

    Defined behaviour (documented in docs/ros_interface.md):

    * no odometry yet, or no detections message yet -> STOP, status ``waiting``;
    * newest odometry older than ``node.odom_timeout_s`` -> STOP, ``stale_odom``;
    * no detections message for ``node.detections_timeout_s`` (camera or detector down) ->
      STOP, ``stale_detections``. An *empty* detections message is fresh: the controller's own
      rule applies (follow the fitted row, STOP after ``mpc.max_blind_distance_m``);
    * otherwise ``RowController.step`` with the pose extrapolated to the control time and the
      newest frame's heads (with the pose at the frame's stamp, interpolated from odometry);
      a frame superseded before a step is counted (``superseded_frames``), never replayed.

    STOP is never a held turn: every stale case sends STOP each period until the inputs are
    fresh again, then control resumes. Inputs stamped in the future (beyond
    ``node.max_future_s``) or out of order are refused and counted.
    """

    def __init__(self, config: MpcNodeConfig) -> None:
        self.config = config
        self.controller = make_controller(config.controller, keep_solve_times=False)
        self._odom: deque[tuple[float, Pose]] = deque(maxlen=400)
        self._frame: Detections | None = None
        self._last_frame_stamp: float | None = None
        self._last_frame_rx: float | None = None
        self._sent: deque[tuple[float, TrackCommand]] = deque(maxlen=256)
        self._last_step_s: float | None = None
        self.last: MpcStep | None = None
        self.rejected: dict[str, int] = {}
        self.counters: dict[str, int] = {
            "frames": 0, "superseded_frames": 0, "stale_odom_periods": 0,
            "stale_detections_periods": 0, "waiting_periods": 0, "missed_periods": 0,
            "overruns": 0, "param_updates": 0}
        self.step_times = diag.TimeWindow()
        self.solve_times = diag.TimeWindow()
        self._problems_reported = 0

    # -- parameters ------------------------------------------------------------------------
    def set_config(self, config: MpcNodeConfig) -> None:
        """Apply new (validated) parameters between two steps; the head map is kept."""
        c = config.controller
        self.controller.set_params(mpc=c.mpc, vehicle=c.vehicle, window=c.window)
        self.controller.tracker.params = c.tracking
        self.controller.gate.params = c.row_gate
        self.config = config
        self.counters["param_updates"] += 1

    # -- inputs ----------------------------------------------------------------------------
    def reject(self, reason: str) -> None:
        """Count a refused input (conversion errors included)."""
        self.rejected[reason] = self.rejected.get(reason, 0) + 1

    def on_odom(self, stamp_s: float, pose: Pose, now_s: float) -> bool:
        """An odometry pose (core field frame); False if refused."""
        if stamp_s > now_s + self.config.node.max_future_s:
            self.reject("odom_future_stamp")
            return False
        if self._odom and stamp_s < self._odom[-1][0]:
            self.reject("odom_out_of_order")
            return False
        self._odom.append((stamp_s, pose))
        return True

    def on_detections(self, stamp_s: float, points: np.ndarray, now_s: float) -> bool:
        """One frame's head centres (core vehicle frame); False if refused."""
        if stamp_s > now_s + self.config.node.max_future_s:
            self.reject("detections_future_stamp")
            return False
        if self._last_frame_stamp is not None and stamp_s < self._last_frame_stamp:
            self.reject("detections_out_of_order")
            return False
        if self._frame is not None:
            self.counters["superseded_frames"] += 1
        self.counters["frames"] += 1
        self._frame = Detections(stamp_s, np.asarray(points, dtype=float).reshape(-1, 2),
                                 self.pose_at(stamp_s))
        self._last_frame_stamp = stamp_s
        self._last_frame_rx = now_s
        return True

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
    def step(self, now_s: float) -> MpcStep:
        """Decide the command for the period starting at ``now_s``."""
        wall0 = time.perf_counter()
        period = self.config.controller.mpc.control_period_s
        if self._last_step_s is not None and now_s - self._last_step_s > 1.5 * period:
            self.counters["missed_periods"] += round((now_s - self._last_step_s)
                                                         / period) - 1
        self._last_step_s = now_s
        node = self.config.node
        if not self._odom or self._last_frame_rx is None:
            self.counters["waiting_periods"] += 1
            out = MpcStep(now_s, TrackCommand.STOP, "waiting", None)
        elif now_s - self._odom[-1][0] > node.odom_timeout_s:
            self.counters["stale_odom_periods"] += 1
            out = MpcStep(now_s, TrackCommand.STOP, "stale_odom", None)
        elif now_s - self._last_frame_rx > node.detections_timeout_s:
            self.counters["stale_detections_periods"] += 1
            out = MpcStep(now_s, TrackCommand.STOP, "stale_detections", None)
        else:
            frame, self._frame = self._frame, None
            ctl = self.controller.step(now_s, self._current_pose(now_s), frame)
            ref = pred = None
            dt = 0.0
            if ctl.plan is not None:
                ref, pred = ctl.plan.reference.centre, ctl.plan.predicted
                mpc = self.config.controller.mpc
                dt = mpc.horizon_s / mpc.horizon_steps
                self.solve_times.add(ctl.plan.solve_time_ms)
            out = MpcStep(now_s, ctl.command, ctl.status, ctl, ref, pred, dt)
        self._sent.append((now_s, out.command))
        self.last = out
        ms = 1e3 * (time.perf_counter() - wall0)
        self.step_times.add(ms)
        if ms > 1e3 * period:
            self.counters["overruns"] += 1
        return out

    def diagnostics(self, node_name: str) -> diag.DiagStatus:
        st = self.controller.stats
        problems = (st.deadline_misses + sum(self.rejected.values()) + st.nonfinite_detections
                    + self.counters["overruns"])
        extra: dict[str, Any] = dict(self.counters)
        extra["recent_problems"] = problems - self._problems_reported
        extra["tracks"] = len(self.controller.tracker.tracks)
        self._problems_reported = problems
        last = self.last
        solve = {**self.solve_times.summary("solve"), **self.step_times.summary("step")}
        return diag.mpc_status(node_name, last.status if last else "waiting",
                               last.command.name if last else TrackCommand.STOP.name, st,
                               self.controller.gate.rejected, self.rejected, extra, solve)


# ================================================================================ CAN bridge


@dataclass(frozen=True)
class BridgeNodeConfig:
    """Everything can_bridge is configured with."""

    bridge: Any  # can.config.BridgeConfig
    node: BridgeNodeParams


def bridge_groups() -> dict[str, type]:
    """can_bridge's parameter groups: config/can_bridge.yaml's plus ``node``."""
    from ..can.config import BridgeParams, BusParams

    return {"bus": BusParams, "bridge": BridgeParams, "node": BridgeNodeParams}


def bridge_config_from_flat(flat: dict[str, Any]) -> BridgeNodeConfig:
    """Validate can_bridge's flat parameters (ParamError names key and range)."""
    from ..can.config import BridgeConfig

    cfg = BridgeConfig.from_flat({k: v for k, v in flat.items() if not k.startswith("node.")},
                                 "can_bridge")
    return BridgeNodeConfig(cfg, build(BridgeNodeParams, flat, "node"))


class BridgeCore:
    """``CanBridge`` behind the managed-node states unconfigured / inactive / active.

    * ``configure``: build the bridge from the parameters and open the bus (the first tick
      sends STOP with mode NO_COMMAND); a bus that cannot be opened fails the transition;
    * ``activate``: commands and e-stop are forwarded, the bridge is ticked;
    * ``deactivate``: STOP goes on the bus at once (an accepted STOP command), then ticking and
      forwarding stop; the ECU's own watchdog keeps the tracks off;
    * ``cleanup`` / ``shutdown``: a final STOP frame, the bus is closed.

    The e-stop is forwarded in every state where a bridge exists (it only ever stops).
    """

    def __init__(self, config: BridgeNodeConfig, bus_factory: Any = None) -> None:
        self.config = config
        self.bus_factory = bus_factory
        self.bridge: Any = None
        self.state = "unconfigured"
        self.last_error = ""
        self.counters: dict[str, int] = {"ignored_inactive": 0, "rejected_messages": 0,
                                         "e_stop_resets_refused": 0}
        self.rejected: dict[str, int] = {}

    def set_config(self, config: BridgeNodeConfig) -> None:
        """New parameters; bus.* and bridge.* take effect at the next configure."""
        self.config = config

    def configure(self, now_s: float) -> bool:
        """Build the bridge and open the bus; False (reason in ``last_error``) if the bus
        cannot be opened or building the bridge raises (cantools missing, DBC unreadable,
        ParamError ...): the exception never reaches rclpy, which would swallow it."""
        try:
            from ..can.bridge import CanBridge

            self.bridge = CanBridge(self.config.bridge, bus_factory=self.bus_factory)
            self.bridge.tick(now_s)
        except Exception as exc:
            broken, self.bridge = self.bridge, None
            if broken is not None:
                try:
                    broken.shutdown(now_s)
                except Exception:
                    pass
            self.state = "unconfigured"
            self.last_error = f"configure failed: {exc!r}"
            return False
        if not self.bridge.bus.up:
            self.last_error = (f"cannot open CAN bus {self.config.bridge.bus.interface}:"
                               f"{self.config.bridge.bus.channel}: "
                               f"{self.bridge.bus.last_error or 'unknown error'}")
            self.bridge.shutdown(now_s)
            self.bridge = None
            return False
        self.last_error = ""
        self.state = "inactive"
        return True

    def activate(self, now_s: float) -> bool:
        if self.bridge is None:
            return False
        self.state = "active"
        self.bridge.tick(now_s)
        return True

    def deactivate(self, now_s: float) -> bool:
        if self.bridge is not None:
            self.bridge.set_command(TrackCommand.STOP, now_s)
        self.state = "inactive" if self.bridge is not None else "unconfigured"
        return True

    def cleanup(self, now_s: float) -> bool:
        if self.bridge is not None:
            self.bridge.set_command(TrackCommand.STOP, now_s)
            self.bridge.shutdown(now_s)
        self.bridge = None
        self.state = "unconfigured"
        return True

    def reject(self, reason: str) -> None:
        self.rejected[reason] = self.rejected.get(reason, 0) + 1
        self.counters["rejected_messages"] += 1

    def on_command(self, value: object, now_s: float) -> bool:
        """A track_command value (int from std_msgs/Int8); True if the bridge accepted it."""
        if self.state != "active" or self.bridge is None:
            self.counters["ignored_inactive"] += 1
            return False
        return bool(self.bridge.set_command(value, now_s))

    def on_e_stop(self, active: bool, now_s: float) -> None:
        if self.bridge is not None:
            self.bridge.set_e_stop(bool(active), now_s)

    def on_e_stop_reset(self, now_s: float) -> bool:
        if self.bridge is None:
            return False
        ok = bool(self.bridge.reset_e_stop(now_s))
        if not ok:
            self.counters["e_stop_resets_refused"] += 1
        return ok

    def tick(self, now_s: float) -> int:
        """Tick the bridge (when active); the ECU-reported tracks (TRACKS_UNKNOWN if stale)."""
        from .conversions import TRACKS_UNKNOWN

        if self.bridge is None:
            return TRACKS_UNKNOWN
        if self.state == "active":
            self.bridge.tick(now_s)
        state = self.bridge.tracks_state
        return TRACKS_UNKNOWN if state is None else int(state)

    def diagnostics(self, node_name: str) -> diag.DiagStatus:
        if self.bridge is None:
            return diag.unconfigured_bridge_status(node_name, self.state, self.last_error)
        extra = dict(self.counters)
        extra.update({f"node_rejected.{k}": v for k, v in self.rejected.items()})
        return diag.bridge_status(node_name, self.bridge.diagnostics(), self.state, extra)


# ================================================================================ simulator


@dataclass(frozen=True)
class SimNodeConfig:
    """Everything sim_vehicle is configured with."""

    sim: SimParams
    vehicle: VehicleGeometry
    ecu: Any  # can.config.EcuParams
    node: SimNodeParams


def sim_groups() -> dict[str, type]:
    """sim_vehicle's parameter groups: config/sim_vehicle.yaml's, ``ecu`` and ``node``."""
    from ..can.config import EcuParams

    return {**SIM_GROUPS, "ecu": EcuParams, "node": SimNodeParams}


def sim_config_from_flat(flat: dict[str, Any]) -> SimNodeConfig:
    """Validate sim_vehicle's flat parameters (ParamError names key and range)."""
    from ..can.config import EcuParams

    sim = build(SimParams, flat, "sim")
    if sim.field_file and not os.path.isfile(sim.field_file):
        raise ParamError(f"sim.field_file = {sim.field_file!r} is not a file")
    return SimNodeConfig(sim, build(VehicleGeometry, flat, "vehicle"),
                         build(EcuParams, flat, "ecu"), build(SimNodeParams, flat, "node"))


class EcuActuators:
    """The emulated actuator ECU as the plant's actuators: frames from a real bridge (another
    node) arrive on the bus; ``segments`` steps the ECU through its own events on simulated
    time and reports when its relays switched."""

    def __init__(self, ecu: Any) -> None:
        self.ecu = ecu
        self._read = 0
        self._current = TrackCommand.STOP
        self._pending: deque[tuple[float, TrackCommand]] = deque()

    def segments(self, t0_s: float, t1_s: float) -> list[tuple[float, TrackCommand]]:
        ecu = self.ecu
        t_start = t0_s
        ecu.tick(t0_s)  # frames received since the last step count from t0
        while True:
            nxt = ecu.next_deadline_s()
            if nxt is None or nxt <= t0_s or nxt > t1_s:
                break
            ecu.tick(nxt)
            t0_s = nxt
        new = ecu.transitions[self._read:]
        self._read = len(ecu.transitions)
        self._pending.extend(new)
        out, self._current = drain_segments(self._pending, self._current, t_start, t1_s)
        return out

    @property
    def current(self) -> TrackCommand:
        return self._current

    def close(self) -> None:
        self.ecu.bus.close()


@dataclass
class SimObservation:
    """What the simulated sensors report at ``t_ns``."""

    t_ns: int
    pose: Pose  # true pose, core field frame
    speed_mps: float
    yaw_rate_radps: float
    detections: np.ndarray | None = None  # ideal camera: (n, 2) core vehicle frame
    image: np.ndarray | None = None  # rendered camera: BGR uint8


class SimCore:
    """The simulated harvester on a field: step it, read its sensors."""

    def __init__(self, fld: Field, config: SimNodeConfig, bus_factory: Any = None) -> None:
        self.field = fld
        self.config = config
        cfg, cond = config.sim, fld.conditions
        geo = config.vehicle
        self.plant = Plant(fld.start, geo, SlipProcess(cond.slip[0], cond.slip[1],
                                                       cond.slip_period, seed=cfg.seed + 1))
        self.step_ns = round(config.node.step_s * 1e9)
        self.t_ns = 0
        self.steps = 0
        self.tips: list[tuple[float, float]] = []
        self.commands: list[int] = []
        self.y_end = float(fld.lettuce[:, 1].max()) + cfg.end_margin_m
        self.done = False
        self.commands_received = 0
        self.caught_up_steps = 0
        if cfg.actuators == "virtual":
            from ..can.config import BusParams, EcuConfig
            from ..can.ecu_emulator import EcuEmulator

            ecu_params = config.ecu
            if cond.actuator_latency > 0.0:
                ecu_params = dataclasses.replace(ecu_params,
                                                 switching_delay_s=cond.actuator_latency)
            bus = BusParams(interface=config.node.can_interface, channel=config.node.can_channel)
            ecu = EcuEmulator(EcuConfig(bus=bus, ecu=ecu_params), bus_factory=bus_factory)
            self.actuators: Any = EcuActuators(ecu)
        else:
            self.actuators = DirectActuators(cond.actuator_latency)
        self._camera: Any = None
        self._frame = 0
        if cfg.camera == "rendered":
            from ..perception.camera_model import CameraModel
            from ..sim.camera_render import MILD, SceneRenderer, draw_conditions

            self._renderer = SceneRenderer(fld, CameraModel(), seed=cfg.seed)
            self._draw = draw_conditions
            self._ranges = MILD
            self._render_rng = np.random.default_rng([int(cfg.seed), 7])
        else:
            from ..control.geometry import CameraWindow
            from ..sim.ideal_camera import IdealCamera

            self._camera = IdealCamera(fld, geo, CameraWindow(), seed=cfg.seed)

    @property
    def t_s(self) -> float:
        return 1e-9 * self.t_ns

    @property
    def tip(self) -> tuple[float, float]:
        return tip_position(self.plant.pose, self.config.vehicle.harvest_offset_m)

    def on_command(self, command: TrackCommand) -> None:
        """A track_command (direct actuators: obeyed after the field's latency)."""
        self.commands_received += 1
        if isinstance(self.actuators, DirectActuators):
            self.actuators.send(self.t_s, command)

    def observe(self, with_camera: bool = True) -> SimObservation:
        """The sensors at the current time (call once per step, before ``advance``)."""
        pose = self.plant.pose
        tip = self.tip
        self.tips.append(tip)
        cur = getattr(self.actuators, "current", TrackCommand.STOP)
        self.commands.append(int(cur))
        geo = self.config.vehicle
        v, omega = body_rates(*track_speeds(cur, geo.v_on_mps), geo.track_gauge_m)
        if not self.done and tip[1] >= self.y_end:
            self.done = True
        obs = SimObservation(self.t_ns, pose, v, omega)
        if with_camera:
            if self._camera is not None:
                obs.detections = self._camera.observe(self.t_s, pose).points
            else:
                cond = self._draw(self._render_rng, self._ranges)
                obs.image = self._renderer.render(pose, cond, self._frame).image
                self._frame += 1
        return obs

    def advance(self) -> None:
        """Drive the plant over one step with what the actuators obeyed."""
        t0 = self.t_s
        t1_ns = self.t_ns + self.step_ns
        segs = self.actuators.segments(t0, 1e-9 * t1_ns)
        self.plant.drive(t0, segs)
        self.t_ns = t1_ns
        self.steps += 1

    def advance_to(self, steps: int, max_steps: int) -> int:
        """Advance until ``self.steps == steps``, at most ``max_steps`` steps; the number taken.

        For a real-time caller that fell behind: the states passed over are observed without
        the camera (tips and commands recorded, nothing rendered); the caller observes (and
        publishes) the state reached. Steps beyond the first count in ``caught_up_steps``.
        """
        n = 0
        while self.steps < steps and n < max(1, max_steps):
            if n:
                self.observe(False)
            self.advance()
            n += 1
        self.caught_up_steps += max(0, n - 1)
        return n

    def metrics(self) -> dict[str, Any]:
        """d_lc per head and the other run metrics (``tools.metrics.run_metrics``)."""
        tips = np.asarray(self.tips, dtype=float).reshape(-1, 2)
        return run_metrics(tips, self.field.lettuce, self.commands, [], self.steps,
                           self.steps * self.config.node.step_s, 0.0)

    def diagnostics(self, node_name: str) -> diag.DiagStatus:
        pose = self.plant.pose
        values: dict[str, Any] = {"sim_time_s": self.t_s, "steps": self.steps,
                                  "x_m": pose.x, "y_m": pose.y, "theta_rad": pose.theta,
                                  "tip_y_m": self.tip[1], "row_end_y_m": self.y_end,
                                  "commands_received": self.commands_received,
                                  "caught_up_steps": self.caught_up_steps,
                                  "actuators": self.config.sim.actuators,
                                  "camera": self.config.sim.camera}
        if isinstance(self.actuators, EcuActuators):
            ecu = self.actuators.ecu
            values.update({"ecu_state": ecu.state.name, "ecu_accepted": ecu.accepted,
                           "ecu_rejected": ecu.rejected_total,
                           "ecu_watchdog_trips": ecu.watchdog_trips,
                           "ecu_tracks": ecu.tracks.name, "bus_up": ecu.bus.up})
        if self.done:
            m = self.metrics()
            values.update({"heads_reached": m["heads_reached"],
                           "max_abs_d_lc_m": m["max_abs_d_lc"]})
        return diag.sim_status(node_name, values, self.done)

    def close(self) -> None:
        close = getattr(self.actuators, "close", None)
        if close is not None:
            close()


def load_field_for(config: SimNodeConfig) -> Field:
    """The field file if ``sim.field_file`` is set, else the built-in scenario."""
    from ..sim.config import resolve_field

    return resolve_field(config.sim)

