"""Surfel splatting into the camera image with a depth buffer."""

from __future__ import annotations

import numpy as np

from lettuce_harvester.perception.camera_model import CameraModel, rotation_vehicle_to_camera

DEPTH_STEPS_PER_M = 50000
"""Depth-buffer quantisation: 0.02 mm steps."""


def project(cam: CameraModel, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vehicle-frame points (n, 3) m -> (u px, v px, depth m along the optical axis)."""
    r = rotation_vehicle_to_camera(cam.mounting).astype(np.float32)
    c = cam.position.astype(np.float32)
    dx, dy, dz = pos[:, 0] - c[0], pos[:, 1] - c[1], pos[:, 2] - c[2]
    xc = r[0, 0] * dx + r[0, 1] * dy + r[0, 2] * dz
    yc = r[1, 0] * dx + r[1, 1] * dy + r[1, 2] * dz
    zc = r[2, 0] * dx + r[2, 1] * dy + r[2, 2] * dz
    z = np.maximum(zc, 1e-4)
    k = cam.intrinsics
    return (np.float32(k.fx) * xc / z + np.float32(k.cx),
            np.float32(k.fy) * yc / z + np.float32(k.cy), zc)


def splat(cam: CameraModel, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Nearest surfel per pixel: each surfel covers the 2 x 2 pixel centres around it.

    Returns (index (H*W,) int64 of the surfel seen, -1 where none; depth (H*W,) m, inf where
    none), rows top to bottom.
    """
    w, h = cam.size
    if len(pos) == 0:
        return np.full(w * h, -1, np.int64), np.full(w * h, np.inf, np.float32)
    u, v, z = project(cam, pos)
    ok = (z > 0.05) & (u > -1.5) & (u < w + 0.5) & (v > -1.5) & (v < h + 0.5)
    sid = np.nonzero(ok)[0].astype(np.int64)
    i0 = np.floor(u[ok]).astype(np.int64)
    j0 = np.floor(v[ok]).astype(np.int64)
    key = (z[ok] * DEPTH_STEPS_PER_M).astype(np.int64) << 26 | sid
    buf = np.full(w * h, np.iinfo(np.int64).max, np.int64)
    for di in (0, 1):
        for dj in (0, 1):
            ii, jj = i0 + di, j0 + dj
            m = (ii >= 0) & (ii < w) & (jj >= 0) & (jj < h)
            np.minimum.at(buf, jj[m] * w + ii[m], key[m])
    empty = buf == np.iinfo(np.int64).max
    idx = np.where(empty, -1, buf & ((1 << 26) - 1))
    depth = np.where(empty, np.inf, (buf >> 26) / DEPTH_STEPS_PER_M).astype(np.float32)
    return idx, depth
