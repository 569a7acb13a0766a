"""Fuzz (issue 12): the CAN decoder and the log readers behind ``can decode``.

Fixed seeds (``derandomize=True``), bounded examples, no deadline; a few seconds in all. The
longer run is ``benchmarks/fuzz_can.py``.

* ``HarvesterProtocol.decode`` on any frame (ids, DLC, data, flags; payloads with a valid CRC so
  the signal decoding is reached) returns a decoded frame or a ``Rejected``; the ``can decode``
  timeline takes any of them.
* ``read_log`` on random bytes and on mutations (bit flips, cut, spliced bytes, lines
  dropped, doubled or replaced) of logs written by python-can's own writers (.blf, .asc, .log,
  .csv, .trc, candump text): only checked frames come out, what is not read is in the report,
  and the only exception is ``LogError``; ``can decode`` exits 0, 1 or 2.
"""

from __future__ import annotations

import pytest

pytest.importorskip("can", reason="python-can not installed: pip install -r requirements.txt")
pytest.importorskip("cantools", reason="cantools not installed: pip install -r requirements.txt")
pytest.importorskip("hypothesis", reason="hypothesis not installed: pip install hypothesis")

import argparse
import contextlib
import functools
import io
import tempfile
from pathlib import Path

import can
from can_logs import write_log
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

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

