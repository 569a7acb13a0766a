"""Synthetic camera frames of a lettuce row, rendered through the perception camera model.

The scene is a flat ground plane in the field frame (x lateral, y along the row, metres): soil
with texture, clods and pale stones, straw bits, weeds (grass blades and small broad-leaf
rosettes) and lettuce heads drawn as rosettes of wrapper leaves (15-30 cm across) around a
paler, smoother, rounder head ball. ``style="young"`` gives separate heads on open soil;
``style="mature"`` gives harvest-time heads whose outer leaves overlap into a closed canopy;
``style="auto"`` picks mature when the row is dense enough for the canopy to close (median
head spacing below 0.40 m), young otherwise.

Speed: the ground is painted once into cached texture chunks (1.25 mm per pixel, about 2.6 m
of row each) and every frame is a single ``cv2.remap`` of a chunk through a fixed per-pixel
ground lookup (the camera is rigid on the vehicle) plus lighting, noise and blur, a few ms per
640x480 frame. Everything is deterministic for a given seed.

Limitations: plants are flat layers (on the ground, or raised to ``head_height_m`` for
parallax; no self-occlusion, no ball relief), lighting is a gain map with hard cast shadows
approximated in the image (no specular highlights), and there are no neighbouring rows.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass
from typing import TYPE_CHECKING

import cv2
import numpy as np

from ..control.geometry import CameraWindow, Pose, VehicleGeometry, field_to_vehicle
from ..perception.camera_model import CameraModel
from .field import Field
from .ideal_camera import Observation

if TYPE_CHECKING:  # the detector is imported lazily: rendering alone does not need it
    from ..perception.detector import DetectionResult, DetectorParams

RES_M = 0.00125
"""Ground sampling of the painted texture chunks, metres per pixel."""

_SHIFT = 4  # fixed-point bits for sub-pixel polygon drawing
_SOIL, _LEAF, _BALL, _WEED, _STONE = 0, 1, 2, 3, 4
_SHADOW_RANK = np.zeros(256, np.uint8)
_SHADOW_RANK[_LEAF], _SHADOW_RANK[_BALL] = 1, 2  # what stands higher casts the shadow

_g = (np.arange(15) - 7.0) / 7.0
_DISC = np.stack(np.meshgrid(_g, _g), axis=-1).reshape(-1, 2)
_DISC = _DISC[np.hypot(_DISC[:, 0], _DISC[:, 1]) <= 1.0]
"""Sample points of the unit disc (for the visible fraction of a ball cut by the border)."""
del _g


# ------------------------------------------------------------------------------ conditions


@dataclass(frozen=True)
class RenderConditions:
    """Per-frame imaging conditions.

    illumination: exposure gain (1 = nominal); shadow: darkening factor inside the shadow
    (1 = no shadow); shadow_seed: which shadow shape; noise_sigma: Gaussian sensor noise,
    intensity units (0..255); blur_px: motion-blur length along the travel direction, pixels
    (1 = none); tint: per-channel (b, g, r) white-balance gains.

    Hard cast shadows of a low sun (direct light blocked, only the bluish sky light left):
    cast_shadow: light left in the shadows the plants cast (the head ball on the leaves around
    it, the leaves on the soil; 1 = none); machine_shadow: light left in the hard-edged shadow
    of the machine's body, a half-plane across the image chosen by shadow_seed (1 = none);
    sun_azimuth_rad: direction the shadows fall in the image (0 = towards +u, pi/2 = towards
    +v); sun_elevation_deg: the sun's height above the horizon (the shadow of a step of
    height d is d / tan(elevation) long).
    """

    illumination: float = 1.0
    shadow: float = 1.0
    shadow_seed: int = 0
    noise_sigma: float = 2.0
    blur_px: int = 1
    tint: tuple[float, float, float] = (1.0, 1.0, 1.0)
    cast_shadow: float = 1.0
    machine_shadow: float = 1.0
    sun_azimuth_rad: float = 0.8
    sun_elevation_deg: float = 30.0


@dataclass(frozen=True)
class ConditionRanges:
    """Ranges from which ``draw_conditions`` picks each frame's conditions."""

    illumination: tuple[float, float] = (0.5, 1.5)
    shadow_probability: float = 0.4
    shadow: tuple[float, float] = (0.4, 0.7)
    noise_sigma: tuple[float, float] = (1.0, 6.0)
    blur_px: tuple[int, int] = (1, 5)
    tint: float = 0.06


_WINDOW = CameraWindow()

MILD = ConditionRanges(illumination=(0.8, 1.2), shadow_probability=0.2, shadow=(0.55, 0.8),
                       noise_sigma=(1.0, 3.0), blur_px=(1, 2), tint=0.03)
"""Everyday conditions for the closed loop."""


def draw_conditions(rng: np.random.Generator, ranges: ConditionRanges) -> RenderConditions:
    """One frame's conditions drawn uniformly from ``ranges``."""
    shadow = (float(rng.uniform(*ranges.shadow)) if rng.random() < ranges.shadow_probability
              else 1.0)
    tint = tuple(float(v) for v in 1.0 + rng.uniform(-ranges.tint, ranges.tint, 3))
    return RenderConditions(
        illumination=float(rng.uniform(*ranges.illumination)), shadow=shadow,
        shadow_seed=int(rng.integers(0, 2**31)),
        noise_sigma=float(rng.uniform(*ranges.noise_sigma)),
        blur_px=int(rng.integers(ranges.blur_px[0], ranges.blur_px[1] + 1)),
        tint=(tint[0], tint[1], tint[2]))


# ------------------------------------------------------------------------------ ground truth


@dataclass(frozen=True)
class GroundTruth:
    """Heads near the image: vehicle-frame centres (n, 2) m (the ground point below the head),
    pixel centres (n, 2) px (where the camera sees the head, at the renderer's head height),
    head-ball and rosette radii (n,) m, whether the centre lies in the paper's camera window,
    the field index of each head, and the fraction (n,) of each ball's area inside the image
    (below 1: cut by the image border)."""

    heads_vehicle: np.ndarray
    heads_px: np.ndarray
    ball_radius_m: np.ndarray
    head_radius_m: np.ndarray
    in_window: np.ndarray
    index: np.ndarray
    weeds_vehicle: np.ndarray
    closed_canopy: bool
    visible_fraction: np.ndarray | None = None


