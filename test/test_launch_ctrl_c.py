"""(d) A terminal's Ctrl-C on ``ros2 launch lettuce_harvester sim.launch.py``: SIGINT to the
whole process group (launch and every node at once, then launch's own SIGINT to each node).

Every process must exit cleanly (launch says "process has finished cleanly" for each, no
"process has died", no traceback), and the last TRACK_CMD on the bus must be STOP. A monitor
connected to the launch's can_hub (127.0.0.1, a free port) reads the bus; the hub keeps
relaying while a client is connected, so the bridge's last frame reaches it.

Needs ROS 2 Jazzy with this package built and sourced (``ros2 pkg prefix lettuce_harvester``);
skips otherwise. SIGTERM to the group and a lifecycle shutdown are covered the same way.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import time
import uuid
from typing import Any

import pytest

pytest.importorskip("rclpy", reason="rclpy not installed: ROS 2 Jazzy tests run on a ROS "
                    "machine")
can = pytest.importorskip("can", reason="python-can not installed")
pytest.importorskip("can_remote", reason="python-can-remote not installed")

from lettuce_harvester.can.hub import hub_url  # noqa: E402
from lettuce_harvester.can.protocol import CommandFrame, HarvesterProtocol, Mode  # noqa: E402

P = HarvesterProtocol()
NODES = ("can_hub", "sim_vehicle", "camera_node", "mpc_controller", "can_bridge")


def _installed() -> bool:
    if shutil.which("ros2") is None:
        return False
    r = subprocess.run(["ros2", "pkg", "prefix", "lettuce_harvester"], capture_output=True,
                       timeout=60)
    return r.returncode == 0


pytestmark = pytest.mark.skipif(not _installed(), reason="ros2 or the built lettuce_harvester "
                                "package is not on this machine")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Launch:
    """``ros2 launch`` in its own session (process group), as a terminal runs it."""

    def __init__(self, *args: str) -> None:
        self.port = _free_port()
        self.ns = f"cc_{uuid.uuid4().hex[:8]}"
        self.proc = subprocess.Popen(
            ["ros2", "launch", "lettuce_harvester", "sim.launch.py", "camera:=ideal",
             f"namespace:={self.ns}", f"can_channel:={hub_url('127.0.0.1', self.port)}",
             *args],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
            start_new_session=True)
        self.bus: Any = None
        self.frames: list[CommandFrame] = []

    def connect(self, timeout_s: float = 60.0) -> None:
        deadline = time.monotonic() + timeout_s
        while self.bus is None:
            try:
                self.bus = can.Bus(interface="remote", channel=hub_url("127.0.0.1", self.port))
            except Exception:
                if time.monotonic() > deadline or self.proc.poll() is not None:
                    raise
                time.sleep(0.2)

    def read(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end and self.bus is not None:
            try:
                m = self.bus.recv(0.05)
            except Exception:  # the hub has gone (after its linger): nothing more to read
                self.close_bus()
                return
            if m is not None:
                d = P.decode(m)
                if isinstance(d, CommandFrame):
                    self.frames.append(d)

    def wait_driving(self, timeout_s: float = 90.0) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.read(0.2)
            if len(self.frames) >= 3 and all(f.mode == Mode.DRIVE for f in self.frames[-3:]):
                return
        pytest.fail(f"never drove through CAN: {self.frames[-5:]}")

    def group_signal(self, sig: int, times: int = 1) -> None:
        for _ in range(times):
            os.killpg(self.proc.pid, sig)
            time.sleep(0.05)

    def signal_nodes(self, sig: int) -> None:
        """``sig`` to every process launch started (not to launch itself)."""
        pids = subprocess.run(["pgrep", "-g", str(self.proc.pid)], capture_output=True,
                              text=True).stdout.split()
        for pid in map(int, pids):
            if pid != self.proc.pid:
                os.kill(pid, sig)

    def finish(self, timeout_s: float = 60.0) -> str:
        try:
            self.read(1.5)  # the frames sent while stopping
            out, _ = self.proc.communicate(timeout=timeout_s)
        finally:
            if self.proc.poll() is None:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()
            self.close_bus()
        return out

    def close_bus(self) -> None:
        """Shut the client down; its socket may be gone with the hub, and then python-can's
        ``__del__`` would try again later and print an ignored exception: mark it shut down
        (``BusABC.shutdown``) when the client's own shutdown fails."""
        bus, self.bus = self.bus, None
        if bus is None:
            return
        try:
            bus.shutdown()
        except Exception:
            can.BusABC.shutdown(bus)


def _assert_clean(out: str, launch: Launch) -> None:
    assert "Traceback" not in out, out[-4000:]
    assert "process has died" not in out, out[-4000:]
    for name in NODES:
        assert f"[{name}-" in out and "finished cleanly" in out, out[-4000:]
    assert out.count("process has finished cleanly") == len(NODES), out[-4000:]
    assert launch.frames and launch.frames[-1].command.name == "STOP", launch.frames[-5:]


def test_terminal_ctrl_c_gives_clean_exits_and_stop_last() -> None:
    """SIGINT twice to the group, as a terminal's Ctrl-C plus launch's own SIGINT."""
    launch = Launch()
    try:
        launch.connect()
        launch.wait_driving()
        launch.group_signal(signal.SIGINT, 2)
    finally:
        out = launch.finish()
    assert launch.proc.returncode == 0, out[-4000:]
    _assert_clean(out, launch)


def test_sigterm_to_every_node_gives_clean_exits_and_stop_last() -> None:
    """SIGTERM to each process (a service manager stopping them): each exits 0, and launch,
    with nothing left to run, exits 0 too."""
    launch = Launch()
    try:
        launch.connect()
        launch.wait_driving()
        launch.signal_nodes(signal.SIGTERM)
    finally:
        out = launch.finish()
    assert launch.proc.returncode == 0, out[-4000:]
    _assert_clean(out, launch)


def test_lifecycle_shutdown_ends_the_bridge_process_cleanly() -> None:
    """``ros2 lifecycle set /<ns>/can_bridge shutdown``: STOP on the bus, the bridge exits 0
    (launch: finished cleanly); the rest then stop with Ctrl-C."""
    launch = Launch()
    try:
        launch.connect()
        launch.wait_driving()
        r = subprocess.run(["ros2", "lifecycle", "set", f"/{launch.ns}/can_bridge",
                            "shutdown"], capture_output=True, text=True, timeout=60)
        assert r.returncode == 0, r.stdout + r.stderr
        launch.read(2.0)
        assert launch.frames[-1].command.name == "STOP"
        launch.group_signal(signal.SIGINT, 2)
    finally:
        out = launch.finish()
    assert "[can_bridge-" in out and "Traceback" not in out
    assert "process has died" not in out, out[-4000:]
