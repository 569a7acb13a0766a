"""Tileable procedural noise textures and fast bilinear sampling (used by leaves and soil).

Textures are made once per process from a fixed seed (so renders are deterministic) by
filtering white noise in the Fourier domain, which makes them periodic: sampling at any
real coordinate wraps. Values are zero-mean and unit standard deviation.
"""

from __future__ import annotations

from functools import cache

import cv2
import numpy as np

SIZE = 512
"""Texture side, texels."""


@cache
def texture(kind: str) -> np.ndarray:
    """A (SIZE, SIZE) float32 periodic noise texture, zero mean, unit standard deviation.

    ``kind``: ``"fbm"`` (1/f amplitude, blobs at every scale), ``"band"`` (a band around 24
    cycles per tile: cell-like ridges whose zero crossings form a crack network),
    ``"fine"`` (white-ish, grain), ``"fibre"`` (stretched along the first axis, for peat
    and straw litter), ``"cells"`` (Voronoi cells about 30 texels across: distance to the
    nearest cell border, texels; not normalised) or ``"cellval"`` (a random value in
    [-1, 1] per cell of ``"cells"``).
    """
    if kind in ("cells", "cellval"):
        return _cells()[0 if kind == "cells" else 1]
    seeds = {"fbm": 11, "band": 23, "fine": 37, "fibre": 41}
    rng = np.random.default_rng(seeds[kind])
    white = rng.standard_normal((SIZE, SIZE))
    f = np.fft.fftfreq(SIZE) * SIZE
    fy, fx = np.meshgrid(f, f, indexing="ij")
    if kind == "fibre":
        fr = np.hypot(fx * 0.15, fy * 1.0)
    else:
        fr = np.hypot(fx, fy)
    fr[0, 0] = 1.0
    if kind in ("fbm", "fibre"):
        amp = fr ** -1.1
        amp[fr < 1.5] = 0.0
    elif kind == "band":
        amp = np.exp(-0.5 * ((fr - 24.0) / 7.0) ** 2)
    else:
        amp = np.exp(-0.5 * (fr / 140.0) ** 2)
    out = np.real(np.fft.ifft2(np.fft.fft2(white) * amp))
    out = (out - out.mean()) / out.std()
    return out.astype(np.float32)


@cache
def _cells() -> tuple[np.ndarray, np.ndarray]:
    """Periodic Voronoi cells: distance to the nearest border (texels) and a value per cell."""
    rng = np.random.default_rng(53)
    n = 300
    pts = rng.uniform(0, SIZE, (n, 2))
    big = np.full((3 * SIZE, 3 * SIZE), 255, np.uint8)
    for ox in range(3):
        for oy in range(3):
            q = (pts + [ox * SIZE, oy * SIZE]).astype(int)
            big[q[:, 1], q[:, 0]] = 0
    _, labels = cv2.distanceTransformWithLabels(big, cv2.DIST_L2, 5,
                                                labelType=cv2.DIST_LABEL_PIXEL)
    crop = labels[SIZE:2 * SIZE, SIZE:2 * SIZE]
    full = labels
    edge = np.zeros_like(full, np.uint8)
    edge[:, :-1] |= (full[:, :-1] != full[:, 1:]).astype(np.uint8)
    edge[:-1, :] |= (full[:-1, :] != full[1:, :]).astype(np.uint8)
    dist = cv2.distanceTransform((1 - edge) * 255, cv2.DIST_L2, 5)
    dist = dist[SIZE:2 * SIZE, SIZE:2 * SIZE].astype(np.float32)
    vals = rng.uniform(-1, 1, int(labels.max()) + 1)
    # the same seed point repeated in another tile must get the same value
    ys, xs = np.nonzero(big == 0)
    lab_at = labels[ys, xs]
    key = (np.round(xs) % SIZE) * SIZE + (np.round(ys) % SIZE)
    _, inv = np.unique(key, return_inverse=True)
    vals[lab_at] = rng.uniform(-1, 1, inv.max() + 1)[inv]
    return dist, vals[crop].astype(np.float32)


def sample(kind: str, x: np.ndarray, y: np.ndarray, scale: float = 1.0) -> np.ndarray:
    """Bilinear sample of ``texture(kind)`` at texel coordinates ``(x, y) * scale``.

    ``x`` and ``y`` are any-shaped arrays (same shape); the result has that shape, float32.
    Coordinates wrap (the texture is periodic), so any real value is valid.
    """
    tex = texture(kind)
    shape = np.shape(x)
    n = int(np.prod(shape))
    if n == 0:
        return np.zeros(shape, np.float32)
    cols = 1024
    rows = -(-n // cols)
    mx = np.zeros(rows * cols, np.float32)
    my = np.zeros(rows * cols, np.float32)
    mx[:n] = np.mod(np.asarray(x, np.float64).ravel() * scale, SIZE)
    my[:n] = np.mod(np.asarray(y, np.float64).ravel() * scale, SIZE)
    out = cv2.remap(tex, mx.reshape(rows, cols), my.reshape(rows, cols), cv2.INTER_LINEAR,
                    borderMode=cv2.BORDER_WRAP)
    return out.ravel()[:n].reshape(shape)


@cache
def _table() -> np.ndarray:
    rng = np.random.default_rng(5)
    t = rng.random(4096)
    k = np.exp(-0.5 * (np.arange(-6, 7) / 2.0) ** 2)
    t = np.convolve(np.concatenate((t[-6:], t, t[:6])), k / k.sum(), "valid")
    return (t - t.min()) / (t.max() - t.min())


def noise1d(x: np.ndarray) -> np.ndarray:
    """Smooth periodic 1-D noise in [0, 1] at ``x`` (about one feature per unit of ``x``)."""
    t = _table()
    xx = np.mod(np.asarray(x, np.float64) * 3.0, len(t))
    i = xx.astype(np.int64)
    f = xx - i
    return t[i] * (1 - f) + t[(i + 1) % len(t)] * f


def lookup(img: np.ndarray, tx: np.ndarray, ty: np.ndarray) -> np.ndarray:
    """Bilinear lookup of image ``img`` (h, w[, c]) at texel coordinates ``tx``, ``ty`` (any
    shape, float32; reflected at the edges): values of that shape (+ channels)."""
    shape = tx.shape
    n = tx.size
    cols = 1024
    rows = -(-n // cols)
    mx = np.zeros(rows * cols, np.float32)
    my = np.zeros(rows * cols, np.float32)
    mx[:n] = tx.ravel()
    my[:n] = ty.ravel()
    out = cv2.remap(img, mx.reshape(rows, cols), my.reshape(rows, cols), cv2.INTER_LINEAR,
                    borderMode=cv2.BORDER_REFLECT)
    if out.ndim == 3:
        return out.reshape(-1, out.shape[2])[:n].reshape(*shape, out.shape[2])
    return out.ravel()[:n].reshape(shape)
