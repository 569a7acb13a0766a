"""The four rclpy nodes on ROS 2 Jazzy: start, declare, refuse, run the loop (needs rclpy).

Each test class gets its own ``rclpy.context.Context`` (``rclpy.init(context=ctx)``), every
node is created with ``context=ctx``, and everything spins in one SingleThreadedExecutor with
``spin_once`` loops bounded by wall-clock deadlines (generous: CI machines are slow).
CAN runs on python-can virtual buses with per-test channels (same process).
"""

from __future__ import annotations

import time
import uuid
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from lettuce_harvester.control.commands import TrackCommand
from lettuce_harvester.control.geometry import Pose
from lettuce_harvester.nodes import conversions as cv
from lettuce_harvester.sim.field import Field, save_field

rclpy = pytest.importorskip("rclpy", reason="rclpy not installed: ROS 2 Jazzy tests run on a "
                            "ROS machine")

if rclpy is not None:  # ROS imports after the skip above (present wherever rclpy is)
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseArray
    from nav_msgs.msg import Odometry
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.lifecycle import TransitionCallbackReturn
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from ros_helpers import params, spin_until
    from sensor_msgs.msg import Image, PointCloud2
    from std_msgs.msg import Bool, Empty, Int8

    from lettuce_harvester.nodes.camera_node import CameraNode
    from lettuce_harvester.nodes.can_bridge_node import CanBridgeNode
    from lettuce_harvester.nodes.mpc_node import MpcControllerNode
    from lettuce_harvester.nodes.ros_common import (
        COMMAND_QOS,
        E_STOP_QOS,
        SENSOR_QOS,
        RclpyFactory,
    )
    from lettuce_harvester.nodes.sim_vehicle_node import SimVehicleNode

F = RclpyFactory()


class Probe:
    """A helper node that records what arrives on some topics."""

    def __init__(self, ctx: Context, name: str = "probe") -> None:
        self.node = Node(name, context=ctx)
        self.got: dict[str, list[Any]] = {}

    def listen(self, msg_type: type, topic: str, qos: Any) -> list[Any]:
        box: list[Any] = []
        self.got[topic] = box
        self.node.create_subscription(msg_type, topic, box.append, qos)
        return box


# ============================================================================ parameters


