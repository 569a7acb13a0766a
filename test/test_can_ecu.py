"""The actuator-ECU emulator: frame checks, relay delay, its own watchdog and status frames."""

from __future__ import annotations

import pytest

pytest.importorskip("can", reason="python-can not installed: pip install -r requirements.txt")
pytest.importorskip("cantools", reason="cantools not installed: pip install -r requirements.txt")
pytest.importorskip("hypothesis", reason="not installed: pip install -r requirements.txt")

import itertools
import uuid

import can
from hypothesis import given, settings
from hypothesis import strategies as st

from lettuce_harvester.can.bridge import CanBridge
from lettuce_harvester.can.config import (
    BridgeConfig,
    BridgeParams,
    BusParams,
    EcuConfig,
    EcuParams,
)
from lettuce_harvester.can.ecu_emulator import EcuEmulator
from lettuce_harvester.can.protocol import (
    EcuFault,
    EcuState,
    HarvesterProtocol,
    Mode,
    StatusFrame,
)
from lettuce_harvester.control.commands import TrackCommand
from lettuce_harvester.params import ParamError

P = HarvesterProtocol()


def _ecu(**ecu_kw: object) -> tuple[EcuEmulator, can.BusABC, str]:
    channel = f"ecu-{uuid.uuid4().hex}"
    ecu = EcuEmulator(EcuConfig(bus=BusParams(interface="virtual", channel=channel),
                                ecu=EcuParams(**ecu_kw)), protocol=P)  # type: ignore[arg-type]
    ecu.tick(0.0)  # opens its bus
    tester = can.Bus(interface="virtual", channel=channel)
    return ecu, tester, channel


def _statuses(bus: can.BusABC) -> list[StatusFrame]:
    out = []
    while (msg := bus.recv(0.0)) is not None:
        d = P.decode(msg)
        assert isinstance(d, StatusFrame), d
        out.append(d)
    return out


def test_valid_command_switches_after_the_delay() -> None:
    """An accepted frame switches the relays exactly switching_delay_s later (the recorded
    transition time is exact even when ticks are coarser) and the status reports it at once."""
    ecu, tester, _ = _ecu(switching_delay_s=0.015)
    tester.send(P.encode_command(TrackCommand.RIGHT, 0))
    ecu.tick(0.002)
    assert ecu.tracks == TrackCommand.STOP
    _statuses(tester)
    assert ecu.next_deadline_s() == pytest.approx(0.017)
    ecu.tick(0.02)
    assert ecu.tracks == TrackCommand.RIGHT
    assert ecu.transitions == [(pytest.approx(0.017), TrackCommand.RIGHT)]
    last = _statuses(tester)[-1]
    assert (last.tracks, last.state, last.faults, last.cmd_counter) == (
        TrackCommand.RIGHT, EcuState.ACTIVE, EcuFault.NONE, 0)


def test_bad_frames_rejected_counted_and_flagged() -> None:
    """Bad CRC, repeated and skipped counters, wrong DLC, a STOP mode with a track on and an
    unknown id never move the relays; each is counted and flagged in the next status."""
    ecu, tester, _ = _ecu()
    tester.send(P.encode_command(TrackCommand.STRAIGHT, 0))
    ecu.tick(0.01)
    assert ecu.tracks == TrackCommand.STRAIGHT
    _statuses(tester)
    left = P.encode_command(TrackCommand.LEFT, 1)
    corrupt = bytearray(left.data)
    corrupt[0] ^= 0x10
    stop_on = bytearray(P.encode_command(TrackCommand.STOP, 1, Mode.E_STOP).data)
    stop_on[2] |= 0x01
    stop_on[0] = P.crc(P.cmd_id, stop_on)
    frames = [
        can.Message(arbitration_id=P.cmd_id, data=bytes(corrupt), is_extended_id=False),
        P.encode_command(TrackCommand.LEFT, 0),  # repeated
        can.Message(arbitration_id=P.cmd_id, data=bytes(left.data)[:3], is_extended_id=False),
        can.Message(arbitration_id=P.cmd_id, data=bytes(stop_on), is_extended_id=False),
        can.Message(arbitration_id=0x3AB, data=b"\x00" * 8, is_extended_id=False),
    ]
    for f in frames:
        tester.send(f)
    ecu.tick(0.06)  # status due (0.01 on change + 0.04)
    assert ecu.tracks == TrackCommand.STRAIGHT
    assert ecu.rejected == {"bad_crc": 1, "repeated_counter": 1, "wrong_dlc": 1,
                            "inconsistent": 1, "unknown_id": 1}
    status = _statuses(tester)[-1]
    assert status.faults == EcuFault.CRC | EcuFault.COUNTER | EcuFault.DLC | EcuFault.INCONSISTENT
    assert status.rejected_frames == 4  # the unknown id is foreign traffic, not a fault
    tester.send(P.encode_command(TrackCommand.LEFT, 5))  # skipped: refused, then resync
    tester.send(P.encode_command(TrackCommand.LEFT, 6))
    ecu.tick(0.07)
    assert ecu.rejected["skipped_counter"] == 1 and ecu.tracks == TrackCommand.LEFT
    ecu.tick(0.12)
    assert _statuses(tester)[-1].faults == EcuFault.NONE  # event flags clear once reported


