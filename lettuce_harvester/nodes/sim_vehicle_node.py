"""sim_vehicle: the simulated harvester standing in for the hardware.

* The true vehicle: ``Plant`` with the field's slip, started at the field's start pose; the
  field is ``sim.field_file`` (a field YAML) or the built-in ``sim.scenario``.
* Actuators: ``sim.actuators`` = ``virtual``: the actuator-ECU emulator on the CAN bus
  ``node.can_interface`` / ``node.can_channel`` (``virtual`` when can_bridge runs in the same
  process, ``remote`` through can_hub across processes, ``socketcan`` on vcan0) and can_bridge
  drives it;
  ``direct``: ``track_command`` is obeyed after the field's actuator latency (no CAN).
* Sensors every ``node.step_s`` of simulated time: ``odom`` (nav_msgs/Odometry, exact pose,
  REP-103, reliable depth 10) with the same pose on ``/tf`` (``odom -> base_link``,
  ``node.publish_tf``), and ``sim.camera`` = ``rendered``: ``camera/image_raw``
  (sensor_msgs/Image bgr8, frame ``camera_optical_frame``, sensor-data QoS) rendered
  through the default camera model (config/camera.yaml's values), or ``ideal``:
  ``lettuce/detections`` directly (every head and weed in the camera window plus the field's
  noise); ``sim/lettuce_truth`` (visualization_msgs/MarkerArray, transient local);
  ``diagnostics``.
* Time: ``node.publish_clock`` publishes ``/clock`` from 0 (run the other nodes with
  use_sim_time); ``node.real_time_factor`` sets simulated seconds per wall second;
  ``node.lockstep`` paces the simulation to the controller (one step per track_command after
  the first, ``node.lockstep_timeout_s`` at most) for deterministic faster-than-real-time runs.
  Without /clock the stamps follow the node's clock and the factor is 1.

The stepping timer runs on a steady clock, so it is independent of /clock. Without /clock
(real-time mode, no lockstep) the simulation is tied to the wall clock: rcl timers skip the
periods they miss, so each tick advances as many steps as are due since start-up (at most
``MAX_CATCH_UP_STEPS`` per tick; the states passed over are simulated but not published) and
then publishes the latest state, so once caught up the stamps are at most a step behind the
wall clock (never ahead) and mpc_controller does not see stale odometry. Every parameter is
read-only: the world is built once at start-up (params files and launch still set them).
When the tip
passes the last head plus ``sim.end_margin_m`` the run is logged (d_lc per head) and the
vehicle keeps obeying its actuators (the controller stops at the end of the row).
"""

from __future__ import annotations

import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseArray
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Image
from std_msgs.msg import Int8
from tf2_ros import TransformBroadcaster
from visualization_msgs.msg import MarkerArray

from ..control.commands import TrackCommand
from . import conversions as cv
from .node_params import ParamTable
from .ros_common import (
    COMMAND_QOS,
    DEFAULT_QOS,
    LATCHED_QOS,
    SENSOR_QOS,
    RclpyFactory,
    now_s,
    run,
    steady_clock,
)
from .ros_params import NodeParameters
from .sim_core import SimCore, SimNodeConfig, load_field_for, sim_config_from_flat, sim_groups

NODE_NAME = "sim_vehicle"

MAX_CATCH_UP_STEPS = 50
"""Most simulation steps one real-time tick advances when the node fell behind."""


