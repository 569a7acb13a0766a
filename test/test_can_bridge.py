"""The bridge core on a stepped clock: cyclic frames, watchdog, e-stop, bad input, status
supervision and bus faults (virtual bus, or a scripted fake bus for failures)."""

from __future__ import annotations

import pytest

pytest.importorskip("can", reason="python-can not installed: pip install -r requirements.txt")
pytest.importorskip("cantools", reason="cantools not installed: pip install -r requirements.txt")
pytest.importorskip("hypothesis", reason="not installed: pip install -r requirements.txt")

import itertools
import math
import time
import uuid
from collections import deque

import can
from hypothesis import given, settings
from hypothesis import strategies as st

from lettuce_harvester.can.bridge import CanBridge, parse_command
from lettuce_harvester.can.bus import CAN_ERR_BUSOFF, CAN_ERR_CRTL, BusManager
from lettuce_harvester.can.config import BridgeConfig, BridgeParams, BusParams
from lettuce_harvester.can.protocol import (
    CommandFrame,
    EcuFault,
    EcuState,
    HarvesterProtocol,
    Mode,
)
from lettuce_harvester.can.runner import RealTimeRunner
from lettuce_harvester.control.commands import TrackCommand

P = HarvesterProtocol()


def _pair(**bridge_kw: object) -> tuple[CanBridge, can.BusABC]:
    """A bridge on a fresh virtual channel and a raw bus on the same channel to watch it.

    No ECU answers here, so ``require_status`` is off unless a test asks for it (the status
    reactions are tested with scripted TRACK_STATUS frames)."""
    channel = f"test-{uuid.uuid4().hex}"
    watcher = can.Bus(interface="virtual", channel=channel)
    bridge_kw.setdefault("require_status", False)
    cfg = BridgeConfig(bus=BusParams(interface="virtual", channel=channel),
                       bridge=BridgeParams(**bridge_kw))  # type: ignore[arg-type]
    return CanBridge(cfg, protocol=P), watcher


def _frames(bus: can.BusABC) -> list[CommandFrame]:
    out = []
    while (msg := bus.recv(0.0)) is not None:
        d = P.decode(msg)
        assert isinstance(d, CommandFrame), d
        out.append(d)
    return out


def _run(bridge: CanBridge, watcher: can.BusABC, t0: float, t1: float,
         dt: float = 0.001) -> list[tuple[float, CommandFrame]]:
    """Tick every ``dt`` from t0 to t1 and return the frames with the tick time they left."""
    out = []
    n = round((t1 - t0) / dt)
    for k in range(n + 1):
        t = t0 + k * dt
        bridge.tick(t)
        out.extend((t, f) for f in _frames(watcher))
    return out


def test_command_round_trip_and_counter() -> None:
    """A command goes out at once as a DRIVE frame; every frame bumps the counter by one."""
    bridge, watcher = _pair()
    bridge.tick(0.0)
    assert [f.mode for f in _frames(watcher)] == [Mode.NO_COMMAND]
    assert bridge.set_command(TrackCommand.STRAIGHT, 0.001)
    (f,) = _frames(watcher)
    assert (f.command, f.mode) == (TrackCommand.STRAIGHT, Mode.DRIVE)
    frames = [f] + [fr for _, fr in _run(bridge, watcher, 0.002, 0.1)]
    counters = [fr.counter for fr in frames]
    assert all((b - a) % 16 == 1 for a, b in itertools.pairwise(counters))
    assert bridge.diagnostics()["output"] == "STRAIGHT"


def test_cyclic_period_on_a_grid_and_immediate_on_change() -> None:
    """Unchanged commands repeat every period on a fixed grid; a change goes out in the same
    call, and the grid restarts from it."""
    bridge, watcher = _pair()
    bridge.set_command(TrackCommand.LEFT, 0.0)
    times = [0.0 for _ in _frames(watcher)]
    for k in range(1, 200):
        t = k * 0.001
        if k % 20 == 0:
            bridge.set_command(TrackCommand.LEFT if k < 101 else TrackCommand.RIGHT, t)
        if k == 101:
            assert _frames(watcher) == []  # nothing pending between grid points
            bridge.set_command(TrackCommand.RIGHT, t)
            (f,) = _frames(watcher)
            assert f.command == TrackCommand.RIGHT
            times.append(t)
            continue
        bridge.tick(t)
        times.extend(t for _ in _frames(watcher))
    gaps = [round(b - a, 6) for a, b in itertools.pairwise(times)]
    assert gaps[:2] == [0.04, 0.04]
    after = [t for t in times if t > 0.101]
    assert after[0] == pytest.approx(0.141, abs=0.0011)
    assert after[1] == pytest.approx(0.181, abs=0.0011)


