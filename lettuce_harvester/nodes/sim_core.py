"""sim_vehicle's core: the true vehicle (``Plant`` with the field's slip), the actuator ECU
emulator on a CAN bus (or direct actuators), and an ideal or rendered camera; no rclpy.

Times are integer nanoseconds of simulated time (``t_ns``) or seconds (``t_s``).
"""

from __future__ import annotations

import dataclasses
import os
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..control.commands import TrackCommand
from ..control.geometry import Pose, VehicleGeometry, tip_position
from ..control.kinematics import body_rates, track_speeds
from ..params import ParamError, build
from ..sim.actuators import DirectActuators, drain_segments
from ..sim.config import GROUPS as SIM_GROUPS
from ..sim.config import SimParams
from ..sim.field import Field
from ..sim.metrics import run_metrics
from ..sim.plant import Plant, SlipProcess
from . import diagnostics as diag
from .node_params import (
    SimNodeParams,
)


@dataclass(frozen=True)
class SimNodeConfig:
    """Everything sim_vehicle is configured with."""

    sim: SimParams
    vehicle: VehicleGeometry
    ecu: Any  # can.config.EcuParams
    node: SimNodeParams


def sim_groups() -> dict[str, type]:
    """sim_vehicle's parameter groups: config/sim_vehicle.yaml's, ``ecu`` and ``node``."""
    from ..can.config import EcuParams

    return {**SIM_GROUPS, "ecu": EcuParams, "node": SimNodeParams}


def sim_config_from_flat(flat: dict[str, Any]) -> SimNodeConfig:
    """Validate sim_vehicle's flat parameters (ParamError names key and range)."""
    from ..can.config import EcuParams

    sim = build(SimParams, flat, "sim")
    if sim.field_file and not os.path.isfile(sim.field_file):
        raise ParamError(f"sim.field_file = {sim.field_file!r} is not a file")
    return SimNodeConfig(sim, build(VehicleGeometry, flat, "vehicle"),
                         build(EcuParams, flat, "ecu"), build(SimNodeParams, flat, "node"))


class EcuActuators:
    """The emulated actuator ECU as the plant's actuators: frames from a real bridge (another
    node) arrive on the bus; ``segments`` steps the ECU through its own events on simulated
    time and reports when its relays switched."""

    def __init__(self, ecu: Any) -> None:
        self.ecu = ecu
        self._read = 0
        self._current = TrackCommand.STOP
        self._pending: deque[tuple[float, TrackCommand]] = deque()

    def segments(self, t0_s: float, t1_s: float) -> list[tuple[float, TrackCommand]]:
        ecu = self.ecu
        t_start = t0_s
        ecu.tick(t0_s)  # frames received since the last step count from t0
        while True:
            nxt = ecu.next_deadline_s()
            if nxt is None or nxt <= t0_s or nxt > t1_s:
                break
            ecu.tick(nxt)
            t0_s = nxt
        new = ecu.transitions[self._read:]
        self._read = len(ecu.transitions)
        self._pending.extend(new)
        out, self._current = drain_segments(self._pending, self._current, t_start, t1_s)
        return out

    @property
    def current(self) -> TrackCommand:
        return self._current

    def close(self) -> None:
        self.ecu.bus.close()


@dataclass
class SimObservation:
    """What the simulated sensors report at ``t_ns``."""

    t_ns: int
    pose: Pose  # true pose, core field frame
    speed_mps: float
    yaw_rate_radps: float
    detections: np.ndarray | None = None  # ideal camera: (n, 2) core vehicle frame
    image: np.ndarray | None = None  # rendered camera: BGR uint8


