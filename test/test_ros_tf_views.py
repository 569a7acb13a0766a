"""TF, mpc/heads, compressed images and the harvest log through the rclpy nodes (needs
rclpy and tf2_ros: ROS 2 Jazzy).

One context per class, every node in a private namespace (other tests on the machine use
the same DDS domain), one SingleThreadedExecutor with bounded ``spin_once`` loops. TF goes on
the absolute ``/tf`` and ``/tf_static`` (as tf2 wants), so the lookups name this test's frames
only through the nodes it started.
"""

from __future__ import annotations

import json
import time
import uuid
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from lettuce_harvester.control.geometry import Pose
from lettuce_harvester.nodes import conversions as cv
from lettuce_harvester.sim.field import Field, save_field

rclpy = pytest.importorskip("rclpy", reason="rclpy not installed: ROS 2 Jazzy tests run on a "
                            "ROS machine")
tf2_ros = pytest.importorskip("tf2_ros", reason="tf2_ros (tf2_ros_py) not installed: ROS 2 "
                              "Jazzy tests run on a ROS machine")

if rclpy is not None:  # ROS imports after the skips above
    from geometry_msgs.msg import PoseArray
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rclpy.time import Time
    from ros_helpers import params, spin_until
    from sensor_msgs.msg import CompressedImage
    from visualization_msgs.msg import MarkerArray

    from lettuce_harvester.nodes.camera_node import CameraNode
    from lettuce_harvester.nodes.mpc_node import MpcControllerNode
    from lettuce_harvester.nodes.ros_common import DEFAULT_QOS, SENSOR_QOS, RclpyFactory
    from lettuce_harvester.nodes.sim_vehicle_node import SimVehicleNode

F = RclpyFactory() if rclpy is not None else None


def _ns() -> str:
    return f"/i13_{uuid.uuid4().hex[:8]}"


@pytest.mark.usefixtures("ctx")
class TestTfHeadsAndHarvestLog:
    def test_tf_tree_markers_and_the_log_filling_as_the_vehicle_drives(
            self, ctx: Context, tmp_path: Path) -> None:
        heads = np.column_stack((0.30 + np.array([0.0, 0.015, -0.01, 0.02]),
                                 0.6 + 0.3 * np.arange(4)))
        field_file = tmp_path / "short.yaml"
        save_field(Field(lettuce=heads, start=Pose(0.30, -0.9, 0.0), name="short"), field_file)
        log_file = tmp_path / "harvest.jsonl"
        ns = _ns()
        sim_time = Parameter("use_sim_time", value=True)
        sim = SimVehicleNode(context=ctx, namespace=ns, parameter_overrides=params(
            sim__field_file=str(field_file), sim__camera="ideal", sim__actuators="direct",
            node__publish_clock=True, node__lockstep=True, node__real_time_factor=50.0))
        camera = CameraNode(context=ctx, namespace=ns, parameter_overrides=[sim_time])
        mpc = MpcControllerNode(context=ctx, namespace=ns, parameter_overrides=[sim_time]
                                + params(node__harvest_log_file=str(log_file)))
        probe = Node("tf_probe", namespace=ns, context=ctx)
        buffer = tf2_ros.Buffer(node=probe)
        listener = tf2_ros.TransformListener(buffer, probe, spin_thread=False)
        markers: list[Any] = []
        probe.create_subscription(MarkerArray, "mpc/heads", markers.append, DEFAULT_QOS)
        nodes = [sim, camera, mpc, probe]
        executor = SingleThreadedExecutor(context=ctx)
        for n in nodes:
            executor.add_node(n)
        try:
            def can(target: str) -> bool:
                return buffer.can_transform("odom", target, Time())

            t0 = time.monotonic()
            assert spin_until(executor, lambda: can("camera_optical_frame")
                              and can("harvest_unit"), 10.0), buffer.all_frames_as_string()
            first_lookup_s = time.monotonic() - t0
            tf = buffer.lookup_transform("base_link", "camera_optical_frame", Time())
            want = cv.camera_transforms(camera.core.config.camera.mounting)[0]
            t = tf.transform.translation
            assert (t.x, t.y, t.z) == pytest.approx(want.translation)
            hu = buffer.lookup_transform("base_link", "harvest_unit", Time()).transform
            assert hu.translation.x == pytest.approx(0.93)
            # odom -> base_link follows the simulated pose
            assert spin_until(executor, lambda: sim.core.steps > 50, 60.0)
            ob = buffer.lookup_transform("odom", "base_link", Time()).transform.translation
            assert ob.x > -0.9 + 0.01  # REP-103 x = along the row: it drove
            # the log fills as the vehicle drives, one line per head
            assert spin_until(executor, lambda: sim.core.done, 300.0), sim.core.tip
            spin_until(executor, lambda: mpc.core.harvest.summary.count >= 4, 10.0)
            lines = [json.loads(s) for s in log_file.read_text().splitlines()]
            assert len(lines) == 4, lines
            assert [ln["status"] for ln in lines] == ["ok"] * 4
            true = sim.core.metrics()["d_lc"]
            est = [ln["d_lc_m"] for ln in sorted(lines, key=lambda ln: ln["field_y_m"])]
            # through DDS the executor may run a frame's detections before the odometry of
            # the same stamp: mpc_core places such a frame at the next step with the pose at
            # its stamp (test_node_wiring.py); the DDS loop's timing still differs from the
            # cores' loop (0 mm there: test_harvest_log.py), so 5 mm here
            assert np.allclose(est, true, atol=0.005), (lines, true, heads)
            # markers: accepted heads and a target while tracking, in odom
            shown = [m for arr in markers for m in arr.markers if m.action == 0]
            assert {m.ns for m in shown} >= {"accepted", "target"}
            assert all(m.header.frame_id == "odom" for arr in markers for m in arr.markers)
            print(f"first odom -> camera_optical_frame lookup after {first_lookup_s:.2f} s")
        finally:
            del listener
            sim.close()
            executor.shutdown()
            for n in nodes:
                n.destroy_node()


