"""The ground surface: a bed of soil (clods, pebbles, moisture, wet patches, tyre ruts,
footprints) or of plastic mulch (wrinkles, dust, planting holes), as a height field with
albedo and gloss that pixels' rays meet."""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from .noise import Field2D, remap_points, smoothstep
from .surfels import mix, srgb

EXTENT = (-1.0, 1.0, 0.2, 2.1)
"""The world rectangle (x0, x1, y0, y1) in metres that fields cover."""

HOLE_CELL = 0.002
"""Grid cell of the planting-hole maps, m."""

SOILS = ((128, 104, 76), (112, 92, 70), (146, 122, 90), (96, 80, 62), (134, 114, 88),
         (118, 98, 72), (104, 96, 86))


@dataclass
class GroundSpec:
    """What the ground holds. Lengths in metres (vehicle frame).

    ``cover``: "soil", "plastic_black", "plastic_white" or "plastic_silver"; ``bed_x`` /
    ``bed_half`` the bed's centre and half width (furrows beyond); ``moisture`` 0-1 darkens;
    ``ruts`` (x, half width) tyre tracks along y; ``footprints`` (x, y, heading rad);
    ``wet`` (x, y, radius) dark wet patches; ``holes`` (x, y, radius) plastic planting holes.
    """

    cover: str = "soil"
    bed_x: float = 0.0
    bed_half: float = 0.8
    moisture: float = 0.3
    soil_rgb: tuple[int, int, int] = (128, 100, 78)
    ruts: list[tuple[float, float]] = field(default_factory=list)
    footprints: list[tuple[float, float, float]] = field(default_factory=list)
    wet: list[tuple[float, float, float]] = field(default_factory=list)
    holes: list[tuple[float, float, float]] = field(default_factory=list)
    dust: float = 0.3


