"""mpc_controller: detections + odometry -> discrete track command every control period.

Interface (frames and units: ``nodes.conversions``; full table: docs/ros_interface.md):

* subscribes ``lettuce/detections`` (geometry_msgs/PoseArray, base_link, sensor-data QoS) and
  ``odom`` (nav_msgs/Odometry, odom frame, sensor-data QoS: matches reliable and best-effort
  publishers);
* publishes ``track_command`` (std_msgs/Int8: 0 STOP, 1 LEFT, 2 STRAIGHT, 3 RIGHT; reliable,
  depth 10) once per ``mpc.control_period_s`` on the node's clock (``/clock`` with
  use_sim_time), ``mpc/reference_path`` and ``mpc/predicted_path`` (nav_msgs/Path, odom frame,
  the vehicle centre over the horizon), ``mpc/heads`` (visualization_msgs/MarkerArray, odom:
  accepted heads, heads the row gate refused, the target; every period) and ``diagnostics``
  every ``node.diagnostics_period_s`` (with the harvest log's count, mean and max |d_lc|);
* TF: static ``base_link -> harvest_unit`` (the tip); ``odom -> base_link`` from each odom
  message only with ``node.publish_odom_tf`` (off: the odometry source usually broadcasts it);
* the harvest log: one JSON line per head the tip passes to ``node.harvest_log_file``.

The work is ``mpc_core.MpcCore`` (``RowController`` plus the stale-input rules: STOP on missing or
stale odometry or detections, never a held turn). A malformed message (wrong frame, NaN pose,
non-unit quaternion, future stamp) is counted per reason, logged throttled, and dropped.
Parameter changes are validated on set and swapped in at the start of the next period; a new
``mpc.control_period_s`` re-creates the timer. ``node.log_throttle_s`` is read-only
(start-up only: rclpy's logger refuses a changed throttle at a call site it has seen).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseArray
from nav_msgs.msg import Odometry, Path
from rclpy.node import Node
from std_msgs.msg import Int8
from tf2_ros import TransformBroadcaster
from visualization_msgs.msg import MarkerArray

from . import conversions as cv
from .mpc_core import MpcCore, MpcNodeConfig, mpc_config_from_flat, mpc_groups
from .node_params import MPC_READ_ONLY, ParamTable
from .ros_common import (
    COMMAND_QOS,
    DEFAULT_QOS,
    SENSOR_QOS,
    RclpyFactory,
    StaticFrames,
    mono_s,
    now_s,
    run,
    watch_clock_jumps,
)
from .ros_params import NodeParameters

NODE_NAME = "mpc_controller"


class MpcControllerNode(Node):
    """The row controller as a ROS 2 node; ``node_kwargs`` go to ``rclpy.node.Node``."""

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__(NODE_NAME, **node_kwargs)
        self.factory = RclpyFactory()
        self._pending: MpcNodeConfig | None = None
        self.params = NodeParameters(self, ParamTable(mpc_groups(), mpc_config_from_flat),
                                     self._stage, read_only=MPC_READ_ONLY)
        config = self.params.declare()
        self.core = MpcCore(config)
        self._throttle_s = config.node.log_throttle_s
        self.cmd_pub = self.create_publisher(Int8, "track_command", COMMAND_QOS)
        self.ref_pub = self.create_publisher(Path, "mpc/reference_path", DEFAULT_QOS)
        self.pred_pub = self.create_publisher(Path, "mpc/predicted_path", DEFAULT_QOS)
        self.heads_pub = self.create_publisher(MarkerArray, "mpc/heads", DEFAULT_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, "diagnostics", DEFAULT_QOS)
        self._tf = TransformBroadcaster(self)
        self._static_tf = StaticFrames(self)
        self._static_sent: tuple[Any, ...] | None = None
        self._send_static_tf()
        self._heads_shown = False
        self.create_subscription(PoseArray, "lettuce/detections", self._on_detections,
                                 SENSOR_QOS)
        self.create_subscription(Odometry, "odom", self._on_odom, SENSOR_QOS)
        self._period_s = config.controller.mpc.control_period_s
        self._timer = self.create_timer(self._period_s, self._on_timer)
        self._diag_period_s = config.node.diagnostics_period_s
        self._diag_timer = self.create_timer(self._diag_period_s, self._on_diagnostics)
        self._jumps_logged = 0
        self._jump_handle = watch_clock_jumps(self, config.node.clock_jump_s,
                                              self._on_clock_jump)
        self.get_logger().info(
            f"controlling every {self._period_s * 1e3:.0f} ms "
            f"({config.controller.mpc.policy}/{config.controller.mpc.solver}); STOP until "
            "odometry and detections arrive")

    # -- parameters ------------------------------------------------------------------------
    def _stage(self, config: MpcNodeConfig) -> None:
        """Post-set: keep the new configuration for the start of the next period."""
        self._pending = config

    def _send_static_tf(self) -> None:
        """base_link -> harvest_unit (static), again when the offset or a frame changes."""
        cfg = self.core.config
        key = (cfg.node.publish_harvest_unit_tf, cfg.node.base_frame,
               cfg.node.harvest_unit_frame, cfg.controller.vehicle.harvest_offset_m)
        if not cfg.node.publish_harvest_unit_tf or key == self._static_sent:
            return
        self._static_sent = key
        tf = cv.harvest_unit_transform(cfg.controller.vehicle.harvest_offset_m,
                                       cfg.node.base_frame, cfg.node.harvest_unit_frame)
        self._static_tf.send([cv.transform_stamped(self.factory, tf,
                                                   self.get_clock().now().to_msg())])

    def _apply_pending(self) -> None:
        config, self._pending = self._pending, None
        if config is None:
            return
        self.core.set_config(config)
        self._send_static_tf()
        period = config.controller.mpc.control_period_s
        if period != self._period_s:
            self.destroy_timer(self._timer)
            self._period_s = period
            self._timer = self.create_timer(period, self._on_timer)
        if config.node.diagnostics_period_s != self._diag_period_s:
            self.destroy_timer(self._diag_timer)
            self._diag_period_s = config.node.diagnostics_period_s
            self._diag_timer = self.create_timer(self._diag_period_s, self._on_diagnostics)

    # -- inputs ----------------------------------------------------------------------------
    def _on_detections(self, msg: PoseArray) -> None:
        try:
            stamp, pts = cv.pose_array_to_points(msg, self.core.config.node.base_frame)
        except cv.ConversionError as exc:
            self.core.reject(f"detections_{exc.reason}")
            self.get_logger().warning(f"dropped lettuce/detections: {exc}",
                                      throttle_duration_sec=self._throttle_s)
            return
        now = now_s(self)
        if not self.core.on_detections(stamp, pts, now, mono_s()):
            self.get_logger().warning(
                f"dropped lettuce/detections stamped {stamp:.3f} s at ROS time {now:.3f} s: "
                f"{self.core.last_rejection} (check the clocks / use_sim_time)",
                throttle_duration_sec=self._throttle_s)

    def _on_odom(self, msg: Odometry) -> None:
        try:
            stamp, pose = cv.odometry_to_pose(msg, self.core.config.node.odom_frame)
        except cv.ConversionError as exc:
            self.core.reject(f"odom_{exc.reason}")
            self.get_logger().warning(f"dropped odom: {exc}",
                                      throttle_duration_sec=self._throttle_s)
            return
        now = now_s(self)
        if not self.core.on_odom(stamp, pose, now, mono_s()):
            self.get_logger().warning(
                f"dropped odom stamped {stamp:.3f} s at ROS time {now:.3f} s: "
                f"{self.core.last_rejection} (check the clocks / use_sim_time)",
                throttle_duration_sec=self._throttle_s)
            return
        if self.core.config.node.publish_odom_tf:
            self._tf.sendTransform(cv.odometry_to_transform(self.factory, msg))

    def _on_clock_jump(self, now: float, mono: float) -> None:
        self.core.on_clock_jump(now, mono)

    # -- outputs ---------------------------------------------------------------------------
    def _on_timer(self) -> None:
        self._apply_pending()
        step = self.core.step(now_s(self), mono_s())
        if self.core.counters["clock_jumps"] != self._jumps_logged:  # from any callback
            self._jumps_logged = self.core.counters["clock_jumps"]
            self.get_logger().warning(f"ROS time jumped (now {step.t_s:.3f} s): STOP until "
                                      "odometry and detections stamped after the jump arrive")
        self.cmd_pub.publish(cv.command_to_int8(self.factory, step.command))
        if step.status.startswith("stale") or step.status == "clock_jump":
            self.get_logger().warning(f"{step.status}: sending STOP",
                                      throttle_duration_sec=self._throttle_s)
        if self.core.config.node.publish_paths and step.reference is not None:
            frame = self.core.config.node.odom_frame
            self.ref_pub.publish(cv.path_msg(self.factory, step.reference, step.t_s,
                                             step.path_dt_s, frame))
            self.pred_pub.publish(cv.path_msg(self.factory, step.predicted, step.t_s,
                                              step.path_dt_s, frame))
        if self.core.config.node.publish_heads:
            self._publish_heads(step)
        for rec in step.harvested:
            self.get_logger().info(
                f"head {rec.head_id} passed: estimated d_lc {1e3 * rec.d_lc_m:+.1f} mm "
                f"({rec.status}); {self.core.harvest.summary.count} heads, max |d_lc| "
                f"{1e3 * self.core.harvest.summary.max_abs_m:.1f} mm")

    def _publish_heads(self, step: Any) -> None:
        """mpc/heads every period while the controller runs; once cleared when it stops."""
        if step.output is None:
            if not self._heads_shown:
                return
            self._heads_shown = False
            empty = np.zeros((0, 2))
            self.heads_pub.publish(cv.heads_markers(self.factory, empty, empty, None,
                                                    step.t_s,
                                                    self.core.config.node.odom_frame))
            return
        self._heads_shown = True
        refused = step.refused if step.refused is not None else np.zeros((0, 2))
        self.heads_pub.publish(cv.heads_markers(self.factory, step.heads, refused, step.target,
                                                step.t_s, self.core.config.node.odom_frame))

    def _on_diagnostics(self) -> None:
        status = self.core.diagnostics(self.get_name())
        self.diag_pub.publish(cv.diagnostic_array(self.factory, now_s(self), [status]))


def main(args: list[str] | None = None) -> None:
    """``ros2 run lettuce_harvester mpc_controller [--ros-args --params-file ...]``."""
    run(MpcControllerNode, args, on_exit=lambda n: n.core.close())


if __name__ == "__main__":
    main()
