"""The stop path in the node cores (no ROS): clocks that jump, an e-stop that is never
forgotten, faults that STOP, signals that cannot interrupt the exit.

Two clocks throughout, as on a Jazzy machine: ``ros`` (ROS time, which jumps in these tests)
and ``mono`` (monotonic seconds, which never does). The bridge runs against the actuator-ECU
emulator on a private python-can virtual bus, with a listener that sees every frame.
"""

from __future__ import annotations

import pytest

pytest.importorskip("can", reason="python-can not installed: pip install -r requirements.txt")
pytest.importorskip("cantools", reason="cantools not installed: pip install -r requirements.txt")

import os
import signal
import uuid
from collections.abc import Iterator
from typing import Any

import can
import numpy as np

from lettuce_harvester.can.config import BusParams, EcuConfig
from lettuce_harvester.can.ecu_emulator import EcuEmulator
from lettuce_harvester.can.protocol import CommandFrame, EcuState, HarvesterProtocol, Mode
from lettuce_harvester.control.commands import TrackCommand
from lettuce_harvester.control.geometry import Pose
from lettuce_harvester.nodes.bridge_core import BridgeCore, bridge_config_from_flat, bridge_groups
from lettuce_harvester.nodes.clock_watch import ClockWatch
from lettuce_harvester.nodes.mpc_core import MpcCore, mpc_config_from_flat, mpc_groups
from lettuce_harvester.nodes.node_params import ParamTable
from lettuce_harvester.stop_signals import StopSignals

P = HarvesterProtocol()
DT = 0.04
HEADS = np.array([[0.0, 1.0 + 0.33 * k] for k in range(12)])  # field frame, on the row


# --------------------------------------------------------------------------- clock watch


def test_clock_watch_sees_backward_and_forward_jumps_only() -> None:
    """Back by more than 1 ms, or ahead of the monotonic clock by more than forward_s, is a
    jump; time running at any rate in between (sim time 10x, paused sim time) is not."""
    w = ClockWatch(forward_s=1.0)
    assert w.observe(100.0, 5.0) is None
    assert w.observe(100.4, 5.04) is None  # sim time 10x faster than wall time
    assert w.observe(100.4, 9.0) is None  # paused sim time
    jump = w.observe(90.4, 9.04)
    assert jump is not None and jump.delta_s == pytest.approx(-10.04) and jump.at_ros_s == 90.4
    assert w.observe(90.44, 9.08) is None
    jump = w.observe(100.5, 9.12)
    assert jump is not None and jump.delta_s == pytest.approx(10.02)
    assert w.jumps == 2
    w.rebase(0.0, 10.0)
    assert w.observe(0.04, 10.04) is None


# --------------------------------------------------------------------------- MPC core


def mpc(**over: Any) -> MpcCore:
    return MpcCore(ParamTable(mpc_groups(), mpc_config_from_flat, over).config)


def feed(core: MpcCore, ros: float, mono: float, y: float, stamp: float | None = None,
         odom: bool = True, camera: bool = True) -> None:
    """Odometry at y and the heads ahead in the vehicle frame, stamped ``stamp`` (= ros)."""
    stamp = ros if stamp is None else stamp
    if odom:
        core.on_odom(stamp, Pose(0.0, y, 0.0), ros, mono)
    if camera:
        pts = HEADS - [0.0, y]
        core.on_detections(stamp, pts[(pts[:, 1] > 0.8) & (pts[:, 1] < 1.4)], ros, mono)


def drive_mpc(core: MpcCore, ros0: float, mono0: float, steps: int,
              y0: float = 0.0) -> list[Any]:
    out = []
    for k in range(steps):
        ros, mono = ros0 + k * DT, mono0 + k * DT
        feed(core, ros, mono, y0 + 0.0024 * k)
        out.append(core.step(ros, mono))
    return out