@pytest.mark.usefixtures("ctx")
class TestNodesDeclareAndRefuse:
    def _make(self, ctx: Context, kind: str) -> Node:
        channel = f"t-{uuid.uuid4().hex}"
        if kind == "camera":
            return CameraNode(context=ctx)
        if kind == "mpc":
            return MpcControllerNode(context=ctx)
        if kind == "bridge":
            return CanBridgeNode(context=ctx, parameter_overrides=params(
                bus__interface="virtual", bus__channel=channel))
        return SimVehicleNode(context=ctx, parameter_overrides=params(
            sim__actuators="virtual", node__can_channel=channel))

    @pytest.mark.parametrize("kind,name,bad,range_text", [
        ("camera", "detector.min_confidence", 2.0, "1.0"),
        ("camera", "node.diagnostics_period_s", 0.0, "0.05"),
        ("mpc", "mpc.horizon_steps", 0, "30"),
        ("mpc", "node.odom_timeout_s", 100.0, "10.0"),
        ("bridge", "bridge.period_s", 5.0, "1.0"),
        ("sim", "node.step_s", 0.0, "0.001"),
    ])
    def test_declares_and_refuses_out_of_range(self, ctx: Context, kind: str, name: str,
                                               bad: Any, range_text: str) -> None:
        node = self._make(ctx, kind)
        try:
            assert node.has_parameter(name)
            for spec in node.params.table.specs.values():
                assert node.has_parameter(spec.name), spec.name
            d = node.describe_parameter(name)
            assert d.description and d.additional_constraints
            assert d.floating_point_range or d.integer_range
            assert range_text in d.additional_constraints
            result = node.set_parameters([Parameter(name, value=bad)])[0]
            assert not result.successful
            if d.read_only:  # start-up only (all of sim_vehicle's): refused as read-only
                assert "read-only" in result.reason, result.reason
            else:
                assert range_text in result.reason, result.reason
        finally:
            close = getattr(node, "close", None)
            if close is not None:
                close()
            node.destroy_node()

    def test_read_only_parameters_are_range_checked_at_start_up(self, ctx: Context) -> None:
        """A read-only parameter cannot be set later, so its range is checked when the node
        starts: a bad value in the params file is refused with the range."""
        with pytest.raises(Exception, match=r"node\.step_s.*0\.001"):
            SimVehicleNode(context=ctx, parameter_overrides=params(node__step_s=0.0))

    def test_choice_list_and_cross_field_checks_name_the_range(self, ctx: Context) -> None:
        node = MpcControllerNode(context=ctx)
        try:
            r = node.set_parameters([Parameter("mpc.solver", value="magic")])[0]
            assert not r.successful and "'sphere'" in r.reason
            r = node.set_parameters([Parameter("mpc.q", value=[1.0, 2.0, 3.0])])[0]
            assert not r.successful and "list of 2" in r.reason
            r = node.set_parameters([Parameter("mpc.q", value=[1.0, -2.0])])[0]
            assert not r.successful and "[0.0, 1000000.0]" in r.reason
            r = node.set_parameters_atomically([Parameter("window.offset_m", value=-1.0),
                                                Parameter("window.length_m", value=0.5)])
            assert not r.successful and "window" in r.reason
            assert node.get_parameter("mpc.solver").value == "sphere"
        finally:
            node.destroy_node()

    def test_live_change_is_applied_at_the_next_period(self, ctx: Context) -> None:
        node = MpcControllerNode(context=ctx)
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(node)
        try:
            r = node.set_parameters([Parameter("mpc.horizon_steps", value=8),
                                     Parameter("mpc.switch_penalty", value=0.5)])
            assert all(x.successful for x in r)
            assert spin_until(executor, lambda: node.core.config.controller.mpc.horizon_steps
                              == 8, 5.0)
            assert node.core.config.controller.mpc.switch_penalty == 0.5
            # no odometry or detections here: every period is a "waiting" one (no
            # RowController.step), so count those periods
            n0 = node.core.counters["waiting_periods"]
            missed0 = node.core.counters["missed_periods"]
            r = node.set_parameters([Parameter("mpc.control_period_s", value=0.02)])[0]
            assert r.successful
            assert spin_until(executor, lambda: node.core.counters["waiting_periods"] > n0 + 20,
                              5.0)
            assert node._timer.timer_period_ns == 20_000_000
            assert node.core.counters["missed_periods"] - missed0 < 5
        finally:
            executor.shutdown()
            node.destroy_node()

    def test_start_up_only_parameters_are_read_only(self, ctx: Context) -> None:
        sim = self._make(ctx, "sim")
        try:
            # declaring still applies launch / params-file values of read-only parameters
            assert sim.get_parameter("sim.actuators").value == "virtual"
            assert sim.describe_parameter("node.step_s").read_only
            for name, value in (("node.step_s", 0.02), ("sim.camera", "rendered")):
                r = sim.set_parameters([Parameter(name, value=value)])[0]
                assert not r.successful and "read-only" in r.reason, r.reason
            assert sim.get_parameter("node.step_s").value == 0.04
        finally:
            sim.close()
            sim.destroy_node()
        for node in (CameraNode(context=ctx), MpcControllerNode(context=ctx)):
            try:
                r = node.set_parameters([Parameter("node.log_throttle_s", value=1.0)])[0]
                assert not r.successful and "read-only" in r.reason, r.reason
            finally:
                node.destroy_node()

    def test_period_changes_re_create_the_timers(self, ctx: Context) -> None:
        camera = CameraNode(context=ctx)
        bridge = self._make(ctx, "bridge")
        try:
            r = camera.set_parameters([Parameter("node.diagnostics_period_s", value=0.5)])[0]
            assert r.successful and camera._diag_timer.timer_period_ns == 500_000_000
            r = bridge.set_parameters([Parameter("node.tick_period_s", value=0.02),
                                       Parameter("node.diagnostics_period_s", value=2.0)])
            assert all(x.successful for x in r)
            assert bridge._tick_timer.timer_period_ns == 20_000_000
            assert bridge._diag_timer.timer_period_ns == 2_000_000_000
            r = bridge.set_parameters([Parameter("node.autostart", value=False)])[0]
            assert not r.successful and "read-only" in r.reason, r.reason
        finally:
            camera.destroy_node()
            bridge.destroy_node()

    def test_bad_params_file_value_stops_the_node(self, ctx: Context) -> None:
        from rclpy.exceptions import InvalidParameterValueException

        with pytest.raises(InvalidParameterValueException):
            MpcControllerNode(context=ctx, parameter_overrides=params(mpc__horizon_steps=99))


