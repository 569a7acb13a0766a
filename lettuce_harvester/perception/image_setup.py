"""The detector for a photo of a given size: with ground positions, or in pixels only.

One rule for ``detect``, ``detect --eval`` and ``detect-fit``:

* the photo matches the calibration (same size, or the same aspect ratio: intrinsics scaled,
  ``camera_model.camera_for``): heads with ground x, y in metres, as on the vehicle;
* otherwise (a crop, a phone photo, no calibration for it): heads in pixels only (x, y, radius
  null), and the size checks use a scale hint: ``--head-diameter-px`` if given, else
  ``pixel_scale.fallback_head_diameter_px`` (the photo is assumed to span the calibration's
  ground width). ``warning`` says so, once per image size.

A scale hint given with a matching calibration sets the size checks too (ground x, y still
come from the calibration): for heads of another size than ``detector.head_diameter_*_m``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .camera_model import CameraModel, camera_for
from .detector import DetectorParams, LettuceDetector
from .pixel_scale import NOMINAL_HEAD_DIAMETER_M, PixelScale, fallback_head_diameter_px


@dataclass(frozen=True)
class DetectorSetup:
    """How images of one size are detected: ``camera`` None = pixels only; ``scale`` the
    scale hint in use (None: the camera's ground sampling); ``note`` (intrinsics scaled) and
    ``warning`` (why pixels only, and how to get ground positions) for the user."""

    width: int
    height: int
    camera: CameraModel | None
    scale: PixelScale | None
    note: str
    warning: str

    @property
    def pixel_only(self) -> bool:
        """True when there are no ground positions."""
        return self.camera is None

    def detector(self, params: DetectorParams) -> LettuceDetector:
        """A detector for this size with ``params``."""
        return LettuceDetector(params, self.camera, scale=self.scale)

    def metres_per_pixel(self, uv: np.ndarray, plane_z: float = 0.0) -> np.ndarray:
        """Metres per input pixel at pixels ``uv`` (n, 2), as the size checks see it."""
        uv = np.asarray(uv, dtype=float).reshape(-1, 2)
        if self.scale is not None:
            return self.scale.local(len(uv))
        assert self.camera is not None  # no scale -> a camera
        return self.camera.metres_per_pixel(uv, plane_z)

    def nominal_head_px(self) -> float:
        """The nominal head diameter (``NOMINAL_HEAD_DIAMETER_M``) in pixels at the image
        centre: the scale the evaluation's default match radius is derived from."""
        centre = np.array([[0.5 * (self.width - 1), 0.5 * (self.height - 1)]])
        return NOMINAL_HEAD_DIAMETER_M / float(self.metres_per_pixel(centre)[0])


def setup_for(base: CameraModel, width: int, height: int,
              head_diameter_px: float | None = None, plane_z: float = 0.0) -> DetectorSetup:
    """The DetectorSetup of a ``width`` x ``height`` photo given the calibration ``base`` and
    an optional scale hint (expected head diameter in input px). ValueError for a bad hint."""
    scale = PixelScale(float(head_diameter_px)) if head_diameter_px is not None else None
    camera, note = camera_for(base, width, height)
    if camera is not None:
        return DetectorSetup(width, height, camera, scale, note, "")
    if scale is None:
        d = fallback_head_diameter_px(base, width, plane_z)
        scale = PixelScale(d, "assumed")
        how = (f"sizes checked for heads about {d:.0f} px across (assumed: the photo spans "
               "the calibration's ground width; set --head-diameter-px D)")
    else:
        how = f"sizes checked for heads about {scale.head_diameter_px:.0f} px across"
    bw, bh = base.size
    warning = (f"{width}x{height} px images do not match the {bw}x{bh} calibration (aspect "
               f"{width / height:.3f} vs {bw / bh:.3f}): pixel positions only, x and y are "
               f"null; {how}; for ground positions pass --camera FILE with a calibration "
               "for this image size")
    return DetectorSetup(width, height, None, scale, "", warning)
