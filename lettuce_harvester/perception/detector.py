"""Lettuce head detection: pixels -> head centres on the ground in the vehicle frame.

Pipeline (on a copy downscaled to ``work_width_px``, INTER_AREA, to keep it within a few ms):

0. illumination: the frame is divided by its local illumination (``illumination.py``: the
   median of the brightest channel over 4 ball radii, which keeps a hard shadow's edge), so
   exposure, vignetting and shadows do not move the thresholds below;
1. vegetation: normalized excess green (float, clipped) > Otsu threshold, or green the
   smallest channel (anthocyanin: red varieties), opening/closing;
2. head balls: the compact head is paler (higher r/g), less saturated and smoother (low local
   contrast) than the wrapper leaves around it; ``ball_score`` combines the three (a linear
   discriminant), thresholded by Otsu over the vegetation (clamped), grown by hysteresis,
   opened to detach glints and midribs; only inside plants (vegetation with enclosed holes,
   a ball-sized hole cut by the image border included, and for ball colour the convex hull
   of a plant-sized blob: leaves that only half surround their ball); a neutral (whitish or
   clipped) pixel brighter than its surroundings counts as ball colour where enclosed;
   optionally (``blanched_ratio_min``, off by default) a vegetation pixel redder in r/g than
   the leaves around it (about a plant) by that much and brighter than them is a ball pixel
   too, whatever its saturation or crinkle (a blanched heart: yellow, cream);
3. splitting: components with more than one distance-transform peak are split (each pixel to
   the inscribed disc it lies deepest in: the distance-transform watershed for touching
   discs); a split part's centre comes from a circle fit to its share of the outline;
4. checks: equivalent radius on the ground (via the camera's metres per pixel at the blob)
   against the expected ball size, hull circularity, solidity, elongation (judged on the
   ground for an oblique camera, ``oblique.py``), vegetation around the ball; this rejects
   weeds, stones, straw, glints and midribs. A ball cut by the image border is measured by a
   circle fitted to its visible arc (``border.py``) and reported, flagged ``at_border``,
   when at least ``border_min_visible`` of it is in the image (below half, when its centre
   may lie outside the image, it needs ``border_min_confidence``: a standing head's ball leans
   out of the image by parallax, so a head half in the frame can show a third of its ball;
   a ball-less plant cut by the border must show half of itself). A whole blob failing the
   shape checks (the lit cap of a ball shaded on one side) is replaced by the circle around
   it that best follows an image edge (the ball's outline: ``border.rim_circle``), when that
   edge is strong against the texture around it (``rim_min_contrast``), or, too elongated
   for a whole ball, by the circle through the outer part of its outline (a wrapper leaf
   over its edge: ``border.measure_occluded``); the other checks then apply to that circle.
   A blob too large for a ball (pale inner wrapper leaves joined to it in soft light) is
   replaced by its palest parts (Otsu's threshold of the ball score over the blob).
   A candidate darker than the leaf pixels around it is refused (soil seen through a canopy
   gap: a ball is paler, so brighter, than its own leaves), and, optionally
   (``weak_ball_core_share``, off by default), so is one the ball score found less than that
   share of (mostly blanched-heart or hysteresis pixels) whose plant does not reach the
   smallest plant's radius from its centre (a sunlit patch near a plant's edge, a yellowing
   weed leaf on soil); one head per plant: a smaller
   candidate nearer to a larger one than two plants can be (``plant_overlap_max``), or
   smaller than ``stage_ratio_min`` of it within its largest plant (ball radius /
   ``ball_fraction_min``: one planting is of one growth stage), or a second one in a
   single-plant blob on open soil within the larger ball's largest plant, is a wrapper
   leaf; so is a ball whose disc stays more than ``plant_centre_offset_max`` of its plant's
   radius from the centre of a plant standing alone (a round, solid vegetation blob of a
   plant's size inside the image, at any canopy cover): a head sits at the centre of its
   rosette, and a plant left without a head by this gets one at its centroid;
5. open-soil fallback: a round vegetation blob from ``young_head_diameter_min_m`` up without
   an accepted ball (a young head whose ball is hidden), outlined by soil, in a frame that is
   mostly soil, gives a head at its centre, with a lower confidence; below heading size it
   must be as round and solid as a ball (weeds' lobes are not); one cut by the image border
   is measured by the circle of its visible arc, like a cut ball;
6. centre by image moments, the ray through it intersected with the plane of the heads,
   ``z = head_height_m`` above the ground (set by the growth stage), giving the ground point
   below the head: a head seen near the image edge is displaced outwards by parallax
   (h / H times its distance from the nadir for a camera H above the ground), which a
   flat-ground projection would keep as error. Sizes use the same plane. Calibration-free
   (``scale=`` without a camera model, ``pixel_scale.py``): sizes come from the scale hint
   and there is no projection (x, y, radius NaN; pixel centre and ``radius_px`` only);
   steps 0-5, the border cut included, are the same.

Works the same on open soil and under a closed canopy, because step 2 never needs soil.
Bad input (wrong encoding or dtype, unexpected size, empty, black, saturated, NaN) returns no
heads and logs a counted, rate-limited warning; ``detect`` never raises.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Generic, NamedTuple, TypeVar

import cv2
import numpy as np

from ..params import ParamError, build, check_known, config_dir, load_params_file, param
from .border import (
    fill_border_holes,
    fit_circle,
    measure_cut,
    measure_occluded,
    rim_circle,
    roundness_of_ellipse,
)
from .camera_model import (
    CAMERA_GROUPS,
    NODE_NAME,
    CameraModel,
    GroundSamplingGrid,
    camera_model_from_flat,
)
from .illumination import REFERENCE_LEVEL, neutral_bright, normalise_illumination
from .oblique import anisotropy, ground_elongation, ground_jacobian, ground_perimeter, shape_map
from .pixel_scale import PixelScale
from .segmentation import (
    Planes,
    components_at,
    disc_share,
    disk,
    excess_green,
    fill_holes,
    fill_hulls,
    green_minimum_mask,
    local_contrast,
    open_close,
    threshold_clamped,
)

LOG = logging.getLogger(__name__)

ENCODINGS = {"bgr8": (3, False), "rgb8": (3, True), "bgra8": (4, False), "rgba8": (4, True)}
"""Accepted sensor_msgs/Image encodings: channel count and whether red comes first."""


BALL_SCORE_WEIGHTS = (0.6, -1.0, -0.35)
"""Weights of r/g, saturation and ln(local contrast + 0.01) in the ball score: a linear
discriminant between head-ball and wrapper-leaf pixels, fitted on rendered frames (all
exposures, shadows, noise levels) and rounded. Balls score about 1.35, leaves about 0.5.
The default of the parameter ``detector.ball_score_weights`` (``detect-fit`` refits them)."""


def work_copy(image: np.ndarray, work_width_px: int) -> tuple[np.ndarray, float, float]:
    """The detector's working copy of an image: downscaled to ``work_width_px`` (INTER_AREA,
    aspect kept, never upscaled), and the input px per work px along x and y."""
    h, w = image.shape[:2]
    scale = min(1.0, work_width_px / w)
    sw, sh = max(1, round(w * scale)), max(1, round(h * scale))
    small = image if (sw, sh) == (w, h) else cv2.resize(image, (sw, sh),
                                                        interpolation=cv2.INTER_AREA)
    return small, w / sw, h / sh


def ball_features(small: np.ndarray, planes: Planes | None = None
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Two of the ball score's per-pixel features of a BGR uint8 image (float32): saturation
    (max - min) / (max + 8) and texture ln(5x5 local contrast + 0.01). ``planes``: the
    image's ``Planes`` if made already."""
    p = planes if planes is not None else Planes.of(small)
    sat = cv2.divide(p.hi - p.lo, p.hi + np.float32(8.0))
    return sat, cv2.log(local_contrast(p.gray, 2) + np.float32(0.01))


def ball_score(small: np.ndarray, pale: np.ndarray,
               weights: tuple[float, float, float] | list[float] = BALL_SCORE_WEIGHTS,
               planes: Planes | None = None) -> np.ndarray:
    """Per-pixel head-ball score of a BGR uint8 image, given ``pale`` = r / (g + 8) (float32):
    paler (higher r/g), less saturated and smoother (low 5x5 local contrast) score higher.
    ``weights``: of r/g, saturation and ln(local contrast + 0.01); ``planes`` as in
    ``ball_features``."""
    sat, texture = ball_features(small, planes)
    wp, ws, wt = (float(w) for w in weights)
    return cv2.addWeighted(cv2.addWeighted(pale, wp, sat, ws, 0.0), 1.0, texture, wt, 0.0)


RIM_SIGMA_PX = 1.5
"""Gaussian smoothing (work-scale px) of the gray image before its gradients are taken for
the rim search: the leaf texture's fine edges average out, the ball's outline does not."""

_RING_COS = np.cos(np.linspace(0.0, 2 * np.pi, 32, endpoint=False))
_RING_SIN = np.sin(np.linspace(0.0, 2 * np.pi, 32, endpoint=False))
"""The 32 directions of ``LettuceDetector._ring_fraction``'s circle."""
_grid = np.linspace(-1.0, 1.0, 7)
_INNER = np.stack(np.meshgrid(_grid, _grid), axis=-1).reshape(-1, 2)
_INNER = _INNER[np.hypot(_INNER[:, 0], _INNER[:, 1]) <= 1.0]
_INNER_U, _INNER_V = _INNER[:, 0].copy(), _INNER[:, 1].copy()
"""Sample points of the unit disc (29), for the mean brightness inside a ball."""
del _grid, _INNER

CLIPPED = 250
"""A channel at or above this (0..255, work copy before illumination normalisation) is
clipped by the sensor: that pixel's r/g is not its colour's (``LettuceDetector._blanched``
ignores it; a clipped pixel averaged with darker ones by the downscaling may fall below)."""

BLANCHED_WINDOW = 8.0
"""Side of the box (in smallest ball radii) over which the leaves' mean r/g and brightness are
taken for ``LettuceDetector._blanched``: about one plant."""