# ============================================================================ single nodes


@pytest.mark.usefixtures("ctx")
class TestSingleNodes:
    def test_mpc_stops_on_stale_detections_and_counts_malformed(self, ctx: Context) -> None:
        node = MpcControllerNode(context=ctx, parameter_overrides=params(
            node__detections_timeout_s=0.3))
        probe = Probe(ctx, "mpc_probe")
        cmds = probe.listen(Int8, "track_command", COMMAND_QOS)
        odom_pub = probe.node.create_publisher(Odometry, "odom", 10)
        det_pub = probe.node.create_publisher(PoseArray, "lettuce/detections", 10)
        executor = SingleThreadedExecutor(context=ctx)
        for n in (node, probe.node):
            executor.add_node(n)
        try:
            assert spin_until(executor, lambda: len(cmds) >= 3, 10.0)
            assert all(m.data == TrackCommand.STOP for m in cmds)  # waiting for inputs
            y = [0.0]

            def feed(with_detections: bool) -> None:
                now = probe.node.get_clock().now().to_msg()
                y[0] += 0.002
                odom_pub.publish(cv.pose_to_odometry(F, Pose(0.0, y[0], 0.0), now))
                if with_detections:
                    det_pub.publish(cv.detections_to_pose_array(
                        F, np.array([[0.0, 1.1 - y[0]]]), now))

            timer = probe.node.create_timer(0.04, lambda: feed(True))
            cmds.clear()
            assert spin_until(executor, lambda: any(m.data != TrackCommand.STOP for m in cmds),
                              10.0)
            probe.node.destroy_timer(timer)
            timer = probe.node.create_timer(0.04, lambda: feed(False))
            assert spin_until(executor, lambda: node.core.last is not None
                              and node.core.last.status == "stale_detections", 10.0)
            cmds.clear()
            assert spin_until(executor, lambda: len(cmds) >= 3, 5.0)
            assert all(m.data == TrackCommand.STOP for m in cmds[-3:])
            bad = cv.pose_to_odometry(F, Pose(0.0, 0.0, 0.0),
                                      probe.node.get_clock().now().to_msg())
            bad.pose.pose.position.x = float("nan")
            odom_pub.publish(bad)
            assert spin_until(executor, lambda: node.core.rejected.get("odom_nonfinite", 0) >= 1,
                              5.0)
            steps = (node.core.controller.stats.steps + node.core.counters["waiting_periods"]
                     + node.core.counters["stale_detections_periods"])
            assert spin_until(executor, lambda: node.core.controller.stats.steps
                              + node.core.counters["waiting_periods"]
                              + node.core.counters["stale_detections_periods"] > steps + 5, 5.0)
        finally:
            executor.shutdown()
            node.destroy_node()
            probe.node.destroy_node()

    def test_camera_node_publishes_heads_with_the_image_stamp(self, ctx: Context) -> None:
        from lettuce_harvester.perception.camera_model import CameraModel
        from lettuce_harvester.sim.camera_render import SceneRenderer
        from lettuce_harvester.sim.scenarios import paper

        node = CameraNode(context=ctx)
        probe = Probe(ctx, "camera_probe")
        dets = probe.listen(PoseArray, "lettuce/detections", SENSOR_QOS)
        clouds = probe.listen(PointCloud2, "lettuce/heads", SENSOR_QOS)
        img_pub = probe.node.create_publisher(Image, "camera/image_raw", SENSOR_QOS)
        executor = SingleThreadedExecutor(context=ctx)
        for n in (node, probe.node):
            executor.add_node(n)
        frame = SceneRenderer(paper(), CameraModel(), seed=1).render(Pose(0.31, 0.2, 0.0))
        stamp = F.new("builtin_interfaces/msg/Time", sec=1_700_000_000, nanosec=123_456_789)
        try:
            def send() -> None:
                img_pub.publish(cv.array_to_image(F, frame.image, "bgr8", stamp, "camera"))

            timer = probe.node.create_timer(0.2, send)
            assert spin_until(executor, lambda: len(dets) >= 1, 20.0)
            probe.node.destroy_timer(timer)
            msg = dets[0]
            assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (1_700_000_000,
                                                                        123_456_789)
            assert msg.header.frame_id == "base_link"
            _, pts = cv.pose_array_to_points(msg)
            truth = frame.truth.heads_vehicle[frame.truth.in_window]
            for p in truth:
                assert np.min(np.hypot(*(pts - p).T)) < 0.010
            # lettuce/heads: the same heads, stamp and order, with their flags
            assert spin_until(executor, lambda: len(clouds) >= 1, 5.0)
            cloud = clouds[0]
            assert (cloud.header.stamp.sec, cloud.header.stamp.nanosec) == (1_700_000_000,
                                                                            123_456_789)
            rows = cv.point_cloud_to_heads(cloud)
            assert len(rows) == len(msg.poses)
            assert np.allclose(cv.rep103_to_vehicle(np.column_stack((rows["x"], rows["y"]))),
                               pts, atol=1e-6)
            assert set(rows["at_border"].tolist()) <= {0, 1}
            assert np.all((rows["confidence"] > 0) & (rows["confidence"] <= 1))
            bad = cv.array_to_image(F, frame.image, "bgr8", stamp)
            bad.encoding = "16UC1"
            img_pub.publish(bad)
            assert spin_until(executor, lambda: node.core.rejected.get("encoding", 0) >= 1, 5.0)
        finally:
            executor.shutdown()
            node.destroy_node()
            probe.node.destroy_node()

    def test_bridge_lifecycle_and_e_stop(self, ctx: Context) -> None:
        import can

        from lettuce_harvester.can.protocol import HarvesterProtocol

        channel = f"t-{uuid.uuid4().hex}"
        node = CanBridgeNode(context=ctx, parameter_overrides=params(
            bus__interface="virtual", bus__channel=channel, node__autostart=False,
            bridge__require_status=False))  # no actuator ECU on this bus
        listener = can.Bus(interface="virtual", channel=channel)
        proto = HarvesterProtocol()
        probe = Probe(ctx, "bridge_probe")
        cmd_pub = probe.node.create_publisher(Int8, "track_command", COMMAND_QOS)
        estop_pub = probe.node.create_publisher(Bool, "e_stop", E_STOP_QOS)
        reset_pub = probe.node.create_publisher(Empty, "e_stop/reset", COMMAND_QOS)
        executor = SingleThreadedExecutor(context=ctx)
        for n in (node, probe.node):
            executor.add_node(n)
        seen: list[Any] = []

        def drain() -> list[Any]:
            while (m := listener.recv(0.0)) is not None:
                seen.append(proto.decode(m))
            return seen

        try:
            assert node.trigger_configure() == TransitionCallbackReturn.SUCCESS
            assert drain() and all(f.command is TrackCommand.STOP for f in seen)
            assert node.trigger_activate() == TransitionCallbackReturn.SUCCESS
            timer = probe.node.create_timer(0.04, lambda: cmd_pub.publish(
                F.new("std_msgs/msg/Int8", data=int(TrackCommand.LEFT))))
            assert spin_until(executor, lambda: any(
                getattr(f, "command", None) is TrackCommand.LEFT for f in drain()), 10.0)
            estop_pub.publish(F.new("std_msgs/msg/Bool", data=True))
            assert spin_until(executor, lambda: node.core.bridge.estop.latched, 5.0)
            drain()
            seen.clear()  # from here on the e-stop is latched: STOP only, LEFT still arriving
            assert spin_until(executor, lambda: len(drain()) >= 5, 5.0)
            assert all(f.command is TrackCommand.STOP for f in seen)
            estop_pub.publish(F.new("std_msgs/msg/Bool", data=False))
            assert spin_until(executor, lambda: not node.core.bridge.estop.input_active, 5.0)
            assert node.core.bridge.estop.latched  # releasing the input does not unlatch
            reset_pub.publish(F.new("std_msgs/msg/Empty"))
            assert spin_until(executor, lambda: not node.core.bridge.estop.latched, 5.0)
            seen.clear()
            assert spin_until(executor, lambda: any(
                f.command is TrackCommand.LEFT for f in drain()), 10.0)  # driving resumed
            probe.node.destroy_timer(timer)
            drain()
            seen.clear()
            assert node.trigger_deactivate() == TransitionCallbackReturn.SUCCESS
            assert drain() and seen[0].command is TrackCommand.STOP
            spin_until(executor, lambda: False, 0.3)  # inactive: no LEFT comes back
            assert all(f.command is TrackCommand.STOP for f in drain())
            assert node.trigger_cleanup() == TransitionCallbackReturn.SUCCESS
            assert node.core.bridge is None
        finally:
            node.stop_on_exit()
            listener.shutdown()
            executor.shutdown()
            node.destroy_node()
            probe.node.destroy_node()

    def test_bridge_configure_fails_on_a_missing_interface(self, ctx: Context) -> None:
        node = CanBridgeNode(context=ctx, parameter_overrides=params(
            bus__interface="socketcan", bus__channel="nocan7", node__autostart=False))
        try:
            assert node.trigger_configure() == TransitionCallbackReturn.FAILURE
            assert "nocan7" in node.core.last_error
        finally:
            node.destroy_node()


    def test_bridge_configure_exception_fails_with_the_reason(
            self, ctx: Context, monkeypatch: pytest.MonkeyPatch) -> None:
        import lettuce_harvester.can.bridge as bridge_module
        from lettuce_harvester.nodes.can_bridge_node import _autostart

        def broken(*args: Any, **kwargs: Any) -> Any:
            raise ImportError("No module named 'cantools'")

        monkeypatch.setattr(bridge_module, "CanBridge", broken)
        node = CanBridgeNode(context=ctx, parameter_overrides=params(
            bus__interface="virtual", bus__channel=f"t-{uuid.uuid4().hex}"))
        try:
            _autostart(node)  # configure fails: logged, stays unconfigured, no activate
            assert node.core.state == "unconfigured" and node.core.bridge is None
            assert node.core.last_error.startswith("configure failed"), node.core.last_error
            assert "cantools" in node.core.last_error
            assert node.trigger_configure() == TransitionCallbackReturn.FAILURE  # not ERROR
            monkeypatch.undo()
            assert node.trigger_configure() == TransitionCallbackReturn.SUCCESS
            assert node.core.last_error == ""
        finally:
            node.stop_on_exit()
            node.destroy_node()

    def test_sim_vehicle_keeps_up_with_the_wall_clock(self, ctx: Context) -> None:
        sim = SimVehicleNode(context=ctx, parameter_overrides=params(
            sim__camera="ideal", sim__actuators="direct"))
        probe = Probe(ctx, "sim_probe")
        odom = probe.listen(Odometry, "odom", SENSOR_QOS)
        executor = SingleThreadedExecutor(context=ctx)
        for n in (sim, probe.node):
            executor.add_node(n)

        def lag_s() -> float:  # how far the newest odometry stamp is behind the wall clock
            now = probe.node.get_clock().now().nanoseconds * 1e-9
            return now - cv.stamp_to_s(odom[-1].header.stamp) if odom else float("inf")

        try:
            assert spin_until(executor, lambda: sim.core.steps >= 3, 10.0)
            time.sleep(0.6)  # nothing spins: rcl skips the timer periods missed meanwhile
            assert spin_until(executor, lambda: sim.core.caught_up_steps >= 10, 5.0)
            assert spin_until(executor, lambda: lag_s() < 0.2, 5.0), lag_s()
            assert time.monotonic() - sim._t0_mono - sim.core.t_s < 0.2
        finally:
            executor.shutdown()
            sim.close()
            sim.destroy_node()
            probe.node.destroy_node()


