"""The DBC-defined frames, their E2E profile 2 protection and the parameter schema."""

from __future__ import annotations

import pytest

pytest.importorskip("can", reason="python-can not installed: pip install -r requirements.txt")
pytest.importorskip("cantools", reason="cantools not installed: pip install -r requirements.txt")
pytest.importorskip("hypothesis", reason="not installed: pip install -r requirements.txt")

from pathlib import Path

import can
import yaml
from cantools.autosar import compute_profile2_crc
from hypothesis import given, settings
from hypothesis import strategies as st

from lettuce_harvester.can.config import (
    BridgeConfig,
    EcuConfig,
    load_bridge_config,
    load_ecu_config,
)
from lettuce_harvester.can.protocol import (
    CommandFrame,
    CounterCheck,
    EcuFault,
    EcuState,
    HarvesterProtocol,
    Mode,
    Reject,
    Rejected,
    StatusFrame,
)
from lettuce_harvester.control.commands import TrackCommand
from lettuce_harvester.params import ParamError, config_dir, flatten, specs, to_flat

P = HarvesterProtocol()


def test_dbc_frames_as_documented() -> None:
    """The DBC holds the two frames with the ids, lengths, cycle times and E2E data ids used."""
    assert (P.cmd_id, P.cmd.length, P.status_id, P.status.length) == (0x120, 4, 0x121, 6)
    assert P.period_s[P.cmd_id] == pytest.approx(0.04)
    assert {s.name for s in P.cmd.signals} == {
        "Cmd_CRC", "Cmd_Counter", "Cmd_LeftOn", "Cmd_RightOn", "Cmd_Mode"}


@pytest.mark.parametrize("command", list(TrackCommand))
@pytest.mark.parametrize("counter", [0, 7, 15])
def test_command_round_trip(command: TrackCommand, counter: int) -> None:
    """Every command and counter encodes to a frame that decodes to the same command."""
    msg = P.encode_command(command, counter)
    out = P.decode(msg)
    assert out == CommandFrame(*command.tracks_on, mode=Mode.DRIVE, counter=counter)
    assert out.command == command


def test_crc_is_autosar_profile2_with_data_id_list() -> None:
    """Byte 0 is cantools' profile 2 CRC over bytes 1.. and DataIDList[counter]."""
    msg = P.encode_command(TrackCommand.RIGHT, 5)
    data = bytes(msg.data)
    assert data[1] & 0x0F == 5
    assert data[0] == compute_profile2_crc(data, 0x66)  # DataIDList[5] of TRACK_CMD
    # same payload, other counter -> other data id -> other CRC
    assert P.encode_command(TrackCommand.RIGHT, 6).data[0] != data[0]


def test_stop_modes_never_drive() -> None:
    """A STOP mode encodes both tracks off whatever command is passed."""
    out = P.decode(P.encode_command(TrackCommand.STRAIGHT, 1, Mode.E_STOP))
    assert isinstance(out, CommandFrame)
    assert (out.left_on, out.right_on, out.mode) == (False, False, Mode.E_STOP)


def test_status_round_trip() -> None:
    """A status frame with faults decodes to the same values."""
    msg = P.encode_status(True, False, EcuState.ACTIVE, EcuFault.CRC | EcuFault.DLC, 9, 3, 300,
                          513)
    out = P.decode(msg)
    assert out == StatusFrame(True, False, EcuState.ACTIVE, EcuFault.CRC | EcuFault.DLC, 9, 3,
                              255, 1)
    assert out.tracks == TrackCommand.RIGHT


def _with(msg: can.Message, **kw: object) -> can.Message:
    fields = {"arbitration_id": msg.arbitration_id, "data": bytes(msg.data),
              "is_extended_id": msg.is_extended_id}
    fields.update(kw)
    return can.Message(**fields)  # type: ignore[arg-type]


