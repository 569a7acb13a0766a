"""Vegetation segmentation: excess green, Otsu thresholds, morphology, colour features.

All index images are float32 and computed in a signed/float type: ``2g - r - b`` on uint8 data
wraps around (a strongly green pixel, 2 * 200 = 400 -> 144, turns dark), so every value is
clipped to its range *before* any cast to uint8. Images are BGR uint8 (OpenCV order).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import cv2
import numpy as np


def split_float(image_bgr: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The B, G, R planes of a BGR uint8 image as contiguous float32 arrays (0..255)."""
    b, g, r = cv2.split(image_bgr)
    return b.astype(np.float32), g.astype(np.float32), r.astype(np.float32)


class Planes:
    """The per-pixel colour planes every cue of one BGR uint8 image is computed from, made at
    most once per frame: the channels as uint8 (``b8``, ``g8``, ``r8``) and, on first use, as
    float32 (``b``, ``g``, ``r``, intensity units 0..255), their sum ``total`` and their
    largest and smallest value ``hi``, ``lo``, and its uint8 ``gray`` (OpenCV's BGR2GRAY).
    Sums, maxima and minima of integers are exact, so a cue computed from these equals the
    same cue computed from the image."""

    def __init__(self, image_bgr: np.ndarray) -> None:
        self.image = image_bgr
        self.b8, self.g8, self.r8 = cv2.split(image_bgr)

    @cached_property
    def gray(self) -> np.ndarray:
        return cv2.cvtColor(self.image, cv2.COLOR_BGR2GRAY)

    @classmethod
    def of(cls, image_bgr: np.ndarray) -> Planes:
        return cls(image_bgr)

    @cached_property
    def b(self) -> np.ndarray:
        return self.b8.astype(np.float32)

    @cached_property
    def g(self) -> np.ndarray:
        return self.g8.astype(np.float32)

    @cached_property
    def r(self) -> np.ndarray:
        return self.r8.astype(np.float32)

    @cached_property
    def total(self) -> np.ndarray:
        s16 = cv2.add(cv2.add(self.b8, self.g8, dtype=cv2.CV_16U), self.r8, dtype=cv2.CV_16U)
        return s16.astype(np.float32)

    @cached_property
    def hi(self) -> np.ndarray:
        return cv2.max(cv2.max(self.b8, self.g8), self.r8).astype(np.float32)

    @cached_property
    def lo(self) -> np.ndarray:
        return cv2.min(cv2.min(self.b8, self.g8), self.r8).astype(np.float32)


def excess_green(image_bgr: np.ndarray, normalized: bool = True,
                 dark_offset: float = 24.0, planes: Planes | None = None) -> np.ndarray:
    """Excess green per pixel, float32.

    ``normalized=False``: ExG = 2g - r - b in [-510, 510] (intensity units).
    ``normalized=True``: (2g - r - b) / (r + g + b + dark_offset), about [-1, 2]; dividing by
    the brightness makes it independent of exposure, and ``dark_offset`` (intensity units)
    damps the noise of near-black pixels. ``planes``: the image's ``Planes`` if made already.
    """
    p = planes if planes is not None else Planes.of(image_bgr)
    # 2g - r - b = 3g - total, exact in float32 (integers)
    exg = cv2.addWeighted(p.g, 3.0, p.total, -1.0, 0.0)
    if not normalized:
        return exg
    return cv2.divide(exg, p.total + np.float32(dark_offset))