@dataclass(frozen=True)
class RenderedFrame:
    """A rendered BGR uint8 image, its ground truth and the conditions used."""

    image: np.ndarray
    truth: GroundTruth
    conditions: RenderConditions


# --------------------------------------------------------------------------------- drawing


RGBRange = tuple[tuple[int, int, int], tuple[int, int, int]]
"""A colour range, RGB 0..255 (lo, hi)."""

_GREEN_OUTER_LEAF: RGBRange = ((45, 95, 28), (85, 150, 55))
_GREEN_INNER_LEAF: RGBRange = ((65, 125, 40), (100, 165, 65))
_GREEN_FILLER_LEAF: RGBRange = ((40, 88, 25), (80, 140, 50))
_GREEN_WRAP_TIPS: RGBRange = ((75, 140, 50), (105, 170, 70))


@dataclass(frozen=True)
class Variety:
    """How a variety's heads look, where it differs from the built-in (green, iceberg) look
    and styles (None = the style's): head (rosette) diameter range, m; head-ball diameter /
    head diameter range; head-ball colour range; colour ranges of the outer wrapper leaves,
    the inner wrapper leaves, the filler leaves of a closed canopy and the wrapper-leaf tips
    over the ball's rim (RGB 0..255, (lo, hi)). The named looks are in VARIETIES."""

    head_diameter_m: tuple[float, float] | None = None
    ball_fraction: tuple[float, float] | None = None
    ball_rgb: RGBRange | None = None
    outer_leaf_rgb: RGBRange | None = None
    inner_leaf_rgb: RGBRange | None = None
    filler_leaf_rgb: RGBRange | None = None
    wrap_tips_rgb: RGBRange | None = None


_RED_INNER_LEAF: RGBRange = ((110, 100, 55), (150, 145, 80))

VARIETIES: dict[str, Variety] = {
    "green": Variety(),
    "pale": Variety(ball_rgb=((198, 206, 165), (236, 238, 214))),
    "red": Variety(outer_leaf_rgb=((115, 45, 70), (165, 80, 105)),
                   inner_leaf_rgb=_RED_INNER_LEAF,
                   filler_leaf_rgb=((105, 40, 65), (150, 75, 95)),
                   wrap_tips_rgb=_RED_INNER_LEAF),
}
"""Named lettuce looks (``SceneRenderer(variety=name)``): ``green`` (iceberg: green wrapper
leaves, light green to pale yellow-green ball), ``pale`` (a blanched head whose ball is
whitish, barely green: r ~ g ~ b), ``red`` (a red variety: anthocyanin makes the wrapper
leaves red-purple, green the minimum channel, with a greenish-bronze inner leaf ring; the ball
stays pale green). Other varieties (e.g. ``field_photos.BABY_COS``) are Variety values."""


def variety_of(variety: Variety | str | None) -> Variety:
    """The Variety of a name in VARIETIES, a Variety, or None (green); ValueError otherwise."""
    if variety is None:
        return VARIETIES["green"]
    if isinstance(variety, Variety):
        return variety
    if isinstance(variety, str) and variety in VARIETIES:
        return VARIETIES[variety]
    raise ValueError(f"variety {variety!r} must be one of {', '.join(VARIETIES)} "
                     "or a Variety")


@dataclass(frozen=True)
class _Plant:
    x: float
    y: float
    head_radius: float
    ball_radius: float
    seed: int


def _rgb(rng: np.random.Generator, lo: tuple[int, int, int],
         hi: tuple[int, int, int]) -> tuple[float, float, float]:
    """A BGR colour drawn between RGB ``lo`` and ``hi`` (one shared blend factor + jitter)."""
    t = rng.random()
    c = [lo[i] + t * (hi[i] - lo[i]) + rng.normal(0.0, 4.0) for i in range(3)]
    return (c[2], c[1], c[0])


class _Canvas:
    """A chunk of ground being painted: colour (BGR uint8), material labels, origin."""

    def __init__(self, x0: float, y1: float, width: int, height: int) -> None:
        self.x0, self.y1 = x0, y1
        self.color = np.zeros((height, width, 3), np.uint8)
        self.material = np.zeros((height, width), np.uint8)
        self.alpha: np.ndarray | None = None  # coverage of a raised plant layer, 0..255
        self.top: _Canvas | None = None  # the raised plant layer above this ground chunk

    def px(self, pts: np.ndarray) -> np.ndarray:
        """Field points (n, 2) -> fixed-point pixel coordinates for cv2 drawing."""
        col = (pts[:, 0] - self.x0) / RES_M
        row = (self.y1 - pts[:, 1]) / RES_M
        return np.round(np.column_stack((col, row)) * (1 << _SHIFT)).astype(np.int32)

    def poly(self, pts: np.ndarray, bgr: tuple[float, float, float], material: int) -> None:
        p = [self.px(pts)]
        cv2.fillPoly(self.color, p, bgr, cv2.LINE_AA, _SHIFT)
        cv2.fillPoly(self.material, p, material, cv2.LINE_8, _SHIFT)

    def line(self, pts: np.ndarray, bgr: tuple[float, float, float], width_m: float,
             material: int | None = None) -> None:
        p = [self.px(pts)]
        t = max(1, round(width_m / RES_M))
        cv2.polylines(self.color, p, False, bgr, t, cv2.LINE_AA, _SHIFT)
        if material is not None:
            cv2.polylines(self.material, p, False, material, t, cv2.LINE_8, _SHIFT)