def test_rejections_are_typed() -> None:
    """Corrupt CRC, wrong DLC, unknown id, extended id, remote, error and FD frames, bad mode
    values and STOP-with-track-on are each refused with their own reason."""
    good = P.encode_command(TrackCommand.LEFT, 2)
    bad_crc = bytearray(good.data)
    bad_crc[0] ^= 0x01
    flipped = bytearray(good.data)
    flipped[2] ^= 0x01  # a payload bit flip is caught by the CRC too
    cases = {
        Reject.BAD_CRC: _with(good, data=bytes(bad_crc)),
        Reject.WRONG_DLC: _with(good, data=bytes(good.data) + b"\0"),
        Reject.UNKNOWN_ID: _with(good, arbitration_id=0x7FF),
        Reject.EXTENDED_ID: _with(good, is_extended_id=True),
        Reject.REMOTE_FRAME: can.Message(arbitration_id=P.cmd_id, is_remote_frame=True, dlc=4,
                                         is_extended_id=False),
        Reject.ERROR_FRAME: can.Message(arbitration_id=0x40, is_error_frame=True),
        Reject.FD_FRAME: _with(good, is_fd=True),
    }
    for reason, msg in cases.items():
        out = P.decode(msg)
        assert isinstance(out, Rejected) and out.reason == reason, (reason, out)
    assert P.decode(_with(good, data=bytes(flipped))).reason == Reject.BAD_CRC


def _protected(frame_id: int, payload: bytes) -> can.Message:
    data = bytearray(payload)
    data[0] = P.crc(frame_id, data)
    return can.Message(arbitration_id=frame_id, data=bytes(data), is_extended_id=False)


def test_bad_signal_and_inconsistent_rejected_even_with_good_crc() -> None:
    """A correctly protected frame with an undefined mode, or a STOP mode with a track on,
    is still refused."""
    undefined_mode = _protected(P.cmd_id, bytes([0, 1, 7 << 2, 0]))
    stop_but_on = _protected(P.cmd_id, bytes([0, 1, (int(Mode.WATCHDOG) << 2) | 1, 0]))
    assert P.decode(undefined_mode).reason == Reject.BAD_SIGNAL
    assert P.decode(stop_but_on).reason == Reject.INCONSISTENT
    bad_state = _protected(P.status_id, bytes([0, 1, 7 << 2, 0, 0, 0]))
    assert P.decode(bad_state).reason == Reject.BAD_SIGNAL


def test_counter_check_repeat_skip_resync() -> None:
    """Counter rule: first frame syncs, +1 passes (also across the wrap), 0 is a repeat, a
    skip is refused once and then re-synchronised; max_delta 2 tolerates one lost frame."""
    c = CounterCheck(1)
    assert c.check(14) is None
    assert c.check(15) is None
    assert c.check(0) is None  # wrap
    assert c.check(0) == Reject.REPEATED_COUNTER
    assert c.check(2) == Reject.SKIPPED_COUNTER
    assert c.check(3) is None  # re-synchronised on 2
    c2 = CounterCheck(2)
    assert c2.check(1) is None and c2.check(3) is None and c2.check(6) == Reject.SKIPPED_COUNTER
    with pytest.raises(ValueError):
        CounterCheck(15)


@settings(max_examples=300, deadline=None)
@given(frame_id=st.sampled_from([0x120, 0x121, 0x000, 0x7FF, 0x1234567]),
       data=st.binary(max_size=8), extended=st.booleans(), remote=st.booleans(),
       error=st.booleans())
def test_random_frames_never_crash_the_decoder(frame_id: int, data: bytes, extended: bool,
                                               remote: bool, error: bool) -> None:
    """Property: any frame decodes to a frame or a typed rejection, never an exception."""
    if frame_id > 0x7FF:
        extended = True
    msg = can.Message(arbitration_id=frame_id, data=data, is_extended_id=extended,
                      is_remote_frame=remote and not error, is_error_frame=error)
    out = P.decode(msg)
    assert isinstance(out, (CommandFrame, StatusFrame, Rejected))
    if isinstance(out, Rejected):
        assert isinstance(out.reason, Reject)


