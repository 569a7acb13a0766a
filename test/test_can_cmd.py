"""``lettuce-harvester can decode|send|monitor`` on logs written by python-can and a virtual
bus."""

from __future__ import annotations

import pytest

pytest.importorskip("can", reason="python-can not installed: pip install -r requirements.txt")
pytest.importorskip("cantools", reason="cantools not installed: pip install -r requirements.txt")

import argparse
import copy
import threading
import time
import uuid
from pathlib import Path

import can

from lettuce_harvester.can.bridge import CanBridge
from lettuce_harvester.can.config import BridgeConfig, BusParams, EcuConfig, EcuParams
from lettuce_harvester.can.ecu_emulator import EcuEmulator
from lettuce_harvester.can.protocol import HarvesterProtocol
from lettuce_harvester.control.commands import TrackCommand
from lettuce_harvester.tools import can_cmd

P = HarvesterProtocol()


def _parse(argv: list[str]) -> argparse.Namespace:
    ap = argparse.ArgumentParser()
    can_cmd.register(ap.add_subparsers(dest="command", required=True))
    return ap.parse_args(argv)


def _recorded_session() -> list[can.Message]:
    """Bridge + ECU stepped on simulated time, every frame recorded with its sim time stamp:
    STRAIGHT, LEFT, then a corrupted frame, an unknown id, and a dead bridge (ECU watchdog)."""
    channel = f"cmd-{uuid.uuid4().hex}"
    bus = BusParams(interface="virtual", channel=channel)
    recorder = can.Bus(interface="virtual", channel=channel)
    ecu = EcuEmulator(EcuConfig(bus=bus, ecu=EcuParams(watchdog_timeout_s=0.2)), protocol=P)
    bridge = CanBridge(BridgeConfig(bus=bus), protocol=P)
    injector = can.Bus(interface="virtual", channel=channel)
    frames: list[can.Message] = []

    def collect(t: float) -> None:
        while (m := recorder.recv(0.0)) is not None:
            m.timestamp = 1000.0 + t
            frames.append(m)

    ecu.tick(0.0)
    for k in range(40):
        t = k * 0.04
        if k == 20:
            bad = bytearray(P.encode_command(TrackCommand.RIGHT, 3).data)
            bad[0] ^= 0xA5
            injector.send(can.Message(arbitration_id=P.cmd_id, data=bytes(bad),
                                      is_extended_id=False))
            injector.send(can.Message(arbitration_id=0x7E0, data=b"\x02\x01\x0c",
                                      is_extended_id=False))
        if k == 21:  # other ECUs' traffic repeats: shown once, counted every time
            injector.send(can.Message(arbitration_id=0x7E0, data=b"\x02\x01\x0d",
                                      is_extended_id=False))
        if k < 30:
            bridge.set_command(TrackCommand.STRAIGHT if k < 10 else TrackCommand.LEFT, t)
        ecu.tick(t)
        if k < 30:
            bridge.poll(t)
        collect(t)
    for b in (recorder, injector):
        b.shutdown()
    bridge.bus.close()
    ecu.bus.close()
    return frames


@pytest.fixture(scope="module")
def session() -> list[can.Message]:
    """One recorded session shared by the decode tests."""
    return _recorded_session()


def _write(path: Path, frames: list[can.Message]) -> None:
    if path.suffix == ".txt":
        lines = [f"({m.timestamp:.6f})  vcan0  {m.arbitration_id:03X}   [{m.dlc}]  "
                 + " ".join(f"{b:02X}" for b in m.data) for m in frames]
        path.write_text("\n".join(lines) + "\n")
        return
    with can.Logger(str(path)) as writer:
        for m in frames:
            # The recording's virtual channel names end in random hex; BLF and ASC writers
            # turn trailing digits into a channel number, so give them a plain one.
            m = copy.copy(m)
            m.channel = 0
            writer.on_message_received(m)


