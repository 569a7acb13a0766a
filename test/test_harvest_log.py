"""The per-head harvest log (control/harvest_log.py) and mpc_core's use of it (no rclpy).

Targets (issue 13): the controller's estimated d_lc of each head matches the simulator's true
d_lc within 2 mm with the ideal camera (the rendered camera, 5 mm, is measured by
benchmarks/bench_harvest_log.py: about 40 s per row).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from lettuce_harvester.control.harvest_log import HarvestLog, JsonlWriter
from lettuce_harvester.nodes import mpc_core
from lettuce_harvester.nodes.core_loop import compare_log, run_cores
from lettuce_harvester.nodes.node_params import ParamTable
from lettuce_harvester.sim.metrics import d_lc
from lettuce_harvester.sim.scenarios import scenario


def test_crossing_interpolates_like_the_simulator_metric() -> None:
    rng = np.random.default_rng(3)
    y = np.cumsum(rng.uniform(0.0, 0.004, 400))
    tips = np.column_stack((0.3 + 0.01 * np.sin(6 * y), y))
    heads = np.column_stack((0.3 + rng.normal(0, 0.01, 5), np.linspace(0.1, 0.7, 5)))
    log = HarvestLog(tolerance_m=0.005)
    got = []
    for k, tip in enumerate(tips):
        got += log.update(0.04 * k, tuple(tip), {i: tuple(h) for i, h in enumerate(heads)}
                          if k % 7 == 0 else None, "tracking")
    want = d_lc(tips, heads)
    assert [r.head_id for r in got] == [0, 1, 2, 3, 4]
    assert np.allclose([r.d_lc_m for r in got], want, atol=1e-12)
    for r in got:  # time interpolated between the two samples around the crossing
        k = int(np.flatnonzero(tips[:, 1] >= r.y_m)[0])
        assert 0.04 * (k - 1) < r.t_s <= 0.04 * k
        assert r.status == ("ok" if abs(r.d_lc_m) <= 0.005 else "off_centre")
        assert r.controller_status == "tracking"
    s = log.summary
    assert s.count == 5 and s.max_abs_m == pytest.approx(np.abs(want).max())
    assert s.mean_abs_m == pytest.approx(np.abs(want).mean())


def test_each_head_once_in_order_and_forgotten_heads() -> None:
    log = HarvestLog()
    log.update(0.0, (0.0, 0.0), {1: (0.0, 0.10), 2: (0.01, 0.05), 3: (0.0, -0.8)})
    out = log.update(1.0, (0.002, 0.2))  # passes 2 then 1; 3 is far behind: never logged
    assert [r.head_id for r in out] == [2, 1]
    assert out[0].d_lc_m == pytest.approx(0.25 * 0.002 - 0.01)
    assert log.update(2.0, (0.0, 0.3), {1: (0.0, 0.25)}) == []  # logged ids stay logged
    assert log.update(3.0, (0.0, 0.2)) == []  # backwards: no crossing
    # a head the gate gave up (not in the new set) is not logged
    log.update(4.0, (0.0, 0.3), {7: (0.0, 0.35), 8: (0.02, 0.36)})
    assert [r.head_id for r in log.update(5.0, (0.0, 0.4), {8: (0.02, 0.36)})] == [8]
    log.reset_motion()  # after a clock jump the next sample starts afresh
    log.update(6.0, (0.2, 0.0), {9: (0.2, 0.01)})
    assert [r.head_id for r in log.update(7.0, (0.2, 0.02))] == [9]
    assert log.update(8.0, (float("nan"), 0.5)) == []
    assert log.summary.count == 4
    # a new track on the head just logged (re-detected as the tip passed) is not a new head
    log.update(9.0, (0.2, 0.02), {10: (0.203, 0.025)})
    assert log.update(10.0, (0.2, 0.03)) == [] and log.duplicates == 1


def test_jsonl_writer_appends_and_survives_errors(tmp_path: Path) -> None:
    path = tmp_path / "sub" / "log.jsonl"
    w = JsonlWriter(path)
    assert w.write('{"a": 1}') and w.write('{"a": 2}\n')
    w.close()
    assert path.read_text().splitlines() == ['{"a": 1}', '{"a": 2}']
    assert not w.write("x") and w.errors == 1  # closed: counted, not raised
    bad = JsonlWriter(tmp_path)  # a directory: cannot open
    assert bad.errors == 1 and not bad.write("x")


def test_mpc_core_logs_the_paper_row_to_file_and_diagnostics(tmp_path: Path) -> None:
    path = tmp_path / "harvest.jsonl"
    res = run_cores(scenario("paper"), "ideal",
                    mpc_overrides={"node.harvest_log_file": str(path)})
    lines = [json.loads(s) for s in path.read_text().splitlines()]
    assert len(lines) == 10 == len(res.records)
    first = lines[0]
    assert set(first) == {"head_id", "t_s", "frame", "x_m", "y_m", "field_x_m", "field_y_m",
                          "d_lc_m", "status", "controller_status"}
    assert first["frame"] == "odom"
    assert first["x_m"] == pytest.approx(first["field_y_m"])  # REP-103: x along the row
    assert first["y_m"] == pytest.approx(-first["field_x_m"])
    assert [ln["t_s"] for ln in lines] == sorted(ln["t_s"] for ln in lines)
    d = res.mpc.diagnostics("mpc_controller").values
    assert int(d["harvested_heads"]) == 10 and int(d["harvest_log_written"]) == 10
    assert float(d["harvest_max_abs_d_lc_mm"]) == pytest.approx(
        1e3 * max(abs(ln["d_lc_m"]) for ln in lines), abs=0.01)
    c = compare_log(res)
    assert c.matched == c.reached == 10 and c.max_abs_error_m <= 0.002


@pytest.mark.parametrize("row", ["noisy", "curve_r10", "hard"])
def test_estimate_within_2_mm_of_the_truth_ideal_camera(row: str) -> None:
    """Detection noise 5 mm and spurious blobs (noisy, hard), a bend, slip and latency."""
    c = compare_log(run_cores(scenario(row), "ideal"))
    assert c.matched == c.reached == c.logged and c.unmatched_records == 0
    assert c.max_abs_error_m <= 0.002, np.round(1e3 * c.errors_m, 2)


def test_harvest_log_file_can_be_switched_live(tmp_path: Path) -> None:
    table = ParamTable(mpc_core.mpc_groups(), mpc_core.mpc_config_from_flat)
    core = mpc_core.MpcCore(table.config)
    assert core.harvest_writer is None
    ok, reason, _ = table.check({"node.harvest_log_file": str(tmp_path / "a.jsonl")})
    assert ok, reason
    core.set_config(table.commit({"node.harvest_log_file": str(tmp_path / "a.jsonl")}))
    assert core.harvest_writer is not None and core.harvest_writer.path.name == "a.jsonl"
    core.set_config(table.commit({"node.harvest_log_file": ""}))
    assert core.harvest_writer is None
    core.close()
