"""Offline tuning (tools/tune.py, ``tune`` CLI): grid parsing, the selection rules, and a tiny
sweep that gives identical results in-process and with two worker processes."""

from __future__ import annotations

import pytest

pytest.importorskip("rosbags", reason="rosbags not installed: pip install -r requirements.txt")

import argparse
import json
from pathlib import Path

import numpy as np

from lettuce_harvester.control.config import load_controller_config
from lettuce_harvester.params import ParamError
from lettuce_harvester.sim.config import SimConfig
from lettuce_harvester.sim.field import Field, save_field
from lettuce_harvester.sim.scenarios import paper
from lettuce_harvester.tools.tune import (
    PointResult,
    SweepResult,
    TuneRow,
    aggregate,
    grid_points,
    parse_grid,
    sweep,
)

BASE_SET = ["mpc.switch_penalty=0.2"]
GRID = ["mpc.switch_penalty=0.0,0.4"]


def _rows(tmp: Path) -> list[Path]:
    """Two short rows (3 heads each) as field files: the paper's start, and shifted heads."""
    f = paper()
    heads = f.lettuce[:3]
    files = []
    for i, shift in enumerate((0.0, 0.02)):
        fld = Field(lettuce=heads + np.array([shift * (-1) ** np.arange(3), np.zeros(3)]).T,
                    start=f.start, name=f"row{i}")
        path = tmp / f"row{i}.yaml"
        save_field(fld, path)
        files.append(path)
    return files


def test_parse_grid_and_order() -> None:
    """Values split on top-level commas (lists stay whole), are validated against the schema,
    and the product runs in a fixed order (last key fastest)."""
    base = load_controller_config()
    grid = parse_grid(["mpc.q=[15, 10],[30, 10]", "mpc.horizon_steps=9,13"], base)
    assert grid == {"mpc.q": [[15, 10], [30, 10]], "mpc.horizon_steps": [9, 13]}
    assert grid_points(grid) == [{"mpc.q": [15, 10], "mpc.horizon_steps": 9},
                                 {"mpc.q": [15, 10], "mpc.horizon_steps": 13},
                                 {"mpc.q": [30, 10], "mpc.horizon_steps": 9},
                                 {"mpc.q": [30, 10], "mpc.horizon_steps": 13}]
    with pytest.raises(ParamError, match="out of range"):
        parse_grid(["mpc.horizon_steps=9,99"], base)
    with pytest.raises(ParamError, match="unknown parameter"):
        parse_grid(["mpc.nope=1"], base)
    with pytest.raises(ParamError, match="not key=v1,v2"):
        parse_grid(["mpc.horizon_steps"], base)


def _point(i: int, changes: int, dmax: float | None, complete: bool = True) -> PointResult:
    row = {"d_lc": [dmax, 0.0] if dmax is not None else [None, None], "heads": 2,
           "heads_reached": 2 if dmax is not None else 0, "command_changes": changes,
           "track_toggles": changes, "steps": 10, "end_reason": "row_done",
           "complete": complete, "deadline_misses": 0, "budget_exceeded": 0,
           "solve_time_ms": {"p99": 1.0}}
    return PointResult(i, {"k": i}, [row], aggregate([row]))


def test_pareto_and_best_rule() -> None:
    """Pareto: no other complete point has both fewer-or-equal changes and smaller-or-equal
    max |d_lc|. Best: fewest changes among complete points within the tolerance; else none."""
    pts = [_point(0, 10, 0.004), _point(1, 5, 0.008), _point(2, 5, 0.009),
           _point(3, 2, 0.030), _point(4, 1, 0.001, complete=False), _point(5, 3, None)]
    res = SweepResult({"k": list(range(6))}, [], load_controller_config(), pts, 0.010)
    assert res.pareto() == [0, 1, 3]
    assert res.best().index == 1
    res.max_dlc_m = 0.002
    assert res.best() is None  # nothing within 2 mm: no best (issue 12: no fallback)
    assert res.to_dict()["reason"] == "no_feasible_point"


