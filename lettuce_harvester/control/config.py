"""The controller's parameter groups, loaded from ``config/mpc.yaml`` (node ``mpc_controller``).

One schema serves ``ros2 run lettuce_harvester mpc_controller --ros-args --params-file
config/mpc.yaml`` and ``lettuce-harvester simulate --params config/mpc.yaml``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from ..params import (
    build,
    check_known,
    config_dir,
    load_params_file,
    parse_overrides,
    to_flat,
    with_overrides,
)
from ..perception.tracking import TrackingParams
from .controller import RowController
from .geometry import CameraWindow, VehicleGeometry
from .mpc import MpcParams
from .row_gate import RowGateParams

NODE_NAME = "mpc_controller"
GROUPS: dict[str, type] = {
    "vehicle": VehicleGeometry,
    "window": CameraWindow,
    "mpc": MpcParams,
    "tracking": TrackingParams,
    "row_gate": RowGateParams,
}

# The CLI's --controller presets, applied on top of the params file. ``mpc`` is the default
# (exact solver, switching penalty, crossing cost); ``mpc-reference`` the same with the paper's
# cost, eq. (30) (the default before issue 10's crossing cost); ``mpc-paper`` the paper's
# method: its cost, no penalty, relaxation + neighbourhood search.
PRESETS: dict[str, dict[str, Any]] = {
    "mpc": {},
    "mpc-reference": {"mpc.cost": "reference"},
    "mpc-paper": {"mpc.solver": "neighbourhood", "mpc.switch_penalty": 0.0,
                  "mpc.cost": "reference"},
    "onoff": {"mpc.policy": "onoff"},
    "onoff-deadband": {"mpc.policy": "onoff-deadband"},
}


@dataclass(frozen=True)
class ControllerConfig:
    vehicle: VehicleGeometry = field(default_factory=VehicleGeometry)
    window: CameraWindow = field(default_factory=CameraWindow)
    mpc: MpcParams = field(default_factory=MpcParams)
    tracking: TrackingParams = field(default_factory=TrackingParams)
    row_gate: RowGateParams = field(default_factory=RowGateParams)

    def flat(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for prefix in GROUPS:
            out.update(to_flat(getattr(self, prefix), prefix))
        return out

    def replace(self, flat: Mapping[str, Any], source: str = "") -> ControllerConfig:
        """A copy with some dotted parameters changed (validated)."""
        merged = self.flat()
        merged.update(flat)
        return config_from_flat(merged, source)

    def to_params_yaml(self) -> str:
        """This configuration as a ROS 2 params file for ``mpc_controller``."""
        tree = {prefix: dataclasses.asdict(getattr(self, prefix)) for prefix in GROUPS}
        return yaml.safe_dump({NODE_NAME: {"ros__parameters": tree}}, sort_keys=False)


def config_from_flat(flat: Mapping[str, Any], source: str = "") -> ControllerConfig:
    """Validate flat dotted parameters into a ControllerConfig (unknown keys are refused)."""
    check_known(flat, GROUPS, source or "parameters")
    return ControllerConfig(**{p: build(cls, flat, p, source) for p, cls in GROUPS.items()})


def default_params_file() -> Path:
    return config_dir() / "mpc.yaml"


def load_controller_config(path: str | Path | None = None, preset: str = "mpc",
                           overrides: Iterable[str] = ()) -> ControllerConfig:
    """Params file (default: the package's config/mpc.yaml), then a --controller preset, then
    ``key=value`` overrides; everything validated with its range."""
    path = Path(path) if path is not None else default_params_file()
    flat = load_params_file(path, NODE_NAME)
    if preset not in PRESETS:
        raise ValueError(f"unknown controller {preset!r}; expected one of {', '.join(PRESETS)}")
    flat.update(PRESETS[preset])
    over = parse_overrides(overrides, groups=GROUPS)  # a bad override names --set
    flat.update(over)
    return config_from_flat(flat, with_overrides(str(path), over))


def make_controller(cfg: ControllerConfig, keep_solve_times: bool = True) -> RowController:
    return RowController(cfg.mpc, cfg.vehicle, cfg.window, cfg.tracking, cfg.row_gate,
                         keep_solve_times=keep_solve_times)
