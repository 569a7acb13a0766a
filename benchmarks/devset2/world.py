"""A second, independent synthetic field for the head detector: a shaded 3-D height field.

The scene is built as a height field on a ground grid (vehicle frame: x right, y forward, z up,
metres; about 1.7 mm per cell) holding for every cell the height of the topmost surface, its
albedo (linear reflectance) and a specular weight. Plants are modelled in 3-D: a head is a
dome (part of an ellipsoid, its top 0.08-0.15 m above the soil for mature heads) with a
non-circular outline, covered by the edges of its own cover leaves; around it wrapper leaves
are curved, cupped 3-D blades (two whorls) that rise over the ball's flank, so the ball's edge
is partly hidden, as in a field. Surfaces are composited by height (a z-buffer seen from
above). Shading is computed per cell from the surface normals (height gradient plus a
procedural crinkle / vein bump), a sun direction (Lambert + Blinn specular), a hemispherical
sky with ambient occlusion from the height field, and cast shadows marched through the height
field towards the sun. The image is then ray-cast: every pixel's ray (from
``CameraModel.pixel_rays``) is marched down through the height field to its first hit, so
tilted cameras see parallax and the sides of heads. Last, a camera pipeline: auto exposure
times an exposure factor, white balance, vignetting, a Bayer mosaic with shot and read noise,
demosaicing, sRGB gamma, lens blur and JPEG.

``render(condition, seed)`` returns ``(bgr uint8 480x640, [TruthHead, ...], CameraModel)``;
the same arguments give the same frame. Truth per plant: the pixel where the top of the head
appears, the visible radius of its compact ball in px (0.3 of the plant radius for young or
loose heads), the fraction of the plant disc inside the frame and the ground position (m).

This is a DEVELOPMENT world written without reading the detector or the other scene
generators (see README.md next to this file).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from lettuce_harvester.perception.camera_model import (
    CameraIntrinsics,
    CameraModel,
    CameraMounting,
    rotation_vehicle_to_camera,
)

CONDITIONS: tuple[str, ...] = (
    "nominal", "low_sun", "overcast", "exposure", "border", "oblique", "closed_canopy",
    "pale_centre", "young", "weeds", "mulch", "butterhead", "romaine", "jpeg_noise",
    "red_leaf",
)
"""Scene conditions ``render`` knows."""

WIDTH, HEIGHT = 640, 480
"""Image size, px."""

CELL_M = 0.0017
"""Nominal ground-grid cell size, m (the image samples ~1.6 mm per px at the centre)."""


@dataclass(frozen=True)
class TruthHead:
    """One plant's truth.

    ``u``, ``v``: pixel where the top of the head (ball top, or the heart of a ball-less plant)
    appears, px. ``ball_radius_px``: visible radius of the compact ball in px (0.3 of the plant
    radius for young and loose heads). ``visible_fraction``: fraction of the plant's ground
    disc inside the frame (0-1). ``x_m``, ``y_m``: ground position (vehicle frame, m).
    ``plant_radius_m``, ``top_height_m``: plant radius and head-top height, m.
    """

    u: float
    v: float
    ball_radius_px: float
    visible_fraction: float
    x_m: float
    y_m: float
    plant_radius_m: float
    top_height_m: float
    variety: str


@dataclass
class Plant:
    """A plant's geometry (metres, radians) and colours (linear RGB reflectance)."""

    x: float
    y: float
    radius: float            # plant (leaf-tip) radius, m
    ball_radius: float       # 0 for ball-less plants, m
    top: float               # height of the head top / heart, m
    variety: str
    phi: float = 0.0         # orientation of the long axis, rad
    elong: float = 1.0       # long / short axis ratio of the whole plant
    loose: bool = False      # truth radius = 0.3 plant radius
    leaf_rgb: tuple[float, float, float] = (0.05, 0.14, 0.03)
    ball_rgb: tuple[float, float, float] = (0.2, 0.36, 0.11)
    pale: float = 0.0        # 0-1 whitening of the ball's top
    crinkle: float = 1.0     # savoy bump amplitude scale
    frill: float = 0.0       # leaf margin frilliness 0-1
    seed: int = 0


@dataclass
class Scene:
    """Frame parameters drawn for a condition (all units in the field names or docs)."""

    camera: CameraModel
    sun_elev_deg: float = 50.0
    sun_az_deg: float = 30.0
    sun_power: float = 1.0          # direct irradiance relative to the sky's
    sun_rgb: tuple[float, float, float] = (1.0, 0.97, 0.92)
    sky_rgb: tuple[float, float, float] = (0.55, 0.62, 0.75)
    soil: str = "loam"              # clay_wet, silt_dry, loam
    mulch: str = ""                 # "", black, white
    drip_tape: bool = False
    weeds: int = 3
    stones: int = 10
    straw: int = 0
    exposure: float = 1.0
    wb: tuple[float, float, float] = (1.0, 1.0, 1.0)
    vignette: float = 0.2
    noise: float = 1.0              # sensor noise scale
    jpeg_quality: int = 90
    blur_sigma_px: float = 0.6
    plants: list[Plant] = field(default_factory=list)


# ----------------------------------------------------------------------------- noise fields


def _value_noise(rng: np.random.Generator, shape: tuple[int, int], cell_px: float,
                 aspect: float = 1.0) -> np.ndarray:
    """Smooth noise (float32, ~N(0, 1)) with features ~``cell_px`` cells across; ``aspect``
    stretches features along the rows' axis (y) by that factor."""
    h, w = shape
    gh = max(2, int(h / (cell_px * aspect)) + 3)
    gw = max(2, int(w / cell_px) + 3)
    g = rng.standard_normal((gh, gw)).astype(np.float32)
    big = cv2.resize(g, (int(gw * cell_px), int(gh * cell_px * aspect)),
                     interpolation=cv2.INTER_CUBIC)
    oy = int(rng.integers(0, max(1, big.shape[0] - h)))
    ox = int(rng.integers(0, max(1, big.shape[1] - w)))
    out = big[oy:oy + h, ox:ox + w]
    if out.shape != (h, w):
        out = cv2.resize(out, (w, h))
    return (out / (out.std() + 1e-6)).astype(np.float32)


def _fbm(rng: np.random.Generator, shape: tuple[int, int], cell_px: float, octaves: int = 3,
         aspect: float = 1.0) -> np.ndarray:
    """Fractal sum of value noise: octaves halving in size and amplitude (~unit std)."""
    out = np.zeros(shape, np.float32)
    amp = 1.0
    for k in range(octaves):
        out += amp * _value_noise(rng, shape, max(1.5, cell_px / 2 ** k), aspect)
        amp *= 0.5
    return out / (out.std() + 1e-6)


# ----------------------------------------------------------------------------- the ground grid


