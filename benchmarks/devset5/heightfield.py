"""The bed as a layered 2.5-D height field on a regular vehicle-frame grid.

Two leaf layers hold, per cell, the highest and the second highest leaf surface
(``A`` and ``B``): channels ``t`` (top height, m), ``f`` (floor: top minus the blade
thickness; -1 for the solid ball), ``nx``, ``ny`` (surface normal, ``nz`` is implied), RGB
albedo and specular albedo. Cells without a leaf have t = f = -1. A third layer is the soil
height with its own normal and albedo. Overlapping leaves of neighbouring plants end up in
these layers by height alone, so whichever lies on top is seen and casts the shadow.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .plants import Dome, Element, Leaf, Shell

EMPTY = -1.0
"""Height of a cell without a leaf, m."""

T, F, NX, NY, R, G, B, SPEC = range(8)
"""Channel indices of a leaf layer."""

LEAF_THICKNESS = 0.0025
"""Blade thickness used as a leaf layer's floor, m."""


@dataclass(frozen=True)
class Grid:
    """A vehicle-frame grid: cell (i, j) centre at (x0 + j * res, y0 + i * res), metres."""

    x0: float
    y0: float
    res: float
    ny: int
    nx: int

    def index_box(self, xmin: float, xmax: float, ymin: float, ymax: float
                  ) -> tuple[slice, slice] | None:
        """Row and column slices of the cells inside a box (m), or None when outside."""
        j0 = max(0, math.floor((xmin - self.x0) / self.res))
        j1 = min(self.nx, math.ceil((xmax - self.x0) / self.res) + 1)
        i0 = max(0, math.floor((ymin - self.y0) / self.res))
        i1 = min(self.ny, math.ceil((ymax - self.y0) / self.res) + 1)
        if j0 >= j1 or i0 >= i1:
            return None
        return slice(i0, i1), slice(j0, j1)

    def coords(self, rows: slice, cols: slice) -> tuple[np.ndarray, np.ndarray]:
        """Cell-centre x (1, n) and y (m, 1) arrays of a box, metres."""
        xs = self.x0 + self.res * np.arange(cols.start, cols.stop, dtype=np.float32)
        ys = self.y0 + self.res * np.arange(rows.start, rows.stop, dtype=np.float32)
        return xs[None, :], ys[:, None]


class Layers:
    """The two leaf layers (each (ny, nx, 8) float32) of a grid."""

    def __init__(self, grid: Grid, blister: np.ndarray | None = None) -> None:
        self.grid = grid
        self.blister = (np.zeros((grid.ny, grid.nx), np.float32) if blister is None
                        else blister)
        """A unit-std random field the blades' blistering follows (ny, nx)."""
        self.a = np.zeros((grid.ny, grid.nx, 8), np.float32)
        self.a[..., T] = EMPTY
        self.a[..., F] = EMPTY
        self.b = self.a.copy()

    def insert(self, rows: slice, cols: slice, mask: np.ndarray, attrs: np.ndarray) -> None:
        """Put a surface into the top-two layers of the box ``rows, cols``: ``attrs`` (k, 8)
        are the values of the ``mask``-ed cells (row-major order); where the surface is
        highest it becomes A and A moves down to B."""
        ri, ci = np.nonzero(mask)
        ri += rows.start
        ci += cols.start
        h = attrs[:, T]
        on_a = h > self.a[ri, ci, T]
        on_b = ~on_a & (h > self.b[ri, ci, T])
        ra, ca = ri[on_a], ci[on_a]
        self.b[ra, ca] = self.a[ra, ca]
        self.a[ra, ca] = attrs[on_a]
        self.b[ri[on_b], ci[on_b]] = attrs[on_b]

    def top(self, ground: np.ndarray) -> np.ndarray:
        """The highest surface of every cell (leaf or soil), m."""
        return np.maximum(np.maximum(self.a[..., T], self.b[..., T]), ground)


def _normals(z: np.ndarray, res: float) -> tuple[np.ndarray, np.ndarray]:
    """Horizontal normal components (nx, ny) of a height patch ``z`` (m) at spacing ``res``."""
    if z.shape[0] < 2 or z.shape[1] < 2:
        return np.zeros_like(z), np.zeros_like(z)
    gy, gx = np.gradient(z, res)
    inv = 1.0 / np.sqrt(1.0 + gx * gx + gy * gy)
    return -gx * inv, -gy * inv


def _pack(z: np.ndarray, f: np.ndarray, res: float, mask: np.ndarray, rgb: np.ndarray,
          spec: np.ndarray | float) -> np.ndarray:
    """Attributes (k, 8) of the ``mask``-ed cells of a patch with heights ``z`` and floors
    ``f`` (full patch, m; the normals need the neighbours); ``rgb`` (k, 3), ``spec`` (k,)."""
    nx, ny = _normals(z, res)
    out = np.empty((int(mask.sum()), 8), np.float32)
    out[:, T], out[:, F], out[:, NX], out[:, NY] = z[mask], f[mask], nx[mask], ny[mask]
    out[:, R:B + 1] = rgb
    out[:, SPEC] = spec
    return out