class SimVehicleNode(Node):
    """The simulator as a ROS 2 node; ``bus_factory`` (tests) replaces ``can.Bus``."""

    def __init__(self, bus_factory: Any = None, **node_kwargs: Any) -> None:
        super().__init__(NODE_NAME, **node_kwargs)
        self.factory = RclpyFactory()
        self.params = NodeParameters(self, ParamTable(sim_groups(), sim_config_from_flat),
                                     self._apply, read_only=True)
        config = self.params.declare()
        self.config = config
        self.field = load_field_for(config)
        self.core = SimCore(self.field, config, bus_factory)
        node = config.node
        self._t0_ns = 0 if node.publish_clock else self.get_clock().now().nanoseconds
        self._t0_mono = time.monotonic()  # the wall instant of the stamp _t0_ns
        self._realtime = not node.publish_clock and not node.lockstep
        self.odom_pub = self.create_publisher(Odometry, "odom", DEFAULT_QOS)
        self.image_pub = self.create_publisher(Image, "camera/image_raw", SENSOR_QOS)
        self.det_pub = self.create_publisher(PoseArray, "lettuce/detections", SENSOR_QOS)
        self.truth_pub = self.create_publisher(MarkerArray, "sim/lettuce_truth", LATCHED_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, "diagnostics", DEFAULT_QOS)
        self._tf = TransformBroadcaster(self) if node.publish_tf else None
        self.clock_pub = (self.create_publisher(Clock, "/clock", DEFAULT_QOS)
                          if node.publish_clock else None)
        self.create_subscription(Int8, "track_command", self._on_command, COMMAND_QOS)
        self._commands_seen = 0
        self._commands_at_step = 0
        self._ready_since: float | None = None
        self._waiting_since = time.monotonic()
        self._first = True
        self._logged_done = False
        rtf = node.real_time_factor if node.publish_clock else 1.0
        period = node.step_s / rtf
        if node.lockstep:
            period = min(period, 0.002)
        steady = steady_clock()
        self._timer = self.create_timer(period, self._on_timer, clock=steady)
        self._truth_timer = self.create_timer(node.truth_period_s, self._publish_truth,
                                              clock=steady)
        self._diag_timer = self.create_timer(node.diagnostics_period_s, self._on_diagnostics,
                                             clock=steady)
        self._publish_truth()
        self.get_logger().info(
            f"field {self.field.name!r}: {len(self.field.lettuce)} heads, start "
            f"{tuple(round(v, 3) for v in self.field.start)}; camera {config.sim.camera}, "
            f"actuators {config.sim.actuators}"
            + (f" on {node.can_interface}:{node.can_channel}"
               if config.sim.actuators == "virtual" else ""))

    def _apply(self, config: SimNodeConfig) -> None:
        """Post-set: never called, every parameter is read-only (the world is built once)."""
        self.get_logger().info("simulator parameters changed: restart sim_vehicle to apply")

    # -- inputs ----------------------------------------------------------------------------
    def _on_command(self, msg: Int8) -> None:
        self._commands_seen += 1
        try:
            cmd = cv.int8_to_command(msg)
        except cv.ConversionError as exc:
            self.get_logger().warning(f"ignored track_command: {exc}", throttle_duration_sec=5.0)
            cmd = TrackCommand.STOP
        self.core.on_command(cmd)

    # -- stepping --------------------------------------------------------------------------
    def _lockstep_hold(self) -> bool:
        """True while the controller's command for the current step is still due."""
        if not self.config.node.lockstep or self._commands_seen == 0:
            return False
        now = time.monotonic()
        if self._commands_seen > self._commands_at_step:
            if self._ready_since is None:  # seen now: let the bridge's callback run first
                self._ready_since = now
                return True
            return False
        return now - self._waiting_since < self.config.node.lockstep_timeout_s

    def _due_steps(self) -> int:
        """Real time: the steps due since start-up (stamp t0 + steps * step_s <= wall)."""
        return int((time.monotonic() - self._t0_mono) / self.config.node.step_s)

    def _on_timer(self) -> None:
        if self._lockstep_hold():
            return
        node = self.config.node
        before = self.core.steps
        if self._first:
            self._first = False
            with_camera = True
        else:
            target = before + 1
            if self._realtime:
                target = self._due_steps()
                if target <= before:  # early tick: nothing new to publish yet
                    return
            self.core.advance_to(target, MAX_CATCH_UP_STEPS)
            if self.core.steps < target:
                self.get_logger().warning(
                    f"simulation {target - self.core.steps} steps behind the wall clock "
                    f"(at most {MAX_CATCH_UP_STEPS} per tick); catching up",
                    throttle_duration_sec=5.0)
            # a camera frame if a camera step was reached or passed over since the last tick
            n = node.camera_every_n_steps
            with_camera = self.core.steps // n != before // n
        self._commands_at_step = self._commands_seen
        self._ready_since = None
        self._waiting_since = time.monotonic()
        obs = self.core.observe(with_camera)
        t_ns = self._t0_ns + obs.t_ns
        stamp = cv.ns_to_stamp(self.factory, t_ns)
        odom = cv.pose_to_odometry(self.factory, obs.pose, stamp, obs.speed_mps,
                                   obs.yaw_rate_radps, node.odom_frame, node.base_frame)
        self.odom_pub.publish(odom)
        if self._tf is not None:
            self._tf.sendTransform(cv.odometry_to_transform(self.factory, odom))
        if obs.detections is not None:
            self.det_pub.publish(cv.detections_to_pose_array(self.factory, obs.detections,
                                                             stamp, node.base_frame))
        if obs.image is not None:
            self.image_pub.publish(cv.array_to_image(self.factory, obs.image, "bgr8", stamp,
                                                     node.camera_frame))
        if self.clock_pub is not None:  # last: the others see this step's data first
            self.clock_pub.publish(cv.clock_msg(self.factory, t_ns))
        if self.core.done and not self._logged_done:
            self._logged_done = True
            m = self.core.metrics()
            worst = m["max_abs_d_lc"]
            self.get_logger().info(
                f"row complete after {self.core.t_s:.1f} s: {m['heads_reached']}/{m['heads']} "
                f"heads reached, max |d_lc| = "
                f"{'n/a' if worst is None else f'{1e3 * worst:.1f} mm'}")

    def _publish_truth(self) -> None:
        t = (self._t0_ns + self.core.t_ns) * 1e-9
        self.truth_pub.publish(cv.truth_markers(self.factory, self.field.lettuce,
                                                self.field.weeds, t,
                                                self.config.node.odom_frame))

    def _on_diagnostics(self) -> None:
        status = self.core.diagnostics(self.get_name())
        t = (self._t0_ns + self.core.t_ns) * 1e-9 if self.clock_pub is not None else now_s(self)
        self.diag_pub.publish(cv.diagnostic_array(self.factory, t, [status]))

    def close(self) -> None:
        """Close the ECU's bus."""
        self.core.close()


def main(args: list[str] | None = None) -> None:
    """``ros2 run lettuce_harvester sim_vehicle [--ros-args --params-file ...]``."""
    run(SimVehicleNode, args, on_exit=lambda n: n.close())


if __name__ == "__main__":
    main()
