"""Procedural soil on the bed surface: a per-frame texture in ground coordinates (metres).

The texture holds albedo (linear RGB), micro relief height (m: clods, crumbs, cracks,
stones, straw) and wetness (0-1, glossy, darker), over the part of the ground the frame
sees, at ``RES`` metres per texel. Soil kinds: ``peat`` (dark, fibrous), ``sandy`` (light,
fine grains, pebbles), ``loam`` (crusted, cracked, clods), ``wet_clay`` (dark, smooth,
glossy puddles) and ``residue`` (loam strewn with straw and old leaves).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from .noise import lookup as _lookup
from .noise import sample

RES = 0.0017
"""Texel size, m."""

SOILS = ("peat", "sandy", "loam", "wet_clay", "residue")

_BASE = {"peat": (0.045, 0.028, 0.018), "sandy": (0.30, 0.23, 0.15),
         "loam": (0.16, 0.105, 0.065), "wet_clay": (0.09, 0.062, 0.042),
         "residue": (0.15, 0.10, 0.063)}


@dataclass
class SoilTexture:
    """Ground texture over [x0, x0 + w * RES] x [y0, y0 + h * RES] (metres)."""

    x0: float
    y0: float
    albedo: np.ndarray  # (h, w, 3) float32 linear
    height: np.ndarray  # (h, w) float32 m
    wet: np.ndarray  # (h, w) float32 0..1
    kind: str

    def coords(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Texel coordinates (float32) of ground points (m)."""
        return (((x - self.x0) / RES).astype(np.float32),
                ((y - self.y0) / RES).astype(np.float32))


