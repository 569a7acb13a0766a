"""Bad input to the CAN tools (issue 12): ``can decode`` on damaged, truncated, foreign and
garbage logs, ``can send`` with no ECU on the bus, ``can decode | head``.

The rule: unreadable input exits 2 with one message naming the file and what was expected; an
input that could only be read in part is decoded as far as it goes, says what was skipped or
where it stopped, and exits 1 (never 0); no traceback, no hang.
"""

from __future__ import annotations

import pytest

pytest.importorskip("can", reason="python-can not installed: pip install -r requirements.txt")
pytest.importorskip("cantools", reason="cantools not installed: pip install -r requirements.txt")

import argparse
import os
import random
import sqlite3
import subprocess
import sys
from pathlib import Path

import can
from can_logs import write_log

from lettuce_harvester.can.protocol import EcuFault, EcuState, HarvesterProtocol
from lettuce_harvester.control.commands import TrackCommand
from lettuce_harvester.tools import can_cmd

P = HarvesterProtocol()
REPO = Path(__file__).resolve().parents[1]


def _parse(argv: list[str]) -> argparse.Namespace:
    ap = argparse.ArgumentParser()
    can_cmd.register(ap.add_subparsers(dest="command", required=True))
    return ap.parse_args(argv)


def _decode(path: Path, *extra: str) -> int:
    args = _parse(["can", "decode", *extra, str(path)])
    return int(args.func(args))


