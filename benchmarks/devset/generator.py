"""An independent synthetic lettuce field ("devset" world) seen through the package's camera.

Written without reading the package's detector or its other scene renderers: only the camera
model (``CameraModel.ground_to_pixel`` and friends), the camera loader and the label / score
formats were used. The world is built in the vehicle frame (x right, y forward, z up, metres)
and rendered in linear RGB radiance, then passed through a camera pipeline (auto exposure,
exposure error, white balance, vignetting, optics blur, Bayer mosaic, shot and read noise,
demosaicing, tone curve, sharpening, JPEG).

Scene content:

* soil: a ground-plane canvas (1.5 mm per texel) with an albedo from dark brown to light
  sand, moisture patches, clods and stones as a height map (shaded by the sun, with their own
  short cast shadows by height-map ray marching), straw, and weeds of six kinds (grass tufts,
  cotyledon pairs, lobed rosettes, trefoil clusters, purslane, mealy goosefoot);
* lettuce plants: wrapper leaves as analytic obovate blades with ruffled margins, a midrib,
  lateral veins, blistered bump texture, cupping and droop (a per-pixel normal), each on its
  own horizontal plane (heights 1-9 cm, so oblique views show parallax); a head ball as a
  lobed ellipse (0.35-0.65 of the plant diameter) on the plane of its top, shaded as a dome
  with leaf-margin arcs, pale midribs and a specular highlight; inner wrapper leaves drawn
  over the ball's edge; young plants have small inner leaves and no ball;
* light: a sun (elevation, azimuth, colour warmer when low) and a sky fill; cast shadows of
  balls and rosettes on the soil and of balls on the leaves, with a penumbra, ambient
  occlusion around plants, optionally the hard shadow of the machine's frame; Blinn-Phong
  glints on wet leaves.

Truth: per plant the pixel of the ball's top centre (u, v), the ball radius in pixels, the
visible fraction of the plant disc in the frame, and its ground position (x, y) in metres.
Everything is drawn from ``numpy.random.default_rng`` seeded by (condition, seed).
"""

from __future__ import annotations

import math
import zlib
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import cv2
import numpy as np

from lettuce_harvester.perception.camera_model import CameraModel, rotation_vehicle_to_camera
from lettuce_harvester.perception.detector import load_camera_config

CONDITIONS: tuple[str, ...] = (
    "nominal", "low_sun", "overcast", "exposure", "border", "oblique", "closed_canopy",
    "pale_centre", "young", "weeds", "red_variety", "jpeg_noise",
)
"""The named conditions :func:`render` accepts."""

SOIL_RES_M = 0.0015
"""Ground canvas resolution, metres per texel."""


# ------------------------------------------------------------------------------- data types


@dataclass(frozen=True)
class TruthHead:
    """One plant's truth.

    ``u``, ``v``: pixel of the ball's top centre (0 = centre of the top-left pixel);
    ``ball_radius_px``: the ball's mean radius in pixels (young plants: the centre's radius);
    ``visible_fraction``: fraction of the plant disc (diameter ``plant_diameter_m``) inside
    the frame, 0-1; ``x``, ``y``: ground position of the plant, vehicle frame, metres.
    """

    u: float
    v: float
    ball_radius_px: float
    visible_fraction: float
    x: float
    y: float
    plant_diameter_m: float
    plant_diameter_px: float
    ball_radius_m: float
    ball_height_m: float
    young: bool
    row: int

    def as_dict(self) -> dict[str, Any]:
        """JSON-friendly dict, floats rounded (px to 0.01, m to 0.1 mm)."""
        d = asdict(self)
        for k, v in d.items():
            if isinstance(v, float):
                d[k] = round(v, 5 if k.endswith("_m") or k in ("x", "y") else 3)
        return d


@dataclass
class Scene:
    """Per-frame world and camera-pipeline knobs (angles in degrees, lengths in metres)."""

    condition: str
    sun_elev_deg: float = 50.0
    sun_az_deg: float = 0.0
    sun: float = 0.75
    sky: float = 0.30
    penumbra_m: float = 0.008
    machine_shadow: bool = False
    tilt_deg: float = 0.0
    rows_x: list[float] = field(default_factory=lambda: [0.0])
    spacing_m: tuple[float, float] = (0.25, 0.40)
    jitter_m: float = 0.02
    diameter_m: tuple[float, float] = (0.15, 0.30)
    ball_fraction: tuple[float, float] = (0.35, 0.65)
    young: bool = False
    ball_style: str = "green"      # green | pale | red
    canopy: bool = False
    soil_rgb: tuple[float, float, float] = (100.0, 80.0, 60.0)
    n_weeds: int = 3
    weeds_near_heads: float = 0.2
    n_straw: int = 10
    n_stones: int = 20
    wet: bool = False
    exposure: float = 1.0
    wb: tuple[float, float, float] = (1.0, 1.0, 1.0)
    vignette: float = 0.2
    blur_px: float = 0.7
    motion_px: float = 0.0
    shot: float = 0.002
    read: float = 0.003
    sharpen: float = 0.4
    jpeg_quality: int = 0          # 0: no JPEG


# ---------------------------------------------------------------------------- small helpers


def _srgb_to_lin(rgb: Any) -> np.ndarray:
    """sRGB 0-255 (..., 3) -> linear 0-1, float32."""
    c = np.asarray(rgb, dtype=np.float32) / 255.0
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4).astype(np.float32)


def _lin_to_srgb(c: np.ndarray) -> np.ndarray:
    """Linear 0-1 -> sRGB 0-1 (float32)."""
    c = np.clip(c, 0.0, 1.0)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * np.power(c, 1 / 2.4) - 0.055
                    ).astype(np.float32)


def _mix(a: np.ndarray, b: np.ndarray, t: np.ndarray | float) -> np.ndarray:
    """Linear interpolation a + (b - a) t (t broadcast over the colour axis)."""
    t = np.asarray(t, dtype=np.float32)
    if t.ndim:   # a per-pixel weight (h, w): broadcast over the colour axis
        t = t[..., None]
    return a + (b - a) * t


def _value_noise(rng: np.random.Generator, h: int, w: int, cell: float,
                 octaves: int = 3) -> np.ndarray:
    """Smooth fractal noise (h, w), about zero mean, unit-ish std; ``cell``: largest feature
    size in texels."""
    out = np.zeros((h, w), np.float32)
    amp, total = 1.0, 0.0
    for _ in range(octaves):
        gh, gw = max(2, int(h / cell) + 2), max(2, int(w / cell) + 2)
        g = rng.standard_normal((gh, gw)).astype(np.float32)
        out += amp * cv2.resize(g, (w, h), interpolation=cv2.INTER_CUBIC)
        total += amp
        amp *= 0.5
        cell = max(1.5, cell / 2.3)
    return out / total


