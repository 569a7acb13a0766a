"""``lettuce-harvester can decode FILE | send | monitor``: the CAN tools.

* ``can decode FILE``: a candump (``candump -L`` ``.log``, or plain ``candump`` text output),
  ASC, BLF, CSV or TRC log (python-can readers, also ``.gz``) decoded with the DBC into a
  timeline: every command change, track-state change, ECU fault, and every rejected frame
  (bad CRC, counter, DLC, unknown id), then a summary. ``--all`` prints every frame.
* ``can send``: bench test against real hardware: runs the bridge in real time on
  ``--interface/--channel``, commands ``--command`` for ``--duration`` seconds (re-sent at the
  control period, as the controller would), then STOP; prints what the ECU reported.
* ``can monitor``: prints the decoded timeline of a live bus until Ctrl-C or ``--duration``.

Exit codes: 0 ok, 1 the bus or ECU reported problems (send) / the file has rejected frames
(decode with ``--strict``), 2 bad arguments or an unreadable file.
"""

from __future__ import annotations

import argparse
import dataclasses
import re
import sys
import time
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any, TextIO

import can

from ..can.bridge import CanBridge
from ..can.config import BridgeConfig, BusParams, load_bridge_config
from ..can.protocol import (
    CommandFrame,
    CounterCheck,
    EcuFault,
    HarvesterProtocol,
    Reject,
    Rejected,
    StatusFrame,
    fault_names,
)
from ..can.runner import RealTimeRunner
from ..control.commands import TrackCommand
from ..params import ParamError, build

_CANDUMP_TEXT = re.compile(
    r"^\s*(?:\((?P<ts>[0-9.]+)\)\s+)?(?P<iface>\S+)\s+(?P<id>[0-9A-Fa-f]{1,8})\s+"
    r"\[(?P<dlc>\d+)\]\s*(?P<data>(?:[0-9A-Fa-f]{2}\s*)*|remote request)\s*$")


