"""The harvester's CAN protocol: ``config/harvester.dbc`` through cantools, with E2E protection.

Two frames (standard 11-bit ids, classical CAN):

* ``TRACK_CMD`` (0x120, DLC 4, bridge -> ECU): CRC8, 4-bit alive counter, left/right track on,
  mode (why: DRIVE or one of the STOP reasons).
* ``TRACK_STATUS`` (0x121, DLC 6, ECU -> bridge): CRC8, its own alive counter, the last accepted
  command counter, the relays' real state, ECU state, fault flags, rejected-frame and switch
  counts.

Protection is AUTOSAR E2E profile 2: byte 0 is the CRC8H2F (polynomial 0x2F) computed by
``cantools.autosar.compute_profile2_crc`` over bytes 1..DLC-1 followed by the data id
``DataIDList[counter]``; the lists live in the DBC attribute ``E2E_DataIDList``. The counter is
the low nibble of byte 1 and steps by one (mod 16) per frame.

``HarvesterProtocol.decode`` is stateless (id, flags, length, CRC, signal values);
``CounterCheck`` adds the alive-counter rule of one receiver. Every rejection is a typed
``Reject`` reason so receivers can count them.
"""

from __future__ import annotations

import dataclasses
import enum
from pathlib import Path

import can
import cantools
from cantools.autosar import compute_profile2_crc

from ..control.commands import TrackCommand
from ..params import config_dir

CMD_NAME = "TRACK_CMD"
STATUS_NAME = "TRACK_STATUS"
COUNTER_MODULO = 16


class Mode(enum.IntEnum):
    """``Cmd_Mode``: why the bridge sends what it sends. Anything but DRIVE means both off."""

    DRIVE = 0  # the controller's fresh command
    NO_COMMAND = 1  # no command received yet (start-up)
    WATCHDOG = 2  # the controller's command is stale
    E_STOP = 3  # e-stop latched
    BUS_RECOVERY = 4  # bus fault: stop sent before closing / after reopening
    STATUS_LOST = 5  # no valid TRACK_STATUS: the ECU cannot be heard
    TRACK_FAULT = 6  # latched: the tracks did not follow the command (until faults reset)


class EcuState(enum.IntEnum):
    """``Sts_State``: the actuator ECU's state."""

    WAITING = 0  # no valid command yet
    ACTIVE = 1  # following commands
    WATCHDOG_STOP = 2  # no valid command within its timeout: both relays open
    RELAY_FAULT = 3  # a relay does not follow its drive


class EcuFault(enum.IntFlag):
    """The ``Sts_Fault*`` flags of TRACK_STATUS."""

    NONE = 0
    WATCHDOG = 1
    CRC = 2
    COUNTER = 4
    DLC = 8
    INCONSISTENT = 16
    RELAY = 32


def fault_names(faults: EcuFault) -> str:
    """``"CRC|DLC"`` for a fault set, ``""`` for none (the same on every Python version)."""
    return "|".join(f.name for f in _FAULT_ORDER if faults & f)


_FAULT_ORDER = (EcuFault.WATCHDOG, EcuFault.CRC, EcuFault.COUNTER, EcuFault.DLC,
                EcuFault.INCONSISTENT, EcuFault.RELAY)

_FAULT_SIGNALS = {
    EcuFault.WATCHDOG: "Sts_FaultWatchdog",
    EcuFault.CRC: "Sts_FaultCrc",
    EcuFault.COUNTER: "Sts_FaultCounter",
    EcuFault.DLC: "Sts_FaultDlc",
    EcuFault.INCONSISTENT: "Sts_FaultInconsistent",
    EcuFault.RELAY: "Sts_FaultRelay",
}


class Reject(enum.Enum):
    """Why a received frame was not used."""

    UNKNOWN_ID = "unknown_id"
    ERROR_FRAME = "error_frame"
    REMOTE_FRAME = "remote_frame"
    EXTENDED_ID = "extended_id"
    FD_FRAME = "fd_frame"
    WRONG_DLC = "wrong_dlc"
    BAD_CRC = "bad_crc"
    BAD_SIGNAL = "bad_signal"  # a value outside the DBC's value table
    INCONSISTENT = "inconsistent"  # a STOP mode with a track on
    REPEATED_COUNTER = "repeated_counter"
    SKIPPED_COUNTER = "skipped_counter"
    UNEXPECTED = "unexpected"  # a known frame this receiver does not listen to


@dataclasses.dataclass(frozen=True)
class CommandFrame:
    """A decoded TRACK_CMD."""

    left_on: bool
    right_on: bool
    mode: Mode
    counter: int

    @property
    def command(self) -> TrackCommand:
        """The track command the frame asks for."""
        return TrackCommand.from_tracks(self.left_on, self.right_on)


