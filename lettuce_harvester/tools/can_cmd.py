"""``lettuce-harvester can decode FILE | send | monitor``: the CAN tools.

* ``can decode FILE``: a candump (``candump -L`` ``.log``, or plain ``candump`` text output),
  ASC, BLF, CSV or TRC log (python-can readers, also ``.gz``) decoded with the DBC into a
  timeline: every command change, track-state change, ECU fault, and every rejected frame
  (bad CRC, counter, DLC, unknown id), then a summary. ``--all`` prints every frame.
* ``can send``: bench test against real hardware: runs the bridge in real time on
  ``--interface/--channel``, commands ``--command`` for ``--duration`` seconds (re-sent at the
  control period, as the controller would), then STOP; prints what the ECU reported.
* ``can monitor``: prints the decoded timeline of a live bus until Ctrl-C or ``--duration``.

Exit codes (a run that did not do what was asked never exits 0):

* ``decode``: 0 the whole file was decoded; 1 it could be read only in part (lines or rows
  skipped, reader warnings, a truncated or corrupt file: the timeline up to there is printed,
  then what was skipped and where it stopped), or, with ``--strict``, frames were rejected
  (bad CRC, counter, DLC, unknown id); 2 not a CAN log at all (unknown suffix, empty, wrong
  format, no frame in it), with one message naming the file and what was expected.
  Piped into a reader that exits early (``| head``): 0, quietly.
* ``send``: 0 the ECU reported status and the commanded tracks and the bridge saw no
  problem; 1 otherwise (no TRACK_STATUS at all, tracks never reported, bus or ECU faults,
  interrupted); 2 bad arguments.
* ``monitor``: 0 ok, 1 bus error, 2 bad arguments.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import gzip
import logging
import math
import os
import re
import sqlite3
import struct
import sys
import time
import zlib
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, BinaryIO, TextIO

import can
from can.io.asc import ASC_MESSAGE_REGEX
from can.io.blf import BLFParseError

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
    d.add_argument("--strict", action="store_true",
                   help="exit 1 also if any frame was rejected (an incomplete read always "
                   "exits 1)")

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
        gap = ts - prev if prev is not None else math.nan
        if math.isfinite(gap):  # a NaN/inf stamp (live bus: never; logs are checked) is skipped
            bins = s.gap_bins.setdefault(msg.arbitration_id, {})
            key = round(max(-1e7, min(1e7, gap * 1e4)))  # +-1000 s: bins stay few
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


# ---------------------------------------------------------------------- log readers
# Every reader below yields checked frames and records in a ReadReport what it skipped and
# why it stopped; it raises LogError only for a file it cannot read as a CAN log at all.
# The text formats are parsed by python-can's readers, restarted after a bad line (a reader
# ends at the first exception) with the lines before the first frame replayed, so a header
# (ASC base and trigger block, TRC version and columns, the CSV header) still applies.

_EXPECTED = {
    ".log": "a candump -L log (lines like '(1700000000.000000) can0 120#81000300')",
    ".txt": "candump output (lines like 'can0  120   [4]  81 00 03 00')",
    ".candump": "candump output (lines like 'can0  120   [4]  81 00 03 00')",
    ".asc": "a Vector ASC log",
    ".blf": "a Vector BLF log (binary, starting with 'LOGG')",
    ".csv": "a python-can CSV log (timestamp,arbitration_id,extended,remote,error,dlc,data)",
    ".trc": "a PEAK TRC log",
    ".db": "a python-can SQLite log (a table 'messages')",
    ".mf4": "an ASAM MDF4 log",
}
_TEXT_READERS: dict[str, type] = {".log": can.CanutilsLogReader, ".asc": can.ASCReader,
                                  ".csv": can.CSVReader, ".trc": can.TRCReader}
TIME_LIMIT_S = 1e12
"""Largest |time stamp| accepted, s (about 31,700 years: far past any clock, and time
differences stay exact enough and finite)."""
MAX_LEADING_BAD = 200
"""Unreadable lines before the first frame after which a text file is not taken for a log."""
_MAX_REASONS = 3
_MAX_HEAD_LINES = 10_000


class LogError(Exception):
    """The file cannot be read as a CAN log at all (``can decode`` exit code 2)."""


def _short(text: object, limit: int = 120) -> str:
    s = " ".join(str(text).split())
    return s if len(s) <= limit else s[: limit - 3] + "..."


def _why(exc: BaseException) -> str:
    text = _short(exc)
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


@dataclasses.dataclass
class ReadReport:
    """What reading one log did: frames read, units (lines, rows, objects) skipped and why,
    reader warnings, and why reading stopped before the end of the file ("" if it did not)."""

    path: Path
    expected: str
    unit: str = "line"
    frames: int = 0
    skipped: int = 0
    reasons: list[str] = dataclasses.field(default_factory=list)
    warnings: list[str] = dataclasses.field(default_factory=list)
    stopped: str = ""
    where: str = ""  # the reader's position ("line 12"), for what python-can logs

    def skip(self, where: str, why: str) -> None:
        """Count one skipped unit (``where``: "line 12", "row 3") and keep the first reasons."""
        self.skipped += 1
        if len(self.reasons) < _MAX_REASONS:
            self.reasons.append(f"{where}: {_short(why)}")

    def keep(self, msg: can.Message, where: str | None = None) -> bool:
        """Count ``msg`` as a decoded frame (True), or as skipped at ``where`` (default: the
        current position) when ``frame_problem`` finds something wrong with it (False)."""
        problem = frame_problem(msg)
        if problem:
            self.skip(self.where if where is None else where, problem)
            return False
        self.frames += 1
        return True

    def warn(self, why: str) -> None:
        """A warning of the reader (it guessed or dropped something)."""
        if len(self.warnings) < _MAX_REASONS:
            self.warnings.append(f"{self.where}: {_short(why)}" if self.where else _short(why))
        else:
            self.warnings.append("")

    @property
    def complete(self) -> bool:
        """True if the whole file was read and every unit in it was used."""
        return not (self.skipped or self.warnings or self.stopped)

    def problem(self) -> str:
        """One line: why the read is not complete ("" if it is)."""
        parts = []
        if self.stopped:
            parts.append(self.stopped)
        if self.skipped:
            parts.append(f"skipped {self.skipped} {self.unit}{'s' if self.skipped > 1 else ''}"
                         f" ({self.reasons[0]})")
        if self.warnings:
            parts.append(f"{len(self.warnings)} reader warning(s) ({self.warnings[0]})")
        return "; ".join(parts)

    def summary(self) -> list[str]:
        """Closing lines about the file itself."""
        lines = [f"-- read {self.frames} frames from {self.path}"
                 + ("" if self.complete else " (incomplete)")]
        if self.skipped:
            more = " ..." if self.skipped > len(self.reasons) else ""
            lines.append(f"-- skipped {self.skipped} {self.unit}"
                         f"{'s' if self.skipped > 1 else ''}: " + "; ".join(self.reasons) + more
                         + f" (expected {self.expected})")
        if self.warnings:
            shown = [w for w in self.warnings if w]
            lines.append(f"-- reader warnings {len(self.warnings)}: " + "; ".join(shown)
                         + (" ..." if len(self.warnings) > len(shown) else ""))
        if self.stopped:
            lines.append(f"-- INCOMPLETE: {self.stopped}")
        return lines


def frame_problem(msg: can.Message) -> str:
    """Why a frame from a log cannot be a CAN frame ("" if it can)."""
    ts = msg.timestamp
    if (not isinstance(ts, (int, float)) or isinstance(ts, bool) or not math.isfinite(ts)
            or abs(ts) > TIME_LIMIT_S):
        return f"time stamp {ts!r}: expected a finite number of seconds within ±{TIME_LIMIT_S:g}"
    ident = msg.arbitration_id
    if not isinstance(ident, int) or not 0 <= ident <= 0x1FFFFFFF:
        return f"identifier {ident!r}: expected 0..0x1FFFFFFF"
    if not isinstance(msg.dlc, int) or not 0 <= msg.dlc <= 64 or len(msg.data) > 64:
        return f"dlc {msg.dlc!r} with {len(msg.data)} data bytes: expected at most 64"
    return ""


_TRC_UNSUPPORTED = re.compile(r"TRCReader: Unsupported type '(?P<type>.*)'")
_TRC_EVENTS = {"Warng", "Error", "ST", "EC", "ER", "EV"}  # TRC records that are not frames


class _LogCapture(logging.Handler):
    """python-can readers' warnings ("Failed to parse message", "Unknown compression method")
    go to the report instead of stderr while a file is read; so does a TRC line whose record
    type is none of the format's (logged at INFO: the line is dropped)."""

    def __init__(self, report: ReadReport) -> None:
        super().__init__(logging.INFO)
        self.report = report

    def emit(self, record: logging.LogRecord) -> None:
        text = record.getMessage()
        if record.levelno >= logging.WARNING:
            self.report.warn(text)
        elif (m := _TRC_UNSUPPORTED.match(text)) and m.group("type") not in _TRC_EVENTS:
            self.report.skip(self.report.where, f"not a TRC record type: {m.group('type')!r}")


