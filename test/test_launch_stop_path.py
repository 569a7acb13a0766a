"""launch_testing: the stop path across processes, on the default CAN path of sim.launch.py.

sim_vehicle (with the ECU emulator) -> camera -> mpc_controller -> can_bridge -> can_hub
(python-can-remote on 127.0.0.1, a free port) -> the ECU emulator. A monitor client on the hub
sees every TRACK_CMD frame, so "STOP on the bus" is checked on the bus itself:

(a) the full CAN path moves the vehicle;
(b) ``e_stop`` true -> STOP(E_STOP) frames within two periods, and the vehicle stops;
(c) ``mpc_controller`` killed -> the bridge's watchdog sends STOP within its timeout.

(d), SIGINT to the whole process group, is ``test_launch_ctrl_c.py``. Needs ROS 2 Jazzy with
launch_testing (skips here otherwise).
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import time
import unittest
import uuid
from pathlib import Path
from typing import Any

import pytest

launch_testing = pytest.importorskip("launch_testing", reason="launch_testing not installed: "
                                     "ROS 2 Jazzy tests run on a ROS machine")
rclpy = pytest.importorskip("rclpy", reason="rclpy not installed")
can = pytest.importorskip("can", reason="python-can not installed")
pytest.importorskip("can_remote", reason="python-can-remote not installed")

if rclpy is not None:  # ROS imports after the skips above
    import launch_testing.actions
    import launch_testing.asserts
    from launch.actions import IncludeLaunchDescription
    from launch.launch_description_sources import PythonLaunchDescriptionSource
    from nav_msgs.msg import Odometry
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from std_msgs.msg import Bool, Empty

    from launch import LaunchDescription
    from lettuce_harvester.can.hub import hub_url
    from lettuce_harvester.can.protocol import CommandFrame, HarvesterProtocol, Mode
    from lettuce_harvester.nodes.ros_common import COMMAND_QOS, E_STOP_QOS, SENSOR_QOS

LAUNCH_FILE = Path(__file__).resolve().parents[1] / "launch" / "sim.launch.py"
NAMESPACE = f"stop_{uuid.uuid4().hex[:8]}"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


PORT = _free_port()


@pytest.mark.launch_test
def generate_test_description() -> LaunchDescription:
    sim = IncludeLaunchDescription(
        PythonLaunchDescriptionSource(str(LAUNCH_FILE)),
        launch_arguments={"camera": "ideal", "namespace": NAMESPACE,
                          "can_channel": hub_url("127.0.0.1", PORT)}.items())
    return LaunchDescription([sim, launch_testing.actions.ReadyToTest()])


class Monitor:
    """A python-can-remote client of the launch's hub: every TRACK_CMD the bridge sends."""

    def __init__(self) -> None:
        self.proto = HarvesterProtocol()
        self.bus: Any = None
        deadline = time.monotonic() + 60.0
        while self.bus is None:
            try:
                self.bus = can.Bus(interface="remote", channel=hub_url("127.0.0.1", PORT))
            except Exception:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.2)
        self.frames: list[tuple[float, Any]] = []

    def poll(self) -> None:
        while (m := self.bus.recv(0.0)) is not None:
            d = self.proto.decode(m)
            if isinstance(d, CommandFrame):
                self.frames.append((time.monotonic(), d))

    def close(self) -> None:
        self.bus.shutdown()


