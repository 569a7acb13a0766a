"""The true vehicle: exact on-off kinematics with per-track slip that changes over time."""

from __future__ import annotations

import numpy as np

from ..control.commands import TrackCommand
from ..control.geometry import Pose, VehicleGeometry
from ..control.kinematics import advance


class SlipProcess:
    """Per-track speed factors drawn uniformly from [lo, hi], redrawn every ``period_s``."""

    def __init__(self, lo: float, hi: float, period_s: float, seed: int = 0) -> None:
        self.lo, self.hi, self.period_s = lo, hi, period_s
        self._rng = np.random.default_rng(seed)
        self._until = -1.0
        self._factors = (1.0, 1.0)

    def at(self, t_s: float) -> tuple[float, float]:
        if self.lo == self.hi == 1.0:
            return (1.0, 1.0)
        while t_s >= self._until:
            a, b = self._rng.uniform(self.lo, self.hi, 2)
            self._factors = (float(a), float(b))
            self._until = (self._until if self._until >= 0 else t_s) + self.period_s
        return self._factors


class Plant:
    """Integrates the true pose exactly across every command segment."""

    def __init__(self, start: Pose, geometry: VehicleGeometry, slip: SlipProcess) -> None:
        self.pose = start
        self.geometry = geometry
        self.slip = slip

    def drive(self, t_s: float, segments: list[tuple[float, TrackCommand]]) -> Pose:
        g, t = self.geometry, t_s
        for duration, cmd in segments:
            if duration > 0.0:
                self.pose = advance(self.pose, cmd, duration, g.track_gauge_m, g.v_on_mps,
                                    self.slip.at(t))
                t += duration
        return self.pose