def test_watchdog_stop_within_one_period_of_timeout() -> None:
    """No fresh command for 3 periods (0.12 s) -> STOP(WATCHDOG), within one period of it; a
    fresh command drives again."""
    bridge, watcher = _pair()
    bridge.set_command(TrackCommand.STRAIGHT, 0.0)
    frames = _run(bridge, watcher, 0.001, 0.3)
    first_stop = next(t for t, f in frames if f.mode == Mode.WATCHDOG)
    assert 0.12 <= first_stop <= 0.12 + 0.04
    assert all(f.command == TrackCommand.STRAIGHT for t, f in frames if t < 0.12)
    assert all(f.command == TrackCommand.STOP for t, f in frames if t >= first_stop)
    assert bridge.diagnostics()["watchdog_trips"] == 1
    assert bridge.diagnostics()["level"] >= 1
    bridge.set_command(TrackCommand.RIGHT, 0.31)
    assert _frames(watcher)[-1].command == TrackCommand.RIGHT


def test_watchdog_exact_deadline_exposed_for_stepping() -> None:
    """next_deadline_s() includes the watchdog expiry, so a stepped caller hits it exactly."""
    bridge, _watcher = _pair(period_s=0.05, watchdog_periods=2)
    bridge.set_command(TrackCommand.LEFT, 0.0)
    t = 0.0
    while bridge.mode == Mode.DRIVE:
        t = bridge.next_deadline_s()
        bridge.tick(t)
    assert t == pytest.approx(0.1)


def test_e_stop_latches_until_reset_and_fresh_command() -> None:
    """E-stop sends STOP at once and stays latched: releasing the input or new commands do not
    drive; reset is refused while the input is active; after reset, STOP until a new command."""
    bridge, watcher = _pair()
    bridge.set_command(TrackCommand.STRAIGHT, 0.0)
    bridge.set_e_stop(True, 0.01)
    assert _frames(watcher)[-1].mode == Mode.E_STOP
    assert not bridge.reset_e_stop(0.02)  # input still active
    bridge.set_e_stop(False, 0.03)
    bridge.set_command(TrackCommand.STRAIGHT, 0.04)
    assert bridge.output == TrackCommand.STOP and bridge.estop.latched
    assert bridge.reset_e_stop(0.05)
    assert bridge.output == TrackCommand.STOP and bridge.mode == Mode.E_STOP
    bridge.set_command(TrackCommand.STRAIGHT, 0.06)
    assert (bridge.output, bridge.mode) == (TrackCommand.STRAIGHT, Mode.DRIVE)
    d = bridge.diagnostics()
    assert d["e_stop_activations"] == 1 and not d["e_stop_latched"]


@pytest.mark.parametrize("value", [7, -1, 4, float("nan"), 2.5, float("inf"), True, "LEFT",
                                   None])
def test_bad_command_values_refused_and_state_kept(value: object) -> None:
    """Unknown values, NaN, fractions, bools and non-numbers are refused, counted, and the last
    command stays on the bus."""
    bridge, _watcher = _pair()
    bridge.set_command(TrackCommand.LEFT, 0.0)
    assert not bridge.set_command(value, 0.01)
    assert bridge.output == TrackCommand.LEFT
    assert bridge.diagnostics()["refused_commands"] == 1
    assert isinstance(parse_command(value), str)


def test_out_of_order_and_bad_stamps_refused() -> None:
    """A stamp older than the last accepted one (or NaN) is refused; equal or newer passes."""
    bridge, _ = _pair()
    assert bridge.set_command(TrackCommand.LEFT, 0.0, stamp_s=10.0)
    assert not bridge.set_command(TrackCommand.RIGHT, 0.01, stamp_s=9.99)
    assert not bridge.set_command(TrackCommand.RIGHT, 0.01, stamp_s=math.nan)
    assert bridge.output == TrackCommand.LEFT
    assert bridge.set_command(TrackCommand.RIGHT, 0.02, stamp_s=10.0)
    d = bridge.diagnostics()
    assert (d["refused.out_of_order"], d["refused.bad_stamp"], d["output"]) == (1, 1, "RIGHT")