@pytest.mark.usefixtures("ctx")
class TestCompressedImages:
    def test_camera_node_detects_on_compressed_and_counts_corrupt(self, ctx: Context) -> None:
        from lettuce_harvester.perception.camera_model import CameraModel
        from lettuce_harvester.sim.camera_render import SceneRenderer
        from lettuce_harvester.sim.scenarios import paper

        ns = _ns()
        node = CameraNode(context=ctx, namespace=ns,
                          parameter_overrides=params(node__image_transport="compressed"))
        probe = Node("compressed_probe", namespace=ns, context=ctx)
        dets: list[Any] = []
        probe.create_subscription(PoseArray, "lettuce/detections", dets.append, SENSOR_QOS)
        pub = probe.create_publisher(CompressedImage, "camera/image_raw/compressed", SENSOR_QOS)
        executor = SingleThreadedExecutor(context=ctx)
        for n in (node, probe):
            executor.add_node(n)
        frame = SceneRenderer(paper(), CameraModel(), seed=1).render(Pose(0.31, 0.2, 0.0))
        stamp = F.new("builtin_interfaces/msg/Time", sec=42, nanosec=7)
        truth = frame.truth.heads_vehicle[frame.truth.in_window]
        try:
            for fmt in ("jpeg", "png"):
                dets.clear()
                msg = cv.array_to_compressed(F, frame.image, stamp, fmt=fmt)

                def send(m: Any = msg) -> None:
                    pub.publish(m)

                timer = probe.create_timer(0.2, send)
                assert spin_until(executor, lambda: len(dets) >= 1, 20.0), fmt
                probe.destroy_timer(timer)
                out = dets[0]
                assert (out.header.stamp.sec, out.header.stamp.nanosec) == (42, 7)
                _, pts = cv.pose_array_to_points(out)
                assert len(truth) and len(pts) >= len(truth)
                for p in truth:
                    assert np.min(np.hypot(*(pts - p).T)) < 0.010, fmt
            corrupt = CompressedImage(format="jpeg", data=bytes(range(200)))
            corrupt.header.stamp = stamp
            pub.publish(corrupt)
            assert spin_until(executor,
                              lambda: node.core.rejected.get("compressed_decode", 0) >= 1, 5.0)
            # back to raw images, live
            node.set_parameters(params(node__image_transport="raw"))
            assert node._image_sub.topic_name.endswith("/camera/image_raw")
        finally:
            executor.shutdown()
            node.destroy_node()
            probe.destroy_node()