@contextlib.contextmanager
def _capture_reader_warnings(report: ReadReport) -> Iterator[None]:
    logger = logging.getLogger("can.io")
    handler = _LogCapture(report)
    saved = logger.propagate, logger.level
    # the readers' own loggers (can.io.trc ...) must reach this one: once `launch` has been
    # imported in the process (ROS test sessions), new loggers do not propagate by default
    children = [lg for name, lg in logging.Logger.manager.loggerDict.items()
                if name.startswith("can.io.") and isinstance(lg, logging.Logger)]
    child_propagate = [lg.propagate for lg in children]
    for lg in children:
        lg.propagate = True
    logger.addHandler(handler)
    logger.propagate = False
    logger.setLevel(logging.INFO)
    try:
        yield
    finally:
        logger.removeHandler(handler)
        logger.propagate, logger.level = saved
        for lg, prop in zip(children, child_propagate, strict=True):
            lg.propagate = prop


def _open_text(path: Path) -> TextIO:
    """UTF-8 text (undecodable bytes replaced: such a line fails to parse and is skipped)."""
    if path.suffix.lower() == ".gz":
        return gzip.open(path, "rt", encoding="utf-8", errors="replace")
    return path.open(encoding="utf-8", errors="replace")


class _Lines:
    """A text file's lines for a python-can reader: counted, the lines before the first frame
    kept (``head``), ``replay`` lines handed out first; damage of the file (gzip) ends it."""

    def __init__(self, fh: TextIO, check: Callable[[str], str] | None = None,
                 report: ReadReport | None = None) -> None:
        self._fh = fh
        self._check = check
        self._report = report
        self.number = 0
        self.head: list[str] | None = []
        self._replay: list[str] = []
        self.error = ""

    def replay(self, lines: list[str]) -> None:
        self._replay = lines[::-1]

    def __iter__(self) -> _Lines:
        return self

    def __next__(self) -> str:
        if self._replay:
            return self._replay.pop()
        try:
            line = next(self._fh)
        except (OSError, EOFError, zlib.error) as exc:  # a damaged or truncated .gz
            self.error = f"cannot read past line {self.number}: {_why(exc)}"
            raise StopIteration from None
        self.number += 1
        if self._report is not None:
            self._report.where = f"line {self.number}"
        if self.head is not None and len(self.head) < _MAX_HEAD_LINES:
            self.head.append(line)
        if self._check is not None and self._report is not None:
            problem = self._check(line)
            if problem:
                self._report.skip(f"line {self.number}", problem)
        return line

    def close(self) -> None:  # python-can readers close their file at the end: ours
        pass


