"""The ideal camera: reports every head and weed inside the camera window, plus noise and
spurious detections as the field's conditions ask. Positions are vehicle-frame metres.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from ..control.detections import Detections
from ..control.geometry import CameraWindow, Pose, VehicleGeometry, field_to_vehicle
from .field import Field

Observation = Detections  # one camera frame: vehicle-frame metres at stamp_s


class Camera(Protocol):
    def observe(self, t_s: float, pose: Pose) -> Observation:
        """What the camera reports for the vehicle at ``pose`` at time ``t_s``."""


class IdealCamera:
    """Every head and weed whose centre lies in the window, with optional noise (seeded)."""

    def __init__(self, fld: Field, geometry: VehicleGeometry, window: CameraWindow,
                 seed: int = 0) -> None:
        self.geometry = geometry
        self.window = window
        self.noise_m = fld.conditions.detection_noise
        self.fp_rate = fld.conditions.false_positive_rate
        self._plants = np.vstack((fld.lettuce, fld.weeds)) if len(fld.weeds) else fld.lettuce
        self._rng = np.random.default_rng(seed)

    def observe(self, t_s: float, pose: Pose) -> Observation:
        rel = field_to_vehicle(self._plants, pose)
        pts = rel[self.window.contains(rel, self.geometry)]
        if self.noise_m > 0.0 and len(pts):
            pts = pts + self._rng.normal(0.0, self.noise_m, size=pts.shape)
        if self.fp_rate > 0.0 and self._rng.random() < self.fp_rate:
            near = self.geometry.harvest_offset_m + self.window.offset_m
            fp = (self._rng.uniform(-0.5, 0.5) * self.window.width_m,
                  near + self._rng.uniform(0.0, 1.0) * self.window.length_m)
            pts = np.vstack((pts, fp))
        return Observation(t_s, pts)