P = HarvesterProtocol()
FUZZ = settings(derandomize=True, deadline=None, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
SUFFIXES = (".blf", ".asc", ".log", ".csv", ".trc", ".txt")


# --------------------------------------------------------------------------- the decoder

ids = st.one_of(st.sampled_from([P.cmd_id, P.status_id]), st.integers(0, 0x7FF),
                st.integers(0, 0x1FFFFFFF))


@st.composite
def frames(draw: st.DrawFn) -> can.Message:
    """Any frame; half of those with a known id and its length get a correct CRC."""
    ident = draw(ids)
    data = bytearray(draw(st.binary(max_size=64)))
    if ident in (P.cmd_id, P.status_id) and draw(st.booleans()):
        length = P.cmd.length if ident == P.cmd_id else P.status.length
        data = bytearray(draw(st.binary(min_size=length, max_size=length)))
        data[0] = P.crc(ident, bytes(data))
    dlc = draw(st.one_of(st.just(len(data)), st.integers(0, 64)))
    return can.Message(timestamp=draw(st.floats(-1e12, 1e12)), arbitration_id=ident,
                       is_extended_id=draw(st.booleans()), is_remote_frame=draw(st.booleans()),
                       is_error_frame=draw(st.booleans()), is_fd=draw(st.booleans()),
                       dlc=dlc, data=bytes(data), check=False)


@settings(FUZZ, max_examples=150)
@given(st.lists(frames(), min_size=1, max_size=30))
def test_decoder_and_timeline_take_any_frame(msgs: list[can.Message]) -> None:
    timeline = can_cmd.Timeline(P, every=True)
    for msg in msgs:
        out = P.decode(msg)
        assert isinstance(out, (CommandFrame, StatusFrame, Rejected))
        if not isinstance(out, Rejected):  # only a clean classic frame of ours decodes
            assert msg.arbitration_id in (P.cmd_id, P.status_id)
            assert not (msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame
                        or msg.is_fd)
        assert all(isinstance(line, str) for line in timeline.feed(msg))
    assert timeline.stats.frames == len(msgs)
    assert timeline.summary()


@settings(FUZZ, max_examples=100)
@given(st.floats(allow_nan=True, allow_infinity=True), st.floats(allow_nan=True))
def test_timeline_takes_any_time_stamps(t0: float, t1: float) -> None:
    """Log readers check stamps; a live bus is not checked, so the timeline must not care."""
    timeline = can_cmd.Timeline(P)
    for k, t in enumerate((t0, t1, t0)):
        msg = P.encode_command(TrackCommand.LEFT, k)
        msg.timestamp = t
        timeline.feed(msg)
    assert timeline.summary()


# --------------------------------------------------------------------------- the log readers


def _session() -> list[can.Message]:
    out = []
    for k in range(60):
        cmd = P.encode_command(TrackCommand.RIGHT if k > 20 else TrackCommand.STRAIGHT, k)
        cmd.timestamp, cmd.channel = 50.0 + 0.04 * k, 0
        sts = P.encode_status(k > 20, True, EcuState.ACTIVE,
                              EcuFault.CRC if k == 30 else EcuFault.NONE, k, k)
        sts.timestamp, sts.channel = 50.01 + 0.04 * k, 0
        out += [cmd, sts]
    other = can.Message(timestamp=51.0, arbitration_id=0x18FF0001, is_extended_id=True,
                        data=b"\x01\x02", channel=0)
    return [*out[:30], other, *out[30:]]


@functools.cache
def real_log(suffix: str) -> bytes:
    """A log of ``_session()`` written by python-can's writer for ``suffix`` (candump text for
    .txt), as bytes."""
    msgs = _session()
    with tempfile.TemporaryDirectory() as d:
        return write_log(Path(d) / f"real{suffix}", msgs).read_bytes()


@st.composite
def mutated(draw: st.DrawFn, data: bytes) -> bytes:
    """``data`` with a few random edits: bit flips, bytes set, a cut, spliced bytes, and for
    text lines dropped, doubled, swapped or replaced."""
    buf = bytearray(data)
    for _ in range(draw(st.integers(1, 4))):
        kind = draw(st.sampled_from(["flip", "set", "cut", "splice", "line"]))
        if not buf:
            buf = bytearray(draw(st.binary(max_size=64)))
            continue
        at = draw(st.one_of(st.integers(0, len(buf) - 1),  # the headers: often
                            st.integers(0, min(len(buf) - 1, 160))))
        if kind == "flip":
            buf[at] ^= 1 << draw(st.integers(0, 7))
        elif kind == "set":
            buf[at] = draw(st.sampled_from([0, 0xFF, ord("\n"), ord(" "), ord("#"), ord(","),
                                            ord("."), ord("9"), draw(st.integers(0, 255))]))
        elif kind == "cut":
            buf = buf[:at]
        elif kind == "splice":
            buf[at:at] = draw(st.one_of(st.binary(max_size=40), st.sampled_from(
                [b"inf", b"nan", b"-1e400", b"1e308", b"LOBJ", b"\x00" * 16, b"\n\n",
                 b"99999999999999999999"])))
        else:
            lines = bytes(buf).split(b"\n")
            i = draw(st.integers(0, len(lines) - 1))
            op = draw(st.sampled_from(["drop", "double", "swap", "replace"]))
            if op == "drop":
                del lines[i]
            elif op == "double":
                lines.insert(i, lines[i])
            elif op == "swap" and i + 1 < len(lines):
                lines[i], lines[i + 1] = lines[i + 1], lines[i]
            else:
                lines[i] = draw(st.binary(max_size=60)).replace(b"\n", b"")
            buf = bytearray(b"\n".join(lines))
    return bytes(buf)


def _read(content: bytes, suffix: str) -> can_cmd.ReadReport:
    """``read_log`` of ``content`` saved as ``x<suffix>``: only LogError may come out, only
    checked frames, and every frame is counted."""
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / f"x{suffix}"
        path.write_bytes(content)
        report = can_cmd.open_report(path)
        n = 0
        try:
            with can_cmd._capture_reader_warnings(report):
                for msg in can_cmd.read_log(path, report):
                    assert isinstance(msg, can.Message)
                    assert can_cmd.frame_problem(msg) == ""
                    P.decode(msg)
                    n += 1
        except can_cmd.LogError as exc:
            assert n == 0 or suffix == ".db", exc  # refused before any frame
            report.stopped = str(exc)
        assert report.frames == n
        return report


def _decode_exit(content: bytes, suffix: str) -> int:
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / f"x{suffix}"
        path.write_bytes(content)
        args = argparse.Namespace(file=str(path), all=False, strict=False)
        err = io.StringIO()
        with contextlib.redirect_stderr(err):
            rc = can_cmd.cmd_decode(args, P, out=io.StringIO())
        assert "Traceback" not in err.getvalue()
        if rc == 2:
            assert len(err.getvalue().strip().splitlines()) == 1, err.getvalue()
        return rc


@pytest.mark.parametrize("suffix", SUFFIXES)
def test_real_logs_read_completely(suffix: str) -> None:
    """The unmutated logs: every frame, nothing skipped (the baseline of the mutations)."""
    report = _read(real_log(suffix), suffix)
    assert report.complete and report.frames == len(_session()), report.summary()
    assert _decode_exit(real_log(suffix), suffix) == 0


@pytest.mark.parametrize("suffix", SUFFIXES)
@settings(FUZZ, max_examples=60)
@given(data=st.data())
def test_mutated_logs(suffix: str, data: st.DataObject) -> None:
    content = data.draw(mutated(real_log(suffix)))
    report = _read(content, suffix)
    assert report.frames <= len(_session()) + content.count(b"\n") + 64


@settings(FUZZ, max_examples=120)
@given(st.sampled_from([*SUFFIXES, ".db", ".mf4", ".log.gz", ".blf.gz"]),
       st.one_of(st.binary(max_size=600),
                 st.text(max_size=300).map(lambda t: t.encode("utf-8", "surrogatepass"))))
def test_random_bytes_any_format(suffix: str, content: bytes) -> None:
    _read(content, suffix)


@settings(FUZZ, max_examples=40)
@given(st.sampled_from(SUFFIXES), st.data())
def test_can_decode_exit_codes_on_mutations(suffix: str, data: st.DataObject) -> None:
    """End to end: ``can decode`` on a mutated log exits 0, 1 or 2 (one line on stderr)."""
    content = data.draw(mutated(real_log(suffix)))
    assert _decode_exit(content, suffix) in (0, 1, 2)