_ASC_FRAME_WORD = re.compile(r"\s(Rx|Tx)\s", re.IGNORECASE)


def _asc_line_problem(line: str) -> str:
    """python-can's ASC reader ignores every line that is not a frame in its layout (ASC files
    hold comments, statistics and other events); a line naming a direction (Rx/Tx) that it
    would ignore is a damaged frame: say so."""
    text = line.strip()
    if not _ASC_FRAME_WORD.search(text) or ASC_MESSAGE_REGEX.match(text):
        return ""
    return (f"not an ASC frame line {_short(text, 60)!r} (expected '<seconds> <channel> <id> "
            "Rx|Tx d <dlc> <bytes>')")


def _pull(it: Iterator[can.Message]) -> tuple[can.Message | None, Exception | None]:
    """The next frame of a python-can reader, or (None, None) at its end, or (None, the
    exception its parser raised on bad input: any type). Only the reader runs in the try."""
    try:
        return next(it), None
    except StopIteration:
        return None, None
    except Exception as exc:
        return None, exc


def _text_frames(path: Path, reader_cls: type, report: ReadReport) -> Iterator[can.Message]:
    """Frames of a python-can text log; a bad line is skipped (and the reader restarted)."""
    try:
        fh = _open_text(path)
    except OSError as exc:
        raise LogError(_why(exc)) from None
    lines = _Lines(fh, _asc_line_problem if reader_cls is can.ASCReader else None, report)
    prologue: list[str] | None = None  # lines before the first frame (a header)
    leading_bad = 0
    try:
        while True:
            it = iter(reader_cls(lines))
            while True:
                msg, exc = _pull(it)
                if msg is None:
                    break
                if prologue is None and lines.head is not None:
                    prologue = lines.head[:-1]
                    lines.head = None
                if report.keep(msg):
                    yield msg
            if exc is None:
                break  # the reader reached the end of the file
            # a line python-can cannot parse: skip it, go on with a new reader
            report.skip(f"line {lines.number}", _why(exc))
            if prologue is None and lines.head is not None:
                if lines.head:
                    lines.head.pop()  # the bad line is not part of the header
                leading_bad += 1
                if leading_bad >= MAX_LEADING_BAD:
                    report.stopped = f"gave up after {leading_bad} unreadable lines and no frame"
                    break
                lines.replay(list(lines.head))
            else:
                lines.replay(prologue or [])
    finally:
        fh.close()
    if lines.error and not report.stopped:
        report.stopped = lines.error


