"""The soil: height (clods, crust, small stones) and albedo (moisture, stones, debris)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .heightfield import Grid, _normals
from .noise import fbm, value_noise


@dataclass(frozen=True)
class Soil:
    """Soil height (ny, nx) m and attributes (ny, nx, 6): nx, ny, R, G, B, specular."""

    height: np.ndarray
    attrs: np.ndarray


SOILS: tuple[tuple[float, float, float], ...] = (
    (0.17, 0.12, 0.08),   # brown loam
    (0.13, 0.10, 0.08),   # dark humus
    (0.22, 0.17, 0.12),   # dry sandy
    (0.15, 0.13, 0.11),   # greyish clay
)
"""Dry soil colours (linear RGB)."""


def make_soil(rng: np.random.Generator, g: Grid, wetness: float) -> Soil:
    """Soil over grid ``g``; ``wetness`` 0-1 darkens it (wet patches)."""
    shape = (g.ny, g.nx)
    mm = 0.001 / g.res  # cells per millimetre
    clods = fbm(rng, shape, 30 * mm, octaves=5, gain=0.55)
    fine = value_noise(rng, shape, 3 * mm)
    stones = value_noise(rng, shape, 4 * mm)
    stone_mask = np.clip((stones - 2.1) * 3.0, 0.0, 1.0)
    h = 0.0025 * clods + 0.0004 * fine + 0.002 * stone_mask
    h = h.astype(np.float32)
    base = np.asarray(SOILS[int(rng.integers(len(SOILS)))], np.float32)
    base = base * float(np.exp(rng.normal(0, 0.12)))
    moist = fbm(rng, shape, 120 * mm, octaves=3)
    dark = 1.0 - np.clip(wetness + 0.15 * moist, 0.0, 1.0) * 0.5
    tone = (1.0 + 0.12 * fine + 0.1 * clods) * dark
    col = base[None, None, :] * tone[..., None]
    col = col + (np.float32(0.32) - col) * (0.8 * stone_mask)[..., None]
    debris = np.clip((value_noise(rng, shape, 6 * mm) - 2.3) * 2.0, 0.0, 1.0)
    col = col * (1.0 - 0.5 * debris)[..., None]
    nx, ny = _normals(h, g.res)
    attrs = np.empty(shape + (6,), np.float32)
    attrs[..., 0], attrs[..., 1] = nx, ny
    attrs[..., 2:5] = col
    attrs[..., 5] = 0.01 + 0.05 * wetness
    return Soil(h, attrs)