@dataclasses.dataclass(frozen=True)
class StatusFrame:
    """A decoded TRACK_STATUS."""

    left_on: bool
    right_on: bool
    state: EcuState
    faults: EcuFault
    counter: int
    cmd_counter: int
    rejected_frames: int
    switch_count: int

    @property
    def tracks(self) -> TrackCommand:
        """What the crawlers really do, as a track command."""
        return TrackCommand.from_tracks(self.left_on, self.right_on)


@dataclasses.dataclass(frozen=True)
class Rejected:
    """A frame refused, with the reason and a short human-readable detail."""

    reason: Reject
    detail: str = ""


Decoded = CommandFrame | StatusFrame | Rejected


def default_dbc_path() -> Path:
    """``config/harvester.dbc`` of the source tree or the installed share folder."""
    return config_dir() / "harvester.dbc"


def _data_ids(message: cantools.database.can.Message) -> tuple[int, ...]:
    attr = message.dbc.attributes.get("E2E_DataIDList") if message.dbc is not None else None
    if attr is None:
        raise ValueError(f"{message.name}: DBC attribute E2E_DataIDList is missing")
    ids = tuple(int(x.strip(), 0) for x in str(attr.value).split(","))
    if len(ids) != COUNTER_MODULO or not all(0 <= i <= 0xFF for i in ids):
        raise ValueError(f"{message.name}: E2E_DataIDList must hold 16 bytes, got {ids}")
    return ids


