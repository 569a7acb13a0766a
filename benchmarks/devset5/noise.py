"""Smooth random fields (value noise, fBm) on regular grids, built with numpy and cv2.resize."""

from __future__ import annotations

import cv2
import numpy as np


def value_noise(rng: np.random.Generator, shape: tuple[int, int], cell_px: float) -> np.ndarray:
    """A smooth field of ``shape`` (rows, cols), zero mean, unit-ish std, whose features are
    about ``cell_px`` cells across (bicubic upsampling of a coarse random lattice)."""
    h, w = shape
    ch = max(2, int(np.ceil(h / max(cell_px, 1.0))) + 3)
    cw = max(2, int(np.ceil(w / max(cell_px, 1.0))) + 3)
    coarse = rng.standard_normal((ch, cw)).astype(np.float32)
    big = cv2.resize(coarse, (int(cw * cell_px), int(ch * cell_px)),
                     interpolation=cv2.INTER_CUBIC)
    oy = int(rng.integers(0, max(1, big.shape[0] - h)))
    ox = int(rng.integers(0, max(1, big.shape[1] - w)))
    out = big[oy:oy + h, ox:ox + w]
    if out.shape != (h, w):
        out = cv2.resize(out, (w, h), interpolation=cv2.INTER_LINEAR)
    return out


def fbm(rng: np.random.Generator, shape: tuple[int, int], cell_px: float, octaves: int = 4,
        gain: float = 0.5) -> np.ndarray:
    """Fractal sum of ``octaves`` value-noise fields, the first ``cell_px`` cells across, each
    next half as large and ``gain`` times as strong; normalised to unit std."""
    total = np.zeros(shape, np.float32)
    amp, cell = 1.0, cell_px
    for _ in range(octaves):
        total += amp * value_noise(rng, shape, cell)
        amp *= gain
        cell = max(1.0, cell / 2.0)
    s = float(total.std())
    return total / s if s > 0 else total
