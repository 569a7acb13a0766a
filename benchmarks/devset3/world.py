"""devset3: a lettuce bed built from 3-D leaf meshes, rasterized and shaded, then developed
by a simulated camera. Written from the task description alone (see README.md).

``render(condition, seed) -> (bgr uint8 480x640, truth heads, CameraModel)`` builds a bed
(one to three lines of plants, jittered, some missing, weeds), makes every plant a mesh of
leaf surfaces (``plants.py``), projects the vertices with the frame's ``CameraModel``,
z-buffers the triangles (``raster.py``) at the output resolution and shades each pixel:
sun (direct, with a shadow map of all plants and analytic soft shadows of the machine),
sky ambient with an occlusion estimate from an overhead height map, translucency of
back-lit leaves, Blinn-Phong gloss, procedural veins / crinkle / mottling, a procedural
soil (``soil.py``). ``optics.py`` turns radiance into a JPEG frame.

Frames: vehicle frame x right, y forward, z up, metres (``camera_model``'s). Truth per
plant: ``u``, ``v`` = the projection of the top of the compact head (the heart of a young
rosette) at its height; ``ball_radius_px`` = the projected horizontal radius of the head
(0.3 x the plant radius for ball-less rosettes); ``visible_fraction`` = share of the plant
disc (``plant_radius_m`` around the stem, at 0.4 x the top height) inside the image.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field

import cv2
import numpy as np

from lettuce_harvester.perception.camera_model import (
    CameraIntrinsics,
    CameraModel,
    CameraMounting,
    rotation_vehicle_to_camera,
)

from . import plants as pl
from .noise import lookup, sample
from .optics import Pipeline, develop
from .raster import Mesh, Raster, interpolate, rasterize
from .soil import SOILS, make_soil, shade_inputs

CONDITIONS: tuple[str, ...] = (
    "nominal", "machine_shadow", "dappled_shadow", "low_sun", "overcast", "exposure",
    "border", "oblique", "closed_canopy", "pale_centre", "young", "young_shadow",
    "motion_blur", "jpeg_noise")

SUPERSAMPLE = 1.0
"""Render scale before the area downsampling to the output size."""

SHADOW_TEXEL = 0.0028
"""Texel of the sun's shadow map, m."""

SUN_HALF_ANGLE = math.radians(0.27)
"""Angular radius of the sun (sets the penumbra of the machine's shadow)."""


@dataclass
class TruthHead:
    """One lettuce plant in or near the frame. Pixels (u right, v down) and metres."""

    u: float  # px, image of the top of the head (heart of a young rosette)
    v: float  # px
    ball_radius_px: float  # visible radius of the compact head (0.3 x plant radius if none)
    visible_fraction: float  # share of the plant disc inside the image, 0-1
    x_m: float  # head centre, vehicle frame (right), m
    y_m: float  # head centre, vehicle frame (forward), m
    plant_radius_m: float  # radius the outer leaves reach, m
    top_height_m: float  # height of the head top above the ground, m
    variety: str
    ball_radius_m: float = 0.0  # horizontal radius of the head, m (0 for young rosettes)
    young: bool = False  # a rosette without a head


@dataclass
class Occluder:
    """A planar convex polygon of the machine (vertices (k, 3), m, in order) that casts a
    shadow; ``lattice`` = (pitch_u, bar_u, pitch_v, bar_v, angle_rad, phase_u, phase_v) makes
    it a grid of bars (m) instead of a solid plate."""

    verts: np.ndarray
    lattice: tuple[float, ...] | None = None


@dataclass
class Setup:
    """Everything drawn at random for one frame before geometry is built."""

    condition: str
    tilt_deg: float = 0.0
    sun_el: float = 45.0  # deg
    sun_az: float = 0.0  # deg, from +x counter-clockwise (direction towards the sun)
    shadow_ratio: float = 5.0  # lit / shadowed irradiance of level ground
    overcast: bool = False
    machine: bool = False
    lattice: bool = False
    young: bool = False
    closed: bool = False
    border: bool = False
    n_lines: int = 2
    line_gap: float = 0.32
    spacing: float = 0.32
    varieties: tuple[str, ...] = ("iceberg",)
    pale: tuple[float, float] = (0.0, 0.3)
    size_scale: tuple[float, float] = (0.0, 1.0)  # fraction of the variety's diameter range
    n_weeds: int = 3
    soil: str = "loam"
    pipeline: Pipeline = field(default_factory=Pipeline)


# ------------------------------------------------------------------------------ the frame set