def make_soil(rng: np.random.Generator, kind: str, bounds: tuple[float, float, float, float]
              ) -> SoilTexture:
    """A soil texture of ``kind`` covering ``bounds`` = (x0, x1, y0, y1), metres."""
    x0, x1, y0, y1 = bounds
    w = math.ceil((x1 - x0) / RES) + 2
    h = math.ceil((y1 - y0) / RES) + 2
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    gx = x0 + xx * RES
    gy = y0 + yy * RES
    ox, oy = rng.uniform(0, 1000, 2)
    gx2, gy2 = gx + ox, gy + oy

    def n(kind_: str, scale_m: float) -> np.ndarray:
        return sample(kind_, gx2, gy2, 4.0 / scale_m)

    base = np.asarray(_BASE[kind]) * np.exp(rng.normal(0, 0.12)) * np.exp(rng.normal(0, 0.05, 3))
    lo = n("fbm", 0.4)
    mid = n("fbm", 0.06)
    grain = n("fine", 0.004)
    wx, wy = gx2 + 0.004 * mid, gy2 + 0.004 * n("fbm", 0.05)  # warped, for irregular cells

    def cells(scale_m: float) -> tuple[np.ndarray, np.ndarray]:
        """Distance to the nearest cell border (m) and the cell's value, cells ~scale_m."""
        k = 30.0 / scale_m
        return (sample("cells", wx, wy, k) * (scale_m / 30.0), sample("cellval", wx, wy, k))

    height = 0.003 * lo + 0.0012 * mid + 0.0003 * grain
    tone = 1.0 + 0.12 * lo + 0.10 * mid + 0.10 * grain
    wet = np.zeros_like(lo)
    chroma = np.ones((h, w, 3), np.float32)
    if kind == "peat":
        fib = sample("fibre", gx2 * math.cos(0.7) - gy2 * math.sin(0.7),
                     gx2 * math.sin(0.7) + gy2 * math.cos(0.7), 4.0 / 0.03)
        tone += 0.18 * np.clip(fib - 1.2, 0, None) - 0.08 * np.clip(-fib - 1.0, 0, None)
        dc, cv = cells(0.008)
        crumb = np.clip(dc / 0.0015, 0, 1) ** 0.5
        height += 0.001 * fib + 0.0015 * crumb * (0.6 + 0.4 * cv)
        tone *= 0.8 + 0.25 * crumb + 0.1 * cv
        tone += 0.25 * np.clip(grain - 1.8, 0, None)
        wet = np.clip(0.5 * (0.3 - lo), 0, 0.35)
    elif kind == "sandy":
        speck = n("fine", 0.002)
        tone += 0.35 * np.clip(speck - 1.7, 0, None) - 0.3 * np.clip(-speck - 1.9, 0, None)
        ripple = sample("band", gx2, gy2 * 0.3, 4.0 / 0.05)
        dc, cv = cells(0.012)
        height = (0.0015 * lo + 0.0010 * ripple + 0.0004 * grain + 0.0008 * mid
                  + 0.0006 * np.clip(dc / 0.002, 0, 1))
        tone += 0.05 * ripple + 0.04 * cv
    elif kind in ("loam", "residue"):
        cloddy = rng.uniform(0.3, 1.0)
        dc, cv = cells(rng.uniform(0.018, 0.035))
        clod = np.clip(dc / 0.005, 0, 1) ** 0.6
        dc2, cv2_ = cells(0.007)
        crumb = np.clip(dc2 / 0.0015, 0, 1) ** 0.5
        height += cloddy * (0.004 * clod * (0.6 + 0.4 * cv) + 0.0012 * crumb)
        tone *= (1.0 + cloddy * (0.12 * clod * (1 + 0.5 * cv) - 0.1 + 0.05 * cv2_))
        dk, _ = cells(rng.uniform(0.12, 0.25))
        crack = np.exp(-(dk / rng.uniform(0.0007, 0.0018)) ** 2) * (1 - 0.6 * cloddy)
        height -= 0.004 * crack
        tone *= 1.0 - 0.6 * crack
        tone += 0.08 * np.clip(lo, 0, None)  # dry crust paler on the high parts
    else:  # wet clay
        dc, cv = cells(rng.uniform(0.03, 0.08))
        height = (cv2.GaussianBlur(height, (0, 0), 3) * 0.6
                  + rng.uniform(0.0, 0.0004) * np.clip(dc / 0.012, 0, 1) * (1 + 0.5 * mid))
        tone *= 1.0 + 0.06 * cv
        wet = np.clip(0.55 + 0.5 * (-lo - 0.2), 0.35, 1.0)
        puddle = np.clip((-lo - 0.7) * 2.0, 0, 1)
        wet = np.maximum(wet, puddle)
        height = height * (1 - puddle) - 0.002 * puddle
    albedo = base[None, None, :].astype(np.float32) * tone[..., None] * chroma
    albedo *= (1.0 - 0.5 * wet)[..., None]
    albedo = np.ascontiguousarray(albedo.astype(np.float32))
    height = np.ascontiguousarray(height.astype(np.float32))
    _decals(rng, kind, albedo, height, w, h)
    return SoilTexture(x0, y0, albedo, height, wet.astype(np.float32), kind)


