"""Heads cut by the image border: the circle of the visible outline arc, how much is visible.

A ball cut by the border shows a round arc and a straight segment along the border. The
segment is where the image ends, not where the ball does, so the circle is fitted to the arc
only; its centre and radius are then the ball's, and the share of that disc inside the image
tells how much of the head is seen. A ball is measured when at least ``min_visible`` of it is
in the image; below half, its fitted centre may lie outside the image (a standing head's ball
leans out of the frame by parallax), and the caller (the detector) decides what such a ball
needs to be reported.

All coordinates here are pixels of the image the mask belongs to (the detector's work scale).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from ..stats import median

_g = (np.arange(21) - 10.0) / 10.0
_DISC = np.stack(np.meshgrid(_g, _g), axis=-1).reshape(-1, 2)
_DISC = _DISC[np.hypot(_DISC[:, 0], _DISC[:, 1]) <= 1.0]
"""Sample points of the unit disc (317), for the visible share of a circle."""
_DISC_U, _DISC_V = _DISC[:, 0].copy(), _DISC[:, 1].copy()
"""Its u and v coordinates."""
del _g

MIN_ARC_SHARE = 0.35
"""The arc a circle is fitted to must cover at least this share of the circle's angles (in
10-degree bins): a shorter arc fixes no circle. A ball half cut by the border shows at most
half; a leaf over its edge hides some of that."""


@dataclass(frozen=True)
class CutCircle:
    """The circle of a border-cut blob: centre (u, v) and radius r (px), the share of its disc
    inside the image, ``roundness`` (1 - 2 rms / r of the arc's radial residuals: 1 for a
    perfect arc, comparable to a hull circularity) and ``fill`` (blob area / visible disc
    area, comparable to a solidity)."""

    u: float
    v: float
    r: float
    visible_fraction: float
    roundness: float
    fill: float


def _lstsq(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.linalg.lstsq(a, b, rcond=None)[0]`` for a float (n, 3) ``a`` and (n,) ``b``: the
    same LAPACK call (the gufunc ``np.linalg.lstsq`` wraps, so bit-identical results) without
    the wrapper's ~12 us of checks and conversions; the public function where that gufunc is
    missing, or when it returns non-finite values (the public one raises LinAlgError then)."""
    if _GELSD is not None:
        with np.errstate(all="ignore"):
            sol = _GELSD(a, b[:, None], _RCOND3 * max(3, len(a)), signature="ddd->ddid")[0]
        sol = sol[:, 0]
        if math.isfinite(sol[0]) and math.isfinite(sol[1]) and math.isfinite(sol[2]):
            return sol
    return np.linalg.lstsq(a, b, rcond=None)[0]


_GELSD = getattr(getattr(np.linalg, "_umath_linalg", None), "lstsq", None)
_RCOND3 = float(np.finfo(float).eps)
"""The gufunc behind ``np.linalg.lstsq`` (None if this numpy has none) and its default rcond
per row or column (eps x max(m, n))."""


def fit_circle(xs: np.ndarray, ys: np.ndarray, min_points: int = 12
               ) -> tuple[float, float, float, float] | None:
    """Least-squares (Kasa) circle through points with one outlier-trimming pass:
    (u, v, radius, rms radial residual of the kept points), px; None if ill-posed. The one
    circle fit of the detector: split parts' outlines and the visible arcs of cut balls."""
    n = len(xs)
    if n < min_points:
        return None
    x, y = xs.astype(float), ys.astype(float)
    a_all = np.empty((n, 3))
    a_all[:, 0] = x
    a_all[:, 1] = y
    a_all[:, 2] = 1.0
    b_all = x * x + y * y
    a, b = a_all, b_all  # first pass: every point
    cu = cv_ = r = 0.0
    res = keep = None
    for _ in range(2):
        sol = _lstsq(a, b)
        cu, cv_ = 0.5 * float(sol[0]), 0.5 * float(sol[1])
        r2 = float(sol[2]) + cu * cu + cv_ * cv_
        if r2 <= 0:
            return None
        r = math.sqrt(r2)
        res = np.abs(np.hypot(x - cu, y - cv_) - r)
        keep = res <= max(1.0, 2.5 * median(res))
        if np.count_nonzero(keep) < min_points:
            return None
        a, b = a_all[keep], b_all[keep]
    return cu, cv_, r, float(np.sqrt(np.mean(res[keep] ** 2)))