# ============================================================================ closed loop


@pytest.mark.usefixtures("ctx")
class TestClosedLoop:
    def test_four_nodes_harvest_a_short_row_within_10_mm(self, ctx: Context,
                                                         tmp_path: Path) -> None:
        heads = np.column_stack((0.30 + np.array([0.0, 0.015, -0.01, 0.02]),
                                 0.6 + 0.3 * np.arange(4)))
        field_file = tmp_path / "short.yaml"
        save_field(Field(lettuce=heads, start=Pose(0.30, -0.9, 0.0), name="short"), field_file)
        channel = f"loop-{uuid.uuid4().hex}"
        sim_time = Parameter("use_sim_time", value=True)
        sim = SimVehicleNode(context=ctx, parameter_overrides=params(
            sim__field_file=str(field_file), sim__camera="rendered", sim__actuators="virtual",
            node__can_interface="virtual", node__can_channel=channel, node__publish_clock=True,
            node__lockstep=True, node__real_time_factor=50.0))
        camera = CameraNode(context=ctx, parameter_overrides=[sim_time])
        mpc = MpcControllerNode(context=ctx, parameter_overrides=[sim_time])
        bridge = CanBridgeNode(context=ctx, parameter_overrides=[sim_time] + params(
            bus__interface="virtual", bus__channel=channel))
        probe = Probe(ctx, "loop_probe")
        diags = probe.listen(DiagnosticArray, "diagnostics", 50)
        nodes = [sim, camera, mpc, bridge, probe.node]
        executor = SingleThreadedExecutor(context=ctx)
        for n in nodes:
            executor.add_node(n)
        try:
            assert bridge.trigger_configure() == TransitionCallbackReturn.SUCCESS
            assert bridge.trigger_activate() == TransitionCallbackReturn.SUCCESS
            assert spin_until(executor, lambda: sim.core.done, 300.0), (
                f"not done after 300 s wall: sim t = {sim.core.t_s:.1f} s, "
                f"tip y = {sim.core.tip[1]:.2f} m")
            m = sim.core.metrics()
            assert m["heads_reached"] == 4, m
            assert m["max_abs_d_lc"] <= 0.010, m["d_lc"]
            assert camera.core.counters["frames"] > 100
            assert mpc.core.controller.stats.solves > 100
            assert sim.core.actuators.ecu.accepted > 100
            names = {s.name.split(":")[0] for d in diags for s in d.status}
            assert {"mpc_controller", "camera_node", "can_bridge", "sim_vehicle"} <= names
        finally:
            bridge.stop_on_exit()
            sim.close()
            executor.shutdown()
            for n in nodes:
                n.destroy_node()