def _leaf_outline(base: np.ndarray, angle: float, length: float, width: float,
                  rng: np.random.Generator, n: int = 12) -> np.ndarray:
    """A broad, obovate leaf from ``base`` pointing at ``angle`` (rad); metres."""
    t = np.linspace(0.0, 1.0, n)
    half = 0.5 * width * np.sin(np.pi * t ** 0.75) ** 0.9
    wobble = 1.0 + 0.08 * np.sin(t * rng.uniform(8, 14) + rng.uniform(0, 6.3))
    along = t * length
    d = np.array([math.cos(angle), math.sin(angle)])
    nrm = np.array([-d[1], d[0]])
    left = base + along[:, None] * d + (half * wobble)[:, None] * nrm
    right = base + along[::-1, None] * d - (half[::-1] * wobble[::-1])[:, None] * nrm
    return np.vstack((left, right))


def _blob(cx: float, cy: float, radius: float, rng: np.random.Generator,
          n: int = 40, rough: float = 0.04) -> np.ndarray:
    """A round outline with a few low harmonics; metres."""
    a = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    r = radius * (1.0 + rough * np.sin(2 * a + rng.uniform(0, 6.3))
                  + 0.7 * rough * np.sin(3 * a + rng.uniform(0, 6.3)))
    return np.column_stack((cx + r * np.cos(a), cy + r * np.sin(a)))


def _paint_leaf(cv: _Canvas, base: np.ndarray, angle: float, length: float, width: float,
                bgr: tuple[float, float, float], rng: np.random.Generator) -> None:
    """A wrapper leaf with a darker rim, a pale midrib and a few darker veins."""
    outline = _leaf_outline(base, angle, length, width, rng)
    cv.poly(outline, tuple(0.8 * c for c in bgr), _LEAF)
    inner = base + 0.9 * (outline - base)
    cv.poly(inner, bgr, _LEAF)
    d = np.array([math.cos(angle), math.sin(angle)])
    rib = np.vstack((base, base + 0.8 * length * d))
    pale = tuple(min(255.0, 1.45 * c + 25) for c in bgr)
    cv.line(rib, pale, rng.uniform(0.002, 0.0035))
    nrm = np.array([-d[1], d[0]])
    dark = tuple(0.78 * c for c in bgr)
    for k in range(int(rng.integers(3, 6))):
        s = (0.2 + 0.15 * k) * length
        for side in (-1.0, 1.0):
            p0 = base + s * d
            p1 = p0 + 0.25 * length * d + side * 0.32 * width * nrm
            cv.line(np.vstack((p0, p1)), dark, 0.0015)


def _ellipse_blob(cx: float, cy: float, radius: float, rng: np.random.Generator,
                  aspect: float, n: int = 48, rough: float = 0.025) -> np.ndarray:
    """``_blob`` stretched to an ellipse of axis ratio ``aspect`` (same area), random axis."""
    pts = _blob(0.0, 0.0, radius, rng, n, rough)
    a = rng.uniform(0, np.pi)
    c, s = math.cos(a), math.sin(a)
    k = math.sqrt(aspect)
    local = np.column_stack((pts[:, 0] * c + pts[:, 1] * s, -pts[:, 0] * s + pts[:, 1] * c))
    local *= (k, 1.0 / k)
    return np.column_stack((cx + local[:, 0] * c - local[:, 1] * s,
                            cy + local[:, 0] * s + local[:, 1] * c))


def _paint_ball(cv: _Canvas, plant: _Plant, rng: np.random.Generator, young: bool,
                variety: Variety | None = None) -> None:
    """The head ball: paler than the wrapper leaves (from light green to pale yellow-green,
    or the variety's ``ball_rgb``: whitish for ``pale``), radial shading, faint leaf folds,
    slightly oval, a few wrapper-leaf tips over its rim."""
    v = variety or VARIETIES["green"]
    r = plant.ball_radius
    lo, hi = ((130, 178, 85), (190, 220, 140)) if young else ((140, 185, 90), (205, 228, 150))
    if v.ball_rgb is not None:
        lo, hi = v.ball_rgb
    bgr = _rgb(rng, lo, hi)
    outline = _ellipse_blob(plant.x, plant.y, r, rng, rng.uniform(1.0, 1.15))
    cv.poly(outline, tuple(0.86 * c for c in bgr), _BALL)
    for k, f in enumerate((0.85, 0.65, 0.42)):
        shade = 0.9 + 0.045 * (k + 1)
        ring = np.column_stack((plant.x + f * (outline[:, 0] - plant.x),
                                plant.y + f * (outline[:, 1] - plant.y)))
        cv.poly(ring, tuple(min(255.0, shade * c) for c in bgr), _BALL)
    fold = tuple(0.9 * c for c in bgr)
    for _ in range(int(rng.integers(1, 4))):
        a0 = rng.uniform(0, 2 * np.pi)
        arc = np.linspace(a0, a0 + rng.uniform(0.6, 1.4), 8)
        rr = r * rng.uniform(0.35, 0.8)
        off = rng.normal(0.0, 0.15 * r, 2)
        pts = np.column_stack((plant.x + off[0] + rr * np.cos(arc),
                               plant.y + off[1] + rr * np.sin(arc)))
        cv.line(pts, fold, 0.0015)
    wrap = _rgb(rng, *(v.wrap_tips_rgb or _GREEN_WRAP_TIPS))
    for _ in range(int(rng.integers(0, 5))):
        a = rng.uniform(0, 2 * np.pi)
        base = np.array([plant.x + 1.25 * r * math.cos(a), plant.y + 1.25 * r * math.sin(a)])
        cv.poly(_leaf_outline(base, a + math.pi + rng.normal(0, 0.2), rng.uniform(0.3, 0.5) * r,
                              0.5 * r, rng, 8), wrap, _LEAF)


def _paint_glints(cv: _Canvas, plant: _Plant, reach: float, rng: np.random.Generator) -> None:
    """Specular glints on the wrapper leaves: small pale, smooth spots (ball look-alikes)."""
    for _ in range(int(rng.integers(0, 4))):
        a = rng.uniform(0, 2 * np.pi)
        d = rng.uniform(1.3 * plant.ball_radius, 0.9 * reach)
        x, y = plant.x + d * math.cos(a), plant.y + d * math.sin(a)
        tone = rng.uniform(170, 235)
        cv.poly(_blob(x, y, rng.uniform(0.004, 0.015), rng, 14, 0.12),
                (tone * 0.8, tone, tone * 0.9), _BALL)


