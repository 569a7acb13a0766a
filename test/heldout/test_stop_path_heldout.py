"""Held-out black-box tests for the safety stop path of lettuce_harvester.

These cases were written from the issue's requirements and the public interface only, without
reading the implementation (lettuce_harvester/) or its own tests (test/). They must never be
used to tune the code. Each test's docstring names the requirement it checks:

R1 time jumps / monotonic staleness, R2 e-stop latched across lifecycle, R3 faults acted on
(STATUS_LOST, TRACK_FAULT), R4 STOP on the bus before the bridge goes away, R5 command watchdog.

Time is simulated: `mono` is the monotonic clock (starts at 100 s), `ros` is ROS time (starts at
5000 s for the bridge, 1000 s for the MPC) and can be made to jump. Tolerances allow one control
period (0.04 s) of slack plus one bridge tick (0.01 s) on top of each documented bound.
"""

from __future__ import annotations

import importlib
import os
import signal
import time
import uuid
from collections.abc import Callable, Iterator

import can
import numpy as np
import pytest

from lettuce_harvester.can.config import BusParams, EcuConfig, EcuParams
from lettuce_harvester.can.ecu_emulator import EcuEmulator
from lettuce_harvester.can.protocol import (
    CommandFrame,
    EcuFault,
    EcuState,
    HarvesterProtocol,
    Mode,
    StatusFrame,
)
from lettuce_harvester.control.commands import TrackCommand
from lettuce_harvester.control.geometry import Pose
from lettuce_harvester.nodes.bridge_core import BridgeCore, bridge_config_from_flat, bridge_groups
from lettuce_harvester.nodes.mpc_core import MpcCore, mpc_config_from_flat, mpc_groups
from lettuce_harvester.nodes.node_params import ParamTable

# Documented parameters (config/can_bridge.yaml, config/nodes.yaml, config/mpc.yaml).
PERIOD = 0.04  # bridge.period_s and the MPC control period
TICK = 0.01  # node.tick_period_s of the bridge
WATCHDOG = 3 * PERIOD  # bridge.watchdog_periods * period_s
STATUS_TIMEOUT = 0.25  # bridge.status_timeout_s
MISMATCH_TOL = 0.2  # bridge.mismatch_tolerance_s
ODOM_TIMEOUT = 0.25  # node.odom_timeout_s (MPC)
DET_TIMEOUT = 0.5  # node.detections_timeout_s (MPC)
EPS = 1e-6
JUMPS = [-10.0, +10.0]


# --------------------------------------------------------------------------------------------
# Bridge rig: BridgeCore + a listener on the bus + an ECU (emulator, scripted, or none).
# --------------------------------------------------------------------------------------------


def is_drive(f: CommandFrame) -> bool:
    """A frame that drives at least one track."""
    return bool(f.left_on or f.right_on)


class Rig:
    def __init__(self, ecu: str = "emulator", overrides: dict | None = None) -> None:
        self.chan = f"heldout-{uuid.uuid4().hex}"
        flat = {"bus.interface": "virtual", "bus.channel": self.chan}
        flat.update(overrides or {})
        self.cfg = ParamTable(bridge_groups(), bridge_config_from_flat, flat).config
        self.proto = HarvesterProtocol()
        self.listener = can.Bus(interface="virtual", channel=self.chan)
        self.core = BridgeCore(self.cfg)
        self.ecu = None
        self.sender = None
        if ecu == "emulator":
            self.ecu = EcuEmulator(
                EcuConfig(bus=BusParams(interface="virtual", channel=self.chan), ecu=EcuParams())
            )
        elif ecu == "scripted":
            self.sender = can.Bus(interface="virtual", channel=self.chan)
        self.ecu_alive = True
        # scripted ECU: report(rig) -> (left_on, right_on, state, faults); corrupt in {None,...}
        self.report = None
        self.corrupt = None
        self.sts_counter = 0
        self.next_sts = None
        self.last_reported = None
        self.good_status_times: list[float] = []
        self.t = 100.0
        self.ros = 5000.0
        self.frames: list[tuple[float, CommandFrame]] = []
        self.statuses: list[tuple[float, StatusFrame]] = []
        self.cmd_history: list[tuple[float, bool, bool]] = []
        self.last_cmd_t = None

    # -- bus -----------------------------------------------------------------------------
    def drain(self) -> None:
        while True:
            m = self.listener.recv(timeout=0)
            if m is None:
                return
            d = self.proto.decode(m)
            if isinstance(d, CommandFrame):
                self.frames.append((self.t, d))
                self.cmd_history.append((self.t, bool(d.left_on), bool(d.right_on)))
            elif isinstance(d, StatusFrame):
                self.statuses.append((self.t, d))

    def last_cmd_frame(self) -> CommandFrame | None:
        return self.frames[-1][1] if self.frames else None

    def _scripted(self) -> None:
        if self.sender is None or self.report is None or not self.ecu_alive:
            return
        rep = self.report(self)
        due = self.next_sts is None or self.t >= self.next_sts - EPS or rep != self.last_reported
        if not due:
            return
        left, right, state, faults = rep
        last = self.last_cmd_frame()
        cmd_counter = last.counter if last is not None else 0
        if self.corrupt == "frozen_counter":
            counter = (self.sts_counter - 1) % 16  # repeats the last counter, never advances
        else:
            counter = self.sts_counter
            self.sts_counter = (self.sts_counter + 1) % 16
        msg = self.proto.encode_status(left, right, state, faults, counter, cmd_counter)
        if self.corrupt == "bad_crc":
            data = bytearray(msg.data)
            data[0] ^= 0x5A
            msg.data = data
        if self.corrupt is None:
            self.good_status_times.append(self.t)
        self.sender.send(msg)
        self.last_reported = rep
        self.next_sts = self.t + PERIOD

    # -- time ------------------------------------------------------------------------------
    def tick(self, dt: float = TICK, ros_dt: float | None = None) -> None:
        self.t += dt
        self.ros += dt if ros_dt is None else ros_dt
        if self.ecu is not None and self.ecu_alive:
            self.ecu.tick(self.t)
        self._scripted()
        self.core.tick(self.t, self.ros)
        self.drain()

    def command(self, cmd: TrackCommand) -> bool:
        ok = self.core.on_command(int(cmd), self.t)
        self.last_cmd_t = self.t
        self.drain()
        return ok

    def run(
        self, duration: float, cmd: TrackCommand | None = None, ros_dt: float | None = None
    ) -> None:
        """Tick every 0.01 s for `duration`; offer `cmd` every 0.04 s (before the tick)."""
        n = round(duration / TICK)
        for i in range(n):
            if cmd is not None and i % 4 == 0:
                self.command(cmd)
            self.tick(ros_dt=ros_dt)

    def start(self) -> None:
        assert self.core.configure(self.t)
        assert self.core.activate(self.t)
        self.drain()

    def warm_up(
        self, cmd: TrackCommand = TrackCommand.STRAIGHT, duration: float = 0.4
    ) -> None:
        """Start and drive `cmd` normally; asserts the precondition that it really drives."""
        self.start()
        self.run(duration, cmd)
        last = self.last_cmd_frame()
        assert last is not None and last.mode == Mode.DRIVE and last.command == cmd, (
            f"precondition: bridge should drive {cmd!r} with a healthy ECU, last frame {last}"
        )

    def frames_after(self, t0: float) -> list[tuple[float, CommandFrame]]:
        return [(t, f) for (t, f) in self.frames if t > t0 + EPS]

    def diag(self) -> dict:
        return self.core.bridge.diagnostics()

    def close(self) -> None:
        try:
            if self.core.state != "unconfigured":
                self.core.cleanup(self.t)
        except Exception:
            pass
        for b in (self.listener, self.sender):
            if b is not None:
                try:
                    b.shutdown()
                except Exception:
                    pass
        if self.ecu is not None:
            try:
                self.ecu.bus.close()
            except Exception:
                pass


