"""devset4 public interface: render a lettuce-bed frame with its truth heads and clutter.

A frame is made by sampling every surface (lettuce leaves and heads, weeds, straw, dead
leaves, stones, drip tape) into surfels, splatting them into a depth buffer, meeting the
remaining rays with a ground height field, lighting each pixel with a sun shadow map,
analytic machine/person shadows and height-map sky occlusion, and developing the radiance
through a camera pipeline (see README.md).
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass

import cv2
import numpy as np

from lettuce_harvester.perception.camera_model import CameraModel, rotation_vehicle_to_camera

from .clutter import BUILDERS, Item, drip_tape, straw_batch
from .ground import Ground
from .layout import CONDITIONS, Scene, make_scene
from .lighting import ShadowMap, SkyOcclusion, occluder_visibility, shade
from .plants import mature_lettuce, young_rosette
from .raster import project, splat
from .sensor import develop
from .surfels import MATERIALS, SurfelBuffer

__all__ = ["CONDITIONS", "Clutter", "TruthHead", "draw_truth", "render", "render_with_clutter"]

SURFEL_PX = 1.65
"""Surfel spacing in pixels at the surface's distance (each surfel covers 2 x 2 pixels)."""


@dataclass(frozen=True)
class TruthHead:
    """One lettuce plant's truth.

    ``u``, ``v`` px: image of the head top (the rosette heart for a young plant);
    ``ball_radius_px``: visible head radius (0.3 x plant radius for a young rosette);
    ``visible_fraction``: share of the plant disc (radius ``plant_radius_m`` at half the top
    height) inside the image; ``x_m``, ``y_m`` vehicle frame (m) of the head top;
    ``top_height_m`` its height above the ground plane z = 0 (m).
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
    young: bool


@dataclass(frozen=True)
class Clutter:
    """A non-head object in the frame: kind, image centre (px), image radius (px)."""

    kind: str
    u: float
    v: float
    radius_px: float


def _seed(condition: str, seed: int) -> np.random.Generator:
    return np.random.default_rng([zlib.crc32(condition.encode()), int(seed) & 0xFFFFFFFF])


def _build(scene: Scene, ground: Ground, rng: np.random.Generator
           ) -> tuple[SurfelBuffer, list[tuple], list[Item]]:
    """Surfels of every plant and clutter object; plant records; clutter items."""
    cam = scene.camera
    h, fx = cam.mounting.height_m, cam.intrinsics.fx
    sp_plant = SURFEL_PX * (h - 0.12) / fx
    sp_ground = SURFEL_PX * (h - 0.01) / fx
    buf = SurfelBuffer()
    records = []
    for p in scene.plants:
        z0 = float(ground.height(np.array([p.x]), np.array([p.y]))[0])
        if p.young:
            res = young_rosette(buf, rng, p.x, p.y, z0, p.radius, p.variety, sp_plant)
        else:
            res = mature_lettuce(buf, rng, p.x, p.y, z0, p.radius, p.ball_radius, p.variety,
                                 sp_plant, p.pale)
        records.append((p, res))
    items: list[Item] = []
    soil = ground.soil
    cx = np.array([c.x for c in scene.clutter], np.float32)
    cy = np.array([c.y for c in scene.clutter], np.float32)
    cz = ground.height(cx, cy) if len(cx) else cx
    straws = [(c, float(z)) for c, z in zip(scene.clutter, cz, strict=True) if c.kind == "straw"]
    if straws:
        items += straw_batch(buf, rng, np.array([[c.x, c.y, z, c.radius] for c, z in straws]),
                             sp_ground)
    for c, z in zip(scene.clutter, cz, strict=True):
        z0 = float(z)
        if c.kind == "straw":
            continue
        if c.kind == "planting_hole":
            items.append(Item(c.kind, c.x, c.y, z0, c.radius))
            continue
        if c.kind == "clod":
            items += BUILDERS[c.kind](buf, rng, c.x, c.y, z0, c.radius, sp_ground, soil)
        else:
            sp = sp_ground if c.kind in ("dead_leaf", "residue", "stone") else sp_plant
            items += BUILDERS[c.kind](buf, rng, c.x, c.y, z0, c.radius, sp)
    w = scene.window
    for x in scene.drip_tapes:
        items += drip_tape(buf, rng, x, w[2] - 0.2, w[3] + 0.2, ground.height, sp_ground)
    g = scene.ground
    for fx_, fy, _ in g.footprints:
        items.append(Item("footprint", fx_, fy, 0.0, 0.14))
    for wx, wy, wr in g.wet:
        items.append(Item("wet_patch", wx, wy, 0.0, wr))
    for rx, rw in g.ruts:
        for y in np.arange(w[2], w[3] + 0.01, 0.15):
            items.append(Item("tyre_rut", rx, float(y), 0.0, rw))
    return buf, records, items


def _visible_fraction(cam: CameraModel, x: float, y: float, r: float, z: float) -> float:
    rr = np.sqrt((np.arange(12) + 0.5) / 12) * r
    aa = np.linspace(0, 2 * np.pi, 36, endpoint=False)
    R, A = np.meshgrid(rr, aa)
    pts = np.column_stack((x + (R * np.cos(A)).ravel(), y + (R * np.sin(A)).ravel()))
    uv = cam.ground_to_pixel(pts, z)
    w, h = cam.size
    inside = (uv[:, 0] >= -0.5) & (uv[:, 0] <= w - 0.5) & (uv[:, 1] >= -0.5) & \
        (uv[:, 1] <= h - 0.5)
    return float(np.mean(inside))


def _radiance(scene: Scene, ground: Ground, buf: SurfelBuffer) -> np.ndarray:
    """Linear RGB radiance image (H, W, 3)."""
    cam = scene.camera
    w, h = cam.size
    pos, nrm, alb, mat = buf.arrays()
    idx, sdepth = splat(cam, pos)
    uu, vv = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    rays = cam.pixel_rays(np.column_stack((uu.ravel(), vv.ravel()))).astype(np.float32)
    c = cam.position.astype(np.float32)
    gz = np.zeros(len(rays), np.float32)
    for _ in range(3):
        t = (gz - c[2]) / rays[:, 2]
        gp = c + t[:, None] * rays
        gz = ground.height(gp[:, 0], gp[:, 1])
    t = (gz - c[2]) / rays[:, 2]
    gp = c + t[:, None] * rays
    axis = rotation_vehicle_to_camera(cam.mounting)[2].astype(np.float32)
    gdepth = t * (rays @ axis)
    use_s = (idx >= 0) & (sdepth < gdepth + 0.002)
    si = idx[use_s]
    p = gp.copy()
    p[use_s] = pos[si]
    n = np.empty_like(p)
    n[~use_s] = ground.normal(gp[~use_s, 0], gp[~use_s, 1])
    n[use_s] = nrm[si]
    a = np.empty_like(p)
    ks = np.empty(len(p), np.float32)
    shin = np.empty(len(p), np.float32)
    trans = np.zeros(len(p), np.float32)
    ga, gks, gsh = ground.appearance(gp[~use_s, 0], gp[~use_s, 1], gp[~use_s, 2])
    a[~use_s], ks[~use_s], shin[~use_s] = ga, gks, gsh
    a[use_s] = alb[si]
    table = np.array([MATERIALS[k] for k in sorted(MATERIALS)], np.float32)
    m = table[mat[si]]
    ks[use_s], shin[use_s], trans[use_s] = m[:, 0], m[:, 1], m[:, 2]
    view = c - p
    view /= np.linalg.norm(view, axis=1, keepdims=True)
    flip = np.sum(n * view, axis=1) < 0
    n[flip] *= -1.0
    light = scene.light
    sm = ShadowMap(pos[::2], light.sun_dir)
    sun_vis = sm.visibility(p) * occluder_visibility(p, light)
    win = scene.window
    ext = (win[0] - 0.15, win[1] + 0.15, win[2] - 0.15, win[3] + 0.15)
    gx, gy = SkyOcclusion.grid(ext)
    sky = SkyOcclusion(pos, ground.height(gx, gy), ext)
    sky_vis = sky.visibility(p)
    rad = shade(a, n, p, view, ks, shin, trans, sun_vis, sky_vis, light)
    return rad.reshape(h, w, 3)


def render_with_clutter(condition: str, seed: int
                        ) -> tuple[np.ndarray, list[TruthHead], CameraModel, list[Clutter]]:
    """Render frame ``seed`` of ``condition``: (BGR uint8 480 x 640 image, truth heads,
    camera model, clutter list). Deterministic per (condition, seed); unknown condition ->
    ValueError."""
    if condition not in CONDITIONS:
        raise ValueError(f"unknown condition {condition!r}; expected one of {CONDITIONS}")
    rng = _seed(condition, seed)
    scene = make_scene(condition, rng)
    ground = Ground(scene.ground, rng)
    buf, records, items = _build(scene, ground, rng)
    rad = _radiance(scene, ground, buf)
    li = scene.light
    illum = li.sun_rgb * max(float(li.sun_dir[2]), 0.0) + li.sky_rgb
    img = develop(rad, scene.sensor, rng, illum)
    cam = scene.camera
    fx = cam.intrinsics.fx
    w, h = cam.size
    heads = []
    for spec, res in records:
        uv = cam.ground_to_pixel(np.array([[res.x, res.y]]), res.top_z)[0]
        _, _, depth = project(cam, np.array([[res.x, res.y, res.top_z]], np.float32))
        vf = _visible_fraction(cam, spec.x, spec.y, spec.radius, 0.5 * res.top_z)
        if vf <= 0.0:
            continue
        heads.append(TruthHead(float(uv[0]), float(uv[1]), float(res.ball_radius * fx / depth[0]),
                               vf, res.x, res.y, spec.radius, res.top_z, spec.variety,
                               spec.young))
    clutter = []
    if items:
        xyz = np.array([[it.x, it.y, it.z] for it in items], np.float32)
        uv = cam.ground_to_pixel(xyz[:, :2].astype(np.float64), xyz[:, 2].astype(np.float64))
        _, _, depth = project(cam, xyz)
        for it, (u, v), d in zip(items, uv, depth, strict=True):
            rp = it.radius * fx / max(float(d), 0.05)
            if -rp <= u <= w - 1 + rp and -rp <= v <= h - 1 + rp:
                clutter.append(Clutter(it.kind, float(u), float(v), float(rp)))
    return img, heads, cam, clutter


def render(condition: str, seed: int) -> tuple[np.ndarray, list[TruthHead], CameraModel]:
    """``render_with_clutter`` without the clutter list."""
    img, heads, cam, _ = render_with_clutter(condition, seed)
    return img, heads, cam


def draw_truth(img: np.ndarray, heads: list[TruthHead]) -> np.ndarray:
    """A copy of ``img`` with a circle (head radius) and a cross per head: yellow when at
    least half the plant is in the image, grey otherwise."""
    out = img.copy()
    for hd in heads:
        col = (0, 255, 255) if hd.visible_fraction >= 0.5 else (150, 150, 150)
        c = (round(hd.u), round(hd.v))
        cv2.circle(out, c, max(2, round(hd.ball_radius_px)), col, 1, cv2.LINE_AA)
        cv2.drawMarker(out, c, col, cv2.MARKER_CROSS, 10, 1, cv2.LINE_AA)
    return out