def test_sweep_deterministic_in_process_and_with_two_workers(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The same tiny sweep (2 points x 2 rows) in-process and through the CLI with 2 worker
    processes gives identical per-row d_lc, command changes and steps, the same table order,
    Pareto front and best point (the sweep lifts the solver's wall-clock budget by default, so
    CPU load cannot change a result); best_params.yaml loads back as the best point's params
    with the configured budget."""
    from lettuce_harvester.tools import bag_cmd

    files = _rows(tmp_path)
    base = load_controller_config(None, "mpc", BASE_SET)
    from lettuce_harvester.sim.field import load_field

    rows = [TuneRow(p.stem, load_field(p), SimConfig(), str(p)) for p in files]
    res1 = sweep(rows, base, parse_grid(GRID, base), workers=1)
    assert [p.overrides for p in res1.points] == [{"mpc.switch_penalty": 0.0},
                                                  {"mpc.switch_penalty": 0.4}]
    assert all(p.agg["complete"] and p.agg["heads_reached"] == 6 for p in res1.points)

    ap = argparse.ArgumentParser()
    bag_cmd.register(ap.add_subparsers(dest="command", required=True))
    out = tmp_path / "out"
    args = ap.parse_args(["tune", "--field", str(files[0]), "--field", str(files[1]),
                          "--grid", GRID[0], "--set", BASE_SET[0], "--workers", "2",
                          "--out", str(out), "--json"])
    assert args.func(args) == 0
    doc = json.loads(capsys.readouterr().out)
    for p1, p2 in zip(res1.points, doc["points"], strict=True):
        assert p2["overrides"] == p1.overrides
        for r1, r2 in zip(p1.rows, p2["per_row"], strict=True):
            assert r2["d_lc"] == r1["d_lc"]
            assert (r2["command_changes"], r2["steps"]) == (r1["command_changes"], r1["steps"])
    assert doc["pareto"] == res1.pareto() and doc["best"] == res1.best().index
    best = load_controller_config(out / "best_params.yaml")
    assert best == base.replace(res1.best().overrides)
    assert best.mpc.time_budget_s == base.mpc.time_budget_s == 0.02
    assert (out / "pareto.png").stat().st_size > 0
    assert (out / "results.csv").read_text().count("\n") == 3


def test_dask_local_cluster(tmp_path: Path) -> None:
    """``--scheduler``: the same sweep on a Dask LocalCluster (loopback) equals in-process."""
    distributed = pytest.importorskip(
        "dask.distributed", reason="dask.distributed not installed (optional extra 'dask')")
    files = _rows(tmp_path)[:1]
    base = load_controller_config(None, "mpc", BASE_SET)
    from lettuce_harvester.sim.field import load_field

    rows = [TuneRow(p.stem, load_field(p), SimConfig(), str(p)) for p in files]
    grid = parse_grid(GRID, base)
    ref = sweep(rows, base, grid, workers=1)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, host="127.0.0.1",
                                  processes=True, dashboard_address=None) as cluster:
        res = sweep(rows, base, grid, scheduler=cluster.scheduler_address)
    assert res.deterministic_view() == ref.deterministic_view()


def test_no_rows_is_an_error() -> None:
    """tune without any row source refuses to run."""
    from lettuce_harvester.tools.tune import rows_from_sources

    with pytest.raises(ValueError, match="at least one row"):
        rows_from_sources(load_controller_config())


def test_scheduler_without_dask_is_a_clear_error() -> None:
    """Without dask installed, --scheduler names the missing optional extra (with dask, the
    LocalCluster test above covers it)."""
    import importlib.util

    if importlib.util.find_spec("dask") is not None:
        pytest.skip("dask is installed: covered by test_dask_local_cluster")
    base = load_controller_config()
    rows = [TuneRow("p", paper(), SimConfig(), "scenario paper")]
    with pytest.raises(ValueError, match=r"dask\.distributed"):
        sweep(rows, base, parse_grid(GRID, base), scheduler="tcp://127.0.0.1:1")