def visible_fraction(u: float, v: float, r: float, width: int, height: int) -> float:
    """Share of the disc (u, v, r) inside the image [-0.5, width - 0.5] x [-0.5, height - 0.5]."""
    # only the bounds the disc may cross are tested: the sample points lie within r of the
    # centre (|_DISC| <= 1 and rounding is monotonic), so u - r >= -0.5 ... holds for all
    # of them (every bound is tested for a negative or NaN radius)
    every = not r >= 0.0
    tests = []
    if every or not u - r >= -0.5:
        tests.append(_DISC_U * r + u >= -0.5)
    if every or not u + r <= width - 0.5:
        tests.append(_DISC_U * r + u <= width - 0.5)
    if every or not v - r >= -0.5:
        tests.append(_DISC_V * r + v >= -0.5)
    if every or not v + r <= height - 0.5:
        tests.append(_DISC_V * r + v <= height - 0.5)
    if not tests:
        return 1.0
    inside = tests[0]
    for t in tests[1:]:
        inside = inside & t
    return np.count_nonzero(inside) / len(_DISC)


def arc_points(contour: np.ndarray, width: int, height: int, margin_px: int
               ) -> tuple[np.ndarray, np.ndarray]:
    """The outline points (image px) of a contour (n, 1, 2) that are not on the image border
    (farther than ``margin_px`` + 1 from every edge): the visible arc."""
    pts = contour.reshape(-1, 2)
    m = margin_px + 1
    keep = ((pts[:, 0] > m) & (pts[:, 0] < width - 1 - m) & (pts[:, 1] > m)
            & (pts[:, 1] < height - 1 - m))
    return pts[keep, 0], pts[keep, 1]


def covers_arc(angles: np.ndarray) -> bool:
    """Whether points at these angles (radians, seen from a circle's centre) cover at least
    MIN_ARC_SHARE of the circle, counted in 36 bins of 10 degrees."""
    bins = np.bincount(np.floor((angles + math.pi) / (2 * math.pi) * 36).astype(int) % 36,
                       minlength=36)
    return bool(np.count_nonzero(bins) >= MIN_ARC_SHARE * 36)


def outer_circle(xs: np.ndarray, ys: np.ndarray, start: tuple[float, float, float, float]
                 ) -> tuple[tuple[float, float, float, float], np.ndarray] | None:
    """The circle through the outer part of an outline, from a first fit ``start`` (u, v, r,
    rms): a leaf over a ball's edge puts its own edge inside the ball's disc, so the circle is
    refitted to the points not inside it until it stops growing (at most 4 times). Returns the
    fit and the mask of the points it was fitted to, or None when too few are left."""
    u, v, r, rms = start
    x, y = xs.astype(float), ys.astype(float)
    arc = np.ones(len(x), bool)
    for _ in range(4):
        arc = np.hypot(x - u, y - v) - r >= -max(1.0, 0.05 * r)
        if arc.sum() < 12:
            return None
        got = fit_circle(x[arc], y[arc])
        if got is None:
            return None
        grew = got[2] > r + 0.1
        u, v, r, rms = got
        if not grew:
            break
    return (u, v, r, rms), arc


