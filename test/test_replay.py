"""Record and replay (tools/bag_record.py, tools/replay.py, tools/bag_cmd.py): a simulated run
written as a bag and replayed reproduces itself, and deviations are reported, not hidden."""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rosbags", reason="rosbag tools need the optional extra 'bag' (rosbags)")

from lettuce_harvester.control.config import load_controller_config
from lettuce_harvester.sim.config import SimConfig
from lettuce_harvester.sim.field import Conditions, Field, load_field
from lettuce_harvester.sim.runner import SimResult, simulate
from lettuce_harvester.sim.scenarios import NOISY, paper
from lettuce_harvester.tools import bag_cmd
from lettuce_harvester.tools.bag_io import MissingTopicsError, inspect_bag
from lettuce_harvester.tools.bag_record import (
    SIM_EPOCH_NS,
    RecordError,
    record_run,
)
from lettuce_harvester.tools.replay import load_bag_run, replay

DATA = Path("/work/shared/data/rosbag2")
TOL_D_LC_M = 1e-3  # the brief's round-trip tolerance; in practice the match is exact


def _cli(argv: list[str]) -> int:
    ap = argparse.ArgumentParser()
    bag_cmd.register(ap.add_subparsers(dest="command", required=True))
    args = ap.parse_args(argv)
    return int(args.func(args))


def _row(n: int, conditions: Conditions | None = None, name: str = "paper") -> Field:
    """The first ``n`` heads of the paper's row (a short row keeps the tests fast)."""
    f = paper()
    return Field(lettuce=f.lettuce[:n], start=f.start, conditions=conditions or Conditions(),
                 name=name)


ROW = _row(5)


@pytest.fixture(scope="module")
def paper_run() -> SimResult:
    return simulate(ROW, load_controller_config(), keep_outputs=True)