def register(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``can`` subcommand (decode / send / monitor) to an argparse subparsers object."""
    p = subparsers.add_parser("can", help="CAN tools: decode logs, bench send, monitor",
                              description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--dbc", metavar="FILE", help="DBC file (default: config/harvester.dbc)")
    sub = p.add_subparsers(dest="can_command", required=True)

    d = sub.add_parser("decode", help="decode a candump / ASC / BLF log into a timeline")
    d.add_argument("file", metavar="FILE", help=".log (candump -L), .txt/.candump (candump "
                   "text), .asc, .blf, .csv, .trc; optionally .gz")
    d.add_argument("--all", action="store_true", help="print every frame, not only changes")
    d.add_argument("--strict", action="store_true", help="exit 1 if any frame was rejected")

    for name, text in (("send", "bench test: drive the tracks through the bridge"),
                       ("monitor", "print the decoded timeline of a live bus")):
        s = sub.add_parser(name, help=text)
        s.add_argument("--config", metavar="FILE",
                       help="can_bridge params file (default: config/can_bridge.yaml)")
        s.add_argument("--interface", help="python-can interface (overrides the config)")
        s.add_argument("--channel", help="channel, e.g. can0 (overrides the config)")
        s.add_argument("--bitrate", type=int, help="bit rate, bit/s (overrides the config)")
        s.add_argument("--duration", type=float, default=None,
                       help="seconds (send: default 2; monitor: default until Ctrl-C)")
        if name == "send":
            s.add_argument("--command", default="STRAIGHT",
                           help="STOP, LEFT, STRAIGHT, RIGHT or 0..3 (default STRAIGHT)")
        else:
            s.add_argument("--all", action="store_true", help="print every frame")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Dispatch ``can decode|send|monitor``; returns the exit code."""
    try:
        protocol = HarvesterProtocol(args.dbc)
    except (OSError, ValueError) as exc:
        print(f"lettuce-harvester can: cannot load the DBC: {exc}", file=sys.stderr)
        return 2
    try:
        if args.can_command == "decode":
            return cmd_decode(args, protocol)
        if args.can_command == "send":
            return cmd_send(args, protocol)
        return cmd_monitor(args, protocol)
    except ParamError as exc:
        print(f"lettuce-harvester can: {exc}", file=sys.stderr)
        return 2


# ---------------------------------------------------------------------- timeline
@dataclasses.dataclass
class _Stats:
    frames: int = 0
    commands: int = 0
    statuses: int = 0
    command_changes: int = 0
    state_changes: int = 0
    rejected: dict[str, int] = dataclasses.field(default_factory=dict)
    faults_seen: dict[str, int] = dataclasses.field(default_factory=dict)
    first_s: float | None = None
    last_s: float | None = None
    # frame period histograms per id: 0.1 ms bins (bounded memory for long logs)
    gap_bins: dict[int, dict[int, int]] = dataclasses.field(default_factory=dict)
    gap_max_s: dict[int, float] = dataclasses.field(default_factory=dict)
    unknown_ids: set[int] = dataclasses.field(default_factory=set)


def _median_ms(bins: dict[int, int]) -> float:
    """Median of a 0.1 ms histogram, ms."""
    total = sum(bins.values())
    acc = 0
    for b in sorted(bins):
        acc += bins[b]
        if 2 * acc >= total:
            return b / 10.0
    return float("nan")


class Timeline:
    """Turns frames into readable lines: changes, faults and rejections (all with ``every``)."""

    def __init__(self, protocol: HarvesterProtocol, every: bool = False) -> None:
        self.protocol = protocol
        self.every = every
        self.stats = _Stats()
        self._checks = {protocol.cmd_id: CounterCheck(), protocol.status_id: CounterCheck()}
        self._last_cmd: tuple[TrackCommand, str] | None = None
        self._last_state: tuple[TrackCommand, str, EcuFault] | None = None
        self._last_seen: dict[int, float] = {}

    def feed(self, msg: can.Message) -> list[str]:
        """The lines for one frame (possibly none)."""
        s = self.stats
        s.frames += 1
        ts = float(msg.timestamp or 0.0)
        if s.first_s is None:
            s.first_s = ts
        s.last_s = ts
        t = ts - s.first_s
        head = f"{t:10.4f}  0x{msg.arbitration_id:03X}"
        out = self.protocol.decode(msg)
        if isinstance(out, Rejected):
            s.rejected[out.reason.value] = s.rejected.get(out.reason.value, 0) + 1
            if out.reason == Reject.UNKNOWN_ID and not self.every:
                if msg.arbitration_id in s.unknown_ids:
                    return []  # other ECUs' traffic: first frame shown, the rest counted
                s.unknown_ids.add(msg.arbitration_id)
                return [(f"{head}  REJECTED {out.reason.value}: {out.detail} (not shown "
                        "again; counted)")]
            return [f"{head}  REJECTED {out.reason.value}: {out.detail}"]
        prev = self._last_seen.get(msg.arbitration_id)
        if prev is not None:
            gap = ts - prev
            bins = s.gap_bins.setdefault(msg.arbitration_id, {})
            key = round(gap * 1e4)
            bins[key] = bins.get(key, 0) + 1
            s.gap_max_s[msg.arbitration_id] = max(s.gap_max_s.get(msg.arbitration_id, 0.0),
                                                  gap)
        self._last_seen[msg.arbitration_id] = ts
        bad = self._checks[msg.arbitration_id].check(out.counter)
        lines = []
        if bad is not None:
            s.rejected[bad.value] = s.rejected.get(bad.value, 0) + 1
            lines.append(f"{head}  REJECTED {bad.value}: counter {out.counter}")
        if isinstance(out, CommandFrame):
            s.commands += 1
            key = (out.command, out.mode.name)
            if self.every or key != self._last_cmd:
                if key != self._last_cmd:
                    s.command_changes += 1
                lines.append(f"{head}  CMD    #{out.counter:<2d} {out.command.name:8s} "
                             f"mode {out.mode.name}")
            self._last_cmd = key
        elif isinstance(out, StatusFrame):
            s.statuses += 1
            state = (out.tracks, out.state.name, out.faults)
            for flag in EcuFault:
                if flag.name and flag != EcuFault.NONE and out.faults & flag:
                    s.faults_seen[flag.name] = s.faults_seen.get(flag.name, 0) + 1
            if self.every or state != self._last_state:
                if state != self._last_state:
                    s.state_changes += 1
                faults = fault_names(out.faults)
                lines.append(f"{head}  STATUS #{out.counter:<2d} tracks {out.tracks.name:8s} "
                             f"ecu {out.state.name}"
                             + (f"  FAULT {faults}" if faults else "")
                             + f"  (cmd #{out.cmd_counter}, rejected {out.rejected_frames})")
            self._last_state = state
        return lines

    def summary(self) -> list[str]:
        """Closing lines: counts, rejections, faults and the frame periods."""
        s = self.stats
        span = (s.last_s - s.first_s) if s.first_s is not None and s.last_s is not None else 0.0
        lines = [(f"-- {s.frames} frames over {span:.3f} s: {s.commands} TRACK_CMD "
                 f"({s.command_changes} changes), {s.statuses} TRACK_STATUS "
                 f"({s.state_changes} changes)")]
        names = {self.protocol.cmd_id: "TRACK_CMD", self.protocol.status_id: "TRACK_STATUS"}
        for fid, bins in sorted(s.gap_bins.items()):
            lines.append(f"-- {names[fid]} period: median {_median_ms(bins):.1f} ms, "
                         f"max {1e3 * s.gap_max_s[fid]:.1f} ms")
        lines.append("-- rejected: " + (", ".join(f"{k} {v}" for k, v in
                                                 sorted(s.rejected.items())) or "none"))
        lines.append("-- ECU faults: " + (", ".join(f"{k} in {v} frames" for k, v in
                                                   sorted(s.faults_seen.items())) or "none"))
        return lines


# ---------------------------------------------------------------------- decode
def read_candump_text(path: Path) -> Iterator[can.Message]:
    """Frames of plain ``candump`` output (``can0  120   [4]  AA BB CC DD``, with or without
    ``-t a`` time stamps); lines that do not match are skipped."""
    with path.open() as fh:
        for n, line in enumerate(fh):
            m = _CANDUMP_TEXT.match(line)
            if m is None:
                continue
            ident = m.group("id")
            remote = m.group("data").strip() == "remote request"
            data = b"" if remote else bytes.fromhex(m.group("data"))
            ts = float(m.group("ts")) if m.group("ts") else n * 1e-6
            yield can.Message(timestamp=ts, arbitration_id=int(ident, 16),
                              is_extended_id=len(ident) > 3, is_remote_frame=remote,
                              dlc=int(m.group("dlc")), data=data, channel=m.group("iface"))


def read_log(path: Path) -> Iterable[can.Message]:
    """Frames of a log file, by suffix (python-can readers; ``.txt``/``.candump`` as text)."""
    suffixes = [x.lower() for x in path.suffixes]
    if suffixes and suffixes[-1] in (".txt", ".candump"):
        return read_candump_text(path)
    return can.LogReader(str(path))


def cmd_decode(args: argparse.Namespace, protocol: HarvesterProtocol,
               out: TextIO | None = None) -> int:
    """``can decode FILE``."""
    out = out or sys.stdout
    path = Path(args.file)
    if not path.is_file():
        print(f"lettuce-harvester can decode: no such file: {path}", file=sys.stderr)
        return 2
    timeline = Timeline(protocol, every=args.all)
    try:
        for msg in read_log(path):
            for line in timeline.feed(msg):
                print(line, file=out)
    except (ValueError, OSError, EOFError, can.CanError) as exc:
        print(f"lettuce-harvester can decode: cannot read {path}: {exc}", file=sys.stderr)
        return 2
    for line in timeline.summary():
        print(line, file=out)
    return 1 if args.strict and timeline.stats.rejected else 0


# ---------------------------------------------------------------------- live
def _config(args: argparse.Namespace) -> BridgeConfig:
    cfg = load_bridge_config(args.config) if args.config else load_bridge_config()
    over = {k: v for k, v in (("interface", args.interface), ("channel", args.channel),
                              ("bitrate", args.bitrate)) if v is not None}
    if over:
        flat = {f"bus.{k}": v for k, v in dataclasses.asdict(cfg.bus).items()}
        flat.update({f"bus.{k}": v for k, v in over.items()})
        cfg = dataclasses.replace(cfg, bus=build(BusParams, flat, "bus", "command line"))
    return cfg


def cmd_send(args: argparse.Namespace, protocol: HarvesterProtocol,
             out: TextIO | None = None) -> int:
    """``can send``: command for ``--duration`` s through the real-time bridge, then STOP."""
    out = out or sys.stdout
    cfg = _config(args)
    text = str(args.command).upper()
    command: object = TrackCommand[text] if text in TrackCommand.__members__ else None
    if command is None:
        try:
            command = int(text)
        except ValueError:
            command = None
    duration = 2.0 if args.duration is None else float(args.duration)
    if command is None or not 0.0 <= duration <= 3600.0:
        print(f"lettuce-harvester can send: bad --command {args.command!r} or --duration "
              f"{args.duration!r}", file=sys.stderr)
        return 2
    bridge = CanBridge(cfg, protocol=protocol)
    runner = RealTimeRunner(bridge)
    period = cfg.bridge.period_s
    print(f"sending {args.command} on {cfg.bus.interface}/{cfg.bus.channel} for "
          f"{duration:.2f} s", file=out)
    states: list[str] = []
    with runner:
        if not runner.set_command(command):
            print(f"lettuce-harvester can send: command {args.command!r} refused",
                  file=sys.stderr)
            return 2
        t_end = time.monotonic() + duration
        try:
            while time.monotonic() < t_end:
                runner.set_command(command)
                state = runner.tracks_state
                name = state.name if state is not None else "unknown"
                if not states or states[-1] != name:
                    states.append(name)
                time.sleep(period)
        except KeyboardInterrupt:
            print("interrupted: STOP", file=out)
        diag = runner.diagnostics()
    print("ECU-reported tracks: " + " -> ".join(states or ["no status"]), file=out)
    for key in ("frames_sent", "status_frames", "ecu_state", "ecu_faults", "rx_rejected",
                "bus.send_errors", "bus.faults", "level", "message"):
        print(f"  {key}: {diag.get(key)}", file=out)
    return 0 if diag["level"] == 0 else 1


def cmd_monitor(args: argparse.Namespace, protocol: HarvesterProtocol,
                out: TextIO | None = None) -> int:
    """``can monitor``: decode a live bus until Ctrl-C or ``--duration`` seconds."""
    out = out or sys.stdout
    cfg = _config(args)
    from ..can.bus import open_bus

    try:
        bus = open_bus(cfg.bus)
    except Exception as exc:
        print(f"lettuce-harvester can monitor: cannot open {cfg.bus.interface}/"
              f"{cfg.bus.channel}: {exc}", file=sys.stderr)
        return 2
    timeline = Timeline(protocol, every=args.all)
    t_end = None if args.duration is None else time.monotonic() + float(args.duration)
    try:
        while t_end is None or time.monotonic() < t_end:
            msg = bus.recv(timeout=0.05)
            if msg is None:
                continue
            for line in timeline.feed(msg):
                print(line, file=out, flush=True)
    except KeyboardInterrupt:
        pass
    except (can.CanError, OSError) as exc:
        print(f"lettuce-harvester can monitor: bus error: {exc}", file=sys.stderr)
        return 1
    finally:
        bus.shutdown()
    for line in timeline.summary():
        print(line, file=out)
    return 0
