"""The closed loop: camera -> controller -> actuators -> true vehicle, stepped at Delta t."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..control.commands import TrackCommand
from ..control.controller import ControlOutput, RowController
from ..control.geometry import Pose, VehicleGeometry, tip_position
from .actuators import Actuators, DirectActuators
from .field import Field
from .ideal_camera import Camera, IdealCamera
from .metrics import d_lc
from .plant import Plant, SlipProcess

ROW_ENDS = ("row_done", "end_of_row")
"""End reasons of a run that drove to the row's end: the tip passed the last head by the end
margin, or the controller saw nothing more ahead (``end_of_row``)."""


@dataclass
class RunLog:
    """Everything one run produced, per control step k (time t[k] is the step's start)."""

    field: Field
    t: list[float] = field(default_factory=list)
    pose: list[Pose] = field(default_factory=list)  # true pose at t[k]
    tip: list[tuple[float, float]] = field(default_factory=list)  # true tip at t[k]
    command: list[int] = field(default_factory=list)  # TrackCommand sent at t[k]
    status: list[str] = field(default_factory=list)
    outputs: list[ControlOutput] = field(default_factory=list)  # only with keep_outputs
    end_reason: str = ""  # row_done | time_limit | interrupted | a controller STOP status
    wall_time_s: float = 0.0
    complete: bool = False  # the row was harvested (see ``judge_run``)
    reason: str = ""  # why not complete ("" when complete)

    @property
    def steps(self) -> int:
        return len(self.t)


def run_closed_loop(fld: Field, controller: RowController,
                    plant_geometry: VehicleGeometry | None = None,
                    camera: Camera | None = None, actuators: Actuators | None = None,
                    seed: int = 0, max_time_s: float | None = None, end_margin_m: float = 0.2,
                    keep_outputs: bool = False,
                    progress: Callable[[float], None] | None = None) -> RunLog:
    """Drive the row until the tip is ``end_margin_m`` past the last head, the controller stops,
    or ``max_time_s`` (default: three times the time to travel the row at half speed).

    ``complete`` and ``reason`` are set by :func:`judge_run`. KeyboardInterrupt ends the run
    cleanly: the log is returned with ``complete = False``, reason ``interrupted``.
    """
    geo = plant_geometry or controller.vehicle
    dt = controller.mpc.control_period_s
    cond = fld.conditions
    camera = camera or IdealCamera(fld, geo, controller.window, seed=seed)
    actuators = actuators or DirectActuators(cond.actuator_latency)
    plant = Plant(fld.start, geo, SlipProcess(cond.slip[0], cond.slip[1], cond.slip_period,
                                              seed=seed + 1))
    y_end = float(fld.lettuce[:, 1].max()) + end_margin_m
    if max_time_s is None:
        max_time_s = 3.0 * (y_end - fld.start.y + geo.harvest_offset_m) / (0.5 * geo.v_on_mps)
    log = RunLog(fld)
    wall0 = time.perf_counter()
    k = 0
    try:
        while True:
            t = k * dt
            pose = plant.pose
            tip = tip_position(pose, geo.harvest_offset_m)
            if tip[1] >= y_end:
                log.end_reason = "row_done"
                break
            if t > max_time_s:
                log.end_reason = "time_limit"
                break
            out = controller.step(t, pose, camera.observe(t, pose))
            actuators.send(t, out.command)
            log.t.append(t)
            log.pose.append(pose)
            log.tip.append(tip)
            log.command.append(int(out.command))
            log.status.append(out.status)
            if keep_outputs:
                log.outputs.append(out)
            if out.command == TrackCommand.STOP:
                log.end_reason = out.status
                break
            plant.drive(t, actuators.segments(t, t + dt))
            k += 1
            if progress is not None and k % 100 == 0:
                progress(min(1.0, (tip[1] - fld.start.y) / max(y_end - fld.start.y, 1e-9)))
    except KeyboardInterrupt:
        log.end_reason = "interrupted"
    log.wall_time_s = time.perf_counter() - wall0
    log.complete, log.reason = judge_run(log)
    return log


def judge_run(log: RunLog) -> tuple[bool, str]:
    """(complete, reason): a run is complete only when the row was harvested -- it drove to
    the row's end (``ROW_ENDS``) and the tip passed every head (each head has a d_lc). Else
    the reason: ``interrupted``, ``no_steps`` (e.g. a start past every head), ``time_limit``,
    ``stopped:<status>`` (the controller stopped early, e.g. ``stopped:invalid_pose``) or
    ``heads_unreached`` (the row ended, or the controller saw no more heads, with heads left)."""
    if log.end_reason == "interrupted":
        return False, "interrupted"
    if log.steps == 0:
        return False, "no_steps"
    reached = np.isfinite(d_lc(tips_array(log), log.field.lettuce))
    if bool(reached.all()) and log.end_reason in ROW_ENDS:
        return True, ""
    if log.end_reason == "time_limit":
        return False, "time_limit"
    if log.end_reason not in ROW_ENDS:
        return False, f"stopped:{log.end_reason}"
    return False, "heads_unreached"


def tips_array(log: RunLog) -> np.ndarray:
    """(K, 2) true tip positions."""
    return np.asarray(log.tip, dtype=float).reshape(-1, 2)