class TestStopPathAcrossProcesses(unittest.TestCase):
    @classmethod
    def setUpClass(cls) -> None:
        cls.ctx = Context()
        rclpy.init(context=cls.ctx)
        cls.node = Node("stop_path_probe", namespace=NAMESPACE, context=cls.ctx)
        cls.xs: list[float] = []
        cls.node.create_subscription(Odometry, "odom",
                                     lambda m: cls.xs.append(m.pose.pose.position.x),
                                     SENSOR_QOS)
        cls.estop = cls.node.create_publisher(Bool, "e_stop", E_STOP_QOS)
        cls.reset = cls.node.create_publisher(Empty, "e_stop/reset", COMMAND_QOS)
        cls.executor = SingleThreadedExecutor(context=cls.ctx)
        cls.executor.add_node(cls.node)
        cls.monitor = Monitor()

    @classmethod
    def tearDownClass(cls) -> None:
        cls.monitor.close()
        cls.executor.shutdown()
        cls.node.destroy_node()
        rclpy.try_shutdown(context=cls.ctx)

    def spin(self, seconds: float, until: Any = None) -> bool:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.02)
            self.monitor.poll()
            if until is not None and until():
                return True
        return until() if until is not None else True

    def driving(self) -> bool:
        recent = self.monitor.frames[-3:]
        return len(recent) == 3 and all(f.mode == Mode.DRIVE for _, f in recent)

    def test_a_can_path_moves_the_vehicle(self) -> None:
        self.assertTrue(self.spin(120.0, lambda: len(self.xs) > 1 and self.xs[-1] - self.xs[0]
                                  > 0.2 and self.driving()),
                        f"no drive through CAN: {len(self.monitor.frames)} frames, "
                        f"{len(self.xs)} odom")

    def test_b_e_stop_stops_within_two_periods(self) -> None:
        self.assertTrue(self.spin(60.0, self.driving), "not driving before the e-stop")
        n0 = len(self.monitor.frames)
        self.estop.publish(Bool(data=True))
        self.assertTrue(self.spin(10.0, lambda: any(
            f.mode == Mode.E_STOP for _, f in self.monitor.frames[n0:])), "no E_STOP frame")
        after = [f for _, f in self.monitor.frames[n0:]]
        first = next(i for i, f in enumerate(after) if f.mode == Mode.E_STOP)
        self.assertLessEqual(first, 2, f"{first} DRIVE frames after the e-stop")
        self.spin(1.0)
        x_stop = self.xs[-1]
        self.spin(2.0)
        self.assertLess(abs(self.xs[-1] - x_stop), 0.005, "the vehicle kept moving")
        self.assertTrue(all(f.command.name == "STOP" for _, f in self.monitor.frames[n0 +
                                                                                      first:]))
        self.estop.publish(Bool(data=False))
        self.spin(0.5)
        self.reset.publish(Empty())
        self.assertTrue(self.spin(30.0, self.driving), "no drive after release and reset")

    def test_c_controller_killed_bridge_watchdog_stops(self) -> None:
        self.assertTrue(self.spin(60.0, self.driving), "not driving before the kill")
        pids = subprocess.run(["pgrep", "-f", f"mpc_controller.*__ns:=/{NAMESPACE}"],
                              capture_output=True, text=True).stdout.split()
        self.assertTrue(pids, "mpc_controller process not found")
        n0 = len(self.monitor.frames)
        for pid in pids:
            os.kill(int(pid), signal.SIGKILL)
        self.assertTrue(self.spin(10.0, lambda: any(
            f.mode == Mode.WATCHDOG for _, f in self.monitor.frames[n0:])), "no WATCHDOG stop")
        after = [f for _, f in self.monitor.frames[n0:]]
        first = next(i for i, f in enumerate(after) if f.mode == Mode.WATCHDOG)
        # bridge.watchdog_periods = 3: at most 3 cyclic DRIVE frames (+1 in flight) first
        self.assertLessEqual(first, 4, f"{first} DRIVE frames after the controller died")
        self.spin(0.5)
        self.assertTrue(all(f.mode != Mode.DRIVE for f in
                            [f for _, f in self.monitor.frames[n0 + first:]]))


@launch_testing.post_shutdown_test()
class TestStopPathShutdown(unittest.TestCase):
    def test_processes_exit_cleanly(self, proc_info: Any) -> None:
        """Every process but the one killed on purpose exits 0 when launch stops them."""
        for info in proc_info:
            if "mpc_controller" in info.process_name:
                continue
            self.assertEqual(info.returncode, 0, f"{info.process_name} exited "
                             f"{info.returncode}")
