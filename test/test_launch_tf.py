"""launch_testing test of the TF tree and the harvest log in launch/sim.launch.py (needs ROS 2
Jazzy with launch_testing and tf2_ros).

Issue 13's target: ``tf2_echo odom <camera frame>`` gives a transform within 1 s of start-up.
Here a tf2_ros Buffer + TransformListener (the Python equivalent of tf2_echo) looks up
``odom -> camera_optical_frame`` and ``odom -> harvest_unit``; the time is measured from the
first ``odom`` message (the simulator is up) to the first successful lookup, and must be
<= 1 s. Then the harvest log (``harvest_log_file:=``) must gain lines as the vehicle drives.
The nodes run in a private namespace; TF is global (``/tf``), so the test uses its own DDS
domain (ROS_DOMAIN_ID, inherited by the launched processes) to hear only its own tree.
"""

from __future__ import annotations

import json
import os
import random
import tempfile
import time
import unittest
import uuid
from pathlib import Path

import pytest

launch_testing = pytest.importorskip("launch_testing", reason="launch_testing not installed: "
                                     "ROS 2 Jazzy tests run on a ROS machine")
rclpy = pytest.importorskip("rclpy", reason="rclpy not installed")
tf2_ros = pytest.importorskip("tf2_ros", reason="tf2_ros (tf2_ros_py) not installed")

os.environ["ROS_DOMAIN_ID"] = str(random.Random(uuid.uuid4().int).randint(20, 99))

if rclpy is not None:  # ROS imports after the skips above
    import launch_testing.actions
    import launch_testing.asserts
    from launch.actions import IncludeLaunchDescription
    from launch.launch_description_sources import PythonLaunchDescriptionSource
    from nav_msgs.msg import Odometry
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.time import Time

    from launch import LaunchDescription
    from lettuce_harvester.nodes.ros_common import SENSOR_QOS

LAUNCH_FILE = Path(__file__).resolve().parents[1] / "launch" / "sim.launch.py"
NAMESPACE = f"tf_{uuid.uuid4().hex[:8]}"
LOG_FILE = Path(tempfile.mkdtemp(prefix="i13_harvest_")) / "harvest.jsonl"


@pytest.mark.launch_test
def generate_test_description() -> LaunchDescription:
    sim = IncludeLaunchDescription(
        PythonLaunchDescriptionSource(str(LAUNCH_FILE)),
        launch_arguments={"camera": "ideal", "actuators": "direct", "namespace": NAMESPACE,
                          "can_interface": "virtual", "can_channel": f"tf-{NAMESPACE}",
                          # 1x, as on the harvester: on a loaded 2-core machine the
                          # controller fell behind a 4x simulated clock (one head 11.7 mm)
                          # and, with three other test jobs running, behind a 2x one (the
                          # same 11.7 mm, stop 20); the harvest accuracy under load is not
                          # what this test is about
                          "use_sim_time": "true", "real_time_factor": "1.0",
                          "harvest_log_file": str(LOG_FILE), "rviz": "false"}.items())
    return LaunchDescription([sim, launch_testing.actions.ReadyToTest()])


class TestTfAndHarvestLog(unittest.TestCase):
    def test_tf_within_1_s_of_start_up_and_the_log_fills(self) -> None:
        ctx = Context()
        rclpy.init(context=ctx)
        node = Node("tf_launch_probe", namespace=NAMESPACE, context=ctx)
        buffer = tf2_ros.Buffer(node=node)
        listener = tf2_ros.TransformListener(buffer, node, spin_thread=False)
        odom_first: list[float] = []
        node.create_subscription(
            Odometry, "odom",
            lambda m: odom_first.append(time.monotonic()) if not odom_first else None,
            SENSOR_QOS)
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(node)
        targets = ("camera_optical_frame", "harvest_unit", "camera_link", "base_link")
        try:
            deadline = time.monotonic() + 60.0
            found_at = None
            while time.monotonic() < deadline:
                executor.spin_once(timeout_sec=0.02)
                if odom_first and all(buffer.can_transform("odom", f, Time())
                                      for f in targets):
                    found_at = time.monotonic()
                    break
            self.assertTrue(odom_first, "no odom from sim_vehicle")
            self.assertIsNotNone(found_at, buffer.all_frames_as_string())
            delay = found_at - odom_first[0]
            print(f"odom -> camera_optical_frame resolved {delay:.3f} s after the first odom")
            self.assertLessEqual(delay, 1.0)
            tf = buffer.lookup_transform("odom", "camera_optical_frame", Time())
            self.assertAlmostEqual(tf.transform.translation.z, 1.0, places=3)  # 1 m up
            # the harvest log fills as the vehicle drives (paper row at 1x: a head per ~5.2 s)
            lines: list[dict] = []
            deadline = time.monotonic() + 90.0
            while time.monotonic() < deadline and len(lines) < 3:
                executor.spin_once(timeout_sec=0.1)
                if LOG_FILE.exists():
                    lines = [json.loads(s) for s in LOG_FILE.read_text().splitlines()]
            self.assertGreaterEqual(len(lines), 3, f"{LOG_FILE}: {lines}")
            self.assertEqual(len({ln["head_id"] for ln in lines}), len(lines))
            for ln in lines:
                self.assertEqual(ln["frame"], "odom")
                self.assertLess(abs(ln["d_lc_m"]), 0.010)
        finally:
            del listener
            executor.shutdown()
            node.destroy_node()
            rclpy.try_shutdown(context=ctx)


@launch_testing.post_shutdown_test()
class TestTfLaunchShutdown(unittest.TestCase):
    def test_processes_exit_cleanly(self, proc_info: object) -> None:
        launch_testing.asserts.assertExitCodes(proc_info, allowable_exit_codes=[0])
