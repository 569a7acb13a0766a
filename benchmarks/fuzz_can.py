"""Longer fuzz run of the CAN decoder and the ``can decode`` log readers (issue 12).

    python benchmarks/fuzz_can.py [--seconds 60] [--seed 1] [--hang-s 10] [--crash-dir DIR]

The test suite's fuzzing (test/test_fuzz_can.py) is a few seconds of fixed examples; this
runs the same kinds of input for ``--seconds`` from ``--seed`` (same seed, same inputs), round
robin over:

* ``frame``: any frame (id, DLC, data, flags) into ``HarvesterProtocol.decode`` and the
  ``can decode`` timeline; ``frame-crc``: TRACK_CMD / TRACK_STATUS payloads with a correct CRC,
  so the signal decoding is reached;
* ``random:<fmt>``: random bytes (or text) saved as ``x.<fmt>`` into ``read_log``;
* ``mutated:<fmt>``: a log written by python-can's writer for the format with random edits
  (bit flips, bytes set, a cut, spliced bytes, lines dropped, doubled, swapped, replaced);
* ``decode:<fmt>``: ``can decode`` end to end on such a log (exit code 0, 1 or 2; 2 with one
  line on stderr).

Outcomes per kind: ``accepted`` (a frame decoded; a log read completely), ``partial`` (a log
read in part: lines skipped, truncated, corrupt), ``refused`` (a Rejected frame; LogError or
no frame in the log), ``crash``: any other exception, a broken invariant, or more than
``--hang-s`` seconds on one input. Each crash is printed with the start of its input, and the
input saved into ``--crash-dir``. Exit code 1 if anything crashed, else 0.
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import io
import random
import signal
import sys
import tempfile
import time
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "test"))  # can_logs

import can
from can_logs import write_log

from lettuce_harvester.can.protocol import (
    CommandFrame,
    EcuFault,
    EcuState,
    HarvesterProtocol,
    Rejected,
    StatusFrame,
)
from lettuce_harvester.control.commands import TrackCommand
from lettuce_harvester.tools import can_cmd

FORMATS = (".blf", ".asc", ".log", ".csv", ".trc", ".txt")
RANDOM_ONLY = (".db", ".mf4", ".log.gz", ".blf.gz")
SPLICES = (b"inf", b"nan", b"-1e400", b"1e308", b"LOBJ", b"LOGG", b"\x00" * 16, b"\n\n",
           b"99999999999999999999", b"#", b",", b" Rx ", b"R")


class Hang(BaseException):
    """One input took longer than --hang-s (a BaseException: the readers' own ``except
    Exception`` for bad lines must not take it for one)."""


class Broken(Exception):
    """An invariant of the decoder or the readers does not hold."""


def session(protocol: HarvesterProtocol) -> list[can.Message]:
    """A bridge/ECU exchange: commands, statuses (one with a fault), another ECU's frame."""
    out = []
    for k in range(80):
        cmd = protocol.encode_command(TrackCommand.LEFT if k > 30 else TrackCommand.STRAIGHT, k)
        cmd.timestamp, cmd.channel = 100.0 + 0.04 * k, 0
        sts = protocol.encode_status(k > 30, True, EcuState.ACTIVE,
                                     EcuFault.DLC if k == 50 else EcuFault.NONE, k, k, k // 9)
        sts.timestamp, sts.channel = 100.01 + 0.04 * k, 0
        out += [cmd, sts]
    out.insert(40, can.Message(timestamp=100.8, arbitration_id=0x18FEF100, is_extended_id=True,
                               data=b"\xff\x00\x10", channel=0))
    return out


def real_logs(msgs: list[can.Message], folder: Path) -> dict[str, bytes]:
    """The session written by python-can's writers (candump text for .txt), as bytes."""
    out = {}
    for suffix in FORMATS:
        out[suffix] = write_log(folder / f"real{suffix}", msgs).read_bytes()
    return out


def mutate(rng: random.Random, data: bytes) -> bytes:
    """1..6 random edits; positions near the start (the headers) are drawn more often."""
    buf = bytearray(data)
    for _ in range(rng.randint(1, 6)):
        if not buf:
            buf = bytearray(rng.randbytes(rng.randint(0, 64)))
            continue
        at = rng.randrange(len(buf)) if rng.random() < 0.7 else rng.randrange(min(len(buf), 200))
        kind = rng.choice(("flip", "set", "cut", "splice", "line"))
        if kind == "flip":
            buf[at] ^= 1 << rng.randrange(8)
        elif kind == "set":
            buf[at] = rng.choice((0, 0xFF, 0x0A, 0x20, 0x23, 0x2C, 0x2E, 0x39, rng.randrange(256)))
        elif kind == "cut":
            buf = buf[:at]
        elif kind == "splice":
            buf[at:at] = rng.choice(SPLICES) if rng.random() < 0.5 else \
                rng.randbytes(rng.randint(1, 40))
        else:
            lines = bytes(buf).split(b"\n")
            i = rng.randrange(len(lines))
            op = rng.choice(("drop", "double", "swap", "replace"))
            if op == "drop":
                del lines[i]
            elif op == "double":
                lines.insert(i, lines[i])
            elif op == "swap" and i + 1 < len(lines):
                lines[i], lines[i + 1] = lines[i + 1], lines[i]
            else:
                lines[i] = rng.randbytes(rng.randint(0, 60)).replace(b"\n", b"")
            buf = bytearray(b"\n".join(lines))
    return bytes(buf)


def random_frame(rng: random.Random, protocol: HarvesterProtocol, valid_crc: bool) -> can.Message:
    ids = (protocol.cmd_id, protocol.status_id)
    if valid_crc:
        ident = rng.choice(ids)
        length = protocol.cmd.length if ident == protocol.cmd_id else protocol.status.length
        data = bytearray(rng.randbytes(length))
        data[0] = protocol.crc(ident, bytes(data))
        flags = [rng.random() < 0.05 for _ in range(4)]
        dlc = length if rng.random() < 0.9 else rng.randint(0, 64)
    else:
        ident = rng.choice((rng.choice(ids), rng.randrange(0x800), rng.randrange(0x20000000)))
        data = bytearray(rng.randbytes(rng.choice((0, 1, 2, 4, 6, 8, rng.randint(0, 64)))))
        flags = [rng.random() < 0.3 for _ in range(4)]
        dlc = len(data) if rng.random() < 0.7 else rng.randint(0, 64)
    return can.Message(timestamp=rng.uniform(-1e6, 1e6), arbitration_id=ident,
                       is_extended_id=flags[0], is_remote_frame=flags[1],
                       is_error_frame=flags[2], is_fd=flags[3], dlc=dlc, data=bytes(data),
                       check=False)


def check_frames(protocol: HarvesterProtocol, msgs: list[can.Message]) -> str:
    timeline = can_cmd.Timeline(protocol, every=True)
    decoded = 0
    for msg in msgs:
        out = protocol.decode(msg)
        if not isinstance(out, (CommandFrame, StatusFrame, Rejected)):
            raise Broken(f"decode returned {out!r}")
        if not isinstance(out, Rejected):
            decoded += 1
            if msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame or msg.is_fd:
                raise Broken(f"a flagged frame decoded: {msg!r}")
        for line in timeline.feed(msg):
            if not isinstance(line, str):
                raise Broken(f"timeline line {line!r}")
    timeline.summary()
    return "accepted" if decoded else "refused"


def read(protocol: HarvesterProtocol, folder: Path, suffix: str, content: bytes) -> str:
    path = folder / f"x{suffix}"
    path.write_bytes(content)
    report = can_cmd.open_report(path)
    n = 0
    try:
        with can_cmd._capture_reader_warnings(report):
            for msg in can_cmd.read_log(path, report):
                problem = can_cmd.frame_problem(msg)
                if problem:
                    raise Broken(f"an unchecked frame came out: {problem}")
                protocol.decode(msg)
                n += 1
    except can_cmd.LogError:
        if n and suffix != ".db":
            raise Broken(f"LogError after {n} frames") from None
        return "refused"
    if report.frames != n:
        raise Broken(f"report says {report.frames} frames, {n} came out")
    if n == 0:
        return "refused"
    return "accepted" if report.complete else "partial"


def decode(protocol: HarvesterProtocol, folder: Path, suffix: str, content: bytes) -> str:
    path = folder / f"x{suffix}"
    path.write_bytes(content)
    args = argparse.Namespace(file=str(path), all=False, strict=False)
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        rc = can_cmd.cmd_decode(args, protocol, out=io.StringIO())
    lines = err.getvalue().strip().splitlines()
    if rc not in (0, 1, 2) or (rc == 2 and len(lines) != 1) or "Traceback" in err.getvalue():
        raise Broken(f"exit {rc}, stderr {err.getvalue()!r}")
    return {0: "accepted", 1: "partial", 2: "refused"}[rc]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="how long to run (default 60)")
    ap.add_argument("--seed", type=int, default=1, help="seed of all inputs (default 1)")
    ap.add_argument("--hang-s", type=float, default=10.0,
                    help="one input taking longer is a crash (default 10 s)")
    ap.add_argument("--crash-dir", default=None,
                    help="where crashing inputs are saved (default: a new temporary folder)")
    args = ap.parse_args(argv)
    if not args.seconds >= 0 or not args.hang_s > 0:
        ap.error("--seconds must be >= 0 and --hang-s > 0")
    with tempfile.TemporaryDirectory(prefix="fuzz_can_") as work:
        return run(args, Path(work))