def _setup(condition: str, rng: np.random.Generator) -> Setup:
    """Random choices of one frame for ``condition``."""
    s = Setup(condition)
    s.sun_el = rng.uniform(30, 70)
    s.sun_az = rng.uniform(0, 360)
    s.shadow_ratio = rng.uniform(3, 8)
    s.n_lines = int(rng.choice([1, 2, 3], p=[0.25, 0.4, 0.35]))
    s.line_gap = rng.uniform(0.25, 0.40) if s.n_lines < 3 else rng.uniform(0.25, 0.34)
    s.spacing = rng.uniform(0.25, 0.40)
    names = list(pl.VARIETIES)
    v1 = str(rng.choice(names))
    s.varieties = (v1,) if rng.random() > 0.15 else (v1, str(rng.choice(names)))
    s.n_weeds = int(rng.integers(0, 9))
    s.soil = str(rng.choice(SOILS))
    p = s.pipeline
    p.exposure = float(np.exp(rng.normal(0, 0.12)))
    p.ae_target = rng.uniform(0.14, 0.21)
    p.motion_px = rng.uniform(0, 2.5)
    p.motion_lateral_px = rng.normal(0, 0.5)
    p.psf_sigma = rng.uniform(0.45, 0.8)
    p.ca = rng.uniform(0.0003, 0.0015) * rng.choice([-1, 1])
    p.vignette = rng.uniform(0.1, 0.32)
    p.full_well = rng.uniform(6000, 16000)
    p.read_noise = rng.uniform(2, 6)
    p.wb_error = (float(np.exp(rng.normal(0, 0.05))), float(np.exp(rng.normal(0, 0.05))))
    p.wb_drift = rng.normal(0, 0.04)
    p.wb_strength = rng.uniform(0.6, 0.95)
    p.saturation = rng.uniform(0.95, 1.2)
    p.sharpen = rng.uniform(0.2, 0.8)
    p.jpeg_quality = int(rng.integers(70, 96))
    c = condition
    if c in ("machine_shadow", "young_shadow"):
        s.machine = True
        s.sun_el = rng.uniform(20, 60)
    elif c == "dappled_shadow":
        s.lattice = True
        s.sun_el = rng.uniform(10, 25)
    elif c == "low_sun":
        s.sun_el = rng.uniform(8, 20)
    elif c == "overcast":
        s.overcast = True
        if rng.random() < 0.4:
            s.soil = "wet_clay"
    elif c == "exposure":
        under = rng.random() < 0.5
        p.exposure = rng.uniform(0.5, 0.75) if under else rng.uniform(1.4, 2.0)
        p.flicker = rng.uniform(0.0, 0.12) if rng.random() < 0.4 else 0.0
    elif c == "border":
        s.border = True
        s.n_lines = int(rng.choice([2, 3], p=[0.4, 0.6]))
    elif c == "oblique":
        s.tilt_deg = rng.uniform(10, 25)
    elif c == "closed_canopy":
        s.closed = True
        s.n_lines = 3
        s.spacing = rng.uniform(0.25, 0.28)
        s.line_gap = rng.uniform(0.25, 0.28)
        s.varieties = (str(rng.choice(["iceberg", "iceberg", "batavia", "butterhead"])),)
        s.size_scale = (0.75, 1.0)
        s.n_weeds = int(rng.integers(0, 3))
    elif c == "pale_centre":
        s.varieties = (str(rng.choice(["iceberg", "iceberg", "butterhead", "batavia",
                                        "little_gem"])),)
        s.pale = (0.6, 1.0)
    elif c == "motion_blur":
        p.motion_px = rng.uniform(8, 30)
        p.motion_lateral_px = rng.normal(0, 2.0)
    elif c == "jpeg_noise":
        p.full_well = rng.uniform(500, 1800)
        p.read_noise = rng.uniform(6, 16)
        p.jpeg_quality = int(rng.integers(12, 45))
        p.exposure *= rng.uniform(0.75, 1.0)
    if c in ("young", "young_shadow"):
        s.young = True
        s.n_weeds = int(rng.integers(4, 15))
        s.n_lines = int(rng.choice([1, 2, 3], p=[0.15, 0.45, 0.4]))
        s.line_gap = rng.uniform(0.25, 0.40) if s.n_lines < 3 else rng.uniform(0.25, 0.34)
    return s


def _camera(rng: np.random.Generator, tilt_deg: float) -> CameraModel:
    """Default intrinsics; the nominal mounting with a small jitter, tilted forward by
    ``tilt_deg`` (oblique views)."""
    jitter = abs(rng.normal(0, 0.6))
    m = CameraMounting(x_m=float(rng.normal(0, 0.006)), y_m=float(1.14 + rng.normal(0, 0.01)),
                       height_m=float(1.0 + rng.normal(0, 0.012)),
                       pitch_rad=float(math.pi / 2 - math.radians(tilt_deg + jitter)),
                       yaw_rad=float(math.radians(rng.normal(0, 1.0))))
    return CameraModel(CameraIntrinsics(), m)


# ------------------------------------------------------------------------------- geometry


def _sun(s: Setup) -> np.ndarray:
    """Unit vector towards the sun (vehicle frame)."""
    el, az = math.radians(s.sun_el), math.radians(s.sun_az)
    return np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])


def _grid_ground(cam: CameraModel, step: int = 16, z: float = 0.0) -> np.ndarray:
    """Ground points (n, 2) seen by a coarse pixel grid at height ``z``."""
    w, h = cam.size
    uu, vv = np.meshgrid(np.arange(0, w, step) + step / 2, np.arange(0, h, step) + step / 2)
    return cam.pixel_to_ground(np.column_stack((uu.ravel(), vv.ravel())), z)


def _in_image(cam: CameraModel, pts: np.ndarray, z: np.ndarray | float, margin: float = 0.0
              ) -> np.ndarray:
    """Which points (n, 2) at heights ``z`` project inside the image (+ ``margin`` px)."""
    uv = cam.ground_to_pixel(pts, z)
    w, h = cam.size
    return ((uv[:, 0] >= -0.5 - margin) & (uv[:, 0] <= w - 0.5 + margin)
            & (uv[:, 1] >= -0.5 - margin) & (uv[:, 1] <= h - 0.5 + margin))


