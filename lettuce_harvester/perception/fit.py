"""Fit the head detector's thresholds and weights to a field from a few labelled photos.

Three steps, all deterministic (no random numbers):

1. **ball-score weights** by a linear discriminant (Fisher's) between the pixels near the
   labelled centres (the head ball: within 0.15 of the head diameter) and the vegetation
   pixels of the ring around them (0.35-0.5 of the diameter: wrapper leaves), on the same
   features and at the same scale as the detector (``detector.ball_score`` with unit weights,
   on the illumination-normalised work image).
   The weights are scaled so balls and leaves lie 0.85 apart, as with the defaults, and the
   ball-score clamps are put about their midpoint;
2. **statistics of the labelled heads**: the head diameter range from the labelled diameters
   (or, without them, from the vegetation blob around each labelled point on open soil), in
   metres through the calibration or the scale hint; the pale-ratio range from the ball
   pixels;
3. **coordinate descent** over the thresholds (a fixed list of candidate values per
   parameter, each within its declared range, at most ``max_evals`` evaluations), keeping a
   change only when it raises the F1 on the labelled photos.

The start is the better of the given parameters and steps 1-2, so the fit never scores below
the parameters it started from on the photos it was fitted on.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from ..params import ParamError, build, to_flat
from .camera_model import CameraModel
from .detector import DetectorParams, ball_features, work_copy
from .evaluation import Summary, score_image
from .illumination import normalise_illumination
from .image_setup import DetectorSetup
from .labels import LabelPoint
from .segmentation import Planes, excess_green


@dataclass(frozen=True)
class Sample:
    """A labelled photo: its name, BGR uint8 pixels, how it is detected and its labels."""

    name: str
    image: np.ndarray
    setup: DetectorSetup
    labels: Sequence[LabelPoint]


def evaluate(samples: Sequence[Sample], params: DetectorParams,
             match_radius_px: float | None = None) -> Summary:
    """Run the detector with ``params`` on every sample and score it against the labels."""
    scores = []
    detectors: dict[tuple[int, int], Any] = {}
    for s in samples:
        key = (s.setup.width, s.setup.height)
        det = detectors.get(key)
        if det is None:
            det = detectors[key] = s.setup.detector(params)
        result = det.detect(s.image, "bgr8")
        uv = np.array([[h.u, h.v] for h in result.heads], dtype=float).reshape(-1, 2)
        scores.append(score_image(s.name, uv, s.labels, 0.25 * s.setup.nominal_head_px(),
                                  match_radius_px, s.setup.camera, params.head_height_m,
                                  (s.setup.width, s.setup.height)))
    return Summary(scores)


# ------------------------------------------------------------------- step 1: the weights


def _work_image(s: Sample, params: DetectorParams) -> tuple[np.ndarray, float]:
    """The detector's downscaled copy (INTER_AREA, never upscaled), divided by its local
    illumination as the detector does (``detector.normalise_illumination``, same window: 4
    largest ball radii at the image centre's scale), and its scale factor (input px per work
    px)."""
    small, k, _ = work_copy(s.image, params.work_width_px)
    h, w = s.image.shape[:2]
    if params.normalise_illumination:
        centre = np.array([[0.5 * (w - 1), 0.5 * (h - 1)]])
        gsd = float(s.setup.metres_per_pixel(centre, params.head_height_m)[0]) * k
        if math.isfinite(gsd) and gsd > 0:
            r_max = 0.5 * params.head_diameter_max_m * params.ball_fraction_max / gsd
            small = normalise_illumination(small, 4.0 * r_max)
    return small, k


def _features(small: np.ndarray) -> np.ndarray:
    """The ball score's three features per pixel (h, w, 3): r/g, saturation, texture."""
    planes = Planes.of(small)
    pale = cv2.divide(planes.r, planes.g + np.float32(8.0))
    return np.dstack((pale, *ball_features(small, planes)))


def _expected_diameter_px(s: Sample, p: LabelPoint, params: DetectorParams) -> float:
    """The head diameter of a label in input px: labelled, or the middle of the expected
    range at the label's ground sampling."""
    if math.isfinite(p.diameter_px):
        return p.diameter_px
    gsd = float(s.setup.metres_per_pixel(np.array([[p.u, p.v]]), params.head_height_m)[0])
    return 0.5 * (params.head_diameter_min_m + params.head_diameter_max_m) / gsd


