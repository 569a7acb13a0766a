"""Lettuce plants as surfels: outer leaves, wrapper leaves and the compact head ("ball"), or a
young rosette with a heart of small upright leaves. Colours are linear reflectance."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .geometry import LeafShape, cap, periodic_noise, sheet
from .noise import smoothstep
from .surfels import LEAF, WAX, SurfelBuffer, mix, srgb

GOLDEN = np.pi * (3.0 - np.sqrt(5.0))


@dataclass(frozen=True)
class Variety:
    """Look of a lettuce variety: leaf body / base / margin colours (sRGB 0-255), how far the
    margin colour spreads (0-1), leaf ruffle and lobing, head colours and head elongation."""

    name: str
    body: tuple[int, int, int]
    base: tuple[int, int, int]
    margin: tuple[int, int, int]
    margin_spread: float
    ruffle: float
    ruffle_freq: float
    lobes: int
    lobe_depth: float
    ball_side: tuple[int, int, int]
    ball_top: tuple[int, int, int]
    elongation: float = 1.0
    waxy: bool = False


VARIETIES: dict[str, Variety] = {
    "butterhead": Variety("butterhead", (100, 146, 60), (196, 214, 150), (88, 140, 46), 0.2,
                          0.10, 3.0, 0, 0.0, (150, 190, 80), (178, 204, 104)),
    "iceberg": Variety("iceberg", (88, 138, 58), (200, 220, 160), (70, 128, 44), 0.3, 0.18,
                       4.0, 0, 0.0, (168, 202, 112), (196, 216, 138), waxy=True),
    "romaine": Variety("romaine", (62, 122, 42), (190, 210, 150), (54, 108, 38), 0.2, 0.08,
                       3.0, 0, 0.0, (110, 160, 64), (140, 180, 80), elongation=1.6),
    "green_batavia": Variety("green_batavia", (106, 150, 62), (196, 214, 150),
                             (92, 148, 50), 0.3, 0.16, 4.0, 0, 0.0, (150, 188, 84),
                             (176, 204, 108)),
    "red_oak": Variety("red_oak", (104, 128, 50), (176, 196, 120), (118, 48, 44), 0.65, 0.06,
                       3.0, 4, 0.35, (124, 126, 58), (128, 104, 60)),
    "lollo_rosso": Variety("lollo_rosso", (120, 150, 62), (190, 205, 130), (108, 30, 46),
                           0.8, 0.2, 6.0, 0, 0.0, (148, 136, 72), (134, 96, 64)),
    "red_batavia": Variety("red_batavia", (100, 136, 56), (188, 204, 140), (132, 78, 52),
                           0.55, 0.16, 5.0, 0, 0.0, (146, 160, 78), (150, 124, 70)),
}

GREEN_VARIETIES = ("butterhead", "iceberg", "romaine", "green_batavia")
RED_VARIETIES = ("red_oak", "lollo_rosso", "red_batavia")


@dataclass
class PlantResult:
    """Where a plant's head top ended up (vehicle frame, m) and its head radius (m)."""

    x: float
    y: float
    top_z: float
    ball_radius: float


def _leaf_colour(var: Variety, s: np.ndarray, t: np.ndarray, rng: np.random.Generator,
                 tone: float, young: bool) -> np.ndarray:
    """Albedo of leaf surfels at parameters (s, t): pale base, green body, veins, margins."""
    body = srgb(*var.body) * tone
    c = mix(srgb(*var.base), body, smoothstep(0.0, 0.3, s))
    at = np.abs(t)
    midrib = np.exp(-(at / (0.05 + 0.06 * (1 - s))) ** 2) * (1 - smoothstep(0.7, 1.0, s))
    lat = np.cos(np.pi * (s * 7.0 - at * 1.1))
    lat *= lat
    lat *= lat
    lat *= lat
    lat = lat * lat * lat * (at > 0.08) * 0.22  # cos^24
    c = mix(c, srgb(*var.base), np.clip(0.7 * midrib + lat * (1 - s), 0, 1))
    spread = var.margin_spread * (0.5 if young else 1.0)
    if spread > 0:
        wm = smoothstep(1.0 - spread, 1.05, 0.55 * at + 0.6 * s) * min(1.0, 2 * spread)
        c = mix(c, srgb(*var.margin), np.clip(wm, 0, 1))
    ph = rng.uniform(0, 6.3, 3)
    blot = 1.0 + 0.08 * np.sin(9 * s + ph[0]) * np.sin(7 * t + ph[1]) + \
        0.06 * rng.standard_normal(s.shape).astype(np.float32)
    return (c * blot[:, None]).astype(np.float32)