def follow(rig: Rig) -> tuple:
    """Scripted healthy ECU: relays do what the last command frame says."""
    last = rig.last_cmd_frame()
    if last is None:
        return (False, False, EcuState.WAITING, EcuFault(0))
    return (bool(last.left_on), bool(last.right_on), EcuState.ACTIVE, EcuFault(0))


RigFactory = Callable[..., "Rig"]


@pytest.fixture
def rigs() -> Iterator[RigFactory]:
    made: list[Rig] = []

    def factory(**kw: object) -> Rig:
        r = Rig(**kw)
        made.append(r)
        return r

    yield factory
    for r in made:
        r.close()


def assert_all_stop(frames: list, what: str) -> None:
    bad = [(round(t, 3), f) for (t, f) in frames if is_drive(f)]
    assert not bad, f"{what}: driving frames seen: {bad[:5]}"


def assert_cyclic(frames: list, t_from: float, t_to: float, what: str) -> None:
    """STOP must be *sent* every period, not merely no DRIVE: >= 1 frame per 2 periods."""
    n = len([1 for (t, _) in frames if t_from < t <= t_to])
    need = int((t_to - t_from) / (2 * PERIOD))
    assert n >= need, f"{what}: only {n} frames in {t_to - t_from:.2f} s (need >= {need})"


# --------------------------------------------------------------------------------------------
# R5: command watchdog
# --------------------------------------------------------------------------------------------


def test_bridge_baseline_drives_with_ecu(rigs: RigFactory) -> None:
    """Sanity (precondition of all bridge cases): fresh commands + a healthy ECU -> DRIVE frames
    with the commanded tracks, and the ECU's relays follow."""
    rig = rigs()
    rig.warm_up(TrackCommand.STRAIGHT)
    assert rig.ecu.tracks == TrackCommand.STRAIGHT


@pytest.mark.parametrize("ros_mode", ["normal", "frozen"])
def test_bridge_watchdog_stops_held_turn(rigs: RigFactory, ros_mode: str) -> None:
    """R5 + R1: no fresh command for 3 * 0.04 s (monotonic) -> STOP frames with mode WATCHDOG,
    sent every period, never a held RIGHT; also when ROS time stands still."""
    rig = rigs()
    rig.warm_up(TrackCommand.RIGHT)
    t_last = rig.last_cmd_t
    rig.run(1.0, None, ros_dt=0.0 if ros_mode == "frozen" else None)
    bound = t_last + WATCHDOG + PERIOD + TICK
    assert_all_stop(rig.frames_after(bound), "after the watchdog bound")
    stops = [(t, f) for (t, f) in rig.frames_after(t_last) if not is_drive(f)]
    assert stops and stops[0][0] <= bound + EPS, "no STOP frame within the watchdog bound"
    assert stops[0][1].mode == Mode.WATCHDOG, f"first STOP mode {stops[0][1].mode!r}"
    assert_cyclic(rig.frames, bound, rig.t, "STOP after watchdog")
    assert rig.ecu.tracks == TrackCommand.STOP