class Grid:
    """Ground grid: ``h`` height (m), ``alb`` linear RGB albedo, ``spec`` specular weight,
    ``bump`` extra height (m) used for normals only; cell (i, j) is at
    (x0 + j * cell, y0 + i * cell)."""

    def __init__(self, x0: float, y0: float, nx: int, ny: int, cell: float) -> None:
        self.x0, self.y0, self.nx, self.ny, self.cell = x0, y0, nx, ny, cell
        self.h = np.zeros((ny, nx), np.float32)
        self.alb = np.zeros((ny, nx, 3), np.float32)
        self.spec = np.zeros((ny, nx), np.float32)
        self.bump = np.zeros((ny, nx), np.float32)
        self.veg = np.zeros((ny, nx), np.float32)   # translucency weight (leaves)
        self.ground = self.h                          # soil height before plants, m

    def window(self, x: float, y: float, r: float) -> tuple[slice, slice, np.ndarray, np.ndarray]:
        """Slices of the cells within ``r`` m (a square) of (x, y), and their offsets dx, dy
        (m) from (x, y)."""
        j0 = max(0, int((x - r - self.x0) / self.cell))
        j1 = min(self.nx, int((x + r - self.x0) / self.cell) + 2)
        i0 = max(0, int((y - r - self.y0) / self.cell))
        i1 = min(self.ny, int((y + r - self.y0) / self.cell) + 2)
        if j1 <= j0 or i1 <= i0:
            return slice(0, 0), slice(0, 0), np.zeros((0, 0), np.float32), np.zeros((0, 0),
                                                                                    np.float32)
        dx = (self.x0 + np.arange(j0, j1, dtype=np.float32) * self.cell - x)[None, :]
        dy = (self.y0 + np.arange(i0, i1, dtype=np.float32) * self.cell - y)[:, None]
        dx, dy = np.broadcast_arrays(dx, dy)
        return slice(i0, i1), slice(j0, j1), dx, dy

    def paint(self, si: slice, sj: slice, z: np.ndarray, mask: np.ndarray, rgb: np.ndarray,
              spec: float | np.ndarray = 0.0, bump: float | np.ndarray = 0.0,
              veg: float = 0.0) -> None:
        """Z-buffer a surface into the window: where ``mask`` and ``z`` (m) is above the
        current top, the surface becomes the top with albedo ``rgb`` (..., 3)."""
        top = mask & (z > self.h[si, sj])
        if not top.any():
            return
        self.h[si, sj][top] = z[top]
        a = self.alb[si, sj]
        a[top] = rgb[top] if rgb.ndim == 3 else rgb
        s = self.spec[si, sj]
        s[top] = spec[top] if isinstance(spec, np.ndarray) else spec
        b = self.bump[si, sj]
        b[top] = bump[top] if isinstance(bump, np.ndarray) else bump
        self.veg[si, sj][top] = veg


def _grid_for(camera: CameraModel) -> Grid:
    """A grid covering the camera footprint (at z = 0 and at the top of tall plants) plus a
    margin for plants and shadows cast from outside the frame."""
    pts = np.concatenate([camera.footprint(0.0), camera.footprint(0.25)])
    pts = pts[np.isfinite(pts).all(axis=1)]
    x0, y0 = pts.min(axis=0) - 0.2
    x1, y1 = pts.max(axis=0) + 0.2
    cell = CELL_M
    while (x1 - x0) * (y1 - y0) / cell ** 2 > 1.3e6:
        cell *= 1.1
    return Grid(float(x0), float(y0), int((x1 - x0) / cell) + 1, int((y1 - y0) / cell) + 1,
                cell)


# ----------------------------------------------------------------------------- soil and clutter


_SOILS = {
    "clay_wet": ((0.050, 0.040, 0.031), (0.085, 0.068, 0.050), 0.25),
    "silt_dry": ((0.26, 0.23, 0.185), (0.36, 0.32, 0.26), 0.02),
    "loam": ((0.11, 0.085, 0.062), (0.19, 0.15, 0.11), 0.06),
}
"""Soil: (wet colour, dry colour, specular weight), linear RGB."""


def _soil(g: Grid, sc: Scene, rng: np.random.Generator, rows_x: list[float],
          heading: float) -> None:
    """Bed and furrows, clods, roughness, moisture; mulch film and drip tape on top."""
    shape = (g.ny, g.nx)
    c = 0.01 / g.cell  # cells per cm
    xx = (g.x0 + np.arange(g.nx, dtype=np.float32) * g.cell)[None, :]
    yy = (g.y0 + np.arange(g.ny, dtype=np.float32) * g.cell)[:, None]
    # lateral coordinate across the (slightly turned) rows
    lat = xx * math.cos(heading) - yy * math.sin(heading)
    centre = float(np.mean(rows_x))
    half_bed = 0.5 * (max(rows_x) - min(rows_x)) + rng.uniform(0.22, 0.32)
    d = np.abs(lat - centre)
    bed = 1.0 - np.clip((d - half_bed) / 0.08, 0.0, 1.0)
    furrow_depth = rng.uniform(0.03, 0.09)
    z = furrow_depth * (bed - 1.0)
    # planter press-wheel grooves beside each line
    for rx in rows_x:
        for side in (-1, 1):
            z -= 0.006 * np.exp(-((lat - rx - side * rng.uniform(0.07, 0.11)) / 0.015) ** 2)
    rough = _fbm(rng, shape, 3 * c, 3)
    clod_n = _value_noise(rng, shape, rng.uniform(1.0, 2.5) * c)
    clods = np.clip(clod_n - 0.6, 0, None) * rng.uniform(0.004, 0.012)
    z = z + 0.0025 * rough + clods
    wet_c, dry_c, sp = _SOILS[sc.soil]
    moist = np.clip(0.5 + 0.35 * _fbm(rng, shape, 12 * c, 2) - 8.0 * clods
                    - 3.0 * (bed - 1.0) * 0.3, 0, 1)
    if sc.soil == "clay_wet":
        moist = np.clip(moist + 0.3, 0, 1)
    speck = _value_noise(rng, shape, 0.8)
    col = (np.asarray(dry_c, np.float32) * (1 - moist)[..., None]
           + np.asarray(wet_c, np.float32) * moist[..., None])
    col *= (1.0 + 0.12 * speck + 0.1 * _value_noise(rng, shape, 4 * c))[..., None]
    g.h[:] = z
    g.alb[:] = col
    g.spec[:] = sp * moist
    g.bump[:] = 0.0015 * speck * (1 - moist)
    if sc.mulch:
        wr = _fbm(rng, shape, 8 * c, 2, aspect=3.0)
        film_z = 0.002 + 0.004 * wr + furrow_depth * (bed - 1.0)
        on = d < half_bed - 0.03
        if sc.mulch == "black":
            fc = np.full(shape + (3,), (0.022, 0.022, 0.025), np.float32)
            fspec = 0.9
        else:
            dirt = np.clip(_fbm(rng, shape, 6 * c, 3) - 0.8, 0, 1)[..., None]
            fc = ((0.62, 0.63, 0.60) * (1 - dirt) + np.asarray(dry_c) * dirt).astype(np.float32)
            fspec = 0.35
        # planting holes around each plant: soil visible
        for p in sc.plants:
            hole_r = rng.uniform(0.035, 0.06)
            on &= (xx - p.x) ** 2 + (yy - p.y) ** 2 > hole_r ** 2
        g.h[on] = np.maximum(g.h[on], film_z[on])
        g.alb[on] = fc[on]
        g.spec[on] = fspec
        g.bump[on] = 0.0008 * _value_noise(rng, shape, 2 * c)[on]
    if sc.drip_tape:
        tx = rows_x[0] + rng.choice([-1, 1]) * rng.uniform(0.04, 0.1)
        wiggle = 0.01 * _value_noise(rng, (g.ny, 1), 40 * c)
        dd = np.abs(lat - tx - wiggle)
        tape = dd < 0.008
        tz = (furrow_depth * (bed - 1.0) + 0.003 + 0.005 * np.sqrt(np.clip(
            1 - (dd / 0.008) ** 2, 0, 1)))
        on = tape & (tz > g.h)
        g.h[on] = tz[on]
        g.alb[on] = (0.03, 0.03, 0.032)
        g.spec[on] = 0.8
        g.bump[on] = 0.0