def _layout(rng: np.random.Generator, s: Setup, cam: CameraModel, sun: np.ndarray
            ) -> list[tuple[float, float, int]]:
    """Plant positions (x, y, line index) over the area that can appear in the frame or cast
    a shadow into it."""
    fp = np.vstack((cam.footprint(0.0), cam.footprint(0.3)))
    x0, y0 = np.nanmin(fp, 0) - 0.35
    x1, y1 = np.nanmax(fp, 0) + 0.35
    if not s.overcast and sun[2] < 0.97:
        ext = 0.3 * sun[:2] / max(sun[2], 0.1)
        ext *= min(1.0, 2.0 / max(1e-6, float(np.hypot(*ext))))
        x0, x1 = min(x0, x0 + ext[0]), max(x1, x1 + ext[0])
        y0, y1 = min(y0, y0 + ext[1]), max(y1, y1 + ext[1])
    angle = math.radians(rng.normal(0, 1.2))
    centre = rng.normal(0, 0.035)
    offs = (np.arange(s.n_lines) - (s.n_lines - 1) / 2) * s.line_gap
    if s.border:
        # put the outer lines on the image's side edges (at head height)
        edge = float(np.nanmax(np.abs(cam.footprint(0.1)[:, 0])))
        r_typ = 0.12
        target = edge - rng.uniform(-0.05, 0.4) * r_typ
        if s.n_lines == 2:
            offs = np.array([-1.0, 1.0]) * target
            s.line_gap = 2 * target
        else:
            offs = np.array([-1.0, 0.0, 1.0]) * target
        centre = rng.normal(0, 0.02)
    pitch = rng.uniform(1.5, 1.8)  # bed centre to bed centre
    if s.closed:  # beds abut: the canopy continues past the frame's sides
        pitch = s.n_lines * s.line_gap + rng.uniform(0.0, 0.05)
    out = []
    phase0 = rng.uniform(0, s.spacing)
    if s.border:
        ytop = float(np.nanmax(cam.footprint(0.1)[:, 1]))
        phase0 = ytop - rng.uniform(-0.03, 0.05)
    for bed in (-1, 0, 1):
        for i, o in enumerate(offs):
            xl = centre + bed * pitch + o
            if xl < x0 - 0.2 or xl > x1 + 0.2:
                continue
            ph = phase0 + (0.5 * s.spacing * (i % 2) if rng.random() < 0.5 or s.closed else
                           rng.uniform(0, s.spacing))
            if s.border and bed == 0:
                ph = phase0 + rng.uniform(-0.04, 0.04)
            k0 = math.floor((y0 - ph) / s.spacing) - 1
            k1 = math.ceil((y1 - ph) / s.spacing) + 1
            gap = False
            for k in range(k0, k1 + 1):
                y = ph + k * s.spacing + rng.normal(0, 0.013)
                x = xl + y * math.tan(angle) + rng.normal(0, 0.011)
                missing = rng.random() < 0.07 and not gap  # never two gaps in a row
                gap = missing
                if missing or not (x0 - 0.2 < x < x1 + 0.2 and y0 < y < y1):
                    continue
                out.append((x, y, i + 10 * (bed + 1)))
    return out


def _machine(rng: np.random.Generator, s: Setup, cam: CameraModel, sun: np.ndarray
             ) -> list[Occluder]:
    """The harvester's hood (and sometimes a notch and a cross beam) placed so that its hard
    shadow covers 20-70 % of the frame."""
    g = _grid_ground(cam, 12)
    g = g[np.all(np.isfinite(g), 1)]
    beta = (rng.integers(0, 4) * 90 + rng.normal(0, 8)) if rng.random() < 0.7 else \
        rng.uniform(0, 360)
    ne = np.array([math.cos(math.radians(beta)), math.sin(math.radians(beta))])
    me = np.array([-ne[1], ne[0]])
    h = rng.uniform(1.15, 1.6)
    shift = h * sun[:2] / sun[2]
    target = rng.uniform(0.2, 0.7)
    notch = rng.random() < 0.4
    beam = rng.random() < 0.5
    centre_g = g.mean(0)
    m_cut = float(me @ centre_g) + rng.uniform(-0.25, 0.25)
    notch_sign = rng.choice([-1.0, 1.0])
    bw = rng.uniform(0.04, 0.12)
    bdir = ne if rng.random() < 0.5 else me
    bpt = g[int(rng.integers(0, len(g)))]
    bh = rng.uniform(1.05, 1.5)

    def build(c: float) -> list[Occluder]:
        # hood: {q : ne.q >= c} (at height h), bounded; its shadow is shifted by -shift
        lo_m, hi_m = -4.0, 4.0
        if notch:
            if notch_sign > 0:
                lo_m = m_cut + float(me @ shift)
            else:
                hi_m = m_cut + float(me @ shift)
        cc = c + float(ne @ shift)
        corners = [cc * ne + lo_m * me, (cc + 5) * ne + lo_m * me, (cc + 5) * ne + hi_m * me,
                   cc * ne + hi_m * me]
        occ = [Occluder(np.array([[p[0], p[1], h] for p in corners]))]
        if beam:
            bdir2 = np.array([-bdir[1], bdir[0]])
            c0 = bpt + bh * sun[:2] / sun[2]
            pts = [c0 - 4 * bdir - bw / 2 * bdir2, c0 + 4 * bdir - bw / 2 * bdir2,
                   c0 + 4 * bdir + bw / 2 * bdir2, c0 - 4 * bdir + bw / 2 * bdir2]
            occ.append(Occluder(np.array([[p[0], p[1], bh] for p in pts])))
        return occ

    gp = np.column_stack((g, np.zeros(len(g))))
    d = g @ ne
    lo, hi = float(d.min()) - 0.5, float(d.max()) + 0.5
    for _ in range(22):  # bisection on the hood edge for the covered fraction
        c = 0.5 * (lo + hi)
        cover = 1.0 - float(np.mean(occluder_visibility(gp, sun, build(c))))
        if cover > target:
            lo = c
        else:
            hi = c
    return build(0.5 * (lo + hi))


def _lattice(rng: np.random.Generator, s: Setup, cam: CameraModel, sun: np.ndarray
             ) -> list[Occluder]:
    """A vertical lattice side panel of the machine on the sun's side, low sun through it."""
    g = _grid_ground(cam, 16)
    g = g[np.all(np.isfinite(g), 1)]
    centre = g.mean(0)
    sd = sun[:2] / np.linalg.norm(sun[:2])
    # panel normal: the vehicle axis closest to the sun's horizontal direction
    ax = np.array([1.0, 0.0]) if abs(sd[0]) > abs(sd[1]) else np.array([0.0, 1.0])
    ax = ax * np.sign(ax @ sd)
    along = np.array([-ax[1], ax[0]])
    dist = rng.uniform(0.55, 0.9)
    base = centre + dist * ax
    # the panel's top edge shadow lands beyond part of the frame (sun lit beyond it)
    horiz = float(np.hypot(*sun[:2]))
    reach = rng.uniform(dist + 0.1, dist + 1.1)
    top = reach * (ax @ sd) * sun[2] / horiz
    top = float(np.clip(top, 0.12, 1.8))
    lat = (rng.uniform(0.06, 0.22), rng.uniform(0.012, 0.05), rng.uniform(0.06, 0.25),
           rng.uniform(0.012, 0.05), math.radians(float(rng.choice([0.0, 45.0,
                                                                   rng.uniform(0, 90)]))),
           rng.uniform(0, 1), rng.uniform(0, 1))
    p0, p1 = base - 3 * along, base + 3 * along
    verts = np.array([[p0[0], p0[1], 0.03], [p1[0], p1[1], 0.03], [p1[0], p1[1], top],
                      [p0[0], p0[1], top]])
    occ = [Occluder(verts, lat)]
    if rng.random() < 0.5:  # a solid rail along the panel top
        rail = rng.uniform(0.03, 0.08)
        occ.append(Occluder(np.array([[p0[0], p0[1], top], [p1[0], p1[1], top],
                                      [p1[0], p1[1], top + rail],
                                      [p0[0], p0[1], top + rail]])))
    return occ


