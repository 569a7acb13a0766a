"""Truth of a frame: where each plant's head top falls in the image and how much of it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lettuce_harvester.perception.camera_model import CameraModel

from .plants import Plant


@dataclass(frozen=True)
class TruthHead:
    """One plant in the frame: image of its head top (px), ball radius (px), visible share of
    the plant disc (0-1), the head top in the vehicle frame (m), plant radius (m), head top
    height above the ground (m), variety and growth stage."""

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


_DISC = np.array([(x, y) for x in np.linspace(-1, 1, 25) for y in np.linspace(-1, 1, 25)
                  if x * x + y * y <= 1.0])
"""Unit-disc sample points for the visible fraction."""

_RING = np.column_stack((np.cos(np.linspace(0, 2 * np.pi, 16, endpoint=False)),
                         np.sin(np.linspace(0, 2 * np.pi, 16, endpoint=False))))


def truth_heads(camera: CameraModel, plants: list[Plant]) -> list[TruthHead]:
    """TruthHead of every plant whose disc (at 0.3 of its top height) touches the image."""
    w, h = camera.size
    out: list[TruthHead] = []
    for p in plants:
        disc = camera.ground_to_pixel(np.array([p.cx, p.cy]) + p.plant_r * _DISC,
                                      0.3 * p.top_h)
        inside = ((disc[:, 0] >= -0.5) & (disc[:, 0] <= w - 0.5)
                  & (disc[:, 1] >= -0.5) & (disc[:, 1] <= h - 0.5))
        frac = float(np.mean(inside))
        if frac <= 0.0:
            continue
        uv = camera.ground_to_pixel(np.array([[p.x, p.y]]), p.top_h)[0]
        if p.young:
            z, r = 0.5 * p.top_h, p.plant_r
            scale = 0.3
        else:
            z, r = 0.6 * p.top_h, p.ball_r
            scale = 1.0
        centre = camera.ground_to_pixel(np.array([[p.x, p.y]]), z)[0]
        rim = camera.ground_to_pixel(np.array([p.x, p.y]) + r * _RING, z)
        radius = scale * float(np.mean(np.linalg.norm(rim - centre, axis=1)))
        out.append(TruthHead(float(uv[0]), float(uv[1]), radius, frac, p.x, p.y, p.plant_r,
                             p.top_h, p.variety, p.young))
    return out
