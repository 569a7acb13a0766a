"""Sun and sky light: sun shadows from a surfel shadow map plus analytic occluders (machine
panels, people, posts), sky occlusion from a height map, and the shading of each pixel."""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from .noise import smoothstep


@dataclass(frozen=True)
class Plate:
    """A horizontal opaque rectangle (x0..x1, y0..y1 at height z, metres): a machine panel."""

    x0: float
    x1: float
    y0: float
    y1: float
    z: float


@dataclass(frozen=True)
class Pole:
    """A vertical cylinder at (x, y) from z0 to z1 with radius r (metres): leg, body, post."""

    x: float
    y: float
    z0: float
    z1: float
    r: float


@dataclass
class Light:
    """Sun direction (unit vector to the sun), sun and sky irradiance (linear RGB), occluders."""

    sun_dir: np.ndarray
    sun_rgb: np.ndarray
    sky_rgb: np.ndarray
    occluders: list[Plate | Pole] = field(default_factory=list)


def sun_vector(elevation_deg: float, azimuth_deg: float) -> np.ndarray:
    """Unit vector to the sun: elevation above the horizon, azimuth from +x counter-clockwise."""
    e, a = np.radians(elevation_deg), np.radians(azimuth_deg)
    return np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])


def occluder_visibility(p: np.ndarray, light: Light) -> np.ndarray:
    """Share of the sun (0-1) not blocked by the analytic occluders, at points p (n, 3) m.
    Penumbrae widen with distance to the occluder (sun disc 0.53 deg plus some blur)."""
    s = light.sun_dir
    vis = np.ones(len(p), np.float32)
    sxy2 = s[0] ** 2 + s[1] ** 2
    for o in light.occluders:
        if isinstance(o, Plate):
            t = (o.z - p[:, 2]) / s[2]
            hx = p[:, 0] + t * s[0]
            hy = p[:, 1] + t * s[1]
            pen = 0.006 + 0.006 * t
            inside = (smoothstep(-pen, pen, hx - o.x0) * smoothstep(-pen, pen, o.x1 - hx) *
                      smoothstep(-pen, pen, hy - o.y0) * smoothstep(-pen, pen, o.y1 - hy))
            vis *= 1.0 - inside * (t > 0)
        else:
            dx, dy = o.x - p[:, 0], o.y - p[:, 1]
            t = (dx * s[0] + dy * s[1]) / max(sxy2, 1e-9)
            cx = p[:, 0] + t * s[0] - o.x
            cy = p[:, 1] + t * s[1] - o.y
            dist = np.hypot(cx, cy)
            z = p[:, 2] + t * s[2]
            pen = 0.004 + 0.006 * np.abs(t)
            cover = (1.0 - smoothstep(o.r - pen, o.r + pen, dist)) * \
                smoothstep(o.z0 - pen, o.z0 + pen, z) * (1.0 - smoothstep(o.z1 - pen, o.z1 + pen,
                                                                           z))
            vis *= 1.0 - cover * (t > 0)
    return vis


class ShadowMap:
    """Orthographic depth map along the sun direction built from surfels (cell ``cell`` m):
    each cell keeps the point nearest the sun."""

    def __init__(self, pts: np.ndarray, sun: np.ndarray, cell: float = 0.003) -> None:
        s = sun / np.linalg.norm(sun)
        e1 = np.cross(s, (0.0, 0.0, 1.0)) if abs(s[2]) < 0.999 else np.array([1.0, 0, 0])
        e1 = e1 / np.linalg.norm(e1)
        e2 = np.cross(s, e1)
        self.basis = np.stack((e1, e2, s)).astype(np.float32)
        self.cell = cell
        b = self.basis
        q = np.stack([pts[:, 0] * b[k, 0] + pts[:, 1] * b[k, 1] + pts[:, 2] * b[k, 2]
                      for k in range(3)], -1)
        self.lo = q[:, :2].min(0) - 0.05 if len(q) else np.zeros(2)
        hi = q[:, :2].max(0) + 0.05 if len(q) else np.ones(2)
        self.shape = tuple(np.ceil((hi - self.lo) / cell).astype(int)[::-1] + 2)
        depth = np.full(self.shape[0] * self.shape[1], -1e9, np.float32)
        if len(q):
            ij = ((q[:, :2] - self.lo) / cell).astype(np.int64)
            for di in (0, 1):
                for dj in (0, 1):
                    idx = (ij[:, 1] + di) * self.shape[1] + ij[:, 0] + dj
                    np.maximum.at(depth, idx, q[:, 2])
        self.depth = depth.reshape(self.shape)

    def visibility(self, p: np.ndarray, bias: float = 0.004) -> np.ndarray:
        """Share (0-1) of 3x3 shadow-map samples around each point p (n, 3) that see the sun."""
        q = p @ self.basis.T
        f = (q[:, :2] - self.lo) / self.cell
        i0 = np.floor(f[:, 1]).astype(np.int64)
        j0 = np.floor(f[:, 0]).astype(np.int64)
        acc = np.zeros(len(p), np.float32)
        h, w = self.shape
        for di in (-1, 0, 1):
            for dj in (-1, 0, 1):
                ii = np.clip(i0 + di, 0, h - 1)
                jj = np.clip(j0 + dj, 0, w - 1)
                acc += (self.depth[ii, jj] <= q[:, 2] + bias)
        return acc / 9.0