@dataclass
class _PixelSets:
    ball: list[np.ndarray] = field(default_factory=list)  # (k, 3) features
    leaf: list[np.ndarray] = field(default_factory=list)


def _pixel_sets(samples: Sequence[Sample], params: DetectorParams) -> _PixelSets:
    """Features of ball pixels (near each label) and of leaf pixels (vegetation in the ring
    around it, away from every other label)."""
    sets = _PixelSets()
    for s in samples:
        if not s.labels:
            continue
        small, k = _work_image(s, params)
        feats = _features(small)
        veg = excess_green(small) > np.float32(params.vegetation_threshold_min)
        hh, ww = veg.shape
        yy, xx = np.mgrid[0:hh, 0:ww]
        centres = np.array([[(p.u + 0.5) / k - 0.5, (p.v + 0.5) / k - 0.5] for p in s.labels])
        diam = np.array([_expected_diameter_px(s, p, params) / k for p in s.labels])
        near_other = np.zeros(veg.shape, bool)
        for (cu, cv_), d in zip(centres, diam, strict=True):
            near_other |= np.hypot(xx - cu, yy - cv_) < 0.3 * d
        for (cu, cv_), d in zip(centres, diam, strict=True):
            r = np.hypot(xx - cu, yy - cv_)
            ball = r < max(1.5, 0.15 * d)
            ring = (r > 0.35 * d) & (r < 0.5 * d) & veg & ~near_other
            sets.ball.append(feats[ball])
            sets.leaf.append(feats[ring])
    return sets


def fit_weights(samples: Sequence[Sample], params: DetectorParams) -> DetectorParams | None:
    """Step 1: ball-score weights and clamps by Fisher's discriminant (None: too few pixels)."""
    sets = _pixel_sets(samples, params)
    ball = np.vstack(sets.ball) if sets.ball else np.zeros((0, 3))
    leaf = np.vstack(sets.leaf) if sets.leaf else np.zeros((0, 3))
    if len(ball) < 10 or len(leaf) < 10:
        return None
    mb, ml = ball.mean(axis=0), leaf.mean(axis=0)
    sw = np.cov(ball.T) + np.cov(leaf.T) + 1e-6 * np.eye(3)
    w = np.linalg.solve(sw, mb - ml)
    gap = float(w @ (mb - ml))
    if not math.isfinite(gap) or gap <= 0:
        return None
    w *= 0.85 / gap
    if np.max(np.abs(w)) > 10.0:  # the parameter's range
        return None
    mid = float(w @ (0.5 * (mb + ml)))
    return _valid(params, ball_score_weights=[round(float(v), 4) for v in w],
                  ball_score_min=round(mid - 0.05, 4), ball_score_max=round(mid + 0.15, 4))


# ------------------------------------------------------------------- step 2: statistics