class Ground:
    """Height (m), albedo (linear), specular strength and exponent of the ground at (x, y)."""

    def __init__(self, spec: GroundSpec, rng: np.random.Generator) -> None:
        self.spec = spec
        e = EXTENT
        self.clod = Field2D(rng, e, 0.02, 3, 0.55)
        self.fine = Field2D(rng, e, 0.004, 2, 0.6, cubic=False)
        self.tone = Field2D(rng, e, 0.12, 3, 0.5)
        self.grit = Field2D(rng, e, 0.0025, 1, cubic=False)
        self.wrinkle = Field2D(rng, (e[0] * 2, e[1] * 2, e[2], e[3]), 0.2, 2, 0.3)
        self.dustf = Field2D(rng, e, 0.05, 3, 0.55)
        self.edge = Field2D(rng, e, 0.01, 2, 0.5)
        self.soil = srgb(*spec.soil_rgb) * (1.0 - 0.35 * spec.moisture)
        self.plastic = spec.cover.startswith("plastic")
        self._hole_maps()

    def _hole_maps(self) -> None:
        """Rasterise the planting holes (soft mask and distance to the nearest hole, m) on a
        2 mm grid over EXTENT, sampled later with bilinear interpolation."""
        x0, x1, y0, y1 = EXTENT
        c = HOLE_CELL
        w, h = int((x1 - x0) / c) + 2, int((y1 - y0) / c) + 2
        mask = np.zeros((h, w), np.float32)
        for hx, hy, hr in self.spec.holes:
            j0, j1 = int((hx - hr - 0.02 - x0) / c), int((hx + hr + 0.02 - x0) / c) + 1
            i0, i1 = int((hy - hr - 0.02 - y0) / c), int((hy + hr + 0.02 - y0) / c) + 1
            j0, i0 = max(j0, 0), max(i0, 0)
            j1, i1 = min(j1, w), min(i1, h)
            if j1 <= j0 or i1 <= i0:
                continue
            X, Y = np.meshgrid(x0 + c * np.arange(j0, j1), y0 + c * np.arange(i0, i1))
            d = np.hypot(X - hx, Y - hy) + 0.004 * self.edge(X, Y)
            mask[i0:i1, j0:j1] = np.maximum(mask[i0:i1, j0:j1],
                                            1.0 - smoothstep(hr - 0.002, hr + 0.002, d))
        self.hole_mask = mask
        outside = (mask < 0.5).astype(np.uint8)
        self.hole_dist = (cv2.distanceTransform(outside, cv2.DIST_L2, 5) * c).astype(np.float32)

    def _sample(self, grid: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        gx = (np.asarray(x) - EXTENT[0]) / HOLE_CELL
        gy = (np.asarray(y) - EXTENT[2]) / HOLE_CELL
        return remap_points(grid, gx, gy, False)

    # ------------------------------------------------------------------ geometry
    def _hole_mask(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        if not self.spec.holes:
            return np.zeros(np.shape(x), np.float32)
        return self._sample(self.hole_mask, x, y)

    def _bed(self, x: np.ndarray) -> np.ndarray:
        """Bed profile: 0 on the bed top, falling into the furrows (m)."""
        d = np.abs(x - self.spec.bed_x) - self.spec.bed_half
        return -0.12 * smoothstep(0.0, 0.15, d)

    def height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Ground height z (m) at (x, y)."""
        s = self.spec
        h = self._bed(x) + 0.004 * self.clod(x, y) + 0.0007 * self.fine(x, y)
        for rx, rw in s.ruts:
            d = np.abs(x - rx)
            inside = 1.0 - smoothstep(rw - 0.03, rw + 0.01, d)
            lug = (np.sin((y + 0.6 * np.abs(x - rx)) / 0.035 * np.pi) > 0.2) * 0.006
            h = h - inside * (0.025 + lug) + 0.008 * np.exp(-((d - rw - 0.02) / 0.02) ** 2)
        for fx, fy, fa in s.footprints:
            ca, sa = np.cos(fa), np.sin(fa)
            lx = (x - fx) * ca + (y - fy) * sa
            ly = -(x - fx) * sa + (y - fy) * ca
            sole = ((lx / 0.13) ** 2 + (ly / 0.05) ** 2 < 1.0) & (lx > -0.06)
            heel = ((lx + 0.095) / 0.04) ** 2 + (ly / 0.042) ** 2 < 1.0
            tread = (np.sin(lx / 0.012 * np.pi) > 0.0) * 0.003
            h = h - (sole | heel) * (0.008 + tread)
        if self.plastic:
            film = 0.003 * self.wrinkle(x * 2.0, y) + 0.0003 * self.fine(x, y)
            hole = self._hole_mask(x, y)
            h = np.where(self._bed(x) > -0.005, self._bed(x) + 0.006 + film, h) * (1 - hole) + \
                (h - 0.004) * hole
        return h.astype(np.float32)

    def normal(self, x: np.ndarray, y: np.ndarray, step: float = 0.0015) -> np.ndarray:
        """Unit normals (n, 3) of the height field by central differences (step m)."""
        hx = (self.height(x + step, y) - self.height(x - step, y)) / (2 * step)
        hy = (self.height(x, y + step) - self.height(x, y - step)) / (2 * step)
        n = np.stack((-hx, -hy, np.ones_like(hx)), -1)
        return (n / np.linalg.norm(n, axis=-1, keepdims=True)).astype(np.float32)

    # ------------------------------------------------------------------ appearance
    def appearance(self, x: np.ndarray, y: np.ndarray, z: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(albedo (n, 3) linear, specular strength (n,), Blinn exponent (n,)) at points."""
        s = self.spec
        tone = self.tone(x, y)
        grit = self.grit(x, y)
        c = self.soil[None, :] * (1.0 + 0.16 * tone + 0.06 * self.fine(x, y))[:, None]
        # pebbles and organic flecks
        peb = smoothstep(2.0, 2.6, grit)
        c = mix(c, srgb(176, 166, 150), 0.8 * peb)
        c = mix(c, self.soil * 0.45, 0.6 * smoothstep(2.0, 2.6, -grit))
        # clod tops dry lighter, hollows darker
        cl = self.clod(x, y)
        c = c * (1.0 + 0.08 * np.clip(cl, -1.5, 1.5))[:, None]
        ks = np.full(len(x), 0.01, np.float32)
        sh = np.full(len(x), 10.0, np.float32)
        wet = np.zeros(len(x), np.float32)
        for wx, wy, wr in s.wet:
            d = np.hypot(x - wx, y - wy) / wr + 0.35 * self.dustf(x, y)
            wet = np.maximum(wet, 1.0 - smoothstep(0.75, 1.0, d))
        for rx, rw in s.ruts:  # compacted, a bit darker and smoother
            inside = 1.0 - smoothstep(rw - 0.03, rw + 0.01, np.abs(x - rx))
            c = c * (1.0 - 0.12 * inside)[:, None]
            wet = np.maximum(wet, inside * 0.3 * s.moisture)
        c = c * (1.0 - 0.5 * wet)[:, None]
        ks = ks + 0.03 * wet
        sh = sh + 50.0 * wet
        furrow = smoothstep(-0.01, -0.08, self._bed(x))
        c = c * (1.0 - 0.15 * furrow)[:, None]
        if self.plastic:
            on = (self._bed(x) > -0.005) & (self._hole_mask(x, y) < 0.5)
            film = {"plastic_black": srgb(18, 18, 20), "plastic_white": srgb(226, 226, 220),
                    "plastic_silver": srgb(168, 170, 172)}[s.cover]
            dust = np.clip(s.dust * smoothstep(-1.2, 1.8, self.dustf(x, y)) +
                           0.35 * (1.0 - smoothstep(0.0, 0.04, self._hole_dist(x, y))), 0, 0.7)
            pc = mix(film, self.soil * 1.1, dust * (0.3 + 0.3 * smoothstep(0.0, 1.5, grit)))
            c = np.where(on[:, None], pc, c)
            gloss = {"plastic_black": (0.035, 30.0), "plastic_white": (0.04, 20.0),
                     "plastic_silver": (0.2, 25.0)}[s.cover]
            ks = np.where(on, gloss[0] * (1 - 0.5 * dust), ks)
            sh = np.where(on, gloss[1], sh)
        return c.astype(np.float32), ks.astype(np.float32), sh.astype(np.float32)

    def _hole_dist(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        if not self.spec.holes:
            return np.full(np.shape(x), 9.0, np.float32)
        return self._sample(self.hole_dist, x, y)
