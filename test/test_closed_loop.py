"""Closed loop on the built-in rows: the issue's accuracy and switching targets."""

from __future__ import annotations

import numpy as np
import pytest

from lettuce_harvester.control.config import ControllerConfig, load_controller_config
from lettuce_harvester.sim.config import SimConfig
from lettuce_harvester.sim.runner import simulate
from lettuce_harvester.sim.scenarios import SCENARIOS, scenario


def _run(name: str, preset: str = "mpc", **over: object):  # noqa: ANN202
    cfg = load_controller_config(preset=preset).replace(over) if over else \
        load_controller_config(preset=preset)
    return simulate(scenario(name), cfg, SimConfig())


def test_paper_row_default_mpc_meets_the_targets() -> None:
    """Every |d_lc| <= 5 mm with <= 40 command changes (the paper reports 117)."""
    m = _run("paper").metrics
    assert m["heads_reached"] == 10
    assert m["max_abs_d_lc"] <= 0.005
    assert m["command_changes"] <= 40
    assert m["complete"] and m["end_reason"] == "row_done"


def test_paper_laws_reproduce_the_paper_qualitatively() -> None:
    """Law 1 chatters (> 1000 changes); law 2 is off-centre (mean |d_lc| > 5 mm) but switches
    rarely; the paper's MPC (no penalty) lies between."""
    law1 = _run("paper", "onoff").metrics
    law2 = _run("paper", "onoff-deadband").metrics
    paper = _run("paper", "mpc-paper").metrics
    assert law1["command_changes"] > 1000
    assert law2["mean_abs_d_lc"] > 0.005
    assert law2["command_changes"] < paper["command_changes"] < law1["command_changes"]
    assert paper["max_abs_d_lc"] <= 0.005


def test_every_built_in_row_995_percent_within_10mm_and_every_head_reached() -> None:
    """All built-in rows with default parameters: jitter (2 cm), R 20 m and R 10 m curves,
    S-curves (10 cm / 6 m and 15 cm / 4 m), gaps, 5 mm detection noise with spurious blobs,
    slip 0.85-1.0, 80 ms latency, weeds off the row and weeds 2-8 cm beside every head, a
    10 cm lateral step, a start 10 cm off the row, and all at once: every head reached, the
    row completed, and >= 99.5 % of heads within 10 mm (the issue's target; measured 100 %,
    309 of 309)."""
    d = []
    for name in SCENARIOS:
        res = _run(name)
        m = res.metrics
        assert m["complete"] and m["end_reason"] == "row_done", (name, m["end_reason"])
        assert m["heads_reached"] == len(res.log.field.lettuce), name
        d += [np.inf if v is None else abs(v) for v in m["d_lc"]]
    d = np.array(d)
    assert len(d) >= 300
    assert (d <= 0.010).mean() >= 0.995, np.round(1000 * np.sort(d)[-5:], 1)


@pytest.mark.parametrize("name", ["s_bend", "curve_r10", "step", "offset_start"])
def test_rows_the_straight_line_gate_failed_on(name: str) -> None:
    """The rows the issue measured the old gate on: every head within 10 mm, no row_lost."""
    res = _run(name)
    assert res.metrics["max_abs_d_lc"] <= 0.010, res.metrics["d_lc"]
    assert "row_lost" not in res.log.status


def test_weeds_are_not_harvested() -> None:
    """On the weeds row the tip never passes within 5 cm of a weed at the weed's y."""
    res = _run("weeds")
    fld = res.log.field
    tips = np.array(res.log.tip)
    for wx, wy in fld.weeds:
        k = int(np.argmin(np.abs(tips[:, 1] - wy)))
        assert abs(tips[k, 0] - wx) > 0.05
    assert res.metrics["rejected_outliers"] > 0


def test_runs_are_deterministic() -> None:
    a = _run("hard").metrics
    b = _run("hard").metrics
    assert a["d_lc"] == b["d_lc"] and a["command_changes"] == b["command_changes"]


@pytest.mark.parametrize("name", ["paper", "latency"])
def test_can_path_gives_identical_results(name: str) -> None:
    """Bridge -> virtual bus -> ECU emulator reproduces the direct path when nothing fails."""
    pytest.importorskip("can")
    pytest.importorskip("cantools")
    from lettuce_harvester.sim.config import SimParams

    cfg = ControllerConfig()
    direct = simulate(scenario(name), cfg, SimConfig()).metrics
    via_can = simulate(scenario(name), cfg, SimConfig(sim=SimParams(actuators="virtual"))).metrics
    assert via_can["d_lc"] == pytest.approx(direct["d_lc"], abs=1e-9)
    assert via_can["command_changes"] == direct["command_changes"]


def test_rendered_camera_closed_loop_short_row() -> None:
    """render -> OpenCV detector -> tracker -> MPC on the first four heads of the paper row
    (a closed canopy): every head within 10 mm. The full rows are in
    benchmarks/bench_rendered_loop.py."""
    pytest.importorskip("cv2")
    from lettuce_harvester.sim.config import SimParams
    from lettuce_harvester.sim.field import Field

    full = scenario("paper")
    short = Field(lettuce=full.lettuce[:4], start=full.start, name="paper4")
    m = simulate(short, ControllerConfig(), SimConfig(sim=SimParams(camera="rendered"))).metrics
    assert m["heads_reached"] == 4
    assert m["max_abs_d_lc"] <= 0.010