@pytest.fixture(scope="module")
def bags(paper_run: SimResult, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("bags")
    record_run(d / "mcap", paper_run, storage="mcap")
    record_run(d / "sqlite3", paper_run, storage="sqlite3", verify=False)
    return {"mcap": d / "mcap", "sqlite3": d / "sqlite3"}


def test_recorded_bag_contents(bags: dict[str, Path], paper_run: SimResult) -> None:
    """The bag holds one odometry, detection, command and tracks-state message and one pair of
    paths per control step, stamped k * Delta t (simulated time from 0), diagnostics and truth
    at 1 Hz; read back through the nodes' conversions it gives the logged poses and commands."""
    s = inspect_bag(bags["mcap"])
    n = paper_run.log.steps
    counts = {t: i.read for t, i in s.topics.items()}
    seconds = n * paper_run.config.mpc.control_period_s
    assert abs(counts.pop("/diagnostics") - seconds) <= 2  # 1 Hz, as the node
    assert abs(counts.pop("/sim/lettuce_truth") - seconds) <= 2
    assert counts == {"/lettuce/detections": n, "/odom": n, "/track_command": n,
                      "/tracks/state": n, "/mpc/predicted_path": n, "/mpc/reference_path": n}
    run = load_bag_run(bags["mcap"])
    assert run.origin_ns == SIM_EPOCH_NS
    dt = paper_run.config.mpc.control_period_s
    assert np.allclose(run.odom_t, dt * np.arange(n), atol=1e-9)
    assert np.allclose(run.odom[:, :2], np.array(paper_run.log.pose)[:, :2], atol=0.0)
    assert np.allclose(run.odom[:, 2], np.array(paper_run.log.pose)[:, 2], atol=1e-15)
    assert list(run.cmd) == paper_run.log.command
    assert np.array_equal(run.truth_heads, ROW.lettuce)
    assert s.custom["lettuce_harvester.complete"] == "true"


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_round_trip_closed_loop_reproduces_metrics(bags: dict[str, Path], paper_run: SimResult,
                                                   storage: str) -> None:
    """simulate -> bag -> replay (closed loop, same params): the row rebuilt from detections +
    odometry matches the true heads, and re-simulating it reproduces the run's d_lc per head
    (within 1 mm; observed exact), head count and command changes."""
    rep = replay(bags[storage], mode="closed")
    assert rep.params_source == "recorded params" and rep.complete
    cl = rep.closed_loop
    assert cl is not None
    assert cl.reconstruction.truth_error_m is not None and cl.reconstruction.truth_error_m < 1e-9
    sim_m = paper_run.metrics
    for m in (cl.resim, cl.recorded):
        assert m["heads"] == sim_m["heads"] == len(ROW.lettuce)
        assert m["heads_reached"] == len(ROW.lettuce)
        assert np.allclose(m["d_lc"], sim_m["d_lc"], atol=TOL_D_LC_M, rtol=0.0)
        assert abs(m["max_abs_d_lc"] - sim_m["max_abs_d_lc"]) <= TOL_D_LC_M
        assert m["command_changes"] == sim_m["command_changes"]


def test_open_loop_new_params_reports_differences(bags: dict[str, Path]) -> None:
    """With the paper's cost (no switching penalty) the replayed commands differ; the report
    counts them, and the differing segments cover exactly the differing steps."""
    rep = replay(bags["mcap"], overrides=["mpc.switch_penalty=0.0"], mode="open")
    s = rep.to_dict()["open_loop"]
    assert rep.params_source == "recorded params + --set"
    assert s["differ"] > 0
    assert sum(seg["steps"] for seg in s["segments"]) == s["differ"]
    assert s["command_changes_new"] != s["command_changes_recorded"]
    assert s["first_difference_s"] == pytest.approx(s["segments"][0]["t0_s"])


def test_cli_open_loop_same_params_reproduces_commands(
        bags: dict[str, Path], paper_run: SimResult, tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    """``replay BAG --mode open --save-field F --out D --json`` with the recorded params: the
    recorded detections + odometry give exactly the recorded command at every step (one frame
    per step, none skipped); exit 0, one JSON object; the saved field loads with the true
    heads and start; the outputs exist."""
    f = tmp_path / "row.yaml"
    code = _cli(["replay", str(bags["mcap"]), "--mode", "open", "--save-field", str(f),
                 "--out", str(tmp_path / "out"), "--json"])
    out = json.loads(capsys.readouterr().out)
    ol = out["open_loop"]
    assert code == 0 and out["complete"] is True and out["params"] == "recorded params"
    assert ol["steps"] == ol["compared"] == paper_run.log.steps
    assert ol["differ"] == 0 and ol["segments"] == []
    assert ol["command_changes_new"] == paper_run.metrics["command_changes"]
    assert ol["frames_used"] == paper_run.log.steps and ol["frames_skipped"] == 0
    assert ol["solve_time_ms_recorded"]["p50"] > 0.0
    fld = load_field(f)
    assert np.allclose(fld.lettuce, ROW.lettuce, atol=1e-9)
    assert np.allclose(fld.start, ROW.start, atol=0.0)
    for name in ("replay.json", "commands.png"):
        assert (tmp_path / "out" / name).stat().st_size > 0


def test_incomplete_run_is_never_reported_complete(tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    """A run cut by its time limit is recorded as incomplete; replaying it says INCOMPLETE and
    the CLI exits 1."""
    sim = SimConfig()
    sim = dataclasses.replace(sim, sim=dataclasses.replace(sim.sim, max_time_s=10.0))
    res = simulate(ROW, load_controller_config(), sim, keep_outputs=True)
    assert not res.log.complete and res.log.end_reason == "time_limit"
    record_run(tmp_path / "bag", res, sim=sim, verify=False)
    assert _cli(["replay", str(tmp_path / "bag"), "--mode", "open", "--json"]) == 1
    out = json.loads(capsys.readouterr().out)
    assert out["open_loop"]["differ"] == 0 and out["open_loop"]["steps"] == res.log.steps
    assert out["complete"] is False and out["open_loop"]["complete"] is False
    assert any("incomplete" in n for n in out["notes"])


def test_record_checks_regenerated_frames(tmp_path: Path) -> None:
    """Camera frames are regenerated for the bag: with the run's seed they reproduce every
    logged command (recorded); assuming the default seed for a seed-3 noisy run does not, and
    record_run refuses instead of writing a bag that lies."""
    sim = SimConfig()
    sim = dataclasses.replace(sim, sim=dataclasses.replace(sim.sim, seed=3))
    res = simulate(_row(3, NOISY, "noisy3"), load_controller_config(), sim, keep_outputs=True)
    with pytest.raises(RecordError, match="seed 0"):
        record_run(tmp_path / "wrong", res)
    assert not (tmp_path / "wrong").exists()
    summary = record_run(tmp_path / "right", res, sim=sim)
    assert summary.verification.mismatches == 0 or summary.verification.timing_dependent


@pytest.mark.skipif(not DATA.is_dir(), reason=f"{DATA} (real ROS 2 bags) absent")
def test_replay_of_foreign_bag_names_missing_topics() -> None:
    """Replaying a real ROS 2 bag without the harvester topics names all three missing."""
    with pytest.raises(MissingTopicsError) as exc:
        replay(DATA / "cdr_test_sqlite3")
    assert exc.value.missing == ["lettuce/detections", "odom", "track_command"]