_CANDUMP_TEXT = re.compile(
    r"^\s*(?:\((?P<ts>[0-9.]+)\)\s+)?(?P<iface>\S+)\s+(?P<id>[0-9A-Fa-f]{1,8})\s+"
    r"\[(?P<dlc>\d+)\]\s*(?P<data>(?:[0-9A-Fa-f]{2}\s*)*|remote request)\s*$")


def read_candump_text(path: Path, report: ReadReport | None = None) -> Iterator[can.Message]:
    """Frames of plain ``candump`` output (``can0  120   [4]  AA BB CC DD``, with or without
    ``-t a`` time stamps); other non-blank lines are skipped and counted in ``report``."""
    report = report if report is not None else ReadReport(path, _EXPECTED[".txt"])
    try:
        fh = _open_text(path)
    except OSError as exc:
        raise LogError(_why(exc)) from None
    lines = _Lines(fh)
    lines.head = None
    leading_bad = 0
    with fh:
        for line in lines:
            n = lines.number
            if not line.strip():
                continue
            m = _CANDUMP_TEXT.match(line)
            try:
                if m is None:
                    raise ValueError(f"not a candump line: {line.strip()!r}")
                ident = m.group("id")
                remote = m.group("data").strip() == "remote request"
                data = b"" if remote else bytes.fromhex(m.group("data"))
                ts = float(m.group("ts")) if m.group("ts") else (n - 1) * 1e-6
                msg = can.Message(timestamp=ts, arbitration_id=int(ident, 16),
                                  is_extended_id=len(ident) > 3, is_remote_frame=remote,
                                  dlc=int(m.group("dlc")), data=data, channel=m.group("iface"))
                problem = frame_problem(msg)
                if problem:
                    raise ValueError(problem)
            except ValueError as exc:
                report.skip(f"line {n}", str(exc))
                if report.frames == 0:
                    leading_bad += 1
                    if leading_bad >= MAX_LEADING_BAD:
                        report.stopped = (f"gave up after {leading_bad} unreadable lines "
                                          "and no frame")
                        return
                continue
            report.frames += 1
            yield msg
    if lines.error:
        report.stopped = lines.error