def _paint_plant(cv: _Canvas, plant: _Plant, mature: bool, spacing: float,
                 variety: Variety | None = None) -> None:
    """A lettuce: outer wrapper leaves, inner wrapper leaves, then the head ball."""
    v = variety or VARIETIES["green"]
    rng = np.random.default_rng(plant.seed)
    centre = np.array([plant.x, plant.y])
    reach = plant.head_radius
    if mature:
        reach = max(reach, 0.62 * spacing)
    n_outer = int(rng.integers(9, 15))
    for k in range(n_outer):
        a = 2 * np.pi * k / n_outer + rng.normal(0.0, 0.25)
        length = reach * rng.uniform(0.78, 1.04)
        width = length * rng.uniform(0.65, 0.95)
        base = centre + 0.15 * plant.ball_radius * np.array([math.cos(a), math.sin(a)])
        color = _rgb(rng, *(v.outer_leaf_rgb or _GREEN_OUTER_LEAF))
        _paint_leaf(cv, base, a, length, width, color, rng)
    n_inner = int(rng.integers(5, 9))
    for k in range(n_inner):
        a = 2 * np.pi * k / n_inner + rng.normal(0.0, 0.3)
        length = plant.ball_radius * rng.uniform(1.45, 1.8)
        width = length * rng.uniform(0.8, 1.1)
        color = _rgb(rng, *(v.inner_leaf_rgb or _GREEN_INNER_LEAF))
        _paint_leaf(cv, centre, a, length, width, color, rng)
    _paint_glints(cv, plant, reach, rng)
    _paint_ball(cv, plant, rng, young=not mature, variety=v)


def _paint_weed(cv: _Canvas, x: float, y: float, seed: int | list[int]) -> None:
    """A small weed: grass blades, a small broad-leaf rosette or a pale chickweed patch."""
    rng = np.random.default_rng(seed)
    kind = int(rng.integers(0, 3))
    size = rng.uniform(0.02, 0.06)
    c = np.array([x, y])
    if kind == 0:
        color = _rgb(rng, (70, 130, 35), (120, 180, 70))
        for _ in range(int(rng.integers(3, 8))):
            a = rng.uniform(0, 2 * np.pi)
            bend = rng.normal(0.0, 0.3)
            t = np.linspace(0.0, 1.0, 6)
            ang = a + bend * t
            pts = c + np.column_stack((np.cos(ang), np.sin(ang))) * (t * size * 1.5)[:, None]
            cv.line(pts, color, rng.uniform(0.002, 0.004), _WEED)
    elif kind == 1:
        color = _rgb(rng, (55, 120, 30), (100, 165, 55))
        for _ in range(int(rng.integers(3, 6))):
            a = rng.uniform(0, 2 * np.pi)
            cv.poly(_leaf_outline(c, a, size * rng.uniform(0.6, 1.0), size * 0.5, rng, 8),
                    color, _WEED)
    else:
        color = _rgb(rng, (110, 160, 70), (150, 195, 100))
        for _ in range(int(rng.integers(4, 9))):
            off = rng.normal(0.0, 0.35 * size, 2)
            cv.poly(_blob(x + off[0], y + off[1], size * rng.uniform(0.12, 0.25), rng, 10, 0.1),
                    color, _WEED)


def _paint_clutter(cv: _Canvas, x0: float, x1: float, y0: float, y1: float, seed: int,
                   soil_bgr: np.ndarray, stones_per_m2: float, straw_per_m2: float) -> None:
    """Stones and straw, anchored on a 0.5 m field grid so overlapping chunks agree."""
    cell = 0.5
    for i in range(math.floor(x0 / cell), math.ceil(x1 / cell)):
        for j in range(math.floor(y0 / cell), math.ceil(y1 / cell)):
            rng = np.random.default_rng([seed, 3, i + 100000, j + 100000])
            for _ in range(rng.poisson(stones_per_m2 * cell * cell)):
                x, y = (i + rng.random()) * cell, (j + rng.random()) * cell
                tone = rng.uniform(1.1, 1.6)
                bgr = tuple(float(min(255.0, tone * v + rng.normal(0, 6))) for v in soil_bgr)
                cv.poly(_blob(x, y, rng.uniform(0.003, 0.012), rng, 12, 0.15), bgr, _STONE)
            for _ in range(rng.poisson(straw_per_m2 * cell * cell)):
                x, y = (i + rng.random()) * cell, (j + rng.random()) * cell
                a = rng.uniform(0, np.pi)
                ln = rng.uniform(0.02, 0.08)
                d = np.array([math.cos(a), math.sin(a)]) * ln / 2
                bgr = _rgb(rng, (170, 150, 90), (215, 195, 130))
                cv.line(np.array([[x, y] - d, [x, y] + d]), bgr, 0.002, _STONE)


def _sweep(mask: np.ndarray, length_px: float, azimuth_rad: float) -> np.ndarray:
    """The union of ``mask`` (uint8 0/1) shifted by 0..``length_px`` pixels towards
    ``azimuth_rad`` (image angle, 0 = +u), sampled every 2 px: each pass shifts the union so
    far by its own extent + 2 px, so about log2(length / 2 px) passes."""
    out = mask
    h, w = mask.shape
    total = 0.0
    while total < length_px:
        d = min(total + 2.0, length_px - total)
        m = np.float32([[1, 0, d * math.cos(azimuth_rad)], [0, 1, d * math.sin(azimuth_rad)]])
        out = cv2.max(out, cv2.warpAffine(out, m, (w, h), flags=cv2.INTER_NEAREST,
                                          borderMode=cv2.BORDER_CONSTANT, borderValue=0))
        total += d
    return out


def _noise_tile(rng: np.random.Generator, size: int, sigma_px: float) -> np.ndarray:
    """Periodic Gaussian noise (size x size, float32, unit std) smoothed over ``sigma_px``."""
    n = rng.standard_normal((size, size)).astype(np.float32)
    if sigma_px > 0:
        pad = min(size - 1, math.ceil(4 * sigma_px))
        big = cv2.GaussianBlur(np.pad(n, pad, mode="wrap"), (0, 0), sigma_px)
        n = np.ascontiguousarray(big[pad:pad + size, pad:pad + size])
        n -= n.mean()
    return n / max(float(n.std()), 1e-6)