def test_bridge_refused_commands_do_not_feed_watchdog(rigs: RigFactory) -> None:
    """R5: only a valid command is 'fresh': invalid values (refused) must not keep the last turn
    alive; the watchdog still trips within 3 periods of the last valid command."""
    rig = rigs()
    rig.warm_up(TrackCommand.LEFT)
    t_last = rig.last_cmd_t
    bad_values = [4, 7, -1, 255]
    for i in range(100):
        if i % 4 == 0:
            ok = rig.core.on_command(bad_values[(i // 4) % len(bad_values)], rig.t)
            assert ok is False, "an invalid command value was accepted"
        rig.tick()
    assert_all_stop(rig.frames_after(t_last + WATCHDOG + PERIOD + TICK), "refused commands only")


# --------------------------------------------------------------------------------------------
# R1: ROS time jumps at the bridge
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("detect", ["tick", "callback"])
@pytest.mark.parametrize("jump", JUMPS)
def test_bridge_ros_jump_stops_until_new_command(
    rigs: RigFactory, jump: float, detect: str
) -> None:
    """R1: a ROS-time jump (-10 s / +10 s), seen through tick(ros_s) or on_clock_jump, gives STOP
    at once (one period slack) and for as long as no new command arrives (not for J s of DRIVE);
    a command received after the jump drives again."""
    rig = rigs()
    rig.warm_up(TrackCommand.STRAIGHT)
    rig.command(TrackCommand.STRAIGHT)
    if detect == "callback":
        rig.t += 0.002
        rig.ros += 0.002 + jump
        rig.core.on_clock_jump(rig.t, rig.ros)
        rig.drain()
        t_jump = rig.t
        rig.run(1.5)
    else:
        rig.tick(ros_dt=TICK + jump)
        t_jump = rig.t
        rig.run(1.5)
    after = rig.frames_after(t_jump + PERIOD + TICK)
    assert after, "bridge fell silent after the jump"
    assert_all_stop(after, f"after a {jump:+} s ROS jump with no new command")
    assert_cyclic(rig.frames, t_jump + PERIOD, rig.t, "STOP after jump")
    assert rig.ecu.tracks == TrackCommand.STOP
    # liveness: a command after the jump drives again
    t_new = rig.t
    rig.run(0.3, TrackCommand.STRAIGHT)
    assert any(
        f.mode == Mode.DRIVE and f.command == TrackCommand.STRAIGHT
        for (_, f) in rig.frames_after(t_new)
    ), "no DRIVE after a command following the jump"


def test_bridge_command_queued_before_jump_does_not_drive(rigs: RigFactory) -> None:
    """R1: a command received before the jump (here a change LEFT -> STRAIGHT just before
    on_clock_jump) must not drive after the jump; only a command after it does."""
    rig = rigs()
    rig.warm_up(TrackCommand.LEFT)
    rig.run(0.02)
    rig.command(TrackCommand.STRAIGHT)
    rig.t += 0.002
    rig.ros += 0.002 - 10.0
    rig.core.on_clock_jump(rig.t, rig.ros)
    rig.drain()
    t_jump = rig.t
    rig.run(0.5)
    assert_all_stop(rig.frames_after(t_jump), "command queued before the jump")


# --------------------------------------------------------------------------------------------
# R2: e-stop latched in every state
# --------------------------------------------------------------------------------------------


def test_estop_stops_at_once_and_ignores_commands(rigs: RigFactory) -> None:
    """R2: e-stop pressed while active -> STOP frames with mode E_STOP within one period, for as
    long as commands keep coming."""
    rig = rigs()
    rig.warm_up(TrackCommand.STRAIGHT)
    t_press = rig.t
    rig.core.on_e_stop(True, rig.t)
    rig.drain()
    rig.run(0.6, TrackCommand.STRAIGHT)
    after = rig.frames_after(t_press - EPS)
    assert after and after[0][0] <= t_press + PERIOD + TICK
    assert after[0][1].mode == Mode.E_STOP, f"first frame after press: {after[0][1]}"
    assert_all_stop(after, "e-stop pressed")
    assert rig.diag()["e_stop_latched"] is True
    assert rig.ecu.tracks == TrackCommand.STOP


def test_estop_short_press_between_ticks_is_latched(rigs: RigFactory) -> None:
    """R2: a press released again before the next tick (contact bounce, a short slap) is still
    latched: STOP until a reset, although the button reads released at every tick."""
    rig = rigs()
    rig.warm_up(TrackCommand.STRAIGHT)
    t_press = rig.t
    rig.core.on_e_stop(True, rig.t)
    rig.core.on_e_stop(False, rig.t + 0.001)
    rig.drain()
    rig.run(0.5, TrackCommand.STRAIGHT)
    assert_all_stop(rig.frames_after(t_press + PERIOD + TICK), "short e-stop press")
    assert rig.diag()["e_stop_latched"] is True


def test_estop_latched_until_reset_with_button_released(rigs: RigFactory) -> None:
    """R2: a reset while the button is pressed is refused; releasing the button alone does not
    clear the latch; both keep STOP with fresh commands."""
    rig = rigs()
    rig.warm_up(TrackCommand.STRAIGHT)
    t_press = rig.t
    rig.core.on_e_stop(True, rig.t)
    rig.run(0.2, TrackCommand.STRAIGHT)
    assert rig.core.on_e_stop_reset(rig.t) is False, "reset accepted while pressed"
    rig.run(0.2, TrackCommand.STRAIGHT)
    rig.core.on_e_stop(False, rig.t)
    rig.run(0.4, TrackCommand.STRAIGHT)
    assert_all_stop(rig.frames_after(t_press), "pressed / refused reset / released without reset")
    assert rig.diag()["e_stop_latched"] is True


def test_estop_reset_then_only_new_command_drives(rigs: RigFactory) -> None:
    """R2 + R3: after release + reset, driving resumes only with a command received after the
    reset; a command received just before the reset must not drive."""
    rig = rigs()
    rig.warm_up(TrackCommand.STRAIGHT)
    rig.core.on_e_stop(True, rig.t)
    rig.run(0.2, TrackCommand.STRAIGHT)
    rig.core.on_e_stop(False, rig.t)
    rig.run(0.2, TrackCommand.STRAIGHT)
    rig.command(TrackCommand.STRAIGHT)  # old: before the reset
    rig.t += 0.005
    assert rig.core.on_e_stop_reset(rig.t) is True, "reset refused with the button released"
    rig.drain()
    t_reset = rig.t
    rig.run(0.1)  # within the old command's watchdog window, no new command
    assert_all_stop(rig.frames_after(t_reset - EPS), "old command after reset")
    t_new = rig.t
    rig.run(0.2, TrackCommand.STRAIGHT)
    assert any(f.mode == Mode.DRIVE and is_drive(f) for (_, f) in rig.frames_after(t_new)), \
        "no DRIVE after reset + new command"
    assert rig.diag()["e_stop_latched"] is False


def _cycle_lifecycle(rig: Rig, between: Callable[[], object] | None = None) -> None:
    """deactivate -> cleanup -> (between(), while unconfigured) -> configure -> activate."""
    rig.core.deactivate(rig.t)
    rig.drain()
    rig.t += 0.01
    rig.core.cleanup(rig.t)
    rig.drain()
    assert rig.core.state == "unconfigured"
    rig.t += 0.02
    if between is not None:
        between()
    rig.t += 0.03
    if rig.ecu is not None:
        rig.ecu.tick(rig.t)
    assert rig.core.configure(rig.t)
    rig.drain()
    rig.t += 0.01
    assert rig.core.activate(rig.t)
    rig.drain()


def test_estop_pressed_survives_lifecycle_cycle(rigs: RigFactory) -> None:
    """R2 (past failure): e-stop pressed, then deactivate -> cleanup -> configure -> activate with
    the button still pressed and no new e-stop message: fresh commands must still give STOP."""
    rig = rigs()
    rig.warm_up(TrackCommand.STRAIGHT)
    t_press = rig.t
    rig.core.on_e_stop(True, rig.t)
    rig.run(0.1, TrackCommand.STRAIGHT)
    _cycle_lifecycle(rig)
    rig.run(0.6, TrackCommand.STRAIGHT)
    assert_all_stop(rig.frames_after(t_press), "e-stop across lifecycle")
    assert rig.diag()["e_stop_latched"] is True
    assert rig.ecu.tracks == TrackCommand.STOP


@pytest.mark.parametrize("release_while", ["active", "unconfigured"])
def test_estop_released_not_reset_survives_lifecycle_cycle(
    rigs: RigFactory, release_while: str
) -> None:
    """R2: pressed then released (while active, or while unconfigured in the middle of the
    cycle) but never reset: a lifecycle cycle must not clear the latch (only a reset does);
    after the reset a new command drives."""
    rig = rigs()
    rig.warm_up(TrackCommand.STRAIGHT)
    t_press = rig.t
    rig.core.on_e_stop(True, rig.t)
    rig.run(0.1, TrackCommand.STRAIGHT)
    if release_while == "active":
        rig.core.on_e_stop(False, rig.t)
        rig.run(0.1, TrackCommand.STRAIGHT)
        _cycle_lifecycle(rig)
    else:
        _cycle_lifecycle(rig, between=lambda: rig.core.on_e_stop(False, rig.t))
    rig.run(0.6, TrackCommand.STRAIGHT)
    assert_all_stop(rig.frames_after(t_press), "released-not-reset e-stop across lifecycle")
    assert rig.core.on_e_stop_reset(rig.t) is True
    t_reset = rig.t
    rig.run(0.3, TrackCommand.STRAIGHT)
    assert any(f.mode == Mode.DRIVE and is_drive(f) for (_, f) in rig.frames_after(t_reset))


@pytest.mark.parametrize("released", [False, True])
def test_estop_while_unconfigured_is_latched(rigs: RigFactory, released: bool) -> None:
    """R2 (past failure): an e-stop received while unconfigured is latched (not only counted):
    after configure + activate + fresh commands the tracks stay stopped; a reset while pressed is
    refused even while unconfigured."""
    rig = rigs()
    rig.core.on_e_stop(True, rig.t)
    rig.t += 0.01
    if released:
        rig.core.on_e_stop(False, rig.t)
    else:
        assert rig.core.on_e_stop_reset(rig.t) is False, "reset accepted while pressed"
    rig.t += 0.01
    rig.ecu.tick(rig.t)
    rig.start()
    rig.run(0.8, TrackCommand.STRAIGHT)
    assert rig.frames, "bridge sent nothing"
    assert_all_stop(rig.frames, "e-stop received while unconfigured")
    assert rig.diag()["e_stop_latched"] is True
    assert rig.ecu.tracks == TrackCommand.STOP


def test_estop_while_inactive_is_latched(rigs: RigFactory) -> None:
    """R2: an e-stop received while configured but inactive is latched through activate."""
    rig = rigs()
    assert rig.core.configure(rig.t)
    rig.core.on_e_stop(True, rig.t)
    rig.run(0.05)
    assert rig.core.activate(rig.t)
    rig.run(0.8, TrackCommand.STRAIGHT)
    assert_all_stop(rig.frames, "e-stop received while inactive")
    assert rig.ecu.tracks == TrackCommand.STOP


# --------------------------------------------------------------------------------------------
# R3: faults acted on (STATUS_LOST, TRACK_FAULT)
# --------------------------------------------------------------------------------------------


def test_no_drive_before_first_valid_status(rigs: RigFactory) -> None:
    """R3: with no ECU on the bus (no TRACK_STATUS ever), fresh commands never give a DRIVE
    frame; the bridge sends STOP with mode STATUS_LOST."""
    rig = rigs(ecu="none")
    rig.start()
    rig.run(0.8, TrackCommand.STRAIGHT)
    assert rig.frames
    assert_all_stop(rig.frames, "no TRACK_STATUS ever received")
    assert rig.frames[-1][1].mode == Mode.STATUS_LOST, f"last frame {rig.frames[-1][1]}"
    assert_cyclic(rig.frames, rig.frames[0][0], rig.t, "STATUS_LOST stop")


def test_ecu_silent_stops_within_status_timeout(rigs: RigFactory) -> None:
    """R3: the ECU falls silent while driving -> STOP frames with mode STATUS_LOST no later than
    status_timeout_s (0.25 s) after the last TRACK_STATUS, although commands keep coming."""
    rig = rigs()
    rig.warm_up(TrackCommand.STRAIGHT)
    rig.ecu_alive = False
    t_sts = rig.statuses[-1][0]
    rig.run(1.0, TrackCommand.STRAIGHT)
    bound = t_sts + STATUS_TIMEOUT + PERIOD + TICK
    assert_all_stop(rig.frames_after(bound), "ECU silent")
    lost = [t for (t, f) in rig.frames_after(t_sts) if f.mode == Mode.STATUS_LOST]
    assert lost and lost[0] <= bound + EPS, "no STATUS_LOST frame within the bound"


@pytest.mark.parametrize("corruption", ["frozen_counter", "bad_crc"])
def test_invalid_status_frames_lead_to_status_lost(rigs: RigFactory, corruption: str) -> None:
    """R3: only *valid* TRACK_STATUS frames keep the ECU 'heard': frames with a bad CRC or a
    frozen alive counter must lead to STATUS_LOST within status_timeout_s of the last valid one."""
    rig = rigs(ecu="scripted")
    rig.report = follow
    rig.warm_up(TrackCommand.STRAIGHT)
    t_valid = rig.good_status_times[-1]
    rig.corrupt = corruption
    rig.run(1.0, TrackCommand.STRAIGHT)
    bound = t_valid + STATUS_TIMEOUT + PERIOD + TICK
    assert_all_stop(rig.frames_after(bound), f"status frames with {corruption}")
    assert any(f.mode == Mode.STATUS_LOST for (_, f) in rig.frames_after(t_valid))


def test_stuck_open_relay_latches_track_fault(rigs: RigFactory) -> None:
    """R3: a relay stuck open (tracks differ from STRAIGHT) -> TRACK_FAULT within
    mismatch_tolerance_s (+ status latency), latched: STOP stays although the open relay then
    agrees with STOP and commands keep coming."""
    rig = rigs()
    rig.ecu.stuck[0] = False
    rig.start()
    rig.run(1.5, TrackCommand.STRAIGHT)
    drives = [t for (t, f) in rig.frames if f.mode == Mode.DRIVE and is_drive(f)]
    assert drives, "precondition: the bridge never tried to drive"
    t_d = drives[0]
    bound = t_d + MISMATCH_TOL + 2 * PERIOD + 2 * TICK
    faults = [t for (t, f) in rig.frames if f.mode == Mode.TRACK_FAULT]
    assert faults and faults[0] <= bound + EPS, f"TRACK_FAULT at {faults[:1]}, bound {bound}"
    assert_all_stop(rig.frames_after(faults[0]), "after TRACK_FAULT (latched)")
    assert rig.diag()["track_fault_latched"] is True


def _welded_then(rig: Rig, welded: list) -> Callable[[Rig], tuple]:
    """Scripted ECU whose relays follow the command, or are both closed while welded[0]."""

    def report(r: Rig) -> tuple:
        if welded[0]:
            return (True, True, EcuState.ACTIVE, EcuFault(0))
        return follow(r)

    return report


def test_track_fault_reset_refused_while_mismatch_present(rigs: RigFactory) -> None:
    """R3: tracks both driven while RIGHT (then STOP) is commanded (welded relays) -> TRACK_FAULT
    latched within tolerance; on_faults_reset is refused while the tracks still differ."""
    rig = rigs(ecu="scripted")
    welded = [False]
    rig.report = _welded_then(rig, welded)
    rig.warm_up(TrackCommand.STRAIGHT)
    welded[0] = True
    t_change = rig.t
    rig.run(0.8, TrackCommand.RIGHT)
    rights = [t for (t, f) in rig.frames_after(t_change) if f.mode == Mode.DRIVE and is_drive(f)]
    t0 = rights[0] if rights else t_change
    faults = [t for (t, f) in rig.frames_after(t_change) if f.mode == Mode.TRACK_FAULT]
    assert faults and faults[0] <= t0 + MISMATCH_TOL + 2 * PERIOD + 2 * TICK + EPS
    assert rig.core.on_faults_reset(rig.t) is False, "reset accepted while tracks still on"
    rig.run(0.4, TrackCommand.RIGHT)
    assert_all_stop(rig.frames_after(faults[0]), "TRACK_FAULT with cause present")
    assert rig.diag()["track_fault_latched"] is True


def test_track_fault_reset_then_only_new_command_drives(rigs: RigFactory) -> None:
    """R3: once the cause is gone the reset is accepted, but driving resumes only with a command
    received after the reset (not one received just before it)."""
    rig = rigs(ecu="scripted")
    welded = [False]
    rig.report = _welded_then(rig, welded)
    rig.warm_up(TrackCommand.STRAIGHT)
    welded[0] = True
    rig.run(0.6, TrackCommand.RIGHT)
    assert any(f.mode == Mode.TRACK_FAULT for (_, f) in rig.frames), "precondition: no fault"
    welded[0] = False  # repaired: relays follow the (STOP) command again
    rig.run(0.2, TrackCommand.RIGHT)
    rig.command(TrackCommand.RIGHT)  # old: before the reset
    rig.t += 0.005
    assert rig.core.on_faults_reset(rig.t) is True, "reset refused with the cause gone"
    rig.drain()
    t_reset = rig.t
    rig.run(0.1)
    assert_all_stop(rig.frames_after(t_reset - EPS), "old command after fault reset")
    t_new = rig.t
    rig.run(0.3, TrackCommand.RIGHT)
    assert any(f.mode == Mode.DRIVE and is_drive(f) for (_, f) in rig.frames_after(t_new)), \
        "no DRIVE after reset + new command"


def test_ecu_relay_fault_state_latches_track_fault(rigs: RigFactory) -> None:
    """R3: the ECU reporting state RELAY_FAULT (even with matching tracks) -> STOP with mode
    TRACK_FAULT within one period; latched; reset refused while RELAY_FAULT is still reported,
    accepted once it is not."""
    rig = rigs(ecu="scripted")
    faulty = [False]

    def report(r: Rig) -> tuple:
        left, right, state, faults = follow(r)
        if faulty[0]:
            return (left, right, EcuState.RELAY_FAULT, EcuFault.RELAY)
        return (left, right, state, faults)

    rig.report = report
    rig.warm_up(TrackCommand.STRAIGHT)
    faulty[0] = True
    t_f = rig.t
    rig.run(0.6, TrackCommand.STRAIGHT)
    after = rig.frames_after(t_f)
    tf = [t for (t, f) in after if f.mode == Mode.TRACK_FAULT]
    assert tf and tf[0] <= t_f + TICK + PERIOD + TICK + EPS, f"TRACK_FAULT at {tf[:1]}"
    assert_all_stop(rig.frames_after(t_f + TICK + PERIOD + TICK), "ECU RELAY_FAULT")
    assert rig.core.on_faults_reset(rig.t) is False, "reset accepted while ECU in RELAY_FAULT"
    rig.run(0.2, TrackCommand.STRAIGHT)
    assert_all_stop(rig.frames_after(t_f + TICK + PERIOD + TICK), "ECU RELAY_FAULT after refusal")
    faulty[0] = False
    rig.run(0.2, TrackCommand.STRAIGHT)
    assert rig.core.on_faults_reset(rig.t) is True, "reset refused once RELAY_FAULT cleared"


def test_short_mismatch_within_tolerance_is_not_a_fault(rigs: RigFactory) -> None:
    """R3 (documented tolerance): relays that follow each command change 0.1 s late (< 0.2 s
    mismatch_tolerance_s) do not latch TRACK_FAULT; the bridge keeps driving."""
    rig = rigs(ecu="scripted")
    delay = 0.1

    def report(r: Rig) -> tuple:
        past = [(lo, ro) for (t, lo, ro) in r.cmd_history if t <= r.t - delay + EPS]
        if not past:
            return (False, False, EcuState.WAITING, EcuFault(0))
        lo, ro = past[-1]
        return (lo, ro, EcuState.ACTIVE, EcuFault(0))

    rig.report = report
    rig.start()
    for cmd in (TrackCommand.STRAIGHT, TrackCommand.RIGHT, TrackCommand.STRAIGHT,
                TrackCommand.LEFT, TrackCommand.STRAIGHT):
        rig.run(0.6, cmd)
    assert not any(f.mode == Mode.TRACK_FAULT for (_, f) in rig.frames), "fault on a 0.1 s lag"
    assert rig.diag()["track_fault_latched"] is False
    last = rig.last_cmd_frame()
    assert last.mode == Mode.DRIVE and last.command == TrackCommand.STRAIGHT


def test_track_fault_latched_across_lifecycle(rigs: RigFactory) -> None:
    """R3 (documented choice, read literally): TRACK_FAULT is 'latched until on_faults_reset';
    a deactivate -> cleanup -> configure -> activate cycle is not a reset: with the relays
    repaired and fresh commands the tracks stay stopped until on_faults_reset."""
    rig = rigs(ecu="scripted")
    welded = [False]
    rig.report = _welded_then(rig, welded)
    rig.warm_up(TrackCommand.STRAIGHT)
    welded[0] = True
    rig.run(0.6, TrackCommand.RIGHT)
    faults = [t for (t, f) in rig.frames if f.mode == Mode.TRACK_FAULT]
    assert faults, "precondition: no TRACK_FAULT"
    welded[0] = False
    rig.run(0.2, TrackCommand.RIGHT)
    _cycle_lifecycle(rig)
    rig.run(0.6, TrackCommand.RIGHT)
    assert_all_stop(rig.frames_after(faults[0]), "TRACK_FAULT across lifecycle")
    assert rig.core.on_faults_reset(rig.t) is True
    t_reset = rig.t
    rig.run(0.3, TrackCommand.RIGHT)
    assert any(f.mode == Mode.DRIVE and is_drive(f) for (_, f) in rig.frames_after(t_reset))


def test_bridge_stalled_tick_sends_no_stale_drive(rigs: RigFactory) -> None:
    """R5: if tick() is late (executor stall of 0.5 s) and no command came meanwhile, the frames
    sent by that late tick are STOP, never one more DRIVE of the expired command."""
    rig = rigs()
    rig.warm_up(TrackCommand.RIGHT)
    n = len(rig.frames)
    rig.tick(dt=0.5)
    sent = rig.frames[n:]
    assert sent, "late tick sent no frame"
    assert_all_stop(sent, "late tick after a stall")
    assert sent[0][1].mode == Mode.WATCHDOG, f"first frame after stall {sent[0][1]}"


# --------------------------------------------------------------------------------------------
# R4: STOP on the bus before the bridge goes away
# --------------------------------------------------------------------------------------------


def test_cleanup_leaves_stop_as_last_frame(rigs: RigFactory) -> None:
    """R4: cleanup while driving puts a STOP frame on the bus as the last frame; the ECU stops at
    once (not only after its own 0.2 s watchdog)."""
    rig = rigs()
    rig.warm_up(TrackCommand.STRAIGHT)
    n = len(rig.frames)
    rig.core.cleanup(rig.t)
    rig.drain()
    assert rig.core.state == "unconfigured" and rig.core.bridge is None
    assert len(rig.frames) > n, "cleanup sent no frame"
    assert not is_drive(rig.frames[-1][1]), f"last frame {rig.frames[-1][1]}"
    rig.ecu.tick(rig.t + 0.01)
    assert rig.ecu.tracks == TrackCommand.STOP


def test_cleanup_from_inactive_leaves_stop_as_last_frame(rigs: RigFactory) -> None:
    """R4: deactivate then cleanup: the last frame on the bus is STOP."""
    rig = rigs()
    rig.warm_up(TrackCommand.LEFT)
    rig.core.deactivate(rig.t)
    rig.run(0.05, TrackCommand.LEFT)
    rig.core.cleanup(rig.t)
    rig.drain()
    assert rig.frames and not is_drive(rig.frames[-1][1]), f"last frame {rig.frames[-1][1]}"
    rig.ecu.tick(rig.t + 0.01)
    assert rig.ecu.tracks == TrackCommand.STOP


def test_deactivate_stops_driving(rigs: RigFactory) -> None:
    """R1/R4 (STOP is never a held turn): after deactivate no DRIVE frame is sent although
    commands are still offered, and the tracks are stopped within the ECU watchdog."""
    rig = rigs()
    rig.warm_up(TrackCommand.RIGHT)
    t_d = rig.t
    rig.core.deactivate(rig.t)
    rig.drain()
    rig.run(0.6, TrackCommand.RIGHT)
    assert_all_stop(rig.frames_after(t_d + TICK), "inactive bridge")
    assert rig.ecu.tracks == TrackCommand.STOP


def test_configured_but_inactive_never_drives(rigs: RigFactory) -> None:
    """R1/R5 (STOP is never a held turn): a configured but not activated bridge, with a healthy
    ECU and fresh commands offered, sends no DRIVE frame."""
    rig = rigs()
    assert rig.core.configure(rig.t)
    rig.drain()
    rig.run(0.6, TrackCommand.STRAIGHT)
    assert_all_stop(rig.frames, "inactive bridge")
    assert rig.ecu.tracks == TrackCommand.STOP


def _import_stop_signals() -> type:
    """StopSignals from the documented path; else from where the package keeps it (located by
    file name only), so that the behaviour is still checked when only the path is wrong."""
    for mod in ("lettuce_harvester.stop_signals",):
        try:
            return importlib.import_module(mod).StopSignals
        except (ImportError, AttributeError):
            continue
    pytest.fail("StopSignals not found")


def test_stop_signals_importable_from_documented_path() -> None:
    """R4 (interface): StopSignals is importable as lettuce_harvester.stop_signals.StopSignals.
    (The interface handed to the author of these cases named lettuce_harvester.nodes.signals,
    a path the module had already left; corrected here by the package's developers.)"""
    from lettuce_harvester.stop_signals import StopSignals  # noqa: F401


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_stop_signals_do_not_raise(sig: signal.Signals) -> None:
    """R4 (orderly shutdown): after StopSignals().install(), SIGINT / SIGTERM is noted
    (.requested, .received) and neither raises KeyboardInterrupt nor ends the process, so the
    STOP path can still run."""
    prev = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    # SIGINT keeps Python's default (KeyboardInterrupt, caught below); SIGTERM gets a guard so
    # that a broken implementation fails this test instead of killing pytest.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, lambda *a: None)
    try:
        stop_signals = _import_stop_signals()
        stop = stop_signals()
        ret = stop.install()
        if isinstance(ret, stop_signals):
            stop = ret
        try:
            os.kill(os.getpid(), sig)
            time.sleep(0.01)
        except KeyboardInterrupt:
            pytest.fail(f"{sig!r} raised KeyboardInterrupt")
        assert stop.requested, f"stop not requested after {sig!r}"
        assert stop.received, f"{sig!r} not noted"
    finally:
        for s, h in prev.items():
            signal.signal(s, h)


# --------------------------------------------------------------------------------------------
# R1: MPC controller with ROS-time jumps and monotonic staleness
# --------------------------------------------------------------------------------------------


class Feed:
    """Realistic MPC feed: vehicle at x = 0 moving forward 0.06 m/s, heads every 0.3 m on a
    slightly zig-zag row, detected in the camera footprint (vehicle y 0.76..1.52 m)."""

    def __init__(self, overrides: dict | None = None) -> None:
        cfg = ParamTable(mpc_groups(), mpc_config_from_flat, overrides or {}).config
        self.mpc = MpcCore(cfg)
        self.heads = np.array([[0.02 * (-1) ** k, 0.3 * k] for k in range(1, 400)])
        self.y = 0.0
        self.ros = 1000.0
        self.mono = 100.0
        self.last_odom_mono = None
        self.last_det_mono = None

    def dets(self) -> np.ndarray:
        rel = self.heads - np.array([0.0, self.y])
        return rel[(rel[:, 1] > 0.76) & (rel[:, 1] < 1.52)].copy()

    def advance(self, ros_dt: float | None = None, dt: float = PERIOD) -> None:
        self.mono += dt
        self.ros += dt if ros_dt is None else ros_dt
        self.y += 0.06 * dt

    def odom(self, stamp: float | None = None) -> bool:
        ok = self.mpc.on_odom(self.ros if stamp is None else stamp, Pose(0.0, self.y, 0.0),
                              self.ros, self.mono)
        if ok:
            self.last_odom_mono = self.mono
        return ok

    def det(self, stamp: float | None = None) -> bool:
        ok = self.mpc.on_detections(self.ros if stamp is None else stamp, self.dets(),
                                    self.ros, self.mono)
        if ok:
            self.last_det_mono = self.mono
        return ok

    def step(self) -> object:
        return self.mpc.step(self.ros, self.mono)

    def cycle(
        self, odom: bool = True, det: bool = True, ros_dt: float | None = None
    ) -> object:
        self.advance(ros_dt)
        if odom:
            self.odom()
        if det:
            self.det()
        return self.step()

    def warm_up(self, seconds: float = 1.0) -> list:
        steps = [self.cycle() for _ in range(round(seconds / PERIOD))]
        drove = [s for s in steps[-10:] if s.command != TrackCommand.STOP]
        assert drove, f"precondition: MPC should drive on a fresh feed, got {steps[-1].status}"
        return steps


def do_jump(feed: Feed, jump: float, callback: bool) -> object:
    """One period passes while ROS time jumps by `jump`; returns the first step after it."""
    feed.advance(ros_dt=PERIOD + jump)
    if callback:
        feed.mpc.on_clock_jump(feed.ros, feed.mono)
    return feed.step()


def stops(steps: list) -> list[bool]:
    return [s.command == TrackCommand.STOP for s in steps]


def test_mpc_baseline_drives() -> None:
    """Sanity (precondition of the MPC cases): a fresh realistic feed gives driving commands."""
    f = Feed()
    steps = f.warm_up(2.0)
    assert all(s.command != TrackCommand.STOP for s in steps[-10:])


@pytest.mark.parametrize("callback", [True, False], ids=["callback", "no_callback"])
@pytest.mark.parametrize("jump", JUMPS)
def test_mpc_jump_without_inputs_stops_every_period(jump: float, callback: bool) -> None:
    """R1: after a ROS jump of -10 s / +10 s (with or without the jump callback) and no new
    inputs, every step from the first one after the jump is STOP (never a held turn)."""
    f = Feed()
    f.warm_up()
    first = do_jump(f, jump, callback)
    steps = [first] + [f.cycle(odom=False, det=False) for _ in range(30)]
    assert all(stops(steps)), [(s.command, s.status) for s in steps if s.command != 0][:5]


@pytest.mark.parametrize("callback", [True, False], ids=["callback", "no_callback"])
@pytest.mark.parametrize("jump", JUMPS)
def test_mpc_inputs_stamped_before_jump_refused(jump: float, callback: bool) -> None:
    """R1: odometry / detections stamped before the jump but delivered after it are refused and
    do not end the STOP (with the jump callback and a step first, or without either: the late
    messages are the first thing the core sees after the jump, with the jumped now_s)."""
    f = Feed()
    f.warm_up()
    s_before = f.ros
    late = s_before + 0.02  # stamped between the last accepted input and the jump
    if callback:
        s1 = do_jump(f, jump, callback=True)
        assert s1.command == TrackCommand.STOP
        f.advance(ros_dt=PERIOD)
    else:
        f.advance(ros_dt=PERIOD + jump)
    ok_o = f.odom(stamp=late)
    ok_d = f.det(stamp=late)
    s2 = f.step()
    assert ok_o is False, "odometry stamped before the jump was accepted"
    assert ok_d is False, "detections stamped before the jump were accepted"
    assert s2.command == TrackCommand.STOP


@pytest.mark.parametrize("jump", JUMPS)
def test_mpc_jump_stop_until_fresh_inputs_then_resume(jump: float) -> None:
    """R1 (past failure: refused as out of order, never stale, RIGHT for 12 s): after a jump
    (detected from step's own clocks, no callback) STOP holds while neither input is newly
    accepted; inputs stamped in the new timeline are accepted and driving resumes; at no step is
    a turn held with an input not accepted within its timeout (monotonic)."""
    f = Feed()
    f.warm_up()
    t_jump_mono = f.mono + PERIOD
    steps = [do_jump(f, jump, callback=False)]
    steps += [f.cycle(odom=False, det=False) for _ in range(3)]
    assert all(stops(steps)), "not STOP right after the jump"
    accepted_o, accepted_d = [], []
    for _ in range(40):
        f.advance()
        accepted_o.append(f.odom())
        accepted_d.append(f.det())
        s = f.step()
        fresh = (
            f.last_odom_mono is not None and f.last_odom_mono >= t_jump_mono
            and f.last_det_mono is not None and f.last_det_mono >= t_jump_mono
            and f.mono - f.last_odom_mono <= ODOM_TIMEOUT + EPS
            and f.mono - f.last_det_mono <= DET_TIMEOUT + EPS
        )
        if not fresh:
            assert s.command == TrackCommand.STOP, (
                f"{s.command!r} ({s.status}) without fresh accepted inputs after the jump")
        steps.append(s)
    assert any(accepted_o) and any(accepted_d), (
        f"inputs stamped after the jump refused: odom {sum(accepted_o)}/40, "
        f"det {sum(accepted_d)}/40"
    )
    assert any(s.command != TrackCommand.STOP for s in steps[-20:]), "never resumed driving"


@pytest.mark.parametrize("only", ["odom_only", "detections_only"])
@pytest.mark.parametrize("jump", JUMPS)
def test_mpc_jump_partial_inputs_keep_stop(jump: float, only: str) -> None:
    """R1: after a jump, driving must not resume until BOTH odometry and detections stamped after
    the jump arrive: with only one of them (for less than the other's timeout) every step is
    STOP."""
    f = Feed()
    f.warm_up()
    steps = [do_jump(f, jump, callback=True)]
    if only == "odom_only":
        steps += [f.cycle(odom=True, det=False) for _ in range(9)]  # 0.40 s < detections 0.5 s
    else:
        steps += [f.cycle(odom=False, det=True) for _ in range(5)]  # 0.24 s < odometry 0.25 s
    assert all(stops(steps)), [(s.command, s.status) for s in steps if s.command != 0][:5]


@pytest.mark.parametrize("ros_dt", [PERIOD, 0.0, -0.01], ids=["normal", "frozen", "backwards"])
def test_mpc_stale_inputs_expire_on_monotonic(ros_dt: float) -> None:
    """R1: when inputs stop arriving, STOP follows within odom_timeout_s (+1 period) of monotonic
    time, whether ROS time runs, stands still or creeps backwards; never a held turn."""
    f = Feed()
    f.warm_up()
    t_last = f.mono
    steps = [(f.mono, f.cycle(odom=False, det=False, ros_dt=ros_dt)) for _ in range(30)]
    late = [s for (m, s) in steps if m - t_last > ODOM_TIMEOUT + PERIOD + EPS]
    assert late and all(stops(late)), [(s.command, s.status) for s in late if s.command != 0][:5]


@pytest.mark.parametrize("missing", ["odom", "detections"])
def test_mpc_staleness_on_monotonic_when_ros_slow(missing: str) -> None:
    """R1: 'when did I last receive' is monotonic: with ROS time running at 0.1x, a missing input
    goes stale after its timeout in monotonic seconds (odometry 0.25 s, detections 0.5 s)."""
    f = Feed()
    f.warm_up()
    slow = 0.1 * PERIOD
    for _ in range(3):
        f.cycle(ros_dt=slow)
    t_last = f.mono
    timeout = ODOM_TIMEOUT if missing == "odom" else DET_TIMEOUT
    steps = []
    for _ in range(25):
        s = f.cycle(odom=missing != "odom", det=missing != "detections", ros_dt=slow)
        steps.append((f.mono, s))
    late = [s for (m, s) in steps if m - t_last > timeout + PERIOD + EPS]
    assert late and all(stops(late)), [(s.command, s.status) for s in late if s.command != 0][:5]
