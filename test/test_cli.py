"""The lettuce-harvester command: JSON keys, tables, plots, errors and exit codes."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from lettuce_harvester.tools.cli import main

KEYS = {"d_lc", "mean_abs_d_lc", "max_abs_d_lc", "within_10mm", "within_25mm",
        "command_changes", "track_toggles", "solve_time_ms", "steps", "sim_time_s",
        "wall_time_s"}


def test_simulate_json_has_the_documented_keys(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulate", "--scenario", "paper", "--json"]) == 0
    m = json.loads(capsys.readouterr().out)
    assert KEYS <= set(m)
    assert set(m["solve_time_ms"]) == {"mean", "p50", "p99", "max"}
    assert len(m["d_lc"]) == 10 and m["max_abs_d_lc"] <= 0.005
    assert m["steps"] > 1000 and m["sim_time_s"] == pytest.approx(0.04 * m["steps"])


def test_simulate_table_overrides_and_plots(tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    fld = Path(__file__).resolve().parents[1] / "config" / "fields" / "paper.yaml"
    rc = main(["simulate", "--field", str(fld), "--controller", "onoff-deadband",
               "--set", "vehicle.harvest_width_m=0.02", "--out", str(tmp_path)])
    assert rc == 0
    out = capsys.readouterr().out
    assert "onoff-deadband" in out and "cmd changes" in out
    for f in ("trajectory.png", "d_lc_hist_onoff-deadband.png", "metrics.json"):
        assert (tmp_path / f).stat().st_size > 1000 or f == "metrics.json"
    assert json.loads((tmp_path / "metrics.json").read_text())["heads"] == 10


def test_compare_reproduces_table_3_order(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["compare", "--scenario", "paper", "--json"]) == 0
    m = json.loads(capsys.readouterr().out)
    assert set(m) == {"mpc", "mpc-reference", "mpc-paper", "onoff", "onoff-deadband"}
    ch = {k: v["command_changes"] for k, v in m.items()}
    assert ch["onoff-deadband"] < ch["mpc-reference"] < ch["mpc-paper"] < ch["onoff"]
    # the crossing cost (default) switches less than the reference cost, and than law 2
    assert ch["mpc"] < ch["mpc-reference"] and ch["mpc"] < ch["onoff-deadband"]
    assert m["mpc"]["max_abs_d_lc"] <= 0.003 < m["onoff-deadband"]["max_abs_d_lc"]


@pytest.mark.parametrize("argv, words", [
    (["simulate", "--set", "mpc.horizon_steps=99"], ["mpc.horizon_steps", "[1, 30]"]),
    (["simulate", "--set", "mpc.q=7"], ["mpc.q", "not a list"]),
    (["simulate", "--field", "/nonexistent/row.yaml"], ["row.yaml", "cannot read"]),
    (["simulate", "--params", "/nonexistent/p.yaml"], ["p.yaml", "cannot read"]),
])
def test_bad_input_exits_2_with_a_clear_message(argv: list[str], words: list[str],
                                                capsys: pytest.CaptureFixture[str]) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err
    for w in words:
        assert w in err


def test_field_paths_are_taken_verbatim(tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    """A path with '#' or one that looks like a number is a path, not YAML."""
    src = Path(__file__).resolve().parents[1] / "config" / "fields" / "paper.yaml"
    for name in ("row #2.yaml", "1e3"):
        f = tmp_path / name
        f.write_text(src.read_text())
        assert main(["simulate", "--field", str(f), "--json"]) == 0
        assert json.loads(capsys.readouterr().out)["heads"] == 10


def test_every_command_first_keeps_freed_memory(monkeypatch: pytest.MonkeyPatch,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    """The CLI tells glibc's allocator to keep freed memory before it runs a command, as the
    nodes do (``allocator.keep_freed_memory``): when it is called, nothing is printed yet."""
    printed_before: list[str] = []
    monkeypatch.setattr("lettuce_harvester.tools.cli.keep_freed_memory",
                        lambda: printed_before.append(capsys.readouterr().out) or "set")
    assert main(["scenarios"]) == 0
    assert printed_before == [""] and "hard" in capsys.readouterr().out


def test_listing_commands(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["scenarios"]) == 0
    assert "hard" in capsys.readouterr().out
    assert main(["params"]) == 0
    assert "mpc.switch_penalty" in capsys.readouterr().out