def measure_cut(contour: np.ndarray, area_px: float, width: int, height: int, margin_px: int,
                fit: tuple[float, float, float] | None = None,
                min_visible: float = 0.5) -> CutCircle | None:
    """The circle of a blob cut by the image border, or None when it is not a cut disc with at
    least ``min_visible`` of it inside the image (its centre may then lie outside the image,
    only when less than half is inside).

    ``contour``: the blob's outer contour in image px (cv2 layout, every point); ``area_px``:
    its pixel area; ``fit``: an already fitted (u, v, r) from the outline of a split part (the
    cut between touching balls is not outline), used instead of fitting the arc. The arc must
    cover MIN_ARC_SHARE of the circle's angles.
    """
    xs, ys = arc_points(contour, width, height, margin_px)
    if fit is None:
        got = fit_circle(xs, ys)
        if got is None:
            return None
        u, v, r, rms = got
    else:
        u, v, r = fit
        if len(xs) < 12:
            return None
        rms = float(np.sqrt(np.mean((np.hypot(xs - u, ys - v) - r) ** 2)))
    if not (math.isfinite(u) and math.isfinite(v)) or r <= 1.0:
        return None
    vis = visible_fraction(u, v, r, width, height)
    if vis < min_visible:
        return None
    angles = np.arctan2(ys - v, xs - u)
    if not covers_arc(angles):
        return None
    fill = min(1.0, area_px / max(1e-9, vis * math.pi * r * r))
    roundness = max(0.0, 1.0 - 2.0 * rms / r)
    return CutCircle(float(u), float(v), float(r), vis, roundness, fill)


def measure_occluded(contour: np.ndarray, area_px: float, min_visible: float = 0.5
                     ) -> CutCircle | None:
    """The circle of a ball partly hidden by a leaf over its edge, or None when the blob is not
    such a disc with at least ``min_visible`` of it seen.

    A wrapper leaf lying over the ball cuts it like the image border does, but along the
    leaf's edge, which is not known. That edge lies inside the ball's disc and the rest of the
    outline on its circle: the circle is refitted to the outline points not inside it until
    it stops growing, and the points on it must cover MIN_ARC_SHARE of its angles.
    ``visible_fraction`` is the blob's area over the disc's; a blob larger than its disc (by
    15 %) is not a disc. ``contour``: the blob's outer contour (cv2 layout, every point),
    image px; ``area_px``: its pixel area.
    """
    pts = contour.reshape(-1, 2).astype(float)
    got = fit_circle(pts[:, 0], pts[:, 1])
    if got is None:
        return None
    u, v, r, rms = got
    grown = outer_circle(pts[:, 0], pts[:, 1], got)
    if grown is None:
        return None
    (u, v, r, rms), arc = grown
    if r <= 1.0:
        return None
    seen = area_px / (math.pi * r * r)
    if not min_visible <= seen <= 1.15:
        return None
    res = np.abs(np.hypot(pts[:, 0] - u, pts[:, 1] - v) - r)
    arc = res <= max(1.0, 2.5 * median(res[arc]))
    angles = np.arctan2(pts[arc, 1] - v, pts[arc, 0] - u)
    if not covers_arc(angles):
        return None
    return CutCircle(float(u), float(v), float(r), min(1.0, seen),
                     max(0.0, 1.0 - 2.0 * rms / r), 1.0)


def roundness_of_ellipse(axis_ratio: float) -> float:
    """The ``CutCircle.roundness`` (1 - 2 rms / r of the circle fit) of an ellipse's outline
    with the given major / minor axis ratio q: its radius about the fitted circle varies as
    (a - b) / 2 cos 2 theta, so rms / r = (q - 1) / ((q + 1) sqrt 2). A cut ball is judged
    round when it is as round as the most elongated whole ball allowed (max_elongation),
    not by the hull circularity of whole balls, which forgives much more."""
    q = max(1.0, float(axis_ratio))
    return 1.0 - 2.0 * (q - 1.0) / ((q + 1.0) * math.sqrt(2.0))