def _blob_diameter_px(s: Sample, p: LabelPoint, params: DetectorParams) -> float:
    """Equivalent diameter (input px) of the vegetation blob holding a label, when that blob
    holds no other label and does not touch the border (open soil); NaN otherwise."""
    small, k = _work_image(s, params)
    veg = (excess_green(small) > np.float32(params.vegetation_threshold_max)).astype(np.uint8)
    veg = cv2.morphologyEx(veg, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    _, lab, stats, _ = cv2.connectedComponentsWithStats(veg, connectivity=8)
    hh, ww = veg.shape
    pts = [(min(ww - 1, max(0, round((q.u + 0.5) / k - 0.5))),
            min(hh - 1, max(0, round((q.v + 0.5) / k - 0.5)))) for q in s.labels]
    u, v = min(ww - 1, max(0, round((p.u + 0.5) / k - 0.5))), min(
        hh - 1, max(0, round((p.v + 0.5) / k - 0.5)))
    c = lab[v, u]
    if c == 0 or sum(1 for a, b in pts if lab[b, a] == c) != 1:
        return math.nan
    x, y, bw, bh, area = stats[c]
    if x <= 0 or y <= 0 or x + bw >= ww or y + bh >= hh:
        return math.nan
    return 2.0 * math.sqrt(area / math.pi) * k


def fit_statistics(samples: Sequence[Sample], params: DetectorParams) -> DetectorParams:
    """Step 2: head diameter range (m) and pale-ratio range from the labelled heads."""
    diam_m = []
    for s in samples:
        for p in s.labels:
            d = p.diameter_px if math.isfinite(p.diameter_px) else _blob_diameter_px(
                s, p, params)
            if math.isfinite(d):
                gsd = float(s.setup.metres_per_pixel(np.array([[p.u, p.v]]),
                                                     params.head_height_m)[0])
                diam_m.append(d * gsd)
    out = params
    if len(diam_m) >= 2:
        lo, hi = np.quantile(diam_m, [0.05, 0.95])
        out = _valid(out, head_diameter_min_m=round(float(max(0.01, 0.85 * lo)), 4),
                     head_diameter_max_m=round(float(min(2.0, 1.15 * hi)), 4)) or out
    ball = _pixel_sets(samples, out).ball
    pale = np.concatenate([b[:, 0] for b in ball]) if ball else np.zeros(0)
    if len(pale) >= 10:
        lo, hi = np.quantile(pale, [0.02, 0.98])
        out = _valid(out, pale_ratio_min=round(float(max(0.0, lo - 0.05)), 4),
                     pale_ratio_max=round(float(min(3.0, max(0.5, hi + 0.05))), 4)) or out
    return out


# ------------------------------------------------------------------- step 3: the search


def _valid(params: DetectorParams, **changes: Any) -> DetectorParams | None:
    """``params`` with ``changes`` if every value is in its declared range and the mins do
    not exceed their maxima; None otherwise."""
    flat = to_flat(dataclasses.replace(params, **changes), "detector")
    try:
        return build(DetectorParams, flat, "detector")
    except ParamError:
        return None


def _scaled(f: float) -> Callable[[DetectorParams], dict[str, Any]]:
    return lambda p: {"head_diameter_min_m": p.head_diameter_min_m * f,
                      "head_diameter_max_m": p.head_diameter_max_m * f}


def _spread(f: float) -> Callable[[DetectorParams], dict[str, Any]]:
    return lambda p: {"head_diameter_min_m": p.head_diameter_min_m / f,
                      "head_diameter_max_m": p.head_diameter_max_m * f}


def _shift(lo: str, hi: str, d: float) -> Callable[[DetectorParams], dict[str, Any]]:
    return lambda p: {lo: getattr(p, lo) + d, hi: getattr(p, hi) + d}


def _add(name: str, d: float) -> Callable[[DetectorParams], dict[str, Any]]:
    return lambda p: {name: getattr(p, name) + d}


def _set(name: str, value: Any) -> Callable[[DetectorParams], dict[str, Any]]:
    return lambda p: {name: value}


MOVES: list[tuple[str, list[Callable[[DetectorParams], dict[str, Any]]]]] = [
    ("head size", [_scaled(f) for f in (0.5, 0.6, 0.7, 0.8, 0.9, 1.12, 1.25, 1.4, 1.6, 2.0)]),
    ("head size spread", [_spread(f) for f in (0.85, 1.15, 1.3)]),
    ("ball_fraction_min", [_set("ball_fraction_min", v) for v in (0.2, 0.25, 0.3, 0.4, 0.45)]),
    ("ball_fraction_max", [_set("ball_fraction_max", v) for v in (0.55, 0.6, 0.8, 0.9)]),
    ("ball_score clamps", [_shift("ball_score_min", "ball_score_max", d)
                           for d in (-0.3, -0.2, -0.1, -0.05, 0.05, 0.1, 0.2)]),
    ("ball_score_hysteresis", [_set("ball_score_hysteresis", v) for v in (0.1, 0.2, 0.45)]),
    ("pale_ratio_min", [_add("pale_ratio_min", d) for d in (-0.1, -0.05, 0.05)]),
    ("pale_ratio_max", [_add("pale_ratio_max", d) for d in (-0.05, 0.05, 0.15)]),
    ("vegetation clamps", [_shift("vegetation_threshold_min", "vegetation_threshold_max", d)
                           for d in (-0.03, 0.03, 0.06)]),
    ("min_circularity", [_set("min_circularity", v) for v in (0.65, 0.72, 0.86)]),
    ("min_solidity", [_set("min_solidity", v) for v in (0.75, 0.8, 0.9)]),
    ("max_elongation", [_set("max_elongation", v) for v in (1.4, 1.8, 2.0)]),
    ("min_leaf_ring", [_set("min_leaf_ring", v) for v in (0.35, 0.45, 0.75)]),
    ("min_confidence", [_set("min_confidence", v) for v in (0.2, 0.4, 0.5)]),
    ("rosette_fallback", [lambda p: {"rosette_fallback": not p.rosette_fallback}]),
    ("blanched_ratio_min", [_set("blanched_ratio_min", v) for v in (0.0, 0.05, 0.08, 0.12)]),
    ("weak_ball_core_share", [_set("weak_ball_core_share", v) for v in (0.5, 0.7, 0.9)]),
    ("stage_ratio_min", [_set("stage_ratio_min", v) for v in (0.0, 0.35, 0.55)]),
    ("plant_centre_offset_max", [_set("plant_centre_offset_max", v) for v in (0.15, 0.4, 1.0)]),
    ("rosette_max_cover", [_set("rosette_max_cover", v) for v in (0.2, 0.5, 1.0)]),
]
"""The coordinate-descent moves: per parameter (or pair), the candidate changes tried."""


@dataclass(frozen=True)
class FitResult:
    """The fitted parameters, F1 on the fit photos before (the start parameters) and after,
    the evaluations spent, the wall time (s) and what each step did."""

    params: DetectorParams
    before: Summary
    after: Summary
    evaluations: int
    seconds: float
    steps: list[str]


def fit(samples: Sequence[Sample], start: DetectorParams | None = None,
        match_radius_px: float | None = None, max_evals: int = 160, passes: int = 2
        ) -> FitResult:
    """Fit detector parameters to labelled samples (see the module docstring). Raises
    ValueError when the samples hold no labelled head."""
    if sum(len(s.labels) for s in samples) < 1:
        raise ValueError("no labelled head in the fit images; label at least one head centre")
    t0 = time.perf_counter()
    start = start or DetectorParams()
    evals = 0

    def f1(p: DetectorParams) -> tuple[float, Summary]:
        nonlocal evals
        evals += 1
        summary = evaluate(samples, p, match_radius_px)
        return summary.f1, summary

    base_f1, before = f1(start)
    steps = [f"start: F1 {base_f1:.3f}"]
    best, best_f1, best_sum = start, base_f1, before
    init = fit_weights(samples, start) or start
    init = fit_statistics(samples, init)
    init_f1, init_sum = f1(init)
    steps.append(f"weights {init.ball_score_weights} and statistics: F1 {init_f1:.3f}")
    if init_f1 > best_f1:
        best, best_f1, best_sum = init, init_f1, init_sum
    for _ in range(passes):
        improved = False
        for name, moves in MOVES:
            for move in moves:
                if evals >= max_evals or best_f1 >= 1.0:
                    break
                cand = _valid(best, **move(best))
                if cand is None or cand == best:
                    continue
                score, summary = f1(cand)
                if score > best_f1 + 1e-9:
                    best, best_f1, best_sum = cand, score, summary
                    steps.append(f"{name}: F1 {score:.3f}")
                    improved = True
        if not improved:
            break
    return FitResult(best, before, best_sum, evals, time.perf_counter() - t0, steps)


# ------------------------------------------------------------------- the params file


def _plain(value: Any) -> Any:
    """A YAML-safe built-in (numpy numbers become floats)."""
    if isinstance(value, bool) or isinstance(value, (int, str)):
        return value
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return float(value)


def params_document(camera: CameraModel, params: DetectorParams) -> dict[str, Any]:
    """A complete camera params file (the ``config/camera.yaml`` layout) as a mapping: the
    calibration's intrinsics written out (no ``calibration_file``, so the file stands alone),
    its mounting and ``params``."""
    intr = dataclasses.replace(camera.intrinsics, calibration_file="")
    groups = {"intrinsics": intr, "mounting": camera.mounting, "detector": params}
    return {"camera_node": {"ros__parameters": {
        g: {k: _plain(v) for k, v in to_flat(obj).items()} for g, obj in groups.items()}}}