@pytest.mark.parametrize("suffix", [".log", ".asc", ".blf", ".txt"])
def test_decode_timeline_from_log_formats(tmp_path: Path, session: list[can.Message],
                                          suffix: str, capsys: pytest.CaptureFixture[str]
                                          ) -> None:
    """candump -L, ASC, BLF and candump text logs decode to the same timeline: the command
    changes, the ECU's track state, the rejected frames (bad CRC, unknown id) and the ECU
    watchdog fault when the bridge died."""
    path = tmp_path / f"session{suffix}"
    _write(path, session)
    args = _parse(["can", "decode", str(path)])
    assert args.func(args) == 0
    text = capsys.readouterr().out
    cmd_lines = [ln.split()[4] for ln in text.splitlines() if "  CMD  " in ln]
    assert cmd_lines[:3] == ["STOP", "STRAIGHT", "LEFT"] or cmd_lines[:2] == ["STRAIGHT", "LEFT"]
    assert "REJECTED bad_crc" in text and text.count("REJECTED unknown_id") == 1
    assert "tracks LEFT" in text and "FAULT WATCHDOG" in text and "FAULT CRC" in text
    assert "rejected: bad_crc 1, unknown_id 2" in text
    assert "TRACK_CMD period: median 40.0 ms" in text
    strict = _parse(["can", "decode", "--strict", str(path)])
    assert strict.func(strict) == 1


def test_decode_all_prints_every_frame(tmp_path: Path, session: list[can.Message],
                                       capsys: pytest.CaptureFixture[str]) -> None:
    """--all prints one line per decoded frame (and every rejected one)."""
    path = tmp_path / "s.log"
    _write(path, session)
    args = _parse(["can", "decode", "--all", str(path)])
    assert args.func(args) == 0
    lines = capsys.readouterr().out.splitlines()
    assert sum(1 for ln in lines if "  CMD  " in ln or "  STATUS " in ln) == len(session) - 3


def test_decode_missing_or_unreadable_file(tmp_path: Path) -> None:
    """A missing file or unknown suffix is exit code 2, not a traceback."""
    assert _parse(["can", "decode", str(tmp_path / "nope.log")]).func(
        _parse(["can", "decode", str(tmp_path / "nope.log")])) == 2
    odd = tmp_path / "x.weird"
    odd.write_text("hello")
    args = _parse(["can", "decode", str(odd)])
    assert args.func(args) == 2


def test_send_against_an_emulated_ecu(capsys: pytest.CaptureFixture[str]) -> None:
    """``can send`` on a virtual bus with an ECU emulator ticking in real time: the ECU
    reports the commanded tracks and no problems (exit 0)."""
    channel = f"bench-{uuid.uuid4().hex}"
    ecu = EcuEmulator(EcuConfig(bus=BusParams(interface="virtual", channel=channel)),
                      protocol=P)
    stop = threading.Event()

    def ecu_loop() -> None:
        while not stop.is_set():
            ecu.tick(time.monotonic())
            time.sleep(0.002)

    ecu.tick(time.monotonic())
    th = threading.Thread(target=ecu_loop, daemon=True)
    th.start()
    try:
        args = _parse(["can", "send", "--interface", "virtual", "--channel", channel,
                       "--command", "LEFT", "--duration", "0.3"])
        rc = args.func(args)
    finally:
        stop.set()
        th.join(1.0)
    ecu.tick(time.monotonic())  # the final STOP frame
    ecu.bus.close()
    out = capsys.readouterr().out
    assert "LEFT" in out.split("ECU-reported tracks:")[1]
    assert rc == 0, out
    assert ecu.accepted >= 5 and ecu.tracks == TrackCommand.STOP  # final STOP


def test_send_and_monitor_bad_arguments(capsys: pytest.CaptureFixture[str]) -> None:
    """A bad command value or bus setting exits 2 naming the problem."""
    args = _parse(["can", "send", "--interface", "virtual", "--channel", "x",
                   "--command", "FAST", "--duration", "0"])
    assert args.func(args) == 2
    args = _parse(["can", "monitor", "--interface", "nosuchbus", "--duration", "0"])
    assert args.func(args) == 2
    assert "bus.interface" in capsys.readouterr().err


def test_monitor_decodes_live_frames(capsys: pytest.CaptureFixture[str]) -> None:
    """``can monitor`` prints the frames another sender puts on the bus."""
    channel = f"mon-{uuid.uuid4().hex}"
    sender = can.Bus(interface="virtual", channel=channel)

    def send_later() -> None:
        time.sleep(0.05)
        for k in range(3):
            sender.send(P.encode_command(TrackCommand.RIGHT, k))

    th = threading.Thread(target=send_later, daemon=True)
    th.start()
    args = _parse(["can", "monitor", "--interface", "virtual", "--channel", channel,
                   "--duration", "0.25", "--all"])
    assert args.func(args) == 0
    th.join(1.0)
    sender.shutdown()
    out = capsys.readouterr().out
    assert out.count("RIGHT") == 3 and "3 TRACK_CMD" in out