def _add_leaf(buf: SurfelBuffer, rng: np.random.Generator, var: Variety, base: np.ndarray,
              az: float, shape: LeafShape, spacing: float, tone: float, young: bool,
              floor_z: float) -> None:
    p, n, s, t = sheet(base, az, shape, spacing, rng, floor_z)
    buf.add(p, n, _leaf_colour(var, s, t, rng, tone, young), WAX if var.waxy else LEAF)


def young_rosette(buf: SurfelBuffer, rng: np.random.Generator, x: float, y: float, z0: float,
                  radius: float, variety: str, spacing: float) -> PlantResult:
    """A rosette without a head, ``radius`` m across-half; the heart is the truth point."""
    var = VARIETIES[variety]
    n = int(rng.integers(6, 12))
    az0 = rng.uniform(0, 2 * np.pi)
    for i in range(n):
        f = 1.0 - 0.5 * i / n
        L = radius * f * rng.uniform(0.9, 1.15) / 0.85
        sh = LeafShape(L, L * rng.uniform(0.27, 0.38), elev=rng.uniform(0.55, 0.95),
                       droop=rng.uniform(0.6, 1.1), cup=rng.uniform(-4, 12),
                       ruffle=var.ruffle * 0.6 + 0.08, ruffle_freq=var.ruffle_freq * 0.6 + 2,
                       lobes=var.lobes, lobe_depth=var.lobe_depth * 0.7,
                       a=rng.uniform(1.1, 1.6), b=0.45, petiole=0.1, roll=rng.normal(0, 0.2),
                       curl=rng.normal(0, 0.3), crinkle=L * 0.01, crinkle_cell=0.008)
        _add_leaf(buf, rng, var, np.array([x, y, z0 + 0.003]), az0 + i * GOLDEN, sh, spacing,
                  rng.uniform(1.0, 1.2), True, z0)
    top = z0 + 0.004
    for i in range(int(rng.integers(3, 5))):
        L = radius * rng.uniform(0.22, 0.35)
        sh = LeafShape(L, L * 0.4, elev=rng.uniform(1.1, 1.4), droop=rng.uniform(0.3, 0.8),
                       cup=12.0, a=0.9, b=0.5)
        _add_leaf(buf, rng, var, np.array([x, y, z0 + 0.004]), az0 + 2.1 * i, sh, spacing,
                  1.25, True, z0)
        top = max(top, z0 + 0.004 + L * 0.8)
    return PlantResult(x, y, top, 0.3 * radius)


