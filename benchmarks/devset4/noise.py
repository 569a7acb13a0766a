"""Smooth random fields on the ground plane (value noise sampled with OpenCV's remap).

A field is a fixed grid of random numbers over a rectangle of the vehicle frame (metres), so
the same world point always reads the same value: the ground height that straw rests on and
the ground height a pixel's ray meets are one field.
"""

from __future__ import annotations

import cv2
import numpy as np

_COLS = 1024
"""Points are laid out in rows of this many for cv2.remap (which needs a 2-D map)."""


def remap_points(grid: np.ndarray, gx: np.ndarray, gy: np.ndarray, cubic: bool) -> np.ndarray:
    """Sample ``grid`` at fractional grid coordinates (any shape) -> same shape, float32."""
    shape = gx.shape
    n = gx.size
    rows = max(1, -(-n // _COLS))
    pad = rows * _COLS - n
    mx = np.pad(gx.reshape(-1).astype(np.float32), (0, pad)).reshape(rows, _COLS)
    my = np.pad(gy.reshape(-1).astype(np.float32), (0, pad)).reshape(rows, _COLS)
    interp = cv2.INTER_CUBIC if cubic else cv2.INTER_LINEAR
    out = np.empty((rows, _COLS), np.float32)
    # remap needs each dimension below SHRT_MAX: split tall maps into chunks
    step = 30000
    for r0 in range(0, rows, step):
        out[r0:r0 + step] = cv2.remap(grid, mx[r0:r0 + step], my[r0:r0 + step], interp,
                                      borderMode=cv2.BORDER_REFLECT)
    return out.reshape(-1)[:n].reshape(shape)


class Field2D:
    """Band-limited noise over ``[x0, x1] x [y0, y1]`` (metres) with feature size ``cell_m``.

    ``octaves`` finer layers (each half the cell, ``gain`` times the amplitude) are summed;
    values are roughly zero-mean with standard deviation about 1 (unitless).
    """

    def __init__(self, rng: np.random.Generator, extent: tuple[float, float, float, float],
                 cell_m: float, octaves: int = 1, gain: float = 0.5,
                 cubic: bool = True) -> None:
        self.x0, self.x1, self.y0, self.y1 = extent
        self.layers: list[tuple[float, float, np.ndarray]] = []
        self.cubic = cubic
        amp, total = 1.0, 0.0
        for o in range(octaves):
            c = cell_m / (2 ** o)
            nx = int((self.x1 - self.x0) / c) + 4
            ny = int((self.y1 - self.y0) / c) + 4
            grid = rng.standard_normal((ny, nx), dtype=np.float32)
            self.layers.append((c, amp, grid))
            total += amp * amp
            amp *= gain
        self.norm = 1.0 / np.sqrt(total) * 1.6  # cubic value noise has std ~0.6 of its grid

    def __call__(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Field value at points (x, y) metres (any matching shapes), float32."""
        out = np.zeros(np.shape(x), np.float32)
        for c, amp, grid in self.layers:
            gx = (np.asarray(x) - self.x0) / c + 1.0
            gy = (np.asarray(y) - self.y0) / c + 1.0
            out += amp * remap_points(grid, gx, gy, self.cubic)
        return out * np.float32(self.norm)


def smoothstep(e0: float, e1: float, x: np.ndarray) -> np.ndarray:
    """Hermite step from 0 at ``e0`` to 1 at ``e1``."""
    t = np.clip((x - e0) / (e1 - e0), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)