def test_refused_commands_do_not_feed_the_watchdog() -> None:
    """Garbage arriving on time does not keep a stale command alive."""
    bridge, _watcher = _pair()
    bridge.set_command(TrackCommand.STRAIGHT, 0.0)
    for k in range(1, 10):
        bridge.set_command(float("nan"), k * 0.04)
    assert bridge.mode == Mode.WATCHDOG


def test_integral_float_and_numpy_like_ints_accepted() -> None:
    """2.0 and integer-like values are the commands they name."""
    assert parse_command(2.0) == TrackCommand.STRAIGHT
    assert parse_command(3) == TrackCommand.RIGHT


def _status(left: bool, right: bool, counter: int, state: EcuState = EcuState.ACTIVE,
            faults: EcuFault = EcuFault.NONE) -> can.Message:
    return P.encode_status(left, right, state, faults, counter, 0)


def test_status_tracks_mismatch_and_staleness() -> None:
    """Status frames give the real track state; a disagreement longer than the tolerance is a
    mismatch (level ERROR); no status for status_timeout_s is stale."""
    bridge, ecu = _pair(mismatch_tolerance_s=0.1, status_timeout_s=0.25)
    bridge.set_command(TrackCommand.STRAIGHT, 0.0)
    ecu.send(_status(True, True, 0))
    bridge.tick(0.01)
    assert bridge.tracks_state == TrackCommand.STRAIGHT and not bridge.mismatch_active
    for k, t in enumerate([0.04, 0.08, 0.12, 0.16]):
        bridge.set_command(TrackCommand.STRAIGHT, t)
        ecu.send(_status(True, False, k + 1))  # the right relay does not follow
        bridge.tick(t)
    assert bridge.tracks_state == TrackCommand.RIGHT
    assert bridge.mismatch_active and bridge.mismatch_events == 1
    assert bridge.diagnostics()["level"] == 2
    bridge.tick(0.16 + 0.25)
    assert bridge.status_stale and bridge.tracks_state is None
    assert not bridge.mismatch_active


def test_corrupt_stale_and_unknown_status_frames_counted() -> None:
    """Bad CRC, repeated/skipped counters, wrong DLC and unknown ids are refused and counted;
    an ECU fault flag is reported."""
    bridge, ecu = _pair()
    bridge.tick(0.0)
    good = _status(False, False, 3, EcuState.WATCHDOG_STOP, EcuFault.WATCHDOG)
    bad = bytearray(good.data)
    bad[0] ^= 0x55
    ecu.send(good)
    ecu.send(can.Message(arbitration_id=P.status_id, data=bytes(bad), is_extended_id=False))
    ecu.send(good)  # repeated counter
    ecu.send(_status(False, False, 9))  # skipped
    ecu.send(can.Message(arbitration_id=P.status_id, data=bytes(good.data)[:5],
                         is_extended_id=False))
    ecu.send(can.Message(arbitration_id=0x555, data=b"\x01", is_extended_id=False))
    bridge.tick(0.01)
    d = bridge.diagnostics()
    assert (d["rx_rejected.bad_crc"], d["rx_rejected.repeated_counter"],
            d["rx_rejected.skipped_counter"], d["rx_rejected.wrong_dlc"],
            d["rx_rejected.unknown_id"]) == (1, 1, 1, 1, 1)
    assert d["status_frames"] == 1 and d["ecu_fault_frames.watchdog"] == 1
    assert d["ecu_state"] == "WATCHDOG_STOP"


def test_min_dwell_holds_changes_but_never_stop() -> None:
    """With min_dwell_s, a second change waits until the dwell has elapsed; STOP is at once."""
    bridge, _watcher = _pair(min_dwell_s=0.1)
    bridge.set_command(TrackCommand.LEFT, 0.0)
    bridge.set_command(TrackCommand.RIGHT, 0.04)
    assert bridge.output == TrackCommand.LEFT
    assert bridge.next_deadline_s() == pytest.approx(0.08)  # the cyclic frame comes first
    bridge.set_command(TrackCommand.RIGHT, 0.08)
    assert bridge.output == TrackCommand.LEFT
    assert bridge.next_deadline_s() == pytest.approx(0.1)  # then the end of the dwell
    bridge.tick(0.1)
    assert bridge.output == TrackCommand.RIGHT
    bridge.set_command(TrackCommand.STOP, 0.11)
    assert bridge.output == TrackCommand.STOP
    assert bridge.dwell_held >= 2


