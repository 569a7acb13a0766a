"""Held-out scene generator: top-down camera frames of a lettuce row, with ground truth.

Written from the issue text, ``config/camera.yaml`` and the README only, WITHOUT reading the
package's detector, its renderer or their tests. It shares no code with the package: the
pinhole projection, the plant model, the soil, the lighting and the camera effects are all
its own. Frames made here must never be used to tune the detector.

Geometry (vehicle frame ``base_link``: x right, y forward, z up, metres). The camera sits at
``(CAM_X, CAM_Y, CAM_H)`` = (0, 1.14, 1.00) m and looks straight down with the image top
forward (u grows with x, v grows as y decreases); an oblique frame tilts the optical axis
forward by ``tilt_rad`` about the camera's x axis. Intrinsics 640 x 480 px, fx = fy = 630 px,
principal point (319.5, 239.5) px, no distortion (pixel centres at integer coordinates).

Rendering is "2.5-D" and exact in perspective: every horizontal surface (soil at z = 0, leaf
layers at a few heights) is drawn in its own plane raster and mapped into the image with the
plane's homography ``K [r1 r2 z r3 - R C]``; the head balls are spheroids ray-cast per pixel.
A descending ray meets higher surfaces first, so compositing from the lowest level to the
highest (ball fragments inserted between the levels by their hit height) is correct.

Truth per plant (``HeadTruth``): the ground point under the head centre (x, y) in metres, the
pixel where the head centre appears (centroid of the ball's full, unoccluded and unclipped
silhouette; for a young plant without ball the projection of the rosette centre at 3 cm),
the visible fraction (share of the plant's disc, diameter = wrapper-leaf span, at 3 cm
height, whose projection falls inside the frame), and the ball's radius in pixels.
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass, field

import cv2
import numpy as np

WIDTH_PX = 640
HEIGHT_PX = 480
FX_PX = 630.0
FY_PX = 630.0
CX_PX = 319.5
CY_PX = 239.5
CAM_X_M = 0.0
CAM_Y_M = 1.14
CAM_H_M = 1.0

#: Heights (m) of the leaf layers; a leaf segment is drawn at the nearest level.
LEVELS_M = (0.012, 0.03, 0.048, 0.066, 0.084, 0.102, 0.12)
#: Plane-raster resolution (m per raster pixel); the image is ~1.59 mm/px at the ground.
RASTER_RES_M = 0.00145
#: Height (m) at which a plant's disc is projected for its visible fraction.
DISC_HEIGHT_M = 0.03

CONDITIONS = (
    "baseline_easy",
    "border",
    "shadow",
    "exposure",
    "oblique",
    "overcast",
    "closed_canopy",
    "pale_centres",
    "young",
    "weeds_clutter",
)


# --------------------------------------------------------------------------------------------
# Camera: own pinhole model
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PinholeCamera:
    """Pinhole camera over flat ground; ``tilt_rad`` > 0 tilts the optical axis forward."""

    tilt_rad: float = 0.0
    x_m: float = CAM_X_M
    y_m: float = CAM_Y_M
    height_m: float = CAM_H_M
    fx: float = FX_PX
    fy: float = FY_PX
    cx: float = CX_PX
    cy: float = CY_PX
    width: int = WIDTH_PX
    height: int = HEIGHT_PX

    @property
    def K(self) -> np.ndarray:
        """3 x 3 intrinsic matrix (px)."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def R(self) -> np.ndarray:
        """World (vehicle frame) -> camera rotation; rows are the camera axes in the world."""
        t = self.tilt_rad
        x_c = [1.0, 0.0, 0.0]
        y_c = [0.0, -math.cos(t), -math.sin(t)]
        z_c = [0.0, math.sin(t), -math.cos(t)]
        return np.array([x_c, y_c, z_c])

    @property
    def centre(self) -> np.ndarray:
        """Optical centre (m) in the vehicle frame."""
        return np.array([self.x_m, self.y_m, self.height_m])

    def project(self, pts: np.ndarray) -> np.ndarray:
        """Project (N, 3) world points (m) to (N, 2) pixels; NaN behind the camera."""
        p = (np.asarray(pts, float) - self.centre) @ self.R.T
        z = p[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = self.fx * p[:, 0] / z + self.cx
            v = self.fy * p[:, 1] / z + self.cy
        bad = z <= 1e-9
        u[bad] = np.nan
        v[bad] = np.nan
        return np.stack([u, v], axis=1)

    def rays(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """World-frame ray directions (..., 3) through pixels (u, v), not normalised."""
        d_c = np.stack([(u - self.cx) / self.fx, (v - self.cy) / self.fy, np.ones_like(u)], -1)
        return d_c @ self.R  # R^T d_c for row vectors

    def pixel_to_plane(self, u: np.ndarray, v: np.ndarray, z: float = 0.0) -> np.ndarray:
        """Intersect the rays through (u, v) px with the plane at height z (m): (..., 2) m."""
        d = self.rays(np.asarray(u, float), np.asarray(v, float))
        t = (self.height_m - z) / (-d[..., 2])
        return np.stack([self.x_m + t * d[..., 0], self.y_m + t * d[..., 1]], -1)

    def plane_homography(self, z: float = 0.0) -> np.ndarray:
        """3 x 3 homography mapping (X, Y, 1) on the plane at height z (m) to pixels."""
        r = self.R
        cols = np.column_stack([r[:, 0], r[:, 1], z * r[:, 2] - r @ self.centre])
        return self.K @ cols

    def footprint(self, z: float = 0.0) -> np.ndarray:
        """(4, 2) corners (m) of the image's footprint on the plane at height z."""
        u = np.array([-0.5, self.width - 0.5, self.width - 0.5, -0.5])
        v = np.array([-0.5, -0.5, self.height - 0.5, self.height - 0.5])
        return self.pixel_to_plane(u, v, z)


# --------------------------------------------------------------------------------------------
# Scene description
# --------------------------------------------------------------------------------------------
@dataclass
class Plant:
    """One lettuce plant. Positions and sizes in metres, colours as linear RGB albedo."""

    x: float
    y: float
    diameter: float
    has_ball: bool
    ball_x: float
    ball_y: float
    ball_a: float  # horizontal semi-axis along ball_yaw (m)
    ball_b: float  # horizontal semi-axis across (m)
    ball_c: float  # vertical semi-axis (m)
    ball_top: float  # height of the ball's top above ground (m)
    ball_yaw: float
    wrapper_rgb: np.ndarray
    inner_rgb: np.ndarray
    ball_edge_rgb: np.ndarray
    ball_top_rgb: np.ndarray
    pale_rgb: np.ndarray
    pale_strength: float
    red_tint: float
    seed: int


@dataclass
class HeadTruth:
    """Ground truth for one plant in (or touching) the frame."""

    u: float  # px, where the head centre appears
    v: float  # px
    x: float  # m, ground point under the head centre, vehicle frame
    y: float  # m
    visible_fraction: float  # 0..1 of the plant disc inside the frame
    ball_radius_px: float  # mean silhouette radius of the ball (0 without ball)
    has_ball: bool
    diameter_m: float  # wrapper-leaf span
    top_height_m: float  # ball top (or rosette top) above ground


@dataclass
class SceneSpec:
    """Everything random about one frame, drawn from the condition's ranges."""

    condition: str
    tilt_rad: float = 0.0
    sun_zenith: float = math.radians(35)
    sun_azimuth: float = 0.0
    overcast: bool = False
    shadow_bands: list[tuple[float, float, float, float]] = field(default_factory=list)
    exposure: float = 1.0
    wb_gains: tuple[float, float, float] = (1.0, 1.0, 1.0)
    vignetting: float = 0.15
    haze: float = 0.0
    noise_sigma: float = 2.0
    jpeg_quality: int | None = None
    motion_blur_px: int = 0
    soil: str = "brown"
    variety: str = "iceberg"
    diameter_range: tuple[float, float] = (0.15, 0.30)
    spacing_range: tuple[float, float] = (0.25, 0.45)
    ball_fraction_range: tuple[float, float] = (0.33, 0.7)
    top_range: tuple[float, float] = (0.10, 0.20)
    pale_range: tuple[float, float] = (0.0, 0.3)
    young: bool = False
    closed: bool = False
    row_x: float = 0.0
    row_jitter: float = 0.02
    edge_head_y: float | None = None
    neighbour_rows: tuple[float, ...] = ()
    weeds: float = 0.3
    stones: float = 0.3
    straw: float = 0.2
    clods: float = 0.5


@dataclass
class Frame:
    """A rendered frame (BGR uint8, 480 x 640) with its truth and scene description."""

    image: np.ndarray
    heads: list[HeadTruth]
    camera: PinholeCamera
    spec: SceneSpec
    seed: tuple[int, ...]
    top_label: np.ndarray  # (H, W) int16: 0 soil/clutter, 1 leaf, 2 + i ball of plant i
    plants: list[Plant]


# --------------------------------------------------------------------------------------------
# Helpers
# --------------------------------------------------------------------------------------------
def _lin(rgb: tuple[float, float, float] | np.ndarray) -> np.ndarray:
    """sRGB 0-255 -> linear 0-1 (gamma 2.2)."""
    return (np.asarray(rgb, float) / 255.0) ** 2.2


def _jit(rng: np.random.Generator, rgb: tuple[float, float, float], amount: float) -> np.ndarray:
    """Random variation of an sRGB colour (multiplicative, per channel)."""
    c = np.asarray(rgb, float) * (1.0 + rng.uniform(-amount, amount, 3))
    return np.clip(c, 0, 255)


def _fractal(rng: np.random.Generator, h: int, w: int, base: int, octaves: int) -> np.ndarray:
    """Fractal value noise (h, w) float32, ~zero mean, unit-ish std; ``base`` px coarsest."""
    out = np.zeros((h, w), np.float32)
    amp, cell, total = 1.0, float(base), 0.0
    for _ in range(octaves):
        gh, gw = max(2, int(h / cell) + 2), max(2, int(w / cell) + 2)
        g = rng.standard_normal((gh, gw)).astype(np.float32)
        out += amp * cv2.resize(g, (w, h), interpolation=cv2.INTER_CUBIC)
        total += amp * amp
        amp *= 0.55
        cell /= 2.0
        if cell < 2.0:
            break
    return out / math.sqrt(total)


def _sunflower(n: int) -> np.ndarray:
    """(n, 2) points filling the unit disc uniformly (Vogel's spiral)."""
    k = np.arange(n) + 0.5
    r = np.sqrt(k / n)
    a = k * math.pi * (3 - math.sqrt(5))
    return np.stack([r * np.cos(a), r * np.sin(a)], 1)


_DISC = _sunflower(800)


def visible_fraction(cam: PinholeCamera, x: float, y: float, diameter: float) -> float:
    """Share of the plant disc (m, at DISC_HEIGHT_M) whose projection is inside the frame."""
    pts = np.column_stack(
        [x + _DISC[:, 0] * diameter / 2, y + _DISC[:, 1] * diameter / 2,
         np.full(len(_DISC), DISC_HEIGHT_M)]
    )
    uv = cam.project(pts)
    inside = (
        (uv[:, 0] >= -0.5) & (uv[:, 0] < cam.width - 0.5)
        & (uv[:, 1] >= -0.5) & (uv[:, 1] < cam.height - 0.5)
    )
    return float(np.mean(inside))


# --------------------------------------------------------------------------------------------
# Condition specs
# --------------------------------------------------------------------------------------------
_SOILS = ("brown", "grey", "wet", "sandy")
_VARIETIES = ("iceberg", "iceberg", "romaine", "red_tinged", "butterhead")


def make_spec(condition: str, rng: np.random.Generator) -> SceneSpec:
    """Draw one frame's scene parameters for ``condition``."""
    if condition not in CONDITIONS:
        raise ValueError(f"unknown condition {condition!r}; one of {CONDITIONS}")
    s = SceneSpec(condition=condition)
    s.sun_zenith = math.radians(rng.uniform(20, 45))
    s.sun_azimuth = rng.uniform(0, 2 * math.pi)
    s.exposure = rng.uniform(0.85, 1.15)
    s.wb_gains = tuple(float(g) for g in rng.uniform(0.92, 1.08, 3))  # type: ignore[assignment]
    s.vignetting = rng.uniform(0.05, 0.3)
    s.noise_sigma = rng.uniform(1.0, 3.5)
    s.jpeg_quality = int(rng.integers(40, 81)) if rng.random() < 0.5 else None
    s.motion_blur_px = int(rng.integers(3, 8)) if rng.random() < 0.25 else 0
    s.soil = str(rng.choice(_SOILS))
    s.variety = str(rng.choice(_VARIETIES))
    s.row_x = rng.uniform(-0.04, 0.04)
    s.weeds = rng.uniform(0.0, 0.4)
    s.stones = rng.uniform(0.1, 0.5)
    s.straw = rng.uniform(0.0, 0.25)
    s.clods = rng.uniform(0.2, 0.8)
    if condition == "baseline_easy":
        s.noise_sigma = rng.uniform(0.8, 2.0)
        s.jpeg_quality = None
        s.motion_blur_px = 0
        s.weeds = rng.uniform(0.0, 0.15)
        s.straw = 0.0
    elif condition == "border":
        if rng.random() < 0.6:
            s.row_x = float(rng.choice([-1, 1])) * rng.uniform(0.36, 0.56)
        else:
            s.edge_head_y = float(rng.choice([0, 1]))  # a head on the top (1) / bottom (0) edge
    elif condition == "shadow":
        s.sun_zenith = math.radians(rng.uniform(58, 75))
        n_bands = int(rng.choice([0, 1, 1, 2]))
        for _ in range(n_bands):
            # (angle rad, offset m from the image centre's ground point, width m, softness m)
            s.shadow_bands.append(
                (rng.uniform(-0.5, 0.5) + (math.pi / 2 if rng.random() < 0.5 else 0.0),
                 rng.uniform(-0.3, 0.3), rng.uniform(0.08, 0.3), rng.uniform(0.005, 0.03))
            )
    elif condition == "exposure":
        s.exposure = float(np.exp(rng.uniform(math.log(0.4), math.log(1.8))))
    elif condition == "oblique":
        s.tilt_rad = math.radians(rng.uniform(10, 25))
    elif condition == "overcast":
        s.overcast = True
        s.haze = rng.uniform(0.03, 0.15)
        s.exposure = rng.uniform(0.8, 1.1)
    elif condition == "closed_canopy":
        s.closed = True
        s.diameter_range = (0.26, 0.30)
        s.spacing_range = (0.22, 0.27)
        s.weeds = 0.0
        s.neighbour_rows = tuple(
            float(sg) * rng.uniform(0.44, 0.56) for sg in (-1, 1) if rng.random() < 0.75
        )
    elif condition == "pale_centres":
        s.pale_range = (0.65, 0.95)
        s.variety = str(rng.choice(("iceberg", "iceberg", "butterhead", "romaine")))
    elif condition == "young":
        s.young = True
        s.diameter_range = (0.15, 0.21)
        s.top_range = (0.03, 0.06)
    elif condition == "weeds_clutter":
        s.weeds = rng.uniform(1.2, 2.2)
        s.stones = rng.uniform(0.6, 1.2)
        s.straw = rng.uniform(0.6, 1.2)
        s.clods = rng.uniform(0.8, 1.2)
    return s


# --------------------------------------------------------------------------------------------
# Plants
# --------------------------------------------------------------------------------------------
def _variety_colours(
    rng: np.random.Generator, variety: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
    """sRGB colours (wrapper, inner, ball edge, ball top) and red tint for a variety."""
    red = 0.0
    if variety == "romaine":
        wrap, inner = (55, 110, 40), (90, 150, 60)
        edge, top = (120, 175, 75), (160, 200, 95)
    elif variety == "red_tinged":
        wrap, inner = (80, 105, 45), (110, 145, 65)
        edge, top = (140, 180, 85), (175, 200, 100)
        red = rng.uniform(0.3, 0.6)
    elif variety == "butterhead":
        wrap, inner = (85, 135, 50), (125, 170, 70)
        edge, top = (165, 200, 95), (195, 215, 110)
    else:  # iceberg
        wrap, inner = (70, 125, 50), (110, 160, 70)
        edge, top = (145, 190, 100), (180, 210, 120)
    return (_jit(rng, wrap, 0.12), _jit(rng, inner, 0.1), _jit(rng, edge, 0.08),
            _jit(rng, top, 0.07), red)


def make_plants(spec: SceneSpec, cam: PinholeCamera, rng: np.random.Generator) -> list[Plant]:
    """Plants along the row (x = spec.row_x) over the footprint plus a shadow margin."""
    fp = cam.footprint(0.0)
    y_lo, y_hi = fp[:, 1].min() - 0.5, fp[:, 1].max() + 0.5
    rows = [spec.row_x, *spec.neighbour_rows]
    plants: list[Plant] = []
    for ri, row_x in enumerate(rows):
        y = y_lo + rng.uniform(0, spec.spacing_range[1])
        if ri == 0 and spec.edge_head_y is not None:
            edge_y = fp[:, 1].max() if spec.edge_head_y > 0.5 else fp[:, 1].min()
            y = edge_y + rng.uniform(-0.07, 0.07)
            while y - spec.spacing_range[0] > y_lo:
                y -= rng.uniform(*spec.spacing_range)
        while y < y_hi:
            plants.append(_make_plant(spec, rng, row_x + rng.normal(0, spec.row_jitter), y))
            y += rng.uniform(*spec.spacing_range)
    return plants


def _make_plant(spec: SceneSpec, rng: np.random.Generator, x: float, y: float) -> Plant:
    """One plant at ground point (x, y) m."""
    variety = spec.variety if rng.random() < 0.85 else str(rng.choice(_VARIETIES))
    wrap, inner, edge, top, red = _variety_colours(rng, variety)
    d = rng.uniform(*spec.diameter_range)
    pale_s = rng.uniform(*spec.pale_range)
    pale = _jit(rng, (225, 232, 185), 0.05)
    if spec.young:
        return Plant(x, y, d, False, x, y, 0.0, 0.0, 0.0, rng.uniform(*spec.top_range), 0.0,
                     _lin(wrap), _lin(inner), _lin(edge), _lin(top), _lin(pale), 0.0, red,
                     int(rng.integers(1 << 31)))
    frac = rng.uniform(*spec.ball_fraction_range)
    a = frac * d / 2
    aspect = rng.uniform(1.15, 1.32) if variety == "romaine" else rng.uniform(1.0, 1.12)
    b = a / math.sqrt(aspect)
    a = a * math.sqrt(aspect)
    top_h = rng.uniform(*spec.top_range)
    c = min(rng.uniform(0.75, 1.0) * math.sqrt(a * b), top_h - 0.02)
    off = rng.normal(0, 0.006, 2)
    return Plant(x, y, d, True, x + off[0], y + off[1], a, b, c, top_h, rng.uniform(0, math.pi),
                 _lin(wrap), _lin(inner), _lin(edge), _lin(top), _lin(pale), pale_s, red,
                 int(rng.integers(1 << 31)))


@dataclass
class _Segment:
    """A leaf segment polygon (m, ground XY) at a height (m) with its albedo and light."""

    poly: np.ndarray
    z: float
    rgb: np.ndarray
    light: float  # direct-sun factor n . s (0..1)
    veins: np.ndarray  # (n, 5): x0, y0, x1, y1 (m), width (m)
    bbox: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)  # x0, y0, x1, y1 (m)

    def __post_init__(self) -> None:
        lo, hi = self.poly.min(axis=0), self.poly.max(axis=0)
        self.bbox = (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))


def _leaf_segments(p: Plant, sun: np.ndarray, closed: bool = False) -> list[_Segment]:
    """The plant's leaves as polygon segments: outer whorls low, inner whorls higher."""
    rng = np.random.default_rng(p.seed)
    segs: list[_Segment] = []
    R = p.diameter / 2
    if p.has_ball:
        ball_r = math.sqrt(p.ball_a * p.ball_b)
        whorls = [  # (n leaves, length factor, base height, tip height, colour mix to inner)
            (int(rng.integers(6, 10)) + 2 * closed, 1.0, 0.05, 0.012, 0.0),
            (int(rng.integers(5, 8)), max(rng.uniform(0.72, 0.88), ball_r / R + 0.12), 0.08,
             0.03, 0.4),
            (int(rng.integers(3, 6)), max(rng.uniform(0.5, 0.66), ball_r / R + 0.05),
             min(0.1, p.ball_top - 0.03), 0.055, 0.75),
        ]
    else:
        whorls = [
            (int(rng.integers(5, 8)), 1.0, 0.03, 0.012, 0.15),
            (int(rng.integers(4, 6)), rng.uniform(0.55, 0.75), p.ball_top, 0.025, 0.55),
            (int(rng.integers(3, 5)), rng.uniform(0.22, 0.32), p.ball_top + 0.01, p.ball_top,
             1.3),
        ]
    phase0 = rng.uniform(0, 2 * math.pi)
    for wi, (n, lf, zb, zt, mix) in enumerate(whorls):
        phase = phase0 + wi * math.pi / n + rng.uniform(-0.3, 0.3)
        for k in range(n):
            ang = phase + 2 * math.pi * k / n + rng.normal(0, 0.15)
            length = R * lf * rng.uniform(0.88, 1.06) * (1.2 if closed and wi == 0 else 1.0)
            width = length * rng.uniform(0.8, 1.15)
            r0 = 0.0 if (wi == 2 and not p.has_ball) else R * 0.05
            base_rgb = p.wrapper_rgb * (1 - min(mix, 1)) + p.inner_rgb * min(mix, 1)
            if mix > 1:  # heart leaves of a young plant: paler still
                base_rgb = base_rgb * 0.65 + p.ball_top_rgb * 0.35
            base_rgb = base_rgb * rng.uniform(0.85, 1.15)
            tilt = rng.uniform(0.1, 0.55)  # leaf normal tilt (rad) ...
            taz = ang + rng.normal(0, 0.6)  # ... mostly outwards
            n_vec = np.array([math.sin(tilt) * math.cos(taz), math.sin(tilt) * math.sin(taz),
                              math.cos(tilt)])
            light = max(0.0, float(n_vec @ sun))
            segs.extend(_leaf(rng, p, ang, r0, length, width, zb, zt, base_rgb, light))
    return segs


def _leaf(rng: np.random.Generator, p: Plant, ang: float, r0: float, length: float,
          width: float, zb: float, zt: float, rgb: np.ndarray, light: float) -> list[_Segment]:
    """One obovate leaf with a wavy margin, cut into 3 segments (base high, tip low)."""
    n = 24
    t = np.linspace(0, 1, n)
    half = 0.5 * width * np.sin(np.pi * np.clip(t, 0, 1) ** 0.55) ** 0.7
    wav = 1 + 0.08 * np.sin(t * rng.uniform(14, 28) + rng.uniform(0, 6)) * (t > 0.2)
    half = half * wav
    along = r0 + t * (length - r0)
    ca, sa = math.cos(ang), math.sin(ang)
    cx, cy = p.x, p.y

    def world(a: np.ndarray, s: np.ndarray) -> np.ndarray:
        out = np.empty((len(a), 2))
        out[:, 0] = cx + a * ca - s * sa
        out[:, 1] = cy + a * sa + s * ca
        return out

    upper = world(along, half)
    lower = world(along, -half)
    segs: list[_Segment] = []
    cuts = [0, 8, 15, n - 1]
    red = p.red_tint
    bronze = _lin((120, 58, 55))  # red-leaf margins
    for si in range(3):
        i0, i1 = cuts[si], cuts[si + 1]
        poly = np.vstack([upper[i0:i1 + 1], lower[i0:i1 + 1][::-1]])
        tm = 0.5 * (t[i0] + t[i1])
        z = zb + (zt - zb) * tm
        col = rgb * (1.1 - 0.25 * tm)  # base paler, tip darker
        col = col * (1 - 0.25 * (1 - tm)) + p.inner_rgb * 0.25 * (1 - tm)
        if red > 0:
            col = col * (1 - red * tm**1.5) + bronze * red * tm**1.5
        jj = np.arange(i0, i1, 3)
        a0 = along[jj]
        lat0 = world(a0, np.zeros_like(a0))
        lat_u = world(a0 + 0.6 * half[jj], 0.8 * half[jj])
        lat_l = world(a0 + 0.6 * half[jj], -0.8 * half[jj])
        mid0 = world(along[i0:i0 + 1], np.zeros(1))[0]
        mid1 = world(along[i1:i1 + 1], np.zeros(1))[0]
        rows = [[*mid0, *mid1, 0.0024 * (1.2 - tm)]]
        for e in (lat_u, lat_l):
            rows.extend([[*lat0[q], *e[q], 0.0011] for q in range(len(jj))])
        segs.append(_Segment(poly, z, col, light, np.asarray(rows, float)))
    return segs


# --------------------------------------------------------------------------------------------
# Rendering
# --------------------------------------------------------------------------------------------
@dataclass
class _Grid:
    """A plane raster: pixel (j, i) <-> X = x0 + j res, Y = y1 - i res (m)."""

    x0: float
    y1: float
    res: float
    w: int
    h: int

    @property
    def A(self) -> np.ndarray:
        """3 x 3 raster px -> plane metres."""
        return np.array([[self.res, 0, self.x0], [0, -self.res, self.y1], [0, 0, 1.0]])

    def px(self, xy: np.ndarray) -> np.ndarray:
        """(N, 2) metres -> (N, 2) raster px (float)."""
        xy = np.asarray(xy, float)
        return np.column_stack([(xy[:, 0] - self.x0) / self.res, (self.y1 - xy[:, 1]) / self.res])


def _poly_i(grid: _Grid, xy: np.ndarray, shift: float = 0.0, sdir: np.ndarray | None = None
            ) -> np.ndarray:
    """Polygon (m) -> int32 raster px with 4 fractional bits, optionally shifted (m)."""
    px = np.empty_like(xy)
    k = 16.0 / grid.res
    dx = dy = 0.0
    if sdir is not None and shift:
        dx, dy = sdir[0] * shift, sdir[1] * shift
    px[:, 0] = (xy[:, 0] + dx - grid.x0) * k
    px[:, 1] = (grid.y1 - xy[:, 1] - dy) * k
    return np.round(px).astype(np.int32).reshape(-1, 1, 2)


class _Renderer:
    """Renders one SceneSpec (all randomness from rng)."""

    def __init__(self, spec: SceneSpec, cam: PinholeCamera, rng: np.random.Generator) -> None:
        self.spec, self.cam, self.rng = spec, cam, rng
        fp = cam.footprint(0.0)
        m = 0.02
        x0, x1 = fp[:, 0].min() - m, fp[:, 0].max() + m
        y0, y1 = fp[:, 1].min() - m, fp[:, 1].max() + m
        res = RASTER_RES_M
        self.grid = _Grid(x0, y1, res, math.ceil((x1 - x0) / res),
                          math.ceil((y1 - y0) / res))
        th, az = spec.sun_zenith, spec.sun_azimuth
        self.sun = np.array([math.sin(th) * math.cos(az), math.sin(th) * math.sin(az),
                             math.cos(th)])
        # shadow displacement per metre of height difference (ground XY, m)
        self.sdir = -self.sun[:2] / max(self.sun[2], 0.05)
        if spec.overcast:
            self.sun_rgb = np.zeros(3)
            self.amb_rgb = np.array([0.95, 1.0, 1.05]) * 1.0
        else:
            self.sun_rgb = np.array([1.0, 0.96, 0.88]) * 1.0
            self.amb_rgb = np.array([0.5, 0.6, 0.8]) * rng.uniform(0.28, 0.4)

    # ---- soil ---------------------------------------------------------------------------
    def soil(self, plants: list[Plant]) -> np.ndarray:
        """Soil radiance (h, w, 3) linear, with clutter, weeds and plant shadows."""
        g, s, rng = self.grid, self.spec, self.rng
        base = {
            "brown": (118, 92, 68), "grey": (112, 106, 98), "wet": (66, 52, 42),
            "sandy": (150, 128, 98),
        }[s.soil]
        base = _jit(rng, base, 0.1)
        n1 = _fractal(rng, g.h, g.w, 160, 4)
        n2 = _fractal(rng, g.h, g.w, 12, 4)
        alb = np.empty((g.h, g.w, 3), np.float32)
        lin = _lin(base)
        tone = 1 + 0.18 * n1 + 0.1 * n2
        for ch in range(3):
            alb[..., ch] = lin[ch] * tone
        # height field (m) for shading: fine roughness, furrows along y, clods
        hgt = 0.0025 * n2 + 0.006 * n1
        xs = g.x0 + np.arange(g.w) * g.res
        period = rng.uniform(0.18, 0.5)
        hgt += (0.012 * np.sin(2 * np.pi * xs / period + rng.uniform(0, 6)))[None, :].astype(
            np.float32)
        n_clods = int(s.clods * 220 * (g.w * g.h * g.res**2))
        hmap = np.zeros((g.h, g.w), np.float32)
        for _ in range(n_clods):
            c = (int(rng.uniform(0, g.w)), int(rng.uniform(0, g.h)))
            r = int(rng.uniform(0.004, 0.025) / g.res)
            cv2.ellipse(hmap, c, (r, int(r * rng.uniform(0.5, 1.0))), rng.uniform(0, 180), 0,
                        360, float(rng.uniform(0.4, 1.0)), -1)
            if rng.random() < 0.5:
                k = rng.uniform(0.75, 1.2)
                cv2.ellipse(alb, c, (r, int(r * 0.7)), rng.uniform(0, 180), 0, 360,
                            tuple(float(v) for v in lin * k), -1)
        hmap = cv2.GaussianBlur(hmap, (0, 0), 3)
        hgt += 0.012 * hmap
        # stones: grey-beige ellipses, raised
        n_st = int(s.stones * 90 * (g.w * g.h * g.res**2))
        smap = np.zeros((g.h, g.w), np.float32)
        for _ in range(n_st):
            c = (int(rng.uniform(0, g.w)), int(rng.uniform(0, g.h)))
            r = int(rng.uniform(0.004, 0.03) / g.res)
            ax = (r, max(1, int(r * rng.uniform(0.5, 0.95))))
            ang = rng.uniform(0, 180)
            col = _lin(_jit(rng, (150, 145, 135), 0.04) * rng.uniform(0.7, 1.25))
            cv2.ellipse(alb, c, ax, ang, 0, 360, tuple(float(v) for v in col), -1)
            cv2.ellipse(smap, c, ax, ang, 0, 360, float(r * g.res), -1)
        hgt += cv2.GaussianBlur(smap, (0, 0), 2) * 0.6
        # straw: thin pale lines
        n_sw = int(s.straw * 300 * (g.w * g.h * g.res**2))
        for _ in range(n_sw):
            p0 = np.array([rng.uniform(0, g.w), rng.uniform(0, g.h)])
            ln = rng.uniform(0.03, 0.12) / g.res
            a = rng.uniform(0, math.pi)
            p1 = p0 + ln * np.array([math.cos(a), math.sin(a)])
            col = _lin(_jit(rng, (205, 185, 120), 0.12))
            cv2.line(alb, tuple(int(v) for v in p0), tuple(int(v) for v in p1),
                     tuple(float(v) for v in col), max(1, int(rng.uniform(0.002, 0.004) / g.res)))
        # weeds: grass tufts and small broadleaf rosettes
        self._weeds(alb, plants)
        # shading from the height field
        gy, gx = np.gradient(hgt, g.res)  # gy is d/d(row) = -d/dY
        nx, ny, nz = -gx, gy, np.ones_like(hgt)
        norm = np.sqrt(nx * nx + ny * ny + 1)
        direct = np.clip((nx * self.sun[0] + ny * self.sun[1] + nz * self.sun[2]) / norm, 0, 1)
        shadow = self._ground_shadow(plants)
        ao = self._ambient_occlusion(plants)
        rad = np.empty_like(alb)
        for ch in range(3):
            rad[..., ch] = alb[..., ch] * (
                self.amb_rgb[ch] * ao + self.sun_rgb[ch] * direct * (1 - 0.88 * shadow)
            )
        return rad

    def _weeds(self, alb: np.ndarray, plants: list[Plant]) -> None:
        g, s, rng = self.grid, self.spec, self.rng
        area = g.w * g.h * g.res**2
        for _ in range(int(s.weeds * 25 * area)):  # grass tufts
            c = np.array([rng.uniform(0, g.w), rng.uniform(0, g.h)])
            col0 = _jit(rng, (95, 135, 55), 0.2)
            for _b in range(int(rng.integers(6, 25))):
                a = rng.uniform(0, 2 * math.pi)
                ln = rng.uniform(0.02, 0.09) / g.res
                p1 = c + ln * np.array([math.cos(a), math.sin(a)])
                col = _lin(_jit(rng, tuple(col0), 0.15))
                cv2.line(alb, tuple(int(v) for v in c), tuple(int(v) for v in p1),
                         tuple(float(v) for v in col), 1 + int(rng.random() < 0.4))
        for _ in range(int(s.weeds * 18 * area)):  # broadleaf weeds
            c = np.array([rng.uniform(0, g.w), rng.uniform(0, g.h)])
            size = rng.uniform(0.01, 0.045) / g.res
            col0 = _jit(rng, (60, 110, 40), 0.2)
            for k in range(int(rng.integers(2, 7))):
                a = rng.uniform(0, 360)
                off = size * 0.6 * np.array([math.cos(math.radians(a)), math.sin(math.radians(a))])
                col = _lin(_jit(rng, tuple(col0), 0.1)) * (1.0 + 0.1 * k)
                cv2.ellipse(alb, tuple(int(v) for v in c + off),
                            (max(1, int(size * 0.5)), max(1, int(size * 0.3))), a, 0, 360,
                            tuple(float(v) for v in col), -1)

    def _ground_shadow(self, plants: list[Plant]) -> np.ndarray:
        """Cast-shadow mask (h, w) float 0..1 on the soil: plants, balls and bands."""
        return self._shadow_at(0.0, plants, self._all_segments, self.grid)

    def _shadow_at(self, z: float, plants: list[Plant], segs: list[_Segment], g: _Grid
                   ) -> np.ndarray:
        """Cast-shadow mask (g.h, g.w) float 0..1 on the plane at height z (m)."""
        m = np.zeros((g.h, g.w), np.uint8)
        if not self.spec.overcast:
            gx0, gx1 = g.x0, g.x0 + g.w * g.res
            gy0, gy1 = g.y1 - g.h * g.res, g.y1
            for sg in segs:
                if sg.z <= z + 1e-4:
                    continue
                dx, dy = self.sdir * (sg.z - z)
                bx0, by0, bx1, by1 = sg.bbox
                if bx1 + dx < gx0 or bx0 + dx > gx1 or by1 + dy < gy0 or by0 + dy > gy1:
                    continue
                cv2.fillPoly(m, [_poly_i(g, sg.poly, sg.z - z, self.sdir)], 255, cv2.LINE_8, 4)
            tanth = float(np.linalg.norm(self.sdir))
            ang = math.degrees(math.atan2(-self.sdir[1], self.sdir[0]))
            for p in plants:
                if not p.has_ball or p.ball_top <= z:
                    continue
                hc = p.ball_top - p.ball_c
                cx, cy = np.array([p.ball_x, p.ball_y]) + self.sdir * max(hc - z, 0.0)
                r = math.sqrt(p.ball_a * p.ball_b)
                along = math.sqrt(r * r + (p.ball_c * tanth) ** 2)
                c = g.px(np.array([[cx, cy]]))[0]
                if not (-2000 < c[0] < 1e4 and -2000 < c[1] < 1e4):
                    continue
                cv2.ellipse(m, (round(c[0] * 16), round(c[1] * 16)),
                            (int(along / g.res * 16), int(r / g.res * 16)), ang, 0, 360,
                            255, -1, cv2.LINE_8, 4)
        out = m.astype(np.float32) * np.float32(1 / 255.0)
        out = cv2.GaussianBlur(out, (0, 0), 1.2)
        bands = self._bands(g)
        if bands is not None:
            out = np.maximum(out, bands)
        return out

    def _bands(self, g: _Grid) -> np.ndarray | None:
        """Hard shadow bands of the vehicle frame on a plane raster (float 0..1) or None."""
        if not self.spec.shadow_bands or self.spec.overcast:
            return None
        xs = (g.x0 + np.arange(g.w) * g.res).astype(np.float32)
        ys = (g.y1 - np.arange(g.h) * g.res).astype(np.float32)
        c = self.cam.pixel_to_plane(np.array([CX_PX]), np.array([CY_PX]), 0.0)[0]
        out = np.zeros((g.h, g.w), np.float32)
        for ang, off, width, soft in self.spec.shadow_bands:
            d = ((xs[None, :] - c[0]) * math.cos(ang) + (ys[:, None] - c[1]) * math.sin(ang)
                 - off)
            out = np.maximum(out, np.clip((width / 2 - np.abs(d)) / soft + 0.5, 0, 1))
        return out

    def band_at(self, xy: np.ndarray) -> np.ndarray:
        """Shadow-band value (0..1) at ground points (..., 2) m."""
        out = np.zeros(xy.shape[:-1], np.float32)
        if not self.spec.shadow_bands or self.spec.overcast:
            return out
        c = self.cam.pixel_to_plane(np.array([CX_PX]), np.array([CY_PX]), 0.0)[0]
        for ang, off, width, soft in self.spec.shadow_bands:
            d = (xy[..., 0] - c[0]) * math.cos(ang) + (xy[..., 1] - c[1]) * math.sin(ang) - off
            out = np.maximum(out, np.clip((width / 2 - np.abs(d)) / soft + 0.5, 0, 1))
        return out

    def _ambient_occlusion(self, plants: list[Plant]) -> np.ndarray:
        """Sky-light occlusion on the soil around plant bases (1 = open sky), blurred."""
        g = self.grid
        k = 4  # drawn and blurred at 1/4 resolution
        w, h = (g.w + k - 1) // k, (g.h + k - 1) // k
        m = np.zeros((h, w), np.float32)
        for p in plants:
            c = g.px(np.array([[p.x, p.y]]))[0] / k
            r = max(1, int(p.diameter * 0.42 / g.res / k))
            cv2.circle(m, (int(c[0]), int(c[1])), r, 1.0, -1)
        m = cv2.GaussianBlur(m, (0, 0), 0.03 / g.res / k)
        m = cv2.resize(m, (g.w, g.h), interpolation=cv2.INTER_LINEAR)
        return 1.0 - 0.55 * m

    # ---- leaf layers ----------------------------------------------------------------------
    def layers(self, plants: list[Plant]) -> list[tuple[float, _Grid, np.ndarray]]:
        """Per level: (z, crop grid, premultiplied radiance + alpha (h, w, 4)) rasters."""
        g, rng = self.grid, self.rng
        by_level: dict[int, list[_Segment]] = {}
        lv = np.asarray(LEVELS_M)
        for sg in self._all_segments:
            k = int(np.argmin(np.abs(sg.z - lv)))
            by_level.setdefault(k, []).append(sg)
        out = []
        for k in sorted(by_level):
            z = LEVELS_M[k]
            segs = by_level[k]
            allp = g.px(np.vstack([sg.poly for sg in segs]))
            j0 = max(int(allp[:, 0].min()) - 3, 0)
            i0 = max(int(allp[:, 1].min()) - 3, 0)
            j1 = min(int(allp[:, 0].max()) + 4, g.w)
            i1 = min(int(allp[:, 1].max()) + 4, g.h)
            if j1 <= j0 or i1 <= i0:
                continue
            cg = _Grid(g.x0 + j0 * g.res, g.y1 - i0 * g.res, g.res, j1 - j0, i1 - i0)
            alb = np.zeros((cg.h, cg.w, 3), np.float32)
            light = np.zeros((cg.h, cg.w), np.float32)
            alpha = np.zeros((cg.h, cg.w), np.float32)
            for sg in segs:
                pi = _poly_i(cg, sg.poly)
                col = tuple(float(v) for v in sg.rgb)
                cv2.fillPoly(alb, [pi], col, cv2.LINE_8, 4)
                cv2.fillPoly(light, [pi], float(sg.light), cv2.LINE_8, 4)
                cv2.fillPoly(alpha, [pi], 1.0, cv2.LINE_8, 4)
                cv2.polylines(alb, [pi], True, tuple(v * 0.75 for v in col), 1, cv2.LINE_8, 4)
                vcol = tuple(float(min(v * 1.3 + 0.03, 1.0)) for v in sg.rgb)
                q = np.round(cg.px(sg.veins[:, :2]) * 16).astype(np.int32)
                q1 = np.round(cg.px(sg.veins[:, 2:4]) * 16).astype(np.int32)
                for a_, b_, wd in zip(q, q1, sg.veins[:, 4], strict=True):
                    cv2.line(alb, (int(a_[0]), int(a_[1])), (int(b_[0]), int(b_[1])), vcol,
                             max(1, round(wd / cg.res)), cv2.LINE_8, 4)
            shadow = self._shadow_at(z, plants, self._all_segments, cg)
            direct = light * (1 - 0.85 * shadow)
            ao = 0.72 + 0.28 * min(1.0, z / 0.1)
            tex = (1 + 0.1 * _fractal(rng, cg.h, cg.w, 6, 3)) * alpha
            buf = np.empty((cg.h, cg.w, 4), np.float32)
            for ch in range(3):
                buf[..., ch] = alb[..., ch] * tex * (
                    self.amb_rgb[ch] * ao + self.sun_rgb[ch] * direct)
            buf[..., 3] = alpha
            out.append((z, cg, buf))
        return out

    # ---- balls ----------------------------------------------------------------------------
    def _ball_frame(self, p: Plant) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The ball's centre (m), world -> unit-sphere matrix M, and o = M (C - centre)."""
        hc = p.ball_top - p.ball_c
        cy_, sy_ = math.cos(p.ball_yaw), math.sin(p.ball_yaw)
        rot = np.array([[cy_, sy_, 0], [-sy_, cy_, 0], [0, 0, 1.0]])
        scale = np.array([1 / p.ball_a, 1 / p.ball_b, 1 / p.ball_c])
        M = scale[:, None] * rot
        c0 = np.array([p.ball_x, p.ball_y, hc])
        return c0, M, M @ (self.cam.centre - c0)

    def ball_hit(self, p: Plant, u: np.ndarray, v: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Ray / spheroid test at pixels (u, v): (discriminant, ray parameter t, rays)."""
        _, M, o = self._ball_frame(p)
        d = self.cam.rays(u, v)
        dd = d @ M.T
        A = np.einsum("...i,...i", dd, dd)
        B = dd @ o
        C = float(o @ o) - 1.0
        disc = B * B - A * C
        t = (-B - np.sqrt(np.maximum(disc, 0))) / A
        return disc, t, d

    def ball(self, p: Plant, u: np.ndarray, v: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Ray-cast the head ball at pixels (u, v): (hit mask, z of hit m, linear radiance).

        Rays that miss are shaded at their closest approach (the silhouette), so edge pixels
        that are only partly covered get a sensible colour.
        """
        c0, M, _ = self._ball_frame(p)
        disc, t, d = self.ball_hit(p, u, v)
        hit = disc > 0
        pts = self.cam.centre + t[..., None] * d
        q = (pts - c0) @ M.T
        n = q @ M  # M^T q as row vectors
        n = n / np.linalg.norm(n, axis=-1, keepdims=True)
        nz = np.clip(n[..., 2], 0, 1)
        # albedo: greener sides, lighter top, optional pale centre
        w_top = np.clip((nz - 0.2) / 0.8, 0, 1) ** 1.5
        alb = p.ball_edge_rgb * (1 - w_top[..., None]) + p.ball_top_rgb * w_top[..., None]
        pale = p.pale_strength * np.clip((nz - 0.55) / 0.4, 0, 1) ** 1.2
        alb = alb * (1 - pale[..., None]) + p.pale_rgb * pale[..., None]
        # wrapping leaf edges (dark line, lighter lip beside it) and veins on the ball
        rng = np.random.default_rng(p.seed + 7)
        phi = np.arctan2(n[..., 1], n[..., 0])
        rho = np.sqrt(n[..., 0] ** 2 + n[..., 1] ** 2)
        pattern = np.zeros_like(nz)
        lip = np.zeros_like(nz)
        fade = np.clip(rho * 2.2, 0, 1)
        for _ in range(int(rng.integers(5, 10))):
            ph = rng.uniform(-math.pi, math.pi)
            curl = rng.uniform(-1.6, 1.6)
            dphi = np.mod(phi - ph - curl * (1 - nz) + math.pi, 2 * math.pi) - math.pi
            x = dphi * rho
            pattern += np.exp(-((x / 0.04) ** 2)) * fade
            lip += np.exp(-(((x - 0.09) / 0.06) ** 2)) * fade
        k = int(rng.integers(9, 16))
        veins = np.cos(phi * k + 3 * rho) ** 16 * rho * 0.14
        alb = alb * ((1 - 0.28 * np.clip(pattern, 0, 1)) * (1 + 0.08 * np.clip(lip, 0, 1))
                     * (1 + veins))[..., None]
        # lighting: sky visibility, sun, a little gloss, darkening towards the rim
        ndots = np.clip(n @ self.sun, 0, 1)
        if self.spec.shadow_bands and not self.spec.overcast:
            ndots = ndots * (1 - 0.88 * self.band_at(pts[..., :2]))
        sky = 0.45 + 0.55 * nz
        rim = 0.55 + 0.45 * np.clip(nz / 0.45, 0, 1)
        view = -d / np.linalg.norm(d, axis=-1, keepdims=True)
        refl = 2 * (n @ self.sun)[..., None] * n - self.sun
        gloss = 0.04 * np.clip(np.einsum("...i,...i", refl, view), 0, 1) ** 30 * (ndots > 0)
        rad = alb * (self.amb_rgb * (sky * rim)[..., None]
                     + self.sun_rgb * (ndots * rim)[..., None]) + gloss[..., None] * self.sun_rgb
        return hit, pts[..., 2], rad

    def ball_bbox(self, p: Plant) -> tuple[int, int, int, int]:
        """Pixel bbox (u0, v0, u1, v1), unclipped, of the ball's silhouette."""
        hc = p.ball_top - p.ball_c
        r = max(p.ball_a, p.ball_b)
        corners = np.array([[p.ball_x + sx * r, p.ball_y + sy * r, hc + sz * p.ball_c]
                            for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
        uv = self.cam.project(corners)
        return (math.floor(np.nanmin(uv[:, 0])) - 2, math.floor(np.nanmin(uv[:, 1])) - 2,
                math.ceil(np.nanmax(uv[:, 0])) + 2, math.ceil(np.nanmax(uv[:, 1])) + 2)

    def _matters(self, p: Plant) -> bool:
        """Whether a plant or its shadow can reach the plane raster (else it is skipped)."""
        g = self.grid
        reach = p.diameter / 2 + 0.22 * float(np.linalg.norm(self.sdir)) + 0.02
        return (g.x0 - reach <= p.x <= g.x0 + g.w * g.res + reach
                and g.y1 - g.h * g.res - reach <= p.y <= g.y1 + reach)

    # ---- whole frame ----------------------------------------------------------------------
    def render(self, plants: list[Plant]) -> tuple[np.ndarray, np.ndarray, list[HeadTruth]]:
        """Linear radiance image (H, W, 3) RGB, top-label map and truth."""
        cam, g = self.cam, self.grid
        W, H = cam.width, cam.height
        self._all_segments = [s for p in plants if self._matters(p)
                              for s in _leaf_segments(p, self.sun, self.spec.closed)]
        soil = self.soil(plants)
        img = cv2.warpPerspective(soil, cam.plane_homography(0.0) @ g.A, (W, H),
                                  flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        label = np.zeros((H, W), np.int16)
        # balls: supersampled 2 x 2 inside the in-frame part of their bbox
        ball_rad = np.zeros((H, W, 3), np.float32)
        ball_a = np.zeros((H, W), np.float32)
        ball_z = np.full((H, W), -1.0, np.float32)
        ball_id = np.full((H, W), -1, np.int16)
        truths: list[HeadTruth] = []
        for i, p in enumerate(plants):
            vf = visible_fraction(cam, p.x, p.y, p.diameter)
            if not p.has_ball:
                if vf > 0:
                    uv = cam.project(np.array([[p.x, p.y, DISC_HEIGHT_M]]))[0]
                    truths.append(HeadTruth(float(uv[0]), float(uv[1]), p.x, p.y, vf, 0.0,
                                            False, p.diameter, p.ball_top))
                continue
            u0, v0, u1, v1 = self.ball_bbox(p)
            if vf <= 0 and (u1 < 0 or v1 < 0 or u0 >= W or v0 >= H):
                continue
            uu, vv = np.meshgrid(np.arange(u0, u1 + 1, dtype=float),
                                 np.arange(v0, v1 + 1, dtype=float))
            full_hit = self.ball_hit(p, uu, vv)[0] > 0
            if not full_hit.any():
                continue
            uc, vc = float(uu[full_hit].mean()), float(vv[full_hit].mean())
            r_px = math.sqrt(full_hit.sum() / math.pi)
            if vf > 0:
                truths.append(HeadTruth(uc, vc, p.ball_x, p.ball_y, vf, r_px, True, p.diameter,
                                        p.ball_top))
            cu0, cv0, cu1, cv1 = max(u0, 0), max(v0, 0), min(u1, W - 1), min(v1, H - 1)
            if cu0 > cu1 or cv0 > cv1:
                continue
            uu, vv = np.meshgrid(np.arange(cu0, cu1 + 1, dtype=float),
                                 np.arange(cv0, cv1 + 1, dtype=float))
            cov = np.zeros(uu.shape)
            for du, dv in ((-0.25, -0.25), (0.25, -0.25), (-0.25, 0.25), (0.25, 0.25)):
                cov += self.ball_hit(p, uu + du, vv + dv)[0] > 0
            cov /= 4
            m = cov > 0
            if not m.any():
                continue
            _, z, rad = self.ball(p, uu[m], vv[m])
            sl = (slice(cv0, cv1 + 1), slice(cu0, cu1 + 1))
            zfull = np.full(uu.shape, -1.0)
            zfull[m] = z
            take = m & (zfull > ball_z[sl])
            radfull = np.zeros((*uu.shape, 3))
            radfull[m] = rad
            ball_rad[sl][take] = radfull[take]
            ball_a[sl][take] = cov[take]
            ball_z[sl][take] = zfull[take]
            ball_id[sl][take] = i
        # composite from low to high
        prev_z = -1.0
        for z, cg, buf in self.layers(plants):
            self._composite_balls(img, label, ball_rad, ball_a, ball_z, ball_id, prev_z, z)
            M = cam.plane_homography(z) @ cg.A
            wr = cv2.warpPerspective(buf, M, (W, H), flags=cv2.INTER_LINEAR,
                                     borderMode=cv2.BORDER_CONSTANT, borderValue=0)
            a = wr[..., 3:4]
            img = img * (1 - a) + wr[..., :3]
            label[a[..., 0] > 0.5] = 1
            prev_z = z
        self._composite_balls(img, label, ball_rad, ball_a, ball_z, ball_id, prev_z, 10.0)
        return img.astype(np.float32), label, truths

    @staticmethod
    def _composite_balls(img: np.ndarray, label: np.ndarray, rad: np.ndarray, a: np.ndarray,
                         z: np.ndarray, ids: np.ndarray, z_lo: float, z_hi: float) -> None:
        m = (z > z_lo) & (z <= z_hi) & (a > 0)
        if not m.any():
            return
        am = a[m][:, None]
        img[m] = img[m] * (1 - am) + rad[m] * am
        lab = m & (a > 0.5)
        label[lab] = (2 + ids[lab]).astype(np.int16)


_VIGNETTE_R2: dict[tuple[int, int], np.ndarray] = {}


def _camera_effects(lin: np.ndarray, spec: SceneSpec, rng: np.random.Generator) -> np.ndarray:
    """Auto-exposure, exposure error, white balance, vignetting, blur, noise, JPEG: BGR uint8."""
    h, w = lin.shape[:2]
    lin = lin.astype(np.float32)
    if spec.haze > 0:
        lin = lin * np.float32(1 - spec.haze) + np.float32(spec.haze) * lin.mean(
            axis=(0, 1), keepdims=True)
    lum = lin @ np.array([0.2126, 0.7152, 0.0722], np.float32)
    # auto-exposure: mean luminance to a target, but keep the brightest 1 % unclipped
    target = rng.uniform(0.14, 0.2)
    p99 = float(np.percentile(lum[::4, ::4], 99))
    gain = min(target / max(float(np.mean(lum)), 1e-6), 0.85 / max(p99, 1e-6))
    lin = lin * (gain * spec.exposure * np.asarray(spec.wb_gains)).astype(np.float32)
    if spec.vignetting > 0:
        r2 = _VIGNETTE_R2.get((h, w))
        if r2 is None:
            yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
            r2 = ((xx - w / 2) ** 2 + (yy - h / 2) ** 2) / ((w / 2) ** 2 + (h / 2) ** 2)
            _VIGNETTE_R2[(h, w)] = r2
        lin = lin * (1 - np.float32(spec.vignetting) * r2)[..., None]
    if spec.motion_blur_px > 1:
        k = np.full((spec.motion_blur_px, 1), 1.0 / spec.motion_blur_px, np.float32)
        lin = cv2.filter2D(lin, -1, k)
    # camera response: a soft shoulder, gamma 1/2.2, 8 bit
    x = np.clip(lin, 0, None)
    x = x / (1 + np.float32(0.15) * x) * np.float32(1.15)
    srgb = cv2.pow(np.clip(x, 0, 1), 1 / 2.2) * np.float32(255)
    srgb = srgb + rng.standard_normal(srgb.shape, dtype=np.float32) * np.float32(spec.noise_sigma)
    bgr = np.clip(np.round(srgb[..., ::-1]), 0, 255).astype(np.uint8)
    if spec.jpeg_quality is not None:
        ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, int(spec.jpeg_quality)])
        if ok:
            bgr = cv2.imdecode(buf, cv2.IMREAD_COLOR)
    return np.ascontiguousarray(bgr)


def frame_seed(condition: str, index: int, seed: int = 0) -> tuple[int, int, int]:
    """The fixed seed tuple of frame ``index`` of ``condition``."""
    return (zlib.crc32(condition.encode()), int(index), int(seed))


def render_frame(condition: str, index: int, seed: int = 0) -> Frame:
    """Render frame ``index`` of ``condition`` (deterministic for (condition, index, seed))."""
    sd = frame_seed(condition, index, seed)
    rng = np.random.default_rng(list(sd))
    spec = make_spec(condition, rng)
    return render_spec(spec, rng, sd)


def render_spec(spec: SceneSpec, rng: np.random.Generator,
                sd: tuple[int, ...] = (), plants: list[Plant] | None = None) -> Frame:
    """Render a given SceneSpec (and optionally given plants) with ``rng``."""
    cam = PinholeCamera(tilt_rad=spec.tilt_rad)
    if plants is None:
        plants = make_plants(spec, cam, rng)
    r = _Renderer(spec, cam, rng)
    lin, label, truths = r.render(plants)
    bgr = _camera_effects(lin, spec, rng)
    return Frame(bgr, truths, cam, spec, sd, label, plants)


def condition_frames(condition: str, n: int, seed: int = 0) -> list[Frame]:
    """The first ``n`` frames of a condition."""
    return [render_frame(condition, i, seed) for i in range(n)]


def draw_truth(frame: Frame) -> np.ndarray:
    """A copy of the frame with the truth drawn: green = required (visible >= 0.5), red = not."""
    img = frame.image.copy()
    for h in frame.heads:
        col = (0, 255, 0) if h.visible_fraction >= 0.5 else (0, 0, 255)
        c = (round(h.u), round(h.v))
        cv2.drawMarker(img, c, col, cv2.MARKER_CROSS, 16, 2)
        if h.ball_radius_px > 0:
            cv2.circle(img, c, int(h.ball_radius_px), col, 1)
        cv2.putText(img, f"{h.visible_fraction:.2f}", (c[0] + 6, c[1] - 6),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.4, col, 1)
    return img
