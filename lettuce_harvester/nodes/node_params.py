"""The nodes' own parameter groups (``node.*``) and the parameter table behind every node.

Each node declares the groups of its component (the same schema and ranges as the
``config/*.yaml`` file the CLI reads) plus one ``node`` group defined here (topics' frames,
stale timeouts, rates; defaults in ``config/nodes.yaml``). ``ParamTable`` is the pure-Python
half of ``ros_params``: it knows each parameter's spec, validates a batch of changes against
the ranges *and* the cross-field checks of the component's config (by building the candidate
configuration), and holds the current configuration. No rclpy here.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

from ..params import ParamError, ParamSpec, build, param, specs

C = TypeVar("C")

NODES_FILE = "nodes.yaml"
"""The params file (in config/) holding the ``node.*`` groups of all four nodes."""

CAMERA_READ_ONLY = ("node.log_throttle_s",)
MPC_READ_ONLY = ("node.log_throttle_s",)
BRIDGE_READ_ONLY = ("node.autostart",)
"""Parameters each node reads only at start-up, declared read-only (a later set is refused;
params files and launch still set them). sim_vehicle builds its world once: all of its
parameters are read-only. ``node.log_throttle_s`` cannot change at run time because rclpy's
logger refuses a different ``throttle_duration_sec`` at a call site it has seen."""


@dataclass(frozen=True)
class CameraNodeParams:
    """camera_node: what the adapter around ``LettuceDetector`` does."""

    frame_id: str = param("base_link", "frame of lettuce/detections (REP-103 vehicle frame), "
                          "parent of the camera's static transform")
    image_transport: str = param("raw", "raw: subscribe camera/image_raw (sensor_msgs/Image); "
                                 "compressed: camera/image_raw/compressed "
                                 "(sensor_msgs/CompressedImage, jpeg or png)",
                                 choices=("raw", "compressed"))
    publish_tf: bool = param(True, "broadcast the mounting (mounting.*) as static transforms "
                             "frame_id -> camera_frame -> optical_frame on /tf_static")
    camera_frame: str = param("camera_link", "camera body frame (x along the optical axis, "
                              "y left, z up)")
    optical_frame: str = param("camera_optical_frame", "camera optical frame (x right, y down, "
                               "z along the optical axis), the frame images are in")
    publish_debug_image: bool = param(True, "publish lettuce/debug_image (only while someone "
                                      "subscribes)")
    use_camera_info: bool = param(False, "take the intrinsics from camera/camera_info instead "
                                  "of the intrinsics.* parameters (mounting stays)")
    diagnostics_period_s: float = param(1.0, "diagnostics publication period, s", 0.05, 60.0)
    log_throttle_s: float = param(5.0, "at most one warning per kind per this many seconds, s",
                                  0.1, 3600.0)


@dataclass(frozen=True)
class MpcNodeParams:
    """mpc_controller: inputs, staleness and outputs of the adapter around ``RowController``."""

    base_frame: str = param("base_link", "frame lettuce/detections must be in")
    odom_frame: str = param("odom", "frame odom and the published paths are in")
    odom_timeout_s: float = param(0.25, "odometry older than this -> STOP (stale_odom), s",
                                  0.01, 10.0)
    detections_timeout_s: float = param(0.5, "no lettuce/detections message for this long -> "
                                        "STOP (stale_detections), s", 0.01, 10.0)
    max_future_s: float = param(0.1, "inputs stamped further than this in the future are "
                                "refused (clock mismatch), s", 0.0, 10.0)
    clock_jump_s: float = param(1.0, "ROS time running ahead of the monotonic clock by more "
                                "than this between two callbacks is a forward jump (any step "
                                "back is a backward jump): STOP until inputs stamped after it "
                                "arrive, s", 0.05, 60.0)
    extrapolate_odom: bool = param(True, "predict the odometry pose forward to the control "
                                   "time with the commands sent (nominal kinematics)")
    publish_paths: bool = param(True, "publish mpc/reference_path and mpc/predicted_path")
    publish_heads: bool = param(True, "publish mpc/heads (MarkerArray: accepted heads, heads "
                                "refused by the row gate, the target) every control period")
    publish_odom_tf: bool = param(False, "broadcast odom -> base_link on /tf from each odom "
                                  "message (off: the odometry source usually does it)")
    publish_harvest_unit_tf: bool = param(True, "broadcast the static base_link -> "
                                          "harvest_unit (the tip, vehicle.harvest_offset_m "
                                          "ahead) on /tf_static")
    harvest_unit_frame: str = param("harvest_unit", "frame of the harvest unit tip")
    harvest_log_file: str = param("", "JSON Lines file, one record per head the harvest unit "
                                  "passes (id, position, estimated d_lc, time, status); "
                                  "appended to; empty: no file (diagnostics still count)")
    harvest_tolerance_m: float = param(0.01, "a passed head with |estimated d_lc| above this "
                                       "is logged as off_centre, m", 0.0, 1.0)
    diagnostics_period_s: float = param(1.0, "diagnostics publication period, s", 0.05, 60.0)
    log_throttle_s: float = param(5.0, "at most one warning per kind per this many seconds, s",
                                  0.1, 3600.0)


@dataclass(frozen=True)
class BridgeNodeParams:
    """can_bridge: life cycle and timing of the adapter around ``CanBridge``."""

    autostart: bool = param(True, "configure and activate at start-up (no lifecycle manager "
                            "needed); false: wait for lifecycle transitions")
    tick_period_s: float = param(0.01, "period of the timer that ticks the bridge core "
                                 "(receive, watchdog, cyclic frames), s", 0.001, 1.0)
    state_period_s: float = param(0.04, "tracks/state publication period, s", 0.005, 10.0)
    clock_jump_s: float = param(1.0, "ROS time running ahead of the monotonic clock by more "
                                "than this between two ticks is a forward jump (any step back "
                                "is a backward jump): STOP until a command received after it, s",
                                0.05, 60.0)
    diagnostics_period_s: float = param(1.0, "diagnostics publication period, s", 0.05, 60.0)


@dataclass(frozen=True)
class SimNodeParams:
    """sim_vehicle: stepping, clock and the bus of the emulated actuator ECU."""

    step_s: float = param(0.04, "simulation step (odometry and camera period), s",
                          0.001, 1.0)
    real_time_factor: float = param(1.0, "simulated seconds per wall second (needs "
                                    "publish_clock and use_sim_time on the other nodes when "
                                    "not 1)", 0.01, 1000.0)
    publish_clock: bool = param(False, "publish /clock (rosgraph_msgs/Clock) from the "
                                "simulated time, starting at 0")
    lockstep: bool = param(False, "after the first track_command, advance only when the "
                           "controller's command for the current step has arrived (or after "
                           "lockstep_timeout_s): deterministic faster-than-real-time runs")
    lockstep_timeout_s: float = param(1.0, "longest wall time to wait for the controller in "
                                      "lockstep, s", 0.001, 60.0)
    can_interface: str = param("virtual", "python-can interface of the emulated ECU with "
                               "sim.actuators = virtual (virtual: same process only; "
                               "remote: across processes through can_hub on loopback; "
                               "socketcan: vcan0)")
    can_channel: str = param("harvester", "python-can channel of the emulated ECU")
    camera_every_n_steps: int = param(1, "publish a camera frame (or detections) every n "
                                      "steps", 1, 1000)
    truth_period_s: float = param(1.0, "sim/lettuce_truth publication period (wall), s",
                                  0.1, 60.0)
    diagnostics_period_s: float = param(1.0, "diagnostics publication period (wall), s",
                                        0.05, 60.0)
    odom_frame: str = param("odom", "frame of odom, the truth markers")
    base_frame: str = param("base_link", "child frame of odom, frame of ideal detections")
    camera_frame: str = param("camera_optical_frame", "frame of camera/image_raw (the "
                              "optical frame camera_node broadcasts)")
    publish_tf: bool = param(True, "broadcast odom_frame -> base_frame on /tf from the true "
                             "pose, with each odom message")


class ParamTable(Generic[C]):
    """Specs, validation and the current value of a node's parameters.

    ``groups`` maps prefixes to parameter dataclasses; ``make(flat)`` builds the node's
    configuration object from the flat dotted values and raises ParamError for a bad
    combination (the components' cross-field checks). Names outside the groups (e.g.
    ``use_sim_time``) are not this table's business and always pass.
    """

    def __init__(self, groups: Mapping[str, type], make: Callable[[Mapping[str, Any]], C],
                 initial: Mapping[str, Any] | None = None) -> None:
        self.groups = dict(groups)
        self.make = make
        self.specs: dict[str, ParamSpec] = {
            s.name: s for prefix, cls in self.groups.items() for s in specs(cls, prefix)}
        self.values: dict[str, Any] = {n: s.default for n, s in self.specs.items()}
        if initial:
            self.values.update({k: v for k, v in initial.items() if k in self.specs})
        self.config: C = self.make(self.values)

    def check(self, changes: Mapping[str, Any]) -> tuple[bool, str, C | None]:
        """Validate ``changes`` (name -> value) on top of the current values.

        Returns (ok, reason, candidate configuration). The reason names the parameter, the
        value and the allowed range, e.g. ``mpc.horizon_steps = 0 is out of range; expected in
        [1, 30] (...)``.
        """
        mine = {k: v for k, v in changes.items() if k in self.specs}
        if not mine:
            return True, "", None
        merged = dict(self.values)
        try:
            for name, value in mine.items():
                merged[name] = self.specs[name].validate(value)
            return True, "", self.make(merged)
        except ParamError as exc:
            return False, str(exc), None

    def commit(self, changes: Mapping[str, Any]) -> C | None:
        """Store already checked ``changes``; return the new configuration (None: none of
        ours changed)."""
        mine = {k: self.specs[k].validate(v) for k, v in changes.items() if k in self.specs}
        if not mine:
            return None
        self.values.update(mine)
        self.config = self.make(self.values)
        return self.config


def group_builder(groups: Mapping[str, type], result: Callable[..., C]) -> Callable[
        [Mapping[str, Any]], C]:
    """``make`` for ParamTable: build each group's dataclass and pass them to ``result`` as
    keyword arguments named after the prefixes."""
    def make(flat: Mapping[str, Any]) -> C:
        return result(**{p: build(cls, flat, p) for p, cls in groups.items()})
    return make


def descriptor_info(spec: ParamSpec) -> dict[str, Any]:
    """What a ParameterDescriptor says about ``spec``: description (with the range),
    additional constraints, and a numeric range for scalar int / float parameters.

    ``range`` is ``("float" | "int", lo, hi)`` or None (strings, bools, lists, open ranges).
    """
    rng: tuple[str, float, float] | None = None
    if spec.kind in (int, float) and spec.lo is not None and spec.hi is not None:
        rng = ("int" if spec.kind is int else "float", spec.lo, spec.hi)
    return {"description": f"{spec.description} ({spec.range_text()})",
            "additional_constraints": spec.range_text(), "range": rng}