def run(args: argparse.Namespace, work: Path) -> int:
    """The fuzz loop; inputs are written into ``work``."""
    rng = random.Random(args.seed)
    protocol = HarvesterProtocol()
    crash_dir = Path(args.crash_dir) if args.crash_dir else \
        Path(tempfile.gettempdir()) / f"fuzz_can_crashes_seed{args.seed}"
    logs = real_logs(session(protocol), work)

    def frame_input(valid: bool) -> Callable[[], tuple[bytes, Callable[[], str]]]:
        def make() -> tuple[bytes, Callable[[], str]]:
            msgs = [random_frame(rng, protocol, valid) for _ in range(rng.randint(1, 20))]
            shown = repr(msgs[:3]).encode()
            return shown, lambda: check_frames(protocol, msgs)
        return make

    def file_input(how: str, suffix: str) -> Callable[[], tuple[bytes, Callable[[], str]]]:
        def make() -> tuple[bytes, Callable[[], str]]:
            if how == "random" and rng.random() < 0.6:
                content = rng.randbytes(rng.randint(0, 2000))
            elif how == "random":  # text: printable ASCII, spaces, newlines, some CJK
                content = "".join(chr(rng.choice((rng.randrange(32, 127), 10, 32,
                                                  rng.randrange(0x3000))))
                                  for _ in range(rng.randint(0, 600))).encode()
            else:
                content = mutate(rng, logs[suffix])
            fn = decode if how == "decode" else read
            return content, lambda: fn(protocol, work, suffix, content)
        return make

    kinds: dict[str, Callable[[], tuple[bytes, Callable[[], str]]]] = {
        "frame": frame_input(False), "frame-crc": frame_input(True)}
    for suffix in FORMATS + RANDOM_ONLY:
        kinds[f"random:{suffix}"] = file_input("random", suffix)
    for suffix in FORMATS:
        kinds[f"mutated:{suffix}"] = file_input("mutated", suffix)
        kinds[f"decode:{suffix}"] = file_input("decode", suffix)

    def on_alarm(signum: int, frame: Any) -> None:
        raise Hang(f"no result after {args.hang_s} s")

    signal.signal(signal.SIGALRM, on_alarm)
    counts: dict[str, collections.Counter[str]] = {k: collections.Counter() for k in kinds}
    crashes = 0
    t_end = time.monotonic() + args.seconds
    names = list(kinds)
    i = 0
    while time.monotonic() < t_end:
        kind = names[i % len(names)]
        i += 1
        content, attempt = kinds[kind]()
        signal.setitimer(signal.ITIMER_REAL, args.hang_s)
        try:
            outcome = attempt()
        except (Exception, Hang) as exc:  # the point: anything that escapes is a crash
            outcome = "crash"
            crashes += 1
            crash_dir.mkdir(parents=True, exist_ok=True)
            saved = crash_dir / f"{crashes:03d}_{kind.replace(':', '_').lstrip('_')}.bin"
            saved.write_bytes(content)
            print(f"CRASH {kind}: {type(exc).__name__}: {exc}\n  input ({len(content)} bytes, "
                  f"saved as {saved}): {content[:200]!r}", file=sys.stderr)
            if not isinstance(exc, (Hang, Broken)):
                traceback.print_exc(limit=4, file=sys.stderr)
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0.0)
        counts[kind][outcome] += 1

    print(f"fuzz_can: seed {args.seed}, {args.seconds:g} s, {i} inputs")
    print(f"{'kind':16s} {'tried':>7s} {'accepted':>9s} {'partial':>8s} {'refused':>8s} "
          f"{'crash':>6s}")
    for kind, c in counts.items():
        print(f"{kind:16s} {sum(c.values()):7d} {c['accepted']:9d} {c['partial']:8d} "
              f"{c['refused']:8d} {c['crash']:6d}")
    print(f"crashes: {crashes}" + (f" (inputs in {crash_dir})" if crashes else ""))
    return 1 if crashes else 0


if __name__ == "__main__":
    sys.exit(main())
