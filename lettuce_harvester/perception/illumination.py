"""Illumination-invariant colour cues: what does not move with exposure, shade or white balance.

A camera pixel is reflectance x illumination (+ sensor noise). Ratios of channels
(chromaticity, r/g) and contrasts divided by a local mean cancel the illumination; absolute
levels do not. The functions here give the head detector cues in that form, each computed on
the detector's work-scale BGR uint8 image.
"""

from __future__ import annotations

import cv2
import numpy as np

from .segmentation import Planes

NEUTRAL_SATURATION = 0.15
"""Chroma (max - min) / max below which a pixel is neutral: white, grey or clipped. Soil,
straw, stones and every leaf have more (>= 0.2 in daylight); a blanched, whitish head ball or
one clipped to white by over-exposure has less."""


def neutral_bright(small: np.ndarray, scale_px: float, around: float | None = None,
                   planes: Planes | None = None) -> np.ndarray:
    """Pixels (bool, work scale) that are neutral (chroma below NEUTRAL_SATURATION) and
    brighter than the mean brightness around them (box of side ``scale_px``, px; or the
    level ``around`` 0..255 when the image is already normalised to it): a whitish or clipped
    head ball is the brightest thing in its neighbourhood and has no hue, so the test holds
    at any exposure and in shade (both scale the pixel and its surroundings). ``planes``:
    the image's ``Planes`` if made already."""
    p = planes if planes is not None else Planes.of(small)
    hi, lo = p.hi, p.lo
    # chroma < NEUTRAL_SATURATION, i.e. (hi - lo) < s (hi + 8), without a division
    s = NEUTRAL_SATURATION
    neutral = cv2.addWeighted(cv2.subtract(hi, lo), 1.0, hi, -s, -8.0 * s) < 0
    if around is None:
        k = max(3, round(scale_px) | 1)
        return neutral & (hi > cv2.blur(hi, (k, k)))
    return neutral & (hi > np.float32(around))


REFERENCE_LEVEL = 96.0
"""Local brightness (0..255) that ``normalise_illumination`` maps every neighbourhood to: the
level of a well-exposed frame of plants and soil, at which the detector's noise offsets
(``+8`` in r / (g + 8), in the saturation and the local contrast) are meant."""


def illumination_level(small: np.ndarray, window_px: float) -> np.ndarray:
    """Local illumination estimate at 1/8 scale ((h // 8, w // 8) uint8, 0..255): the median,
    over a window of about ``window_px`` work pixels, of the brightest channel of the image
    averaged over 8 x 8 blocks.

    The median (not a mean) keeps the straight edge of a hard cast shadow where it is (to
    within a block), so the two sides are normalised each by its own light. The window must
    be larger than the largest ball (the caller passes 4 ball radii: a ball then covers less
    than half of it), so a pale ball does not set its own level; shadows smaller than half
    the window (a plant's) are not normalised, only the ratio cues cancel them. Reflectance
    differences larger than the window (soil beside a canopy) remain partly in the estimate.
    """
    h, w = small.shape[:2]
    tw, th = max(8, w // 8), max(8, h // 8)
    tiny = cv2.resize(small, (tw, th), interpolation=cv2.INTER_AREA)
    b, g, r = cv2.split(tiny)
    hi = cv2.max(cv2.max(b, g), r)
    k = max(3, round(window_px / 8.0) | 1)
    k = min(k, max(3, (min(tw, th) - 2) | 1))
    return cv2.medianBlur(hi, k)


def normalise_illumination(small: np.ndarray, window_px: float,
                           gain_limits: tuple[float, float] = (0.5, 4.0)) -> np.ndarray:
    """The BGR uint8 image divided by its local illumination (``illumination_level``) and
    scaled to REFERENCE_LEVEL: exposure, vignetting and shadows become (nearly) uniform, so
    thresholds and offsets apply as in a well-exposed frame. The gain is limited to
    ``gain_limits`` (a black or clipped region stays what it is); values saturate at 255."""
    h, w = small.shape[:2]
    level = illumination_level(small, window_px).astype(np.float32)
    gain = np.float32(REFERENCE_LEVEL) / np.maximum(level, np.float32(1.0))
    gain = np.clip(gain, np.float32(gain_limits[0]), np.float32(gain_limits[1]))
    gain3 = cv2.resize(cv2.cvtColor(gain, cv2.COLOR_GRAY2BGR), (w, h),
                       interpolation=cv2.INTER_LINEAR)
    return cv2.multiply(small, gain3, dtype=cv2.CV_8U)