def occluder_visibility(pts: np.ndarray, sun: np.ndarray, occluders: list[Occluder]
                        ) -> np.ndarray:
    """Sun visibility (n,) in [0, 1] of points ``pts`` (n, 3) past the machine's parts:
    the ray to the sun is intersected with each plate; the soft edge is the sun disc's
    penumbra at that distance."""
    vis = np.ones(len(pts))
    for occ in occluders:
        v = occ.verts
        e1 = v[1] - v[0]
        e2 = v[-1] - v[0]
        nrm = np.cross(e1, e2)
        nrm /= np.linalg.norm(nrm)
        den = float(nrm @ sun)
        if abs(den) < 1e-6:
            continue
        t = ((v[0] - pts) @ nrm) / den
        ok = t > 0
        if not np.any(ok):
            continue
        q = pts[ok] + t[ok, None] * sun
        pen = np.maximum(t[ok] * SUN_HALF_ANGLE / abs(den), 0.0015)
        dist = np.full(len(q), -np.inf)
        k = len(v)
        for i in range(k):
            a, b = v[i], v[(i + 1) % k]
            out = np.cross(b - a, nrm)
            out /= np.linalg.norm(out)
            if (v[(i + 2) % k] - a) @ out > 0:
                out = -out
            dist = np.maximum(dist, (q - a) @ out)
        cover = np.clip(0.5 - dist / (2 * pen), 0, 1)
        if occ.lattice is not None:
            pu, wu, pv, wv, ang, phu, phv = occ.lattice
            ex = e1 / np.linalg.norm(e1)
            ey = np.cross(nrm, ex)
            lx, ly = (q - v[0]) @ ex, (q - v[0]) @ ey
            ca, sa = math.cos(ang), math.sin(ang)
            a1 = ca * lx + sa * ly
            a2 = -sa * lx + ca * ly
            du = np.abs(np.mod(a1 / pu + phu, 1.0) - 0.5) * pu  # distance to a bar's centre
            dv = np.abs(np.mod(a2 / pv + phv, 1.0) - 0.5) * pv
            bar_u = np.clip(0.5 + (wu / 2 - du) / (2 * pen), 0, 1)
            bar_v = np.clip(0.5 + (wv / 2 - dv) / (2 * pen), 0, 1)
            cover = cover * (1 - (1 - bar_u) * (1 - bar_v))
        sub = vis[ok]
        vis[ok] = sub * (1 - cover)
    return vis


def _tint(rng: np.random.Generator) -> np.ndarray:
    """The field's colour: nitrogen, light and variety seed lot, sometimes yellowish."""
    t = np.exp(rng.normal(0, 0.06, 3)) * np.exp(rng.normal(0, 0.08))
    if rng.random() < 0.2:
        t *= np.array([1.3, 1.05, 0.75])
    return t


def _build(rng: np.random.Generator, s: Setup, cam: CameraModel, sun: np.ndarray
           ) -> tuple[Mesh, pl.Leaves, list[pl.PlantInfo]]:
    """Plants and weeds: meshes, leaf table and the plants seen by the camera."""
    spots = _layout(rng, s, cam, sun)
    tint = _tint(rng)
    meshes: list[Mesh] = []
    tables: list[pl.Leaves] = []
    seen: list[pl.PlantInfo] = []
    stage_mean = rng.uniform(0.07, 0.13)
    want_shadow = not s.overcast and s.sun_el < 75
    for x, y, line in spots:
        var = pl.VARIETIES[s.varieties[line % len(s.varieties)]]
        if s.young:
            diam = float(np.clip(stage_mean * math.exp(rng.normal(0, 0.3)), 0.06, 0.15))
        elif s.closed:  # the canopy closes: plants as wide as the spacing or wider
            diam = float(np.clip(s.spacing * rng.uniform(1.02, 1.18), 0.12, 0.30))
        else:
            lo = var.diam[0] + s.size_scale[0] * (var.diam[1] - var.diam[0])
            hi = var.diam[0] + s.size_scale[1] * (var.diam[1] - var.diam[0])
            diam = float(np.clip(rng.uniform(lo, hi) * math.exp(rng.normal(0, 0.06)),
                                 0.12, 0.30))
        r = diam / 2
        ring = np.column_stack((x + 1.3 * r * np.cos(np.arange(8) * np.pi / 4),
                                y + 1.3 * r * np.sin(np.arange(8) * np.pi / 4)))
        ring = np.vstack((ring, [[x, y]]))
        visible = bool(np.any(_in_image(cam, ring, 0.0, 6)) or np.any(
            _in_image(cam, ring, 0.25, 6)))
        if not visible and not want_shadow:
            continue
        prng = np.random.default_rng(rng.integers(0, 2 ** 63))
        if s.young:
            mesh, tab, info = pl.young_plant(prng, var, x, y, r, tint)
        else:
            pale = prng.uniform(*s.pale)
            mesh, tab, info = pl.mature_plant(prng, var, x, y, r, tint, pale,
                                              1.0 if visible else 0.5, s.closed)
        meshes.append(mesh)
        tables.append(tab)
        if visible:
            seen.append(info)
    fp = cam.footprint(0.0)
    fx0, fy0 = np.nanmin(fp, 0)
    fx1, fy1 = np.nanmax(fp, 0)
    for _ in range(s.n_weeds):
        kind = str(rng.choice(["grass", "broadleaf", "seedling"], p=[0.35, 0.45, 0.2]))
        wx, wy = rng.uniform(fx0, fx1), rng.uniform(fy0, fy1)
        wrng = np.random.default_rng(rng.integers(0, 2 ** 63))
        m, t = pl.weed(wrng, wx, wy, kind)
        meshes.append(m)
        tables.append(t)
        if kind != "grass" and rng.random() < 0.35:  # weeds come in patches
            for _k in range(int(rng.integers(1, 4))):
                m, t = pl.weed(wrng, wx + rng.normal(0, 0.03), wy + rng.normal(0, 0.03), kind)
                meshes.append(m)
                tables.append(t)
    offs = list(np.cumsum([0] + [len(t) for t in tables[:-1]]))
    mesh = Mesh.concat(meshes, offs)
    mesh.p[:, 2] = np.maximum(mesh.p[:, 2], 0.0015)  # leaves lie on the soil, not in it
    return mesh, pl.Leaves.concat(tables), seen