class TestStopPathRos:
    """The stop path with rclpy: e-stop QoS and lifecycle, lifecycle shutdown, sim-time jumps."""

    def _bridge(self, ctx: Context, **over: Any) -> tuple[Any, Any]:
        import can

        channel = f"t-{uuid.uuid4().hex}"
        node = CanBridgeNode(context=ctx, parameter_overrides=params(
            bus__interface="virtual", bus__channel=channel, bridge__require_status=False,
            **over))
        return node, can.Bus(interface="virtual", channel=channel)

    def test_late_bridge_gets_the_pressed_e_stop_and_keeps_it_across_lifecycle(
            self, ctx: Context) -> None:
        """e_stop pressed (transient local) before the bridge exists: the bridge latches it
        while unconfigured; deactivate -> cleanup -> configure -> activate keeps it; only a
        release and a reset clear it."""
        probe = Probe(ctx, "estop_probe")
        estop_pub = probe.node.create_publisher(Bool, "e_stop", E_STOP_QOS)
        reset_pub = probe.node.create_publisher(Empty, "e_stop/reset", COMMAND_QOS)
        estop_pub.publish(F.new("std_msgs/msg/Bool", data=True))  # nobody listens yet
        node, listener = self._bridge(ctx, node__autostart=False)
        executor = SingleThreadedExecutor(context=ctx)
        for n in (node, probe.node):
            executor.add_node(n)
        try:
            assert spin_until(executor, lambda: node.core.estop.latched, 5.0)
            assert node.core.state == "unconfigured"
            for step in (node.trigger_configure, node.trigger_activate, node.trigger_deactivate,
                         node.trigger_cleanup, node.trigger_configure, node.trigger_activate):
                assert step() == TransitionCallbackReturn.SUCCESS
                assert node.core.estop.latched
            assert node.core.bridge.mode.name == "E_STOP"
            reset_pub.publish(F.new("std_msgs/msg/Empty"))
            spin_until(executor, lambda: False, 0.3)
            assert node.core.estop.latched  # still pressed: reset refused
            estop_pub.publish(F.new("std_msgs/msg/Bool", data=False))
            assert spin_until(executor, lambda: not node.core.estop.input_active, 5.0)
            reset_pub.publish(F.new("std_msgs/msg/Empty"))
            assert spin_until(executor, lambda: not node.core.estop.latched, 5.0)
        finally:
            node.stop_on_exit()
            listener.shutdown()
            executor.shutdown()
            node.destroy_node()
            probe.node.destroy_node()

    def test_volatile_e_stop_publisher_latches_the_e_stop(self, ctx: Context) -> None:
        """A publisher the e_stop subscription cannot match (volatile durability) could press
        the button unheard: the bridge latches the e-stop and says why."""
        node, listener = self._bridge(ctx)
        probe = Probe(ctx, "volatile_probe")
        probe.node.create_publisher(Bool, "e_stop", COMMAND_QOS)  # volatile
        executor = SingleThreadedExecutor(context=ctx)
        for n in (node, probe.node):
            executor.add_node(n)
        try:
            assert spin_until(executor, lambda: node.core.estop.latched, 5.0)
            assert node.core.counters["e_stop_unheard_publishers"] >= 1
        finally:
            node.stop_on_exit()
            listener.shutdown()
            executor.shutdown()
            node.destroy_node()
            probe.node.destroy_node()

    def test_lifecycle_shutdown_sends_stop_and_finishes(self, ctx: Context) -> None:
        """``ros2 lifecycle set /can_bridge shutdown``: STOP is the last frame, the bus is
        closed, and the node's ``finished`` future completes (``run`` then exits 0)."""
        from lettuce_harvester.can.protocol import HarvesterProtocol

        node, listener = self._bridge(ctx, node__autostart=False)
        proto = HarvesterProtocol()
        try:
            assert node.trigger_configure() == TransitionCallbackReturn.SUCCESS
            assert node.trigger_activate() == TransitionCallbackReturn.SUCCESS
            node.core.on_command(int(TrackCommand.LEFT), time.monotonic())
            assert node.trigger_shutdown() == TransitionCallbackReturn.SUCCESS
            frames = []
            while (m := listener.recv(0.0)) is not None:
                frames.append(proto.decode(m))
            assert frames[-1].command is TrackCommand.STOP
            assert node.finished.done() and node.core.bridge is None
        finally:
            listener.shutdown()
            node.destroy_node()

    def test_sim_time_jumping_back_gives_stop_in_the_controller(self, ctx: Context) -> None:
        """use_sim_time with a /clock publisher: the controller drives on fresh inputs; /clock
        jumps back 10 s and the inputs keep their old stamps for a while: STOP with status
        clock_jump (rclpy's jump callback), then control resumes on inputs stamped after it."""
        from rosgraph_msgs.msg import Clock

        node = MpcControllerNode(context=ctx, parameter_overrides=[
            Parameter("use_sim_time", value=True)])
        probe = Probe(ctx, "clock_probe")
        clock_pub = probe.node.create_publisher(Clock, "/clock", 10)
        odom_pub = probe.node.create_publisher(Odometry, "odom", 10)
        det_pub = probe.node.create_publisher(PoseArray, "lettuce/detections", 10)
        cmds = probe.listen(Int8, "track_command", COMMAND_QOS)
        executor = SingleThreadedExecutor(context=ctx)
        for n in (node, probe.node):
            executor.add_node(n)
        heads = np.array([[0.0, 1.0], [0.0, 1.33], [0.0, 1.66]])
        t = [20.0]

        def tick(stamp_s: float | None = None) -> None:
            ns = round(t[0] * 1e9)
            clock_pub.publish(F.new("rosgraph_msgs/msg/Clock", clock=cv.ns_to_stamp(F, ns)))
            st = cv.ns_to_stamp(F, round((t[0] if stamp_s is None else stamp_s) * 1e9))
            odom_pub.publish(cv.pose_to_odometry(F, Pose(0.0, 0.0, 0.0), st, 0.0, 0.0))
            det_pub.publish(cv.detections_to_pose_array(F, heads, st))
            executor.spin_once(timeout_sec=0.01)
            t[0] += 0.04

        try:
            deadline = time.monotonic() + 10.0
            while time.monotonic() < deadline and not (
                    node.core.last and node.core.last.status not in ("waiting", "clock_jump")):
                tick()
            assert node.core.last.status not in ("waiting", "clock_jump")
            t_old = t[0]
            t[0] -= 10.0  # /clock jumps back
            statuses = set()
            for k in range(25):
                tick(stamp_s=t_old + 0.04 * k)  # stamps still on the old timeline
                if node.core.last is not None:
                    statuses.add(node.core.last.status)
            assert "clock_jump" in statuses and node.core.counters["clock_jumps"] >= 1
            assert cmds and cmds[-1].data == int(TrackCommand.STOP)
            deadline = time.monotonic() + 10.0
            while time.monotonic() < deadline and node.core.last.status == "clock_jump":
                tick()
            assert node.core.last.status != "clock_jump"
        finally:
            executor.shutdown()
            node.destroy_node()
            probe.node.destroy_node()