def _smoothstep(e0: float, e1: float, x: np.ndarray) -> np.ndarray:
    t = np.clip((x - e0) / (e1 - e0), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def _roi(shape: tuple[int, ...], pts: np.ndarray, pad: int
         ) -> tuple[int, int, int, int] | None:
    """Clipped box (x0, y0, x1, y1) of integer canvas points (n, 2) grown by ``pad``."""
    x0 = max(0, int(pts[:, 0].min()) - pad)
    y0 = max(0, int(pts[:, 1].min()) - pad)
    x1 = min(shape[1], int(pts[:, 0].max()) + pad + 1)
    y1 = min(shape[0], int(pts[:, 1].max()) + pad + 1)
    return None if x1 <= x0 or y1 <= y0 else (x0, y0, x1, y1)


def _condition_code(condition: str) -> int:
    return zlib.crc32(condition.encode())


# ------------------------------------------------------------------------------- the camera


class _View:
    """Plane homographies of a distortion-free CameraModel: ground plane z -> pixels."""

    def __init__(self, cam: CameraModel) -> None:
        if cam.intrinsics.has_distortion:
            raise ValueError("the devset renderer needs a distortion-free camera")
        self.cam = cam
        self.w, self.h = cam.size
        self.k = cam.intrinsics.matrix
        self.r = rotation_vehicle_to_camera(cam.mounting)
        self.c = cam.position
        self._cache: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def h_plane(self, z: float) -> tuple[np.ndarray, np.ndarray]:
        """(H, H^-1): homogeneous ground (x, y, 1) at height ``z`` m <-> pixel (u, v, 1)."""
        key = round(z * 2000)
        if key not in self._cache:
            m = np.column_stack((self.r[:, 0], self.r[:, 1], self.r[:, 2] * z - self.r @ self.c))
            hh = self.k @ m
            self._cache[key] = (hh, np.linalg.inv(hh))
        return self._cache[key]

    def project(self, xy: np.ndarray, z: float) -> np.ndarray:
        """Ground points (n, 2) at height z -> pixels (n, 2)."""
        hh, _ = self.h_plane(z)
        p = np.column_stack((xy, np.ones(len(xy)))) @ hh.T
        return p[:, :2] / p[:, 2:3]

    def unproject_grid(self, x0: int, y0: int, x1: int, y1: int, z: float
                       ) -> tuple[np.ndarray, np.ndarray]:
        """Ground (X, Y) in metres (float32 grids) of the pixels [x0, x1) x [y0, y1) at z."""
        _, hi = self.h_plane(z)
        uu, vv = np.meshgrid(np.arange(x0, x1, dtype=np.float64),
                             np.arange(y0, y1, dtype=np.float64))
        d = hi[2, 0] * uu + hi[2, 1] * vv + hi[2, 2]
        gx = (hi[0, 0] * uu + hi[0, 1] * vv + hi[0, 2]) / d
        gy = (hi[1, 0] * uu + hi[1, 1] * vv + hi[1, 2]) / d
        return gx.astype(np.float32), gy.astype(np.float32)

    def bbox(self, xy: np.ndarray, z: float, pad: int = 2) -> tuple[int, int, int, int] | None:
        """Clipped integer pixel box of ground points (n, 2) at z, or None if off-image."""
        p = self.project(xy, z)
        if not np.all(np.isfinite(p)):
            return None
        x0 = max(0, math.floor(p[:, 0].min()) - pad)
        y0 = max(0, math.floor(p[:, 1].min()) - pad)
        x1 = min(self.w, math.ceil(p[:, 0].max()) + pad + 1)
        y1 = min(self.h, math.ceil(p[:, 1].max()) + pad + 1)
        if x1 <= x0 or y1 <= y0:
            return None
        return x0, y0, x1, y1

    def view_dir(self, x: float, y: float, z: float) -> np.ndarray:
        """Unit vector from a ground point to the camera."""
        d = self.c - np.array([x, y, z])
        return (d / np.linalg.norm(d)).astype(np.float32)

    def m_per_px(self, x: float, y: float, z: float) -> float:
        """Metres per pixel on the plane z near (x, y)."""
        p = self.project(np.array([[x, y], [x + 0.01, y], [x, y + 0.01]]), z)
        du = np.hypot(*(p[1] - p[0]))
        dv = np.hypot(*(p[2] - p[0]))
        return 0.01 / max(1e-6, math.sqrt(du * dv))


def base_camera() -> CameraModel:
    """The package's camera (config/camera.yaml) as loaded by ``load_camera_config``."""
    cam, _ = load_camera_config()
    return cam


def tilted_camera(cam: CameraModel, tilt_deg: float) -> CameraModel:
    """``cam`` pitched ``tilt_deg`` degrees up from straight down (looking forward)."""
    return replace(cam, mounting=replace(cam.mounting,
                                         pitch_rad=math.pi / 2 - math.radians(tilt_deg)))


# ----------------------------------------------------------------------------- scene knobs


_SOILS = np.array([[58, 44, 34], [82, 62, 46], [105, 84, 64], [128, 104, 80],
                   [160, 136, 104], [182, 158, 122], [112, 104, 96], [92, 70, 58]], float)


def _scene(condition: str, rng: np.random.Generator) -> Scene:
    """Draw the frame's knobs: moderate randomisation, the condition's factor pushed hard."""
    if condition not in CONDITIONS:
        raise ValueError(f"unknown condition {condition!r}; expected one of "
                         f"{', '.join(CONDITIONS)}")
    a, b = rng.integers(0, len(_SOILS), 2)
    soil = tuple(float(c) for c in _mix(_SOILS[a], _SOILS[b], rng.uniform()))
    s = Scene(condition=condition,
              sun_elev_deg=float(rng.uniform(35, 72)), sun_az_deg=float(rng.uniform(0, 360)),
              sun=0.75, sky=float(rng.uniform(0.22, 0.35)),
              penumbra_m=float(rng.uniform(0.003, 0.012)),
              machine_shadow=bool(rng.uniform() < 0.12),
              rows_x=[float(rng.uniform(-0.08, 0.08))],
              jitter_m=float(rng.uniform(0.012, 0.03)),
              soil_rgb=soil,  # type: ignore[arg-type]
              n_weeds=int(rng.integers(0, 7)), n_straw=int(rng.integers(0, 25)),
              n_stones=int(rng.integers(5, 45)), wet=bool(rng.uniform() < 0.3),
              exposure=float(rng.uniform(0.9, 1.1)),
              wb=(float(rng.uniform(0.94, 1.06)), 1.0, float(rng.uniform(0.94, 1.06))),
              vignette=float(rng.uniform(0.08, 0.3)), blur_px=float(rng.uniform(0.45, 0.9)),
              shot=float(rng.uniform(0.001, 0.004)), read=float(rng.uniform(0.002, 0.005)),
              sharpen=float(rng.uniform(0.0, 0.7)),
              jpeg_quality=int(rng.integers(80, 96)) if rng.uniform() < 0.6 else 0)
    s.ball_style = "green"
    if condition == "low_sun":
        s.sun_elev_deg = float(rng.uniform(6, 18))
        s.sky = float(rng.uniform(0.08, 0.16))
        s.penumbra_m = float(rng.uniform(0.001, 0.004))
        s.machine_shadow = bool(rng.uniform() < 0.6)
    elif condition == "overcast":
        s.sun, s.sky = float(rng.uniform(0.0, 0.08)), 1.0
        s.penumbra_m = 0.05
        s.machine_shadow = False
        s.wet = bool(rng.uniform() < 0.5)
    elif condition == "exposure":
        s.exposure = float(math.exp(rng.uniform(math.log(0.4), math.log(1.8))))
        s.wb = (float(rng.uniform(0.75, 1.3)), 1.0, float(rng.uniform(0.75, 1.3)))
    elif condition == "border":
        if rng.uniform() < 0.5:
            c, sep = float(rng.uniform(-0.05, 0.05)), float(rng.uniform(0.8, 1.0))
            s.rows_x = [c - sep / 2, c + sep / 2]
        else:
            s.rows_x = [float(rng.choice([-1, 1]) * rng.uniform(0.36, 0.52))]
    elif condition == "oblique":
        s.tilt_deg = float(rng.uniform(10, 25))
    elif condition == "closed_canopy":
        s.canopy = True
        sep = float(rng.uniform(0.25, 0.30))
        c = float(rng.uniform(-0.05, 0.05))
        s.rows_x = [c + k * sep for k in (-2, -1, 0, 1, 2)]
        s.diameter_m = (0.25, 0.30)
        s.spacing_m = (0.25, 0.30)
        s.n_weeds, s.n_straw, s.n_stones = 0, 0, 5
    elif condition == "pale_centre":
        s.ball_style = "pale"
        if rng.uniform() < 0.5:
            s.soil_rgb = tuple(float(c) for c in _SOILS[int(rng.integers(4, 6))])  # type: ignore[assignment]
    elif condition == "young":
        s.young = True
        s.diameter_m = (0.10, 0.17)
        s.spacing_m = (0.25, 0.35)
        s.n_weeds = int(rng.integers(3, 12))
    elif condition == "weeds":
        s.n_weeds = int(rng.integers(25, 60))
        s.weeds_near_heads = 0.6
        s.n_straw = int(rng.integers(30, 90))
        s.n_stones = int(rng.integers(30, 90))
    elif condition == "red_variety":
        s.ball_style = "red"
    elif condition == "jpeg_noise":
        s.shot = float(rng.uniform(0.008, 0.025))
        s.read = float(rng.uniform(0.008, 0.02))
        s.exposure = float(rng.uniform(0.55, 1.0))
        s.jpeg_quality = int(rng.integers(30, 61))
        s.motion_px = float(rng.uniform(0, 4)) if rng.uniform() < 0.5 else 0.0
        s.sharpen = float(rng.uniform(0.4, 1.0))
    return s


# --------------------------------------------------------------------------------- plants


@dataclass
class _Leaf:
    """One blade: base at ``r0`` m from the plant centre, pointing at ``angle`` rad, length
    ``length`` m, max half-width ``width`` m, on the plane ``z`` m."""

    cx: float
    cy: float
    angle: float
    r0: float
    length: float
    width: float
    z: float
    colour: np.ndarray
    base_colour: np.ndarray
    vein_colour: np.ndarray
    red: np.ndarray | None
    red_amount: float
    ruffle: float
    ruffle_freq: float
    ruffle_phase: float
    cup: float
    droop: float
    bend: float
    veins: float
    bump: float
    tex_off: tuple[float, float]
    peak: float
    glint: float


@dataclass
class _Plant:
    x: float
    y: float
    diameter: float
    ball_r: float
    ball_axes: tuple[float, float]
    ball_angle: float
    ball_lobes: list[tuple[int, float, float]]
    ball_z: float
    ball_colour: np.ndarray
    ball_edge_colour: np.ndarray
    leaves: list[_Leaf]
    wrappers: list[_Leaf]
    young: bool
    row: int
    arcs: list[tuple[float, float, float]]
    ball_spec: tuple[float, float]


def _leaf_palette(scene: Scene, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Frame-wide colours (sRGB 0-255) of leaves, veins and balls for the variety."""
    t = rng.uniform()
    leaf = _mix(np.array([38, 84, 30.0]), np.array([88, 146, 52.0]), t)
    base = _mix(np.array([120, 165, 70.0]), np.array([150, 190, 95.0]), rng.uniform())
    vein = _mix(np.array([150, 190, 110.0]), np.array([185, 210, 140.0]), rng.uniform())
    ball = _mix(np.array([196, 214, 112.0]), np.array([150, 200, 96.0]), rng.uniform())
    red = None
    if scene.ball_style == "pale":
        ball = _mix(np.array([232, 236, 205.0]), np.array([208, 222, 168.0]), rng.uniform())
    elif scene.ball_style == "red":
        red = _mix(np.array([96, 34, 52.0]), np.array([150, 62, 78.0]), rng.uniform())
        if rng.uniform() < 0.5:   # red leaves, green-yellow heart
            ball = _mix(np.array([176, 176, 96.0]), np.array([150, 168, 90.0]), rng.uniform())
        else:                     # red all through, paler ball
            ball = _mix(np.array([170, 110, 100.0]), np.array([150, 120, 96.0]), rng.uniform())
    return {"leaf": leaf, "base": base, "vein": vein, "ball": ball,
            "red": red if red is not None else np.zeros(3)}


def _make_plant(scene: Scene, rng: np.random.Generator, x: float, y: float, row: int,
                pal: dict[str, np.ndarray], d_mean: float) -> _Plant:
    """One plant at ground (x, y): rosette, ball and the wrapper leaves over the ball."""
    lo, hi = scene.diameter_m
    diam = float(np.clip(d_mean * rng.uniform(0.88, 1.12), lo, hi))
    rad = diam / 2
    young = scene.young
    frac = float(rng.uniform(*scene.ball_fraction))
    ball_r = frac * rad if not young else 0.3 * rad
    ecc = rng.uniform(0.82, 1.0)
    axes = (ball_r / math.sqrt(ecc), ball_r * math.sqrt(ecc))
    lobes = [(k, float(rng.uniform(0.0, 0.06 if k < 4 else 0.03)), float(rng.uniform(0, 6.3)))
             for k in (2, 3, 4, 5, 7)]
    ball_z = float(rad * rng.uniform(0.55, 0.9)) if not young else float(rad * 0.35)
    jitter = rng.uniform(0.85, 1.15, 3)
    red_plant = pal["red"] if scene.ball_style == "red" else None
    leaf_c = _srgb_to_lin(np.clip(pal["leaf"] * jitter[0], 0, 255))
    base_c = _srgb_to_lin(np.clip(pal["base"] * jitter[1], 0, 255))
    vein_c = _srgb_to_lin(np.clip(pal["vein"] * jitter[1], 0, 255))
    ball_c = _srgb_to_lin(np.clip(pal["ball"] * rng.uniform(0.93, 1.05), 0, 255))
    red_c = None if red_plant is None else _srgb_to_lin(np.clip(red_plant * jitter[2], 0, 255))
    wet_glint = float(rng.uniform(0.4, 1.0)) if scene.wet else float(rng.uniform(0.0, 0.12))

    def leaf(angle: float, r0: float, length: float, width: float, z: float, tint: float,
             red_amt: float) -> _Leaf:
        col = _mix(leaf_c, base_c, tint) * np.float32(rng.uniform(0.8, 1.15))
        return _Leaf(x, y, angle, r0, length, width, z, col.astype(np.float32), base_c,
                     vein_c, red_c, red_amt, float(rng.uniform(0.04, 0.16)),
                     float(rng.uniform(4, 11)), float(rng.uniform(0, 6.3)),
                     float(rng.uniform(0.3, 0.9)), float(rng.uniform(-0.4, 0.5)),
                     float(rng.uniform(-0.25, 0.25)), float(rng.uniform(0.12, 0.3)),
                     float(rng.uniform(0.5, 1.4)), (float(rng.uniform(0, 0.4)),
                                                    float(rng.uniform(0, 0.4))),
                     float(rng.uniform(0.55, 0.75)), wet_glint)

    leaves: list[_Leaf] = []
    n_outer = int(rng.integers(5, 9) if young else rng.integers(7, 13))
    phase = rng.uniform(0, 2 * math.pi)
    for i in range(n_outer):
        ang = phase + i * 2 * math.pi / n_outer + rng.normal(0, 0.18)
        length = rad * (rng.uniform(0.85, 1.12) if scene.canopy else rng.uniform(0.7, 1.0))
        r0 = rad * rng.uniform(0.02, 0.12)
        width = length * rng.uniform(0.38, 0.66)
        leaves.append(leaf(ang, r0, length - r0, width, float(rng.uniform(0.008, 0.04)) *
                           (0.5 if young else 1.0), rng.uniform(0.0, 0.25),
                           float(rng.uniform(0.6, 1.0))))
    n_inner = int(rng.integers(3, 6) if young else rng.integers(4, 8))
    for i in range(n_inner):
        ang = phase + (i + 0.5) * 2 * math.pi / n_inner + rng.normal(0, 0.25)
        length = rad * (rng.uniform(0.35, 0.6) if young else rng.uniform(0.6, 0.85))
        width = length * rng.uniform(0.4, 0.65)
        z = (0.012 + rng.uniform(0, 0.01)) if young else rng.uniform(0.04, 0.07)
        leaves.append(leaf(ang, 0.0, length, width, float(z), rng.uniform(0.25, 0.55) if young
                           else rng.uniform(0.1, 0.4), float(rng.uniform(0.4, 0.9))))
    wrappers: list[_Leaf] = []
    if young:   # the heart: a few small, pale, upright leaves
        for _ in range(int(rng.integers(3, 6))):
            ang = rng.uniform(0, 2 * math.pi)
            length = rad * rng.uniform(0.18, 0.32)
            wrappers.append(leaf(ang, 0.0, length, length * rng.uniform(0.4, 0.6),
                                 float(ball_z), rng.uniform(0.5, 0.85), 0.4))
    else:       # leaves curled up over the ball's edge, their tips on the ball
        for _ in range(int(rng.integers(2, 6))):
            ang = rng.uniform(0, 2 * math.pi)
            r_out = ball_r * rng.uniform(1.15, 1.45)
            tip = ball_r * rng.uniform(0.55, 0.85)
            wl = leaf(ang + math.pi, -r_out, r_out - tip, ball_r * rng.uniform(0.35, 0.6),
                      float(ball_z + 0.002), rng.uniform(0.35, 0.7), 0.5)
            wl.cx, wl.cy = x, y
            wrappers.append(wl)
    arcs = [(float(rng.uniform(0, 2 * math.pi)), float(rng.uniform(0.35, 0.95)),
             float(rng.uniform(0.5, 1.4))) for _ in range(int(rng.integers(2, 7)))]
    edge_c = _mix(ball_c, _mix(leaf_c, base_c, 0.6), 0.45)
    spec = (float(rng.uniform(0.04, 0.2)) + (0.25 if scene.wet else 0.0),
            float(rng.uniform(12, 40)))
    return _Plant(x, y, diam, ball_r, axes, float(rng.uniform(0, math.pi)), lobes, ball_z,
                  ball_c, edge_c.astype(np.float32), leaves, wrappers, young, row, arcs, spec)


def _plants(scene: Scene, rng: np.random.Generator, region: tuple[float, float, float, float],
            pal: dict[str, np.ndarray]) -> list[_Plant]:
    """Plants along each row over the region (x0, y0, x1, y1), row direction +y."""
    _, y0, _, y1 = region
    out: list[_Plant] = []
    d_mean = float(rng.uniform(*scene.diameter_m))
    spacing_mean = float(rng.uniform(*scene.spacing_m))
    if scene.canopy:
        spacing_mean = float(np.clip(d_mean * rng.uniform(0.85, 0.98), 0.25, 0.40))
    for row, rx in enumerate(scene.rows_x):
        y = y0 + rng.uniform(0, spacing_mean) + (0.5 * spacing_mean if row % 2 else 0.0)
        while y < y1:
            if rng.uniform() > 0.04 or scene.canopy:     # the odd missing plant
                x = rx + float(np.clip(rng.normal(0, scene.jitter_m), -0.06, 0.06))
                out.append(_make_plant(scene, rng, x, float(y), row, pal, d_mean))
            y += spacing_mean * rng.uniform(0.88, 1.12)
    return out


# ------------------------------------------------------------------------------ lighting


@dataclass
class _Light:
    sun_dir: np.ndarray  # unit vector towards the sun
    sun_rgb: np.ndarray  # linear irradiance of the sun (normal incidence)
    sky_rgb: np.ndarray  # linear sky irradiance on a horizontal surface


def _light(scene: Scene) -> _Light:
    el, az = math.radians(scene.sun_elev_deg), math.radians(scene.sun_az_deg)
    ldir = np.array([math.cos(el) * math.sin(az), math.cos(el) * math.cos(az), math.sin(el)],
                    np.float32)
    warm = float(np.clip((25.0 - scene.sun_elev_deg) / 20.0, 0.0, 1.0))
    sun_col = _mix(np.array([1.0, 0.97, 0.92], np.float32),
                   np.array([1.0, 0.78, 0.55], np.float32), warm)
    sky_col = np.array([0.78, 0.88, 1.0], np.float32) if scene.sun > 0.1 else \
        np.array([0.93, 0.96, 1.0], np.float32)
    return _Light(ldir, (scene.sun * sun_col).astype(np.float32),
                  (scene.sky * sky_col).astype(np.float32))


def _dot(v: np.ndarray, nx: np.ndarray, ny: np.ndarray, nz: np.ndarray) -> np.ndarray:
    """Per-pixel dot product of the vector ``v`` (3,) with normals (nx, ny, nz)."""
    return nx * v[0] + ny * v[1] + nz * v[2]


def _shade(albedo: np.ndarray, nx: np.ndarray, ny: np.ndarray, nz: np.ndarray,
           vis: np.ndarray, ao: np.ndarray | float, light: _Light,
           spec: tuple[float, float] = (0.0, 1.0), view: np.ndarray | None = None
           ) -> np.ndarray:
    """Lambert sun + hemispherical sky + Blinn-Phong specular; arrays (h, w) and (h, w, 3)."""
    ndl = np.maximum(0.0, _dot(light.sun_dir, nx, ny, nz)) * vis
    sky = (0.55 + 0.45 * nz) * ao
    rad = albedo * (ndl[..., None] * light.sun_rgb + sky[..., None] * light.sky_rgb)
    ks, shin = spec
    if ks > 0 and view is not None:
        hv = light.sun_dir + view
        hv = hv / np.linalg.norm(hv)
        ndh = np.maximum(0.0, nx * hv[0] + ny * hv[1] + nz * hv[2])
        sp = ks * np.power(ndh, shin) * vis * (ndl > 0)
        rad = rad + sp[..., None] * (light.sun_rgb + 0.3 * light.sky_rgb)
        rad = rad + (0.15 * ks * ao * nz)[..., None] * light.sky_rgb   # sky sheen
    return rad


# -------------------------------------------------------------------------------- textures


class _Tex:
    """Frame-wide tileable noise textures sampled in metres (leaf blisters, mottling)."""

    def __init__(self, rng: np.random.Generator) -> None:
        n = 256
        self.res = 0.0012   # m per texel
        blist = _value_noise(rng, n, n, 4.0, 2)
        self.bump = blist / (blist.std() + 1e-6)
        gy, gx = np.gradient(self.bump)
        self.gx = (gx / self.res).astype(np.float32)
        self.gy = (gy / self.res).astype(np.float32)
        mott = _value_noise(rng, n, n, 40.0, 3)
        self.mottle = (mott / (mott.std() + 1e-6)).astype(np.float32)

    def sample(self, tex: np.ndarray, a: np.ndarray, c: np.ndarray) -> np.ndarray:
        return cv2.remap(tex, (a / self.res).astype(np.float32), (c / self.res).astype(np.float32),
                         cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)


# --------------------------------------------------------------------------------- drawing


def _leaf_polygon(lf: _Leaf) -> np.ndarray:
    """A coarse ground outline (n, 2) enclosing the blade, for boxes and shadows."""
    s = np.linspace(0.0, 1.0, 9)
    w = lf.width * (1 + lf.ruffle) * np.concatenate(([0.4], np.ones(7), [0.5]))
    along = lf.r0 + s * lf.length
    bend = lf.bend * s * s * lf.length
    ca, sa = math.cos(lf.angle), math.sin(lf.angle)
    pts = []
    for sign in (1, -1):
        for k in (range(9) if sign > 0 else range(8, -1, -1)):
            a, c = along[k], sign * w[k] + bend[k]
            pts.append((lf.cx + a * ca - c * sa, lf.cy + a * sa + c * ca))
    return np.array(pts)


def _draw_leaf(img: np.ndarray, lf: _Leaf, view: _View, light: _Light, tex: _Tex,
               shadow: np.ndarray, ao_base: float) -> None:
    """Composite one blade onto the linear radiance image ``img`` (h, w, 3) in place."""
    bb = view.bbox(_leaf_polygon(lf), lf.z)
    if bb is None:
        return
    x0, y0, x1, y1 = bb
    gx, gy = view.unproject_grid(x0, y0, x1, y1, lf.z)
    ca, sa = math.cos(lf.angle), math.sin(lf.angle)
    dx, dy = gx - lf.cx, gy - lf.cy
    along = dx * ca + dy * sa - lf.r0
    s = along / lf.length
    across = -dx * sa + dy * ca - lf.bend * np.clip(s, 0, 1) ** 2 * lf.length
    inside = (s > -0.02) & (s < 1.02)
    if not inside.any():
        return
    sc = np.clip(s, 0.0, 1.0)
    # obovate profile: widest at s = peak, a petiole at the base, a rounded tip
    prof = np.where(sc < lf.peak, np.sin(0.5 * np.pi * sc / lf.peak) ** 0.9,
                    np.sqrt(np.clip(1.0 - ((sc - lf.peak) / (1.0 - lf.peak)) ** 2, 0, 1)))
    prof = 0.15 + 0.85 * prof
    prof = prof * (1.0 + lf.ruffle * np.sin(2 * np.pi * lf.ruffle_freq * sc + lf.ruffle_phase
                                            + 3.0 * np.sin(17.0 * sc)))
    w = lf.width * prof
    px = view.m_per_px(lf.cx + (lf.r0 + 0.5 * lf.length) * ca,
                       lf.cy + (lf.r0 + 0.5 * lf.length) * sa, lf.z)
    edge = np.minimum(w - np.abs(across), np.minimum(along, lf.length - along) * 0.6)
    alpha = np.clip(edge / px + 0.5, 0.0, 1.0) * inside
    if not (alpha > 0).any():
        return
    tn = np.clip(across / np.maximum(w, 1e-5), -1.0, 1.0)
    # veins: a midrib and lateral veins slanting towards the tip
    mid_w = 0.0035 * (1.0 - 0.7 * sc) + 0.4 * px
    midrib = np.exp(-(across / mid_w) ** 2)
    spacing = lf.length / (6.0 + 4.0 * lf.veins)
    ph = (along - 0.9 * np.abs(across)) / spacing
    lat = np.exp(-((ph - np.round(ph)) / 0.09) ** 2) * (np.abs(tn) < 0.92) * lf.veins
    lat = lat * np.clip(px / 0.0016, 0.4, 1.0)
    # blistered surface, cupping and droop -> normal
    ta, tc = along + lf.tex_off[0], across + lf.tex_off[1]
    bump = lf.bump * 0.0009
    gxa = tex.sample(tex.gx, ta, tc) * bump
    gxc = tex.sample(tex.gy, ta, tc) * bump
    mott = tex.sample(tex.mottle, ta * 0.5, tc * 0.5)
    dzda = lf.droop * (1.0 - 2.0 * sc) + gxa
    dzdc = 2.0 * lf.cup * tn * (0.3 + 0.7 * sc) + gxc - 0.35 * np.sign(across) * midrib
    nrm = 1.0 / np.sqrt(1.0 + dzda * dzda + dzdc * dzdc)
    na, nc = -dzda * nrm, -dzdc * nrm
    nx = na * ca - nc * sa
    ny = na * sa + nc * ca
    nz = nrm
    # albedo: paler base, darker margin, veins, mottling, anthocyanin at the margins
    base_t = (1.0 - sc) ** 3 * 0.7
    alb = _mix(lf.colour, lf.base_colour, base_t)
    alb = alb * (1.0 - 0.12 * np.abs(tn) ** 3)[..., None] * (1.0 + 0.07 * mott)[..., None]
    if lf.red is not None:
        anth = _smoothstep(0.15, 0.75, 0.6 * sc + 0.5 * np.abs(tn) + 0.08 * mott) * lf.red_amount
        anth = anth * (1.0 - 0.8 * midrib) * (1.0 - 0.5 * lat)
        alb = _mix(alb, lf.red, anth)
    alb = _mix(alb, lf.vein_colour, np.clip(0.75 * midrib + 0.22 * lat, 0, 1))
    vis = 1.0 - shadow[y0:y1, x0:x1]
    ao = ao_base * (0.7 + 0.3 * np.clip(sc * 1.5, 0, 1))
    ks = 0.03 + 0.5 * lf.glint
    shin = 15.0 + 150.0 * lf.glint
    rad = _shade(alb, nx, ny, nz, vis, ao, light, (ks, shin),
                 view.view_dir(lf.cx, lf.cy, lf.z))
    # contact shadow: the blade darkens what lies just outside its margin
    drop = np.clip((edge + 3.5 * px) / (3.5 * px), 0.0, 1.0) * inside - alpha
    a3 = alpha[..., None]
    under = img[y0:y1, x0:x1] * (1.0 - 0.4 * np.clip(drop, 0, 1))[..., None]
    img[y0:y1, x0:x1] = under * (1.0 - a3) + rad * a3


def _ball_outline(p: _Plant, n: int = 48) -> np.ndarray:
    th = np.linspace(0, 2 * np.pi, n, endpoint=False)
    r = _lobe(p, th)
    ca, sa = math.cos(p.ball_angle), math.sin(p.ball_angle)
    ex, ey = p.ball_axes[0] * np.cos(th) * r, p.ball_axes[1] * np.sin(th) * r
    return np.column_stack((p.x + ex * ca - ey * sa, p.y + ex * sa + ey * ca))


def _lobe(p: _Plant, th: np.ndarray) -> np.ndarray:
    r = np.ones_like(th)
    for k, amp, ph in p.ball_lobes:
        r = r + amp * np.cos(k * th + ph)
    return r


def _draw_ball(img: np.ndarray, p: _Plant, view: _View, light: _Light, tex: _Tex,
               shadow: np.ndarray) -> None:
    """The head ball: a lobed ellipse on the plane of its top, shaded as a dome."""
    outline = _ball_outline(p)
    bb = view.bbox(outline * 1.0, p.ball_z)
    if bb is None:
        return
    x0, y0, x1, y1 = bb
    gx, gy = view.unproject_grid(x0, y0, x1, y1, p.ball_z)
    dx, dy = gx - p.x, gy - p.y
    ca, sa = math.cos(p.ball_angle), math.sin(p.ball_angle)
    ex = dx * ca + dy * sa
    ey = -dx * sa + dy * ca
    th = np.arctan2(ey / p.ball_axes[1], ex / p.ball_axes[0])
    rho = np.hypot(ex / p.ball_axes[0], ey / p.ball_axes[1]) / _lobe(p, th)
    px = view.m_per_px(p.x, p.y, p.ball_z)
    alpha = np.clip((1.0 - rho) * p.ball_r / px + 0.5, 0.0, 1.0)
    if not (alpha > 0).any():
        return
    r_ = np.clip(rho, 0.0, 0.97)
    dome = 0.75   # dome height / radius
    slope = dome * r_ / np.sqrt(1.0 - r_ * r_)
    ang = np.arctan2(dy, dx)
    mott = tex.sample(tex.mottle, gx * 0.7, gy * 0.7)
    gxa = tex.sample(tex.gx, gx * 0.5, gy * 0.5) * 0.00025
    gya = tex.sample(tex.gy, gx * 0.5, gy * 0.5) * 0.00025
    sx = slope * np.cos(ang) + gxa
    sy = slope * np.sin(ang) + gya
    alb = _mix(p.ball_colour, p.ball_edge_colour, _smoothstep(0.55, 1.0, rho))
    alb = alb * (1.0 + 0.05 * mott)[..., None]
    # leaf margins wrapping the head: dark line with a light lip, pale midribs
    thw = np.arctan2(dy, dx)
    for th0, rr, span in p.arcs:
        dth = np.angle(np.exp(1j * (thw - th0)))
        win = _smoothstep(span, span * 0.6, np.abs(dth))
        curve = rr + 0.12 * np.cos(dth * 1.5)
        dist = (rho - curve) * p.ball_r
        line = np.exp(-(dist / (0.0012 + 0.5 * px)) ** 2) * win
        lip = np.exp(-((dist + 0.003) / 0.003) ** 2) * win
        alb = alb * (1.0 - 0.22 * line)[..., None] * (1.0 + 0.06 * lip)[..., None]
        rib = np.exp(-((dth * rho * p.ball_r) / (0.0015 + 0.5 * px)) ** 2) * (rho > rr) * win
        alb = _mix(alb, p.ball_colour * 1.12, 0.35 * rib)
        sx = sx + 0.5 * line * np.cos(ang)
        sy = sy + 0.5 * line * np.sin(ang)
    nrm = 1.0 / np.sqrt(1.0 + sx * sx + sy * sy)
    vis = 1.0 - shadow[y0:y1, x0:x1]
    ao = 0.8 + 0.2 * (1.0 - r_ ** 4)
    rad = _shade(alb, -sx * nrm, -sy * nrm, nrm, vis, ao, light, p.ball_spec,
                 view.view_dir(p.x, p.y, p.ball_z))
    a3 = alpha[..., None]
    img[y0:y1, x0:x1] = img[y0:y1, x0:x1] * (1.0 - a3) + rad * a3


# ----------------------------------------------------------------------------------- soil


def _soil(scene: Scene, rng: np.random.Generator, region: tuple[float, float, float, float],
          plants: list[_Plant], light: _Light) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The ground canvas: (sun-lit radiance, sky-lit radiance) (hc, wc, 3) and its
    ground->canvas affine (2, 3). Row i of the canvas is y1 - i * res, column j is x0 + j * res.
    """
    x0, y0, x1, y1 = region
    res = SOIL_RES_M
    wc, hc = int((x1 - x0) / res), int((y1 - y0) / res)
    base = _srgb_to_lin(scene.soil_rgb)
    n1 = _value_noise(rng, hc, wc, 120.0, 3)
    n2 = _value_noise(rng, hc, wc, 10.0, 2)
    wetp = _smoothstep(0.3, 1.2, _value_noise(rng, hc, wc, 250.0, 2))
    alb = base[None, None, :] * (1.0 + 0.14 * n1 + 0.08 * n2)[..., None]
    alb = alb * (1.0 - 0.35 * wetp)[..., None]
    height = (0.0015 * n2 + 0.004 * _value_noise(rng, hc, wc, 30.0, 2)).astype(np.float32)

    def to_c(x: float, y: float) -> tuple[int, int]:
        return int((x - x0) / res), int((y1 - y) / res)

    # clods: raised lumps, drier (paler) on top
    clod = np.zeros((hc, wc), np.float32)
    area = (x1 - x0) * (y1 - y0)
    for _ in range(int(area * rng.uniform(150, 500))):
        cx, cy = to_c(rng.uniform(x0, x1), rng.uniform(y0, y1))
        r = rng.uniform(0.003, 0.022) / res
        cv2.ellipse(clod, (cx, cy), (int(r), int(r * rng.uniform(0.5, 1))),
                    float(rng.uniform(0, 180)), 0, 360, float(rng.uniform(0.4, 1.0)), -1)
    clod = cv2.GaussianBlur(clod, (0, 0), 3.0)
    height += 0.008 * clod
    alb = alb * (1.0 + 0.18 * clod)[..., None]
    # stones
    for _ in range(scene.n_stones):
        cx, cy = to_c(rng.uniform(x0, x1), rng.uniform(y0, y1))
        r = rng.uniform(0.004, 0.03) / res
        ax = (max(1, int(r)), max(1, int(r * rng.uniform(0.5, 0.95))))
        ang = float(rng.uniform(0, 180))
        box = _roi(height.shape, np.array([[cx, cy]]), ax[0] + 2)
        if box is None:
            continue
        bx0, by0, bx1, by1 = box
        m = np.zeros((by1 - by0, bx1 - bx0), np.uint8)
        cv2.ellipse(m, (cx - bx0, cy - by0), ax, ang, 0, 360, 255, -1)
        sel = m > 0
        if not sel.any():
            continue
        col = _srgb_to_lin(np.clip(rng.choice([[150, 145, 135], [190, 180, 160], [120, 110, 100],
                                              [170, 130, 100], [215, 210, 198]]) *
                                   rng.uniform(0.8, 1.1), 0, 255))
        alb[by0:by1, bx0:bx1][sel] = col
        dist = cv2.distanceTransform(m, cv2.DIST_L2, 3)
        height[by0:by1, bx0:bx1] += np.where(sel, np.sqrt(np.clip(dist / max(1.0, ax[1]), 0, 1))
                                             * ax[1] * res * 0.8, 0).astype(np.float32)
    # straw: thin pale curved strands
    for _ in range(scene.n_straw):
        sx, sy = rng.uniform(x0, x1), rng.uniform(y0, y1)
        ln, ang = rng.uniform(0.03, 0.14), rng.uniform(0, 2 * np.pi)
        curv = rng.normal(0, 2.0)
        t = np.linspace(0, ln, 12)
        a = ang + curv * t
        pts = np.array([to_c(sx + np.sum(np.cos(a[:k + 1])) * ln / 12,
                             sy + np.sum(np.sin(a[:k + 1])) * ln / 12) for k in range(12)],
                       np.int32)
        thick = max(1, int(rng.uniform(0.001, 0.0028) / res))
        col = _srgb_to_lin(np.clip(np.array([205, 185, 125]) * rng.uniform(0.7, 1.15), 0, 255))
        box = _roi(height.shape, pts, thick + 2)
        if box is None:
            continue
        bx0, by0, bx1, by1 = box
        m = np.zeros((by1 - by0, bx1 - bx0), np.uint8)
        cv2.polylines(m, [pts - (bx0, by0)], False, 255, thick, cv2.LINE_AA)
        f = (m / 255.0).astype(np.float32)
        alb[by0:by1, bx0:bx1] = _mix(alb[by0:by1, bx0:bx1], col, f)
        height[by0:by1, bx0:bx1] += 0.002 * f
    # weeds
    _weeds(scene, rng, region, plants, alb, height, to_c)
    # shading from the height map, with short cast shadows by ray marching
    gy_, gx_ = np.gradient(height)
    sx, sy = gx_ / res, -gy_ / res           # canvas rows run towards -y
    nrm = 1.0 / np.sqrt(1.0 + sx * sx + sy * sy)
    nx, ny, nz = -sx * nrm, -sy * nrm, nrm
    vis = np.ones((hc, wc), np.float32)
    lxy = math.hypot(light.sun_dir[0], light.sun_dir[1])
    if lxy > 1e-3 and scene.sun > 0.05:
        tan_el = light.sun_dir[2] / lxy
        ux, uy = light.sun_dir[0] / lxy, light.sun_dir[1] / lxy
        for step in (2, 4, 7, 11, 16, 24, 34):
            dxp, dyp = ux * step, -uy * step
            shifted = cv2.warpAffine(height, np.float32([[1, 0, -dxp], [0, 1, -dyp]]),
                                     (wc, hc), borderMode=cv2.BORDER_REPLICATE)
            vis = np.minimum(vis, np.where(shifted > height + step * res * tan_el + 0.0005,
                                           0.0, 1.0).astype(np.float32))
        vis = cv2.GaussianBlur(vis, (0, 0), 1.0)
    ao = np.clip(1.0 - 60.0 * (cv2.GaussianBlur(height, (0, 0), 6.0) - height), 0.6, 1.0)
    ndl = np.maximum(0.0, _dot(light.sun_dir, nx, ny, nz)) * vis
    sun_part = alb * ndl[..., None] * light.sun_rgb
    sky_part = alb * ((0.55 + 0.45 * nz) * ao)[..., None] * light.sky_rgb
    aff = np.float32([[1 / res, 0, -x0 / res], [0, -1 / res, y1 / res]])
    return sun_part.astype(np.float32), sky_part.astype(np.float32), aff


def _weeds(scene: Scene, rng: np.random.Generator, region: tuple[float, float, float, float],
           plants: list[_Plant], alb: np.ndarray, height: np.ndarray,
           to_c: Any) -> None:
    """Draw weeds of several kinds into the soil albedo and height maps (in place)."""
    x0, y0, x1, y1 = region
    res = SOIL_RES_M

    def poly(pts: list[tuple[float, float]], col: np.ndarray, h: float) -> None:
        c = np.array([to_c(px_, py_) for px_, py_ in pts], np.int32)
        box = _roi(height.shape, c, 8)
        if box is None:
            return
        bx0, by0, bx1, by1 = box
        m = np.zeros((by1 - by0, bx1 - bx0), np.uint8)
        cv2.fillPoly(m, [c - (bx0, by0)], 255, cv2.LINE_AA)
        f = (m / 255.0).astype(np.float32)
        alb[by0:by1, bx0:bx1] = _mix(alb[by0:by1, bx0:bx1], col, f)
        hv = height[by0:by1, bx0:bx1]
        height[by0:by1, bx0:bx1] = np.maximum(hv, hv + h * cv2.GaussianBlur(f, (0, 0), 2.0)
                                              - 0.002)

    def blade(px_: float, py_: float, ang: float, ln: float, wd: float, kind: str
              ) -> list[tuple[float, float]]:
        s = np.linspace(0, 1, 10)
        if kind == "grass":
            w = wd * (1 - s) ** 0.7
        elif kind == "lobed":
            w = wd * np.sin(np.pi * s ** 0.7) * (0.55 + 0.45 * np.abs(np.sin(5 * np.pi * s)))
        else:
            w = wd * np.sin(np.pi * s) ** 0.8
        ca, sa = math.cos(ang), math.sin(ang)
        pairs = list(zip(s * ln, w, strict=True))
        left = [(px_ + a * ca - b * sa, py_ + a * sa + b * ca) for a, b in pairs]
        right = [(px_ + a * ca + b * sa, py_ + a * sa - b * ca) for a, b in pairs]
        return left + right[::-1]

    kinds = ("grass", "cotyledon", "rosette", "trefoil", "purslane", "goosefoot")
    for _ in range(scene.n_weeds):
        if plants and rng.uniform() < scene.weeds_near_heads:
            p = plants[int(rng.integers(len(plants)))]
            r = p.diameter / 2 + rng.uniform(0.0, 0.15)
            a = rng.uniform(0, 2 * np.pi)
            wx, wy = p.x + r * math.cos(a), p.y + r * math.sin(a)
        else:
            wx, wy = rng.uniform(x0, x1), rng.uniform(y0, y1)
        kind = kinds[int(rng.integers(len(kinds)))]
        g = rng.uniform(0.8, 1.15)
        if kind == "grass":
            col = _srgb_to_lin(np.clip(np.array([78, 122, 42]) * g, 0, 255))
            for _ in range(int(rng.integers(3, 10))):
                poly(blade(wx, wy, rng.uniform(0, 2 * np.pi), rng.uniform(0.03, 0.15),
                           rng.uniform(0.0015, 0.004), "grass"), col, 0.01)
        elif kind == "cotyledon":
            col = _srgb_to_lin(np.clip(np.array([112, 162, 62]) * g, 0, 255))
            a0, ln = rng.uniform(0, np.pi), rng.uniform(0.006, 0.02)
            for a in (a0, a0 + np.pi):
                poly(blade(wx, wy, a, ln, ln * 0.35, "oval"), col, 0.006)
        elif kind == "rosette":
            col = _srgb_to_lin(np.clip(np.array([62, 104, 44]) * g, 0, 255))
            n, ln = int(rng.integers(5, 10)), rng.uniform(0.03, 0.1)
            for k in range(n):
                poly(blade(wx, wy, k * 2 * np.pi / n + rng.normal(0, 0.2),
                           ln * rng.uniform(0.7, 1.0), ln * 0.15, "lobed"), col, 0.01)
            poly(blade(wx, wy, 0, 0.004, 0.004, "oval"),
                 _srgb_to_lin(np.array([120, 150, 80])), 0.012)
        elif kind == "trefoil":
            col = _srgb_to_lin(np.clip(np.array([70, 120, 74]) * g, 0, 255))
            for _ in range(int(rng.integers(1, 6))):
                tx, ty = wx + rng.normal(0, 0.02), wy + rng.normal(0, 0.02)
                a0, ln = rng.uniform(0, 2 * np.pi), rng.uniform(0.006, 0.013)
                for k in range(3):
                    poly(blade(tx, ty, a0 + k * 2 * np.pi / 3, ln, ln * 0.45, "oval"), col, 0.008)
        elif kind == "purslane":
            stem = _srgb_to_lin(np.array([130, 64, 54]))
            col = _srgb_to_lin(np.clip(np.array([92, 118, 50]) * g, 0, 255))
            for _ in range(int(rng.integers(3, 7))):
                a, ln = rng.uniform(0, 2 * np.pi), rng.uniform(0.03, 0.08)
                poly(blade(wx, wy, a, ln, 0.0015, "grass"), stem, 0.006)
                for t in np.linspace(0.3, 1.0, 4):
                    poly(blade(wx + t * ln * math.cos(a), wy + t * ln * math.sin(a),
                               a + rng.normal(0, 0.9), 0.01, 0.004, "oval"), col, 0.008)
        else:   # goosefoot: mealy, pale grey-green diamonds
            col = _srgb_to_lin(np.clip(np.array([128, 158, 108]) * g, 0, 255))
            for _ in range(int(rng.integers(4, 9))):
                ln = rng.uniform(0.015, 0.045)
                poly(blade(wx, wy, rng.uniform(0, 2 * np.pi), ln, ln * 0.4, "oval"), col, 0.015)
    del res


# ----------------------------------------------------------------------------- shadows


def _shadow_masks(scene: Scene, plants: list[_Plant], view: _View, light: _Light,
                  rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                     np.ndarray]:
    """Image-space masks (h, w) float32, 1 = in shadow: soil level, leaf level, machine
    (all levels); and the soil's ambient-occlusion factor."""
    h, w = view.h, view.w
    soil = np.zeros((h, w), np.float32)
    leaf = np.zeros((h, w), np.float32)
    cover = np.zeros((h, w), np.float32)
    machine = np.zeros((h, w), np.float32)
    lxy = math.hypot(light.sun_dir[0], light.sun_dir[1])
    cot = lxy / max(1e-3, light.sun_dir[2])
    ux, uy = (-light.sun_dir[0] / lxy, -light.sun_dir[1] / lxy) if lxy > 1e-6 else (0.0, 0.0)
    th = np.linspace(0, 2 * np.pi, 40, endpoint=False)

    def fill(mask: np.ndarray, pts_g: np.ndarray, zr: float) -> None:
        p = view.project(pts_g, zr)
        if np.all(np.isfinite(p)):
            cv2.fillPoly(mask, [np.round(p * 4).astype(np.int32)], 1.0, cv2.LINE_AA, 2)

    for p in plants:
        n = len(p.leaves)
        ros_r = 0.5 * p.diameter * (0.88 + 0.12 * np.cos(n * th + p.ball_angle))
        ros = np.column_stack((p.x + ros_r * np.cos(th), p.y + ros_r * np.sin(th)))
        fill(cover, ros, 0.0)
        ball = _ball_outline(p, 40)
        for f in (0.25, 0.5, 0.75, 1.0):
            off = np.array([ux, uy]) * cot
            fill(soil, ros + off * 0.04 * f, 0.0)
            fill(soil, ball + off * p.ball_z * f, 0.0)
            fill(leaf, ball + off * max(0.0, p.ball_z - 0.03) * f, 0.03)
    if scene.machine_shadow and lxy > 1e-6:
        # the shadow of a frame bar (and sometimes of a whole side of the machine)
        fp = view.cam.footprint(0.0)
        cx, cy = np.nanmean(fp, axis=0)
        ang = rng.uniform(0, np.pi)
        d = np.array([math.cos(ang), math.sin(ang)])
        nrm_ = np.array([-d[1], d[0]])
        off = rng.uniform(-0.3, 0.3)
        wid = rng.uniform(0.04, 0.14) if rng.uniform() < 0.6 else 3.0
        c0 = np.array([cx, cy]) + nrm_ * off
        poly = np.array([c0 - 3 * d, c0 + 3 * d, c0 + 3 * d + nrm_ * wid, c0 - 3 * d + nrm_ * wid])
        fill(machine, poly, 0.0)
    sig = max(0.6, scene.penumbra_m / max(1e-4, view.m_per_px(0.0, view.c[1], 0.0)))
    if scene.sun > 0.1:
        sig_soil = sig * (1.0 + 0.5 * min(cot, 4.0))
        soil = cv2.GaussianBlur(soil, (0, 0), sig_soil)
        leaf = cv2.GaussianBlur(leaf, (0, 0), sig)
        machine = cv2.GaussianBlur(machine, (0, 0), sig * 2)
    else:
        soil[:] = 0.0
        leaf[:] = 0.0
        machine[:] = 0.0
    ao = 1.0 - 0.55 * cv2.GaussianBlur(cover, (0, 0), 9.0)
    return np.clip(soil, 0, 1), np.clip(leaf, 0, 1), np.clip(machine, 0, 1), ao


# -------------------------------------------------------------------------------- camera


def _camera_pipeline(rad: np.ndarray, scene: Scene, rng: np.random.Generator) -> np.ndarray:
    """Linear RGB radiance (h, w, 3) -> 8-bit BGR as a camera would deliver it."""
    h, w, _ = rad.shape
    lum = rad @ np.array([0.2126, 0.7152, 0.0722], np.float32)
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    cw = np.exp(-(((xx - w / 2) / (0.5 * w)) ** 2 + ((yy - h / 2) / (0.5 * h)) ** 2))
    ae = 0.2 / max(1e-6, float((lum * cw).sum() / cw.sum()))       # centre-weighted AE
    img = rad * (ae * scene.exposure)
    r2 = ((xx - w / 2) ** 2 + (yy - h / 2) ** 2) / ((w / 2) ** 2 + (h / 2) ** 2)
    img = img * (1.0 - scene.vignette * r2 - 0.3 * scene.vignette * r2 * r2)[..., None]
    img = img * np.array(scene.wb[::-1], np.float32)[None, None, ::-1]   # wb is (r, g, b)
    img = cv2.GaussianBlur(img, (0, 0), scene.blur_px)
    if scene.motion_px > 0.5:
        k = np.zeros((int(2 * scene.motion_px) + 1,) * 2, np.float32)
        k[:, k.shape[1] // 2] = 1.0
        img = cv2.filter2D(img, -1, k / k.sum())
    # Bayer RGGB mosaic, noise, demosaic (OpenCV names the pattern by its second row)
    raw = np.empty((h, w), np.float32)
    raw[0::2, 0::2] = img[0::2, 0::2, 0]
    raw[0::2, 1::2] = img[0::2, 1::2, 1]
    raw[1::2, 0::2] = img[1::2, 0::2, 1]
    raw[1::2, 1::2] = img[1::2, 1::2, 2]
    raw = np.clip(raw, 0, None)
    sigma = np.sqrt(scene.shot * raw + scene.read ** 2)
    raw = raw + sigma * rng.standard_normal((h, w)).astype(np.float32)
    raw16 = np.clip(raw * 65535.0, 0, 65535).astype(np.uint16)
    rgb = cv2.cvtColor(raw16, cv2.COLOR_BayerBG2RGB).astype(np.float32) / 65535.0
    # tone: sRGB curve with a soft shoulder, then sharpening
    rgb = rgb / (1.0 + 0.15 * rgb)
    out = _lin_to_srgb(rgb * 1.15)
    if scene.sharpen > 0:
        bl = cv2.GaussianBlur(out, (0, 0), 1.2)
        out = out + scene.sharpen * (out - bl)
    bgr = np.clip(out[..., ::-1] * 255.0 + 0.5, 0, 255).astype(np.uint8)
    if scene.jpeg_quality:
        ok, enc = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, scene.jpeg_quality])
        if ok:
            bgr = cv2.imdecode(enc, cv2.IMREAD_COLOR)
    return np.ascontiguousarray(bgr)


# ---------------------------------------------------------------------------------- truth


def _truth(p: _Plant, view: _View) -> TruthHead:
    z = p.ball_z
    c = view.project(np.array([[p.x, p.y]]), z)[0]
    ring = np.column_stack((p.x + p.ball_r * np.cos(np.linspace(0, 6.28, 16)),
                            p.y + p.ball_r * np.sin(np.linspace(0, 6.28, 16))))
    rp = float(np.mean(np.hypot(*(view.project(ring, z) - c).T)))
    rr = np.sqrt(np.linspace(0.02, 1.0, 14))[:, None] * 0.5 * p.diameter
    tt = np.linspace(0, 2 * np.pi, 36, endpoint=False)[None, :]
    disc = np.column_stack(((p.x + rr * np.cos(tt)).ravel(), (p.y + rr * np.sin(tt)).ravel()))
    q = view.project(disc, 0.03)
    inside = ((q[:, 0] >= -0.5) & (q[:, 0] <= view.w - 0.5) &
              (q[:, 1] >= -0.5) & (q[:, 1] <= view.h - 0.5))
    dring = np.column_stack((p.x + 0.5 * p.diameter * np.cos(tt[0]),
                             p.y + 0.5 * p.diameter * np.sin(tt[0])))
    dp = 2.0 * float(np.mean(np.hypot(*(view.project(dring, 0.03) -
                                        view.project(np.array([[p.x, p.y]]), 0.03)).T)))
    return TruthHead(float(c[0]), float(c[1]), rp, float(inside.mean()), p.x, p.y, p.diameter,
                     dp, p.ball_r, p.ball_z, p.young, p.row)


# --------------------------------------------------------------------------------- render


@dataclass
class Frame:
    """One rendered frame: BGR image (h, w, 3) uint8, truth heads, camera, scene knobs."""

    image: np.ndarray
    heads: list[TruthHead]
    camera: CameraModel
    scene: Scene


def render_frame(condition: str, seed: int, camera: CameraModel | None = None) -> Frame:
    """Render one frame of ``condition`` (see CONDITIONS) for ``seed``; deterministic."""
    rng = np.random.default_rng([_condition_code(condition), int(seed)])
    scene = _scene(condition, rng)
    cam = camera if camera is not None else base_camera()
    if scene.tilt_deg:
        cam = tilted_camera(cam, scene.tilt_deg)
    view = _View(cam)
    fp = cam.footprint(0.0)
    margin = 0.45
    region = (float(np.nanmin(fp[:, 0]) - margin), float(np.nanmin(fp[:, 1]) - margin),
              float(np.nanmax(fp[:, 0]) + margin), float(np.nanmax(fp[:, 1]) + margin))
    light = _light(scene)
    pal = _leaf_palette(scene, rng)
    plants = _plants(scene, rng, region, pal)
    # keep plants whose disc can reach the image
    keep = []
    for p in plants:
        bb = view.bbox(np.array([[p.x - p.diameter, p.y - p.diameter],
                                 [p.x + p.diameter, p.y + p.diameter],
                                 [p.x - p.diameter, p.y + p.diameter],
                                 [p.x + p.diameter, p.y - p.diameter]]), 0.0, pad=0)
        if bb is not None:
            keep.append(p)
    plants = keep
    soil_region = (float(np.nanmin(fp[:, 0]) - 0.05), float(np.nanmin(fp[:, 1]) - 0.05),
                   float(np.nanmax(fp[:, 0]) + 0.05), float(np.nanmax(fp[:, 1]) + 0.05))
    sun_c, sky_c, aff = _soil(scene, rng, soil_region, plants, light)
    h0, _ = view.h_plane(0.0)
    a3 = np.vstack((aff, [0, 0, 1]))
    hcan = h0 @ np.linalg.inv(a3)
    wh = (view.w, view.h)
    sun_i = cv2.warpPerspective(sun_c, hcan, wh, flags=cv2.INTER_LINEAR,
                                borderMode=cv2.BORDER_REFLECT)
    sky_i = cv2.warpPerspective(sky_c, hcan, wh, flags=cv2.INTER_LINEAR,
                                borderMode=cv2.BORDER_REFLECT)
    sh_soil, sh_leaf, sh_mach, ao = _shadow_masks(scene, plants, view, light, rng)
    img = (sun_i * ((1.0 - sh_soil) * (1.0 - sh_mach))[..., None] +
           sky_i * ao[..., None]).astype(np.float32)
    tex = _Tex(rng)
    leaf_shadow = 1.0 - (1.0 - sh_leaf) * (1.0 - sh_mach)
    layers: list[tuple[float, int, Any]] = []
    for i, p in enumerate(plants):
        for lf in p.leaves:
            layers.append((lf.z, i, lf))
    if scene.canopy:   # older lower leaves filling the gaps between plants
        fp_area = float((region[2] - region[0]) * (region[3] - region[1]))
        for _ in range(int(25 * fp_area)):
            d = _make_plant(scene, rng, float(rng.uniform(region[0], region[2])),
                            float(rng.uniform(region[1], region[3])), -1, pal, 0.27)
            for lf in d.leaves[:3]:
                lf.z = 0.002
                lf.colour = (lf.colour * np.float32(rng.uniform(0.55, 0.9))).astype(np.float32)
                layers.append((lf.z, -1, lf))
    layers.sort(key=lambda t: (t[0], t[1]))
    for _, _, lf in layers:
        _draw_leaf(img, lf, view, light, tex, leaf_shadow, 0.85)
    for p in plants:
        if not p.young:
            _draw_ball(img, p, view, light, tex, sh_mach)
        for lf in p.wrappers:
            _draw_leaf(img, lf, view, light, tex, sh_mach, 1.0)
    image = _camera_pipeline(img, scene, rng)
    heads = [t for t in (_truth(p, view) for p in plants) if t.visible_fraction > 0.0]
    return Frame(image, heads, cam, scene)


def render(condition: str, seed: int) -> tuple[np.ndarray, list[TruthHead], CameraModel]:
    """Render one frame: (BGR uint8 image 640x480, truth heads, the CameraModel used)."""
    f = render_frame(condition, seed)
    return f.image, f.heads, f.camera


def draw_truth(image: np.ndarray, heads: list[TruthHead]) -> np.ndarray:
    """A copy of ``image`` with the truth drawn: ball circle (yellow: required, grey: less
    than half visible) and the centre cross."""
    out = image.copy()
    for t in heads:
        col = (0, 230, 255) if t.visible_fraction >= 0.5 else (160, 160, 160)
        c = (round(t.u), round(t.v))
        cv2.circle(out, c, max(2, round(t.ball_radius_px)), col, 1, cv2.LINE_AA)
        cv2.drawMarker(out, c, col, cv2.MARKER_CROSS, 10, 1)
    return out
