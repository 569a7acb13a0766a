"""can_hub: the CAN link between processes stays on this machine (loopback only).

Every test here binds or connects to 127.0.0.1 (or ::1) only, on a port the OS picks.
"""

from __future__ import annotations

import pytest

pytest.importorskip("can", reason="python-can not installed: pip install -r requirements.txt")
pytest.importorskip("cantools", reason="cantools not installed: pip install -r requirements.txt")
pytest.importorskip("can_remote", reason="python-can-remote not installed: pip install -r "
                    "requirements.txt")

import errno
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import can

from lettuce_harvester.can import hub as hub_module
from lettuce_harvester.can.bridge import CanBridge
from lettuce_harvester.can.config import BridgeConfig, BusParams, EcuConfig
from lettuce_harvester.can.ecu_emulator import EcuEmulator
from lettuce_harvester.can.hub import CanHub, check_loopback, hub_url
from lettuce_harvester.can.protocol import CommandFrame, HarvesterProtocol, Mode
from lettuce_harvester.control.commands import TrackCommand
from lettuce_harvester.nodes.launch_support import hub_port
from lettuce_harvester.params import ParamError

ROOT = Path(__file__).resolve().parents[1]
P = HarvesterProtocol()


def _recv(bus: can.BusABC, timeout_s: float = 2.0) -> can.Message | None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        msg = bus.recv(0.05)
        if msg is not None:
            return msg
    return None