_CRASH_SCRIPT = '''
import sys, uuid
import can
from lettuce_harvester.can.protocol import CommandFrame, HarvesterProtocol
from lettuce_harvester.nodes.can_bridge_node import CanBridgeNode, _autostart
from lettuce_harvester.nodes.ros_common import run
from rclpy.parameter import Parameter

channel = f"crash-{uuid.uuid4().hex}"
listener = can.Bus(interface="virtual", channel=channel)

def make():
    node = CanBridgeNode(parameter_overrides=[
        Parameter("bus.interface", value="virtual"), Parameter("bus.channel", value=channel),
        Parameter("bridge.require_status", value=False)])
    def boom():
        node.core.on_command(2, __import__("time").monotonic())  # driving STRAIGHT
        raise RuntimeError("a bug in a callback")
    node.create_timer(0.3, boom)
    return node

try:
    run(make, before_spin=_autostart, on_exit=lambda n: n.stop_on_exit())
except RuntimeError as exc:
    frames = []
    while (m := listener.recv(0.0)) is not None:
        d = HarvesterProtocol().decode(m)
        if isinstance(d, CommandFrame):
            frames.append(d)
    print("LAST", frames[-1].command.name, "DROVE", any(f.command.name == "STRAIGHT"
                                                       for f in frames))
    raise
'''