def fill_border_holes(mask: np.ndarray, max_area_px: float) -> np.ndarray:
    """``mask`` (uint8 0/255) with every background region of at most ``max_area_px`` pixels
    filled, also those that reach the image border.

    ``segmentation.fill_holes`` fills only regions enclosed on all sides; a pale ball whose
    wrapper leaves are cut by the border is enclosed by leaves and by the end of the image,
    which is not soil, so a ball-sized region is taken as a hole there too.
    """
    h, w = mask.shape
    # at half resolution: a ball-sized region is still tens of pixels, and it is 4x cheaper;
    # labels only (OpenCV's per-component statistics cost more than the labelling itself)
    half = cv2.resize(mask, ((w + 1) // 2, (h + 1) // 2), interpolation=cv2.INTER_NEAREST)
    n, labels = cv2.connectedComponents(cv2.bitwise_not(half), connectivity=4)
    area = np.bincount(labels.reshape(-1), minlength=n)
    at_border = np.zeros(n, bool)
    at_border[np.concatenate((labels[0], labels[-1], labels[:, 0], labels[:, -1]))] = True
    pick = at_border & (area <= 0.25 * max_area_px)
    pick[0] = False  # label 0: the mask's own pixels
    if not pick.any():
        return mask
    fill = np.where(pick[labels], np.uint8(255), np.uint8(0))
    fill = cv2.resize(fill, (w, h), interpolation=cv2.INTER_NEAREST)
    return cv2.bitwise_or(mask, fill)


_RIM_N = 48
_RIM_COS = np.cos(np.linspace(0.0, 2 * np.pi, _RIM_N, endpoint=False))
_RIM_SIN = np.sin(np.linspace(0.0, 2 * np.pi, _RIM_N, endpoint=False))
"""The 48 directions a rim circle is sampled in."""

RIM_SHIFT = 1.0
"""A rim circle's centre is at most this many blob radii from the blob's centroid (a lit cap
lies on one side of its ball)."""
RIM_GRID_STEPS = 4
"""The rim search's coarse grid has this many centre steps each way (of RIM_SHIFT r0 / this):
at r0 / 2 steps (two) it settled on the wrong circle of shaded balls whose edge it finds
from a finer start (development worlds: 11 heads more, 11 false detections fewer)."""
RIM_MIN_COVERAGE = 0.55
"""A rim circle must have edge support (a radial gradient stronger than the surroundings'
mean gradient magnitude, the edge within 45 degrees of the circle's tangent) on at least
this share of its circumference."""


@dataclass(frozen=True)
class RimCircle:
    """The circle of a ball's outline edge: centre (u, v) and radius r (px); ``contrast``:
    the mean radial gradient magnitude |g . n| on the circle over the mean gradient
    magnitude around it (scale-free: an isotropic random texture gives 2 / pi = 0.64);
    ``coverage``: the share of the circle where |g . n| exceeds that mean magnitude and the
    edge runs within 45 degrees of the circle's tangent."""

    u: float
    v: float
    r: float
    contrast: float
    coverage: float


def rim_circle(gray: np.ndarray, outline: np.ndarray, u0: float, v0: float, r0: float,
               r_max: float, sigma_px: float = 1.5) -> RimCircle | None:
    """The circle around a ball blob that best follows an image edge (the groove or shadow
    between a head ball and its wrapper leaves), for a blob that shows only part of the ball
    (its lit cap under directional light).

    ``gray``: the (illumination-normalised) gray work image, uint8, whose gradients are
    taken in the search window only (Gaussian ``sigma_px``, then Sobel); ``outline``: the blob's
    outer contour (n, 1, 2) and (u0, v0), r0 its centroid and equivalent radius; r_max the
    largest ball radius; all work-scale px. Circles with the centre within RIM_SHIFT r0 of
    the centroid, radius in [r0, r_max], holding the blob (95 % of its outline within
    r + 1 px), are scored by the mean radial gradient magnitude |g . n| at 48 points (the lit
    side darkens outwards into the groove, the shaded side may brighten onto lit leaves);
    coarse grid (RIM_GRID_STEPS centre steps each way, 8 radii), then three halvings around
    the best. Returns the best circle with coverage >= RIM_MIN_COVERAGE, or None.
    Deterministic.
    """
    h, w = gray.shape
    if r_max <= r0 or r0 < 2.0:
        return None
    pts = outline.reshape(-1, 2).astype(np.float64)
    if len(pts) > 48:
        pts = pts[np.linspace(0, len(pts) - 1, 48).astype(int)]
    # the texture level: mean gradient magnitude over the search window
    ext = 0.5 * r0 + r_max + 2.0
    x0, x1 = max(0, int(u0 - ext)), min(w, int(u0 + ext) + 1)
    y0, y1 = max(0, int(v0 - ext)), min(h, int(v0 + ext) + 1)
    if x1 - x0 < 4 or y1 - y0 < 4:
        return None
    # the gradients in the window (grown by the kernels' reach: the same as the whole
    # image's there), as arrays indexed by image px minus (px0, py0)
    reach = round(3.0 * sigma_px) + 2
    px0, py0 = max(0, int(u0 - ext) - reach), max(0, int(v0 - ext) - reach)
    px1, py1 = min(w, int(u0 + ext) + 2 + reach), min(h, int(v0 + ext) + 2 + reach)
    win = cv2.GaussianBlur(gray[py0:py1, px0:px1], (0, 0), sigma_px)
    gx = cv2.Sobel(win, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(win, cv2.CV_32F, 0, 1, ksize=3)
    ax, ay = x0 - px0, y0 - py0
    level = float(np.mean(np.abs(gx[ay:ay + y1 - y0, ax:ax + x1 - x0]))
                  + np.mean(np.abs(gy[ay:ay + y1 - y0, ax:ax + x1 - x0])))
    level *= math.pi / 4.0  # mean |g| of an isotropic field from mean |gx| + mean |gy|
    if level <= 1e-6:
        return None

    def score(cu: np.ndarray, cv_: np.ndarray, r: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        us = cu[:, None] + r[:, None] * _RIM_COS
        vs = cv_[:, None] + r[:, None] * _RIM_SIN
        iu = np.clip(np.rint(us).astype(np.intp), px0, px1 - 1) - px0
        iv = np.clip(np.rint(vs).astype(np.intp), py0, py1 - 1) - py0
        inside = (us >= 0) & (us <= w - 1) & (vs >= 0) & (vs <= h - 1)
        ex, ey = gx[iv, iu], gy[iv, iu]
        d = np.where(inside, np.abs(ex * _RIM_COS + ey * _RIM_SIN), 0.0)
        contrast = d.mean(axis=1) / level
        # support: a strong edge running along the circle (within 45 degrees of its tangent)
        coverage = ((d > level) & (2.0 * d * d >= ex * ex + ey * ey)).mean(axis=1)
        dist = np.hypot(pts[None, :, 0] - cu[:, None], pts[None, :, 1] - cv_[:, None])
        holds = (dist <= r[:, None] + 1.0).mean(axis=1) >= 0.95
        return contrast, coverage, holds

    step_c = RIM_SHIFT * r0 / RIM_GRID_STEPS
    n_r = 8
    step_r = (r_max - r0) / (n_r - 1)
    off = np.arange(-RIM_GRID_STEPS, RIM_GRID_STEPS + 1) * step_c
    cu, cv_, rr = np.meshgrid(u0 + off, v0 + off, r0 + np.arange(n_r) * step_r, indexing="ij")
    cu, cv_, rr = cu.ravel(), cv_.ravel(), rr.ravel()
    keep = np.hypot(cu - u0, cv_ - v0) <= RIM_SHIFT * r0 + 1e-9
    cu, cv_, rr = cu[keep], cv_[keep], rr[keep]
    best: tuple[float, float, float, float, float] | None = None
    for level_i in range(4):
        contrast, coverage, holds = score(cu, cv_, rr)
        ok = holds & (coverage >= RIM_MIN_COVERAGE)
        if ok.any():
            k = int(np.argmax(np.where(ok, contrast, -1.0)))
            if best is None or contrast[k] > best[3]:
                best = (float(cu[k]), float(cv_[k]), float(rr[k]), float(contrast[k]),
                        float(coverage[k]))
        elif best is None:
            k = int(np.argmax(np.where(holds, contrast, -1.0)))
            if not holds[k]:
                return None
            best_c = (float(cu[k]), float(cv_[k]), float(rr[k]))
        if level_i == 3:
            break
        step_c *= 0.5
        step_r *= 0.5
        bu, bv, br = best[:3] if best is not None else best_c
        o = np.array([-1.0, 0.0, 1.0])
        cu, cv_, rr = np.meshgrid(bu + o * step_c, bv + o * step_c,
                                  np.clip(br + o * step_r, r0, r_max), indexing="ij")
        cu, cv_, rr = cu.ravel(), cv_.ravel(), rr.ravel()
        keep = np.hypot(cu - u0, cv_ - v0) <= RIM_SHIFT * r0 + 1e-9
        cu, cv_, rr = cu[keep], cv_[keep], rr[keep]
        if len(cu) == 0:
            break
    if best is None:
        return None
    return RimCircle(*best)