@settings(max_examples=200, deadline=None)
@given(data=st.binary(min_size=4, max_size=4))
def test_random_payloads_pass_only_with_their_crc(data: bytes) -> None:
    """Property: a random TRACK_CMD payload is accepted only if byte 0 is its CRC."""
    msg = can.Message(arbitration_id=P.cmd_id, data=data, is_extended_id=False)
    out = P.decode(msg)
    if data[0] != P.crc(P.cmd_id, data):
        assert isinstance(out, Rejected) and out.reason == Reject.BAD_CRC


@settings(max_examples=200, deadline=None)
@given(command=st.sampled_from(list(TrackCommand)), counter=st.integers(0, 1000),
       mode=st.sampled_from(list(Mode)))
def test_valid_commands_always_round_trip(command: TrackCommand, counter: int,
                                          mode: Mode) -> None:
    """Property: encode -> decode returns the command (STOP for stop modes) and counter."""
    out = P.decode(P.encode_command(command, counter, mode))
    assert isinstance(out, CommandFrame)
    assert out.counter == counter % 16 and out.mode == mode
    assert out.command == (command if mode == Mode.DRIVE else TrackCommand.STOP)


@settings(max_examples=100, deadline=None)
@given(left=st.booleans(), right=st.booleans(), state=st.sampled_from(list(EcuState)),
       faults=st.integers(0, 63), counter=st.integers(0, 15), cmd_counter=st.integers(0, 15))
def test_valid_status_always_round_trips(left: bool, right: bool, state: EcuState, faults: int,
                                         counter: int, cmd_counter: int) -> None:
    """Property: every status encodes and decodes to itself."""
    out = P.decode(P.encode_status(left, right, state, EcuFault(faults), counter, cmd_counter))
    assert out == StatusFrame(left, right, state, EcuFault(faults), counter, cmd_counter, 0, 0)


# ---------------------------------------------------------------------- parameters
def _yaml() -> dict:  # type: ignore[type-arg]
    return yaml.safe_load((config_dir() / "can_bridge.yaml").read_text())


def test_yaml_equals_dataclass_defaults() -> None:
    """config/can_bridge.yaml lists every parameter with exactly the schema's default."""
    doc = _yaml()
    bridge = flatten(doc["can_bridge"]["ros__parameters"])
    ecu = flatten(doc["ecu_emulator"]["ros__parameters"])
    d = BridgeConfig()
    assert bridge == {**to_flat(d.bus, "bus"), **to_flat(d.bridge, "bridge")}
    e = EcuConfig()
    assert ecu == {**to_flat(e.bus, "bus"), **to_flat(e.ecu, "ecu")}
    assert load_bridge_config() == d and load_ecu_config() == e
    assert all(s.description for s in specs(type(d.bridge)))


@pytest.mark.parametrize(("key", "value", "needle"), [
    ("interface", "socketcann", "bus.interface"),
    ("bitrate", 123456, "bus.bitrate"),
    ("channel", 5, "bus.channel"),
    ("reconnect_max_s", 0.01, "bus.reconnect_max_s"),
    ("colour", "red", "bus.colour"),
])
def test_bad_bus_config_names_the_key(tmp_path: Path, key: str, value: object,
                                      needle: str) -> None:
    """A bad bus value or unknown key is refused with its dotted name in the message."""
    doc = _yaml()
    doc["can_bridge"]["ros__parameters"]["bus"][key] = value
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(doc))
    with pytest.raises(ParamError, match=needle.replace(".", r"\.")):
        load_bridge_config(path)


def test_bad_bridge_value_refused(tmp_path: Path) -> None:
    """An out-of-range bridge value (NaN period) is refused naming bridge.period_s."""
    doc = _yaml()
    doc["can_bridge"]["ros__parameters"]["bridge"]["period_s"] = float("nan")
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(doc))
    with pytest.raises(ParamError, match=r"bridge\.period_s"):
        load_bridge_config(path)