# ---------------------------------------------------------------------- bus trouble
class FakeBus:
    """A scripted bus: sends can fail, receives can raise, frames can be queued."""

    def __init__(self) -> None:
        self.sent: list[can.Message] = []
        self.attempts = 0
        self.fail_sends = 0
        self.recv_raises = False
        self.rx: deque[can.Message] = deque()
        self.state = can.BusState.ACTIVE
        self.closed = False

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.attempts += 1
        if self.fail_sends:
            self.fail_sends -= 1
            raise can.CanOperationError("tx buffer full")
        self.sent.append(msg)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        if self.recv_raises:
            raise OSError(19, "No such device")
        return self.rx.popleft() if self.rx else None

    def shutdown(self) -> None:
        self.closed = True


class Factory:
    """Opens FakeBuses; can fail a number of opens (the interface is gone)."""

    def __init__(self) -> None:
        self.buses: list[FakeBus] = []
        self.fail_opens = 0
        self.fail_sends_on_open = 0

    def __call__(self, params: BusParams) -> FakeBus:
        if self.fail_opens:
            self.fail_opens -= 1
            raise OSError(19, "No such device")
        bus = FakeBus()
        bus.fail_sends = self.fail_sends_on_open
        self.buses.append(bus)
        return bus


def _fake_bridge(**bus_kw: object) -> tuple[CanBridge, Factory]:
    """A bridge on scripted fake buses (no ECU: ``require_status`` off)."""
    factory = Factory()
    cfg = BridgeConfig(bus=BusParams(interface="virtual", channel="x", **bus_kw),  # type: ignore
                       bridge=BridgeParams(require_status=False))
    return CanBridge(cfg, protocol=P, bus_factory=factory), factory


def test_send_errors_counted_then_fault_stop_and_reconnect_with_backoff() -> None:
    """Isolated send errors are counted; 3 in a row are a bus fault: a STOP is attempted, the
    bus closed and reopened after the back-off, and the bridge sends STOP(BUS_RECOVERY) until
    a fresh command; nothing raises."""
    bridge, factory = _fake_bridge()
    bridge.set_command(TrackCommand.STRAIGHT, 0.0)
    bus0 = factory.buses[0]
    bus0.fail_sends = 1
    bridge.tick(0.04)  # one failure: counted, no fault
    assert bridge.bus.up and bridge.bus.counters["send_errors"] == 1
    bus0.fail_sends = 10
    for k in range(2, 6):
        bridge.set_command(TrackCommand.STRAIGHT, k * 0.04)
        bridge.tick(k * 0.04)
    assert not bridge.bus.up and bus0.closed
    assert bridge.bus.counters["faults"] == 1
    assert bus0.attempts >= 4  # 3 failed frames + the attempted STOP
    assert bridge.diagnostics()["level"] == 2
    t_fault = bridge.bus.next_attempt_s - 0.1
    bridge.set_command(TrackCommand.STRAIGHT, t_fault + 0.05)  # back-off not over
    assert not bridge.bus.up
    bridge.tick(t_fault + 0.1)
    assert bridge.bus.up and len(factory.buses) == 2
    frame = P.decode(factory.buses[1].sent[-1])
    assert isinstance(frame, CommandFrame) and frame.mode == Mode.BUS_RECOVERY
    bridge.set_command(TrackCommand.STRAIGHT, t_fault + 0.11)
    assert P.decode(factory.buses[1].sent[-1]).mode == Mode.DRIVE