def _stones(g: Grid, n: int, rng: np.random.Generator) -> None:
    """Small stones: flattened ellipsoids, grey / beige / reddish, 0.5-4 cm radius."""
    for _ in range(n):
        x = rng.uniform(g.x0, g.x0 + g.nx * g.cell)
        y = rng.uniform(g.y0, g.y0 + g.ny * g.cell)
        r = rng.uniform(0.005, 0.04) * (1 if rng.random() < 0.8 else 0.5)
        si, sj, dx, dy = g.window(x, y, r * 1.4)
        if dx.size == 0:
            continue
        a = rng.uniform(0, math.pi)
        e = rng.uniform(1.0, 1.6)
        px = (dx * math.cos(a) + dy * math.sin(a)) / (r * e ** 0.5)
        py = (-dx * math.sin(a) + dy * math.cos(a)) * e ** 0.5 / r
        q = 1 - px * px - py * py
        m = q > 0
        base = g.h[si, sj]
        z = base + r * 0.5 * np.sqrt(np.clip(q, 0, 1))
        tone = rng.uniform(0.12, 0.4)
        hue = np.array([1.0, rng.uniform(0.85, 1.0), rng.uniform(0.7, 0.95)], np.float32)
        rgb = np.broadcast_to(tone * hue, dx.shape + (3,))
        g.paint(si, sj, z.astype(np.float32), m, rgb, spec=0.15)


