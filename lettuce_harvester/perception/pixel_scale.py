"""Head sizes in pixels for images without a matching calibration (calibration-free mode).

The detector's size checks are written in metres on the ground (``head_diameter_min_m`` ...)
and turned into pixels with the camera's ground sampling. A photo that does not match the
calibration (another aspect ratio: a crop, a phone) has no ground sampling; a **scale hint**
stands in for it: ``head_diameter_px`` is the expected head (plant) diameter in the image, in
input pixels, and is taken to be ``NOMINAL_HEAD_DIAMETER_M``, the middle of the default
expected range (15-30 cm). So with the default thresholds the size checks accept heads from
2/3 to 4/3 of the hint (0.15 / 0.225 and 0.30 / 0.225), whatever the image size.

Without a hint, :func:`fallback_head_diameter_px` assumes the photo shows the same ground
width as the calibrated camera (the default: 1.016 m across), i.e. the calibration's ground
sampling scaled to the image width.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

NOMINAL_HEAD_DIAMETER_M = 0.225
"""The head diameter a scale hint stands for, m (the middle of the default 0.15-0.30 m)."""


@dataclass(frozen=True)
class PixelScale:
    """A constant image scale from a hint: ``head_diameter_px`` (input-image px) is a head of
    ``NOMINAL_HEAD_DIAMETER_M``; ``source`` says where the hint came from (for messages)."""

    head_diameter_px: float
    source: str = "--head-diameter-px"

    def __post_init__(self) -> None:
        if not (math.isfinite(self.head_diameter_px) and self.head_diameter_px > 0):
            raise ValueError(f"head diameter hint {self.head_diameter_px} px must be a "
                             "positive number")

    @property
    def metres_per_pixel(self) -> float:
        """The nominal metres per input pixel the size checks use (constant over the image)."""
        return NOMINAL_HEAD_DIAMETER_M / self.head_diameter_px

    def local(self, n: int) -> np.ndarray:
        """Metres per input pixel at ``n`` points (all the same), (n,)."""
        return np.full(n, self.metres_per_pixel)


def fallback_head_diameter_px(camera: object, width_px: int, plane_z: float = 0.0) -> float:
    """The hint used when none is given: the nominal head diameter at the ground sampling of
    ``camera`` (a CameraModel) at its image centre, scaled to an image ``width_px`` wide (the
    photo is assumed to span the camera's ground width). Input-image pixels."""
    w, h = camera.size  # type: ignore[attr-defined]
    centre = np.array([[0.5 * (w - 1), 0.5 * (h - 1)]])
    gsd = float(camera.metres_per_pixel(centre, plane_z)[0])  # type: ignore[attr-defined]
    if not math.isfinite(gsd) or gsd <= 0:
        gsd = 1.016 / 640  # the default camera's, if this one does not see the ground
    return NOMINAL_HEAD_DIAMETER_M / (gsd * w / width_px)
