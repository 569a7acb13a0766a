"""launch_testing test of launch/sim.launch.py (needs ROS 2 Jazzy with launch_testing).

Starts the four nodes as the launch file does (ideal camera, direct actuators, a private
virtual CAN channel for the bridge, /clock at 4x real time), then checks from a test node
that the vehicle drives along the row (``odom`` advances), that the controller commands
driving (``track_command`` not only STOP) and that every node reports ``diagnostics``; after
shutdown every process must have exited with 0 (launch stops them with SIGINT).
"""

from __future__ import annotations

import time
import unittest
import uuid
from pathlib import Path

import pytest

launch_testing = pytest.importorskip("launch_testing", reason="launch_testing not installed: "
                                     "ROS 2 Jazzy tests run on a ROS machine")
rclpy = pytest.importorskip("rclpy", reason="rclpy not installed")

if rclpy is not None:  # ROS imports after the skips above
    import launch_testing.actions
    import launch_testing.asserts
    from diagnostic_msgs.msg import DiagnosticArray
    from launch.actions import IncludeLaunchDescription
    from launch.launch_description_sources import PythonLaunchDescriptionSource
    from nav_msgs.msg import Odometry
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from std_msgs.msg import Int8

    from launch import LaunchDescription
    from lettuce_harvester.nodes.ros_common import COMMAND_QOS, SENSOR_QOS

LAUNCH_FILE = Path(__file__).resolve().parents[1] / "launch" / "sim.launch.py"


@pytest.mark.launch_test
def generate_test_description() -> LaunchDescription:
    sim = IncludeLaunchDescription(
        PythonLaunchDescriptionSource(str(LAUNCH_FILE)),
        launch_arguments={"camera": "ideal", "actuators": "direct",
                          "can_interface": "virtual",
                          "can_channel": f"launch-test-{uuid.uuid4().hex[:8]}",
                          "use_sim_time": "true", "real_time_factor": "4.0"}.items())
    return LaunchDescription([sim, launch_testing.actions.ReadyToTest()])


class TestSimLaunchDrives(unittest.TestCase):
    def test_vehicle_moves_under_control(self) -> None:
        ctx = Context()
        rclpy.init(context=ctx)
        node = Node("launch_test_probe", context=ctx)
        ys: list[float] = []
        cmds: list[int] = []
        names: set[str] = set()
        node.create_subscription(Odometry, "odom", lambda m: ys.append(m.pose.pose.position.x),
                                 SENSOR_QOS)
        node.create_subscription(Int8, "track_command", lambda m: cmds.append(int(m.data)),
                                 COMMAND_QOS)
        node.create_subscription(
            DiagnosticArray, "diagnostics",
            lambda m: names.update(s.name.split(":")[0] for s in m.status), 50)
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(node)
        want = {"sim_vehicle", "camera_node", "mpc_controller", "can_bridge"}
        try:
            deadline = time.monotonic() + 120.0
            while time.monotonic() < deadline:
                executor.spin_once(timeout_sec=0.1)
                moved = len(ys) > 1 and ys[-1] - ys[0] > 0.3  # REP-103 x = along the row
                if moved and any(c in (1, 2, 3) for c in cmds) and want <= names:
                    break
            self.assertTrue(len(ys) > 1, "no odom received")
            self.assertGreater(ys[-1] - ys[0], 0.3, "the vehicle did not drive 0.3 m")
            self.assertTrue(any(c in (1, 2, 3) for c in cmds), f"only {set(cmds)} commanded")
            self.assertLessEqual(want, names, f"diagnostics only from {names}")
        finally:
            executor.shutdown()
            node.destroy_node()
            rclpy.try_shutdown(context=ctx)


@launch_testing.post_shutdown_test()
class TestSimLaunchShutdown(unittest.TestCase):
    def test_processes_exit_cleanly(self, proc_info: object) -> None:
        launch_testing.asserts.assertExitCodes(proc_info, allowable_exit_codes=[0])