def _straw(g: Grid, n: int, rng: np.random.Generator) -> None:
    """Straw and chaff: thin pale-yellow strips 3-12 cm long, in loose clusters."""
    centres = [(rng.uniform(g.x0, g.x0 + g.nx * g.cell), rng.uniform(g.y0, g.y0 + g.ny * g.cell))
               for _ in range(max(1, n // 8))]
    for _ in range(n):
        cx, cy = centres[int(rng.integers(len(centres)))]
        x, y = cx + rng.normal(0, 0.08), cy + rng.normal(0, 0.08)
        length = rng.uniform(0.03, 0.12)
        width = rng.uniform(0.0015, 0.004)
        a = rng.uniform(0, math.pi)
        si, sj, dx, dy = g.window(x, y, length * 0.6)
        if dx.size == 0:
            continue
        al = dx * math.cos(a) + dy * math.sin(a)
        ac = -dx * math.sin(a) + dy * math.cos(a)
        m = (np.abs(al) < length / 2) & (np.abs(ac) < width / 2)
        z = g.h[si, sj] + 0.002 + 0.002 * (al / length + 0.5)
        tone = rng.uniform(0.7, 1.3)
        rgb = np.broadcast_to(np.array([0.45, 0.37, 0.17], np.float32) * tone, dx.shape + (3,))
        g.paint(si, sj, z.astype(np.float32), m, rgb, spec=0.3)


def _weeds(g: Grid, n: int, rng: np.random.Generator, avoid: list[Plant]) -> None:
    """Weeds: broadleaf rosettes (2-6 cm radius, lobed), grass tufts (blades), small
    reddish-stemmed purslane-like mats; placed anywhere but under the crop's balls."""
    for _ in range(n):
        for _try in range(10):
            x = rng.uniform(g.x0, g.x0 + g.nx * g.cell)
            y = rng.uniform(g.y0, g.y0 + g.ny * g.cell)
            if all(math.hypot(x - p.x, y - p.y) > 0.6 * p.radius for p in avoid):
                break
        kind = rng.choice(["broadleaf", "grass", "mat"], p=[0.5, 0.3, 0.2])
        if kind == "grass":
            nb = int(rng.integers(4, 12))
            for _b in range(nb):
                a = rng.uniform(0, 2 * math.pi)
                length = rng.uniform(0.04, 0.15)
                w = rng.uniform(0.0015, 0.003)
                si, sj, dx, dy = g.window(x + 0.5 * length * math.cos(a),
                                          y + 0.5 * length * math.sin(a), length * 0.6)
                if dx.size == 0:
                    continue
                ddx = dx + 0.5 * length * math.cos(a)
                ddy = dy + 0.5 * length * math.sin(a)
                al = ddx * math.cos(a) + ddy * math.sin(a)
                ac = -ddx * math.sin(a) + ddy * math.cos(a)
                t = al / length
                bend = 0.15 * length * t * t * rng.uniform(-1, 1)
                m = (t > 0) & (t < 1) & (np.abs(ac - bend) < w * (1 - 0.7 * t))
                z = g.h[si, sj] + 0.03 * np.sin(np.pi * np.clip(t, 0, 1) * 0.8) + 0.002
                tone = rng.uniform(0.8, 1.25)
                rgb = np.broadcast_to(np.array([0.06, 0.14, 0.035], np.float32) * tone,
                                      dx.shape + (3,))
                g.paint(si, sj, z.astype(np.float32), m, rgb, spec=0.3, veg=1.0)
        else:
            big = kind == "broadleaf"
            r = rng.uniform(0.02, 0.065) if big else rng.uniform(0.02, 0.05)
            lobes = int(rng.integers(3, 7)) if big else int(rng.integers(6, 12))
            si, sj, dx, dy = g.window(x, y, r * 1.2)
            if dx.size == 0:
                continue
            rr = np.hypot(dx, dy) / r
            th = np.arctan2(dy, dx) + rng.uniform(0, 2 * math.pi)
            lobe = np.abs(np.cos(0.5 * lobes * th)) ** (0.6 if big else 2.0)
            m = rr < (0.35 + 0.65 * lobe)
            z = g.h[si, sj] + (0.012 if big else 0.005) * (1.2 - rr) * lobe + 0.002
            base = (np.array([0.07, 0.17, 0.03], np.float32) if big
                    else np.array([0.05, 0.12, 0.03], np.float32))
            vein = np.exp(-((np.abs(np.sin(0.5 * lobes * th)) * rr) / 0.06) ** 2)
            rgb = base * rng.uniform(0.8, 1.3) * (1 + 0.4 * vein)[..., None]
            if not big:
                rgb = rgb * np.array([1.6, 0.9, 1.0], np.float32)
            g.paint(si, sj, z.astype(np.float32), m, rgb.astype(np.float32), spec=0.4,
                    bump=0.0005 * vein, veg=1.0)


# ----------------------------------------------------------------------------- lettuce plants


def _plant(g: Grid, p: Plant, fine: np.ndarray) -> None:
    """Paint one plant: wrapper leaves (two whorls of cupped, crinkled blades with midribs
    and veins) and, for heading varieties, the ball with its cover-leaf edges."""
    rng = np.random.default_rng(p.seed)
    si, sj, dx, dy = g.window(p.x, p.y, p.radius * (p.elong ** 0.5) * 1.1)
    if dx.size == 0:
        return
    ground = float(np.median(g.ground[si, sj]))
    fn = fine[si, sj]
    # normalised plant coordinates: the elongated plant maps to a circle of radius 1
    c, s = math.cos(p.phi), math.sin(p.phi)
    ex = (dx * c + dy * s) / (p.radius * p.elong ** 0.5)
    ey = (-dx * s + dy * c) * p.elong ** 0.5 / p.radius
    r = np.hypot(ex, ey)
    th = np.arctan2(ey, ex)
    leaf = np.asarray(p.leaf_rgb, np.float32)
    rb = p.ball_radius / p.radius if p.ball_radius > 0 else 0.0
    whorls: list[tuple[int, float, float, float, float]] = []
    # (number of leaves, inner radius, outer radius, peak height m, peak position 0-1)
    if p.variety in ("young",):
        whorls.append((int(rng.integers(5, 8)), 0.02, 1.0, p.top * 0.8, 0.65))
        whorls.append((int(rng.integers(3, 5)), 0.0, 0.45, p.top, 0.8))
    elif p.variety == "red_leaf":
        whorls.append((int(rng.integers(7, 10)), 0.05, 1.0, 0.45 * p.top, 0.45))
        whorls.append((int(rng.integers(6, 9)), 0.0, 0.75, 0.8 * p.top, 0.55))
        whorls.append((int(rng.integers(4, 6)), 0.0, 0.4, p.top, 0.7))
    elif p.variety == "romaine":
        whorls.append((int(rng.integers(5, 8)), 0.05, 1.0, 0.5 * p.top, 0.5))
        whorls.append((int(rng.integers(4, 6)), 0.1, 0.8, 0.75 * p.top, 0.45))
    else:
        outer_h = rng.uniform(0.025, 0.05)
        whorls.append((int(rng.integers(6, 9)), 0.1, 1.0, outer_h, rng.uniform(0.3, 0.45)))
        inner_h = (p.top - ground) * rng.uniform(0.5, 0.75)
        ro_in = min(0.95, rb + rng.uniform(0.25, 0.4))
        whorls.append((int(rng.integers(4, 7)), 0.1, ro_in, max(inner_h, outer_h + 0.01),
                       float(np.clip((rb * 0.95 - 0.1) / (ro_in - 0.1), 0.3, 0.8))))
    layer = 0.0
    for nleaf, r_in, r_out, zpk, tpk in whorls:
        a0 = rng.uniform(0, 2 * math.pi)
        for k in range(nleaf):
            layer += 0.0008
            al = a0 + 2 * math.pi * k / nleaf + rng.normal(0, 0.25)
            ro = r_out * rng.uniform(0.85, 1.05)
            ri = r_in
            width = (ri + 0.55 * (ro - ri)) * math.tan(math.pi / nleaf) * rng.uniform(1.2, 1.6)
            # the leaf's bounding square inside the plant window (normalised -> world)
            mid_n = 0.5 * (ri + ro)
            rho = (max(0.5 * (ro - ri), width * 1.6) + 0.05) * p.radius * p.elong ** 0.5
            cxn, cyn = mid_n * math.cos(al), mid_n * math.sin(al)
            wx = (cxn * p.radius * p.elong ** 0.5) * c - (cyn * p.radius / p.elong ** 0.5) * s
            wy = (cxn * p.radius * p.elong ** 0.5) * s + (cyn * p.radius / p.elong ** 0.5) * c
            bj0 = max(0, int((wx - rho - dx[0, 0]) / g.cell))
            bj1 = min(dx.shape[1], int((wx + rho - dx[0, 0]) / g.cell) + 2)
            bi0 = max(0, int((wy - rho - dy[0, 0]) / g.cell))
            bi1 = min(dx.shape[0], int((wy + rho - dy[0, 0]) / g.cell) + 2)
            if bj1 <= bj0 or bi1 <= bi0:
                continue
            sub = (slice(bi0, bi1), slice(bj0, bj1))
            lsi = slice(si.start + bi0, si.start + bi1)
            lsj = slice(sj.start + bj0, sj.start + bj1)
            rl, thl, fl = r[sub], th[sub], fn[sub]
            along = rl * np.cos(thl - al)
            across = rl * np.sin(thl - al)
            t = (along - ri) / max(ro - ri, 1e-3)
            wave = 1.0 + (0.06 + 0.35 * p.frill) * np.sin(
                t * rng.uniform(8, 14) * (1 + 3 * p.frill) + rng.uniform(0, 6.3))
            if p.frill:
                wave = wave + 0.2 * p.frill * fl
            blade = ((t - 0.55) / 0.47) ** 2 + (across / (width * wave)) ** 2
            m = (blade < 1.0) & (t > 0) & (along > 0)
            if not m.any():
                continue
            tt = np.clip(t, 0, 1)
            droop = 1 - rng.uniform(0.15, 0.45)
            rise = np.where(tt < tpk, np.sin(0.5 * math.pi * np.minimum(tt / tpk, 1.0)),
                            1.0 - droop * (np.clip(tt - tpk, 0, None) / (1 - tpk)) ** 1.5)
            cup = rng.uniform(0.1, 0.35) * (across / width) ** 2
            crink = 0.0018 * p.crinkle * fl * (0.5 + tt)
            z = ground + 0.004 + layer + zpk * (rise + cup) + crink
            # veins: raised pale midrib and lateral veins running out to the margin
            mid = np.exp(-(np.abs(across) / (0.05 * width + 1e-4)) ** 2) * (tt < 0.97)
            lat_v = np.exp(-((np.mod(t * 7.0 - 1.6 * np.sqrt(np.abs(across) / width + 1e-6)
                                     + 0.15 * fl, 1.0) - 0.5) / 0.05) ** 2) * (1 - mid)
            vein = np.clip(mid + 0.15 * lat_v, 0, 1)
            shade = rng.uniform(0.8, 1.2)
            base_col = leaf * shade
            if p.variety == "red_leaf":
                green = np.array([0.07, 0.15, 0.03], np.float32)
                tip = np.clip((tt - 0.25) / 0.5, 0, 1)[..., None]
                col = green * (1 - tip) + base_col * tip
            else:
                grad = (0.75 + 0.5 * (1 - tt))[..., None]  # paler towards the base
                col = base_col * grad
                if p.variety == "young":
                    col = col * 1.2
            vein_col = (np.array([0.16, 0.12, 0.06], np.float32) if p.variety == "red_leaf"
                        else np.array([0.22, 0.32, 0.15], np.float32))
            col = col * (1 - 0.5 * vein[..., None]) + vein_col * 0.5 * vein[..., None]
            if rng.random() < 0.15 and zpk < 0.06:   # a yellowing, senescent outer leaf
                col = col * np.array([1.8, 1.2, 0.8], np.float32)
            bump = 0.0006 * vein + 0.0005 * p.crinkle * fl
            g.paint(lsi, lsj, z.astype(np.float32), m, col.astype(np.float32), spec=0.35,
                    bump=bump.astype(np.float32), veg=1.0)
    if p.ball_radius <= 0:
        return
    # the ball: a dome with a non-circular outline and the edges of its cover leaves
    harm = np.zeros_like(th)
    for kk in (2, 3, 4, 5):
        harm += rng.uniform(0.0, 0.06 / kk ** 0.5) * np.cos(kk * th + rng.uniform(0, 6.3))
    rn = r / (rb * (1 + harm))
    dome_h = p.top - ground
    rb_m = p.ball_radius
    z0 = p.top - min(dome_h * 1.0, rb_m * rng.uniform(0.9, 1.3))
    prof = np.sqrt(np.clip(1 - rn ** 2, 0, 1)) ** rng.uniform(0.8, 1.0)
    z = z0 + (p.top - z0) * prof
    m = rn < 1.0
    bcol = np.broadcast_to(np.asarray(p.ball_rgb, np.float32), r.shape + (3,)).copy()
    # cover-leaf edges: overlapping arcs on the ball, each a slight step and tone change
    bump = np.zeros_like(r)
    for _ in range(int(rng.integers(3, 6))):
        oa = rng.uniform(0, 2 * math.pi)
        od = rng.uniform(0.35, 0.8)
        rad = rng.uniform(0.6, 1.0)
        dd = np.hypot(r / rb * np.cos(th) - od * math.cos(oa),
                      r / rb * np.sin(th) - od * math.sin(oa))
        inside = dd < rad
        bump += 0.0012 * inside
        edge = np.exp(-((dd - rad) / 0.03) ** 2)
        bcol *= (1 - 0.12 * edge + 0.05 * inside)[..., None]
        # veins of that cover leaf radiate from its base (the far side of its arc)
        va = np.arctan2(r / rb * np.sin(th) + od * math.sin(oa),
                        r / rb * np.cos(th) + od * math.cos(oa))
        vv = np.exp(-(np.sin(va * rng.uniform(10, 16)) / 0.12) ** 2) * inside
        bcol *= (1 + 0.12 * vv)[..., None]
        bump += 0.0003 * vv
    if p.pale > 0:
        w = (p.pale * np.clip(1.15 - rn, 0, 1) ** 0.7)[..., None]
        bcol = bcol * (1 - w) + np.array([0.55, 0.58, 0.40], np.float32) * w
    if p.variety == "romaine":  # leaf tips converging: midribs radiating from the centre
        ribs = np.exp(-(np.sin(th * int(rng.integers(3, 6)) + 0.3 * fn) / 0.08) ** 2)
        bcol *= (1 + 0.35 * ribs)[..., None]
        bump += 0.001 * ribs
    bcol *= (1 + 0.06 * fn)[..., None]
    z = z + 0.0004 * p.crinkle * fn
    g.paint(si, sj, z.astype(np.float32), m, bcol.astype(np.float32), spec=0.45,
            bump=(bump + 0.0003 * p.crinkle * fn).astype(np.float32), veg=0.6)


# ----------------------------------------------------------------------------- shading


def _shade(g: Grid, sc: Scene) -> np.ndarray:
    """Radiance per cell (linear RGB): sun (Lambert + Blinn specular, cast shadows), sky
    with ambient occlusion, leaf translucency."""
    cell = g.cell
    hb = g.h + g.bump
    gy, gx = np.gradient(cv2.GaussianBlur(hb, (0, 0), 0.7), cell)
    n = np.dstack((-gx, -gy, np.ones_like(gx)))
    n /= np.linalg.norm(n, axis=2, keepdims=True)
    el, az = math.radians(sc.sun_elev_deg), math.radians(sc.sun_az_deg)
    sun = np.array([math.cos(el) * math.sin(az), math.cos(el) * math.cos(az), math.sin(el)],
                   np.float32)
    ndl = np.clip(n @ sun, 0, None)
    # ambient occlusion: cells below their neighbourhood see less sky
    ao = np.ones_like(g.h)
    for sig_m, k in ((0.01, 18.0), (0.04, 6.0)):
        blur = cv2.GaussianBlur(g.h, (0, 0), sig_m / cell)
        ao *= np.clip(1 - k * np.clip(blur - g.h, 0, None), 0.25, 1)
    sky = (0.55 + 0.45 * n[..., 2]) * ao
    radiance_sky = g.alb * (sky[..., None] * np.asarray(sc.sky_rgb, np.float32))
    if sc.sun_power <= 0:
        return radiance_sky
    lit = _shadows(g, el, az)
    cam = sc.camera.position.astype(np.float32)
    xx = g.x0 + np.arange(g.nx, dtype=np.float32) * cell
    yy = g.y0 + np.arange(g.ny, dtype=np.float32) * cell
    vx = cam[0] - xx[None, :]
    vy = cam[1] - yy[:, None]
    vz = cam[2] - g.h
    vn = np.sqrt(vx * vx + vy * vy + vz * vz)
    hx, hy, hz = vx / vn + sun[0], vy / vn + sun[1], vz / vn + sun[2]
    hn = np.sqrt(hx * hx + hy * hy + hz * hz)
    ndh = np.clip((n[..., 0] * hx + n[..., 1] * hy + n[..., 2] * hz) / hn, 0, 1)
    spec = g.spec * 0.25 * ndh ** 40
    sun_rgb = np.asarray(sc.sun_rgb, np.float32) * sc.sun_power
    direct = (g.alb * ndl[..., None] + spec[..., None]) * lit[..., None]
    # translucent leaves glow a little when the sun is behind them or they are in shadow
    trans = (0.25 * g.veg * (1 - 0.6 * lit) * ao)[..., None] * g.alb * np.array(
        [0.6, 1.0, 0.4], np.float32)
    return radiance_sky + (direct + trans * math.sin(el)) * sun_rgb


def _shadows(g: Grid, el: float, az: float) -> np.ndarray:
    """Fraction of the sun each cell sees (0-1), marched through a half-resolution copy of
    the height field towards the sun; soft by ~2 mm of height."""
    f = 2
    h = cv2.resize(g.h, (g.nx // f, g.ny // f), interpolation=cv2.INTER_AREA)
    cell = g.cell * f
    ny, nx = h.shape
    hmax = float(h.max())
    tan_el = math.tan(el)
    dmax = min(1.0, (hmax - float(np.percentile(h, 2))) / max(tan_el, 1e-3))
    dxs, dys = math.sin(az), math.cos(az)
    horizon = np.full_like(h, -1.0)
    pad = int(dmax / cell) + 2
    hp = cv2.copyMakeBorder(h, pad, pad, pad, pad, cv2.BORDER_REPLICATE)
    d = cell
    while d <= dmax:
        oi = round(d * dys / cell)
        oj = round(d * dxs / cell)
        shifted = hp[pad + oi:pad + oi + ny, pad + oj:pad + oj + nx]
        np.maximum(horizon, shifted - d * tan_el, out=horizon)
        d += cell * (1.0 if d < 0.1 else 2.0)
    lit = np.clip((h + 0.002 - horizon) / 0.004, 0, 1)
    return cv2.resize(lit, (g.nx, g.ny), interpolation=cv2.INTER_LINEAR)


# ----------------------------------------------------------------------------- ray casting


def _raycast(g: Grid, camera: CameraModel, radiance: np.ndarray) -> np.ndarray:
    """Linear RGB image: each pixel's ray marched down through the height field (24 levels,
    then secant refinement) and the radiance sampled at its first hit."""
    k = camera.intrinsics
    uu, vv = np.meshgrid(np.arange(WIDTH, dtype=np.float32), np.arange(HEIGHT, dtype=np.float32))
    rot = rotation_vehicle_to_camera(camera.mounting).astype(np.float32)
    xn, yn = (uu - k.cx) / k.fx, (vv - k.cy) / k.fy
    rx = xn * rot[0, 0] + yn * rot[1, 0] + rot[2, 0]
    ry = xn * rot[0, 1] + yn * rot[1, 1] + rot[2, 1]
    rz = np.minimum(xn * rot[0, 2] + yn * rot[1, 2] + rot[2, 2], -1e-6)
    c = camera.position
    ztop = float(g.h.max()) + 0.002
    zbot = float(g.h.min()) - 0.002
    # a ray reaches height z at grid coordinates (ax + bx z, ay + by z)
    bx, by = rx / rz / g.cell, ry / rz / g.cell
    ax = (c[0] - g.x0) / g.cell - c[2] * bx
    ay = (c[1] - g.y0) / g.cell - c[2] * by

    def at(z: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """Grid coordinates (cells) where the rays reach height ``z`` (m)."""
        return (ax + bx * z).astype(np.float32), (ay + by * z).astype(np.float32)

    def height(mx: np.ndarray, my: np.ndarray) -> np.ndarray:
        """Height field (m) sampled at grid coordinates (cells)."""
        return cv2.remap(g.h, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)

    levels = np.linspace(ztop, zbot, 28)
    hit = np.full((HEIGHT, WIDTH), np.nan, np.float32)
    z_hi = np.full((HEIGHT, WIDTH), ztop, np.float32)
    f_hi = np.full((HEIGHT, WIDTH), ztop - float(g.h.max()), np.float32)
    z_lo = np.full((HEIGHT, WIDTH), zbot, np.float32)
    f_lo = np.full((HEIGHT, WIDTH), -1e-3, np.float32)
    for z in levels[1:]:
        mx, my = at(float(z))
        f = float(z) - height(mx, my)           # > 0: ray still above the surface
        new = np.isnan(hit) & (f <= 0)
        z_lo[new] = z
        f_lo[new] = f[new]
        hit[new] = 1.0
        above = np.isnan(hit)
        z_hi[above] = z
        f_hi[above] = f[above]
    # secant refinement between the last level above and the first below
    for _ in range(3):
        zm = z_hi - f_hi * (z_hi - z_lo) / np.where(f_hi - f_lo == 0, 1e-9, f_hi - f_lo)
        mx, my = at(zm)
        fm = zm - height(mx, my)
        up = fm > 0
        z_hi = np.where(up, zm, z_hi)
        f_hi = np.where(up, fm, f_hi)
        z_lo = np.where(up, z_lo, zm)
        f_lo = np.where(up, f_lo, fm)
    mx, my = at(zm)
    return cv2.remap(radiance, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


# ----------------------------------------------------------------------------- camera pipeline


def _camera_pipeline(lin: np.ndarray, sc: Scene, rng: np.random.Generator) -> np.ndarray:
    """Linear RGB radiance -> BGR uint8: auto exposure x factor, white balance, vignetting,
    Bayer mosaic with shot / read noise, demosaic, lens blur, sRGB gamma, JPEG."""
    lum = lin @ np.array([0.2126, 0.7152, 0.0722], np.float32)
    gain = 0.2 / max(float(np.percentile(lum, 60)), 1e-6) * sc.exposure
    img = lin * gain * np.asarray(sc.wb, np.float32)
    yy, xx = np.mgrid[0:HEIGHT, 0:WIDTH].astype(np.float32)
    rr = ((xx - WIDTH / 2) ** 2 + (yy - HEIGHT / 2) ** 2) / (WIDTH / 2) ** 2
    img *= (1 - sc.vignette * rr / 1.5625)[..., None]
    img = cv2.GaussianBlur(img, (0, 0), sc.blur_sigma_px)
    # RGGB Bayer mosaic, noise per photosite, then OpenCV demosaicing
    bay = np.empty((HEIGHT, WIDTH), np.float32)
    bay[0::2, 0::2] = img[0::2, 0::2, 0]
    bay[0::2, 1::2] = img[0::2, 1::2, 1]
    bay[1::2, 0::2] = img[1::2, 0::2, 1]
    bay[1::2, 1::2] = img[1::2, 1::2, 2]
    full_well = 3000.0 / sc.noise ** 2
    bay = np.clip(bay, 0, 1)
    bay = rng.poisson(bay * full_well) / full_well + rng.normal(0, 0.0025 * sc.noise, bay.shape)
    raw = (np.clip(bay, 0, 1) * 65535).astype(np.uint16)
    bgr16 = cv2.cvtColor(raw, cv2.COLOR_BayerBG2BGR)  # OpenCV names it from pixel (1, 1)
    x = bgr16.astype(np.float32) / 65535.0
    srgb = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(np.clip(x, 0, 1), 1 / 2.4)
                    - 0.055)
    out = np.clip(srgb * 255 + rng.uniform(-0.5, 0.5, srgb.shape), 0, 255).astype(np.uint8)
    ok, buf = cv2.imencode(".jpg", out, [cv2.IMWRITE_JPEG_QUALITY, int(sc.jpeg_quality)])
    return cv2.imdecode(buf, cv2.IMREAD_COLOR) if ok else out


# ----------------------------------------------------------------------------- scene sampling


def _sample_scene(condition: str, rng: np.random.Generator) -> tuple[Scene, list[float], float]:
    """Condition -> frame parameters, plant list, crop-line positions (m) and heading (rad)."""
    if condition not in CONDITIONS:
        raise ValueError(f"unknown condition {condition!r}; known: {', '.join(CONDITIONS)}")
    tilt = math.radians(rng.uniform(10, 25)) if condition == "oblique" else math.radians(
        abs(rng.normal(0, 1.0)))
    height = rng.uniform(0.92, 1.08) if condition != "oblique" else rng.uniform(0.85, 1.1)
    mount = CameraMounting(x_m=rng.normal(0, 0.01), y_m=1.14 - height * math.tan(tilt),
                           height_m=height, pitch_rad=math.pi / 2 - tilt,
                           yaw_rad=rng.normal(0, 0.01))
    cam = CameraModel(CameraIntrinsics(), mount)
    sc = Scene(camera=cam)
    sc.sun_elev_deg = rng.uniform(30, 70)
    sc.sun_az_deg = rng.uniform(0, 360)
    sc.sun_power = rng.uniform(2.5, 4.0) if rng.random() < 0.8 else rng.uniform(0.8, 1.6)
    sc.soil = str(rng.choice(list(_SOILS)))
    sc.weeds = int(rng.integers(0, 6))
    sc.stones = int(rng.integers(0, 25))
    sc.straw = int(rng.integers(0, 10)) if rng.random() < 0.3 else 0
    sc.drip_tape = rng.random() < 0.25
    sc.exposure = rng.uniform(0.85, 1.15)
    sc.wb = tuple(float(v) for v in rng.uniform(0.92, 1.08, 3))
    sc.vignette = rng.uniform(0.05, 0.3)
    sc.noise = rng.uniform(0.6, 1.4)
    sc.jpeg_quality = int(rng.integers(75, 96))
    sc.blur_sigma_px = rng.uniform(0.4, 0.9)
    if condition == "low_sun":
        sc.sun_elev_deg = rng.uniform(8, 20)
        sc.sun_power = rng.uniform(6.0, 10.0)
        sc.sun_rgb = (1.0, rng.uniform(0.75, 0.88), rng.uniform(0.5, 0.7))
    elif condition == "overcast":
        sc.sun_power = 0.0 if rng.random() < 0.6 else rng.uniform(0.1, 0.4)
        sc.sky_rgb = (0.8, 0.85, 0.9)
    elif condition == "exposure":
        sc.exposure = float(np.exp(rng.uniform(math.log(0.4), math.log(1.8))))
        sc.wb = (rng.uniform(0.75, 1.3), 1.0, rng.uniform(0.75, 1.3))
        sc.vignette = rng.uniform(0.2, 0.55)
    elif condition == "jpeg_noise":
        sc.noise = rng.uniform(2.5, 5.0)
        sc.jpeg_quality = int(rng.integers(12, 35))
        sc.blur_sigma_px = rng.uniform(0.5, 1.4)
    elif condition == "weeds":
        sc.weeds = int(rng.integers(20, 60))
        sc.stones = int(rng.integers(20, 60))
        sc.straw = int(rng.integers(15, 50))
    elif condition == "mulch":
        sc.mulch = str(rng.choice(["black", "white"]))
        sc.drip_tape = rng.random() < 0.5
        sc.weeds = int(rng.integers(0, 3))
        sc.stones = 0

    variety = {"butterhead": "butterhead", "romaine": "romaine", "young": "young",
               "red_leaf": "red_leaf"}.get(condition, "iceberg")
    # plant lines: single or double line per bed (double: 0.25-0.4 m apart)
    heading = math.radians(rng.normal(0, 2.5))
    x0 = rng.uniform(-0.08, 0.08)
    if condition == "closed_canopy":
        sep = rng.uniform(0.26, 0.32)
        rows = [x0 - sep, x0, x0 + sep] + ([x0 + 2 * sep] if rng.random() < 0.5 else [])
    elif condition == "border":
        sep = rng.uniform(0.7, 0.95)
        rows = [x0 - sep / 2, x0 + sep / 2]
    elif rng.random() < 0.4:
        sep = rng.uniform(0.25, 0.4)
        rows = [x0 - sep / 2, x0 + sep / 2]
    else:
        rows = [x0]
    # neighbouring beds, at the frame's sides
    pitch = rng.uniform(0.85, 1.1)
    extra = [rows[0] - pitch, rows[-1] + pitch] if condition != "closed_canopy" else []

    # sizes: one planting, similar heads (CV ~15 %)
    if variety == "young":
        d_mean = rng.uniform(0.10, 0.17)
    elif condition == "closed_canopy":
        d_mean = rng.uniform(0.30, 0.36)
    elif variety == "romaine":
        d_mean = rng.uniform(0.22, 0.30)
    else:
        d_mean = rng.uniform(0.20, 0.30)
    frac_mean = rng.uniform(0.4, 0.7)
    if condition == "closed_canopy":
        spacing = rng.uniform(0.22, 0.28)
    else:
        spacing = rng.uniform(0.2, 0.35) if variety != "young" else rng.uniform(0.18, 0.3)
        spacing = max(spacing, 0.8 * d_mean)
    g_ext = cam.footprint(0.0)
    y_lo = float(np.nanmin(g_ext[:, 1])) - 0.3
    y_hi = float(np.nanmax(g_ext[:, 1])) + 0.3
    plants: list[Plant] = []
    base_leaf = {"iceberg": (0.055, 0.13, 0.035), "butterhead": (0.07, 0.16, 0.04),
                 "romaine": (0.035, 0.10, 0.022), "young": (0.06, 0.16, 0.03),
                 "red_leaf": (0.09, 0.028, 0.024)}[variety]
    for li, lx in enumerate(rows + extra):
        phase = rng.uniform(0, spacing) + (0.5 * spacing if li % 2 else 0.0)
        y = y_lo + phase
        while y < y_hi:
            if rng.random() > 0.05:  # a missing plant now and then
                xx = lx + (y - 1.14) * math.tan(heading) + rng.normal(0, 0.012)
                yy = y + rng.normal(0, 0.015)
                plants.append(_make_plant(variety, condition, xx, yy, d_mean, frac_mean,
                                          base_leaf, rng))
            y += spacing * rng.uniform(0.9, 1.1)
    sc.plants = plants
    return sc, rows, heading


def _make_plant(variety: str, condition: str, x: float, y: float, d_mean: float,
                frac_mean: float, base_leaf: tuple[float, float, float],
                rng: np.random.Generator) -> Plant:
    """One plant of the frame's planting: size with CV ~15 %, variety-specific shape."""
    diam = d_mean * float(np.clip(rng.normal(1, 0.15), 0.65, 1.35))
    radius = diam / 2
    tone = rng.uniform(0.85, 1.15)
    leaf = tuple(float(v) * tone for v in base_leaf)
    p = Plant(x=x, y=y, radius=radius, ball_radius=0.0, top=0.05, variety=variety,
              phi=rng.uniform(0, math.pi), elong=rng.uniform(1.0, 1.12),
              leaf_rgb=leaf, seed=int(rng.integers(1 << 31)))   # type: ignore[arg-type]
    frac = float(np.clip(frac_mean + rng.normal(0, 0.05), 0.38, 0.72))
    if variety == "iceberg":
        p.ball_radius = radius * frac
        p.top = float(np.clip(0.08 + 0.45 * (p.ball_radius - 0.04), 0.08, 0.15)
                      * rng.uniform(0.92, 1.08))
        p.ball_rgb = tuple(float(v) * rng.uniform(0.9, 1.1)   # type: ignore[assignment]
                           for v in (0.13, 0.26, 0.07))
        p.crinkle = rng.uniform(0.6, 1.2)
        if condition == "pale_centre":
            p.pale = rng.uniform(0.5, 1.0)
        elif rng.random() < 0.1:
            p.pale = rng.uniform(0.1, 0.4)
    elif variety == "butterhead":
        # a loose heart of soft leaves barely above the wrappers, nearly their colour
        p.ball_radius = radius * rng.uniform(0.35, 0.5)
        p.top = rng.uniform(0.06, 0.085)
        p.ball_rgb = tuple(float(v) * rng.uniform(1.0, 1.2) for v in leaf)  # type: ignore
        p.crinkle = rng.uniform(0.2, 0.5)
        p.loose = True
    elif variety == "romaine":
        p.elong = rng.uniform(1.25, 1.6)
        p.phi = math.pi / 2 + rng.normal(0, 0.5)
        p.ball_radius = radius * frac * rng.uniform(0.8, 1.0)
        p.top = rng.uniform(0.12, 0.18)
        p.ball_rgb = tuple(float(v) * tone for v in (0.07, 0.17, 0.04))  # type: ignore
        p.crinkle = rng.uniform(0.8, 1.5)
    elif variety == "young":
        p.top = rng.uniform(0.035, 0.07)
        p.loose = True
        p.crinkle = 0.6
    elif variety == "red_leaf":
        p.top = rng.uniform(0.08, 0.13)
        p.loose = True
        p.frill = rng.uniform(0.5, 1.0)
        p.crinkle = 1.5
        red = rng.uniform(0.8, 1.2)
        p.leaf_rgb = (0.09 * red, 0.028 * tone, 0.024 * rng.uniform(0.8, 1.4))
    return p


# ----------------------------------------------------------------------------- truth and render


def _truth(p: Plant, cam: CameraModel) -> TruthHead:
    """Truth of one plant for this camera (see TruthHead)."""
    u, v = cam.ground_to_pixel(np.array([[p.x, p.y]]), p.top)[0]
    if p.ball_radius > 0 and not p.loose:
        r_m = p.ball_radius
    else:
        r_m = 0.3 * p.radius
    mpp = float(cam.metres_per_pixel(np.array([[u, v]]), p.top)[0]) if np.isfinite(u) else 1.0
    # fraction of the plant disc (elongated) inside the frame, sampled at leaf height
    rr = np.sqrt((np.arange(64) + 0.5) / 64)
    aa = np.arange(48) * (2 * math.pi / 48)
    r2, a2 = np.meshgrid(rr, aa)
    ex = r2 * np.cos(a2) * p.radius * p.elong ** 0.5
    ey = r2 * np.sin(a2) * p.radius / p.elong ** 0.5
    c, s = math.cos(p.phi), math.sin(p.phi)
    pts = np.column_stack(((p.x + ex * c - ey * s).ravel(), (p.y + ex * s + ey * c).ravel()))
    uv = cam.ground_to_pixel(pts, 0.4 * p.top)
    inside = ((uv[:, 0] >= -0.5) & (uv[:, 0] <= WIDTH - 0.5)
              & (uv[:, 1] >= -0.5) & (uv[:, 1] <= HEIGHT - 0.5))
    return TruthHead(u=float(u), v=float(v), ball_radius_px=r_m / mpp,
                     visible_fraction=float(inside.mean()), x_m=p.x, y_m=p.y,
                     plant_radius_m=p.radius, top_height_m=p.top, variety=p.variety)


def render(condition: str, seed: int) -> tuple[np.ndarray, list[TruthHead], CameraModel]:
    """Render one frame of ``condition`` (see CONDITIONS) from ``seed``: a BGR uint8
    480x640 image, the truth of every plant that touches the frame (visible_fraction > 0)
    and the camera used. Deterministic."""
    index = CONDITIONS.index(condition) if condition in CONDITIONS else -1
    rng = np.random.default_rng([20240611, index, int(seed)])
    sc, rows, heading = _sample_scene(condition, rng)
    g = _grid_for(sc.camera)
    _soil(g, sc, rng, rows, heading)
    _stones(g, sc.stones, rng)
    _straw(g, sc.straw, rng)
    _weeds(g, sc.weeds, rng, sc.plants)
    g.ground = g.h.copy()
    fine = _fbm(rng, (g.ny, g.nx), 1.6, 2)
    for p in sorted(sc.plants, key=lambda q: q.top):
        _plant(g, p, fine)
    radiance = _shade(g, sc)
    lin = _raycast(g, sc.camera, radiance)
    img = _camera_pipeline(lin, sc, rng)
    truth = [t for t in (_truth(p, sc.camera) for p in sc.plants) if t.visible_fraction > 0]
    return img, truth, sc.camera


def draw_truth(img: np.ndarray, heads: list[TruthHead]) -> np.ndarray:
    """A copy of ``img`` with the truth drawn: required heads (>= 0.5 visible) yellow, others
    grey; circle = ball radius, cross = head centre."""
    out = img.copy()
    for h in heads:
        col = (0, 255, 255) if h.visible_fraction >= 0.5 else (160, 160, 160)
        c = (round(h.u), round(h.v))
        cv2.circle(out, c, max(2, round(h.ball_radius_px)), col, 1, cv2.LINE_AA)
        cv2.drawMarker(out, c, col, cv2.MARKER_CROSS, 10, 1)
    return out


__all__ = ["CONDITIONS", "TruthHead", "draw_truth", "render"]