class _WatchedFile:
    """A binary file that remembers where a read came back shorter than asked (truncation)."""

    def __init__(self, fh: BinaryIO) -> None:
        self._fh = fh
        self.pos = 0
        self.short_at: int | None = None

    def read(self, n: int = -1) -> bytes:
        if n is not None and n < -1:  # a size field smaller than its header
            raise BLFParseError(f"a size field {n} bytes short of its header: corrupt")
        data = self._fh.read(n)
        if n is not None and 0 < len(data) < n and self.short_at is None:
            self.short_at = self.pos + len(data)
        self.pos += len(data)
        return data

    def close(self) -> None:
        self._fh.close()


class _CheckedBLFReader(can.BLFReader):
    """python-can's BLF reader that cannot loop: an inner object of size 0 made it yield the
    same frame forever. The reader's position in the container must advance from one frame to
    the next (``_pos``; without it, a bound: a real object is at least 16 bytes)."""

    def _parse_data(self, data: bytes) -> Iterator[can.Message]:
        limit = len(data) // 16 + 1
        last = None
        for n, msg in enumerate(super()._parse_data(data)):
            pos = getattr(self, "_pos", None)
            if n >= limit or (pos is not None and last is not None and pos <= last):
                raise BLFParseError("an object of size 0 (objects overlap): corrupt container")
            last = pos
            yield msg


def _blf_frames(path: Path, report: ReadReport) -> Iterator[can.Message]:
    """Frames of a BLF; where it is truncated or corrupt, the frames before that point."""
    report.unit = "frame"
    gz = path.suffix.lower() == ".gz"
    try:
        raw: BinaryIO = gzip.open(path, "rb") if gz else path.open("rb")  # type: ignore[assignment]
    except OSError as exc:
        raise LogError(_why(exc)) from None
    fh = _WatchedFile(raw)
    size = None if gz else path.stat().st_size
    try:
        try:
            reader = _CheckedBLFReader(fh)  # type: ignore[arg-type]
        except struct.error:
            raise LogError(f"{fh.pos} bytes, shorter than the BLF file header") from None
        except BLFParseError as exc:
            text = str(exc)
            raise LogError("the file does not start with 'LOGG'"
                           if "Unexpected file format" in text else text) from None
        except Exception as exc:  # gzip damage or whatever the header holds
            raise LogError(f"unreadable BLF header: {_why(exc)}") from None
        it = iter(reader)
        while True:
            msg, exc = _pull(it)
            if msg is None:
                break
            report.where = f"frame {report.frames + report.skipped + 1}"
            if report.keep(msg):
                yield msg
        if exc is not None:  # corrupt data python-can trips over: keep what came before
            if fh.short_at is not None:
                report.stopped = ("truncated: the file ends inside an object at byte "
                                  f"{fh.short_at}")
            elif size is not None and reader.file_size > size:
                report.stopped = (f"truncated: the BLF header says {reader.file_size} bytes, "
                                  f"the file has {size} ({_why(exc)})")
            else:
                report.stopped = f"corrupt before byte {fh.pos}: {_why(exc)}"
            return
        if fh.short_at is not None:
            report.stopped = f"truncated: the file ends inside an object at byte {fh.short_at}"
        elif getattr(reader, "_tail", b""):
            report.stopped = f"truncated: the file ends inside an object at byte {fh.pos}"
        elif size is not None and reader.file_size > size:
            report.stopped = (f"truncated: the BLF header says {reader.file_size} bytes, the "
                              f"file has {size}")
    finally:
        fh.close()


