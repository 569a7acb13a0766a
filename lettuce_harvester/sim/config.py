"""Simulator parameters (``config/sim_vehicle.yaml``, node ``sim_vehicle``) and field lookup."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

from ..control.geometry import VehicleGeometry
from ..params import build, check_known, config_dir, load_params_file, param, parse_overrides
from .field import Field, load_field
from .scenarios import SCENARIOS, scenario

NODE_NAME = "sim_vehicle"


@dataclass(frozen=True)
class SimParams:
    """How the simulated world is run."""

    scenario: str = param("paper", "built-in row (used when field_file is empty)",
                          choices=tuple(SCENARIOS))
    field_file: str = param("", "field YAML file; overrides scenario when set")
    seed: int = param(0, "seed of every random process (noise, slip, rendering)", 0, 2**31 - 1)
    camera: str = param("ideal", "ideal: every plant in the window; rendered: synthetic images "
                        "through the OpenCV detector", choices=("ideal", "rendered"))
    actuators: str = param("direct", "direct: commands reach the tracks after the field's "
                           "latency; virtual: through the CAN bridge, a virtual bus and the "
                           "actuator-ECU emulator", choices=("direct", "virtual"))
    latency_compensation: str = param("field", "field: tell the controller the field's actuator "
                                      "latency (a measured machine); params: keep "
                                      "mpc.actuator_delay_s as configured",
                                      choices=("field", "params"))
    end_margin_m: float = param(0.2, "the run ends when the tip is this far past the last "
                                "head (at least one step of travel, so it is measured), m",
                                0.05, 10.0)
    max_time_s: float = param(0.0, "simulated time limit, s (0: three times the row at half "
                              "speed)", 0.0, 1e6)


@dataclass(frozen=True)
class SimConfig:
    sim: SimParams = field(default_factory=SimParams)
    vehicle: VehicleGeometry = field(default_factory=VehicleGeometry)  # the true plant


GROUPS: dict[str, type] = {"sim": SimParams, "vehicle": VehicleGeometry}


def load_sim_config(path: str | Path | None = None, overrides: Iterable[str] = ()) -> SimConfig:
    """The params file (default: the package's config/sim_vehicle.yaml), then ``key=value``
    overrides; ParamError names the file, or ``--set`` for a bad override."""
    path = Path(path) if path is not None else config_dir() / "sim_vehicle.yaml"
    flat = load_params_file(path, NODE_NAME)
    flat.update(parse_overrides(overrides, groups=GROUPS))  # a bad override names --set
    check_known(flat, GROUPS, str(path))
    return SimConfig(**{p: build(cls, flat, p, str(path)) for p, cls in GROUPS.items()})


def resolve_field(params: SimParams) -> Field:
    """The field file if set, else the built-in scenario."""
    return load_field(params.field_file) if params.field_file else scenario(params.scenario)
