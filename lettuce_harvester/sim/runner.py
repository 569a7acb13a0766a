"""One simulation run from configuration to metrics: what the CLI, tools and tests call."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from ..control.config import ControllerConfig, make_controller
from ..control.controller import RowController
from .actuators import Actuators, DirectActuators
from .closed_loop import RunLog, run_closed_loop, tips_array
from .config import SimConfig
from .field import Field
from .ideal_camera import Camera, IdealCamera
from .metrics import run_metrics


@dataclass
class SimResult:
    log: RunLog
    metrics: dict[str, Any]
    controller: RowController
    config: ControllerConfig


def effective_controller_config(fld: Field, cfg: ControllerConfig,
                                sim: SimConfig) -> ControllerConfig:
    """Apply ``sim.latency_compensation``: with 'field' the controller predicts over the
    field's actuator latency, as a machine whose latency was measured would."""
    if sim.sim.latency_compensation == "field":
        mpc = dataclasses.replace(cfg.mpc, actuator_delay_s=fld.conditions.actuator_latency)
        return dataclasses.replace(cfg, mpc=mpc)
    return cfg


def make_camera(fld: Field, cfg: ControllerConfig, sim: SimConfig) -> Camera:
    if sim.sim.camera == "rendered":
        from .camera_render import RenderedCamera  # OpenCV only when asked for

        return RenderedCamera(fld, seed=sim.sim.seed, geometry=sim.vehicle, window=cfg.window)
    # The camera rides on the true vehicle: cut the window with the plant's geometry.
    return IdealCamera(fld, sim.vehicle, cfg.window, seed=sim.sim.seed)


def make_actuators(fld: Field, sim: SimConfig) -> Actuators:
    if sim.sim.actuators == "virtual":
        from .can_actuators import CanActuators  # python-can only when asked for

        if fld.conditions.actuator_latency > 0.0:
            from ..can.config import BridgeParams, EcuParams

            latency = fld.conditions.actuator_latency  # the status lags the command this long
            tolerance = BridgeParams().mismatch_tolerance_s + latency
            return CanActuators(BridgeParams(mismatch_tolerance_s=tolerance),
                                EcuParams(switching_delay_s=latency))
        return CanActuators()
    return DirectActuators(fld.conditions.actuator_latency)


def simulate(fld: Field, cfg: ControllerConfig, sim: SimConfig | None = None,
             keep_outputs: bool = False,
             progress: Callable[[float], None] | None = None) -> SimResult:
    """Run ``fld`` closed loop with controller ``cfg`` and simulator settings ``sim``."""
    sim = sim or SimConfig()
    cfg = effective_controller_config(fld, cfg, sim)
    controller = make_controller(cfg)
    actuators = make_actuators(fld, sim)
    try:
        log = run_closed_loop(
            fld, controller, plant_geometry=sim.vehicle, camera=make_camera(fld, cfg, sim),
            actuators=actuators, seed=sim.sim.seed, end_margin_m=sim.sim.end_margin_m,
            max_time_s=sim.sim.max_time_s or None, keep_outputs=keep_outputs,
            progress=progress)
    finally:
        close = getattr(actuators, "close", None)
        if close is not None:
            close()
    dt = cfg.mpc.control_period_s
    metrics = run_metrics(tips_array(log), fld.lettuce, log.command, controller.stats.solve_ms,
                          log.steps, log.steps * dt, log.wall_time_s)
    metrics.update({"field": fld.name, "controller": cfg.mpc.policy if cfg.mpc.policy != "mpc"
                    else f"mpc/{cfg.mpc.solver}", "end_reason": log.end_reason,
                    "complete": log.complete, "reason": log.reason,
                    "deadline_misses": controller.stats.deadline_misses,
                    "rejected_outliers": controller.gate.rejected,
                    "nonfinite_detections": controller.stats.nonfinite_detections})
    return SimResult(log, metrics, controller, cfg)
