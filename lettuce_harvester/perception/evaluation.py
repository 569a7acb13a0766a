"""Detections against labelled head centres: recall, precision, F1 and centre error.

Matching is greedy by distance: every (detection, label) pair closer than the label's match
radius, nearest first, pairs two unmatched ones. The match radius of a label is, in order:
``match_radius_px`` when given (``--match-radius-px``); half the labelled head diameter when
the label has one; else a quarter of the nominal head diameter (0.225 m, so ~5.6 cm: about a
head ball's radius) in pixels at the image centre, from the calibration or the scale hint
(35 px for the default 640x480 camera). A matched detection is a true positive, an unmatched
one a false positive, an unmatched label a miss. Centre errors are in pixels, and in
millimetres on the ground when the image has a calibration (``camera`` given).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .labels import LabelPoint


@dataclass(frozen=True)
class ImageScore:
    """One image's matching: counts and the centre errors of the matched pairs (px, mm)."""

    image: str
    labelled: int
    detected: int
    matched: int
    errors_px: tuple[float, ...] = ()
    errors_mm: tuple[float, ...] | None = None
    match_radius_px: float = math.nan

    @property
    def recall(self) -> float:
        """Matched / labelled (1 when nothing is labelled)."""
        return self.matched / self.labelled if self.labelled else 1.0

    @property
    def precision(self) -> float:
        """Matched / detected (1 when nothing is detected)."""
        return self.matched / self.detected if self.detected else 1.0


def f1_score(labelled: int, detected: int, matched: int) -> float:
    """2 TP / (2 TP + FP + FN); 1 when there is nothing to find and nothing found."""
    denom = labelled + detected
    return 2.0 * matched / denom if denom else 1.0


def _quantile(values: Sequence[float], q: float) -> float | None:
    return float(np.quantile(np.asarray(values), q)) if len(values) else None


@dataclass(frozen=True)
class Summary:
    """Scores over several images (pooled counts and errors)."""

    images: list[ImageScore] = field(default_factory=list)

    @property
    def labelled(self) -> int:
        return sum(s.labelled for s in self.images)

    @property
    def detected(self) -> int:
        return sum(s.detected for s in self.images)

    @property
    def matched(self) -> int:
        return sum(s.matched for s in self.images)

    @property
    def recall(self) -> float:
        return self.matched / self.labelled if self.labelled else 1.0

    @property
    def precision(self) -> float:
        return self.matched / self.detected if self.detected else 1.0

    @property
    def f1(self) -> float:
        return f1_score(self.labelled, self.detected, self.matched)

    def errors_px(self) -> list[float]:
        return [e for s in self.images for e in s.errors_px]

    def errors_mm(self) -> list[float] | None:
        """Pooled ground errors, or None when any image had no calibration."""
        if any(s.errors_mm is None for s in self.images):
            return None
        return [e for s in self.images for e in (s.errors_mm or ())]


def match(detections: np.ndarray, labels: np.ndarray, radii: np.ndarray
          ) -> list[tuple[int, int, float]]:
    """Greedy nearest-first matching of detections (n, 2) to labels (m, 2) within each
    label's radius (m,), px: a list of (detection index, label index, distance px)."""
    d = np.asarray(detections, dtype=float).reshape(-1, 2)
    g = np.asarray(labels, dtype=float).reshape(-1, 2)
    if not len(d) or not len(g):
        return []
    dist = np.hypot(d[:, None, 0] - g[None, :, 0], d[:, None, 1] - g[None, :, 1])
    ii, jj = np.nonzero(dist <= np.asarray(radii, dtype=float)[None, :])
    order = np.argsort(dist[ii, jj], kind="stable")
    used_d: set[int] = set()
    used_g: set[int] = set()
    out = []
    for k in order:
        i, j = int(ii[k]), int(jj[k])
        if i in used_d or j in used_g:
            continue
        used_d.add(i)
        used_g.add(j)
        out.append((i, j, float(dist[i, j])))
    return out