def _mix(c0: tuple[float, ...], c1: tuple[float, ...], t: np.ndarray) -> np.ndarray:
    a, b = np.asarray(c0, np.float32), np.asarray(c1, np.float32)
    return a + (b - a) * t[..., None]


def _smooth(e0: float, e1: float, x: np.ndarray) -> np.ndarray:
    t = np.clip((x - e0) / (e1 - e0), 0.0, 1.0)
    return t * t * (3 - 2 * t)


PALE_RIB = (0.45, 0.55, 0.30)
"""Midrib and vein colour the blade is mixed toward (linear RGB)."""

SHELL_RIB = (0.7, 0.76, 0.55)
"""Midrib and vein colour of the ball's wrapper leaves (linear RGB)."""


def draw_leaf(layers: Layers, leaf: Leaf) -> None:
    """Rasterise a leaf blade into ``layers``."""
    g = layers.grid
    ca, sa = math.cos(leaf.angle), math.sin(leaf.angle)
    hw_max = 0.5 * leaf.width * (1.0 + leaf.frill + 0.05)
    corners = np.array([[0, -hw_max], [0, hw_max], [leaf.length, -hw_max],
                        [leaf.length, hw_max]])
    cx = leaf.ox + corners[:, 0] * ca - corners[:, 1] * sa
    cy = leaf.oy + corners[:, 0] * sa + corners[:, 1] * ca
    box = g.index_box(cx.min(), cx.max(), cy.min(), cy.max())
    if box is None:
        return
    rows, cols = box
    x, y = g.coords(rows, cols)
    dx, dy = x - leaf.ox, y - leaf.oy
    u = dx * ca + dy * sa
    w = -dx * sa + dy * ca
    s = np.clip(u / leaf.length, 0.0, 1.0)
    ex = math.log(0.5) / math.log(leaf.smax)
    shape = np.clip(np.sin(math.pi * np.power(np.maximum(s, 1e-4), ex)), 0.0, 1.0) ** 0.8
    ph = leaf.phase
    frill = leaf.frill * (0.6 * np.sin(2 * math.pi * leaf.frill_freq * s + ph)
                          + 0.4 * np.sin(2 * math.pi * leaf.frill_freq * 2.3 * s + 1.7 * ph))
    lobes = leaf.lobes * (0.5 + 0.5 * np.cos(2 * math.pi * leaf.n_lobes * s + ph * 0.3)) \
        * _smooth(0.1, 0.3, s)
    hw = 0.5 * leaf.width * shape * (1.0 + frill) * (1.0 - lobes) + 1e-5
    aw = np.abs(w)
    rel = np.clip(aw / hw, 0.0, 1.5)
    inside = (u >= 0) & (u <= leaf.length) & (aw <= hw)
    if not inside.any():
        return
    # height: rise to the peak, droop to the tip; cupped margin; blisters; frilled margin
    sp = leaf.speak
    rise = leaf.z0 + (leaf.zpeak - leaf.z0) * np.sin(0.5 * math.pi * np.minimum(s / sp, 1.0))
    fall = leaf.ztip + (leaf.zpeak - leaf.ztip) * np.clip(np.cos(
        0.5 * math.pi * np.clip((s - sp) / (1.0 - sp), 0.0, 1.0)), 0.0, 1.0) ** 1.3
    z = np.where(s < sp, rise, fall)
    z = z + leaf.cup * leaf.length * 0.25 * rel * rel
    z = z + leaf.pucker * layers.blister[rows, cols] * (1 - 0.5 * s) * np.clip(1.3 - rel, 0, 1)
    z = z + leaf.frill * 0.006 * np.sin(2 * math.pi * leaf.frill_freq * 1.7 * s + ph) * rel ** 2
    z = z.astype(np.float32)
    # albedo: base to tip, margin tint, pale midrib and lateral veins (masked cells only)
    s, w, u, aw, rel = s[inside], w[inside], u[inside], aw[inside], rel[inside]
    col = _mix(leaf.base, leaf.tip, np.power(s, 0.8))
    if leaf.tint_strength > 0:
        tint = leaf.tint_strength * _smooth(0.35, 1.0, np.maximum(s, rel))
        col = col + (np.asarray(leaf.tint, np.float32) - col) * tint[..., None]
    rib = np.exp(-(w / (0.018 * leaf.width + 0.0008)) ** 2) * (1.0 - 0.6 * s)
    phase = (u - 0.9 * aw) / (0.09 * leaf.length + 0.004)
    veins = (0.5 + 0.5 * np.cos(2 * math.pi * phase)) ** 20 * np.clip(1.2 - rel, 0, 1) \
        * _smooth(0.05, 0.2, s)
    pale = np.clip(leaf.vein * (rib + 0.45 * veins), 0.0, 0.9)
    col = col + (np.asarray(PALE_RIB, np.float32) - col) * pale[..., None]
    blotch = 1.0 + 0.07 * np.sin(u * 90.0 + ph) * np.sin(w * 70.0 - ph)
    col = col * blotch[..., None]
    spec = leaf.gloss * (1.0 + rib)
    layers.insert(rows, cols, inside, _pack(z, z - LEAF_THICKNESS, g.res, inside, col, spec))