@pytest.mark.parametrize("jump_s", [-10.0, 10.0])
def test_mpc_stops_on_a_clock_jump_until_inputs_stamped_after_it(jump_s: float) -> None:
    """ROS time jumps by -10 s / +10 s while inputs keep coming: STOP (clock_jump) at once;
    inputs stamped on the old timeline are refused; control resumes once odometry and
    detections stamped after the jump have both arrived."""
    core = mpc()
    steps = drive_mpc(core, 50.0, 1000.0, 25)
    assert steps[-1].command != TrackCommand.STOP
    ros_j, mono_j = 50.0 + 25 * DT + jump_s, 1000.0 + 25 * DT
    # an old-timeline message still in flight, then the first step on the new timeline
    old_stamp = 50.0 + 24 * DT
    feed(core, ros_j, mono_j, 0.06, stamp=old_stamp)
    first = core.step(ros_j, mono_j)
    assert (first.command, first.status) == (TrackCommand.STOP, "clock_jump")
    assert core.counters["clock_jumps"] == 1
    # odometry only, on the new timeline: still STOP
    core.on_odom(ros_j + DT, Pose(0.0, 0.062, 0.0), ros_j + DT, mono_j + DT)
    assert core.step(ros_j + DT, mono_j + DT).status == "clock_jump"
    # old stamps are refused now (future ones for a backward jump, pre-jump for a forward one)
    assert not core.on_detections(old_stamp, np.zeros((0, 2)), ros_j + DT, mono_j + DT)
    after = drive_mpc(core, ros_j + 2 * DT, mono_j + 2 * DT, 20, y0=0.065)
    assert after[0].status != "clock_jump"
    assert after[-1].command != TrackCommand.STOP


@pytest.mark.parametrize("jump_s", [-10.0, 10.0])
def test_mpc_stops_within_the_timeouts_when_inputs_end_at_a_jump(jump_s: float) -> None:
    """The failure seen on Jazzy: after a backward jump nothing was ever stale and RIGHT was
    held for 12 s. Now the inputs stop at the jump: every step from the jump on is STOP."""
    core = mpc()
    drive_mpc(core, 50.0, 1000.0, 25)
    statuses = []
    for k in range(300):  # 12 s, as in the report
        ros, mono = 51.0 + jump_s + k * DT, 1001.0 + k * DT
        statuses.append(core.step(ros, mono))
    assert all(s.command == TrackCommand.STOP for s in statuses)


def test_mpc_staleness_runs_on_the_monotonic_clock() -> None:
    """ROS time standing still (a paused /clock) cannot keep old odometry fresh: STOP after
    node.odom_timeout_s of monotonic time without a new message."""
    core = mpc()
    drive_mpc(core, 50.0, 1000.0, 25)
    ros = 50.0 + 24 * DT
    out = [core.step(ros, 1000.0 + 24 * DT + k * DT) for k in range(1, 12)]
    stale = [s for s in out if s.status == "stale_odom"]
    assert stale and all(s.command == TrackCommand.STOP for s in stale)
    first = [s.status for s in out].index("stale_odom")
    assert first * DT <= 0.25 + DT  # within the timeout (+ one period)


def test_mpc_jump_reported_by_rclpy_is_the_same_reaction() -> None:
    """``on_clock_jump`` (rclpy's jump callback) drops the old timeline like a detected jump."""
    core = mpc()
    drive_mpc(core, 50.0, 1000.0, 10)
    core.on_clock_jump(5.0, 1000.5)
    assert core.step(5.0, 1000.5).status == "clock_jump"
    assert not core.on_odom(4.9, Pose(0.0, 0.0, 0.0), 5.0, 1000.5)  # before the jump
    assert core.rejected["odom_before_clock_jump"] == 1
    assert core.counters["clock_jumps"] == 1


# --------------------------------------------------------------------------- bridge core


class Rig:
    """BridgeCore + ECU emulator + a listener on one private virtual bus."""

    def __init__(self, **over: Any) -> None:
        self.channel = f"stop-{uuid.uuid4().hex}"
        flat = {"bus.interface": "virtual", "bus.channel": self.channel, **over}
        self.core = BridgeCore(ParamTable(bridge_groups(), bridge_config_from_flat,
                                          flat).config)
        self.listener = can.Bus(interface="virtual", channel=self.channel)
        self.ecu = EcuEmulator(EcuConfig(bus=BusParams(interface="virtual",
                                                       channel=self.channel)), protocol=P)
        self.mono = 100.0
        self.ros = 500.0
        self.frames: list[CommandFrame] = []

    def up(self) -> Rig:
        assert self.core.configure(self.mono) and self.core.activate(self.mono)
        return self

    def run(self, seconds: float, command: TrackCommand | None = None, dt: float = 0.01,
            ecu: bool = True) -> list[CommandFrame]:
        """Tick every dt (monotonic and ROS time advance together); a command every 0.04 s."""
        out = []
        n = round(seconds / dt)
        for k in range(n):
            if command is not None and k % round(DT / dt) == 0:
                self.core.on_command(int(command), self.mono)
            self.core.tick(self.mono, self.ros)
            if ecu:
                self.ecu.tick(self.mono)
            out.extend(self.drain())
            self.mono += dt
            self.ros += dt
        return out

    def drain(self) -> list[CommandFrame]:
        out = []
        while (m := self.listener.recv(0.0)) is not None:
            d = P.decode(m)
            if isinstance(d, CommandFrame):
                out.append(d)
        self.frames.extend(out)
        return out

    def close(self) -> None:
        self.core.cleanup(self.mono)
        self.ecu.bus.close()
        self.listener.shutdown()


