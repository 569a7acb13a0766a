"""Illumination-invariant colour cues: what does not move with exposure, shade or white balance.

A camera pixel is reflectance x illumination (+ sensor noise). Ratios of channels
(chromaticity, r/g) and contrasts divided by a local mean cancel the illumination; absolute
levels do not. The functions here give the head detector cues in that form, each computed on
the detector's work-scale BGR uint8 image.
"""

from __future__ import annotations

import cv2
import numpy as np

NEUTRAL_SATURATION = 0.15
"""Chroma (max - min) / max below which a pixel is neutral: white, grey or clipped. Soil,
straw, stones and every leaf have more (>= 0.2 in daylight); a blanched, whitish head ball or
one clipped to white by over-exposure has less."""


def neutral_bright(small: np.ndarray, scale_px: float) -> np.ndarray:
    """Pixels (bool, work scale) that are neutral (chroma below NEUTRAL_SATURATION) and
    brighter than the mean brightness around them (box of side ``scale_px``, px): a whitish
    or clipped head ball is the brightest thing in its neighbourhood and has no hue, so the
    test holds at any exposure and in shade (both scale the pixel and its surroundings)."""
    b, g, r = cv2.split(small)
    hi = cv2.max(cv2.max(b, g), r)
    lo = cv2.min(cv2.min(b, g), r)
    hi_f = hi.astype(np.float32)
    chroma = cv2.divide(hi_f - lo.astype(np.float32), hi_f + np.float32(8.0))
    k = max(3, round(scale_px) | 1)
    around = cv2.blur(hi_f, (k, k))
    return (chroma < np.float32(NEUTRAL_SATURATION)) & (hi_f > around)
