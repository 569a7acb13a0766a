"""Shapes on the ground from an oblique camera: undo the perspective foreshortening locally.

Looking down at an angle, a round ball on the ground appears as an ellipse, squeezed along
the viewing direction by the cosine of the angle between the ray and the vertical, and
smaller in the far part of the image. Near one blob the pixel -> ground map is close to linear
(its Jacobian J); J scaled to unit determinant (``shape_map``) maps the blob's pixel shape to
its ground shape up to a scale, so roundness and elongation can be judged on the ground.
"""

from __future__ import annotations

import math

import numpy as np

from .camera_model import CameraModel


def ground_jacobian(camera: CameraModel, u: float, v: float, plane_z: float) -> np.ndarray:
    """2x2 Jacobian d(x, y) / d(u, v) of the projection onto z = ``plane_z`` at pixel (u, v)
    (input-image pixels), metres per pixel; NaN where the ray misses the plane."""
    g = camera.pixel_to_ground(np.array([[u, v], [u + 1.0, v], [u, v + 1.0]]), plane_z)
    return np.column_stack((g[1] - g[0], g[2] - g[0]))


def shape_map(jac: np.ndarray) -> np.ndarray | None:
    """``jac`` scaled to |det| = 1 (a pure shape change), or None if degenerate."""
    det = float(abs(np.linalg.det(jac)))
    if not math.isfinite(det) or det <= 0.0:
        return None
    return jac / math.sqrt(det)


def anisotropy(jac: np.ndarray) -> float:
    """Ratio of the Jacobian's singular values (1 = the camera sees the ground undistorted)."""
    s = np.linalg.svd(jac, compute_uv=False)
    return float(s[0] / s[1]) if s[1] > 0 else float("inf")


def ground_elongation(mu20: float, mu11: float, mu02: float, a: np.ndarray) -> float:
    """Major / minor axis ratio of the second moments (pixel units) mapped by ``a``."""
    cov = a @ np.array([[mu20, mu11], [mu11, mu02]]) @ a.T
    lam = np.linalg.eigvalsh(cov)
    return math.sqrt(lam[1] / lam[0]) if lam[0] > 1e-12 else float("inf")


def ground_perimeter(points: np.ndarray, a: np.ndarray) -> float:
    """Perimeter of the closed polygon ``points`` (n, 2) after mapping by ``a``."""
    p = points.reshape(-1, 2).astype(float) @ a.T
    d = np.diff(np.vstack((p, p[:1])), axis=0)
    return float(np.sum(np.hypot(d[:, 0], d[:, 1])))
