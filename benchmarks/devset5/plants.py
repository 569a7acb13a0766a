"""One plant -> its geometric elements (leaves, a ball dome, wrapper leaves on the ball).

Everything is in the vehicle frame (metres, x right, y forward, z up). A *leaf* is a blade
along a midrib from an attachment point, with a height profile (rising from the stem,
peaking, drooping to the tip), cupping across the blade, blistering and a frilled or lobed
margin. A *dome* is the solid tightly wrapped ball. A *shell* is a wrapper leaf lying on
the dome, with a raised margin, so that the ball shows the arcs of its leaves' edges.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .varieties import RGB, Variety


@dataclass(frozen=True)
class Leaf:
    """A leaf blade (m, rad; colours linear RGB)."""

    ox: float
    oy: float
    angle: float        # midrib direction, rad from +x
    length: float       # m
    width: float        # max width, m
    z0: float           # height at the attachment, m
    zpeak: float        # highest point of the midrib, m
    speak: float        # where along the midrib (0-1) the peak is
    ztip: float         # tip height, m
    cup: float          # margin rise across the blade / length
    smax: float         # where along the midrib the blade is widest (0-1)
    base: RGB
    tip: RGB
    tint: RGB
    tint_strength: float
    vein: float
    gloss: float
    pucker: float       # m
    frill: float
    frill_freq: float
    lobes: float
    n_lobes: float
    phase: float        # random phase for the margin and blister patterns


@dataclass(frozen=True)
class Dome:
    """The solid ball: an elliptic dome (m, rad)."""

    cx: float
    cy: float
    angle: float        # long axis direction, rad
    a: float            # semi-axis along ``angle``, m
    b: float            # other semi-axis, m
    h_top: float        # m
    h_base: float       # height at the rim, m
    exponent: float     # profile (1 - q^2)^exponent
    heart: RGB
    rim: RGB
    gloss: float


@dataclass(frozen=True)
class Shell:
    """A wrapper leaf on ``dome``: covers the dome on the side ``angle`` up to a margin arc."""

    dome: Dome
    angle: float        # side the leaf wraps from, rad
    reach: float        # how far past the dome centre the margin lies (fraction of radius)
    curve: float        # margin curvature (fraction of radius)
    lift: float         # height above the dome, m
    lip: float          # extra rise of the margin, m
    colour_shift: float  # 0 = dome colours, 1 = rim colour everywhere
    vein: float
    wave: float         # margin waviness, fraction of radius
    phase: float


Element = Leaf | Dome | Shell


@dataclass(frozen=True)
class Plant:
    """Truth of one plant (vehicle frame, metres)."""

    x: float            # head top (ball top or heart)
    y: float
    cx: float           # plant centre (stem)
    cy: float
    plant_r: float
    ball_r: float       # visible ball radius, m (young: 0.3 * plant_r)
    top_h: float
    variety: str
    young: bool


def _jit(rng: np.random.Generator, c: RGB, s: float = 0.08) -> RGB:
    """Colour ``c`` with a per-plant brightness and hue jitter of relative size ``s``."""
    k = float(np.exp(rng.normal(0.0, s)))
    return tuple(float(np.clip(ch * k * np.exp(rng.normal(0.0, s * 0.5)), 0.0, 0.95))
                 for ch in c)  # type: ignore[return-value]


def _u(rng: np.random.Generator, r: tuple[float, float]) -> float:
    return float(rng.uniform(r[0], r[1]))


def _leaf(rng: np.random.Generator, v: Variety, ox: float, oy: float, angle: float,
          length: float, z0: float, zpeak: float, speak: float, ztip: float,
          base: RGB, tip: RGB, width_scale: float = 1.0, lobes: float | None = None) -> Leaf:
    return Leaf(ox, oy, angle, length, length * _u(rng, v.leaf_width) * width_scale,
                z0, zpeak, speak, ztip, float(rng.uniform(0.02, 0.09)),
                float(rng.uniform(0.55, 0.7)), base, tip, v.tip_tint,
                v.tint_strength * float(rng.uniform(0.6, 1.2)), v.vein_strength, v.gloss,
                v.pucker * float(rng.uniform(0.6, 1.4)), v.frill, v.frill_freq,
                v.lobes if lobes is None else lobes, v.n_lobes, float(rng.uniform(0, 100)))


def mature_plant(rng: np.random.Generator, v: Variety, cx: float, cy: float, ball_r: float,
                 plant_r: float, heart: RGB | None = None, dense: bool = False
                 ) -> tuple[Plant, list[Element]]:
    """A mature plant of variety ``v`` centred at (cx, cy) m with a ball of radius ``ball_r``
    and leaves out to ``plant_r`` (m); ``heart`` overrides the ball's top colour; ``dense``
    adds a ring of long low leaves (closed canopies fill the gaps between plants)."""
    els: list[Element] = []
    base, tip = _jit(rng, v.leaf_base), _jit(rng, v.leaf_tip)
    heart_c = _jit(rng, heart if heart is not None else v.heart, 0.05)
    rim_c = _jit(rng, v.ball_rim, 0.05)
    h_top = ball_r * _u(rng, v.ball_height)
    lean = rng.normal(0.0, 0.2 * ball_r, 2)
    bx, by = cx + float(lean[0]), cy + float(lean[1])
    rot = float(rng.uniform(0, 2 * math.pi))
    # outer rings: ring 0 longest and lowest, ring 2 the collar around the ball
    rings = [(int(rng.integers(7, 10)), (0.85, 1.0), 0.38, 0.0),
             (int(rng.integers(6, 9)), (0.68, 0.84), 0.5, 0.02),
             (int(rng.integers(5, 7)), (0.0, 0.0), 0.62, 0.0)]
    if dense:
        rings.insert(0, (int(rng.integers(7, 10)), (1.0, 1.2), 0.3, -0.01))
    for k, (n, lr, zp, dz) in enumerate(rings):
        off = rot + k * 0.9
        for i in range(n):
            ang = off + 2 * math.pi * i / n + float(rng.normal(0, 0.18))
            collar = lr == (0.0, 0.0)
            if collar:
                if v.tight < 0.3:
                    continue
                length = ball_r * float(rng.uniform(1.25, 1.6))
                speak, ztip = 0.72, h_top * float(rng.uniform(0.3, 0.42))
            else:
                length = plant_r * _u(rng, lr)
                speak = min(0.65, 0.9 * ball_r / length)
                ztip = max(0.008, _u(rng, v.tip_height) + dz)
            zpeak = max(ztip + 0.01, h_top * zp * float(rng.uniform(0.85, 1.1)))
            els.append(_leaf(rng, v, cx, cy, ang, length, 0.01, zpeak, speak, ztip,
                             base, tip, width_scale=1.15 if collar else 1.0))
    if v.tight >= 0.3:
        aspect = _u(rng, v.ball_aspect)
        a, b = min(ball_r * math.sqrt(aspect), 0.16), ball_r / math.sqrt(aspect)
        dome = Dome(bx, by, rot, a, b, h_top, h_top * 0.4,
                    float(rng.uniform(0.35, 0.5)) if v.tight > 0.8 else 0.6,
                    heart_c, rim_c, v.gloss * 0.6)
        els.append(dome)
        n = int(rng.integers(v.shells[0], v.shells[1] + 1))
        elongated = aspect > 1.4
        for j in range(n):
            if elongated:
                side = rot + (math.pi / 2 if j % 2 else -math.pi / 2) + float(rng.normal(0, 0.25))
                reach = float(rng.uniform(-0.1, 0.35))
            else:
                side = float(rng.uniform(0, 2 * math.pi))
                reach = float(rng.uniform(-0.25, 0.45))
            els.append(Shell(dome, side, reach, float(rng.uniform(0.2, 0.9)),
                             0.0015 * (j + 1) * (1.0 + (1.0 - v.tight)),
                             v.shell_lip * float(rng.uniform(0.6, 1.3)),
                             0.5 * (j + 1) / n * float(rng.uniform(0.3, 1.0)), v.vein_strength,
                             0.06 * (1.0 - v.tight) + 0.02, float(rng.uniform(0, 100))))
        top = h_top + 0.0015 * n * (1.0 + (1.0 - v.tight))
    else:  # a loose heart of small upright leaves (oak leaf)
        n = int(rng.integers(11, 17))
        for i in range(n):
            ang = rot + i * 2.39996 + float(rng.normal(0, 0.1))
            frac = (i + 1) / n
            length = ball_r * (1.35 - 0.6 * frac) * float(rng.uniform(0.9, 1.1))
            zp = h_top * (0.8 + 0.2 * frac)
            els.append(_leaf(rng, v, bx, by, ang, length, zp * 0.95, zp, 0.12,
                             h_top * (0.35 + 0.25 * frac), heart_c, tip,
                             width_scale=0.9))
        top = h_top
    return Plant(bx, by, cx, cy, plant_r, ball_r, top, v.name, False), els


def young_plant(rng: np.random.Generator, v: Variety, cx: float, cy: float,
                plant_r: float) -> tuple[Plant, list[Element]]:
    """A rosette of radius ``plant_r`` (m) with a small heart and no ball."""
    els: list[Element] = []
    base = _jit(rng, tuple(min(0.9, c * 1.15) for c in v.leaf_base))  # type: ignore[arg-type]
    tip = _jit(rng, v.leaf_tip)
    heart = _jit(rng, tuple(0.5 * (a + b) for a, b in zip(v.heart, v.leaf_base,
                                                          strict=True)))  # type: ignore[arg-type]
    rot = float(rng.uniform(0, 2 * math.pi))
    n = int(rng.integers(4, 8))
    zpk = plant_r * float(rng.uniform(0.25, 0.45))
    for i in range(n):
        ang = rot + 2 * math.pi * i / n + float(rng.normal(0, 0.25))
        length = plant_r * float(rng.uniform(0.8, 1.0))
        els.append(_leaf(rng, v, cx, cy, ang, length, 0.004, zpk * float(rng.uniform(0.8, 1.1)),
                         0.4, float(rng.uniform(0.004, 0.012)), base, tip))
    h_heart = zpk * float(rng.uniform(1.3, 1.7))
    for i in range(int(rng.integers(3, 5))):
        ang = rot + 0.5 + i * 2.39996
        els.append(_leaf(rng, v, cx, cy, ang, plant_r * float(rng.uniform(0.3, 0.42)),
                         h_heart * 0.9, h_heart, 0.15, zpk * 0.9, heart, base, lobes=0.0))
    return Plant(cx, cy, cx, cy, plant_r, 0.3 * plant_r, h_heart, v.name, True), els


WEED: Variety = Variety(
    "weed", leaf_base=(0.05, 0.16, 0.03), leaf_tip=(0.04, 0.13, 0.025),
    tip_tint=(0.04, 0.13, 0.025), tint_strength=0.0, heart=(0.06, 0.18, 0.04),
    ball_rim=(0.05, 0.16, 0.03), vein_strength=0.2, gloss=0.03, pucker=0.0003,
    frill=0.05, frill_freq=4.0, lobes=0.0, n_lobes=0.0, leaf_width=(0.35, 0.6),
    ball_aspect=(1.0, 1.0), ball_height=(1.0, 1.0), plant_ratio=(1.0, 1.0), shells=(0, 0),
    shell_lip=0.0, tight=0.0, tip_height=(0.002, 0.006))
"""Small weeds on the soil (not truth)."""


def weed(rng: np.random.Generator, cx: float, cy: float) -> list[Element]:
    """A small weed rosette (2-5 narrow leaves, 1-3 cm) at (cx, cy) m."""
    n = int(rng.integers(2, 6))
    r = float(rng.uniform(0.01, 0.03))
    rot = float(rng.uniform(0, 2 * math.pi))
    return [_leaf(rng, WEED, cx, cy, rot + 2 * math.pi * i / n + float(rng.normal(0, 0.3)),
                  r * float(rng.uniform(0.7, 1.0)), 0.002, 0.006, 0.4, 0.003,
                  _jit(rng, WEED.leaf_base), WEED.leaf_tip) for i in range(n)]