def mature_lettuce(buf: SurfelBuffer, rng: np.random.Generator, x: float, y: float, z0: float,
                   radius: float, ball_radius: float, variety: str, spacing: float,
                   pale: float = 0.0) -> PlantResult:
    """A mature plant ``radius`` m (outer leaf reach) with a head ``ball_radius`` m; ``pale``
    (0-1) blanches the head top to cream-yellow."""
    var = VARIETIES[variety]
    rb = ball_radius
    el = var.elongation
    hb = rb * rng.uniform(0.75, 0.95) * (1.5 if el > 1.2 else 1.0)
    bx, by = x + rng.normal(0, 0.006), y + rng.normal(0, 0.006)
    zc = z0 + 0.012 + hb * 0.8
    top = zc + hb
    az0 = rng.uniform(0, 2 * np.pi)
    # outer leaves, two whorls
    n_out = int(rng.integers(12, 20))
    for i in range(n_out):
        inner = i >= n_out * 0.55
        reach = radius * (rng.uniform(0.55, 0.8) if inner else rng.uniform(0.82, 1.02))
        L = reach / 0.82
        sh = LeafShape(L, L * rng.uniform(0.42, 0.6), elev=rng.uniform(0.55, 0.85) + 0.25 * inner,
                       droop=rng.uniform(0.9, 1.3), cup=rng.uniform(-3, 8),
                       ruffle=var.ruffle * rng.uniform(0.7, 1.2), ruffle_freq=var.ruffle_freq,
                       lobes=var.lobes, lobe_depth=var.lobe_depth, a=rng.uniform(0.9, 1.3),
                       b=rng.uniform(0.35, 0.55), petiole=0.1, roll=rng.normal(0, 0.2),
                       curl=rng.normal(0, 0.25), crinkle=L * rng.uniform(0.008, 0.02),
                       crinkle_cell=rng.uniform(0.01, 0.018))
        _add_leaf(buf, rng, var, np.array([x, y, z0 + 0.006]), az0 + i * GOLDEN, sh, spacing,
                  rng.uniform(0.85, 1.1), False, z0)
    # the head
    ph = np.linspace(0, 2 * np.pi, 96, endpoint=False)
    th = np.linspace(0, 1, 32)[:, None]
    nw = int(rng.integers(4, 7))
    wob = periodic_noise(rng, (32, 96), (3, 5))
    phase_off = rng.uniform(0, 1)

    def wraps(phi: np.ndarray, s_: np.ndarray, wob_: np.ndarray) -> np.ndarray:
        """Position (0-1) within the overlapping wrap leaf at azimuth phi, polar share s_."""
        return (nw * phi / (2 * np.pi) + 0.45 * s_ + 0.35 * np.sin(phi * 2 + 3 * s_) * 0.3
                + 0.25 * wob_ + phase_off) % 1.0

    saw = wraps(ph[None, :], th, wob)
    loose = 0.08 if variety in ("red_oak", "lollo_rosso") else 0.05
    bump = (1.0 + loose * saw + 0.035 * periodic_noise(rng, saw.shape, (4, 7)) +
            0.012 * periodic_noise(rng, saw.shape, (10, 20))).astype(np.float32)
    p, n, s, t = cap(np.array([bx, by, zc]), rb * np.sqrt(el), rb / np.sqrt(el), hb, 1.95,
                     spacing, rng.uniform(0, np.pi), bump)
    side, topc = srgb(*var.ball_side), srgb(*var.ball_top)
    if pale > 0:
        topc = topc * (1 - pale) + srgb(232, 226, 168) * pale
        side = side * (1 - 0.5 * pale) + srgb(200, 214, 130) * 0.5 * pale
    col = mix(topc, side, smoothstep(0.05, 0.7, s))
    phi = (t + 1.0) * np.pi
    vein = np.cos(phi * rng.integers(5, 9) + 4 * s) ** 40 * smoothstep(0.2, 0.5, s)
    wob_s = wob[np.clip(np.rint(s * 31).astype(int), 0, 31),
                np.rint(phi / (2 * np.pi) * 96).astype(int) % 96]
    fr = wraps(phi, s, wob_s)
    edge = (fr > 0.955).astype(np.float32)
    crev = (fr < 0.05).astype(np.float32)
    col = mix(col, srgb(220, 230, 190), 0.2 * vein + 0.35 * edge) * (1.0 - 0.3 * crev[:, None])
    col = col * (1.0 + 0.05 * rng.standard_normal(len(s)).astype(np.float32))[:, None]
    if var.margin_spread > 0.5:  # red heart: reddish wrap edges
        col = mix(col, srgb(*var.margin), 0.3 * edge + 0.2 * smoothstep(0.4, 0.9, s))
    buf.add(p, n, col, WAX)
    # wrapper leaves cupping the head
    for i in range(int(rng.integers(4, 7))):
        a = az0 + 1.3 + i * GOLDEN
        base = np.array([bx + 0.25 * rb * np.cos(a), by + 0.25 * rb * np.sin(a), z0 + 0.008])
        L = rb * rng.uniform(1.6, 2.1) * (1.3 if el > 1.2 else 1.0)
        sh = LeafShape(L, L * rng.uniform(0.45, 0.6), elev=rng.uniform(1.0, 1.2),
                       droop=rng.uniform(1.3, 1.8), cup=rng.uniform(6, 14),
                       ruffle=var.ruffle, ruffle_freq=var.ruffle_freq, lobes=var.lobes,
                       lobe_depth=var.lobe_depth * 0.6, a=1.2, b=0.4, petiole=0.05,
                       crinkle=0.002, crinkle_cell=0.012)
        _add_leaf(buf, rng, var, base, a, sh, spacing, rng.uniform(1.0, 1.2), False, z0)
    # the head's semi-axes are rb*sqrt(el) and rb/sqrt(el): their geometric mean is rb
    return PlantResult(float(bx), float(by), float(top), float(rb))
