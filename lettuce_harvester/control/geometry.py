"""Vehicle and camera-window geometry, poses and frame transforms.

Frames follow the paper: the field (``odom``) frame has x lateral (positive right) and y along
the row; theta is the heading measured from the y axis, positive counter-clockwise (a left turn
increases it). The vehicle frame (``base_link`` in this package's core) has its origin at the
vehicle centre P, x to the right and y forward. All lengths in metres, angles in radians.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from ..params import ParamError, param


class Pose(NamedTuple):
    """Vehicle centre P = (x, y) in metres and heading theta in radians (eqs. 4-6)."""

    x: float
    y: float
    theta: float


@dataclass(frozen=True)
class VehicleGeometry:
    """The harvester's dimensions and crawler speed (paper Table 2)."""

    track_gauge_m: float = param(1.350, "D_t: centre of left track to centre of right track, m",
                                 0.2, 5.0)
    harvest_offset_m: float = param(0.930, "D_h: vehicle centre to the harvest unit tip, m",
                                    0.0, 5.0)
    harvest_width_m: float = param(0.050, "b_h: width of the harvest unit, m", 0.001, 1.0)
    v_on_mps: float = param(0.060, "v_on: crawler speed when a track is on, m/s", 0.001, 2.0)


@dataclass(frozen=True)
class CameraWindow:
    """The imaging range ahead of the harvest unit tip (paper Fig. 3: l_c x b_c).

    Interpretation: the window starts ``offset_m`` ahead of the tip and is centred on the
    vehicle's axis; it moves and turns with the vehicle.
    """

    length_m: float = param(0.420, "l_c: length of the camera's ground coverage, m", 0.01, 5.0)
    width_m: float = param(0.300, "b_c: width of the camera's ground coverage, m", 0.01, 5.0)
    offset_m: float = param(0.0, "distance from the harvest unit tip to the window's near edge, m",
                            -1.0, 5.0)

    def check(self) -> None:
        if self.offset_m + self.length_m <= 0.0:
            raise ParamError("window.offset_m + window.length_m must be > 0 (window ahead of tip)")

    def contains(self, points_vehicle: np.ndarray, geometry: VehicleGeometry) -> np.ndarray:
        """Boolean mask of vehicle-frame points (n, 2) that lie inside the window."""
        p = np.asarray(points_vehicle, dtype=float).reshape(-1, 2)
        near = geometry.harvest_offset_m + self.offset_m
        return ((np.abs(p[:, 0]) <= 0.5 * self.width_m)
                & (p[:, 1] >= near) & (p[:, 1] <= near + self.length_m))


def tip_position(pose: Pose, harvest_offset_m: float) -> tuple[float, float]:
    """Harvest unit tip P_h (eqs. 10-11): x_h = x - D_h sin(theta), y_h = y + D_h cos(theta)."""
    return (pose.x - harvest_offset_m * math.sin(pose.theta),
            pose.y + harvest_offset_m * math.cos(pose.theta))


def vehicle_to_field(points_vehicle: np.ndarray, pose: Pose) -> np.ndarray:
    """Vehicle-frame points (n, 2) -> field frame. Right axis (cos, sin), forward (-sin, cos)."""
    p = np.asarray(points_vehicle, dtype=float).reshape(-1, 2)
    c, s = math.cos(pose.theta), math.sin(pose.theta)
    # [x y] @ [[c, s], [-s, c]] rotates each row; then translate
    return p @ np.array([[c, s], [-s, c]]) + (pose.x, pose.y)


def field_to_vehicle(points_field: np.ndarray, pose: Pose) -> np.ndarray:
    """Field-frame points (n, 2) -> vehicle frame (inverse of ``vehicle_to_field``)."""
    p = np.asarray(points_field, dtype=float).reshape(-1, 2)
    c, s = math.cos(pose.theta), math.sin(pose.theta)
    return (p - (pose.x, pose.y)) @ np.array([[c, -s], [s, c]])