def test_uncaught_exception_still_puts_stop_on_the_bus_and_fails() -> None:
    """A callback that raises: ``run`` puts STOP on the bus first, then the exception
    propagates (a traceback and a non-zero exit: a crash is not a clean exit)."""
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-c", _CRASH_SCRIPT], capture_output=True, text=True,
                       timeout=60, cwd=Path(__file__).resolve().parents[1])
    assert r.returncode != 0 and "a bug in a callback" in r.stderr, r.stderr[-2000:]
    assert "LAST STOP DROVE True" in r.stdout, r.stdout + r.stderr[-2000:]


_ALLOCATOR_SCRIPT = '''
import rclpy
from rclpy.node import Node
from rclpy.task import Future
from lettuce_harvester.nodes import ros_common

order = []
real = ros_common.keep_freed_memory
ros_common.keep_freed_memory = lambda: order.append("kept") or real()

class Probe(Node):
    def __init__(self):
        order.append("node, rclpy initialised" if rclpy.ok() else "node before init")
        super().__init__("allocator_probe")
        self.finished = Future()
        self.finished.set_result(True)

ros_common.run(Probe)
print("ORDER", order)
'''


def test_run_keeps_freed_memory_before_init_and_logs_a_users_setting() -> None:
    """``run`` sets the allocator (``allocator.keep_freed_memory``) before ``rclpy.init`` and
    the node, and logs what it did: with the user's own ``MALLOC_TOP_PAD_`` it leaves glibc
    alone and says so at INFO."""
    import os
    import subprocess
    import sys

    env = dict(os.environ, MALLOC_TOP_PAD_="131072")
    r = subprocess.run([sys.executable, "-c", _ALLOCATOR_SCRIPT], capture_output=True,
                       text=True, timeout=60, env=env, cwd=Path(__file__).resolve().parents[1])
    assert r.returncode == 0, r.stderr[-2000:]
    assert "ORDER ['kept', 'node, rclpy initialised']" in r.stdout, r.stdout + r.stderr
    assert "allocator: left to the user (MALLOC_TOP_PAD_)" in r.stderr, r.stderr[-2000:]