class HarvesterProtocol:
    """Encode and decode TRACK_CMD / TRACK_STATUS with the DBC (default
    ``config/harvester.dbc``)."""

    def __init__(self, dbc_path: str | Path | None = None) -> None:
        path = Path(dbc_path) if dbc_path is not None else default_dbc_path()
        self.dbc_path = path
        self.db = cantools.database.load_file(str(path))
        self.cmd = self.db.get_message_by_name(CMD_NAME)
        self.status = self.db.get_message_by_name(STATUS_NAME)
        self.cmd_id: int = self.cmd.frame_id
        self.status_id: int = self.status.frame_id
        self._data_ids = {self.cmd_id: _data_ids(self.cmd), self.status_id: _data_ids(self.status)}
        self._messages = {self.cmd_id: self.cmd, self.status_id: self.status}
        self.period_s = {m.frame_id: (m.cycle_time or 0) / 1000.0 for m in self.db.messages}

    # ----------------------------------------------------------------- E2E helpers
    def crc(self, frame_id: int, payload: bytes) -> int:
        """The E2E profile 2 CRC8 of ``payload`` (byte 0 ignored) for frame ``frame_id``."""
        counter = payload[1] & 0x0F
        crc = compute_profile2_crc(bytes(payload), self._data_ids[frame_id][counter])
        assert crc is not None  # payload >= 2 bytes
        return crc

    def _protect(self, frame_id: int, payload: bytes) -> bytes:
        data = bytearray(payload)
        data[0] = self.crc(frame_id, data)
        return bytes(data)

    # ----------------------------------------------------------------- encode
    def encode_command(self, command: TrackCommand, counter: int,
                       mode: Mode = Mode.DRIVE) -> can.Message:
        """A TRACK_CMD frame for ``command`` with alive counter ``counter`` (mod 16) and CRC.

        A mode other than DRIVE always encodes both tracks off, whatever ``command`` says.
        """
        left, right = TrackCommand(command).tracks_on if mode == Mode.DRIVE else (False, False)
        payload = self.cmd.encode({
            "Cmd_CRC": 0, "Cmd_Counter": counter % COUNTER_MODULO, "Cmd_LeftOn": int(left),
            "Cmd_RightOn": int(right), "Cmd_Mode": int(mode),
        })
        return can.Message(arbitration_id=self.cmd_id, is_extended_id=False,
                           data=self._protect(self.cmd_id, payload))

    def encode_status(self, left_on: bool, right_on: bool, state: EcuState, faults: EcuFault,
                      counter: int, cmd_counter: int, rejected_frames: int = 0,
                      switch_count: int = 0) -> can.Message:
        """A TRACK_STATUS frame with alive counter ``counter`` (mod 16) and CRC."""
        values: dict[str, int] = {
            "Sts_CRC": 0, "Sts_Counter": counter % COUNTER_MODULO,
            "Sts_CmdCounter": cmd_counter % COUNTER_MODULO, "Sts_LeftOn": int(left_on),
            "Sts_RightOn": int(right_on), "Sts_State": int(state),
            "Sts_RejectedFrames": max(0, min(255, rejected_frames)),
            "Sts_SwitchCount": switch_count % 256,
        }
        for flag, name in _FAULT_SIGNALS.items():
            values[name] = int(bool(faults & flag))
        payload = self.status.encode(values)
        return can.Message(arbitration_id=self.status_id, is_extended_id=False,
                           data=self._protect(self.status_id, payload))

    # ----------------------------------------------------------------- decode
    def decode(self, msg: can.Message) -> Decoded:
        """Decode one received frame, or say why it is refused (never raises)."""
        if msg.is_error_frame:
            return Rejected(Reject.ERROR_FRAME, f"error frame id 0x{msg.arbitration_id:X}")
        if msg.is_remote_frame:
            return Rejected(Reject.REMOTE_FRAME, f"remote frame id 0x{msg.arbitration_id:X}")
        frame_id = msg.arbitration_id
        message = self._messages.get(frame_id)
        if message is None:
            return Rejected(Reject.UNKNOWN_ID, f"id 0x{frame_id:X}")
        if msg.is_extended_id:
            return Rejected(Reject.EXTENDED_ID, f"id 0x{frame_id:X} sent as extended")
        if msg.is_fd:
            return Rejected(Reject.FD_FRAME, f"{message.name} sent as CAN FD")
        data = bytes(msg.data)
        if len(data) != message.length or msg.dlc != message.length:
            return Rejected(Reject.WRONG_DLC,
                            f"{message.name} dlc {msg.dlc} ({len(data)} bytes), "
                            f"expected {message.length}")
        if data[0] != self.crc(frame_id, data):
            return Rejected(Reject.BAD_CRC, f"{message.name} crc 0x{data[0]:02X}, expected "
                            f"0x{self.crc(frame_id, data):02X}")
        try:
            sig = message.decode(data, decode_choices=False, scaling=False)
        except Exception as exc:
            return Rejected(Reject.BAD_SIGNAL, f"{message.name}: {exc}")
        if frame_id == self.cmd_id:
            return self._command(sig)
        return self._status(sig)

    @staticmethod
    def _command(sig: dict) -> Decoded:  # type: ignore[type-arg]
        mode_raw = int(sig["Cmd_Mode"])
        if mode_raw not in Mode._value2member_map_:
            return Rejected(Reject.BAD_SIGNAL, f"Cmd_Mode {mode_raw} not in the value table")
        frame = CommandFrame(left_on=bool(sig["Cmd_LeftOn"]), right_on=bool(sig["Cmd_RightOn"]),
                             mode=Mode(mode_raw), counter=int(sig["Cmd_Counter"]))
        if frame.mode != Mode.DRIVE and (frame.left_on or frame.right_on):
            return Rejected(Reject.INCONSISTENT, f"mode {frame.mode.name} with a track on")
        return frame

    @staticmethod
    def _status(sig: dict) -> Decoded:  # type: ignore[type-arg]
        state_raw = int(sig["Sts_State"])
        if state_raw not in EcuState._value2member_map_:
            return Rejected(Reject.BAD_SIGNAL, f"Sts_State {state_raw} not in the value table")
        faults = EcuFault.NONE
        for flag, name in _FAULT_SIGNALS.items():
            if sig[name]:
                faults |= flag
        return StatusFrame(
            left_on=bool(sig["Sts_LeftOn"]), right_on=bool(sig["Sts_RightOn"]),
            state=EcuState(state_raw), faults=faults, counter=int(sig["Sts_Counter"]),
            cmd_counter=int(sig["Sts_CmdCounter"]),
            rejected_frames=int(sig["Sts_RejectedFrames"]),
            switch_count=int(sig["Sts_SwitchCount"]))


class CounterCheck:
    """The E2E profile 2 alive-counter rule of one receiver for one frame id.

    ``delta = (received - last) mod 16``: 0 is a repeated frame (rejected, reference kept);
    1..max_delta is accepted; anything larger is a skipped counter (rejected, and the
    reference re-synchronised to the received value, so the next consecutive frame passes).
    The first frame after construction or ``reset()`` is accepted and synchronises.
    """

    def __init__(self, max_delta: int = 1) -> None:
        if not 1 <= max_delta <= COUNTER_MODULO - 2:
            raise ValueError(f"max_delta = {max_delta} must be in [1, 14]")
        self.max_delta = max_delta
        self.last: int | None = None

    def reset(self) -> None:
        """Forget the reference: the next frame synchronises."""
        self.last = None

    def check(self, counter: int) -> Reject | None:
        """None if ``counter`` is acceptable (and becomes the reference), else the reason."""
        if self.last is None:
            self.last = counter
            return None
        delta = (counter - self.last) % COUNTER_MODULO
        if delta == 0:
            return Reject.REPEATED_COUNTER
        self.last = counter
        if delta > self.max_delta:
            return Reject.SKIPPED_COUNTER
        return None