def test_status_is_cyclic_and_on_change() -> None:
    """TRACK_STATUS every status_period_s, plus one at once when a relay switches; its counter
    steps by one."""
    ecu, tester, _ = _ecu(status_period_s=0.05)
    times = []
    for k in range(1, 201):
        t = k * 0.001
        if k == 120:
            tester.send(P.encode_command(TrackCommand.LEFT, 0))
        ecu.tick(t)
        times.extend(round(t, 6) for _ in _statuses(tester))
    assert times == [0.05, 0.1, 0.12, 0.17]
    ecu2, tester2, _ = _ecu()
    counters = []
    for k in range(1, 30):
        ecu2.tick(k * 0.04)
        counters.extend(s.counter for s in _statuses(tester2))
    assert all((b - a) % 16 == 1 for a, b in itertools.pairwise(counters))


def test_ecu_watchdog_when_the_bridge_dies_and_recovery() -> None:
    """Bridge and ECU share a bus; when the bridge stops, the ECU opens both relays exactly
    watchdog_timeout_s after the last valid frame and reports WATCHDOG_STOP; frames from a
    restarted bridge (new counter sequence) are accepted again."""
    channel = f"ecu-{uuid.uuid4().hex}"
    bus = BusParams(interface="virtual", channel=channel)
    ecu = EcuEmulator(EcuConfig(bus=bus, ecu=EcuParams(watchdog_timeout_s=0.2)), protocol=P)
    bridge = CanBridge(BridgeConfig(bus=bus), protocol=P)
    ecu.tick(0.0)
    t = 0.0
    for k in range(10):  # 0.4 s of normal driving
        t = k * 0.04
        bridge.set_command(TrackCommand.STRAIGHT, t)
        ecu.tick(t)
        bridge.poll(t)
    assert ecu.tracks == TrackCommand.STRAIGHT and bridge.tracks_state == TrackCommand.STRAIGHT
    last_valid = ecu.last_valid_s
    bridge.bus.close()  # the bridge process dies
    for k in range(1, 20):
        ecu.tick(t + k * 0.03)
    assert ecu.tracks == TrackCommand.STOP and ecu.state == EcuState.WATCHDOG_STOP
    assert ecu.transitions[-1] == (pytest.approx(last_valid + 0.2), TrackCommand.STOP)
    assert ecu.watchdog_trips == 1
    restarted = CanBridge(BridgeConfig(bus=bus), protocol=P)
    t2 = t + 1.0
    restarted.tick(t2)
    restarted.set_command(TrackCommand.LEFT, t2)
    ecu.tick(t2)  # the ECU's status: the restarted bridge has not heard it yet -> STOP
    assert ecu.tracks == TrackCommand.STOP
    restarted.poll(t2)
    restarted.set_command(TrackCommand.LEFT, t2 + 0.01)  # ECU heard: drive
    ecu.tick(t2 + 0.01)
    assert ecu.tracks == TrackCommand.LEFT and ecu.state == EcuState.ACTIVE