def to_uint8(values: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """Map float ``values`` linearly from [lo, hi] to [0, 255], clipping *before* the cast."""
    scaled = (values - np.float32(lo)) * np.float32(255.0 / (hi - lo))
    return np.clip(scaled, 0.0, 255.0, out=scaled).astype(np.uint8)


def otsu_level(values_u8: np.ndarray, mask: np.ndarray | None = None) -> int:
    """Otsu's threshold (0..255) of a uint8 image, optionally over the pixels where ``mask``.

    Returns 0 when there are fewer than two distinct values.
    """
    m = None if mask is None else mask.astype(bool, copy=False).view(np.uint8)
    hist = cv2.calcHist([np.ascontiguousarray(values_u8)], [0], m, [256], [0, 256])
    hist = hist.reshape(-1).astype(np.float64)
    total = hist.sum()
    if total == 0:
        return 0
    w0 = np.cumsum(hist)
    m0 = np.cumsum(hist * _LEVELS)
    den = w0 * (total - w0)
    valid = den > 0.0  # both classes non-empty
    if not valid.any():
        return 0
    between = np.where(valid, (m0[-1] * w0 - m0 * total) ** 2 / np.where(valid, den, 1.0), -1.0)
    if between.max() <= 0.0:
        return 0
    return int(np.argmax(between))


_LEVELS = np.arange(256, dtype=np.float64)


def threshold_clamped(values: np.ndarray, lo: float, hi: float, t_min: float, t_max: float,
                      mask: np.ndarray | None = None) -> float:
    """Otsu's threshold of float ``values`` mapped from [lo, hi], clamped to [t_min, t_max]."""
    level = otsu_level(to_uint8(values, lo, hi), mask)
    t = lo + (level + 0.5) * (hi - lo) / 255.0
    return float(min(max(t, t_min), t_max))


def disk(radius_px: int) -> np.ndarray:
    """An elliptical structuring element of the given radius (pixels)."""
    r = max(int(radius_px), 0)
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))


def open_close(mask: np.ndarray, open_px: int, close_px: int) -> np.ndarray:
    """Morphological opening (removes specks thinner than 2*open_px) then closing (fills gaps
    narrower than 2*close_px) of a uint8 0/255 mask; radii in pixels."""
    out = mask
    if open_px > 0:
        out = cv2.morphologyEx(out, cv2.MORPH_OPEN, disk(open_px))
    if close_px > 0:
        out = cv2.morphologyEx(out, cv2.MORPH_CLOSE, disk(close_px))
    return out


def fill_holes(mask: np.ndarray) -> np.ndarray:
    """Fill (with 255) the background (0) regions of a uint8 mask that do not reach the image
    border, 4-connected; the mask's own pixels keep their values."""
    # the background reached from outside (a one-pixel frame of background joins every
    # border pixel) becomes 255; what stays 0 is enclosed (inRange, not compare: compare
    # takes a 1 x 1 array for a scalar)
    flood = cv2.copyMakeBorder(mask, 1, 1, 1, 1, cv2.BORDER_CONSTANT, value=0)
    cv2.floodFill(flood, None, (0, 0), 255)
    return cv2.bitwise_or(mask, cv2.inRange(flood[1:-1, 1:-1], 0, 0))


@dataclass(frozen=True)
class Components:
    """The connected components (8-connected) of a mask that hold given points, found by
    flood fills from those points rather than by labelling the whole image (OpenCV's
    ``connectedComponentsWithStats`` costs about 0.6 ms on a 320 x 240 mask; a fill costs
    what its component's size does). ``labels[k]``: the component of point k, 0 when the
    point is not on the mask, else 1, 2, ... in the order the points first reach them (not
    OpenCV's raster order); ``stats[lab]``: x, y, width, height, area (px) as OpenCV's
    ``CC_STAT_*`` columns, row 0 zeros; ``centroids[lab]``: (u, v) px, row 0 NaN;
    ``image``: (h, w) label image, ``lab`` on the pixels of the components found, 0
    elsewhere (other components included)."""

    labels: list[int]
    stats: np.ndarray
    centroids: np.ndarray
    image: np.ndarray

    def crop(self, lab: int) -> np.ndarray:
        """Component ``lab`` as a uint8 0/1 mask cropped to its bounding box."""
        x, y, w, h = (int(a) for a in self.stats[lab, :4])
        return (self.image[y:y + h, x:x + w] == lab).view(np.uint8)


