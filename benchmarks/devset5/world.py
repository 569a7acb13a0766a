"""The fifth development world: a lettuce bed as a layered 2.5-D height field, ray-marched.

``render(condition, seed)`` builds the scene (``layout``), rasterises every leaf, ball and
wrapper leaf into two leaf layers over the soil (``heightfield``, ``ground``), marches a ray
per pixel from the camera into the field, a ray per hit toward the sun and a horizon search
for the sky (``raymarch``), shades (``lighting``) and develops the frame like a camera
(``sensor``). Truth comes from the plants (``truth``).
"""

from __future__ import annotations

import cv2
import numpy as np

from lettuce_harvester.perception.camera_model import CameraModel

from .ground import make_soil
from .heightfield import NX, NY, SPEC, B, F, Layers, R, T, draw
from .layout import SPECS, make_scene
from .lighting import caster_transmission, shade
from .noise import fbm
from .raymarch import march_camera, march_sun, sample, sky_visibility
from .sensor import develop
from .truth import TruthHead, truth_heads

__all__ = ["CONDITIONS", "TruthHead", "draw_truth", "render"]

CONDITIONS: tuple[str, ...] = tuple(SPECS)
"""The world's condition names."""


def _pixel_rays(camera: CameraModel) -> np.ndarray:
    w, h = camera.size
    uu, vv = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
    return camera.pixel_rays(np.column_stack((uu.ravel(), vv.ravel()))).astype(np.float32)


def _surface(layer: np.ndarray, pts: np.ndarray, layers: Layers, soil_attrs: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Albedo (n, 3), specular (n,) and unit normals (n, 3) at the hit points."""
    g = layers.grid
    n = len(pts)
    albedo = np.zeros((n, 3), np.float32)
    spec = np.zeros(n, np.float32)
    nxy = np.zeros((n, 2), np.float32)
    for lay, img in ((0, layers.a), (1, layers.b)):
        m = layer == lay
        if m.any():
            s = sample(img, g, pts[m, 0], pts[m, 1], nearest=True)
            albedo[m] = s[:, R:B + 1]
            spec[m] = s[:, SPEC]
            nxy[m] = s[:, [NX, NY]]
    m = layer == 2
    if m.any():
        s = sample(soil_attrs, g, pts[m, 0], pts[m, 1], nearest=True)
        albedo[m] = s[:, 2:5]
        spec[m] = s[:, 5]
        nxy[m] = s[:, 0:2]
    nz = np.sqrt(np.clip(1.0 - (nxy ** 2).sum(axis=1), 0.02, 1.0))
    normals = np.column_stack((nxy, nz)).astype(np.float32)
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    return albedo, spec, normals


def render(condition: str, seed: int) -> tuple[np.ndarray, list[TruthHead], CameraModel]:
    """One frame: BGR uint8 (480, 640, 3), truth of every plant touching it, its camera."""
    scene, rng = make_scene(condition, seed)
    g, cam = scene.grid, scene.camera
    mm = 0.001 / g.res
    layers = Layers(g, fbm(rng, (g.ny, g.nx), 11 * mm, octaves=3, gain=0.45))
    draw(layers, scene.elements)
    soil = make_soil(rng, g, scene.wetness)
    h4 = np.ascontiguousarray(np.stack((layers.a[..., T], layers.a[..., F],
                                        layers.b[..., T], layers.b[..., F]), axis=-1))
    top = layers.top(soil.height)
    z_hi = float(top.max()) + 0.004
    rays = _pixel_rays(cam)
    origin = cam.position.astype(np.float32)
    layer, pts = march_camera(origin, rays, g, h4, soil.height, z_hi,
                              float(soil.height.min()) - 0.003)
    albedo, spec, normals = _surface(layer, pts, layers, soil.attrs)
    light = scene.light
    sun_vis = march_sun(pts, normals, light.sun, g, h4, soil.height, z_hi)
    sun_vis *= caster_transmission(pts, light)
    w, h = cam.size
    sun_vis = cv2.GaussianBlur(sun_vis.reshape(h, w), (3, 3), 0.6).ravel()
    sky_vis = sky_visibility(pts, g, top) * scene.sky_factor
    radiance = shade(albedo, spec, normals, -rays, sun_vis, sky_vis, light, layer < 2)
    assert scene.sensor is not None
    image = develop(rng, radiance.reshape(h, w, 3).astype(np.float32), scene.sensor)
    return image, truth_heads(cam, scene.plants), cam


def draw_truth(image: np.ndarray, heads: list[TruthHead]) -> np.ndarray:
    """A copy of ``image`` with each head's ball circle and a cross at its top (yellow:
    mature, cyan: young; thin when less than half of the plant is in the frame)."""
    out = image.copy()
    for hd in heads:
        col = (255, 255, 0) if hd.young else (0, 255, 255)
        th = 2 if hd.visible_fraction >= 0.5 else 1
        c = (round(hd.u), round(hd.v))
        cv2.circle(out, c, max(2, round(hd.ball_radius_px)), col, th, cv2.LINE_AA)
        cv2.drawMarker(out, c, col, cv2.MARKER_CROSS, 12, th)
    return out
