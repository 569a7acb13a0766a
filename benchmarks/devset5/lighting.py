"""Sun, sky and the shadow casters above the bed (machine hood / frame, a dappling canopy),
and the shading of surface points (Lambert sun + occluded sky + Blinn highlight)."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

SUN_RADIUS_RAD = 0.00465
"""Angular radius of the sun (sets the penumbra of distant casters), rad."""


@dataclass(frozen=True)
class Hood:
    """A flat opaque occluder in the plane z = ``z`` m: the half plane n . (x, y) > c,
    and optionally a frame bar |n2 . (x, y) - c2| < w / 2."""

    z: float
    n: tuple[float, float]
    c: float
    bar: tuple[float, float, float, float] | None = None  # n2x, n2y, c2, width (m)


@dataclass(frozen=True)
class Dapple:
    """A leafy / netted canopy at height ``z`` m: transmission texture over ``texel`` m."""

    z: float
    texture: np.ndarray  # (n, n) float32 0-1
    texel: float


@dataclass(frozen=True)
class Light:
    """Sun direction (unit, toward the sun), sun and sky irradiance (linear RGB)."""

    sun: np.ndarray
    sun_rgb: np.ndarray
    sky_rgb: np.ndarray
    hood: Hood | None = None
    dapple: Dapple | None = None


def _smooth(x: np.ndarray) -> np.ndarray:
    t = np.clip(x, 0.0, 1.0)
    return t * t * (3 - 2 * t)


def _to_plane(pts: np.ndarray, sun: np.ndarray, z: float) -> tuple[np.ndarray, np.ndarray,
                                                                    np.ndarray]:
    """Where the sun ray from ``pts`` crosses the plane at height ``z``, and the distance."""
    t = (z - pts[:, 2]) / max(float(sun[2]), 1e-3)
    return pts[:, 0] + t * sun[0], pts[:, 1] + t * sun[1], t


def caster_transmission(pts: np.ndarray, light: Light) -> np.ndarray:
    """Share (n,) of the sun reaching ``pts`` (n, 3) m past the hood and the canopy."""
    out = np.ones(len(pts), np.float32)
    h = light.hood
    if h is not None:
        qx, qy, t = _to_plane(pts, light.sun, h.z)
        pen = np.maximum(SUN_RADIUS_RAD * t, 1e-4)
        s = h.n[0] * qx + h.n[1] * qy - h.c
        out *= _smooth(0.5 - s / (2 * pen))
        if h.bar is not None:
            bx, by, c2, w = h.bar
            d = np.abs(bx * qx + by * qy - c2) - 0.5 * w
            out *= _smooth(0.5 + d / (2 * pen))
    dp = light.dapple
    if dp is not None:
        qx, qy, _ = _to_plane(pts, light.sun, dp.z)
        n = dp.texture.shape[0]
        m = len(pts)
        cols = 1024
        size = (m + cols - 1) // cols * cols
        mx = np.zeros(size, np.float32)
        my = np.zeros(size, np.float32)
        mx[:m] = np.mod(qx / dp.texel, n)
        my[:m] = np.mod(qy / dp.texel, n)
        tr = cv2.remap(dp.texture, mx.reshape(-1, cols), my.reshape(-1, cols),
                       cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
        out *= tr.reshape(-1)[:m]
    return out


def shade(albedo: np.ndarray, spec: np.ndarray, normals: np.ndarray, view: np.ndarray,
          sun_vis: np.ndarray, sky_vis: np.ndarray, light: Light,
          leafy: np.ndarray) -> np.ndarray:
    """Outgoing radiance (n, 3) linear RGB of points with ``albedo`` (n, 3), specular albedo
    ``spec`` (n,), unit ``normals`` (n, 3), unit directions toward the camera ``view``
    (n, 3), sun visibility and sky visibility (n,) 0-1; ``leafy`` (n,) bool adds the leaves'
    light wrap (thin blades pass light round their curl) and green inter-reflection."""
    sun = light.sun
    ndl = normals @ sun
    wrap = np.where(leafy, 0.25, 0.0)
    diff = np.clip((ndl + wrap) / (1.0 + wrap), 0.0, 1.0) * sun_vis
    sky = sky_vis * (0.6 + 0.4 * np.clip(normals[:, 2], 0.0, 1.0))
    # light scattered from the surrounding leaves into the crevices
    bounce = np.where(leafy, 0.35, 0.15) * (1.0 - sky_vis) * (0.3 + 0.7 * sun_vis.mean())
    irr = (diff[:, None] * light.sun_rgb[None, :] + sky[:, None] * light.sky_rgb[None, :]
           + bounce[:, None] * (light.sun_rgb * float(sun[2]) * 0.25
                                + light.sky_rgb)[None, :] * albedo * 2.0)
    rad = albedo * irr / np.pi
    half = sun[None, :] + view
    half /= np.linalg.norm(half, axis=1, keepdims=True)
    ndh = np.clip(np.sum(normals * half, axis=1), 0.0, 1.0)
    hl = spec * (ndh ** 24) * sun_vis * (ndl > 0) * 2.5
    return rad + hl[:, None] * light.sun_rgb[None, :] / np.pi