MAX_SEEDED_COMPONENTS = 255
"""``components_at`` fills at most this many components (its flood mask is uint8); beyond,
it labels the whole mask instead."""


def components_at(mask: np.ndarray, points: list[tuple[float, float]]) -> Components:
    """The 8-connected components of the nonzero pixels of the uint8 ``mask`` at ``points``
    ((u, v) px, rounded and clamped into the image): see ``Components``. Points on more than
    ``MAX_SEEDED_COMPONENTS`` distinct components: the same, from labelling the whole
    mask."""
    mask = np.ascontiguousarray(mask)
    h, w = mask.shape
    filled = np.zeros((h + 2, w + 2), np.uint8)  # OpenCV's flood mask (it sets its frame to 1)
    image = filled[1:-1, 1:-1]
    labels: list[int] = []
    rows: list[tuple[int, int, int, int, int]] = [(0, 0, 0, 0, 0)]
    cents: list[tuple[float, float]] = [(math.nan, math.nan)]
    for u, v in points:
        x, y = min(w - 1, max(0, round(u))), min(h - 1, max(0, round(v)))
        seed = int(mask[y, x])
        if not seed:
            labels.append(0)
            continue
        lab = int(image[y, x])
        if lab == 0:
            lab = len(rows)
            if lab > MAX_SEEDED_COMPONENTS:
                return _components_by_labelling(mask, points)
            # every nonzero pixel: values within [seed - (seed - 1), seed + 255]
            area, _, _, (bx, by, bw, bh) = cv2.floodFill(
                mask, filled, (x, y), 0, seed - 1, 255,
                8 | cv2.FLOODFILL_MASK_ONLY | cv2.FLOODFILL_FIXED_RANGE | (lab << 8))
            m = cv2.moments((image[by:by + bh, bx:bx + bw] == lab).view(np.uint8),
                            binaryImage=True)
            rows.append((bx, by, bw, bh, int(area)))
            cents.append((bx + m["m10"] / m["m00"], by + m["m01"] / m["m00"]))
        labels.append(lab)
    return Components(labels, np.array(rows, np.int64), np.array(cents, np.float64), image)


def _components_by_labelling(mask: np.ndarray, points: list[tuple[float, float]]
                             ) -> Components:
    """``components_at`` from OpenCV's labelling of the whole mask (any number of them)."""
    h, w = mask.shape
    _, image, stats, centroids = cv2.connectedComponentsWithStats(mask, connectivity=8)
    found = [int(image[min(h - 1, max(0, round(v))), min(w - 1, max(0, round(u)))])
             for u, v in points]
    order = list(dict.fromkeys(lab for lab in found if lab))  # first appearance
    number = {lab: k + 1 for k, lab in enumerate(order)}
    lut = np.zeros(len(stats), np.int32)
    lut[order] = np.arange(1, len(order) + 1, dtype=np.int32)
    rows = np.zeros((len(order) + 1, stats.shape[1]), np.int64)
    rows[1:] = stats[order]
    cents = np.full((len(order) + 1, 2), np.nan)
    cents[1:] = centroids[order]
    return Components([number.get(lab, 0) for lab in found], rows, cents, lut[image])


def disc_share(mask: np.ndarray, u: float, v: float, r: float) -> float:
    """Share of the pixels of the disc centred (u, v) with radius r (px) that are set in the
    2-D ``mask`` (bool or 0/255), counting only the disc's pixels inside the image; 0 when
    none is."""
    h, w = mask.shape[:2]
    x0, x1 = max(0, math.floor(u - r)), min(w, math.ceil(u + r) + 1)
    y0, y1 = max(0, math.floor(v - r)), min(h, math.ceil(v + r) + 1)
    if x0 >= x1 or y0 >= y1:
        return 0.0
    yy, xx = np.ogrid[y0:y1, x0:x1]
    disc = (xx - u) ** 2 + (yy - v) ** 2 <= r * r
    n = int(np.count_nonzero(disc))
    return float(np.count_nonzero(mask[y0:y1, x0:x1][disc])) / n if n else 0.0