BLANCHED_DOWNSCALE = 4
"""Those means are taken on a copy of the work image this many times smaller per side."""

PLANT_SOLIDITY_MIN = 0.7
"""Smallest area / convex-hull area of a plant's vegetation blob, for the rosette fallback and
the plant-centre rule: lobed frame leaves leave bays; two plants grown together are told by
their elongation."""

TILTED_GSD_RATIO = 1.1
"""A camera whose coarsest ground sampling in the frame is this many times the centre's is
tilted (about 7 deg from straight down): the plant-centre rule is off, because parallax then
moves head tops off their plants' centres by more than in a straight-down view."""

PALER_CORE_ROUNDS = 3
"""How many times a ball-mask blob too large for a ball is split at Otsu's threshold of its
ball score (``LettuceDetector._paler_core``)."""

_LINE_T = np.linspace(0.0, 1.0, 16)
"""The 16 sample fractions along the segment between two peaks in ``LettuceDetector._peaks``."""

_DISKS: dict[int, np.ndarray] = {}


def _disk(radius_px: int) -> np.ndarray:
    """``segmentation.disk(radius_px)``, made once per radius (read-only use only)."""
    kernel = _DISKS.get(radius_px)
    if kernel is None:
        kernel = _DISKS[radius_px] = disk(radius_px)
    return kernel


def _u8(mask: np.ndarray) -> np.ndarray:
    """A bool mask as the uint8 0/255 mask OpenCV's morphology takes (no copy of the bools)."""
    return mask.view(np.uint8) * np.uint8(255)


def plant_depth_px(plants: np.ndarray) -> np.ndarray:
    """Distance (px, float32) from each pixel of the uint8 plant mask to the nearest pixel
    outside it (soil), 0 outside. The image border is not soil (a plant cut by it reaches
    beyond it): OpenCV's distance transform measures to zero pixels of the image only."""
    return cv2.distanceTransform(plants, cv2.DIST_L2, 5)


T = TypeVar("T")


class _Lazy(Generic[T]):
    """A value made on first ``get()`` (a per-frame map only some frames need)."""

    def __init__(self, make: Callable[[], T]) -> None:
        self._make = make
        self._value: T | None = None

    def get(self) -> T:
        if self._value is None:
            self._value = self._make()
        return self._value


def moment_elongation(m: Mapping[str, float]) -> float:
    """Major / minor axis ratio of a region from its image moments (``cv2.moments``); inf for
    a region without width."""
    common = math.sqrt(max(0.0, (m["mu20"] - m["mu02"]) ** 2 + 4.0 * m["mu11"] ** 2))
    lam1 = 0.5 * (m["mu20"] + m["mu02"] + common)
    lam2 = 0.5 * (m["mu20"] + m["mu02"] - common)
    return math.sqrt(lam1 / lam2) if lam2 > 1e-9 else float("inf")