class SkyOcclusion:
    """Sky visibility from a top-down height map: a point is darkened by how far the mean
    height around it (at a few radii) rises above it."""

    def __init__(self, pts: np.ndarray, ground_z: np.ndarray, extent: tuple[float, float,
                                                                               float, float],
                 cell: float = 0.004) -> None:
        x0, x1, y0, y1 = extent
        self.x0, self.y0, self.cell = x0, y0, cell
        w, h = int((x1 - x0) / cell) + 1, int((y1 - y0) / cell) + 1
        hm = ground_z.astype(np.float32).reshape(h, w)
        if len(pts):
            j = np.clip(((pts[:, 0] - x0) / cell).astype(np.int64), 0, w - 1)
            i = np.clip(((pts[:, 1] - y0) / cell).astype(np.int64), 0, h - 1)
            flat = hm.reshape(-1)
            np.maximum.at(flat, i * w + j, pts[:, 2])
            hm = flat.reshape(h, w)
        self.hm = hm
        self.levels = []
        for r in (0.008, 0.025, 0.07):
            k = int(2 * round(r / cell) + 1)
            self.levels.append((r, cv2.blur(cv2.dilate(hm, np.ones((3, 3), np.uint8)), (k, k))))

    @staticmethod
    def grid(extent: tuple[float, float, float, float], cell: float = 0.004
             ) -> tuple[np.ndarray, np.ndarray]:
        """The (x, y) cell centres (flattened, m) whose ground height the map starts from."""
        x0, x1, y0, y1 = extent
        w, h = int((x1 - x0) / cell) + 1, int((y1 - y0) / cell) + 1
        X, Y = np.meshgrid(x0 + cell * np.arange(w), y0 + cell * np.arange(h))
        return X.reshape(-1).astype(np.float32), Y.reshape(-1).astype(np.float32)

    def visibility(self, p: np.ndarray) -> np.ndarray:
        """Sky visibility 0-1 at points p (n, 3) m."""
        h, w = self.hm.shape
        j = np.clip(((p[:, 0] - self.x0) / self.cell).astype(np.int64), 0, w - 1)
        i = np.clip(((p[:, 1] - self.y0) / self.cell).astype(np.int64), 0, h - 1)
        occ = np.zeros(len(p), np.float32)
        for r, m in self.levels:
            occ += np.clip((m[i, j] - p[:, 2]) / r, 0.0, 2.0)
        return 1.0 / (1.0 + 1.6 * occ)


def shade(albedo: np.ndarray, normal: np.ndarray, pos: np.ndarray, view: np.ndarray,
          ks: np.ndarray, shin: np.ndarray, trans: np.ndarray, sun_vis: np.ndarray,
          sky_vis: np.ndarray, light: Light) -> np.ndarray:
    """Linear radiance (n, 3): Lambert sun + translucency + sky + Blinn-Phong highlights.

    ``view`` (n, 3) unit vectors from the points to the camera.
    """
    s = light.sun_dir.astype(np.float32)
    ndl = normal @ s
    direct = np.clip(ndl, 0.0, None) * sun_vis
    back = np.clip(-ndl, 0.0, None) * sun_vis * trans + 0.25 * trans * (1 - sun_vis)
    h = view + s
    h /= np.linalg.norm(h, axis=1, keepdims=True)
    ndh = np.clip(np.sum(normal * h, axis=1), 0.0, 1.0)
    spec = ks * ndh ** shin * (shin + 2) / 8.0 * direct
    skyterm = sky_vis * (0.55 + 0.45 * np.clip(normal[:, 2], 0, 1))
    rad = albedo * (direct[:, None] * light.sun_rgb + skyterm[:, None] * light.sky_rgb +
                    (back[:, None] * light.sun_rgb) * albedo * 2.5)
    env = ks * sky_vis * 0.5 * smoothstep(0.02, 0.035, ks)
    rad += spec[:, None] * light.sun_rgb + env[:, None] * light.sky_rgb
    return rad.astype(np.float32)