def test_stuck_relay_reports_relay_fault_and_bridge_latches_stop() -> None:
    """A relay stuck open: status says RELAY_FAULT, the bridge latches a track fault and sends
    STOP(TRACK_FAULT) although the controller keeps commanding STRAIGHT; diagnostics say why."""
    channel = f"ecu-{uuid.uuid4().hex}"
    bus = BusParams(interface="virtual", channel=channel)
    ecu = EcuEmulator(EcuConfig(bus=bus), protocol=P)
    bridge = CanBridge(BridgeConfig(bus=bus), protocol=P)
    ecu.stuck[1] = False  # right relay cannot close
    ecu.tick(0.0)
    for k in range(12):
        t = k * 0.04
        bridge.set_command(TrackCommand.STRAIGHT, t)
        ecu.tick(t)
        bridge.poll(t)
    assert bridge.track_fault.latched and "RELAY_FAULT" in bridge.track_fault.reason
    assert bridge.output == TrackCommand.STOP and bridge.mode == Mode.TRACK_FAULT
    assert ecu.tracks == TrackCommand.STOP  # both relays opened by the bridge's STOP
    assert bridge.ecu_fault_frames["relay"] >= 1
    d = bridge.diagnostics()
    assert d["level"] == 2 and "track fault latched" in d["message"]
    t = 12 * 0.04
    bridge.set_command(TrackCommand.STRAIGHT, t)
    ecu.tick(t)
    assert ecu.tracks == TrackCommand.STOP  # still latched: commands do not clear it
    assert bridge.reset_faults(t)  # relays agree with STOP now: the reset is accepted
    for k in range(1, 8):  # drives again, the stuck relay shows again, latched again
        bridge.set_command(TrackCommand.STRAIGHT, t + k * 0.04)
        ecu.tick(t + k * 0.04)
        bridge.poll(t + k * 0.04)
    assert bridge.track_fault.latched and bridge.track_fault.trips == 2


@settings(max_examples=100, deadline=None)
@given(frames=st.lists(st.tuples(st.sampled_from([0x120, 0x121, 0x7FF, 0x0]),
                                 st.binary(max_size=8)), max_size=30))
def test_random_frames_never_crash_the_ecu_or_move_relays(frames: list[tuple[int, bytes]]
                                                          ) -> None:
    """Property: random traffic never raises; the relays move only if some frame passed every
    check (CRC, DLC, counter, mode) - with random payloads that is almost never."""
    ecu, tester, _ = _ecu()
    for k, (fid, data) in enumerate(frames):
        tester.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
        ecu.tick(0.001 * (k + 1))
    if ecu.accepted == 0:
        assert ecu.tracks == TrackCommand.STOP and ecu.transitions == []
    tester.shutdown()
    ecu.bus.close()


def test_invalid_config_in_code_is_refused_before_any_bus_opens() -> None:
    """A configuration built in code with a bad value raises ParamError naming it; no bus is
    opened (nothing can be sent with a half-valid configuration)."""
    opened: list[BusParams] = []

    def factory(params: BusParams) -> can.BusABC:
        opened.append(params)
        raise AssertionError("must not open")

    with pytest.raises(ParamError, match=r"bus\.bitrate"):
        CanBridge(BridgeConfig(bus=BusParams(interface="virtual", bitrate=123)),
                  bus_factory=factory)
    with pytest.raises(ParamError, match=r"bridge\.period_s"):
        CanBridge(BridgeConfig(bridge=BridgeParams(period_s=-1.0)), bus_factory=factory)
    with pytest.raises(ParamError, match=r"ecu\.watchdog_timeout_s"):
        EcuEmulator(EcuConfig(ecu=EcuParams(watchdog_timeout_s=0.0)), bus_factory=factory)
    assert opened == []


def test_own_echo_is_not_foreign_traffic() -> None:
    """With receive_own_messages, the bridge ignores its own TRACK_CMD echoes."""
    channel = f"ecu-{uuid.uuid4().hex}"
    bridge = CanBridge(BridgeConfig(bus=BusParams(interface="virtual", channel=channel,
                                                  receive_own_messages=True)), protocol=P)
    bridge.set_command(TrackCommand.LEFT, 0.0)
    bridge.tick(0.04)  # receives the echo of the frame of 0.0, then sends the cyclic one
    bridge.tick(0.05)
    assert bridge.own_echo_frames == 2 and bridge.foreign_command_frames == 0
    assert bridge.rx_rejected == {}