def frames(n: int = 200) -> list[can.Message]:
    """``n`` TRACK_CMD + ``n`` TRACK_STATUS frames, 40 ms apart, all valid and in sequence."""
    out = []
    for k in range(n):
        cmd = P.encode_command(TrackCommand.LEFT if k >= n // 4 else TrackCommand.STRAIGHT, k)
        cmd.timestamp, cmd.channel = 1000.0 + 0.04 * k, 0
        sts = P.encode_status(True, k >= n // 4, EcuState.ACTIVE, EcuFault.NONE, k, k)
        sts.timestamp, sts.channel = 1000.01 + 0.04 * k, 0
        out += [cmd, sts]
    return out


def _one_error_line(err: str, path: Path) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert str(path) in lines[0] and "Traceback" not in err
    return lines[0]


# --------------------------------------------------------------------------- unreadable: exit 2


@pytest.mark.parametrize("content", [b"", os.urandom(3000), b"LOGG" + bytes(40)],
                         ids=["empty", "garbage", "short-header"])
def test_unreadable_blf_exits_2_naming_the_file(tmp_path: Path, content: bytes,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    """Issue: an empty or garbage .blf raised struct.error / BLFParseError (exit 1)."""
    path = tmp_path / "x.blf"
    path.write_bytes(content)
    assert _decode(path) == 2
    captured = capsys.readouterr()
    line = _one_error_line(captured.err, path)
    assert "expected a Vector BLF log" in line
    assert captured.out == ""


def test_sqlite_and_mf4_and_foreign_db_exit_2(tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    """Issue: a .db (sqlite without python-can's table) raised OperationalError; an .mf4 raised
    NotImplementedError (asammdf missing) or its parse errors."""
    db = tmp_path / "x.db"
    con = sqlite3.connect(db)
    con.execute("create table other(a)")
    con.commit()
    con.close()
    assert _decode(db) == 2
    assert "table 'messages'" in _one_error_line(capsys.readouterr().err, db)
    not_db = tmp_path / "y.db"
    not_db.write_bytes(os.urandom(2000))
    assert _decode(not_db) == 2
    _one_error_line(capsys.readouterr().err, not_db)
    mf4 = tmp_path / "x.mf4"
    mf4.write_bytes(b"MDF     4.10    " + os.urandom(200))
    assert _decode(mf4) == 2
    assert "MDF4" in _one_error_line(capsys.readouterr().err, mf4)


def test_sqlite_log_written_by_python_can_decodes(tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    """The .db reader (now our own, read-only) still reads python-can's SqliteWriter output, and
    a row of the wrong type is skipped and counted (exit 1)."""
    msgs = frames(20)
    db = write_log(tmp_path / "s.db", msgs)
    assert _decode(db) == 0
    assert f"-- read {len(msgs)} frames" in capsys.readouterr().out
    con = sqlite3.connect(db)
    con.execute("insert into messages values ('soon', 288, 0, 0, 0, 4, x'00')")
    con.commit()
    con.close()
    assert _decode(db) == 1
    out = capsys.readouterr().out
    assert "skipped 1 row" in out and f"row {len(msgs) + 1}" in out


def test_bit_flipped_blf_never_crashes(tmp_path: Path,
                                       capsys: pytest.CaptureFixture[str]) -> None:
    """Issue: 39 of 40 single-bit flips of a BLF crashed. Each is now decoded (0 or 1: the bad
    CRC of a flipped payload is a rejected frame, a flipped container is a stop), or refused with
    one line (2)."""
    good = write_log(tmp_path / "good.blf", frames()).read_bytes()
    rng = random.Random(12)
    codes = []
    for _ in range(40):
        data = bytearray(good)
        bit = rng.randrange(8 * len(data))
        data[bit // 8] ^= 1 << (bit % 8)
        path = tmp_path / "flip.blf"
        path.write_bytes(bytes(data))
        rc = _decode(path)
        captured = capsys.readouterr()
        assert "Traceback" not in captured.err
        if rc == 2:
            _one_error_line(captured.err, path)
        else:
            assert rc in (0, 1) and "-- read " in captured.out
            if rc == 1:
                assert "INCOMPLETE" in captured.out or "skipped" in captured.out
        codes.append(rc)
    assert 1 in codes or 2 in codes


def test_blf_header_size_smaller_than_the_header(tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    """Found by the fuzz suite: a header size field below 72 made python-can read(-n), a
    ValueError from the file object."""
    data = bytearray(write_log(tmp_path / "g.blf", frames(5)).read_bytes())
    data[4:8] = (16).to_bytes(4, "little")
    path = tmp_path / "h.blf"
    path.write_bytes(bytes(data))
    assert _decode(path) == 2
    assert "short of its header" in _one_error_line(capsys.readouterr().err, path)


def test_zero_size_blf_object_does_not_hang(tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    """An inner object of size 0 made python-can's BLF parser loop on the same frame forever;
    the reader now stops with 'corrupt'. Uncompressed container so the size field is reachable."""
    path = tmp_path / "z.blf"
    with can.BLFWriter(str(path), compression_level=0) as w:
        for m in frames(4):
            w.on_message_received(m)
    data = bytearray(path.read_bytes())
    inner = data.index(b"LOBJ", data.index(b"LOBJ") + 4)  # first object inside the container
    data[inner + 8: inner + 12] = bytes(4)  # obj_size = 0
    path.write_bytes(bytes(data))
    rc = _decode(path)
    captured = capsys.readouterr()
    assert rc == 1, captured
    assert "-- INCOMPLETE: corrupt" in captured.out
    assert int(captured.out.split("-- read ")[1].split()[0]) <= 1  # no repeats of that frame


# --------------------------------------------------------------------------- partly readable


def test_truncated_blf_says_so_and_exits_1(tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    """Issue: a BLF cut in half decoded 179 of 400 frames with exit 0, also with --strict."""
    msgs = frames()
    good = write_log(tmp_path / "good.blf", msgs).read_bytes()
    path = tmp_path / "cut.blf"
    path.write_bytes(good[: len(good) // 2])
    for extra in ((), ("--strict",)):
        assert _decode(path, *extra) == 1
        captured = capsys.readouterr()
        assert "-- INCOMPLETE" in captured.out and "truncated" in captured.out
        assert "-- rejected: none" in captured.out  # the frames it did read are fine
        line = _one_error_line(captured.err, path)
        assert "truncated" in line
        n = int(captured.out.split("-- read ")[1].split()[0])
        assert 0 < n < len(msgs)


@pytest.mark.parametrize("suffix", [".log", ".asc", ".csv", ".trc", ".txt"])
def test_one_bad_line_is_skipped_counted_and_named(tmp_path: Path, suffix: str,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    """Issue: one bad line in a text log ended the file with no summary (exit 2). Now the line
    is skipped, named with its number, the rest is decoded, and the exit code is 1."""
    msgs = frames(50)
    path = write_log(tmp_path / f"s{suffix}", msgs)
    lines = path.read_text().splitlines(keepends=True)
    keys = (" 120 ", "0x120", "120#", " 0120 ")
    bad = [i for i, ln in enumerate(lines) if any(k in ln for k in keys)][3]
    key = next(k for k in keys if k in lines[bad])
    lines[bad] = lines[bad].replace(key, key.replace("120", "12G"), 1)  # not a hex id
    path.write_text("".join(lines))
    rc = _decode(path)
    out = capsys.readouterr().out
    assert rc == 1, out
    assert f"-- read {len(msgs) - 1} frames" in out
    assert f"skipped 1 line: line {bad + 1}" in out
    assert "TRACK_CMD" in out and "-- rejected:" in out  # the timeline summary is there too


@pytest.mark.parametrize("suffix", [".log", ".asc", ".csv", ".txt"])
def test_inf_timestamp_is_refused_with_its_line(tmp_path: Path, suffix: str,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    """Issue: an inf time stamp raised OverflowError (csv) or printed 'nan s' (log)."""
    msgs = frames(10)
    path = write_log(tmp_path / f"s{suffix}", msgs)
    text = path.read_text()
    stamp = {".log": "1000.040000", ".asc": " 0.040000", ".csv": "1000.04,",
             ".txt": "1000.040000"}[suffix]
    assert stamp in text
    path.write_text(text.replace(stamp, stamp.replace(stamp.strip(" ,"), "inf"), 1))
    rc = _decode(path)
    captured = capsys.readouterr()
    assert rc == 1, captured
    assert "Traceback" not in captured.err and "nan s" not in captured.out
    assert f"-- read {len(msgs) - 1} frames" in captured.out
    assert "skipped 1 line: line " in captured.out
    if suffix != ".txt":
        assert "inf" in captured.out


def test_text_file_with_no_frames_exits_2(tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    """Random text named .log / an empty .csv: not a CAN log at all -> 2 and one line."""
    for name, content in (("x.log", "hello world\nsecond line\n"), ("e.csv", ""),
                          ("b.log", os.urandom(500).decode("latin-1"))):
        path = tmp_path / name
        path.write_text(content, encoding="latin-1")
        assert _decode(path) == 2
        line = _one_error_line(capsys.readouterr().err, path)
        assert "expected" in line


def test_truncated_gzip_log_exits_1(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A .log.gz cut short: the frames before the cut, then 'INCOMPLETE' and exit 1."""
    path = write_log(tmp_path / "s.log.gz", frames(400))
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    assert _decode(path) == 1
    out = capsys.readouterr().out
    assert "-- INCOMPLETE" in out


# --------------------------------------------------------------------------- can send


def test_send_with_no_ecu_is_not_ok(capsys: pytest.CaptureFixture[str]) -> None:
    """Issue: ``can send --duration 0.1`` reported "ok" with 0 status frames received."""
    args = _parse(["can", "send", "--interface", "virtual", "--channel",
                   f"nobody-{os.getpid()}", "--command", "LEFT", "--duration", "0.1"])
    rc = args.func(args)
    captured = capsys.readouterr()
    assert rc == 1, captured.out
    assert "no TRACK_STATUS" in captured.err and "status_frames: 0" in captured.out


# --------------------------------------------------------------------------- broken pipe


def test_decode_into_a_closed_pipe_is_quiet(tmp_path: Path) -> None:
    """Issue: ``can decode | head`` exited 2 blaming the input file for the broken pipe."""
    path = write_log(tmp_path / "big.log", frames(3000))
    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.Popen([sys.executable, "-m", "lettuce_harvester.tools.cli", "can",
                             "decode", "--all", str(path)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, env=env, cwd=tmp_path)
    assert proc.stdout is not None and proc.stderr is not None
    proc.stdout.readline()
    proc.stdout.close()  # `head -1` exits
    err = proc.stderr.read().decode()
    rc = proc.wait(60)
    assert rc == 0, err
    assert err == ""
