"""Things that are not lettuce heads, as surfels: weeds, straw, dead leaves, residue, stones,
clods and drip tape. Each builder adds surfels and returns the ``Item`` records (kind,
vehicle-frame centre in metres, radius in metres) that become the frame's clutter list."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .geometry import LeafShape, lump, sheet, strip
from .noise import smoothstep
from .surfels import DRY, LEAF, STONE, TAPE, WAX, SurfelBuffer, mix, srgb

GOLDEN = np.pi * (3.0 - np.sqrt(5.0))


@dataclass(frozen=True)
class Item:
    """One clutter object: kind, centre (x, y, z) m in the vehicle frame, radius m."""

    kind: str
    x: float
    y: float
    z: float
    radius: float


def _speckle(rng: np.random.Generator, n: int, amount: float) -> np.ndarray:
    return (1.0 + amount * rng.standard_normal(n).astype(np.float32))[:, None]


def _veined(s: np.ndarray, t: np.ndarray, blade: np.ndarray, vein: np.ndarray,
            nv: float = 6.0, width: float = 0.06) -> np.ndarray:
    at = np.abs(t)
    mid = np.exp(-(at / width) ** 2)
    lat = np.cos(np.pi * (s * nv - at * 1.2)) ** 14 * (at > 0.05)
    return mix(blade, vein, np.clip(0.85 * mid + 0.6 * lat, 0, 1))


def broadleaf(buf: SurfelBuffer, rng: np.random.Generator, x: float, y: float, z0: float,
              radius: float, spacing: float, chlorosis: float = 1.0) -> list[Item]:
    """A broadleaf weed rosette (pigweed / mallow-like ovate leaves); ``chlorosis`` 0-1
    yellows the blade between green veins and adds necrotic spots."""
    n = int(rng.integers(4, 9))
    az0 = rng.uniform(0, 2 * np.pi)
    green, yellow = srgb(70, 122, 44), srgb(*rng.choice([(206, 196, 84), (190, 186, 70),
                                                          (214, 204, 110)]))
    for i in range(n):
        L = radius * rng.uniform(0.7, 1.1) / 0.8
        sh = LeafShape(L, L * rng.uniform(0.3, 0.42), elev=rng.uniform(0.35, 0.8),
                       droop=rng.uniform(0.5, 1.0), cup=rng.uniform(-5, 5), a=0.45, b=0.9,
                       petiole=rng.uniform(0.15, 0.3), roll=rng.normal(0, 0.25),
                       serration=0.05)
        p, nn, s, t = sheet(np.array([x, y, z0 + 0.002]), az0 + i * GOLDEN * 1.1, sh, spacing,
                            rng, z0)
        ch = np.clip(chlorosis * rng.uniform(0.6, 1.2) * (0.6 + 0.5 * s), 0, 1)
        blade = mix(green, yellow, ch)
        c = _veined(s, t, blade, green * 1.05, 5.0, 0.05)
        spots = (np.sin(s * 41 + rng.uniform(0, 6)) * np.sin(t * 17 + rng.uniform(0, 6))
                 > 0.93) & (rng.random(len(s)) < chlorosis)
        c[spots] = srgb(126, 86, 44)
        buf.add(p, nn, c * _speckle(rng, len(s), 0.06), LEAF)
    kind = "weed_chlorotic" if chlorosis > 0.3 else "weed_broadleaf"
    return [Item(kind, x, y, z0, radius)]


def fat_hen(buf: SurfelBuffer, rng: np.random.Generator, x: float, y: float, z0: float,
            radius: float, spacing: float) -> list[Item]:
    """Fat-hen / goosefoot: an upright stem with rhombic toothed pale grey-green leaves, the
    young top leaves mealy white."""
    height = radius * rng.uniform(0.8, 1.6)
    n = int(rng.integers(6, 13))
    grey, meal = srgb(112, 138, 100), srgb(170, 184, 164)
    lean = rng.normal(0, 0.01, 2)
    p, nn, _, _ = strip(np.array([x, y, z0]), np.array([x + lean[0], y + lean[1],
                                                        z0 + height]), 0.002, spacing)
    buf.add(p, nn, srgb(140, 150, 100), LEAF)
    for i in range(n):
        f = i / max(1, n - 1)
        L = radius * (1.0 - 0.65 * f) * rng.uniform(0.7, 1.0)
        sh = LeafShape(L, L * 0.42, elev=rng.uniform(0.2, 0.6), droop=rng.uniform(0.3, 0.9),
                       a=0.55, b=1.1, petiole=0.25, serration=0.12, cup=rng.uniform(-6, 4))
        base = np.array([x + lean[0] * f, y + lean[1] * f, z0 + height * (0.15 + 0.85 * f)])
        p, nn, s, t = sheet(base, i * 2.4 + rng.normal(0, 0.3), sh, spacing, rng, z0)
        m = np.clip(0.1 + 0.6 * f + 0.2 * (1 - s) + 0.1 * rng.standard_normal(len(s)), 0, 1)
        c = _veined(s, t, mix(grey, meal, m * 0.8), meal, 4.0, 0.05)
        buf.add(p, nn, c * _speckle(rng, len(s), 0.05), LEAF)
    return [Item("fat_hen", x, y, z0 + height, radius)]


def purslane(buf: SurfelBuffer, rng: np.random.Generator, x: float, y: float, z0: float,
             radius: float, spacing: float) -> list[Item]:
    """A purslane mat: prostrate reddish stems with clusters of small fleshy glossy leaves."""
    n = int(rng.integers(6, 12))
    leafc, stemc = srgb(82, 128, 44), srgb(150, 64, 52)
    for i in range(n):
        a = i * 2 * np.pi / n + rng.normal(0, 0.3)
        L = radius * rng.uniform(0.6, 1.0)
        end = np.array([x + L * np.cos(a), y + L * np.sin(a), z0 + 0.004])
        p, nn, _, _ = strip(np.array([x, y, z0 + 0.006]), end, 0.0018, spacing,
                            bend=rng.normal(0, 0.01))
        buf.add(p, nn, stemc, WAX)
        for _j in range(int(rng.integers(3, 7))):
            f = rng.uniform(0.25, 1.0)
            c = np.array([x, y, z0]) + f * (end - np.array([x, y, z0]))
            for k in range(int(rng.integers(2, 5))):
                ll = rng.uniform(0.008, 0.02)
                sh = LeafShape(ll, ll * 0.38, elev=rng.uniform(0.2, 0.6), droop=0.3, a=1.2,
                               b=0.45, cup=20.0)
                p, nn, s, _t = sheet(c + (0, 0, 0.004), a + rng.normal(0, 1.2) + k * 1.7, sh,
                                    spacing * 0.8, rng, z0)
                col = mix(leafc, stemc, 0.4 * (1 - s) ** 3) * _speckle(rng, len(s), 0.05)
                buf.add(p, nn, col, WAX)
    return [Item("purslane", x, y, z0, radius)]


def grass(buf: SurfelBuffer, rng: np.random.Generator, x: float, y: float, z0: float,
          radius: float, spacing: float) -> list[Item]:
    """A grass tuft: narrow tapering blades arching out of one crown, some with dry tips."""
    n = int(rng.integers(8, 26))
    g = srgb(*rng.choice([(84, 136, 50), (96, 142, 58), (74, 120, 48)]))
    dry = srgb(180, 168, 110)
    for _ in range(n):
        L = radius * rng.uniform(0.6, 1.4)
        sh = LeafShape(L, rng.uniform(0.0015, 0.003), elev=rng.uniform(0.8, 1.4),
                       droop=rng.uniform(0.8, 2.0), a=0.15, b=0.9,
                       curl=rng.normal(0, 0.4))
        base = np.array([x + rng.normal(0, 0.006), y + rng.normal(0, 0.006), z0])
        p, nn, s, _t = sheet(base, rng.uniform(0, 2 * np.pi), sh, spacing * 0.7, rng, z0)
        c = mix(g, dry, smoothstep(0.7, 1.0, s) * rng.uniform(0, 1)) * (0.85 + 0.3 * s)[:, None]
        buf.add(p, nn, c, LEAF)
    return [Item("grass", x, y, z0, radius)]


def clover(buf: SurfelBuffer, rng: np.random.Generator, x: float, y: float, z0: float,
           radius: float, spacing: float) -> list[Item]:
    """A clover patch: trifoliate leaves of round leaflets with a pale chevron."""
    n = int(np.clip(radius ** 2 * 2500 * rng.uniform(0.6, 1.2), 5, 45))
    g, pale = srgb(58, 108, 44), srgb(150, 182, 130)
    for _ in range(n):
        r = radius * np.sqrt(rng.random())
        a = rng.uniform(0, 2 * np.pi)
        c = np.array([x + r * np.cos(a), y + r * np.sin(a), z0 + rng.uniform(0.01, 0.05)])
        ll = rng.uniform(0.008, 0.016)
        rot = rng.uniform(0, 2 * np.pi)
        for k in range(3):
            sh = LeafShape(ll, ll * 0.5, elev=rng.uniform(-0.1, 0.3), droop=0.2, a=0.5, b=0.35,
                           cup=10.0)
            p, nn, s, t = sheet(c, rot + k * 2.09, sh, spacing * 0.8, rng, z0)
            chevron = np.abs(s - 0.45 - 0.35 * np.abs(t)) < 0.07
            col = mix(g, pale, 0.8 * chevron) * _speckle(rng, len(s), 0.05)
            buf.add(p, nn, col, LEAF)
    return [Item("clover", x, y, z0, radius)]


def thistle(buf: SurfelBuffer, rng: np.random.Generator, x: float, y: float, z0: float,
            radius: float, spacing: float) -> list[Item]:
    """A thistle rosette: flat, deeply lobed, spiny dark leaves with white midribs."""
    n = int(rng.integers(8, 15))
    g, white = srgb(60, 98, 46), srgb(206, 214, 196)
    az0 = rng.uniform(0, 2 * np.pi)
    for i in range(n):
        L = radius * rng.uniform(0.75, 1.05) * (1.0 - 0.3 * i / n)
        sh = LeafShape(L, L * 0.25, elev=rng.uniform(0.1, 0.35), droop=rng.uniform(0.1, 0.4),
                       lobes=int(rng.integers(4, 7)), lobe_depth=0.6, serration=0.25, a=0.6,
                       b=0.5, ruffle=0.3, ruffle_freq=5.0)
        p, nn, s, t = sheet(np.array([x, y, z0 + 0.002]), az0 + i * GOLDEN, sh, spacing, rng,
                            z0)
        c = _veined(s, t, g, white, 5.0, 0.07)
        c = mix(c, srgb(150, 168, 120), 0.6 * (np.abs(t) > 0.85))
        buf.add(p, nn, c * _speckle(rng, len(s), 0.05), WAX)
    return [Item("thistle", x, y, z0, radius)]


def seedling(buf: SurfelBuffer, rng: np.random.Generator, x: float, y: float, z0: float,
             radius: float, spacing: float) -> list[Item]:
    """A weed seedling: a pair of cotyledons, sometimes the first true leaves."""
    g = srgb(*rng.choice([(130, 176, 70), (110, 160, 60), (150, 180, 80)]))
    a = rng.uniform(0, np.pi)
    for k in range(2):
        sh = LeafShape(radius, radius * 0.4, elev=rng.uniform(0.2, 0.5), droop=0.3, a=0.7,
                       b=0.6, cup=15.0)
        p, nn, s, _ = sheet(np.array([x, y, z0 + 0.01]), a + np.pi * k, sh, spacing * 0.6, rng,
                            z0)
        buf.add(p, nn, g * _speckle(rng, len(s), 0.05), LEAF)
    if rng.random() < 0.5:
        for k in range(2):
            sh = LeafShape(radius * 0.8, radius * 0.35, elev=0.8, droop=0.5, a=0.5, b=0.8,
                           serration=0.1)
            p, nn, s, _t = sheet(np.array([x, y, z0 + 0.014]), a + np.pi / 2 + np.pi * k, sh,
                                spacing * 0.6, rng, z0)
            buf.add(p, nn, g * 0.8, LEAF)
    return [Item("seedling", x, y, z0, radius)]


def straw(buf: SurfelBuffer, rng: np.random.Generator, x: float, y: float, z0: float,
          radius: float, spacing: float) -> list[Item]:
    """One straw or dry grass stem lying on the ground (``radius`` = half its length)."""
    a = rng.uniform(0, 2 * np.pi)
    d = np.array([np.cos(a), np.sin(a), rng.normal(0, 0.03)]) * radius
    c = np.array([x, y, z0 + rng.uniform(0.001, 0.012)])
    hw = rng.uniform(0.0012, 0.0028)
    p, nn, s, t = strip(c - d, c + d, hw, spacing, sag=rng.normal(0, 0.003),
                        bend=rng.normal(0, 0.008), floor_z=z0)
    col = srgb(*rng.choice([(214, 186, 120), (196, 166, 104), (226, 204, 146),
                            (168, 152, 118), (186, 150, 92)]))
    node = (np.sin(s * 2 * radius / 0.03 * np.pi + rng.uniform(0, 6)) > 0.96)
    col = mix(col, col * 0.7, node * 1.0 + 0.2 * np.abs(t)) * _speckle(rng, len(s), 0.08)
    buf.add(p, nn, col, DRY)
    return [Item("straw", x, y, z0, radius)]


def straw_batch(buf: SurfelBuffer, rng: np.random.Generator, specs: np.ndarray,
                spacing: float) -> list[Item]:
    """Many straws / dry grass stems at once: ``specs`` (n, 4) rows of centre x, y, ground z
    and half length (m). Each is a round strip lying at a random heading, sagging slightly,
    a few mm above the ground or on other straws."""
    n = len(specs)
    nt = 3
    r = specs[:, 3]
    ns = int(np.ceil(2 * r.max() / spacing)) + 1
    a = rng.uniform(0, 2 * np.pi, n)
    d = np.stack((np.cos(a), np.sin(a), rng.normal(0, 0.03, n)), -1)
    side = np.stack((-np.sin(a), np.cos(a), np.zeros(n)), -1)
    hw = rng.uniform(0.0012, 0.0028, n)
    lift = rng.uniform(0.001, 0.012, n)
    sag = rng.normal(0, 0.003, n)
    bend = rng.normal(0, 0.008, n)
    sa = np.arange(ns) * spacing  # arc position along each straw
    S = sa[None, :, None] - r[:, None, None]  # (n, ns, 1) from -r .. (ns*sp - r)
    T = np.linspace(-1, 1, nt)[None, None, :]
    keep = np.broadcast_to((sa[None, :] <= 2 * r[:, None] + 1e-9)[..., None], (n, ns, nt))
    f = np.clip(S / r[:, None, None], -1, 1)
    arc = 1.0 - f * f
    up = np.sqrt(np.clip(1 - T * T, 0, 1))
    p = (specs[:, None, None, :3] + (0, 0, 1) * lift[:, None, None, None]
         + S[..., None] * d[:, None, None, :]
         + (T * hw[:, None, None] + bend[:, None, None] * arc)[..., None] * side[:, None, None]
         + ((-sag[:, None, None] * arc + up * hw[:, None, None])[..., None]
            * np.array([0.0, 0.0, 1.0])))
    p[..., 2] = np.maximum(p[..., 2], specs[:, None, None, 2] + 0.0005)
    nrm = side[:, None, None, :] * T[..., None] + np.array([0.0, 0.0, 1.0]) * up[..., None]
    nrm = np.broadcast_to(nrm, p.shape)
    palette = np.stack([srgb(*c) for c in ((214, 186, 120), (196, 166, 104), (226, 204, 146),
                                           (168, 152, 118), (186, 150, 92), (150, 136, 112))])
    base = palette[rng.integers(len(palette), size=n)] * rng.uniform(0.85, 1.1, (n, 1))
    node = np.sin(sa[None, :] / 0.03 * np.pi + rng.uniform(0, 6, (n, 1))) > 0.96
    shade = (1.0 - 0.3 * node)[..., None] * (1.0 - 0.15 * np.abs(T))
    col = base[:, None, None, :] * shade[..., None] * (
        1.0 + 0.08 * rng.standard_normal((n, ns, nt, 1)))
    buf.add(p[keep], nrm[keep], col[keep].astype(np.float32), DRY)
    return [Item("straw", float(x), float(y), float(z), float(rr)) for x, y, z, rr in specs]


def dead_leaf(buf: SurfelBuffer, rng: np.random.Generator, x: float, y: float, z0: float,
              radius: float, spacing: float) -> list[Item]:
    """A fallen lettuce leaf, dead: flat, crinkled, yellow-brown to dark brown, holed."""
    L = 2 * radius
    sh = LeafShape(L, L * rng.uniform(0.3, 0.45), elev=rng.uniform(-0.05, 0.15),
                   droop=rng.uniform(-0.1, 0.2), cup=rng.uniform(-10, 14), ruffle=0.1,
                   ruffle_freq=rng.uniform(2, 4), a=1.0, b=0.5, petiole=0.05,
                   roll=rng.normal(0, 0.3), curl=rng.normal(0, 0.5), crinkle=L * 0.03,
                   crinkle_cell=rng.uniform(0.008, 0.015))
    a = rng.uniform(0, 2 * np.pi)
    base = np.array([x - radius * np.cos(a), y - radius * np.sin(a), z0 + 0.002])
    p, nn, s, t = sheet(base, a, sh, spacing, rng, z0)
    tone = srgb(*rng.choice([(166, 122, 62), (132, 96, 52), (188, 160, 86), (112, 82, 48),
                             (170, 150, 70)]))
    c = _veined(s, t, tone, tone * 0.6, 6.0, 0.05)
    rot = 0.5 + 0.5 * np.sin(s * rng.uniform(8, 15) + t * 5 + rng.uniform(0, 6))
    c = mix(c, tone * 0.55, 0.5 * rot * rng.uniform(0.2, 1.0))
    keep = ~((np.sin(s * 23 + rng.uniform(0, 6)) * np.sin(t * 9 + rng.uniform(0, 6)) > 0.9)
             & (rng.random() < 0.7))
    buf.add(p[keep], nn[keep], (c * _speckle(rng, len(s), 0.07))[keep], DRY)
    return [Item("dead_leaf", x, y, z0, radius)]


def residue(buf: SurfelBuffer, rng: np.random.Generator, x: float, y: float, z0: float,
            radius: float, spacing: float) -> list[Item]:
    """Crop residue: a broken grey-brown stalk piece."""
    a = rng.uniform(0, 2 * np.pi)
    d = np.array([np.cos(a), np.sin(a), 0.0]) * radius
    c = np.array([x, y, z0 + 0.003])
    p, nn, s, t = strip(c - d, c + d, rng.uniform(0.003, 0.007), spacing,
                        bend=rng.normal(0, 0.01), floor_z=z0)
    col = srgb(*rng.choice([(150, 136, 112), (122, 108, 88), (170, 150, 116)]))
    col = mix(col, col * 0.6, 0.5 * (np.sin(s * 40 + t * 3) > 0.5)) * _speckle(rng, len(s), 0.1)
    buf.add(p, nn, col, DRY)
    return [Item("residue", x, y, z0, radius)]


def stone(buf: SurfelBuffer, rng: np.random.Generator, x: float, y: float, z0: float,
          radius: float, spacing: float) -> list[Item]:
    """A partly buried stone: rough flattened ellipsoid, grey / beige, speckled."""
    rz = radius * rng.uniform(0.25, 0.55)
    p, nn, s, t = lump(np.array([x, y, z0 - 0.15 * rz]), radius, radius * rng.uniform(0.6, 1.0),
                       rz, rng.uniform(0, np.pi), spacing * 0.8, rng, 0.1)
    col = srgb(*rng.choice([(136, 130, 122), (150, 138, 118), (100, 96, 90),
                            (160, 154, 144), (128, 110, 94)]))
    col = col * _speckle(rng, len(s), 0.16) * (1.0 + 0.15 * np.sin(s * 9 + t * 4))[:, None]
    col = col * (1.0 - 0.25 * smoothstep(0.6, 1.0, s))[:, None]
    buf.add(p, nn, col, STONE)
    return [Item("stone", x, y, z0, radius)]


def clod(buf: SurfelBuffer, rng: np.random.Generator, x: float, y: float, z0: float,
         radius: float, spacing: float, soil: np.ndarray | None = None) -> list[Item]:
    """A soil clod: a rough lump in (slightly lighter, drier) soil colour."""
    base = srgb(150, 122, 96) if soil is None else soil
    p, nn, s, _t = lump(np.array([x, y, z0 - 0.2 * radius]), radius,
                       radius * rng.uniform(0.6, 1.0), radius * rng.uniform(0.3, 0.6),
                       rng.uniform(0, np.pi), spacing, rng, 0.2)
    col = base * rng.uniform(0.85, 1.15) * _speckle(rng, len(s), 0.12)
    buf.add(p, nn, col, STONE)
    return [Item("clod", x, y, z0, radius)]


def drip_tape(buf: SurfelBuffer, rng: np.random.Generator, x: float, y0: float, y1: float,
              z_of: Callable[[np.ndarray, np.ndarray], np.ndarray],
              spacing: float) -> list[Item]:
    """A black drip tape lying along y from ``y0`` to ``y1`` near ``x`` (m), flattened, with
    a faint seam and soil dust; reported in 0.1 m pieces."""
    n = int((y1 - y0) / 0.05) + 2
    ys = np.linspace(y0, y1, n)
    xs = x + np.cumsum(rng.normal(0, 0.004, n))
    items = []
    for i in range(n - 1):
        z0 = float(z_of(np.array([xs[i]]), np.array([ys[i]]))[0])
        z1 = float(z_of(np.array([xs[i + 1]]), np.array([ys[i + 1]]))[0])
        p, nn, s, t = strip(np.array([xs[i], ys[i], z0 + 0.001]),
                            np.array([xs[i + 1], ys[i + 1], z1 + 0.001]), 0.008, spacing)
        nn = nn * (0.3, 0.3, 1.0)
        nn /= np.linalg.norm(nn, axis=1, keepdims=True)
        p[:, 2] -= 0.006 * (1 - np.abs(t) ** 2)  # flattened: a low arc, not a round tube
        col = mix(srgb(22, 22, 24), srgb(120, 100, 80), 0.3 * (rng.random(len(s)) < 0.15))
        col = mix(col, srgb(60, 60, 62), 1.0 * (np.abs(t) < 0.1))
        buf.add(p, nn, col, TAPE)
        if i % 2 == 0:
            items.append(Item("drip_tape", float(xs[i]), float(ys[i]), z0, 0.05))
    return items


BUILDERS: dict[str, Callable[..., list[Item]]] = {
    "weed_chlorotic": lambda *a: broadleaf(*a, chlorosis=1.0),
    "weed_broadleaf": lambda *a: broadleaf(*a, chlorosis=0.1),
    "fat_hen": fat_hen,
    "purslane": purslane,
    "grass": grass,
    "clover": clover,
    "thistle": thistle,
    "seedling": seedling,
    "straw": straw,
    "dead_leaf": dead_leaf,
    "residue": residue,
    "stone": stone,
    "clod": clod,
}
"""kind -> builder(buf, rng, x, y, z0, radius, spacing)."""