# -------------------------------------------------------------------------------- renderer


def _median_spacing(lettuce: np.ndarray) -> float:
    if len(lettuce) < 2:
        return 1.0
    d = np.hypot(*np.diff(lettuce[np.argsort(lettuce[:, 1])], axis=0).T)
    return float(np.median(d))


class SceneRenderer:
    """Renders frames of a Field seen from a vehicle pose through a CameraModel.

    ``weeds_per_m2``, ``stones_per_m2`` and ``straw_per_m2`` add random clutter on top of the
    field's own weeds. The head sizes are drawn per head: young 15-22 cm, mature 22-30 cm in
    diameter; the head ball is 45-60 % of the diameter. ``variety``: a name in VARIETIES
    (``green``, ``pale``, ``red``) or a Variety, which overrides sizes and colours (another
    variety than the detector's defaults were made for).

    ``head_height_m`` (m, >= 0): the plants (leaves and ball) are drawn as a layer at this
    height above the ground instead of on it, seen through the camera with the right
    perspective (each layer is remapped through its own plane), so a head's image is displaced
    outwards from the nadir as a pinhole camera sees a point at that height (parallax); soil,
    stones and weeds stay at z = 0. ``truth`` then gives the ground point below each head and
    the pixel where the camera sees it.
    """

    def __init__(self, fld: Field, camera_model: CameraModel | None = None, seed: int = 0,
                 style: str = "auto", weeds_per_m2: float = 3.0, stones_per_m2: float = 30.0,
                 straw_per_m2: float = 4.0, chunk_cache: int = 3,
                 variety: Variety | str | None = None, head_height_m: float = 0.0) -> None:
        if style not in ("auto", "young", "mature"):
            raise ValueError(f"style {style!r} must be 'auto', 'young' or 'mature'")
        look = variety_of(variety)
        if not 0.0 <= head_height_m < 0.9 * (camera_model or CameraModel()).position[2]:
            raise ValueError(f"head_height_m {head_height_m} must be >= 0 and below the camera")
        self.variety = look
        self.head_height_m = float(head_height_m)
        self.field = fld
        self.camera = camera_model or CameraModel()
        self.seed = int(seed) % (2**63)  # SeedSequence needs a non-negative seed
        spacing = _median_spacing(fld.lettuce)
        self.spacing = spacing
        self.mature = style == "mature" or (style == "auto" and spacing < 0.40)
        self.style = "mature" if self.mature else "young"
        rng = np.random.default_rng([self.seed, 0])
        lo, hi = (0.22, 0.30) if self.mature else (0.15, 0.22)
        if look.head_diameter_m is not None:
            lo, hi = look.head_diameter_m
        n = len(fld.lettuce)
        diam = rng.uniform(lo, hi, n)
        if self.mature:
            diam = np.minimum(diam, np.maximum(1.05 * spacing, 0.22))
        f_lo, f_hi = (0.45, 0.60)
        if look.ball_fraction is not None:
            f_lo, f_hi = look.ball_fraction
        ball = diam * rng.uniform(f_lo, f_hi, n)
        self.plants = [_Plant(float(p[0]), float(p[1]), 0.5 * float(d), 0.5 * float(b),
                              int(rng.integers(0, 2**62)))
                       for p, d, b in zip(fld.lettuce, diam, ball, strict=True)]
        self.head_radius = 0.5 * diam
        self.ball_radius = 0.5 * ball
        tone = rng.random()
        self.soil_bgr = np.array(_rgb(rng, (78, 58, 42), (170, 145, 112))) * (0.9 + 0.2 * tone)
        self.weeds_per_m2 = weeds_per_m2
        self.stones_per_m2 = stones_per_m2
        self.straw_per_m2 = straw_per_m2
        self._fine = _noise_tile(rng, 512, 1.0)
        self._coarse = _noise_tile(rng, 512, 24.0)
        self._chunks: OrderedDict[int, _Canvas] = OrderedDict()
        self._chunk_cache = max(1, chunk_cache)
        self._setup_lookup()
        self._vignette = self._vignette_map()
        noise_rng = np.random.default_rng([self.seed, 9])
        h, w = self.camera.intrinsics.height_px, self.camera.intrinsics.width_px
        self._noise = [noise_rng.standard_normal((h + 32, w + 32, 3)).astype(np.float32)
                       for _ in range(2)]

    # -- geometry -------------------------------------------------------------------------

    def _setup_lookup(self) -> None:
        """Per-pixel vehicle-frame ground point of the camera (fixed: the camera is rigid)."""
        w, h = self.camera.size
        uu, vv = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        ground = self.camera.pixel_to_ground(np.column_stack((uu.ravel(), vv.ravel())))
        rel = ground - self.camera.position[:2]
        far = ~np.isfinite(ground).all(axis=1) | (np.hypot(rel[:, 0], rel[:, 1]) > 6.0)
        ground[far] = np.nan
        self._sky = far.reshape(h, w)
        ground[far] = 1.0e4  # maps outside every chunk
        self._lookup = ground.reshape(h, w, 2).astype(np.float32)
        self._lookup_top = self._lookup
        if self.head_height_m > 0.0:
            top = self.camera.pixel_to_ground(np.column_stack((uu.ravel(), vv.ravel())),
                                              self.head_height_m)
            top[far | ~np.isfinite(top).all(axis=1)] = 1.0e4
            self._lookup_top = top.reshape(h, w, 2).astype(np.float32)
        ok = ground[~far]
        if len(ok) == 0:
            raise ValueError("the camera does not see the ground")
        c = self.camera.position[:2]
        self._reach = float(np.max(np.hypot(ok[:, 0] - c[0], ok[:, 1] - c[1]))) + 0.05
        self._look_centre = c
        self._x0 = float(np.min(self.field.lettuce[:, 0])) - self._reach - 0.4
        self._x1 = float(np.max(self.field.lettuce[:, 0])) + self._reach + 0.4
        self._chunk_len = max(2.6, 2.0 * self._reach + 1.3)
        self._stride = self._chunk_len - 2.0 * self._reach

    def _vignette_map(self) -> np.ndarray:
        """Lens fall-off, cos^4 of the off-axis angle (1 on the axis), (h, w, 3) float32."""
        k = self.camera.intrinsics
        uu, vv = np.meshgrid((np.arange(k.width_px) - k.cx) / k.fx,
                             (np.arange(k.height_px) - k.cy) / k.fy)
        cos2 = 1.0 / (1.0 + uu * uu + vv * vv)
        v = (cos2 * cos2).astype(np.float32)
        return cv2.merge((v, v, v))

    def _chunk_for(self, centre_y: float) -> tuple[int, _Canvas]:
        k = math.floor((centre_y - self._reach) / self._stride)
        if k in self._chunks:
            self._chunks.move_to_end(k)
            return k, self._chunks[k]
        canvas = self._paint_chunk(k)
        self._chunks[k] = canvas
        while len(self._chunks) > self._chunk_cache:
            self._chunks.popitem(last=False)
        return k, canvas

    # -- painting ---------------------------------------------------------------------------

    def _paint_chunk(self, k: int) -> _Canvas:
        y0 = k * self._stride
        y1 = y0 + self._chunk_len
        x0 = math.floor(self._x0 / RES_M) * RES_M
        width = math.ceil((self._x1 - x0) / RES_M) + 1
        height = math.ceil((y1 - y0) / RES_M) + 1
        y1 = y0 + (height - 1) * RES_M
        cv = _Canvas(x0, y1, width, height)
        cv.color[:] = np.clip(self.soil_bgr, 0, 255).astype(np.uint8)
        margin = 0.5
        _paint_clutter(cv, x0, x0 + width * RES_M, y0, y1, self.seed, self.soil_bgr,
                       self.stones_per_m2, self.straw_per_m2)
        self._paint_weeds(cv, x0, x0 + width * RES_M, y0, y1)
        # plants raised above the ground: a second, transparent canvas (see render)
        top = _Canvas(x0, y1, width, height) if self.head_height_m > 0.0 else cv
        # overlap order between neighbours: pseudo-random but fixed (by plant seed)
        order = sorted(range(len(self.plants)), key=lambda i: self.plants[i].seed)
        if self.mature:
            self._paint_filler(top, y0 - margin, y1 + margin)
        for i in order:
            p = self.plants[i]
            if y0 - margin <= p.y <= y1 + margin:
                _paint_plant(top, p, self.mature, self.spacing, self.variety)
        self._texture(cv)
        if top is not cv:
            # premultiplied alpha: colour and coverage are blurred alike by _texture
            plant = (top.material == _LEAF) | (top.material == _BALL)
            top.alpha = cv2.GaussianBlur(np.where(plant, np.float32(255), np.float32(0)),
                                         (0, 0), 0.7).astype(np.uint8)
            self._texture(top)
            cv.top = top
        return cv

    def _paint_weeds(self, cv: _Canvas, x0: float, x1: float, y0: float, y1: float) -> None:
        for i, (x, y) in enumerate(self.field.weeds):
            if y0 - 0.1 <= y <= y1 + 0.1:
                _paint_weed(cv, float(x), float(y), [self.seed, 2, i])
        cell = 0.5
        for i in range(math.floor(x0 / cell), math.ceil(x1 / cell)):
            for j in range(math.floor(y0 / cell), math.ceil(y1 / cell)):
                rng = np.random.default_rng([self.seed, 4, i + 100000, j + 100000])
                for _ in range(rng.poisson(self.weeds_per_m2 * cell * cell)):
                    _paint_weed(cv, (i + rng.random()) * cell, (j + rng.random()) * cell,
                                int(rng.integers(0, 2**31)))

    def _paint_filler(self, cv: _Canvas, y0: float, y1: float) -> None:
        """Closed canopy: extra wrapper leaves between and beside the heads (bed +-0.26 m)."""
        cell = 0.04
        lettuce = self.field.lettuce
        if len(lettuce) == 0:
            return
        for j in range(math.floor(y0 / cell), math.ceil(y1 / cell)):
            rng = np.random.default_rng([self.seed, 5, j + 100000])
            y = (j + rng.random()) * cell
            near = lettuce[np.argmin(np.abs(lettuce[:, 1] - y))]
            if abs(near[1] - y) > 0.8 * self.spacing + 0.2:
                continue
            for _ in range(5):
                x = float(near[0]) + rng.uniform(-0.26, 0.26)
                a = rng.uniform(0, 2 * np.pi)
                ln = rng.uniform(0.08, 0.14)
                color = _rgb(rng, *(self.variety.filler_leaf_rgb or _GREEN_FILLER_LEAF))
                _paint_leaf(cv, np.array([x, y]), a, ln, ln * 0.85, color, rng)

    def _texture(self, cv: _Canvas) -> None:
        """Material-dependent texture from field-anchored periodic noise tiles."""
        h, w = cv.material.shape
        c0 = round(cv.x0 / RES_M)
        r0 = round(-cv.y1 / RES_M)

        def tiled(tile: np.ndarray) -> np.ndarray:
            th, tw = tile.shape
            rolled = np.roll(tile, (-(r0 % th), -(c0 % tw)), axis=(0, 1))
            return np.ascontiguousarray(np.tile(rolled, (h // th + 1, w // tw + 1))[:h, :w])

        lut_f = np.zeros(256, np.float32)
        lut_c = np.zeros(256, np.float32)
        lut_f[:5] = (0.16, 0.09, 0.015, 0.07, 0.06)  # soil, leaf, ball, weed, stone
        lut_c[:5] = (0.08, 0.06, 0.02, 0.04, 0.05)
        amp_f = cv2.LUT(cv.material, lut_f)
        amp_c = cv2.LUT(cv.material, lut_c)
        gain = cv2.add(cv2.multiply(amp_f, tiled(self._fine)),
                       cv2.multiply(amp_c, tiled(self._coarse)))
        gain += np.float32(1.0)
        img = cv2.multiply(cv.color.astype(np.float32), cv2.merge((gain, gain, gain)))
        img = cv2.GaussianBlur(img, (0, 0), 0.7)
        np.clip(img, 0.0, 255.0, out=img)
        cv.color = img.astype(np.uint8)

    # -- frames -----------------------------------------------------------------------------

    def _gain_map(self, cond: RenderConditions) -> np.ndarray | None:
        """Per-pixel (b, g, r) gains: exposure x white balance x a soft bluish shadow.

        None when the gain is uniform (no shadow); built at 1/8 resolution and upsampled.
        """
        if cond.shadow >= 0.999:
            return None
        w, h = self.camera.size
        rng = np.random.default_rng(cond.shadow_seed)
        small = np.ones((max(h // 8, 2), max(w // 8, 2)), np.float32)
        sh, sw = small.shape
        n = int(rng.integers(3, 6))
        pts = rng.uniform((-0.3 * sw, -0.3 * sh), (1.3 * sw, 1.3 * sh), (n, 2))
        hull = cv2.convexHull(pts.astype(np.float32)).astype(np.int32)
        cv2.fillConvexPoly(small, hull, float(cond.shadow))
        small = cv2.GaussianBlur(small, (0, 0), rng.uniform(0.8, 2.5))
        gain = np.float32(cond.illumination) * np.array(cond.tint, np.float32)
        blue = np.float32(1.25) - np.float32(0.25) * small  # shadows are lit by the sky
        small3 = cv2.merge((small * blue * gain[0], small * gain[1], small * gain[2]))
        return cv2.resize(small3, (w, h), interpolation=cv2.INTER_LINEAR)

    def render(self, pose: Pose, conditions: RenderConditions | None = None,
               frame: int = 0) -> RenderedFrame:
        """The camera image (BGR uint8) with the vehicle at ``pose``, and its ground truth.

        ``frame`` selects the sensor-noise pattern (deterministic per frame number).
        """
        cond = conditions or RenderConditions()
        c, s = math.cos(pose.theta), math.sin(pose.theta)
        look = self._look_centre
        centre_y = pose.y + s * look[0] + c * look[1]
        _, cv = self._chunk_for(centre_y)
        a = np.array([[c / RES_M, -s / RES_M, (pose.x - cv.x0) / RES_M],
                      [-s / RES_M, -c / RES_M, (cv.y1 - pose.y) / RES_M]], np.float32)
        maps = cv2.transform(self._lookup, a)
        img = cv2.remap(cv.color, maps, None, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
        shadows = cond.cast_shadow < 0.999
        material = (cv2.remap(cv.material, maps, None, cv2.INTER_NEAREST,
                              borderMode=cv2.BORDER_REFLECT) if shadows else None)
        if cv.top is not None and cv.top.alpha is not None:
            maps_top = cv2.transform(self._lookup_top, a)
            top = cv2.remap(cv.top.color, maps_top, None, cv2.INTER_LINEAR,
                            borderMode=cv2.BORDER_REFLECT)
            alpha = cv2.remap(cv.top.alpha, maps_top, None, cv2.INTER_LINEAR,
                              borderMode=cv2.BORDER_REFLECT)
            keep = cv2.merge([(np.float32(255) - alpha.astype(np.float32))
                              * np.float32(1.0 / 255.0)] * 3)
            img = cv2.add(cv2.multiply(img.astype(np.float32), keep),
                          top.astype(np.float32))
            img = np.clip(img, 0.0, 255.0).astype(np.uint8)
            if material is not None:
                top_mat = cv2.remap(cv.top.material, maps_top, None, cv2.INTER_NEAREST,
                                    borderMode=cv2.BORDER_REFLECT)
                material = np.where(alpha > 127, top_mat, material)
        if self._sky.any():
            img[self._sky] = (200, 170, 150)
        if cond.blur_px > 1:
            img = cv2.blur(img, (1, int(cond.blur_px)))
        img = self._expose(img, cond, frame, material)
        return RenderedFrame(img, self.truth(pose), cond)

    def _hard_shadows(self, cond: RenderConditions, material: np.ndarray | None
                      ) -> np.ndarray | None:
        """Light left per pixel (h, w) float32 in [0, 1] under the hard shadows of a low sun,
        or None without any: the plants' cast shadows and the machine's.

        A plant is a solid of height ``max(0.08 m, head height)``: its shadow on the soil is
        its footprint swept away from the sun over ``height / tan(elevation)``; the ball,
        standing 40 % of that above the leaves, shades the leaves over 40 % of the length.
        Plants outside the image cast none. The machine's shadow is a half-plane with a 3 px
        penumbra (its body is ~1 m above the ground)."""
        w, h = self.camera.size
        light = None
        if cond.cast_shadow < 0.999 and material is not None:
            rank = cv2.LUT(material, _SHADOW_RANK)
            height = max(0.08, self.head_height_m)
            centre = np.array([[0.5 * (w - 1), 0.5 * (h - 1)]])
            gsd = float(self.camera.metres_per_pixel(centre)[0])
            length = height / math.tan(math.radians(max(5.0, cond.sun_elevation_deg))) / gsd
            plant = _sweep(np.where(rank >= 1, np.uint8(1), np.uint8(0)), length,
                           cond.sun_azimuth_rad)
            ball = _sweep(np.where(rank >= 2, np.uint8(1), np.uint8(0)), 0.4 * length,
                          cond.sun_azimuth_rad)
            mask = (((rank == 0) & (plant > 0)) | ((rank == 1) & (ball > 0))).astype(np.float32)
            mask = cv2.GaussianBlur(mask, (0, 0), 0.8)
            light = np.float32(1.0) - np.float32(1.0 - cond.cast_shadow) * mask
        if cond.machine_shadow < 0.999:
            rng = np.random.default_rng([cond.shadow_seed, 11])
            ang = rng.uniform(0, 2 * np.pi)
            nu, nv = math.cos(ang), math.sin(ang)
            pu, pv = rng.uniform(0.3 * w, 0.7 * w), rng.uniform(0.3 * h, 0.7 * h)
            uu, vv = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
            side = (uu - np.float32(pu)) * np.float32(nu) + (vv - np.float32(pv)) * np.float32(nv)
            mask = cv2.GaussianBlur(np.where(side > 0, np.float32(1), np.float32(0)), (0, 0), 3.0)
            m = np.float32(1.0) - np.float32(1.0 - cond.machine_shadow) * mask
            light = m if light is None else np.minimum(light, m)
        return light

    def _expose(self, img: np.ndarray, cond: RenderConditions, frame: int,
                material: np.ndarray | None = None) -> np.ndarray:
        """Apply exposure, white balance, shadows and sensor noise; clip, then cast to uint8.
        ``material`` (per-pixel labels of what is seen) places the plants' cast shadows."""
        h, w = img.shape[:2]
        out = cv2.multiply(img.astype(np.float32), self._vignette)
        gain_map = self._gain_map(cond)
        if gain_map is None:
            gain = np.float32(cond.illumination) * np.array(cond.tint, np.float32)
            out = cv2.multiply(out, (float(gain[0]), float(gain[1]), float(gain[2]), 0.0))
        else:
            out = cv2.multiply(out, gain_map)
        light = self._hard_shadows(cond, material)
        if light is not None:
            blue = np.float32(1.25) - np.float32(0.25) * light  # the sky lights the shadows
            out = cv2.multiply(out, cv2.merge((light * blue, light, light)))
        if cond.noise_sigma > 0:
            rng = np.random.default_rng([self.seed, 8, frame])
            bank = self._noise[int(rng.integers(0, len(self._noise)))]
            oy, ox = (int(v) for v in rng.integers(0, 32, 2))
            out = cv2.scaleAdd(bank[oy:oy + h, ox:ox + w], float(cond.noise_sigma), out)
        np.clip(out, 0.0, 255.0, out=out)
        return out.astype(np.uint8)

    def truth(self, pose: Pose) -> GroundTruth:
        """Heads whose ball is at least partly in the image, in the vehicle frame and pixels."""
        window, geometry = CameraWindow(), VehicleGeometry()
        z = self.head_height_m
        if len(self.field.lettuce):
            rel = field_to_vehicle(self.field.lettuce, pose)
            px = self.camera.ground_to_pixel(rel, z)
        else:
            rel = np.zeros((0, 2))
            px = np.zeros((0, 2))
        w, h = self.camera.size
        gsd = self.camera.metres_per_pixel(np.nan_to_num(px, nan=-1e4), z)
        margin = self.ball_radius / np.where(np.isfinite(gsd), gsd, 1.0)
        vis = (np.isfinite(px).all(axis=1) & (px[:, 0] > -margin) & (px[:, 0] < w - 1 + margin)
               & (px[:, 1] > -margin) & (px[:, 1] < h - 1 + margin))
        # share of each ball's disc (sampled on a grid, seen at its height) inside the image
        disc = _DISC[None, :, :] * self.ball_radius[vis, None, None] + rel[vis, None, :]
        dpx = self.camera.ground_to_pixel(disc.reshape(-1, 2), z).reshape(disc.shape)
        inside = ((dpx[..., 0] >= -0.5) & (dpx[..., 0] <= w - 0.5) & (dpx[..., 1] >= -0.5)
                  & (dpx[..., 1] <= h - 0.5))
        fraction = inside.mean(axis=1) if len(disc) else np.zeros(0)
        weeds = field_to_vehicle(self.field.weeds, pose) if len(self.field.weeds) else \
            np.zeros((0, 2))
        return GroundTruth(heads_vehicle=rel[vis], heads_px=px[vis],
                           ball_radius_m=self.ball_radius[vis],
                           head_radius_m=self.head_radius[vis],
                           in_window=window.contains(rel[vis], geometry),
                           index=np.flatnonzero(vis), weeds_vehicle=weeds,
                           closed_canopy=self.mature, visible_fraction=fraction)


# ---------------------------------------------------------------------------- closed loop


class RenderedCamera:
    """The ``Camera`` protocol through real pixels: render the frame, run LettuceDetector.

    ``observe`` returns the detected heads' vehicle-frame centres (metres) that lie inside the
    paper's camera window (``window``/``geometry``; pass ``window=None`` to keep every head
    seen). Frame conditions are drawn per frame from ``conditions`` (default: MILD), seeded.
    ``last_frame`` and ``last_result`` keep the latest image and DetectionResult for debugging.
    """

    def __init__(self, fld: Field, camera_model: CameraModel | None = None,
                 detector_params: DetectorParams | None = None, seed: int = 0,
                 style: str = "auto",
                 *, conditions: ConditionRanges | None = MILD,
                 geometry: VehicleGeometry | None = None,
                 window: CameraWindow | None = _WINDOW) -> None:
        from ..perception.detector import DetectorParams, LettuceDetector

        self.camera_model = camera_model or CameraModel()
        self.renderer = SceneRenderer(fld, self.camera_model, seed=seed, style=style)
        params = detector_params if detector_params is not None else DetectorParams()
        self.detector = LettuceDetector(params, self.camera_model)
        self.conditions = conditions
        self.geometry = geometry or VehicleGeometry()
        self.window = window
        self._rng = np.random.default_rng([int(seed) % (2**63), 7])
        self._frame = 0
        self.last_frame: RenderedFrame | None = None
        self.last_result: DetectionResult | None = None

    def observe(self, t_s: float, pose: Pose) -> Observation:
        """Render the view at ``pose`` and return the detected head centres (vehicle frame)."""
        cond = (draw_conditions(self._rng, self.conditions) if self.conditions is not None
                else RenderConditions())
        frame = self.renderer.render(pose, cond, self._frame)
        self._frame += 1
        result = self.detector.detect(frame.image, "bgr8")
        self.last_frame, self.last_result = frame, result
        pts = np.array([[hd.x, hd.y] for hd in result.heads], dtype=float).reshape(-1, 2)
        if self.window is not None and len(pts):
            pts = pts[self.window.contains(pts, self.geometry)]
        return Observation(float(t_s), pts)