def _decals(rng: np.random.Generator, kind: str, albedo: np.ndarray, height: np.ndarray,
            w: int, h: int) -> None:
    """Stones, straw and dead leaf fragments drawn into the texture in place."""
    area = w * h * RES * RES
    n_stone = {"peat": 3, "sandy": 60, "loam": 25, "wet_clay": 8, "residue": 20}[kind]
    for _ in range(rng.poisson(n_stone * area)):
        cx, cy = rng.uniform(0, w), rng.uniform(0, h)
        a = rng.uniform(0.0015, 0.009) / RES
        b = a * rng.uniform(0.5, 1.0)
        ang = rng.uniform(0, 180)
        col = np.array([0.30, 0.28, 0.25]) * np.exp(rng.normal(0, 0.25)) * np.exp(
            rng.normal(0, 0.06, 3))
        if rng.random() < 0.3:
            col = col * np.array([1.15, 0.95, 0.8])
        center = (round(cx * 4), round(cy * 4))
        axes = (max(1, round(a * 4)), max(1, round(b * 4)))
        cv2.ellipse(albedo, center, axes, ang, 0, 360, col.tolist(), -1, cv2.LINE_AA, 2)
        cv2.ellipse(height, center, axes, ang, 0, 360, float(a * RES * 0.6), -1, cv2.LINE_AA,
                    2)
    n_straw = {"peat": 15, "sandy": 8, "loam": 15, "wet_clay": 5, "residue": 160}[kind]
    for _ in range(rng.poisson(n_straw * area)):
        cx, cy = rng.uniform(0, w), rng.uniform(0, h)
        length = rng.uniform(0.01, 0.07) / RES
        ang = rng.uniform(0, np.pi)
        dx, dy = 0.5 * length * math.cos(ang), 0.5 * length * math.sin(ang)
        th = max(1, round(rng.uniform(0.0008, 0.0025) / RES))
        col = np.array([0.36, 0.30, 0.17]) * np.exp(rng.normal(0, 0.25))
        if rng.random() < 0.4:
            col = col * np.array([0.7, 0.62, 0.55])  # weathered, grey-brown
        p0 = (round((cx - dx) * 4), round((cy - dy) * 4))
        p1 = (round((cx + dx) * 4), round((cy + dy) * 4))
        cv2.line(albedo, p0, p1, col.tolist(), th, cv2.LINE_AA, 2)
        cv2.line(height, p0, p1, 0.0012, th, cv2.LINE_AA, 2)
    n_leaf = {"peat": 4, "sandy": 2, "loam": 5, "wet_clay": 3, "residue": 40}[kind]
    for _ in range(rng.poisson(n_leaf * area)):
        cx, cy = rng.uniform(0, w), rng.uniform(0, h)
        r = rng.uniform(0.008, 0.035) / RES
        k = int(rng.integers(5, 9))
        ang = np.sort(rng.uniform(0, 2 * np.pi, k))
        rr = r * rng.uniform(0.4, 1.0, k)
        pts = np.stack((cx + rr * np.cos(ang), cy + rr * np.sin(ang) * 0.6), 1)
        col = [np.array([0.10, 0.07, 0.035]), np.array([0.09, 0.10, 0.04]),
               np.array([0.16, 0.13, 0.07])][int(rng.integers(0, 3))] * np.exp(
                   rng.normal(0, 0.2))
        poly = np.round(pts * 4).astype(np.int32)
        cv2.fillPoly(albedo, [poly], col.tolist(), cv2.LINE_AA, 2)
        cv2.fillPoly(height, [poly], 0.0008, cv2.LINE_AA, 2)


def shade_inputs(soil: SoilTexture, gx: np.ndarray, gy: np.ndarray, sun: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Albedo (n, 3), unit normal (n, 3), wetness (n,) and micro-relief sun visibility
    (n,) (self-shadowing of clods, 0-1) at ground points ``gx``, ``gy`` (n,), metres, for
    the unit direction towards the sun ``sun`` (3,)."""
    tx, ty = soil.coords(gx, gy)
    alb = _lookup(soil.albedo, tx, ty)
    hgt = cv2.GaussianBlur(soil.height, (0, 0), 0.8)
    hx = cv2.Sobel(hgt, cv2.CV_32F, 1, 0, ksize=3) / (8 * RES)
    hy = cv2.Sobel(hgt, cv2.CV_32F, 0, 1, ksize=3) / (8 * RES)
    nx = -_lookup(hx, tx, ty)
    ny = -_lookup(hy, tx, ty)
    nrm = np.stack((nx, ny, np.ones_like(nx)), -1)
    nrm /= np.linalg.norm(nrm, axis=-1, keepdims=True)
    wet = _lookup(soil.wet, tx, ty)
    vis = np.ones_like(nx)
    horiz = math.hypot(sun[0], sun[1])
    if sun[2] > 0.02 and horiz > 1e-3:
        tan_el = sun[2] / horiz
        dx, dy = sun[0] / horiz, sun[1] / horiz
        excess = np.full_like(hgt, -1.0)
        for k in range(1, 9):
            d = k * 2.0  # texels
            m = np.float32([[1, 0, d * dx], [0, 1, d * dy]])
            shifted = cv2.warpAffine(hgt, m, (hgt.shape[1], hgt.shape[0]),
                                     flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                                     borderMode=cv2.BORDER_REFLECT)
            excess = np.maximum(excess, shifted - hgt - d * RES * tan_el)
        vtex = np.clip(1.0 - excess / 0.0006, 0, 1).astype(np.float32)
        vis = _lookup(vtex, tx, ty)
    return alb, nrm, wet, vis