# ------------------------------------------------------------------------------- rendering


def _ortho_basis(w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors spanning the plane perpendicular to unit ``w``."""
    a = np.cross(w, [0.0, 0.0, 1.0]) if abs(w[2]) < 0.99 else np.array([1.0, 0.0, 0.0])
    e1 = a / np.linalg.norm(a)
    return e1, np.cross(w, e1)


@dataclass
class DepthMap:
    """An orthographic depth map along ``axis`` (nearest surface towards the light)."""

    axis: np.ndarray
    e1: np.ndarray
    e2: np.ndarray
    o1: float
    o2: float
    texel: float
    ref: float
    depth: np.ndarray  # (h, w), m, inf where empty

    def coords(self, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Map column, row (float) and depth of points (n, 3)."""
        return ((pts @ self.e1 - self.o1) / self.texel, (pts @ self.e2 - self.o2) / self.texel,
                self.ref - pts @ self.axis)


def _depth_map(mesh: Mesh, keep: Callable[[np.ndarray, np.ndarray], np.ndarray] | None,
               safe: np.ndarray | None, axis: np.ndarray, receivers: np.ndarray,
               texel: float, margin: float) -> DepthMap:
    """Rasterize ``mesh`` orthographically along ``axis`` over the receivers' extent."""
    e1, e2 = _ortho_basis(axis)
    a, b = receivers @ e1, receivers @ e2
    o1, o2 = float(a.min()) - margin, float(b.min()) - margin
    w = math.ceil((float(a.max()) + margin - o1) / texel) + 1
    h = math.ceil((float(b.max()) + margin - o2) / texel) + 1
    ref = float((mesh.p @ axis).max()) + 0.01 if len(mesh.p) else 1.0
    uv = np.column_stack(((mesh.p @ e1 - o1) / texel, (mesh.p @ e2 - o2) / texel))
    r = rasterize(uv, ref - mesh.p @ axis, mesh.tri, w, h, False, keep, mesh.st, safe)
    return DepthMap(axis, e1, e2, o1, o2, texel, ref, r.image(r.depth, np.inf))


def _shadow_test(dm: DepthMap, pts: np.ndarray, bias: np.ndarray) -> np.ndarray:
    """Fraction (n,) of a 4-tap kernel of the map in which ``pts`` (n, 3) are lit."""
    cx, cy, d = dm.coords(pts)
    h, w = dm.depth.shape
    lit = np.zeros(len(pts), np.float32)
    fx, fy = np.floor(cx).astype(np.int64), np.floor(cy).astype(np.int64)
    for ox, oy in ((0, 0), (1, 0), (0, 1), (1, 1)):
        ix = np.clip(fx + ox, 0, w - 1)
        iy = np.clip(fy + oy, 0, h - 1)
        lit += d <= dm.depth[iy, ix] + bias
    return lit / 4.0


def _ground_shadow(dm: DepthMap, pts: np.ndarray) -> np.ndarray:
    """Sun visibility (n,) of ground points ``pts`` (n, 3, z = 0): the map compared with the
    ground plane's own depth once per texel, softened (PCF), then looked up bilinearly."""
    h, w = dm.depth.shape
    jj, ii = np.mgrid[0:h, 0:w]
    a = dm.o1 + ii * dm.texel
    b = dm.o2 + jj * dm.texel
    d_ground = dm.ref + (a * dm.e1[2] + b * dm.e2[2]) / dm.axis[2]
    tan = math.sqrt(max(0.0, 1 - dm.axis[2] ** 2)) / max(dm.axis[2], 0.05)
    bias = 0.0015 + min(0.02, dm.texel * 1.6 * tan)
    lit = (d_ground <= dm.depth + bias).astype(np.float32)
    lit = cv2.GaussianBlur(lit, (0, 0), 0.6)
    cx, cy, _ = dm.coords(pts)
    return lookup(lit, cx.astype(np.float32), cy.astype(np.float32))


def _sky_occlusion(top: DepthMap, pts: np.ndarray) -> np.ndarray:
    """Sky visibility (n,) in [0.15, 1] from the overhead height map: the canopy higher than
    a point around it (1 and 4 cm scales) hides part of the sky."""
    hmap = np.where(np.isfinite(top.depth), top.ref - top.depth, 0.0).astype(np.float32)
    px = 1.0 / top.texel
    b1 = cv2.GaussianBlur(hmap, (0, 0), 0.012 * px)
    b2 = cv2.GaussianBlur(hmap, (0, 0), 0.04 * px)
    cx, cy, _ = top.coords(pts)
    cx, cy = cx.astype(np.float32), cy.astype(np.float32)
    z = pts[:, 2]
    h1, h2, h0 = (lookup(m, cx, cy) for m in (b1, b2, hmap))
    occ = (0.6 * np.clip((h1 - z) / 0.05, 0, 1) + 0.4 * np.clip((h2 - z) / 0.12, 0, 1))
    ao = 1.0 - 0.6 * occ
    ao = np.where(h0 > z + 0.015, ao * 0.75, ao)  # under a leaf seen from the side
    return np.clip(ao, 0.15, 1.0)


def _smooth(a: np.ndarray, lo: float, hi: float) -> np.ndarray:
    x = np.clip((a - lo) / (hi - lo), 0, 1)
    return x * x * (3 - 2 * x)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def _leaf_shading(mesh: Mesh, leaves: pl.Leaves, r: Raster, attrs: np.ndarray,
                  cam_pos: np.ndarray, sun: np.ndarray, e_sun: np.ndarray, e_sky: np.ndarray,
                  sun_vis: np.ndarray, ao: np.ndarray, pts: np.ndarray, soil_col: np.ndarray
                  ) -> np.ndarray:
    """Radiance (n, 3) of the leaf pixels of raster ``r`` (world points ``pts``; ``attrs``:
    the interpolated vertex attributes, see ``_packed``)."""
    d = {k: v.astype(np.float32) for k, v in leaves.data.items()}
    lf = mesh.leaf[r.tri]
    nrm = _unit(attrs[:, 3:6])
    tg = attrs[:, 6:9]
    st = attrs[:, 9:11]
    lm = attrs[:, 11:13]
    s, t = st[:, 0], st[:, 1]
    along, across = lm[:, 0], lm[:, 1]
    view = _unit(cam_pos[None, :] - pts)
    back = np.sum(nrm * view, 1) < 0
    nrm = np.where(back[:, None], -nrm, nrm)
    backf = back.astype(np.float32)
    tg = _unit(tg - np.sum(tg * nrm, 1, keepdims=True) * nrm)
    bt = np.cross(nrm, tg)
    seed = d["seed"][lf]
    # colour: base -> tip gradient, midrib, lateral veins, mottling, grain
    g = _smooth(s, 0.0, 0.55)[:, None]
    col = d["col_base"][lf] * (1 - g) + d["col_tip"][lf] * g
    vein_col = d["col_base"][lf] * 1.35 + 0.025
    mw = d["midrib_w"][lf] * (1.0 - 0.75 * s)
    mid = np.exp(-(across / np.maximum(mw, 3e-4)) ** 2) * d["midrib_c"][lf]
    warp = sample("fbm", along * 60 + seed, across * 60 + seed * 1.3, 1.0)
    warp2 = sample("fbm", along * 45 - seed, across * 45 + seed * 0.3, 1.0)
    m1 = sample("fbm", along * 25 + seed * 2.1, across * 25 + seed, 1.0)
    m2 = 0.6 * warp2 + 0.4 * warp  # mottling at 2-3 cm

    sp = d["vein_sp"][lf]
    # vein coordinates: lateral veins leave the midrib towards the tip, curving outwards and
    # spreading apart towards the margin; one unit of q per vein
    a_t = np.abs(t)
    q = (along - 0.8 * np.abs(across) * (1.0 - 0.35 * a_t)) / (sp * (1.0 + 0.8 * a_t)) \
        + 0.35 * warp
    pq = np.abs(across) / (1.2 * sp) + 0.3 * warp2
    kq = 21.0 * 0.8  # band texture cells per vein unit
    cell = sample("band", q * kq + seed * 5.0, pq * kq, 1.0)
    dq = np.abs(q - np.round(q)) * sp
    vein = np.exp(-(dq / (0.0004 + 0.05 * sp)) ** 2) * d["vein_c"][lf] * (1 - 0.7 * a_t)
    crease = np.exp(-(cell / 0.25) ** 2) * d["vein_c"][lf] * 0.6 * (1 - 0.5 * a_t)
    col = col + (vein_col - col) * np.clip(0.85 * mid + 0.35 * vein + 0.3 * crease, 0, 1)[
        :, None]

    grain = sample("fine", along * 600 + seed, across * 600, 1.0)
    col = col * np.exp(0.09 * m1 + 0.035 * grain)[:, None]
    col[:, 1] *= np.exp(0.04 * m2)
    col[:, 0] *= np.exp(-0.05 * m2)
    ew = d["edge_w"][lf]
    edge = (_smooth(np.abs(t), 1 - np.maximum(ew, 1e-3), 1.0) * (ew > 0))[:, None]
    col = col + (d["edge_col"][lf] - col) * edge * 0.8
    burn = d["burn"][lf] * _smooth(np.abs(t), 0.85, 0.97) * _smooth(s, 0.5, 0.8)
    col = col + (np.float32([0.07, 0.045, 0.02]) - col) * burn[:, None]
    low = np.flatnonzero((pts[:, 2] < 0.05) & (d["splash"][lf] > 0))  # soil splash
    if len(low):
        splash = (d["splash"][lf[low]] * _smooth(-pts[low, 2], -0.05, -0.01)
                  * _smooth(sample("fine", along[low] * 300 + seed[low], across[low] * 300,
                                   1.0), 1.3, 2.2))
        col[low] += (soil_col[None, :] - col[low]) * np.clip(splash, 0, 1)[:, None]
    col = np.where(back[:, None], col * 1.2 + 0.01, col)
    # normal: blisters of the lamina between the lateral veins (savoy), broad undulation
    amp = (d["crinkle"][lf] * (1.0 - 1.5 * backf)
           * (0.55 + 0.45 * np.clip(m1 + 0.5, 0, 1.5)))
    amp = amp * np.clip(1.0 - 3.0 * mid, 0, 1)

    # billowy blisters |n| with creases along the vein network: the gradient of |n| from
    # the texture's finite differences along the vein coordinates
    step = 0.5
    ca = sample("band", (q + step / kq) * kq + seed * 5.0, pq * kq, 1.0)
    cc = sample("band", q * kq + seed * 5.0, (pq + step / kq) * kq, 1.0)
    b0 = np.abs(cell)
    dq_da = 1.0 / (sp * (1.0 + 0.8 * a_t))  # d q / d along, per metre
    dp_dc = np.sign(across) / (1.2 * sp)
    dba = (np.abs(ca) - b0) / (step / kq) * dq_da
    dbc = (np.abs(cc) - b0) / (step / kq) * dp_dc
    k_h = amp * sp * 0.16  # blister height, m
    sa = k_h * dba + 0.08 * m2
    sc = k_h * dbc + 0.08 * m1
    nn = _unit(nrm - sa[:, None] * tg - sc[:, None] * bt)
    b0 = np.clip(b0, 0, 1.5) / 1.5
    ao_leaf = 0.75 + 0.25 * b0  # the vein grooves see less sky
    # lighting
    ndl = nn @ sun
    geo = nrm @ sun
    lit = sun_vis
    diffuse = np.clip(ndl, 0, None) * (geo > -0.05)
    trans = np.clip(-geo, 0, None) * d["transl"][lf]
    tcol = col * np.float32([1.25, 1.35, 0.55])
    hv = _unit(sun[None, :] + view)
    ndh = np.clip(np.sum(nn * hv, 1), 0, 1)
    ndv = np.clip(np.sum(nn * view, 1), 0, 1)
    fres = 0.35 + 0.65 * (1 - ndv) ** 4
    gloss = d["gloss"][lf] * (1.0 - 0.65 * backf)
    spec = gloss * fres * ndh ** d["shin"][lf] * (diffuse > 0) * 3.0
    sky = ao * ao_leaf * (0.45 + 0.55 * nn[:, 2])
    sheen = gloss * ao * (1 - ndv) ** 2 * 0.8
    rad = (e_sun[None, :] * (lit * (diffuse + 0.0))[:, None] * col
           + e_sun[None, :] * (lit * trans)[:, None] * tcol
           + e_sun[None, :] * (lit * spec)[:, None]
           + e_sky[None, :] * sky[:, None] * col
           + e_sky[None, :] * (0.25 * ao * d["transl"][lf])[:, None] * tcol * 0.3
           + e_sky[None, :] * sheen[:, None])
    return rad


def _packed(mesh: Mesh) -> np.ndarray:
    """Vertex attributes in one (V, 13) array: position, normal, tangent, st, lm."""
    return np.hstack((mesh.p, mesh.n, mesh.tg, mesh.st, mesh.lm)).astype(np.float32)


def _ground_points(cam: CameraModel) -> np.ndarray:
    """The ground point (z = 0) seen by every pixel, (h * w, 3) row-major, metres."""
    w, h = cam.size
    k = cam.intrinsics
    if k.has_distortion:
        uu, vv = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
        g = cam.pixel_to_ground(np.column_stack((uu.ravel(), vv.ravel())), 0.0)
        return np.column_stack((g, np.zeros(len(g))))
    rot = rotation_vehicle_to_camera(cam.mounting)
    xn = (np.arange(w) - k.cx) / k.fx
    yn = (np.arange(h) - k.cy) / k.fy
    rays = (xn[None, :, None] * rot[0] + yn[:, None, None] * rot[1] + rot[2]).reshape(-1, 3)
    pos = cam.position
    t = -pos[2] / np.minimum(rays[:, 2], -1e-9)
    pts = pos[None, :] + t[:, None] * rays
    pts[:, 2] = 0.0
    return pts


def _render_scene(s: Setup, cam: CameraModel, mesh: Mesh, leaves: pl.Leaves,
                  occluders: list[Occluder], sun: np.ndarray, rng: np.random.Generator
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Linear RGB radiance at the output size, and the illuminant colour."""
    w0, h0 = cam.size
    cs = cam.scaled(round(w0 * SUPERSAMPLE), round(h0 * SUPERSAMPLE))
    w, h = cs.size
    rot = rotation_vehicle_to_camera(cs.mounting)
    pos = cs.position
    uv = cs.ground_to_pixel(mesh.p[:, :2], mesh.p[:, 2])
    depth = (mesh.p - pos) @ rot[2]
    keep = pl.cut(leaves, mesh.leaf)
    safe = pl.safe_t(leaves, mesh.leaf)
    r = rasterize(uv, depth, mesh.tri, w, h, True, keep, mesh.st, safe)
    # light
    el = math.asin(float(np.clip(sun[2], -1, 1)))
    warm = float(np.clip((math.radians(28) - el) / math.radians(20), 0, 1))
    e_sun = np.array([1.0, 0.95 - 0.13 * warm, 0.88 - 0.30 * warm]) * 1.0
    sky_col = np.array([0.72, 0.84, 1.10]) / 0.84
    if s.overcast:
        e_sun = e_sun * 0.0
        e_sky = np.array([0.97, 1.0, 1.05]) * rng.uniform(0.5, 1.0)
        sky_col = e_sky / e_sky[1]
    else:
        e_sky = sky_col * (math.sin(el) / (s.shadow_ratio - 1.0))
    # world points of every pixel: ground (z = 0) or the rasterized leaf
    pts = _ground_points(cs)
    attrs = interpolate(_packed(mesh), mesh.tri, r)
    leaf_pts = attrs[:, 0:3].astype(np.float64)
    pts[r.pix] = leaf_pts
    is_leaf = np.zeros(w * h, bool)
    is_leaf[r.pix] = True
    # shadow map of the sun, overhead height map for the sky occlusion
    receivers = np.vstack([np.column_stack((cs.footprint(z), np.full(4, z)))
                           for z in (0.0, 0.35)])
    receivers = receivers[np.all(np.isfinite(receivers), 1)]
    top = _depth_map(mesh, None, None, np.array([0.0, 0.0, 1.0]), receivers, 0.004, 0.1)
    ao = _sky_occlusion(top, pts)
    sun_vis = np.ones(len(pts))
    if not s.overcast:
        sm = _depth_map(mesh, keep, safe, sun, receivers, SHADOW_TEXEL, 0.02)
        geo_n = _unit(attrs[:, 3:6])
        cosang = np.clip(np.abs(geo_n @ sun), 0.05, 1.0)
        bias = 0.0015 + np.clip(SHADOW_TEXEL * 1.6 * np.sqrt(1 - cosang ** 2) / cosang, 0,
                                0.02)
        sun_vis = _ground_shadow(sm, pts).astype(np.float64)
        sun_vis[r.pix] = _shadow_test(sm, leaf_pts, bias)
        if occluders:
            sun_vis *= occluder_visibility(pts, sun, occluders)
    # soil
    gi = np.flatnonzero(~is_leaf)
    gpts = pts[gi]
    fp = cs.footprint(0.0)
    bounds = (float(np.nanmin(fp[:, 0])) - 0.01, float(np.nanmax(fp[:, 0])) + 0.01,
              float(np.nanmin(fp[:, 1])) - 0.01, float(np.nanmax(fp[:, 1])) + 0.01)
    soil = make_soil(rng, s.soil, bounds)
    alb, gn, wet, micro = shade_inputs(soil, gpts[:, 0], gpts[:, 1], sun)
    view_g = _unit(pos[None, :] - gpts)
    ndl = np.clip(gn @ sun, 0, None) * micro
    hv = _unit(sun[None, :] + view_g)
    ndh = np.clip(np.sum(gn * hv, 1), 0, 1)
    ground = (e_sun[None, :] * (sun_vis[gi] * ndl)[:, None] * alb
              + e_sky[None, :] * (ao[gi] * (0.55 + 0.45 * gn[:, 2]))[:, None] * alb
              + e_sun[None, :] * (sun_vis[gi] * wet ** 2 * 0.3 * ndh ** 500 * (ndl > 0))[:, None]
              + e_sky[None, :] * (wet * 0.05 * ao[gi])[:, None])
    soil_col = np.asarray(np.median(soil.albedo.reshape(-1, 3), 0)) * 0.8
    f32 = np.float32
    leaf = _leaf_shading(mesh, leaves, r, attrs, pos.astype(f32), sun.astype(f32),
                         e_sun.astype(f32), e_sky.astype(f32), sun_vis[r.pix].astype(f32),
                         ao[r.pix].astype(f32), attrs[:, 0:3], soil_col.astype(f32))
    img = np.zeros((w * h, 3))
    img[gi] = ground
    img[r.pix] = leaf
    img = img.reshape(h, w, 3).astype(np.float32)
    if (w, h) != (w0, h0):
        img = cv2.resize(img, (w0, h0), interpolation=cv2.INTER_AREA)
    illum = e_sun * max(float(sun[2]), 0.0) + e_sky
    return img, illum


# ------------------------------------------------------------------------------- truth


def _truth(cam: CameraModel, infos: list[pl.PlantInfo]) -> list[TruthHead]:
    """Truth heads of the plants in or near the image: any part of the plant disc, grown by
    30 % (leaves reach past the nominal radius), inside the frame."""
    k = np.arange(240)
    rr = np.sqrt((k + 0.5) / 240)
    aa = k * pl.GOLDEN
    out = []
    for p in infos:
        disc = np.column_stack((p.x + p.plant_r * rr * np.cos(aa),
                                p.y + p.plant_r * rr * np.sin(aa)))
        vis = float(np.mean(_in_image(cam, disc, 0.4 * p.top_z)))
        near = np.column_stack((p.x + 1.3 * (disc[:, 0] - p.x), p.y + 1.3 * (disc[:, 1] - p.y)))
        if vis <= 0.0 and not np.any(_in_image(cam, near, 0.4 * p.top_z)):
            continue
        u, v = cam.ground_to_pixel(np.array([[p.hx, p.hy]]), p.top_z)[0]
        if p.ball_r > 0:
            z_eq = p.top_z - 0.5 * p.ball_r
            a = np.arange(16) * np.pi / 8
            ring = np.column_stack((p.hx + p.ball_r * np.cos(a), p.hy + p.ball_r * np.sin(a)))
            ruv = cam.ground_to_pixel(ring, z_eq)
            rad = float(np.mean(np.linalg.norm(ruv - ruv.mean(0), axis=1)))
        else:
            a = np.arange(16) * np.pi / 8
            ring = np.column_stack((p.hx + p.plant_r * np.cos(a), p.hy + p.plant_r * np.sin(a)))
            ruv = cam.ground_to_pixel(ring, p.top_z)
            rad = 0.3 * float(np.mean(np.linalg.norm(ruv - ruv.mean(0), axis=1)))
        out.append(TruthHead(float(u), float(v), rad, vis, float(p.hx), float(p.hy),
                             p.plant_r, float(p.top_z), p.variety, p.ball_r, p.young))
    return out


# ------------------------------------------------------------------------------- interface


def render(condition: str, seed: int) -> tuple[np.ndarray, list[TruthHead], CameraModel]:
    """One frame of ``condition`` (see ``CONDITIONS``) for ``seed``: BGR uint8 480x640, the
    truth heads and the CameraModel used. Deterministic. Unknown condition: ValueError."""
    if condition not in CONDITIONS:
        raise ValueError(f"unknown condition {condition!r}; known: {', '.join(CONDITIONS)}")
    rng = np.random.default_rng([zlib.crc32(condition.encode()), int(seed), 3])
    s = _setup(condition, rng)
    cam = _camera(rng, s.tilt_deg)
    sun = _sun(s)
    mesh, leaves, infos = _build(rng, s, cam, sun)
    occ: list[Occluder] = []
    if s.machine:
        occ = _machine(rng, s, cam, sun)
    elif s.lattice:
        occ = _lattice(rng, s, cam, sun)
    radiance, illum = _render_scene(s, cam, mesh, leaves, occ, sun, rng)
    img = develop(radiance, s.pipeline, illum, rng)
    return img, _truth(cam, infos), cam


def draw_truth(img: np.ndarray, heads: list[TruthHead]) -> np.ndarray:
    """A copy of ``img`` with each head's centre (cross) and head radius (circle): yellow if
    at least half of the plant is in the frame, grey otherwise; visible fraction as text."""
    out = img.copy()
    for hd in heads:
        col = (0, 255, 255) if hd.visible_fraction >= 0.5 else (160, 160, 160)
        c = (round(hd.u), round(hd.v))
        cv2.circle(out, c, max(2, round(hd.ball_radius_px)), col, 1, cv2.LINE_AA)
        cv2.drawMarker(out, c, col, cv2.MARKER_CROSS, 10, 1)
        cv2.putText(out, f"{hd.visible_fraction:.2f}", (c[0] + 5, c[1] - 5),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.35, col, 1, cv2.LINE_AA)
    return out