def _dome_local(g: Grid, d: Dome, pad: float = 1.0
                ) -> tuple[slice, slice, np.ndarray, np.ndarray, np.ndarray] | None:
    r = max(d.a, d.b) * pad
    box = g.index_box(d.cx - r, d.cx + r, d.cy - r, d.cy + r)
    if box is None:
        return None
    rows, cols = box
    x, y = g.coords(rows, cols)
    ca, sa = math.cos(d.angle), math.sin(d.angle)
    dx, dy = x - d.cx, y - d.cy
    uu = (dx * ca + dy * sa) / d.a
    vv = (-dx * sa + dy * ca) / d.b
    q2 = uu * uu + vv * vv
    return rows, cols, dx, dy, q2


def _dome_z(d: Dome, q2: np.ndarray) -> np.ndarray:
    return (d.h_base + (d.h_top - d.h_base)
            * np.power(np.clip(1.0 - q2, 0.0, 1.0), d.exponent)).astype(np.float32)


def draw_dome(layers: Layers, d: Dome) -> None:
    """Rasterise the solid ball."""
    loc = _dome_local(layers.grid, d)
    if loc is None:
        return
    rows, cols, dx, dy, q2 = loc
    inside = q2 < 1.0
    z = _dome_z(d, q2) + 0.0003 * layers.blister[rows, cols]
    q = np.sqrt(q2[inside])
    col = _mix(d.heart, d.rim, np.clip(q, 0, 1) ** 1.4)
    ang = np.arctan2(np.broadcast_to(dy, q2.shape)[inside], np.broadcast_to(dx, q2.shape)[inside])
    rad = (0.5 + 0.5 * np.cos(ang * 9.0 + 3.0 * q)) ** 20 * 0.12 * q
    col = col * (1.0 + rad[..., None])
    layers.insert(rows, cols, inside, _pack(z, np.full_like(z, EMPTY), layers.grid.res,
                                            inside, col, d.gloss))


def draw_shell(layers: Layers, sh: Shell) -> None:
    """Rasterise a wrapper leaf lying on its dome, with a raised margin arc."""
    d = sh.dome
    loc = _dome_local(layers.grid, d)
    if loc is None:
        return
    rows, cols, dx, dy, q2 = loc
    rr = math.sqrt(d.a * d.b)
    ca, sa = math.cos(sh.angle), math.sin(sh.angle)
    p = (dx * ca + dy * sa) / rr
    qq = (-dx * sa + dy * ca) / rr
    edge = -sh.reach + sh.curve * qq * qq + sh.wave * np.sin(qq * 9.0 + sh.phase)
    dist = (p - edge) * rr
    inside = (q2 < 1.0) & (dist >= 0.0)
    if not inside.any():
        return
    z = _dome_z(d, q2) + sh.lift + sh.lip * np.exp(-np.maximum(dist, 0.0) / 0.004)
    z = (z + 0.0004 * layers.blister[rows, cols]).astype(np.float32)
    q, p, qq, dist = np.sqrt(q2[inside]), p[inside], qq[inside], dist[inside]
    col = _mix(d.heart, d.rim, np.clip(q, 0, 1) ** 1.3)
    col = col + (np.asarray(d.rim, np.float32) - col) * sh.colour_shift
    along = (1.0 - p) * rr
    across = np.abs(qq) * rr
    rib = np.exp(-(across / (0.02 * rr + 0.0012)) ** 2)
    veins = (0.5 + 0.5 * np.cos(2 * math.pi * (along - 0.9 * across) / (0.2 * rr)
                                + sh.phase)) ** 12 * np.clip(1.2 - across / rr, 0, 1)
    pale = np.clip(sh.vein * (0.4 * rib + 0.25 * veins), 0, 0.9)
    col = col + (np.asarray(SHELL_RIB, np.float32) - col) * pale[..., None]
    margin = 1.0 + 0.18 * np.exp(-np.maximum(dist, 0.0) / 0.003)  # paler, translucent edge
    col = col * margin[..., None]
    layers.insert(rows, cols, inside, _pack(z, z - LEAF_THICKNESS, layers.grid.res, inside,
                                            col, d.gloss))


def draw(layers: Layers, elements: list[Element]) -> None:
    """Rasterise every element (any order: the layers keep the two highest surfaces)."""
    for e in elements:
        if isinstance(e, Leaf):
            draw_leaf(layers, e)
        elif isinstance(e, Dome):
            draw_dome(layers, e)
        else:
            draw_shell(layers, e)
