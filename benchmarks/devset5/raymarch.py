"""Ray marching the layered height field: camera rays, sun rays and sky occlusion.

Occupancy of a cell column: below the soil height, and within [f - slack, t] of each leaf
layer, where ``slack`` is the march's vertical step, so a blade thinner than one step cannot
be stepped over. A ray that passes under a blade's floor goes on (overhangs: the soil or a
lower leaf under a neighbour's leaf edge is seen in oblique views and lit under it).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from .heightfield import Grid

_COLS = 1024
"""Samples are laid out as rows of this many for cv2.remap (whose maps must be < 32767)."""


def sample(img: np.ndarray, g: Grid, x: np.ndarray, y: np.ndarray, nearest: bool = False,
           border: float = 0.0) -> np.ndarray:
    """Values (n, channels) of a grid image at vehicle points (x, y) m (bilinear or nearest);
    ``border`` outside the grid."""
    n = len(x)
    m = (n + _COLS - 1) // _COLS * _COLS
    mx = np.full(m, -10.0, np.float32)
    my = np.full(m, -10.0, np.float32)
    mx[:n] = (x - g.x0) / g.res
    my[:n] = (y - g.y0) / g.res
    out = cv2.remap(img, mx.reshape(-1, _COLS), my.reshape(-1, _COLS),
                    cv2.INTER_NEAREST if nearest else cv2.INTER_LINEAR,
                    borderMode=cv2.BORDER_CONSTANT, borderValue=(border,) * 4)
    return out.reshape(m, -1)[:n]


def _occupied(z: np.ndarray, h4: np.ndarray, ground: np.ndarray, slack: float | np.ndarray
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per sample: inside leaf layer A, inside B, below the soil."""
    in_a = (z <= h4[:, 0]) & (z >= h4[:, 1] - slack)
    in_b = (z <= h4[:, 2]) & (z >= h4[:, 3] - slack)
    return in_a, in_b, z <= ground


def march_camera(origin: np.ndarray, dirs: np.ndarray, g: Grid, h4: np.ndarray,
                 soil: np.ndarray, z_hi: float, z_lo: float, dz: float = 0.0035
                 ) -> tuple[np.ndarray, np.ndarray]:
    """First surface along each ray ``dirs`` (n, 3, descending) from ``origin`` (3,) m.

    ``h4``: (ny, nx, 4) float32 grid of leaf layers' (tA, fA, tB, fB); ``soil``: (ny, nx)
    soil height. Returns the hit layer per ray (0 = A, 1 = B, 2 = soil) and the hit points
    (n, 3) m, refined by bisection to about dz / 32.
    """
    n = len(dirs)
    layer = np.full(n, 2, np.int8)
    pts = np.zeros((n, 3), np.float32)
    active = np.arange(n)
    k = 0
    inv = 1.0 / dirs[:, 2]
    while active.size:
        zk = z_hi - k * dz
        t = (zk - origin[2]) * inv[active]
        x = origin[0] + dirs[active, 0] * t
        y = origin[1] + dirs[active, 1] * t
        h4_s = sample(h4, g, x, y, border=-1.0)
        gr = sample(soil, g, x, y)[:, 0]
        in_a, in_b, in_g = _occupied(np.float32(zk), h4_s, gr, dz)
        hit = in_a | in_b | in_g | (zk < z_lo)
        if hit.any():
            idx = active[hit]
            lay = np.where(in_a[hit], 0, np.where(in_b[hit], 1, 2)).astype(np.int8)
            lo = np.full(idx.size, zk, np.float32)          # inside
            hi = np.full(idx.size, zk + dz, np.float32)     # outside
            for _ in range(5):
                mid = 0.5 * (lo + hi)
                tm = (mid - origin[2]) * inv[idx]
                xm = origin[0] + dirs[idx, 0] * tm
                ym = origin[1] + dirs[idx, 1] * tm
                hm = sample(h4, g, xm, ym, border=-1.0)
                gm = sample(soil, g, xm, ym)[:, 0]
                ia, ib, ig = _occupied(mid, hm, gm, dz)
                inside = np.where(lay == 0, ia, np.where(lay == 1, ib, ig))
                lo = np.where(inside, mid, lo)
                hi = np.where(inside, hi, mid)
            tz = (lo - origin[2]) * inv[idx]
            pts[idx, 0] = origin[0] + dirs[idx, 0] * tz
            pts[idx, 1] = origin[1] + dirs[idx, 1] * tz
            pts[idx, 2] = lo
            layer[idx] = lay
            active = active[~hit]
        k += 1
    return layer, pts


def march_sun(pts: np.ndarray, normals: np.ndarray, sun: np.ndarray, g: Grid,
              h4: np.ndarray, soil: np.ndarray, z_hi: float, max_step: float = 0.009
              ) -> np.ndarray:
    """Sun visibility (n,) 0/1 of surface points ``pts`` (n, 3) m with unit ``normals``
    toward the unit ``sun`` direction (3,), marching the height field until above ``z_hi``."""
    n = len(pts)
    vis = np.ones(n, np.float32)
    o = pts + 0.0015 * normals + 0.0015 * sun
    facing = (normals @ sun) > -0.3  # leaves wrap light a little past the terminator
    vis[~facing] = 0.0
    active = np.nonzero(facing)[0]
    t = np.float32(0.002)
    while active.size:
        step = min(max(0.002, 0.12 * float(t)), max_step / max(0.5, 2.0 * float(sun[2])))
        t = np.float32(t + step)
        p = o[active] + t * sun
        h4_s = sample(h4, g, p[:, 0], p[:, 1], border=-1.0)
        gr = sample(soil, g, p[:, 0], p[:, 1])[:, 0]
        in_a, in_b, in_g = _occupied(p[:, 2], h4_s, gr, step * sun[2])
        blocked = in_a | in_b | in_g
        vis[active[blocked]] = 0.0
        gone = blocked | (p[:, 2] > z_hi)
        outside = ((p[:, 0] < g.x0) | (p[:, 0] > g.x0 + g.nx * g.res)
                   | (p[:, 1] < g.y0) | (p[:, 1] > g.y0 + g.ny * g.res))
        active = active[~(gone | outside)]
    return vis


AO_DISTANCES = (0.004, 0.01, 0.022, 0.045, 0.09)
"""Horizon search distances for sky occlusion, m."""


def sky_visibility(pts: np.ndarray, g: Grid, top: np.ndarray, n_dirs: int = 8) -> np.ndarray:
    """Share of the (cosine-weighted) sky seen from ``pts`` (n, 3) m: per direction the
    highest horizon elevation over ``AO_DISTANCES`` of the top surface ``top`` (ny, nx),
    and darkening for points under an overhang."""
    z = pts[:, 2]
    total = np.zeros(len(pts), np.float32)
    for k in range(n_dirs):
        a = 2 * math.pi * (k + 0.5) / n_dirs
        ca, sa = math.cos(a), math.sin(a)
        best = np.zeros(len(pts), np.float32)
        for d in AO_DISTANCES:
            h = sample(top, g, pts[:, 0] + d * ca, pts[:, 1] + d * sa)[:, 0]
            best = np.maximum(best, (h - z) / d)
        sin2 = best * best / (1.0 + best * best)
        total += 1.0 - sin2
    vis = total / n_dirs
    over = sample(top, g, pts[:, 0], pts[:, 1])[:, 0] - z
    return vis * (1.0 - 0.85 * np.clip((over - 0.003) / 0.012, 0.0, 1.0))