def _sqlite_frames(path: Path, report: ReadReport) -> Iterator[can.Message]:
    """Frames of python-can's SQLite log (table ``messages``: ts, arbitration_id, extended,
    remote, error, dlc, data), opened read-only; a row of the wrong types is skipped."""
    report.unit = "row"
    try:
        con = sqlite3.connect(f"{path.resolve().as_uri()}?mode=ro", uri=True)
    except sqlite3.Error as exc:
        raise LogError(_why(exc)) from None
    try:
        try:
            rows = con.execute("SELECT * FROM messages")
        except sqlite3.Error as exc:
            raise LogError(f"no table 'messages' ({_why(exc)})") from None
        n = 0
        try:
            for n, row in enumerate(rows, 1):
                report.where = f"row {n}"
                if len(row) != 7:
                    raise LogError(f"table 'messages' has {len(row)} columns, expected 7")
                ts, ident, ext, rtr, err, dlc, data = row
                if not isinstance(ts, (int, float)) or not all(
                        isinstance(v, int) for v in (ident, ext, rtr, err, dlc)) or not \
                        isinstance(data, (bytes, type(None))):
                    report.skip(report.where, f"values of the wrong type: {_short(row, 80)}")
                    continue
                msg = can.Message(timestamp=float(ts), arbitration_id=ident,
                                  is_extended_id=bool(ext), is_remote_frame=bool(rtr),
                                  is_error_frame=bool(err), dlc=dlc, data=data or b"")
                if report.keep(msg):
                    yield msg
        except sqlite3.Error as exc:
            if report.frames == 0 and report.skipped == 0:
                raise LogError(_why(exc)) from None
            report.stopped = f"cannot read past row {n}: {_why(exc)}"
    finally:
        con.close()


def _mf4_frames(path: Path, report: ReadReport) -> Iterator[can.Message]:
    """Frames of an MDF4 log (python-can's reader, needs asammdf)."""
    report.unit = "frame"
    try:
        reader = can.MF4Reader(str(path))
    except NotImplementedError:
        raise LogError("reading .mf4 needs asammdf: pip install 'python-can[mf4]'") from None
    except Exception as exc:  # asammdf's many parse errors
        raise LogError(_why(exc)) from None
    try:
        it = iter(reader)
        while True:
            msg, exc = _pull(it)
            if msg is None:
                break
            if report.keep(msg, f"frame {report.frames + report.skipped + 1}"):
                yield msg
        if exc is not None:
            report.stopped = (f"cannot read past frame {report.frames + report.skipped}: "
                              f"{_why(exc)}")
    finally:
        with contextlib.suppress(Exception):
            reader.stop()


def log_format(path: Path) -> str:
    """The log suffix of ``path`` (``.asc`` for ``x.asc`` and ``x.asc.gz``); LogError if it is
    not one ``can decode`` reads."""
    suffixes = [x.lower() for x in path.suffixes]
    if suffixes[-1:] == [".gz"]:
        suffixes = suffixes[:-1]
        if suffixes[-1:] in ([".db"], [".mf4"]):
            raise LogError(f"{suffixes[-1]} cannot be read gzip-compressed")
    suffix = suffixes[-1] if suffixes else ""
    if suffix not in _EXPECTED:
        raise LogError(f"unknown log format {suffix or '(no suffix)'!r}; expected one of "
                       + ", ".join(dict.fromkeys(_EXPECTED)) + " (optionally .gz)")
    return suffix


def open_report(path: Path) -> ReadReport:
    """An empty report for ``path`` saying what the file should be (LogError if unknown)."""
    return ReadReport(path, _EXPECTED[log_format(path)])


def read_log(path: Path, report: ReadReport | None = None) -> Iterator[can.Message]:
    """Checked frames of a log file, by suffix; what was skipped, and why reading stopped, go
    to ``report``. Raises LogError (possibly at the first ``next``) for a file that cannot be
    read as that format at all, never anything else."""
    suffix = log_format(path)
    report = report if report is not None else ReadReport(path, _EXPECTED[suffix])
    if suffix in (".txt", ".candump"):
        return read_candump_text(path, report)
    if suffix == ".blf":
        return _blf_frames(path, report)
    if suffix == ".db":
        return _sqlite_frames(path, report)
    if suffix == ".mf4":
        return _mf4_frames(path, report)
    return _text_frames(path, _TEXT_READERS[suffix], report)