def _solidity(blob: np.ndarray, area: float) -> float:
    """Solidity of a component (uint8 mask cropped to it, ``area`` px): area / convex-hull
    area, at most 1; 0 for a degenerate hull."""
    contours, _ = cv2.findContours(blob, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    hull = cv2.contourArea(cv2.convexHull(max(contours, key=cv2.contourArea)))
    return min(1.0, area / hull) if hull > 0 else 0.0


def one_head_per_plant(balls: list[tuple[float, float, float]], ball_fraction_max: float,
                       overlap_max: float) -> list[int]:
    """Indices (ascending) of the ball candidates (u, v, radius; px) that are heads of their own
    plant. Two real heads' plants, each of radius >= ball radius / ``ball_fraction_max``,
    overlap by at most ``overlap_max`` of the sum of their radii, so two centres nearer than
    (1 - overlap_max) (r_i + r_j) / ball_fraction_max are on one plant, whose ball is the
    larger: the smaller pale patch is a wrapper leaf (or a piece of the same ball)."""
    factor = (1.0 - overlap_max) / ball_fraction_max
    kept: list[int] = []
    for k in sorted(range(len(balls)), key=lambda i: -balls[i][2]):
        u, v, r = balls[k]
        if all(math.hypot(u - balls[j][0], v - balls[j][1]) >= factor * (r + balls[j][2])
               for j in kept):
            kept.append(k)
    return sorted(kept)


def one_stage_per_plant(balls: list[tuple[float, float, float]], ball_fraction_min: float,
                        stage_ratio_min: float) -> list[int]:
    """Indices (ascending) of the ball candidates (u, v, radius; px) kept because heads of one
    planting are of one growth stage: largest first, a candidate smaller than
    ``stage_ratio_min`` times a kept ball and within that ball's largest plant (its radius /
    ``ball_fraction_min``) is a wrapper leaf of it (0 = keep all)."""
    kept: list[int] = []
    for k in sorted(range(len(balls)), key=lambda i: -balls[i][2]):
        u, v, r = balls[k]
        if not any(r < stage_ratio_min * balls[j][2]
                   and math.hypot(u - balls[j][0], v - balls[j][1])
                   < balls[j][2] / ball_fraction_min for j in kept):
            kept.append(k)
    return sorted(kept)


@dataclass(frozen=True)
class DetectorParams:
    """Thresholds of the head detector (units in each description)."""

    work_width_px: int = param(320, "processing width, px: the input is downscaled (INTER_AREA, "
                               "aspect kept, never upscaled) to this width", 32, 4096)
    vegetation_threshold_min: float = param(0.05, "lower clamp of the Otsu threshold on "
                                            "normalized ExG (2g-r-b)/(r+g+b), unitless",
                                            -0.5, 1.0)
    vegetation_threshold_max: float = param(0.14, "upper clamp of the Otsu threshold on "
                                            "normalized ExG, unitless", -0.5, 1.0)
    anthocyanin_threshold: float = param(0.04, "(min(r, b) - g) / (r + g + b) above which a "
                                         "pixel is red or purple leaf (anthocyanin absorbs "
                                         "green; soil, straw and stones have b < g); 1 = off",
                                         0.0, 1.0)
    ball_score_min: float = param(0.90, "lower clamp of the Otsu threshold on the ball score "
                                  "(see BALL_SCORE_WEIGHTS), unitless", -5.0, 5.0)
    ball_score_max: float = param(1.10, "upper clamp of the ball-score threshold", -5.0, 5.0)
    ball_score_weights: list[float] = param(list(BALL_SCORE_WEIGHTS), "weights of r/g, "
                                            "saturation and ln(local contrast + 0.01) in the "
                                            "ball score, unitless", -10.0, 10.0, length=3)
    ball_score_hysteresis: float = param(0.30, "ball pixels found above the threshold grow into "
                                         "neighbours scoring down to threshold minus this",
                                         0.0, 2.0)
    pale_ratio_min: float = param(0.55, "r/g below this is dark-green leaf, not ball",
                                  0.0, 3.0)
    pale_ratio_max: float = param(1.08, "r/g above this is soil, straw or stones, not a ball",
                                  0.5, 3.0)
    head_diameter_min_m: float = param(0.15, "smallest expected head (rosette) diameter, m",
                                       0.01, 1.0)
    head_diameter_max_m: float = param(0.30, "largest expected head (rosette) diameter, m",
                                       0.01, 2.0)
    ball_fraction_min: float = param(0.33, "smallest head-ball diameter / head diameter",
                                     0.05, 1.0)
    ball_fraction_max: float = param(0.70, "largest head-ball diameter / head diameter",
                                     0.05, 1.0)
    min_circularity: float = param(0.80, "smallest 4 pi area / perimeter^2 of a ball's convex "
                                   "hull", 0.0, 1.0)
    min_solidity: float = param(0.85, "smallest area / convex-hull area of a ball", 0.0, 1.0)
    max_elongation: float = param(1.6, "largest major/minor axis ratio of a ball (as seen: "
                                  "a lit cap or a leaf over its edge elongates it)", 1.0, 10.0)
    min_leaf_ring: float = param(0.6, "smallest vegetation fraction in the ring around a ball",
                                 0.0, 1.0)
    plant_overlap_max: float = param(0.2, "one head per plant: two heads' plants (radius = "
                                     "ball radius / ball_fraction_max at most) overlap by at "
                                     "most this share of the sum of their radii, so a ball "
                                     "candidate nearer to a larger one lies on that head's "
                                     "wrapper leaves and is dropped; 1 = off", 0.0, 1.0)
    stage_ratio_min: float = param(0.45, "heads of one planting are of one growth stage: a "
                                   "ball candidate whose radius is below this share of a "
                                   "larger ball's, within that ball's largest plant (its "
                                   "radius / ball_fraction_min), is a wrapper leaf of it; 0 = "
                                   "off", 0.0, 1.0)
    plant_centre_offset_max: float = param(0.25, "a head sits at the centre of its rosette: "
                                           "a ball whose edge is farther than this share "
                                           "of the radius of its plant, standing alone on "
                                           "soil, from that plant's centre is a wrapper-leaf "
                                           "patch and is dropped, and a plant left without a "
                                           "head gets one at its centroid (with "
                                           "rosette_fallback); not for a tilted camera; 1 = "
                                           "off", 0.0, 1.0)
    blanched_ratio_min: float = param(0.0, "a vegetation pixel whose r / (g + 8) is more "
                                      "than this above the mean of the leaves around it "
                                      "(about a plant) and that is brighter than they are "
                                      "is a ball pixel (a blanched heart, whatever its "
                                      "saturation or texture: yellow and cream hearts; "
                                      "with it, try weak_ball_core_share 0.7); 0 = off "
                                      "(the default; detect-fit tries 0.05-0.12)", 0.0, 1.0)
    weak_ball_core_share: float = param(0.0, "a ball candidate whose disc holds less than "
                                        "this share of pixels the ball score found (made "
                                        "mostly of blanched-heart pixels or grown by the "
                                        "hysteresis: a pale leaf patch, a weed leaf, a "
                                        "glint) must lie inside its plant: the plant "
                                        "reaches the smallest plant's radius (ball radius "
                                        "/ ball_fraction_max) from its centre all round; "
                                        "applies with the blanched route off too; 0 = off "
                                        "(the default; detect-fit tries 0.5-0.9)", 0.0, 1.0)
    border_margin_px: int = param(2, "balls closer than this to the image border (work-scale "
                                  "px) are cut by it (see border_min_visible)", 0, 100)
    border_min_visible: float = param(0.3, "a ball cut by the image border is reported (flag "
                                      "at_border, centre and size from a circle fitted to its "
                                      "visible arc) when at least this share of it is inside "
                                      "the image; below 0.5 (its centre may then be outside) "
                                      "it needs border_min_confidence. A head stands up: by "
                                      "parallax its ball leans out of the image, so a head "
                                      "with half its plant in the frame can show a third of "
                                      "its ball (0.3: on the development worlds 13-25 % of "
                                      "the heads at least half in the frame showed less than "
                                      "half their ball); 1 = never", 0.2, 1.0)
    border_min_confidence: float = param(0.5, "the confidence a ball cut by the image "
                                         "border needs when less than half of it is inside "
                                         "(its centre may be outside): a standing head's ball "
                                         "leans out of the image by parallax, so a head half "
                                         "in the frame may show less than half its ball; leaf "
                                         "fragments at the border make such arcs too, at "
                                         "lower confidence; the larger of this and "
                                         "min_confidence applies", 0.0, 1.0)
    occluded_min_visible: float = param(0.7, "a ball too elongated to be one whole (a "
                                        "wrapper leaf over its edge) is measured by the circle "
                                        "through its outline and reported when at least this "
                                        "share of that disc is seen; 1 = never", 0.5, 1.0)
    occluded_min_confidence: float = param(0.6, "the confidence a ball measured as partly "
                                           "hidden by a leaf needs (pale leaf patches make "
                                           "such arcs too, at lower confidence)", 0.0, 1.0)
    rim_min_contrast: float = param(1.0, "a ball blob failing the shape checks (a shaded "
                                    "ball's lit cap) is measured by the circle around it "
                                    "that follows the ball's outline edge (the groove "
                                    "between ball and wrapper leaves) when the mean radial "
                                    "gradient on that circle is at least this many times "
                                    "the mean gradient magnitude around the blob (random "
                                    "texture: 2 / pi = 0.64); 0 = never", 0.0, 10.0)
    rosette_fallback: bool = param(True, "detect head-sized round vegetation blobs that show "
                                   "no ball (open soil only)")
    young_head_diameter_min_m: float = param(0.10, "smallest young (ball-less) head the "
                                             "rosette fallback reports, m: plants before "
                                             "heading are smaller than heading ones",
                                             0.01, 1.0)
    rosette_max_cover: float = param(0.3, "the rosette fallback runs only on open soil: in "
                                     "frames whose vegetation cover exceeds this the crop is "
                                     "heading (heads show balls) and a ball-less round blob is "
                                     "a cluster of leaves", 0.0, 1.0)
    min_confidence: float = param(0.3, "heads below this confidence are dropped", 0.0, 1.0)
    head_height_m: float = param(0.0, "height above the ground of the heads as the camera sees "
                                 "them (the ball's outline), m, set by the growth stage "
                                 "(about 0.05 young, 0.10-0.20 at harvest); head centres "
                                 "are projected onto this plane and sizes measured on it",
                                 0.0, 0.5)
    normalise_illumination: bool = param(True, "divide the frame by its local illumination "
                                         "(median of the brightest channel over 4 largest "
                                         "ball radii) before the colour and texture cues, so "
                                         "exposure, vignetting and shadows do not move the "
                                         "thresholds")
    black_level: float = param(6.0, "mean intensity below which a frame is black, 0..255",
                               0.0, 255.0)
    saturated_fraction: float = param(0.5, "fraction of saturated pixels (all channels >= 250) "
                                      "above which a frame is rejected", 0.0, 1.0)
    warn_interval_s: float = param(5.0, "minimum time between two bad-input warnings of the "
                                   "same kind, s", 0.0, 3600.0)

    def check(self) -> None:
        """Cross-field checks: each min must not exceed its max."""
        pairs = [("vegetation_threshold", self.vegetation_threshold_min,
                  self.vegetation_threshold_max),
                 ("ball_score", self.ball_score_min, self.ball_score_max),
                 ("pale_ratio", self.pale_ratio_min, self.pale_ratio_max),
                 ("head_diameter", self.head_diameter_min_m, self.head_diameter_max_m),
                 ("ball_fraction", self.ball_fraction_min, self.ball_fraction_max)]
        for name, lo, hi in pairs:
            if lo > hi:
                raise ParamError(f"detector.{name} min {lo} must be <= max {hi}")
        if self.young_head_diameter_min_m > self.head_diameter_max_m:
            raise ParamError(f"detector.young_head_diameter_min_m "
                             f"{self.young_head_diameter_min_m} must be <= "
                             f"detector.head_diameter_max_m {self.head_diameter_max_m}")
        w = self.ball_score_weights
        if len(w) != 3 or not all(math.isfinite(float(v)) for v in w):
            raise ParamError(f"detector.ball_score_weights = {list(w)} must be 3 finite numbers")


@dataclass(frozen=True)
class Head:
    """A detected head: pixel centre (u, v) in the input image, ground centre (x, y) in the
    vehicle frame in metres, head-ball radius in metres, confidence in [0, 1], head-ball
    radius in input-image pixels. Without a calibration (pixel-only mode) x, y and radius
    are NaN.

    ``at_border``: the ball is cut by the image border; its centre and radius come from a
    circle fitted to the visible arc, and ``visible_fraction`` is the share of that disc
    inside the image (>= ``detector.border_min_visible``; 1 for heads seen whole). (u, v)
    may lie outside the image, only when ``visible_fraction`` < 0.5.
    """

    u: float
    v: float
    x: float
    y: float
    radius: float
    confidence: float
    radius_px: float = math.nan
    at_border: bool = False
    visible_fraction: float = 1.0

    def to_dict(self) -> dict[str, float | bool | None]:
        """JSON-friendly dict (px, m); NaN (no calibration) becomes None (JSON null)."""
        def num(value: float, digits: int) -> float | None:
            return round(value, digits) if math.isfinite(value) else None

        return {"u": round(self.u, 2), "v": round(self.v, 2), "x": num(self.x, 5),
                "y": num(self.y, 5), "radius": num(self.radius, 5),
                "radius_px": num(self.radius_px, 2), "confidence": round(self.confidence, 3),
                "at_border": bool(self.at_border),
                "visible_fraction": round(self.visible_fraction, 3)}


@dataclass
class DetectionResult:
    """One frame's heads, diagnostic counts and per-stage times (ms).

    ``error`` names the bad-input reason when the frame was refused (then ``heads`` is empty).
    ``canopy_cover`` is the vegetation fraction of the frame (closed canopy when high).
    """

    heads: list[Head] = field(default_factory=list)
    counts: dict[str, int] = field(default_factory=dict)
    times_ms: dict[str, float] = field(default_factory=dict)
    error: str | None = None
    canopy_cover: float = 0.0

    @property
    def ok(self) -> bool:
        """False when the frame was refused as bad input."""
        return self.error is None


class _RateLimitedWarner:
    """Counts bad inputs per reason; logs the first one, then at most one per interval."""

    def __init__(self, interval_s: float, clock: Callable[[], float] = time.monotonic) -> None:
        self.interval_s = interval_s
        self.clock = clock
        self.counts: dict[str, int] = {}
        self._last: dict[str, float] = {}
        self._suppressed: dict[str, int] = {}

    def warn(self, reason: str, detail: str) -> None:
        self.counts[reason] = self.counts.get(reason, 0) + 1
        now = self.clock()
        last = self._last.get(reason)
        if last is not None and now - last < self.interval_s:
            self._suppressed[reason] = self._suppressed.get(reason, 0) + 1
            return
        extra = self._suppressed.pop(reason, 0)
        more = f" ({extra} more since the last warning)" if extra else ""
        LOG.warning("lettuce detector: %s: %s; frame skipped (%d so far)%s", reason, detail,
                    self.counts[reason], more)
        self._last[reason] = now


class BallPixels(NamedTuple):
    """Per-frame ball-mask intermediates (work scale): the ball score (float32), the core
    mask (bool) before the hysteresis grew it into its rim, the part of that core the ball
    score found (bool: without the blanched-heart pixels) and the plants (uint8 0/255:
    vegetation with the holes it encloses and what a plant-sized blob half surrounds)."""

    score: np.ndarray
    core: np.ndarray
    scored: np.ndarray
    plants: np.ndarray


@dataclass(frozen=True)
class _Blob:
    u: float  # work-scale pixel centre
    v: float
    area: float  # work-scale px
    circularity: float  # of the convex hull (ignores notches cut by overlapping leaves)
    solidity: float
    elongation: float  # major / minor axis from second moments
    ring: float
    touches_border: bool  # cut by the border and not measurable as a cut disc
    at_border: bool = False  # cut by the border, measured from its visible arc
    visible: float = 1.0  # share of the ball seen (inside the image, not under a leaf)
    occluded: bool = False  # partly under a leaf, measured from its outline's arc
    outline: np.ndarray | None = field(default=None, compare=False, repr=False)  # image px
    rim: bool = False  # measured by the edge circle around it (a shaded ball's lit cap)


class LettuceDetector:
    """Detects lettuce heads in camera frames; see the module docstring for the pipeline.

    ``camera_model`` must describe the frames passed to ``detect`` (same size); use
    ``CameraModel.scaled`` for resized images. ``scale`` (a scale hint, see
    ``pixel_scale``) sets the size checks in pixels instead of the camera's ground sampling;
    with ``scale`` and no ``camera_model`` the detector is calibration-free: any image size,
    heads in pixels only (x, y, radius NaN).
    """

    def __init__(self, params: DetectorParams | None = None,
                 camera_model: CameraModel | None = None,
                 clock: Callable[[], float] = time.monotonic,
                 *, scale: PixelScale | None = None) -> None:
        self.params = params or DetectorParams()
        self.params.check()
        self.camera: CameraModel | None = camera_model
        if camera_model is None and scale is None:
            self.camera = CameraModel()
        self._scale = scale
        self._warner = _RateLimitedWarner(self.params.warn_interval_s, clock)
        self._work_xy = (1.0, 1.0)  # input px per work px of the frame being processed
        self._oblique = False
        self._tilted = False
        z = self.params.head_height_m
        if scale is not None:  # size checks from the hint, constant over the image
            self._gsd_centre = scale.metres_per_pixel
        if self.camera is None:
            return
        w, h = self.camera.size
        centre = np.array([[0.5 * (w - 1), 0.5 * (h - 1)]])
        gsd = float(self.camera.metres_per_pixel(centre, z)[0])
        if not math.isfinite(gsd) or gsd <= 0.0:
            if scale is not None:
                return
            raise ParamError("camera: the image centre does not look at the ground plane")
        if scale is None:
            self._gsd_centre = gsd
            self._gsd_grid = GroundSamplingGrid.of(self.camera, z)  # for _local_gsd
        # an oblique camera: balls are smaller far away (sizes are checked at each blob's own
        # scale) and foreshortened (shapes are judged on the ground, see oblique.py)
        uu, vv = np.meshgrid(np.linspace(0, w - 1, 9), np.linspace(0, h - 1, 9))
        grid = self.camera.metres_per_pixel(np.column_stack((uu.ravel(), vv.ravel())), z)
        grid = grid[np.isfinite(grid) & (grid > 0)]
        gsd_far = float(np.max(grid)) if len(grid) else gsd
        jac = ground_jacobian(self.camera, centre[0, 0], centre[0, 1], z)
        self._oblique = gsd_far > 1.01 * gsd or anisotropy(jac) > 1.01
        # tilted enough that parallax moves a head's top off its plant's centre by more than
        # in a straight-down view (about 7 deg: the far ground sampling 10 % coarser)
        self._tilted = gsd_far > TILTED_GSD_RATIO * gsd

    @property
    def bad_input_counts(self) -> dict[str, int]:
        """How many frames were refused, per reason."""
        return dict(self._warner.counts)

    # -- input checks -------------------------------------------------------------------

    def _validate(self, image: object, encoding: str) -> tuple[np.ndarray | None, str, str]:
        """(BGR uint8 image or None, reason, detail)."""
        if encoding not in ENCODINGS:
            return None, "encoding", (f"encoding {encoding!r} not supported (use one of "
                                      f"{', '.join(ENCODINGS)})")
        if not isinstance(image, np.ndarray):
            return None, "type", f"expected a numpy array, got {type(image).__name__}"
        if image.size == 0:
            return None, "empty", "empty image"
        if image.dtype != np.uint8:
            if np.issubdtype(image.dtype, np.floating) and np.isnan(image).any():
                return None, "nan", "image contains NaN"
            return None, "dtype", f"{encoding} needs uint8 pixels, got {image.dtype}"
        channels, rgb_first = ENCODINGS[encoding]
        if image.ndim != 3 or image.shape[2] != channels:
            return None, "shape", f"{encoding} needs shape (h, w, {channels}), got {image.shape}"
        w, h = self.camera.size if self.camera is not None else image.shape[1::-1]
        if image.shape[1] != w or image.shape[0] != h:
            return None, "size", (f"image is {image.shape[1]}x{image.shape[0]} px, the camera "
                                  f"model is {w}x{h} (scale it with CameraModel.scaled)")
        if channels == 4:
            image = image[:, :, :3]
        if rgb_first:
            image = image[:, :, ::-1]
        return np.ascontiguousarray(image), "", ""

    def _exposure_problem(self, small: np.ndarray) -> tuple[str, str]:
        p = self.params
        mean = float(np.mean(cv2.mean(small)[:3]))
        if mean < p.black_level:
            return "black", f"mean intensity {mean:.1f} < {p.black_level}"
        saturated = cv2.inRange(small, (250, 250, 250), (255, 255, 255))
        sat = cv2.countNonZero(saturated) / saturated.size
        if sat > p.saturated_fraction:
            return "saturated", f"{100 * sat:.0f}% of pixels saturated"
        return "", ""

    # -- main entry ---------------------------------------------------------------------

    def detect(self, image: np.ndarray, encoding: str = "bgr8") -> DetectionResult:
        """Detect heads in one frame (``encoding`` as in sensor_msgs/Image). Never raises."""
        t0 = time.perf_counter()
        try:
            bgr, reason, detail = self._validate(image, encoding)
            if bgr is None:
                return self._refuse(reason, detail, t0)
            return self._detect(bgr, t0)
        except Exception as exc:
            return self._refuse("internal", f"{type(exc).__name__}: {exc}", t0)

    def _refuse(self, reason: str, detail: str, t0: float) -> DetectionResult:
        self._warner.warn(reason, detail)
        return DetectionResult(error=reason, counts={"heads": 0},
                               times_ms={"total": 1e3 * (time.perf_counter() - t0)})

    def _detect(self, bgr: np.ndarray, t0: float) -> DetectionResult:
        p = self.params
        times: dict[str, float] = {}
        counts: dict[str, int] = {}

        def lap(name: str, start: float) -> float:
            now = time.perf_counter()
            times[name] = 1e3 * (now - start)
            return now

        t = lap("validate", t0)
        small, sx, sy = work_copy(bgr, p.work_width_px)
        t = lap("resize", t)
        reason, detail = self._exposure_problem(small)
        if reason:
            return self._refuse(reason, detail, t0)
        t = lap("exposure", t)

        self._work_xy = (sx, sy)
        gsd = self._gsd_centre * sx  # metres per work-scale pixel (image centre)
        ball_r_min = 0.5 * p.head_diameter_min_m * p.ball_fraction_min / gsd
        ball_r_max = 0.5 * p.head_diameter_max_m * p.ball_fraction_max / gsd
        # a channel at the sensor's limit: that pixel's colour ratios are not its colour's
        clipped = (cv2.max(cv2.max(small[:, :, 0], small[:, :, 1]), small[:, :, 2]) >= CLIPPED
                   if p.blanched_ratio_min > 0.0 else None)
        if p.normalise_illumination:
            small = normalise_illumination(small, 4.0 * ball_r_max)
            t = lap("illumination", t)

        planes = Planes.of(small)
        veg = self._vegetation(small, planes)
        cover = float(np.count_nonzero(veg)) / veg.size
        counts["vegetation_px"] = int(np.count_nonzero(veg))
        t = lap("vegetation", t)

        around = REFERENCE_LEVEL if p.normalise_illumination else None
        balls, pixels = self._ball_mask(small, veg, ball_r_min, around, planes, clipped)
        t = lap("ball_mask", t)

        blobs = self._split_and_measure(balls, veg, ball_r_min, counts)
        t = lap("split", t)

        heads: list[tuple[float, float, float, float]] = []  # u, v (work px), radius px, conf
        cut: list[tuple[bool, float]] = []  # at_border, visible fraction
        # expected sizes at each blob's own ground sampling (a tilted camera's varies)
        local = self._local_gsd([(b.u, b.v) for b in blobs], sx, sy) / gsd
        candidates: list[tuple[_Blob, float]] = []
        plant_depth = _Lazy(lambda: plant_depth_px(pixels.plants))
        for b, f in zip(blobs, local, strict=True):
            if b.outline is not None and b.area > math.pi * (ball_r_max / f) ** 2:
                cores = self._paler_core(b, veg, ball_r_min / f, ball_r_max / f, pixels)
                if cores:  # the blob is replaced by its palest parts
                    counts["paler_core"] = counts.get("paler_core", 0) + len(cores)
                    candidates += [(c, f) for c in cores]
                    continue
            candidates.append((b, f))
        for b, f in candidates:
            if p.rim_min_contrast > 0.0 and self._fails_shape(b):
                rim = self._rim(b, planes.gray, veg, ball_r_max / f)
                if rim is not None:
                    b = rim
                    counts["rim"] = counts.get("rim", 0) + 1
            conf = self._ball_confidence(b, ball_r_min / f, ball_r_max / f, counts)
            if conf > 0.0 and self._darker_than_its_leaves(planes.hi, veg, b):
                counts["rejected_dark"] = counts.get("rejected_dark", 0) + 1
                conf = 0.0
            if conf > 0.0 and not self._inside_its_plant(b, pixels, plant_depth):
                counts["rejected_outside_plant"] = counts.get("rejected_outside_plant", 0) + 1
                conf = 0.0
            if b.at_border or b.occluded:
                conf *= math.sqrt(b.visible)  # less of the head seen, less evidence
            if b.occluded:
                need = p.occluded_min_confidence
            elif b.at_border and b.visible < 0.5:
                need = max(p.min_confidence, p.border_min_confidence)
            else:
                need = p.min_confidence
            if conf >= need:
                heads.append((b.u, b.v, math.sqrt(b.area / math.pi), conf))
                cut.append((b.at_border, b.visible))
                if b.at_border:
                    counts["at_border"] = counts.get("at_border", 0) + 1
        def keep_only(keep: list[int], kind: str = "rejected_same_plant") -> None:
            nonlocal heads, cut  # the others are on another head's plant, or off its centre
            if len(keep) < len(heads):
                counts[kind] = counts.get(kind, 0) + len(heads) - len(keep)
                heads, cut = [heads[k] for k in keep], [cut[k] for k in keep]

        centres: list[tuple[float, float, float, float]] = []
        if heads and p.plant_centre_offset_max < 1.0 and not self._tilted:
            # first, so that an off-centre patch claims no plant in the rules below
            keep, centres = self._centred_on_plant(veg, heads, sx, sy)
            keep_only(keep, "rejected_off_centre")
        if p.plant_overlap_max < 1.0:
            keep_only(one_head_per_plant([(u, v, r) for u, v, r, _ in heads],
                                         p.ball_fraction_max, p.plant_overlap_max))
        if p.stage_ratio_min > 0.0:
            keep_only(one_stage_per_plant([(u, v, r) for u, v, r, _ in heads],
                                          p.ball_fraction_min, p.stage_ratio_min),
                      "rejected_stage")
        if cover <= p.rosette_max_cover and len(heads) > 1:  # open soil: plants apart
            keep_only(self._one_ball_per_plant_blob(veg, heads, gsd))
        counts["balls"] = len(heads)
        if p.rosette_fallback:
            for centre in centres:  # plants whose only candidates were off their centre
                if centre[3] >= p.min_confidence:
                    heads.append(centre)
                    cut.append((False, 1.0))
                    counts["plant_centre"] = counts.get("plant_centre", 0) + 1
            if cover <= p.rosette_max_cover:
                for u, v, r, conf, at_border, visible in self._rosettes(veg, heads, gsd,
                                                                        counts):
                    heads.append((u, v, r, conf))
                    cut.append((at_border, visible))
        t = lap("measure", t)

        out = self._project(heads, sx, sy, cut)
        counts["heads"] = len(out)
        lap("project", t)
        times["total"] = 1e3 * (time.perf_counter() - t0)
        return DetectionResult(out, counts, times, None, cover)

    # -- stages -------------------------------------------------------------------------

    def _local_gsd(self, centres: list[tuple[float, float]], sx: float, sy: float) -> np.ndarray:
        """Metres per work-scale pixel at work-scale pixel centres (n,)."""
        if not centres:
            return np.zeros(0)
        if self._scale is not None or self.camera is None:
            return np.full(len(centres), self._gsd_centre * math.sqrt(sx * sy))
        uv = [((u + 0.5) * sx - 0.5, (v + 0.5) * sy - 0.5) for u, v in centres]
        g = np.array(self._gsd_grid.at(uv)) * math.sqrt(sx * sy)
        return np.where(np.isfinite(g) & (g > 0), g, self._gsd_centre * sx)

    def _vegetation(self, small: np.ndarray, planes: Planes | None = None) -> np.ndarray:
        p = self.params
        exg = excess_green(small, planes=planes)
        thr = threshold_clamped(exg, -0.5, 1.0, p.vegetation_threshold_min,
                                p.vegetation_threshold_max)
        plant = exg > thr
        if p.anthocyanin_threshold < 1.0:  # red and purple leaves are plants too
            plant |= green_minimum_mask(small, p.anthocyanin_threshold, planes=planes)
        return open_close(_u8(plant), 1, 1)

    def _ball_mask(self, small: np.ndarray, veg: np.ndarray, r_min_px: float,
                   around: float | None = None, planes: Planes | None = None,
                   clipped: np.ndarray | None = None) -> tuple[np.ndarray, BallPixels]:
        """Ball pixels: a high ball score (pale, unsaturated, smooth) near vegetation, with r/g
        between dark leaf and soil. The threshold is Otsu's over the vegetation, clamped; the
        core is then grown by two pixels into pixels scoring a little lower (the ball's rim).
        """
        p = self.params
        planes = planes if planes is not None else Planes.of(small)
        pale = cv2.divide(planes.r, planes.g + np.float32(8.0))
        # plants with the holes their wrapper leaves enclose (balls that are too pale or
        # saturated to pass as vegetation), gaps up to ~1.6 r_min closed first
        side = 2 * max(1, round(0.8 * r_min_px)) + 1
        closed = cv2.morphologyEx(veg, cv2.MORPH_CLOSE,
                                  cv2.getStructuringElement(cv2.MORPH_RECT, (side, side)))
        # (a ball-sized hole cut by the image border counts: the border is not soil)
        closed = fill_border_holes(closed, math.pi * (4.0 * r_min_px) ** 2)
        enclosed = cv2.dilate(fill_holes(closed), disk(2)) > 0
        # a ball of ball colour may also sit where its plant's leaves only half surround it
        # (in the convex hull of the plant); a neutral one must be enclosed (white stones and
        # straw lie in the bays of plants on open soil)
        plant_r_max = (r_min_px * p.head_diameter_max_m / p.head_diameter_min_m
                       / p.ball_fraction_min)  # the largest plant's radius, px
        hull = fill_holes(fill_hulls(closed, math.pi * (2.0 * r_min_px) ** 2,
                                     math.pi * plant_r_max ** 2))
        inside = cv2.dilate(hull, disk(2)) > 0
        # ball colour: between dark leaf and soil in r/g, greener than blue; or, enclosed by
        # the plant, neutral and brighter than its surroundings (a whitish or clipped ball)
        colour_ok = (((pale > np.float32(p.pale_ratio_min))
                      & (pale < np.float32(p.pale_ratio_max)) & (planes.g8 > planes.b8))
                     | (enclosed & neutral_bright(small, 4.0 * r_min_px, around, planes)))
        score = ball_score(small, pale, p.ball_score_weights, planes)
        thr = threshold_clamped(score, -1.0, 2.0, p.ball_score_min, p.ball_score_max,
                                (veg > 0) & colour_ok)
        core = (score > np.float32(thr)) & colour_ok & inside
        scored = core
        blanched = None
        if p.blanched_ratio_min > 0.0:
            blanched = self._blanched(pale, veg, planes, r_min_px) & inside
            if clipped is not None:
                blanched &= ~clipped
            core = core | blanched
        mask = _u8(core)
        k = max(1, round(0.5 * r_min_px))
        mask = open_close(mask, k, 1)
        # hysteresis: grow the core into weaker ball pixels (a ball half in shadow or half
        # saturated scores unevenly), at most grow_px pixels, then cut thin leaks again
        weak = (score > np.float32(thr - p.ball_score_hysteresis)) & colour_ok & inside
        if blanched is not None:
            weak |= blanched
        weak = _u8(weak)
        cross = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3))
        for _ in range(max(1, round(0.6 * r_min_px))):
            mask = cv2.bitwise_and(cv2.dilate(mask, cross), weak)
        return open_close(mask, k, 0), BallPixels(score, core, scored, hull)

    def _blanched(self, pale: np.ndarray, veg: np.ndarray, planes: Planes,
                  r_min_px: float) -> np.ndarray:
        """Pixels of a blanched heart (bool): r/g more than ``blanched_ratio_min`` above the
        mean r/g of the vegetation around it and brighter than that vegetation (box of
        BLANCHED_WINDOW smallest ball radii, about a plant), below ``pale_ratio_max`` and
        greener than blue. A head's inner leaves grow in the dark and hold less chlorophyll
        than its wrapper leaves, so they are paler and redder against them whatever their own
        shade (white, cream, yellow or pale green), saturation or crinkle, which the ball
        score's fixed weights assume. ``pale``: r / (g + 8); all work-scale."""
        p = self.params
        bright = planes.hi
        leaf = (veg > 0).astype(np.float32)
        # box means over about a plant vary slowly: box sums taken on a copy
        # BLANCHED_DOWNSCALE times smaller per side (the nearest odd box), interpolated back
        h, w = veg.shape
        f = BLANCHED_DOWNSCALE
        k = max(1, 2 * round((BLANCHED_WINDOW * r_min_px / f - 1.0) / 2.0) + 1)

        def box_sum(plane: np.ndarray) -> np.ndarray:
            down = cv2.resize(plane, (max(1, w // f), max(1, h // f)),
                              interpolation=cv2.INTER_AREA)
            return cv2.blur(down, (k, k))

        def back(plane: np.ndarray) -> np.ndarray:
            return cv2.resize(plane, (w, h), interpolation=cv2.INTER_LINEAR)

        share = np.maximum(back(box_sum(leaf)), np.float32(1e-6))
        around = cv2.divide(back(box_sum(cv2.multiply(pale, leaf))), share)
        light = cv2.divide(back(box_sum(cv2.multiply(bright, leaf))), share)
        return ((cv2.subtract(pale, around) > np.float32(p.blanched_ratio_min))
                & (bright > light) & (pale < np.float32(p.pale_ratio_max))
                & (planes.g8 > planes.b8) & (veg > 0))

    @staticmethod
    def _outlines(mask: np.ndarray, min_area: float = -math.inf
                  ) -> list[tuple[np.ndarray, float, tuple[int, int, int, int]]]:
        """Outer contours of a uint8 mask (every point, image px) whose contour area is at
        least ``min_area`` (px): a list of (contour, area, bounding box x, y, w, h)."""
        contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        out = []
        for cnt in contours:
            area = float(cv2.contourArea(cnt))
            if area >= min_area:
                out.append((cnt, area, cv2.boundingRect(cnt)))
        return out

    @staticmethod
    def _crop(cnt: np.ndarray, box: tuple[int, int, int, int], shape: tuple[int, ...],
              pad: int = 2) -> tuple[int, int, np.ndarray]:
        """(x0, y0, crop): the contour filled (holes filled) into a uint8 crop of its bounding
        box grown by ``pad`` px (within the image of ``shape``), top-left x0, y0."""
        x, y, bw, bh = box
        h, w = shape[:2]
        x0, y0 = max(0, x - pad), max(0, y - pad)
        crop = np.zeros((min(h, y + bh + pad) - y0, min(w, x + bw + pad) - x0), np.uint8)
        cv2.drawContours(crop, [cnt], -1, 255, -1, offset=(-x0, -y0))
        return x0, y0, crop

    def _split_and_measure(self, mask: np.ndarray, veg: np.ndarray, r_min_px: float,
                           counts: dict[str, int]) -> list[_Blob]:
        min_area = 0.5 * math.pi * r_min_px * r_min_px
        blobs: list[_Blob] = []
        comps = self._outlines(mask, 0.3 * min_area)
        counts["ball_candidates"] = len(comps)
        for cnt, _area, box in comps:
            x0, y0, comp = self._crop(cnt, box, mask.shape)
            if cv2.countNonZero(comp) < min_area:
                counts["rejected_small"] = counts.get("rejected_small", 0) + 1
                continue
            for part, fit in self._split(comp, r_min_px, counts):
                # an unsplit part is the filled contour: its outline is the contour itself
                whole = part is comp
                blob = self._measure(part, veg, x0, y0, fit, cnt if whole else None,
                                     box if whole else None)
                if blob is not None:
                    blobs.append(blob)
        return blobs

    @staticmethod
    def _peaks(dist: np.ndarray, r_min_px: float) -> list[tuple[float, float, float]]:
        """Distance-transform maxima (u, v, radius px) deeper than 0.6 r_min; two maxima whose
        connecting ridge stays above 85 % of the smaller radius are one (an elongated blob,
        not two touching discs)."""
        deep = dist > 0.6 * r_min_px
        if not deep.any():
            return []
        kernel = _disk(max(2, int(0.7 * r_min_px)))
        peaks = (dist >= cv2.dilate(dist, kernel) - 1e-3) & deep
        ys, xs = np.nonzero(peaks)
        if len(xs) == 1:  # one peak pixel: one maximum
            return [(float(xs[0]), float(ys[0]), float(dist[ys[0], xs[0]]))]
        npk, labels = cv2.connectedComponents(peaks.astype(np.uint8), connectivity=8)
        found = []
        if npk == 2:
            found.append((float(xs.mean()), float(ys.mean()), float(dist[ys, xs].max())))
        else:
            lab = labels[ys, xs]  # the peak pixels of each label, in raster order
            for k in range(1, npk):
                sel = lab == k
                kx, ky = xs[sel], ys[sel]
                found.append((float(kx.mean()), float(ky.mean()), float(dist[ky, kx].max())))
        found.sort(key=lambda p: -p[2])
        kept: list[tuple[float, float, float]] = []
        for u, v, r in found:
            merged = False
            for ku, kv, kr in kept:
                su = np.round(ku + _LINE_T * (u - ku)).astype(int)
                sv = np.round(kv + _LINE_T * (v - kv)).astype(int)
                if float(dist[sv, su].min()) > 0.85 * min(r, kr):
                    merged = True
                    break
            if not merged:
                kept.append((u, v, r))
        return kept

    def _split(self, comp: np.ndarray, r_min_px: float, counts: dict[str, int]
               ) -> list[tuple[np.ndarray, tuple[float, float, float] | None]]:
        """Split touching discs at distance-transform peaks.

        Each pixel goes to the peak whose inscribed disc it lies deepest in (max of
        r_i - |p - c_i|: the watershed of the distance transform for unions of discs). A split
        part's centre and radius come from a circle fit to its share of the outer boundary, so
        the cut does not bias it. Returns [(part mask, (u, v, r) or None)].
        """
        dist = cv2.distanceTransform(comp, cv2.DIST_L2, 3)
        peaks = self._peaks(dist, r_min_px)
        if len(peaks) <= 1:
            return [(comp, None)]
        counts["split"] = counts.get("split", 0) + 1
        ys, xs = np.nonzero(comp)
        pk = np.array(peaks)
        depth = pk[:, 2:3] - np.hypot(xs[None, :] - pk[:, 0:1], ys[None, :] - pk[:, 1:2])
        owner = np.argmax(depth, axis=0)
        edge = comp > cv2.erode(comp, _disk(1))
        parts: list[tuple[np.ndarray, tuple[float, float, float] | None]] = []
        for i in range(len(peaks)):
            sel = owner == i
            part = np.zeros_like(comp)
            part[ys[sel], xs[sel]] = 255
            on_edge = edge[ys[sel], xs[sel]]
            got = fit_circle(xs[sel][on_edge], ys[sel][on_edge])
            fit = None if got is None else got[:3]
            parts.append((part, fit))
        return parts

    def _measure(self, part: np.ndarray, veg: np.ndarray, x0: int, y0: int,
                 fit: tuple[float, float, float] | None = None,
                 outline: np.ndarray | None = None,
                 box: tuple[int, int, int, int] | None = None) -> _Blob | None:
        """Moments, shape and context of one part (a crop whose top-left is x0, y0 in the
        work-scale image; ``veg`` is the whole work-scale vegetation mask). ``fit`` (u, v, r
        in crop pixels), when consistent with the part's own size, replaces the centre and
        area of a part cut off a larger blob. ``outline`` and ``box``: the part's outer
        contour (every point) and bounding box in work-scale image px when known (the part
        is that contour filled, so its own outer contour is the same), else found here."""
        m = cv2.moments(part, binaryImage=True)
        if m["m00"] <= 0:
            return None
        area = pixels = m["m00"]
        cu, cv_ = m["m10"] / area, m["m01"] / area
        elongation = moment_elongation(m)
        if outline is None:
            contours, _ = cv2.findContours(part, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
            cnt = max(contours, key=cv2.contourArea)
            outline = cnt + np.array([x0, y0], np.int32)
        else:
            cnt = outline - np.array([x0, y0], np.int32)
        hull = cv2.convexHull(cnt)
        hull_area = cv2.contourArea(hull)
        hull_perim = cv2.arcLength(hull, True)
        # a hull of pixel centres is ~0.5 px inside the true outline: add it back
        hull_area_true = hull_area + 0.5 * hull_perim + math.pi * 0.25
        hull_perim_true = hull_perim + math.pi
        circ = (min(1.0, 4.0 * math.pi * hull_area_true / hull_perim_true ** 2)
                if hull_perim > 0 else 0.0)
        solidity = min(1.0, area / hull_area_true) if hull_area > 0 else 0.0
        if self._oblique:  # roundness on the ground (solidity is kept by a linear map)
            a = self._shape_map(cu + x0, cv_ + y0)
            if a is not None:
                elongation = ground_elongation(m["mu20"], m["mu11"], m["mu02"], a)
                perim = ground_perimeter(hull, a) + math.pi
                circ = min(1.0, 4.0 * math.pi * hull_area_true / perim ** 2)
        if fit is not None and 0.75 <= fit[2] / math.sqrt(area / math.pi) <= 1.5:
            cu, cv_ = fit[0], fit[1]
            area = math.pi * fit[2] * fit[2]
        cu, cv_ = cu + x0, cv_ + y0
        ring = self._ring_fraction(veg, cu, cv_, math.sqrt(area / math.pi))
        bx, by, bw, bh = box if box is not None else cv2.boundingRect(outline)
        h, w = veg.shape
        margin = self.params.border_margin_px
        border = (bx <= margin or by <= margin or bx + bw >= w - margin
                  or by + bh >= h - margin)
        if border and self.params.border_min_visible < 1.0:
            img_fit = None if fit is None else (fit[0] + x0, fit[1] + y0, fit[2])
            c = measure_cut(outline, pixels, w, h, margin, img_fit,
                            self.params.border_min_visible)
            if c is not None:  # shape checks on the arc: roundness, fill; no elongation
                ring = self._ring_fraction(veg, c.u, c.v, c.r)
                return _Blob(c.u, c.v, math.pi * c.r * c.r, c.roundness, c.fill, 1.0, ring,
                             False, True, c.visible_fraction)
        if not border and elongation > self.params.max_elongation:
            hidden = self._occluded(outline, pixels, solidity, veg)
            if hidden is not None:
                return hidden
        return _Blob(cu, cv_, area, circ, solidity, elongation, ring, border, outline=outline)

    def _fails_shape(self, b: _Blob) -> bool:
        """A whole (not cut, not occluded) blob that the shape checks reject."""
        p = self.params
        if b.touches_border or b.at_border or b.occluded or b.outline is None:
            return False
        return (b.circularity < p.min_circularity or b.solidity < p.min_solidity
                or b.elongation > p.max_elongation)

    def _rim(self, b: _Blob, gray: np.ndarray, veg: np.ndarray, r_max: float) -> _Blob | None:
        """A blob that fails the shape checks measured as the lit cap of a shaded ball: the
        circle around it following the ball's outline edge (``border.rim_circle``), when that
        edge's contrast is at least ``rim_min_contrast``; a round, solid blob of that circle
        (its other checks, size, leaf ring and darkness, still apply). Work-scale px."""
        assert b.outline is not None
        c = rim_circle(gray, b.outline, b.u, b.v, math.sqrt(b.area / math.pi), r_max,
                       RIM_SIGMA_PX)
        if c is None or c.contrast < self.params.rim_min_contrast:
            return None
        ring = self._ring_fraction(veg, c.u, c.v, c.r)
        return _Blob(c.u, c.v, math.pi * c.r * c.r, 1.0, 1.0, 1.0, ring, False,
                     rim=True)

    def _paler_core(self, b: _Blob, veg: np.ndarray, r_min: float, r_max: float,
                    px: BallPixels) -> list[_Blob]:
        """The parts of a blob too large for a ball that score higher than the rest of it: in
        soft light the inner wrapper leaves are nearly as pale and smooth as the ball and join
        it in the ball mask, but the ball is still the palest part of its plant. Otsu's
        threshold of the ball score over the blob's core pixels (``px.core``: not the rim the
        mask grew into), the part above it opened; repeated (at most
        PALER_CORE_ROUNDS times) on a part still larger than a ball. The parts are measured
        and their other checks apply as to any blob. Work-scale px."""
        assert b.outline is not None
        x, y, bw, bh = cv2.boundingRect(b.outline)
        x0, y0, region = self._crop(b.outline, (x, y, bw, bh), veg.shape, pad=0)
        score = px.score[y0:y0 + region.shape[0], x0:x0 + region.shape[1]]
        # without the rim the hysteresis grew into (the mask's core only)
        region = _u8((region > 0) & px.core[y0:y0 + region.shape[0], x0:x0 + region.shape[1]])
        k = max(1, round(0.5 * r_min))
        min_area = 0.5 * math.pi * r_min * r_min
        out: list[_Blob] = []
        todo = [region]
        for _ in range(PALER_CORE_ROUNDS):
            regions, todo = todo, []
            for reg in regions:
                level = threshold_clamped(score, -1.0, 2.0, -math.inf, math.inf, reg)
                core = _u8((score > np.float32(level)) & (reg > 0))
                for cnt, area, box in self._outlines(open_close(core, k, 0), min_area):
                    part = np.zeros_like(core)
                    cv2.drawContours(part, [cnt], -1, 255, -1)
                    if area > math.pi * r_max * r_max:
                        todo.append(part)
                        continue
                    bx, by, cw, ch = box
                    blob = self._measure(part, veg, x0, y0, None,
                                         cnt + np.array([x0, y0], np.int32),
                                         (bx + x0, by + y0, cw, ch))
                    if blob is not None:
                        out.append(blob)
            if not todo:
                break
        return out

    def _darker_than_its_leaves(self, bright: np.ndarray, veg: np.ndarray, b: _Blob) -> bool:
        """A head ball is paler than its wrapper leaves, so under the same light it is brighter
        than they are (in shade too: both are shaded); a patch darker than the leaves around
        it is soil or litter seen through a gap in the canopy, in the leaves' shadow.
        ``bright``: the brightest channel of the (illumination-normalised) work image; the
        ball's inner disc (0.7 r) against the leaf pixels of its ring (see _ring_fraction)."""
        hh, ww = bright.shape
        r = math.sqrt(b.area / math.pi)

        def sample(us: np.ndarray, vs: np.ndarray, leaves: bool) -> np.ndarray:
            iu, iv = np.round(us).astype(int), np.round(vs).astype(int)
            ok = (iu >= 0) & (iu < ww) & (iv >= 0) & (iv < hh)
            iu, iv = iu[ok], iv[ok]
            if leaves:
                on = veg[iv, iu] > 0
                iu, iv = iu[on], iv[on]
            return bright[iv, iu]

        inner = sample(b.u + 0.7 * r * _INNER_U, b.v + 0.7 * r * _INNER_V, False)
        k = self._ring_radius_factor
        ring = sample(b.u + k * r * _RING_COS, b.v + k * r * _RING_SIN, True)
        if len(inner) == 0 or len(ring) < 8:
            return False
        return float(np.mean(inner)) < float(np.mean(ring))

    def _occluded(self, contour: np.ndarray, pixels: float, solidity: float,
                  veg: np.ndarray) -> _Blob | None:
        """A blob too elongated for a ball, measured as a ball partly hidden by a leaf over
        its edge (``border.measure_occluded``): the circle through its outline, when at least
        ``occluded_min_visible`` of that disc is seen. Image (work-scale) px."""
        p = self.params
        if p.occluded_min_visible >= 1.0:
            return None
        c = measure_occluded(contour, pixels, p.occluded_min_visible)
        if c is None:
            return None
        ring = self._ring_fraction(veg, c.u, c.v, c.r)
        return _Blob(c.u, c.v, math.pi * c.r * c.r, c.roundness, solidity, 1.0, ring, False,
                     False, c.visible_fraction, occluded=True)

    def _inside_its_plant(self, b: _Blob, pixels: BallPixels,
                          depth: _Lazy[np.ndarray]) -> bool:
        """False for a weakly scored candidate (less than ``weak_ball_core_share`` of its
        disc found by the ball score) whose plant does not reach the smallest plant's
        radius (its radius / ``ball_fraction_max``) from its centre: a head's wrapper leaves
        surround its ball, and a pale patch on a leaf near the plant's edge, or a weed
        leaf on soil, has soil closer than that. True for every other candidate. The share
        is of the disc's seen part (a ball under a leaf: its ``visible`` share; cut by the
        image border: its part inside the image). A shaded ball measured by the edge around
        its lit cap (``rim``) is judged too: on the development worlds exempting those found
        7 more heads and 10 more false ones."""
        share_min = self.params.weak_ball_core_share
        if share_min <= 0.0:
            return True
        r = math.sqrt(b.area / math.pi)
        seen = b.visible if b.occluded else 1.0
        if disc_share(pixels.scored, b.u, b.v, r) >= share_min * seen:
            return True
        d = depth.get()
        h, w = d.shape
        reach = float(d[min(h - 1, max(0, round(b.v))), min(w - 1, max(0, round(b.u)))])
        return reach >= r / self.params.ball_fraction_max

    def _shape_map(self, u: float, v: float) -> np.ndarray | None:
        """Unit-determinant pixel -> ground shape map at work-scale pixel (u, v)."""
        sx, sy = self._work_xy
        jac = ground_jacobian(self.camera, (u + 0.5) * sx - 0.5, (v + 0.5) * sy - 0.5,
                              self.params.head_height_m)
        return shape_map(jac @ np.diag([sx, sy]))

    @property
    def _ring_radius_factor(self) -> float:
        """The leaf ring's radius over the ball's: halfway between the ball's edge (1) and the
        nearest its plant's edge can be (1 / ball_fraction_max)."""
        return 0.5 * (1.0 + 1.0 / self.params.ball_fraction_max)

    def _ring_fraction(self, veg: np.ndarray, cu: float, cv_: float, r: float) -> float:
        """Vegetation fraction on a circle around (cu, cv_) (work-scale px) halfway between
        the ball's edge (r) and the nearest its plant's edge can be (r / ball_fraction_max):
        on the wrapper leaves, clear of their irregular tips; points outside the image are
        ignored."""
        k = self._ring_radius_factor
        kr = k * r
        us = np.round(cu + kr * _RING_COS).astype(int)
        vs = np.round(cv_ + kr * _RING_SIN).astype(int)
        hh, ww = veg.shape
        if cu - kr >= 0.0 and cv_ - kr >= 0.0 and cu + kr <= ww - 1 and cv_ + kr <= hh - 1:
            # the whole circle is inside (|cos|, |sin| <= 1 and rounding is monotonic)
            return np.count_nonzero(veg[vs, us]) / len(us)
        # 0 <= us < ww and 0 <= vs < hh (a negative int64 is a huge uint64)
        ok = (us.view(np.uint64) < ww) & (vs.view(np.uint64) < hh)
        n = np.count_nonzero(ok)
        if n == 0:
            return 0.0
        return np.count_nonzero(veg[vs[ok], us[ok]]) / n

    def _ball_confidence(self, b: _Blob, r_min: float, r_max: float,
                         counts: dict[str, int]) -> float:
        p = self.params
        r = math.sqrt(b.area / math.pi)

        def reject(kind: str) -> float:
            counts[kind] = counts.get(kind, 0) + 1
            return 0.0

        if b.touches_border:
            return reject("rejected_border")
        if r < r_min or r > r_max:
            return reject("rejected_size")
        # a cut ball's "circularity" is the roundness of its arc (see roundness_of_ellipse)
        circ_min = (roundness_of_ellipse(p.max_elongation) if b.at_border or b.occluded
                    else p.min_circularity)
        if (b.circularity < circ_min or b.solidity < p.min_solidity
                or b.elongation > p.max_elongation):
            return reject("rejected_shape")
        if b.ring < p.min_leaf_ring:
            return reject("rejected_context")

        def ramp(value: float, lo: float, hi: float) -> float:
            return min(1.0, max(0.0, (value - lo) / max(1e-6, hi - lo)))

        shape = 0.5 + 0.5 * ramp(b.circularity, circ_min, 1.0)
        solid = 0.5 + 0.5 * ramp(b.solidity, p.min_solidity, 1.0)
        ring = 0.5 + 0.5 * ramp(b.ring, p.min_leaf_ring, 1.0)
        round_ = 0.5 + 0.5 * ramp(p.max_elongation - b.elongation, 0.0, p.max_elongation - 1.0)
        return float((shape * solid * ring * round_) ** 0.5)

    def _one_ball_per_plant_blob(self, veg: np.ndarray,
                                 heads: list[tuple[float, float, float, float]],
                                 gsd: float) -> list[int]:
        """On open soil each plant is its own vegetation blob and holds one head: of the
        balls in one blob that is a single plant (no larger than the largest plant, and
        convex: two plants grown together make a waist), the balls are kept largest first and
        a ball within the largest plant of a kept one (its radius / ``ball_fraction_min``, at
        most the largest plant's) is a pale wrapper leaf; one outside every kept ball's plant
        is the head of a second plant touching the first without a waist. Indices (ascending)
        of the heads kept; work-scale px."""
        p = self.params
        comps = components_at(veg, [(u, v) for u, v, _, _ in heads])
        stats = comps.stats
        groups: dict[int, list[int]] = {}
        for k, lab in enumerate(comps.labels):
            groups.setdefault(lab, []).append(k)
        plant_r_max = 0.5 * p.head_diameter_max_m / gsd
        plant_area_max = math.pi * plant_r_max ** 2 * 1.2
        drop: set[int] = set()
        for lab, members in groups.items():
            if lab == 0 or len(members) < 2 or stats[lab, cv2.CC_STAT_AREA] > plant_area_max:
                continue
            solidity = _solidity(comps.crop(lab), float(stats[lab, cv2.CC_STAT_AREA]))
            if solidity <= 0.0 or solidity < p.min_solidity:
                continue  # a waist: two plants touching
            # largest first, each kept ball claims its largest plant (radius / fraction_min):
            # a candidate inside a kept ball's plant is a wrapper leaf, one outside every
            # kept ball's plant is the head of a second plant touching without a waist
            kept: list[int] = []
            for k in sorted(members, key=lambda i: -heads[i][2]):
                u, v = heads[k][0], heads[k][1]
                if any(math.hypot(u - heads[j][0], v - heads[j][1])
                       < min(heads[j][2] / p.ball_fraction_min, plant_r_max) for j in kept):
                    drop.add(k)
                else:
                    kept.append(k)
        return [k for k in range(len(heads)) if k not in drop]

    def _centred_on_plant(self, veg: np.ndarray,
                          heads: list[tuple[float, float, float, float]],
                          sx: float, sy: float
                          ) -> tuple[list[int], list[tuple[float, float, float, float]]]:
        """A plant standing alone on soil is a round vegetation blob (the ball and other holes
        its leaves enclose filled in) with its head at the centre: its frame leaves spread
        all round. A ball candidate whose disc stays farther than
        ``plant_centre_offset_max`` x the plant's radius from the plant's centroid lies on a
        wrapper leaf beside the head. Only blobs that are one plant are judged, at any
        canopy cover: inside the image, no larger than the largest plant (at the blob's own
        ground sampling), solid (``PLANT_SOLIDITY_MIN``) and round (two plants grown
        together are elongated). Returns the indices (ascending) of the heads kept, and for
        each such plant left without a head and at least of young-head size, a head at its
        centroid (u, v, ball radius px, confidence ``0.5 x solidity``, the rosette
        fallback's); work-scale px."""
        p = self.params
        comps = components_at(fill_holes(veg), [(u, v) for u, v, _, _ in heads])
        stats, centroids = comps.stats, comps.centroids
        h, w = veg.shape
        margin = p.border_margin_px
        solidity: dict[int, float] = {}
        head_labels = comps.labels
        judged = sorted(set(head_labels) - {0})
        # metres per work px at each plant's centroid (one call for all)
        gsd_at = dict(zip(judged, (float(g) for g in self._local_gsd(
            [(float(centroids[lab][0]), float(centroids[lab][1])) for lab in judged], sx, sy)),
            strict=True))

        def one_plant(lab: int) -> bool:
            x, y, bw, bh, area = (int(a) for a in stats[lab])
            if x <= margin or y <= margin or x + bw >= w - margin or y + bh >= h - margin:
                return False
            if area > 1.2 * math.pi * (0.5 * p.head_diameter_max_m / gsd_at[lab]) ** 2:
                return False
            blob = comps.crop(lab)
            solidity[lab] = _solidity(blob, area)
            return (solidity[lab] >= PLANT_SOLIDITY_MIN and moment_elongation(
                cv2.moments(blob, binaryImage=True)) <= p.max_elongation)

        verdict = {lab: one_plant(lab) for lab in judged}  # label -> is one plant
        keep: list[int] = []
        dropped: set[int] = set()  # labels of plants that lost a candidate
        for k, ((u, v, r, _), lab) in enumerate(zip(heads, head_labels, strict=True)):
            if lab == 0:
                keep.append(k)
                continue
            cu, cv_ = centroids[lab]
            plant_r = math.sqrt(stats[lab, cv2.CC_STAT_AREA] / math.pi)
            if (not verdict[lab]
                    or math.hypot(u - cu, v - cv_) - r <= p.plant_centre_offset_max * plant_r):
                keep.append(k)
            else:
                dropped.add(lab)
        # a plant left without a head: its head is at its centre (its ball did not show)
        held = {head_labels[k] for k in keep}
        centres = []
        for lab in sorted(dropped - held):  # labels number plants in their heads' order
            plant_r = math.sqrt(stats[lab, cv2.CC_STAT_AREA] / math.pi)
            if plant_r >= 0.8 * 0.5 * p.young_head_diameter_min_m / gsd_at[lab]:
                cu, cv_ = centroids[lab]
                centres.append((float(cu), float(cv_), plant_r * 0.5 * (
                    p.ball_fraction_min + p.ball_fraction_max), 0.5 * solidity[lab]))
        return keep, centres

    def _rosettes(self, veg: np.ndarray, balls: list[tuple[float, float, float, float]],
                  gsd: float, counts: dict[str, int]
                  ) -> list[tuple[float, float, float, float, bool, float]]:
        """Head-sized round vegetation blobs holding no ball: centre of their largest
        inscribed disc region (distance-transform peaks, split by watershed), or of the circle
        through the visible arc of a plant cut by the image border. Returns (u, v, ball radius
        px, confidence, at_border, visible fraction) per head."""
        p = self.params
        r_min = 0.5 * p.young_head_diameter_min_m / gsd
        r_max = 0.5 * p.head_diameter_max_m / gsd
        opened = cv2.morphologyEx(veg, cv2.MORPH_OPEN, disk(max(1, int(0.2 * r_min))))
        out: list[tuple[float, float, float, float, bool, float]] = []
        h, w = veg.shape
        for cnt, _area, box in self._outlines(opened, 0.6 * math.pi * r_min * r_min):
            bx, by, bw, bh = box
            if bw > 0.9 * w and bh > 0.9 * h:
                continue  # closed canopy: no blob boundary to trust
            # (a ball cut by the border may have its centre outside the image: clamped in)
            if any(bx <= min(w - 1.0, max(0.0, u)) <= bx + bw
                   and by <= min(h - 1.0, max(0.0, v)) <= by + bh for u, v, _, _ in balls):
                continue
            x, y, comp = self._crop(cnt, box, opened.shape, pad=0)
            for part, fit in self._split(comp, 0.6 * r_min, counts):
                whole = part is comp  # unsplit: its outline is the contour itself
                blob = self._measure(part, veg, x, y, fit, cnt if whole else None,
                                     box if whole else None)
                if blob is None or blob.touches_border:
                    continue
                if blob.at_border and blob.visible < 0.5:
                    continue  # the plant itself is measured: less than half of it is seen
                if blob.ring > 0.5:  # not outlined by soil: a leaf cluster in a canopy
                    counts["rosette_not_isolated"] = counts.get("rosette_not_isolated", 0) + 1
                    continue
                r = math.sqrt(blob.area / math.pi)
                if not 0.8 * r_min <= r <= 1.2 * r_max:
                    continue
                if blob.solidity < PLANT_SOLIDITY_MIN:
                    continue
                # below heading size weeds compete: a young head's overlapping leaves make it
                # as round and solid as a ball, a weed's separate lobes do not
                if r < 0.5 * p.head_diameter_min_m / gsd and (
                        blob.solidity < p.min_solidity or blob.circularity < p.min_circularity
                        or blob.elongation > p.max_elongation):
                    counts["rosette_shape"] = counts.get("rosette_shape", 0) + 1
                    continue
                # a plant cut by the border must show a round arc, filled (not a leaf cluster)
                if blob.at_border and (blob.circularity < roundness_of_ellipse(p.max_elongation)
                                       or blob.solidity < p.min_solidity):
                    counts["rosette_shape"] = counts.get("rosette_shape", 0) + 1
                    continue
                conf = 0.5 * min(1.0, blob.solidity) * math.sqrt(blob.visible)
                if conf >= p.min_confidence:
                    out.append((blob.u, blob.v, r * 0.5 * (p.ball_fraction_min
                                                          + p.ball_fraction_max), conf,
                                blob.at_border, blob.visible))
                    counts["rosettes"] = counts.get("rosettes", 0) + 1
        return out

    def _project(self, heads: list[tuple[float, float, float, float]], sx: float,
                 sy: float, cut: list[tuple[bool, float]]) -> list[Head]:
        """Work-scale (u, v, radius px, confidence) -> Heads: pixel centre in the input image,
        ground point below the head (the ray meets z = head_height_m), radius in metres on
        that plane. ``cut`` gives each head's (at_border, visible fraction)."""
        if not heads:
            return []
        n = len(heads)
        arr = np.array(heads, dtype=float)
        uv = np.empty((n, 2))
        uv[:, 0] = (arr[:, 0] + 0.5) * sx - 0.5
        uv[:, 1] = (arr[:, 1] + 0.5) * sy - 0.5
        z = self.params.head_height_m
        r_px = arr[:, 2] * math.sqrt(sx * sy)
        us, vs, rs = uv[:, 0].tolist(), uv[:, 1].tolist(), r_px.tolist()
        confs = arr[:, 3].tolist()
        if self.camera is None:  # calibration-free: pixels only
            return [Head(us[k], vs[k], math.nan, math.nan, math.nan, confs[k], rs[k],
                         bool(cut[k][0]), float(cut[k][1])) for k in range(n)]
        ground, gsd = self.camera.ground_and_metres_per_pixel(uv, z)
        finite = np.isfinite(ground).all(axis=1).tolist()
        gx, gy = ground[:, 0].tolist(), ground[:, 1].tolist()
        radius = (r_px * gsd).tolist()
        out = []
        for k in range(n):
            if not finite[k]:
                continue
            at_border, visible = cut[k]
            out.append(Head(us[k], vs[k], gx[k], gy[k], radius[k], confs[k], rs[k],
                            bool(at_border), float(visible)))
        return out


CONFIG_GROUPS: dict[str, type] = {**CAMERA_GROUPS, "detector": DetectorParams}
"""Every parameter group of ``config/camera.yaml`` (prefix -> dataclass)."""


RENAMED = {"detector.plane_height_m": "detector.head_height_m"}
"""Parameters that were renamed (old key -> new key): an old key is refused with the new name,
since a silently ignored height would move every head."""


def _refuse_renamed(flat: Mapping[str, Any], source: str) -> None:
    for old, new in RENAMED.items():
        if old in flat:
            where = f"{source}: " if source else ""
            raise ParamError(f"{where}{old} was renamed to {new} (height of the heads above "
                             f"the ground, m, in [0, 0.5]); rename the key")


def detector_params_from_flat(flat: Mapping[str, Any], source: str = "") -> DetectorParams:
    """DetectorParams from flat dotted names (``detector.work_width_px`` ...); ParamError names
    the key and range of an invalid value, and the new name of a renamed key."""
    _refuse_renamed(flat, source)
    return build(DetectorParams, flat, "detector", source)


def load_camera_config(path: str | Path | None = None,
                       node_name: str = NODE_NAME) -> tuple[CameraModel, DetectorParams]:
    """Read and validate ``config/camera.yaml`` (default: the package's) and return the camera
    model and detector parameters. Unknown keys and out-of-range values raise ParamError."""
    path = Path(path) if path is not None else config_dir() / "camera.yaml"
    flat = load_params_file(path, node_name)
    _refuse_renamed(flat, str(path))
    check_known(flat, CONFIG_GROUPS, str(path))
    camera = camera_model_from_flat(flat, str(path), path.parent)
    return camera, detector_params_from_flat(flat, str(path))