@pytest.fixture
def rig() -> Iterator[Rig]:
    r = Rig()
    yield r
    r.close()


def test_bridge_drives_then_watchdog_stops_on_monotonic_time_after_a_backward_jump(
        rig: Rig) -> None:
    """The failure seen on Jazzy: after a backward ROS jump of J s with no new commands the
    bridge sent DRIVE for J s. Now: STOP within the command timeout (3 x 40 ms) of monotonic
    time, whatever ROS time does."""
    rig.up()
    assert rig.run(0.5, TrackCommand.LEFT)[-1].mode == Mode.DRIVE
    assert rig.ecu.tracks == TrackCommand.LEFT
    rig.ros -= 10.0  # the jump; no command from now on
    frames = rig.run(0.3)
    drive = [f for f in frames if f.mode == Mode.DRIVE]
    assert len(drive) <= 4 and frames[-1].mode != Mode.DRIVE  # within 0.12 s + a period
    assert rig.ecu.tracks == TrackCommand.STOP


@pytest.mark.parametrize("jump_s", [-10.0, 10.0])
def test_bridge_holds_stop_after_a_jump_until_a_newer_command(rig: Rig, jump_s: float) -> None:
    """A ROS jump seen between ticks: STOP at once, held although the last command is still
    within the watchdog; the next command received drives again."""
    rig.up()
    rig.run(0.3, TrackCommand.RIGHT)
    rig.core.on_command(int(TrackCommand.RIGHT), rig.mono)
    rig.ros += jump_s
    rig.core.tick(rig.mono, rig.ros)
    assert rig.drain()[-1].mode == Mode.WATCHDOG
    assert rig.core.counters["clock_jumps"] == 1
    assert rig.run(0.2, TrackCommand.RIGHT)[-1].mode == Mode.DRIVE


def test_e_stop_survives_every_lifecycle_transition(rig: Rig) -> None:
    """E-stop pressed while driving, then deactivate -> cleanup -> configure -> activate with
    fresh commands: STOP(E_STOP) all along, since the button was never released and reset."""
    rig.up()
    rig.run(0.3, TrackCommand.STRAIGHT)
    rig.core.on_e_stop(True, rig.mono)
    assert rig.drain()[-1].mode == Mode.E_STOP
    rig.core.deactivate(rig.mono)
    rig.core.cleanup(rig.mono)
    assert rig.core.configure(rig.mono) and rig.core.activate(rig.mono)
    frames = rig.run(0.5, TrackCommand.STRAIGHT)
    assert frames and all(f.command == TrackCommand.STOP for f in frames)
    assert frames[-1].mode == Mode.E_STOP
    assert rig.ecu.tracks == TrackCommand.STOP
    assert not rig.core.on_e_stop_reset(rig.mono)  # still pressed
    rig.core.on_e_stop(False, rig.mono)
    assert all(f.mode == Mode.E_STOP for f in rig.run(0.2, TrackCommand.STRAIGHT))
    assert rig.core.on_e_stop_reset(rig.mono)
    assert rig.run(0.2, TrackCommand.STRAIGHT)[-1].mode == Mode.DRIVE


def test_e_stop_while_unconfigured_is_latched(rig: Rig) -> None:
    """An e-stop that arrives before configure (a late-starting bridge gets the transient-local
    sample first): after configure + activate the tracks stay stopped."""
    rig.core.on_e_stop(True, rig.mono)
    assert rig.core.diagnostics("can_bridge").values["e_stop_latched"] is True
    rig.up()
    frames = rig.run(0.4, TrackCommand.LEFT)
    assert frames and all(f.mode == Mode.E_STOP for f in frames)
    rig.core.on_e_stop(False, rig.mono)
    assert rig.core.on_e_stop_reset(rig.mono)
    assert rig.run(0.2, TrackCommand.LEFT)[-1].mode == Mode.DRIVE


def test_e_stop_reset_while_unconfigured_needs_a_released_button() -> None:
    r = Rig()
    try:
        r.core.on_e_stop(True, r.mono)
        assert not r.core.on_e_stop_reset(r.mono)
        r.core.on_e_stop(False, r.mono)
        assert r.core.on_e_stop_reset(r.mono)
        r.up()
        assert r.run(0.3, TrackCommand.LEFT)[-1].mode == Mode.DRIVE
    finally:
        r.close()