def fill_hulls(mask: np.ndarray, min_area_px: float, max_area_px: float) -> np.ndarray:
    """``mask`` (uint8 0/255) with the convex hull of each outer component of
    ``min_area_px`` to ``max_area_px`` pixels filled: what a plant's leaves half surround (a
    pale ball its wrapper leaves do not close around) counts as inside that plant. Larger
    components are several plants grown together, whose hull holds the soil between them."""
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    hulls = [cv2.convexHull(c) for c in contours
             if min_area_px <= cv2.contourArea(c) <= max_area_px]
    if not hulls:
        return mask
    out = mask.copy()
    cv2.fillPoly(out, hulls, 255)
    return out


def vegetation_mask(image_bgr: np.ndarray, t_min: float = 0.06, t_max: float = 0.16,
                    open_px: int = 1, close_px: int = 1) -> tuple[np.ndarray, float]:
    """Plants versus soil: normalized ExG > Otsu threshold (clamped to [t_min, t_max]),
    then opening and closing (radii in pixels). Returns (uint8 0/255 mask, threshold)."""
    exg = excess_green(image_bgr)
    t = threshold_clamped(exg, -0.5, 1.0, t_min, t_max)
    mask = np.where(exg > t, np.uint8(255), np.uint8(0))
    return open_close(mask, open_px, close_px), t


def local_contrast(gray: np.ndarray, radius_px: int) -> np.ndarray:
    """Local standard deviation divided by local mean (unitless) in a square window of
    side 2*radius_px+1 pixels: low on smooth surfaces, high on textured leaves. ``gray``:
    uint8 (box sums in integers, exact) or float32."""
    k = (2 * radius_px + 1, 2 * radius_px + 1)
    mean = cv2.boxFilter(gray, cv2.CV_32F, k)
    mean_sq = cv2.sqrBoxFilter(gray, cv2.CV_32F, k)
    var = cv2.max(cv2.subtract(mean_sq, cv2.multiply(mean, mean)), 0.0)
    return cv2.divide(cv2.sqrt(var), mean + np.float32(8.0))


def green_minimum_mask(image_bgr: np.ndarray, threshold: float,
                       dark_offset: float = 24.0, planes: Planes | None = None) -> np.ndarray:
    """Red/purple leaf pixels (bool): (min(r, b) - g) / (r + g + b + ``dark_offset``) above
    ``threshold`` (unitless), so green is the smallest channel by a margin.

    Anthocyanin (red lettuce varieties) absorbs green, so such leaves reflect red and blue
    more than green; soil, straw and stones reflect more with longer wavelength (b < g < r),
    and green leaves reflect green most: for both the index is <= 0. Like normalized ExG it
    is a ratio, independent of exposure. Only the few pixels where green is the smallest
    channel at all are evaluated in float. ``planes``: the image's ``Planes`` if made already
    (then every pixel is evaluated from them, with the same result).
    """
    if planes is not None:  # min(r, b) - g > threshold * (total + offset), exact integers
        excess = cv2.subtract(cv2.min(planes.r8, planes.b8), planes.g8)  # saturates at 0
        return excess > np.float32(threshold) * (planes.total + np.float32(dark_offset))
    b, g, r = cv2.split(image_bgr)
    excess = cv2.subtract(cv2.min(r, b), g)  # uint8, saturates at 0
    out = np.zeros(excess.shape, bool)
    # necessary: excess > threshold * dark_offset (the smallest possible denominator)
    cand = np.flatnonzero(excess.reshape(-1) > threshold * dark_offset)
    if len(cand):
        px = image_bgr.reshape(-1, 3)[cand].astype(np.float32)
        total = px.sum(axis=1) + np.float32(dark_offset)
        out.reshape(-1)[cand] = excess.reshape(-1)[cand] > np.float32(threshold) * total
    return out
