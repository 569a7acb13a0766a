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

from lettuce_harvester.control.config import ControllerConfig, load_controller_config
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
from lettuce_harvester.tools.replay import format_report, load_bag_run, replay

DATA = Path("/work/shared/data/rosbag2")
TOL_D_LC_M = 1e-3  # the brief's round-trip tolerance; in practice the match is exact
# The solver's wall-clock budget (20 ms) is lifted: on a loaded machine a solve cut short by
# the clock makes a run timing-dependent, and these tests are about the bag tools, which must
# reproduce a run exactly when the controller is deterministic.
DETERMINISTIC = ["mpc.time_budget_s=1.0"]


def _cfg() -> ControllerConfig:
    return load_controller_config(None, "mpc", DETERMINISTIC)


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
    return simulate(ROW, _cfg(), keep_outputs=True)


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
                      "/tracks/state": n, "/mpc/predicted_path": n, "/mpc/reference_path": n,
                      "/tf": n, "/tf_static": 1}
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


def test_replay_shows_the_harvest_log_of_the_bag(bags: dict[str, Path], paper_run: SimResult,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    """The open loop replay gives the bag's harvest log: one record per head the recorded tip
    passed, with the d_lc the controller estimates from its own head estimate, and (the bag
    has the simulator's truth) the true d_lc, which the estimate matches within 2 mm (ideal
    camera); the text report lists every head."""
    rep = replay(bags["mcap"], mode="open")
    ol = rep.to_dict()["open_loop"]
    log = ol["harvest_log"]
    assert [round(r["y_m"], 2) for r in log] == [round(y, 2) for y in ROW.lettuce[:, 1]]
    true = paper_run.metrics["d_lc"]
    assert [r["true_d_lc_m"] for r in log] == pytest.approx(true, abs=1e-9)
    assert all(abs(r["d_lc_m"] - r["true_d_lc_m"]) <= 0.002 for r in log)
    assert ol["harvest"]["heads"] == len(ROW.lettuce)
    assert ol["harvest"]["max_error_vs_truth_m"] <= 0.002
    text = format_report(rep)
    assert f"harvest log (recorded tip, replayed head estimates): {len(ROW.lettuce)} heads" in text
    assert sum(line.startswith("  head ") for line in text.splitlines()) == len(ROW.lettuce)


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
    res = simulate(ROW, _cfg(), sim, keep_outputs=True)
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
    res = simulate(_row(3, NOISY, "noisy3"), _cfg(), sim, keep_outputs=True)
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


def test_reconstruction_merges_frames_and_splits_off_row_plants() -> None:
    """Synthetic recording (no simulator): a vehicle driving straight along a row of 4 heads
    with a weed 0.18 m beside it, detections with 3 mm noise. The tracker merges the frames
    into one position per head (error well under the noise's single-frame spread), the row
    gate puts the weed among the off-row plants, and the start pose is the first odometry."""
    from lettuce_harvester.control.geometry import Pose, field_to_vehicle
    from lettuce_harvester.tools.replay import BagRun, reconstruct_row

    cfg = load_controller_config()
    heads = np.array([[0.30, 0.15], [0.32, 0.45], [0.29, 0.75], [0.31, 1.05]])
    weed = np.array([[0.48, 0.60]])
    plants = np.vstack((heads, weed))
    rng = np.random.default_rng(1)
    t = np.arange(0.0, 45.0, 0.04)
    odom = np.column_stack((np.full_like(t, 0.30), -1.35 + 0.06 * t, np.zeros_like(t)))
    dets = []
    for x, y, th in odom:
        rel = field_to_vehicle(plants, Pose(x, y, th))
        seen = rel[cfg.window.contains(rel, cfg.vehicle)]
        dets.append(seen + rng.normal(0.0, 0.003, seen.shape))
    run = BagRun(Path("synthetic"), 0, t, odom, t.copy(), dets, truth_heads=heads)
    rec = reconstruct_row(run, cfg)
    assert len(rec.field.lettuce) == 4
    assert np.allclose(rec.field.weeds, weed, atol=0.003)
    assert rec.truth_error_m is not None and rec.truth_error_m < 0.002
    assert tuple(rec.field.start) == (0.30, -1.35, 0.0)


def test_recorded_solve_times_from_node_diagnostics() -> None:
    """A bag from the ROS graph has no stored metrics: the recorded solve times come from the
    controller's 1 Hz diagnostics windows (mean of means, largest p99 and max, no median)."""
    from lettuce_harvester.tools.replay import BagRun

    run = BagRun(Path("node"), 0, np.zeros(1), np.zeros((1, 3)), np.zeros(1), [np.zeros((0, 2))],
                 solve_windows=[{"solve_mean_ms": 1.0, "solve_p99_ms": 3.0, "solve_max_ms": 4.0},
                                {"solve_mean_ms": 2.0, "solve_p99_ms": 5.0, "solve_max_ms": 6.0},
                                {"solve_mean_ms": 0.0, "solve_p99_ms": 0.0, "solve_max_ms": 0.0}])
    assert run.recorded_solve_ms() == {"mean": 1.5, "p50": None, "p99": 5.0, "max": 6.0}


def test_headerless_commands_follow_the_stamp_clock(tmp_path: Path) -> None:
    """A graph on /clock recorded without --use-sim-time: log times are wall time, header
    stamps sim time. The commands (Int8, no header) are moved onto the stamp clock, so the
    command in force at each odometry stamp is the one sent then."""
    from lettuce_harvester.control.geometry import Pose
    from lettuce_harvester.tools.bag_io import BagWriter
    from lettuce_harvester.tools.bag_record import TYPES, Msgs

    m = Msgs()
    wall = 1_700_000_000 * 10**9
    with BagWriter(tmp_path / "bag") as w:
        for topic in ("odom", "lettuce/detections", "track_command"):
            w.add(topic, TYPES[topic])
        for k in range(10):
            ns = k * 40_000_000
            w.write("odom", wall + ns + 1000, m.odometry(ns, Pose(0.3, 0.01 * k, 0.0), 0.06, 0))
            w.write("lettuce/detections", wall + ns + 2000, m.pose_array(ns, np.zeros((0, 2))))
            w.write("track_command", wall + ns + 3000, m.int8(1 + k % 3))
    run = load_bag_run(tmp_path / "bag")
    assert np.allclose(run.cmd_t, run.odom_t, atol=5e-6)
    assert [run.command_at(float(t), 0.02) for t in run.odom_t] == [1 + k % 3 for k in range(10)]
    assert run.command_at(0.0) is None  # logged 2 us after the step: not yet sent at t