def _stdout_closed() -> int:
    """The reader of our output went away (``| head``): not an error of the input. Point
    stdout at /dev/null so the interpreter's final flush does not fail again (the recipe in
    the Python docs, "Note on SIGPIPE")."""
    with contextlib.suppress(OSError, ValueError):
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    return 0


# ---------------------------------------------------------------------- decode
def cmd_decode(args: argparse.Namespace, protocol: HarvesterProtocol,
               out: TextIO | None = None) -> int:
    """``can decode FILE``: 0 decoded completely, 1 incomplete input (or rejected frames with
    ``--strict``), 2 not a CAN log at all."""
    out = out or sys.stdout
    path = Path(args.file)
    prefix = "lettuce-harvester can decode"
    if not path.is_file():
        print(f"{prefix}: no such file: {path}", file=sys.stderr)
        return 2
    try:
        report = open_report(path)
    except LogError as exc:
        print(f"{prefix}: cannot read {path}: {exc}", file=sys.stderr)
        return 2
    timeline = Timeline(protocol, every=args.all)
    try:
        with _capture_reader_warnings(report):
            for msg in read_log(path, report):
                for line in timeline.feed(msg):
                    print(line, file=out)
        if report.frames == 0:
            why = report.problem() or ("empty file" if path.stat().st_size == 0
                                       else "no CAN frames in it")
            print(f"{prefix}: cannot read {path}: {why}; expected {report.expected}",
                  file=sys.stderr)
            return 2
        for line in timeline.summary() + report.summary():
            print(line, file=out)
        out.flush()
    except LogError as exc:
        print(f"{prefix}: cannot read {path}: {exc}; expected {report.expected}",
              file=sys.stderr)
        return 2
    except BrokenPipeError:
        return _stdout_closed()
    if not report.complete:
        print(f"{prefix}: {path} could not be decoded completely: {report.problem()}",
              file=sys.stderr)
        return 1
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
    interrupted = False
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
            interrupted = True
            print("interrupted: STOP", file=out)
        diag = runner.diagnostics()
    print("ECU-reported tracks: " + " -> ".join(states or ["no status"]), file=out)
    for key in ("frames_sent", "status_frames", "ecu_state", "ecu_faults", "rx_rejected",
                "bus.send_errors", "bus.faults", "level", "message"):
        print(f"  {key}: {diag.get(key)}", file=out)
    problems = ["interrupted"] if interrupted else []
    if diag["level"] != 0:
        problems.append(f"the bridge reports: {diag['message']}")
    if not diag.get("status_frames"):
        problems.append(f"no TRACK_STATUS received from the ECU in {duration:.2f} s (is it "
                        f"powered, on {cfg.bus.interface}/{cfg.bus.channel}, at this bit rate?)")
    elif diag.get("requested") and diag["requested"] not in states:
        problems.append(f"the ECU never reported the tracks {diag['requested']}")
    if diag.get("runner.loop_errors"):
        problems.append(f"{diag['runner.loop_errors']} errors in the bridge loop (last: "
                        f"{diag.get('runner.last_loop_error')})")
    print("result: " + ("NOT OK" if problems else "ok"), file=out)
    if problems:
        print("lettuce-harvester can send: NOT OK: " + "; ".join(problems), file=sys.stderr)
        return 1
    return 0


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
    except BrokenPipeError:  # `can monitor | head`: our reader left, the bus is fine
        bus.shutdown()
        return _stdout_closed()
    except (can.CanError, OSError) as exc:
        print(f"lettuce-harvester can monitor: bus error: {exc}", file=sys.stderr)
        return 1
    finally:
        bus.shutdown()
    try:
        for line in timeline.summary():
            print(line, file=out)
        out.flush()
    except BrokenPipeError:
        return _stdout_closed()
    return 0
