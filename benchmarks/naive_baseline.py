"""Naive head-detection baseline, as the issue names it: excess green + Otsu + contours.

1. excess green on chromatic coordinates: ExG = 2g - r - b with r, g, b = R, G, B / (R+G+B);
2. one global Otsu threshold on ExG (scaled to 8 bit);
3. morphological cleanup: opening 5 x 5 then closing 9 x 9 (elliptic kernels, px);
4. external contours; one head per contour whose area lies in a plausible range;
   centre = the contour's centroid (px), ground point = that pixel on the ground plane.

The only number chosen is the area range, derived from the issue's head size (15-30 cm across)
and the camera scale at the ground (fx / height = 630 px/m for config/camera.yaml):
from half the area of a 15 cm disc to 1.5 times the area of a 30 cm disc. Nothing in it was
tuned on the held-out frames.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

PX_PER_M = 630.0 / 1.0  # fx (px) / camera height (m): ground scale under the camera
HEAD_DIAMETER_RANGE_M = (0.15, 0.30)
MIN_AREA_PX = 0.5 * math.pi * (HEAD_DIAMETER_RANGE_M[0] / 2 * PX_PER_M) ** 2
MAX_AREA_PX = 1.5 * math.pi * (HEAD_DIAMETER_RANGE_M[1] / 2 * PX_PER_M) ** 2


@dataclass
class NaiveHead:
    """A baseline detection: pixel centre (px), ground point (m, NaN if unknown), area (px)."""

    u: float
    v: float
    x: float
    y: float
    area_px: float


def excess_green(image_bgr: np.ndarray) -> np.ndarray:
    """ExG = 2g - r - b on chromatic coordinates, float32 in [-1, 2]."""
    f = image_bgr.astype(np.float32)
    s = f.sum(axis=2) + 1e-6
    b, g, r = f[..., 0] / s, f[..., 1] / s, f[..., 2] / s
    return 2 * g - r - b


def detect_naive(
    image_bgr: np.ndarray,
    pixel_to_ground: Callable[[float, float], tuple[float, float]] | None = None,
) -> list[NaiveHead]:
    """Heads in a BGR uint8 image; ``pixel_to_ground(u, v) -> (x, y)`` m gives ground points."""
    exg = excess_green(image_bgr)
    exg8 = np.clip((exg + 1.0) * (255.0 / 3.0), 0, 255).astype(np.uint8)
    _, mask = cv2.threshold(exg8, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN,
                            cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5)))
    mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE,
                            cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (9, 9)))
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    out: list[NaiveHead] = []
    for c in contours:
        area = float(cv2.contourArea(c))
        if not (MIN_AREA_PX <= area <= MAX_AREA_PX):
            continue
        m = cv2.moments(c)
        if m["m00"] <= 0:
            continue
        u, v = m["m10"] / m["m00"], m["m01"] / m["m00"]
        x, y = pixel_to_ground(u, v) if pixel_to_ground is not None else (math.nan, math.nan)
        out.append(NaiveHead(float(u), float(v), float(x), float(y), area))
    return out