def _connect_when_up(url: str, timeout_s: float = 10.0) -> can.BusABC:
    """A client bus on the hub at ``url``, retried until a hub process has come up."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return can.Bus(interface="remote", channel=url)
        except Exception:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.1)


def test_two_clients_hear_each_other_and_not_themselves() -> None:
    """A frame sent by one client reaches the other, unchanged, and is not echoed back."""
    with CanHub(port=0) as hub:
        a = can.Bus(interface="remote", channel=hub.url)
        b = can.Bus(interface="remote", channel=hub.url)
        try:
            a.send(can.Message(arbitration_id=0x120, data=b"\x01\x02\x03\x04",
                               is_extended_id=False))
            got = _recv(b)
            assert got is not None and got.arbitration_id == 0x120
            assert bytes(got.data) == b"\x01\x02\x03\x04"
            assert a.recv(0.2) is None
        finally:
            a.shutdown()
            b.shutdown()


def test_the_hub_listens_on_loopback_only() -> None:
    """Non-loopback addresses are refused before anything is bound; the socket the hub binds
    is a loopback one; hub URLs and launch ports follow."""
    for host in ("0.0.0.0", "192.168.1.10", "::", "example.org", ""):
        with pytest.raises(ValueError, match="loopback"):
            check_loopback(host)
    assert check_loopback("localhost") == "127.0.0.1" and check_loopback("::1") == "::1"
    with CanHub(port=0) as hub:
        assert hub.server.socket.getsockname()[0] == "127.0.0.1"
        assert hub.url == f"ws://127.0.0.1:{hub.port}/"
    assert hub_url("::1", 5) == "ws://[::1]:5/"
    assert hub_port("remote", "ws://127.0.0.1:54702/") == 54702
    assert hub_port("remote", "ws://localhost/") == 54701
    assert hub_port("socketcan", "vcan0") is None
    with pytest.raises(ParamError, match="loopback"):
        hub_port("remote", "ws://10.0.0.5:54701/")


def test_ipv6_loopback_hub() -> None:
    """The hub also serves on ::1 where the machine has IPv6."""
    if not socket.has_ipv6:
        pytest.skip("no IPv6 on this machine")
    try:
        hub = CanHub(host="::1", port=0)
    except OSError as exc:
        pytest.skip(f"::1 not available: {exc}")
    with hub:
        a = can.Bus(interface="remote", channel=hub.url)
        b = can.Bus(interface="remote", channel=hub.url)
        try:
            a.send(can.Message(arbitration_id=0x121, data=b"\x07", is_extended_id=False))
            got = _recv(b)
            assert got is not None and got.arbitration_id == 0x121
        finally:
            a.shutdown()
            b.shutdown()


def test_a_client_leaving_mid_frame_is_a_log_line_not_a_traceback(
        capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> None:
    """When every process stops at once, the hub's thread for a client that has gone fails
    to send or close (broken pipe, not connected): one log line, no traceback on stderr (the
    launch Ctrl-C tests fail on a traceback). Any other error in that thread keeps its
    traceback."""
    lines: list[tuple[object, ...]] = []  # the hub logger's debug calls, whatever the
    monkeypatch.setattr(hub_module.log, "debug", lambda *a, **_: lines.append(a))  # config
    with CanHub(port=0) as hub:
        for exc in (BrokenPipeError(errno.EPIPE, "Broken pipe"),
                    OSError(errno.ENOTCONN, "not connected")):
            try:
                raise exc
            except OSError:
                hub.server.handle_error(None, ("127.0.0.1", 5))
        assert "Traceback" not in capsys.readouterr().err
        assert len(lines) == 2 and all("left" in str(line[0]) for line in lines)
        # other failures keep their traceback: a bug, a bus or file that cannot be opened
        for exc in (ValueError("a bug in the relay"), OSError(errno.ENODEV, "no device"),
                    PermissionError(errno.EACCES, "denied")):
            try:
                raise exc
            except Exception:
                hub.server.handle_error(None, ("127.0.0.1", 5))
            assert "Traceback" in capsys.readouterr().err


def test_hub_process_survives_a_client_vanishing_while_frames_flow() -> None:
    """A client process killed (SIGKILL: its socket reset, frames unread) while another
    client sends frames: the hub's threads for the vanished client fail on its socket. The
    hub process prints no traceback, keeps relaying between the others and exits 0."""
    import threading

    port = _free_port()
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-m", "lettuce_harvester.can.hub", "--port",
                             str(port), "--linger", "0.5"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, text=True)
    url = hub_url("127.0.0.1", port)
    stop = threading.Event()
    victim = None
    try:
        b = _connect_when_up(url)
        c = can.Bus(interface="remote", channel=url)
        victim = subprocess.Popen(
            [sys.executable, "-c", "import can, sys, time\n"
             f"bus = can.Bus(interface='remote', channel={url!r})\n"
             "print('connected', flush=True)\ntime.sleep(60)"],
            stdout=subprocess.PIPE, text=True, env=env)
        assert victim.stdout is not None and victim.stdout.readline().strip() == "connected"
        frame = can.Message(arbitration_id=0x120, data=bytes(8), is_extended_id=False)

        def send() -> None:
            while not stop.is_set():
                b.send(frame)
                time.sleep(0.001)

        sender = threading.Thread(target=send, daemon=True)
        sender.start()
        time.sleep(0.5)
        victim.kill()  # mid-stream
        victim.wait(5.0)
        time.sleep(1.0)
        while c.recv(0.0) is not None:  # drain what came before
            pass
        assert _recv(c) is not None  # the others still hear each other
        stop.set()
        sender.join(2.0)
        b.shutdown()
        c.shutdown()
        proc.send_signal(signal.SIGINT)
        _out, err = proc.communicate(timeout=10.0)
    finally:
        stop.set()
        for p in (victim, proc):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait()
    assert proc.returncode == 0, err
    assert "Traceback" not in err, err


def test_multicast_is_refused_as_a_bus() -> None:
    """udp_multicast puts frames on the LAN: refused with the reason and the alternative."""
    with pytest.raises(ParamError, match=r"leave this machine.*remote"):
        BridgeConfig(bus=BusParams(interface="udp_multicast", channel="239.74.163.2")
                     ).validated("test")


def test_bridge_drives_the_ecu_through_the_hub_and_stops_when_it_goes() -> None:
    """Bridge and ECU emulator as separate clients of one hub (as in sim.launch.py): a command
    moves the relays; when the hub goes away the ECU's own watchdog opens them and the bridge
    sends nothing but STOP until it is back and a fresh command arrives."""
    hub = CanHub(port=0).start()
    bus = BusParams(interface="remote", channel=hub.url, reconnect_initial_s=0.05,
                    reconnect_max_s=0.1)
    bridge = CanBridge(BridgeConfig(bus=bus), protocol=P)
    ecu = EcuEmulator(EcuConfig(bus=bus), protocol=P)
    t0 = time.monotonic()

    def run(seconds: float, command: TrackCommand | None) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            now = time.monotonic() - t0
            if command is not None:
                bridge.set_command(command, now)
            bridge.tick(now)
            ecu.tick(now)
            time.sleep(0.005)

    try:
        run(0.6, TrackCommand.LEFT)
        assert ecu.tracks == TrackCommand.LEFT and bridge.mode == Mode.DRIVE
        assert bridge.tracks_state == TrackCommand.LEFT
        hub.stop()
        run(0.6, TrackCommand.LEFT)
        assert ecu.tracks == TrackCommand.STOP  # ECU watchdog: no valid frame for 0.2 s
        assert bridge.output == TrackCommand.STOP
        assert not bridge.bus.up or bridge.mode != Mode.DRIVE
    finally:
        bridge.shutdown(time.monotonic() - t0)
        ecu.bus.close()
        hub.stop()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_hub_process_exits_0_on_a_stop_signal_after_its_clients_last_frames(
        sig: signal.Signals) -> None:
    """``can_hub`` as a process (how launch runs it): SIGINT or SIGTERM (twice, as a terminal
    plus launch send) -> it keeps relaying while a client is still there (the bridge's last
    STOP gets through), then exits 0 with no traceback."""
    port = _free_port()
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-m", "lettuce_harvester.can.hub", "--port",
                             str(port), "--linger", "2.0", "--ros-args", "-r", "__node:=x"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, text=True)
    url = hub_url("127.0.0.1", port)
    try:
        a = _connect_when_up(url)
        b = can.Bus(interface="remote", channel=url)
        proc.send_signal(sig)
        proc.send_signal(sig)
        time.sleep(0.2)
        stop = P.encode_command(TrackCommand.STOP, 3, Mode.NO_COMMAND)
        a.send(stop)  # a client's last words after the signal still arrive
        got = _recv(b)
        assert got is not None
        frame = P.decode(got)
        assert isinstance(frame, CommandFrame) and frame.command == TrackCommand.STOP
        a.shutdown()
        b.shutdown()
        out, err = proc.communicate(timeout=10.0)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err
    assert "Traceback" not in err and "stopped" in out
