"""What the camera side hands the controller: one frame's head positions."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .geometry import Pose


@dataclass(frozen=True)
class Detections:
    """Head centres seen in one frame, vehicle frame (x right, y forward), metres.

    ``stamp_s`` is the image time. ``pose`` is the vehicle pose at that time when the caller
    knows it (a node looks it up in its odometry buffer); None means "the current pose".
    """

    stamp_s: float
    points: np.ndarray  # (n, 2)
    pose: Pose | None = None