def test_interface_vanishing_and_open_failures_back_off_exponentially() -> None:
    """A receive error (device gone) faults the bus; failed reopen attempts double the delay up
    to the ceiling; once the device is back the bridge runs again."""
    bridge, factory = _fake_bridge(reconnect_initial_s=0.1, reconnect_max_s=0.4)
    bridge.tick(0.0)
    factory.buses[0].recv_raises = True
    factory.fail_opens = 4
    bridge.tick(0.01)
    assert not bridge.bus.up
    attempts = []
    t = 0.01
    while not bridge.bus.up and t < 5.0:
        nxt = bridge.next_deadline_s()
        assert nxt is not None and nxt > t
        t = nxt
        attempts.append(round(t, 6))
        bridge.tick(t)
    gaps = [round(b - a, 6) for a, b in itertools.pairwise(attempts)]
    assert gaps == [0.2, 0.4, 0.4, 0.4]
    assert bridge.bus.counters["open_failures"] == 4 and bridge.bus.up


def test_bus_off_error_frame_and_error_passive() -> None:
    """An error-passive error frame is flagged (no fault); a bus-off error frame or bus state
    ERROR faults the bus and reconnects."""
    bridge, factory = _fake_bridge()
    bridge.tick(0.0)
    bus = factory.buses[0]
    bus.rx.append(can.Message(arbitration_id=CAN_ERR_CRTL, is_error_frame=True,
                              data=bytes([0, 0x20, 0, 0, 0, 0, 0, 0])))
    bridge.tick(0.01)
    assert bridge.bus.up and bridge.bus.error_passive
    assert bridge.diagnostics()["bus.error_passive_events"] == 1
    bus.rx.append(can.Message(arbitration_id=CAN_ERR_BUSOFF, is_error_frame=True,
                              data=bytes(8)))
    bridge.tick(0.02)
    assert not bridge.bus.up and bridge.bus.fault_reasons == {"bus_off": 1}
    bridge.tick(0.2)
    bus2 = factory.buses[1]
    bus2.state = can.BusState.ERROR
    bridge.tick(0.25)
    assert bridge.bus.fault_reasons == {"bus_off": 2}


def test_bus_manager_send_never_raises_when_down() -> None:
    """Sending on a closed bus is counted, not raised."""
    mgr = BusManager(BusParams(interface="virtual", channel="y"), factory=Factory())
    assert not mgr.send(P.encode_command(TrackCommand.STOP, 0), 0.0)
    assert mgr.counters["send_while_down"] == 1


def test_real_time_runner_on_virtual_bus() -> None:
    """The threaded runner sends a change before set_command returns and repeats it about
    every period; stop() ends with a STOP frame."""
    bridge, watcher = _pair()
    with RealTimeRunner(bridge) as runner:
        assert runner.set_command(TrackCommand.LEFT)
        msg = watcher.recv(0.0)
        while msg is not None and P.decode(msg).command != TrackCommand.LEFT:
            msg = watcher.recv(0.0)
        assert msg is not None  # already on the bus when set_command returned
        t_end = time.monotonic() + 0.2
        n = 0
        while time.monotonic() < t_end:
            runner.set_command(TrackCommand.LEFT)
            if watcher.recv(0.02) is not None:
                n += 1
        assert 2 <= n <= 9  # 0.2 s / 0.04 s = 5 cyclic frames (slack for a loaded machine)
        assert runner.diagnostics()["runner.loop_errors"] == 0
    last = None
    while (m := watcher.recv(0.0)) is not None:
        last = P.decode(m)
    assert last is not None and last.command == TrackCommand.STOP


@settings(max_examples=80, deadline=None)
@given(frames=st.lists(st.tuples(st.sampled_from([0x120, 0x121, 0x7FF]),
                                 st.binary(max_size=8), st.booleans()), max_size=25))
def test_random_received_frames_never_crash_the_bridge(frames: list[tuple[int, bytes, bool]]
                                                       ) -> None:
    """Property: whatever arrives (garbage, error frames), tick never raises, the commanded
    output is untouched and diagnostics stay flat scalars."""
    bridge, factory = _fake_bridge()
    bridge.set_command(TrackCommand.RIGHT, 0.0)
    bus = factory.buses[0]
    for fid, data, err in frames:
        bus.rx.append(can.Message(arbitration_id=fid, data=data, is_extended_id=False,
                                  is_error_frame=err and fid != 0x120))
    bridge.tick(0.01)
    assert bridge.output == TrackCommand.RIGHT or not bridge.bus.up
    d = bridge.diagnostics()
    assert all(v is None or isinstance(v, (bool, int, float, str)) for v in d.values())
