"""The node graph's cores in one loop, without ROS: sim_vehicle -> (camera_node) ->
mpc_controller, one iteration per simulation step, direct actuators (no CAN).

What the harvest-log benchmark and tests use to compare mpc_controller's per-head d_lc
estimates (``control.harvest_log``) with the simulator's true d_lc (``sim.metrics.d_lc`` on
the true tips and heads). The messages' conversions are left out (their round trips are exact
and tested in test_node_conversions.py), so this runs without rosbags.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..control.harvest_log import HarvestRecord
from ..sim.field import Field
from . import mpc_core, sim_core
from .node_params import ParamTable


@dataclass
class LoopResult:
    sim: sim_core.SimCore
    mpc: mpc_core.MpcCore
    true_d_lc: np.ndarray  # per field head, NaN where not reached
    records: list[HarvestRecord]


def run_cores(fld: Field, camera: str = "ideal", max_steps: int = 20000,
              mpc_overrides: dict[str, Any] | None = None, seed: int = 0) -> LoopResult:
    """Drive ``fld`` to the end of the row through the cores; ``camera``: ideal | rendered."""
    sim_table = ParamTable(sim_core.sim_groups(), sim_core.sim_config_from_flat,
                           {"sim.actuators": "direct", "sim.camera": camera, "sim.seed": seed})
    over = {"mpc.actuator_delay_s": float(fld.conditions.actuator_latency),
            **(mpc_overrides or {})}
    mpc_table = ParamTable(mpc_core.mpc_groups(), mpc_core.mpc_config_from_flat, over)
    sim = sim_core.SimCore(fld, sim_table.config)
    mpc = mpc_core.MpcCore(mpc_table.config)
    cam = None
    if camera == "rendered":
        from .camera_core import CameraCore, camera_config_from_flat, camera_groups

        cam = CameraCore(ParamTable(camera_groups(), camera_config_from_flat).config)
    try:
        while not sim.done and sim.steps < max_steps:
            obs = sim.observe()
            now = obs.t_ns * 1e-9
            mpc.on_odom(now, obs.pose, now, now)
            if obs.image is not None:
                assert cam is not None
                frame = cam.process(obs.image, "bgr8", now)
                if frame.error is None:
                    mpc.on_detections(now, frame.points, now, now)
            else:
                mpc.on_detections(now, obs.detections, now, now)
            sim.on_command(mpc.step(now, now).command)
            sim.advance()
        # the last step's odometry: let the log see the final tip position
        obs = sim.observe(False)
        now = obs.t_ns * 1e-9
        mpc.on_odom(now, obs.pose, now, now)
        mpc.step(now, now)
    finally:
        sim.close()
        mpc.close()
    true = np.array([np.nan if v is None else v for v in sim.metrics()["d_lc"]], dtype=float)
    return LoopResult(sim, mpc, true, list(mpc.harvest.records))


@dataclass(frozen=True)
class LogComparison:
    heads: int  # heads in the field
    reached: int  # heads the true tip reached
    logged: int  # records
    matched: int  # records within match_m of a true head, one per head
    unmatched_records: int  # records of no true head (a weed or a false positive accepted)
    missed_heads: int  # reached heads with no record
    errors_m: np.ndarray  # estimated minus true d_lc, per matched head

    @property
    def max_abs_error_m(self) -> float:
        return float(np.abs(self.errors_m).max()) if len(self.errors_m) else float("nan")

    @property
    def mean_abs_error_m(self) -> float:
        return float(np.abs(self.errors_m).mean()) if len(self.errors_m) else float("nan")


def compare_log(result: LoopResult, match_m: float = 0.05) -> LogComparison:
    """Match each record to the nearest true head (within ``match_m``) and compare d_lc."""
    heads = np.asarray(result.sim.field.lettuce, dtype=float).reshape(-1, 2)
    used: set[int] = set()
    errors = []
    unmatched = 0
    for rec in result.records:
        dist = np.hypot(heads[:, 0] - rec.x_m, heads[:, 1] - rec.y_m)
        j = int(np.argmin(dist)) if len(dist) else -1
        if j < 0 or dist[j] > match_m or j in used or not np.isfinite(result.true_d_lc[j]):
            unmatched += 1
            continue
        used.add(j)
        errors.append(rec.d_lc_m - result.true_d_lc[j])
    reached = int(np.isfinite(result.true_d_lc).sum())
    return LogComparison(len(heads), reached, len(result.records), len(used), unmatched,
                         reached - len(used), np.asarray(errors, dtype=float))