def score_image(image: str, detections_uv: np.ndarray, labels: Sequence[LabelPoint],
                default_radius_px: float, match_radius_px: float | None = None,
                camera: Any = None, plane_z: float = 0.0,
                size: tuple[int, int] | None = None) -> ImageScore:
    """Score one image's detections (pixel centres (n, 2)) against its labels; ``camera`` (a
    CameraModel for this image's size) adds the ground error in mm. With the image's
    ``size`` (width, height px), a detection whose centre lies outside the image and that
    matches no label counts neither way: a head cut by the border with its centre outside
    (the detector reports those down to ``border_min_visible``) cannot be labelled by a
    point in the photo."""
    g = np.array([[p.u, p.v] for p in labels], dtype=float).reshape(-1, 2)
    if match_radius_px is not None:
        radii = np.full(len(g), float(match_radius_px))
    else:
        radii = np.array([0.5 * p.diameter_px if math.isfinite(p.diameter_px)
                          else default_radius_px for p in labels], dtype=float)
    d = np.asarray(detections_uv, dtype=float).reshape(-1, 2)
    pairs = match(d, g, radii)
    err_px = tuple(dist for _, _, dist in pairs)
    err_mm: tuple[float, ...] | None = None
    if camera is not None:
        if pairs:
            a = camera.pixel_to_ground(d[[i for i, _, _ in pairs]], plane_z)
            b = camera.pixel_to_ground(g[[j for _, j, _ in pairs]], plane_z)
            err_mm = tuple(float(v) for v in 1000.0 * np.hypot(*(a - b).T))
        else:
            err_mm = ()
    radius = float(match_radius_px) if match_radius_px is not None else float(
        np.median(radii)) if len(radii) else float(default_radius_px)
    detected = len(d)
    if size is not None and len(d):
        w, h = size
        outside = ~((d[:, 0] >= -0.5) & (d[:, 0] <= w - 0.5)
                    & (d[:, 1] >= -0.5) & (d[:, 1] <= h - 0.5))
        matched_d = {i for i, _, _ in pairs}
        detected -= sum(1 for i in np.flatnonzero(outside) if int(i) not in matched_d)
    return ImageScore(image, len(g), detected, len(pairs), err_px, err_mm, radius)


def _stats(values: Sequence[float] | None) -> dict[str, float | None]:
    if values is None:
        return {"median": None, "p90": None}
    med, p90 = _quantile(values, 0.5), _quantile(values, 0.9)
    return {"median": None if med is None else round(med, 2),
            "p90": None if p90 is None else round(p90, 2)}


def score_dict(s: ImageScore | Summary) -> dict[str, Any]:
    """JSON-friendly scores: counts, recall, precision, F1, centre error median / p90."""
    if isinstance(s, ImageScore):
        errs_px, errs_mm = list(s.errors_px), s.errors_mm
        f1 = f1_score(s.labelled, s.detected, s.matched)
        head: dict[str, Any] = {"image": s.image, "match_radius_px": round(s.match_radius_px, 1)}
    else:
        errs_px, errs_mm, f1 = s.errors_px(), s.errors_mm(), s.f1
        head = {"images": len(s.images)}
    return {**head, "labelled": s.labelled, "detected": s.detected, "matched": s.matched,
            "recall": round(s.recall, 4), "precision": round(s.precision, 4),
            "f1": round(f1, 4), "centre_error_px": _stats(errs_px),
            "centre_error_mm": _stats(errs_mm)}


def format_table(summary: Summary) -> str:
    """The scores as a text table, one row per image and one overall."""
    rows = [score_dict(s) for s in summary.images] + [dict(score_dict(summary), image="overall")]

    def num(v: float | None, fmt: str) -> str:
        return "-" if v is None else format(v, fmt)

    lines = [f"{'image':<28} {'labels':>6} {'found':>6} {'match':>6} {'recall':>7} "
             f"{'prec':>6} {'F1':>6} {'err px p50/p90':>15} {'err mm p50/p90':>15}"]
    for r in rows:
        ep, em = r["centre_error_px"], r["centre_error_mm"]
        lines.append(f"{str(r['image'])[-28:]:<28} {r['labelled']:6d} {r['detected']:6d} "
                     f"{r['matched']:6d} {r['recall']:7.3f} {r['precision']:6.3f} "
                     f"{r['f1']:6.3f} "
                     f"{num(ep['median'], '.1f') + '/' + num(ep['p90'], '.1f'):>15} "
                     f"{num(em['median'], '.1f') + '/' + num(em['p90'], '.1f'):>15}")
    return "\n".join(lines)