def test_e_stop_publisher_that_cannot_be_heard_latches(rig: Rig) -> None:
    """An incompatible e_stop publisher means presses would be lost: latched as pressed."""
    rig.up()
    rig.run(0.2, TrackCommand.LEFT)
    rig.core.on_e_stop_unheard(rig.mono)
    assert rig.run(0.2, TrackCommand.LEFT)[-1].mode == Mode.E_STOP
    assert rig.core.counters["e_stop_unheard_publishers"] == 1


def test_silent_ecu_stops_the_tracks_and_resumes_only_on_a_new_command(rig: Rig) -> None:
    """No TRACK_STATUS for status_timeout_s (0.25 s): STOP(STATUS_LOST) although commands are
    fresh; no DRIVE before the first status either; when the ECU is heard again, driving
    resumes with the next command."""
    assert rig.core.configure(rig.mono) and rig.core.activate(rig.mono)
    early = rig.run(0.2, TrackCommand.LEFT, ecu=False)
    assert early and all(f.mode != Mode.DRIVE for f in early)
    assert rig.run(0.3, TrackCommand.LEFT)[-1].mode == Mode.DRIVE
    frames = rig.run(0.5, TrackCommand.LEFT, ecu=False)  # the ECU goes silent
    modes = [f.mode for f in frames]
    assert modes[-1] == Mode.STATUS_LOST
    assert modes.index(Mode.STATUS_LOST) <= (0.25 + 0.05) / DT + 1
    back = rig.run(0.4, TrackCommand.LEFT)
    assert back[-1].mode == Mode.DRIVE


def _status(rig: Rig, k: int, left: bool, right: bool,
            state: EcuState = EcuState.ACTIVE) -> None:
    rig.listener.send(P.encode_status(left, right, state, 0, k % 16, 0))  # type: ignore


def test_track_mismatch_latches_stop_until_faults_reset() -> None:
    """A stuck relay (status keeps reporting RIGHT while STRAIGHT is commanded) for longer than
    mismatch_tolerance_s: STOP(TRACK_FAULT) latched; commands do not clear it; a reset is
    refused while the tracks still differ from the STOP sent, accepted once they agree."""
    r = Rig()
    try:
        r.up()
        k = 0
        for _ in range(30):  # 0.3 s of a relay that does not follow
            r.core.on_command(int(TrackCommand.STRAIGHT), r.mono)
            _status(r, k, left=True, right=False)
            k += 1
            r.core.tick(r.mono, r.ros)
            r.drain()
            r.mono += 0.01
            r.ros += 0.01
        bridge = r.core.bridge
        assert bridge.track_fault.latched and bridge.mode == Mode.TRACK_FAULT
        assert r.frames[-1].command == TrackCommand.STOP
        for _ in range(30):  # the relay is now stuck closed: still RIGHT while STOP is sent
            _status(r, k, left=True, right=False)
            k += 1
            r.core.tick(r.mono, r.ros)
            r.mono += 0.01
        assert not r.core.on_faults_reset(r.mono)
        for _ in range(5):  # relays open at last
            _status(r, k, left=False, right=False)
            k += 1
            r.core.tick(r.mono, r.ros)
            r.mono += 0.01
        assert r.core.on_faults_reset(r.mono)
        assert r.core.bridge.mode != Mode.DRIVE  # not before a command newer than the reset
        r.core.on_command(int(TrackCommand.STRAIGHT), r.mono + 0.001)
        assert r.core.bridge.mode == Mode.DRIVE
        d = r.core.diagnostics("can_bridge").values
        assert int(d["fault_resets_refused"]) == 1
    finally:
        r.close()


def test_cleanup_leaves_stop_as_the_last_frame(rig: Rig) -> None:
    rig.up()
    rig.run(0.2, TrackCommand.RIGHT)
    rig.core.cleanup(rig.mono)
    frames = rig.drain()
    assert frames and frames[-1].command == TrackCommand.STOP


# --------------------------------------------------------------------------- signals


def test_stop_signals_never_raise() -> None:
    """SIGINT twice and SIGTERM (a terminal's Ctrl-C, then launch's own SIGINT, then its
    SIGTERM): noted, no KeyboardInterrupt, no exit."""
    old = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        stop = StopSignals().install()
        for sig in (signal.SIGINT, signal.SIGINT, signal.SIGTERM):
            os.kill(os.getpid(), sig)
        for _ in range(100):  # handlers run between bytecodes of the main thread
            if len(stop.received) == 3:
                break
        assert stop.requested and stop.received == [signal.SIGINT, signal.SIGINT,
                                                      signal.SIGTERM]
    finally:
        for s, h in old.items():
            signal.signal(s, h)