class SimCore:
    """The simulated harvester on a field: step it, read its sensors."""

    def __init__(self, fld: Field, config: SimNodeConfig, bus_factory: Any = None) -> None:
        self.field = fld
        self.config = config
        cfg, cond = config.sim, fld.conditions
        geo = config.vehicle
        self.plant = Plant(fld.start, geo, SlipProcess(cond.slip[0], cond.slip[1],
                                                       cond.slip_period, seed=cfg.seed + 1))
        self.step_ns = round(config.node.step_s * 1e9)
        self.t_ns = 0
        self.steps = 0
        self.tips: list[tuple[float, float]] = []
        self.commands: list[int] = []
        self.y_end = float(fld.lettuce[:, 1].max()) + cfg.end_margin_m
        self.done = False
        self.commands_received = 0
        self.caught_up_steps = 0
        if cfg.actuators == "virtual":
            from ..can.config import BusParams, EcuConfig
            from ..can.ecu_emulator import EcuEmulator

            ecu_params = config.ecu
            if cond.actuator_latency > 0.0:
                ecu_params = dataclasses.replace(ecu_params,
                                                 switching_delay_s=cond.actuator_latency)
            bus = BusParams(interface=config.node.can_interface, channel=config.node.can_channel)
            ecu = EcuEmulator(EcuConfig(bus=bus, ecu=ecu_params), bus_factory=bus_factory)
            self.actuators: Any = EcuActuators(ecu)
        else:
            self.actuators = DirectActuators(cond.actuator_latency)
        self._camera: Any = None
        self._frame = 0
        if cfg.camera == "rendered":
            from ..perception.camera_model import CameraModel
            from ..sim.camera_render import MILD, SceneRenderer, draw_conditions

            self._renderer = SceneRenderer(fld, CameraModel(), seed=cfg.seed)
            self._draw = draw_conditions
            self._ranges = MILD
            self._render_rng = np.random.default_rng([int(cfg.seed), 7])
        else:
            from ..control.geometry import CameraWindow
            from ..sim.ideal_camera import IdealCamera

            self._camera = IdealCamera(fld, geo, CameraWindow(), seed=cfg.seed)

    @property
    def t_s(self) -> float:
        return 1e-9 * self.t_ns

    @property
    def tip(self) -> tuple[float, float]:
        return tip_position(self.plant.pose, self.config.vehicle.harvest_offset_m)

    def on_command(self, command: TrackCommand) -> None:
        """A track_command (direct actuators: obeyed after the field's latency)."""
        self.commands_received += 1
        if isinstance(self.actuators, DirectActuators):
            self.actuators.send(self.t_s, command)

    def observe(self, with_camera: bool = True) -> SimObservation:
        """The sensors at the current time (call once per step, before ``advance``)."""
        pose = self.plant.pose
        tip = self.tip
        self.tips.append(tip)
        cur = getattr(self.actuators, "current", TrackCommand.STOP)
        self.commands.append(int(cur))
        geo = self.config.vehicle
        v, omega = body_rates(*track_speeds(cur, geo.v_on_mps), geo.track_gauge_m)
        if not self.done and tip[1] >= self.y_end:
            self.done = True
        obs = SimObservation(self.t_ns, pose, v, omega)
        if with_camera:
            if self._camera is not None:
                obs.detections = self._camera.observe(self.t_s, pose).points
            else:
                cond = self._draw(self._render_rng, self._ranges)
                obs.image = self._renderer.render(pose, cond, self._frame).image
                self._frame += 1
        return obs

    def advance(self) -> None:
        """Drive the plant over one step with what the actuators obeyed."""
        t0 = self.t_s
        t1_ns = self.t_ns + self.step_ns
        segs = self.actuators.segments(t0, 1e-9 * t1_ns)
        self.plant.drive(t0, segs)
        self.t_ns = t1_ns
        self.steps += 1

    def advance_to(self, steps: int, max_steps: int) -> int:
        """Advance until ``self.steps == steps``, at most ``max_steps`` steps; the number taken.

        For a real-time caller that fell behind: the states passed over are observed without
        the camera (tips and commands recorded, nothing rendered); the caller observes (and
        publishes) the state reached. Steps beyond the first count in ``caught_up_steps``.
        """
        n = 0
        while self.steps < steps and n < max(1, max_steps):
            if n:
                self.observe(False)
            self.advance()
            n += 1
        self.caught_up_steps += max(0, n - 1)
        return n

    def metrics(self) -> dict[str, Any]:
        """d_lc per head and the other run metrics (``sim.metrics.run_metrics``)."""
        tips = np.asarray(self.tips, dtype=float).reshape(-1, 2)
        return run_metrics(tips, self.field.lettuce, self.commands, [], self.steps,
                           self.steps * self.config.node.step_s, 0.0)

    def diagnostics(self, node_name: str) -> diag.DiagStatus:
        pose = self.plant.pose
        values: dict[str, Any] = {"sim_time_s": self.t_s, "steps": self.steps,
                                  "x_m": pose.x, "y_m": pose.y, "theta_rad": pose.theta,
                                  "tip_y_m": self.tip[1], "row_end_y_m": self.y_end,
                                  "commands_received": self.commands_received,
                                  "caught_up_steps": self.caught_up_steps,
                                  "actuators": self.config.sim.actuators,
                                  "camera": self.config.sim.camera}
        if isinstance(self.actuators, EcuActuators):
            ecu = self.actuators.ecu
            values.update({"ecu_state": ecu.state.name, "ecu_accepted": ecu.accepted,
                           "ecu_rejected": ecu.rejected_total,
                           "ecu_watchdog_trips": ecu.watchdog_trips,
                           "ecu_tracks": ecu.tracks.name, "bus_up": ecu.bus.up})
        if self.done:
            m = self.metrics()
            values.update({"heads_reached": m["heads_reached"],
                           "max_abs_d_lc_m": m["max_abs_d_lc"]})
        return diag.sim_status(node_name, values, self.done)

    def close(self) -> None:
        close = getattr(self.actuators, "close", None)
        if close is not None:
            close()


def load_field_for(config: SimNodeConfig) -> Field:
    """The field file if ``sim.field_file`` is set, else the built-in scenario."""
    from ..sim.config import resolve_field

    return resolve_field(config.sim)

