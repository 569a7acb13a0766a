"""Lettuce plants and weeds as 3-D meshes of leaf surfaces (metres, vehicle frame, z up).

Every leaf is a vertex grid over (s, t): s runs along the midrib from the base (0) to the
tip (1), t across the blade from one margin (-1) to the other (+1).

* Rosette (frame) leaves: the midrib is a planar curve rising at ``a0`` from the stem and
  bending by ``curl`` towards the tip; the blade is swept across it with a width envelope,
  cupped (margins raised), rolled about the midrib and ruffled along the margin.
* Wrapper leaves of the compact head: bands on an ellipsoid around great circles through
  its pole, from below the equator to near or past the top, so the ball is layers of
  overlapping cupped leaves whose tips meet at the top, not a smooth dome. Inner layers are
  smaller and paler.
* Outline detail (oak-leaf lobes, teeth, ragged margins) is cut per pixel by ``cut``.

``Leaves`` holds per-leaf appearance (colours, veins, crinkle, gloss, translucency).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .noise import noise1d
from .raster import Mesh, grid_triangles

GOLDEN = math.radians(137.508)


@dataclass(frozen=True)
class Variety:
    """Shape and colour ranges of a lettuce type. Colours are linear reflectances (R, G, B);
    lengths in metres; angles in degrees."""

    name: str
    frame: tuple[float, float, float]  # outer (frame) leaf colour
    wrap: tuple[float, float, float]  # outer wrapper leaf colour
    heart: tuple[float, float, float]  # innermost (blanched) leaf colour
    diam: tuple[float, float]  # mature plant diameter
    ball_frac: tuple[float, float]  # head radius / plant radius
    aspect: tuple[float, float]  # head height radius / head radius
    n_frame: tuple[int, int]
    frame_a0: tuple[float, float]
    frame_curl: tuple[float, float]
    frame_w: float  # blade half-width / leaf length
    frame_wa: float  # where along the leaf the blade is widest
    frame_q: float  # envelope exponent (small = blunt, round)
    cup: float  # margin lift / half-width
    ruffle: float  # margin ruffle amplitude / half-width
    ruffle_f: float  # ruffle waves per leaf
    lobe_n: float = 0.0
    lobe_d: float = 0.0
    serr: float = 0.0
    layers: tuple[int, int] = (3, 5)
    per_layer: tuple[int, int] = (3, 4)
    psi: tuple[float, float] = (45.0, 70.0)  # wrapper half-width angle
    theta1: tuple[float, float] = (-25.0, 25.0)  # where wrappers end (0 = the pole)
    flare: float = 0.05
    crinkle: float = 0.4
    gloss: float = 0.08
    shin: float = 40.0
    transl: float = 0.35
    midrib: float = 0.6  # midrib contrast
    bronze: float = 0.0  # probability of bronze leaf margins


VARIETIES: dict[str, Variety] = {
    "iceberg": Variety("iceberg", (0.050, 0.120, 0.028), (0.095, 0.205, 0.052),
                       (0.30, 0.38, 0.15), (0.22, 0.30), (0.42, 0.52), (0.80, 0.92),
                       (8, 12), (35, 60), (-95, -55), 0.50, 0.62, 0.45, 0.35, 0.10, 7.0,
                       layers=(4, 6), per_layer=(3, 4), psi=(55, 80), theta1=(-30, 15),
                       crinkle=0.65, gloss=0.13, shin=45, midrib=0.7),
    "cos": Variety("cos", (0.033, 0.092, 0.020), (0.048, 0.125, 0.030), (0.11, 0.22, 0.05),
                   (0.20, 0.30), (0.30, 0.38), (2.0, 2.6), (8, 12), (62, 78), (-75, -35),
                   0.22, 0.68, 0.55, 0.25, 0.06, 5.0, layers=(3, 5), per_layer=(3, 4),
                   psi=(35, 55), theta1=(-5, 25), flare=0.12, crinkle=0.35, gloss=0.09,
                   shin=35, midrib=0.85),
    "little_gem": Variety("little_gem", (0.040, 0.105, 0.024), (0.060, 0.150, 0.034),
                          (0.15, 0.26, 0.07), (0.12, 0.18), (0.40, 0.50), (1.5, 1.9),
                          (6, 9), (55, 72), (-70, -35), 0.28, 0.64, 0.5, 0.3, 0.05, 5.0,
                          layers=(3, 4), per_layer=(3, 4), psi=(40, 60), theta1=(-15, 15),
                          flare=0.08, crinkle=0.4, gloss=0.11, shin=40, midrib=0.75),
    "batavia": Variety("batavia", (0.072, 0.175, 0.030), (0.105, 0.235, 0.045),
                       (0.23, 0.34, 0.09), (0.22, 0.30), (0.38, 0.48), (0.85, 1.0),
                       (9, 13), (30, 55), (-90, -50), 0.48, 0.60, 0.45, 0.3, 0.32, 11.0,
                       serr=0.03, layers=(3, 5), per_layer=(3, 4), psi=(50, 75),
                       theta1=(-20, 25), flare=0.1, crinkle=0.7, gloss=0.07, shin=30,
                       midrib=0.6, bronze=0.35),
    "oak_green": Variety("oak_green", (0.068, 0.165, 0.030), (0.085, 0.200, 0.038),
                         (0.16, 0.29, 0.07), (0.18, 0.28), (0.20, 0.28), (0.9, 1.2),
                         (14, 22), (30, 60), (-70, -30), 0.34, 0.62, 0.5, 0.25, 0.08, 6.0,
                         lobe_n=3.5, lobe_d=0.55, layers=(2, 3), per_layer=(3, 5),
                         psi=(35, 55), theta1=(5, 35), flare=0.15, crinkle=0.3,
                         gloss=0.05, shin=25, midrib=0.55),
    "butterhead": Variety("butterhead", (0.080, 0.165, 0.050), (0.125, 0.245, 0.070),
                          (0.31, 0.39, 0.16), (0.18, 0.26), (0.36, 0.46), (0.75, 0.9),
                          (8, 12), (25, 50), (-80, -40), 0.52, 0.58, 0.4, 0.25, 0.05, 4.0,
                          layers=(3, 5), per_layer=(3, 4), psi=(55, 80), theta1=(-25, 20),
                          crinkle=0.15, gloss=0.035, shin=20, midrib=0.45),
}

LEAF_FIELDS = ("col_tip", "col_base", "midrib_w", "midrib_c", "vein_sp", "vein_c", "crinkle",
               "crinkle_l", "gloss", "shin", "transl", "lobe_n", "lobe_d", "lobe_ph",
               "serr_n", "serr_d", "ragged", "seed", "splash", "edge_col", "edge_w", "burn")


@dataclass
class Leaves:
    """Per-leaf appearance, one row per leaf (see ``LEAF_FIELDS``). Colours (k, 3) linear
    reflectance; ``midrib_w``, ``vein_sp``, ``crinkle_l`` in metres; the rest unitless."""

    data: dict[str, np.ndarray] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.data["seed"]) if self.data else 0

    @staticmethod
    def concat(parts: list[Leaves]) -> Leaves:
        """Rows of several tables, in order."""
        return Leaves({k: np.concatenate([p.data[k] for p in parts]) for k in LEAF_FIELDS})


@dataclass
class PlantInfo:
    """A generated lettuce plant (weeds are not plants here). Metres."""

    x: float  # stem position
    y: float
    hx: float  # top of the compact head (or the heart of a young rosette)
    hy: float
    top_z: float
    ball_r: float  # horizontal radius of the compact head; 0 for a ball-less rosette
    plant_r: float
    variety: str
    young: bool


def _env(s: np.ndarray, wa: np.ndarray, q: np.ndarray, petiole: np.ndarray) -> np.ndarray:
    """Blade half-width envelope in [0, 1] along s (widest at ``wa``), per leaf (L, ns)."""
    p = np.log(0.5) / np.log(np.clip(wa, 0.05, 0.95))
    e = np.sin(np.pi * np.clip(s[None, :], 1e-4, 1.0) ** p[:, None]).clip(0) ** q[:, None]
    pet = np.clip(s[None, :] / np.maximum(petiole[:, None], 1e-3), 0, 1)
    return e * (0.25 + 0.75 * pet * pet * (3 - 2 * pet))


def _finish(p: np.ndarray, ref: np.ndarray, s: np.ndarray, t: np.ndarray,
            along: np.ndarray, across: np.ndarray) -> Mesh:
    """Normals (oriented towards ``ref``), tangents and the grid's triangles."""
    dps = np.gradient(p, axis=1)
    dpt = np.gradient(p, axis=2)
    n = np.cross(dps, dpt)
    nn = np.linalg.norm(n, axis=-1, keepdims=True)
    n = np.where(nn > 1e-12, n / np.maximum(nn, 1e-12), ref)
    flip = np.sum(n * ref, axis=-1, keepdims=True) < 0
    n = np.where(flip, -n, n)
    tg = dps / np.maximum(np.linalg.norm(dps, axis=-1, keepdims=True), 1e-12)
    nl, ns, nt = p.shape[:3]
    tri, leaf = grid_triangles(nl, ns, nt)
    st = np.stack(np.broadcast_arrays(s[None, :, None], t[None, None, :]), -1)
    st = np.broadcast_to(st, (nl, ns, nt, 2))
    lm = np.stack((along, across), -1)
    return Mesh(p.reshape(-1, 3), n.reshape(-1, 3), tg.reshape(-1, 3), st.reshape(-1, 2),
                lm.reshape(-1, 2), tri, leaf)


def rosette_leaves(base: np.ndarray, phi: np.ndarray, length: np.ndarray, width: np.ndarray,
                   a0: np.ndarray, curl: np.ndarray, cup: np.ndarray, roll: np.ndarray,
                   ruffle: np.ndarray, ruffle_f: np.ndarray, wa: np.ndarray, q: np.ndarray,
                   petiole: np.ndarray, phase: np.ndarray, ns: int = 10, nt: int = 7) -> Mesh:
    """Leaves growing from ``base`` (L, 3) at azimuth ``phi`` (rad). ``length``, ``width``
    (blade half-width), ``cup`` and ``ruffle`` (margin displacements) in metres; ``a0``
    (rise at the base), ``curl`` (bend to the tip) and ``roll`` in radians."""
    s = np.linspace(0.0, 1.0, ns)
    t = np.linspace(-1.0, 1.0, nt)
    ang = a0[:, None] + curl[:, None] * s[None, :] ** 1.5
    ds = length[:, None] / (ns - 1)
    mid = 0.5 * (ang[:, 1:] + ang[:, :-1])
    r = np.concatenate((np.zeros((len(a0), 1)), np.cumsum(np.cos(mid) * ds, 1)), 1)
    z = np.concatenate((np.zeros((len(a0), 1)), np.cumsum(np.sin(mid) * ds, 1)), 1)
    er = np.stack((np.cos(phi), np.sin(phi), np.zeros_like(phi)), -1)[:, None, :]
    et = np.stack((-np.sin(phi), np.cos(phi), np.zeros_like(phi)), -1)[:, None, :]
    ez = np.array([0.0, 0.0, 1.0])
    ca, sa = np.cos(ang)[..., None], np.sin(ang)[..., None]
    nm = -sa * er + ca * ez
    cr, sr = np.cos(roll)[:, None, None], np.sin(roll)[:, None, None]
    across_v = cr * et + sr * nm
    nm2 = -sr * et + cr * nm
    env = _env(s, wa, q, petiole)
    w = width[:, None] * env  # (L, ns)
    mid_p = base[:, None, :] + r[..., None] * er + z[..., None] * ez  # (L, ns, 3)
    tt = t[None, None, :, None]
    side = np.sign(t)[None, None, :]
    wav = np.sin(2 * np.pi * (ruffle_f[:, None, None] * s[None, :, None]
                              + phase[:, None, None] + 0.31 * side))
    off = (cup[:, None, None] * env[..., None] * t[None, None, :] ** 2
           + ruffle[:, None, None] * env[..., None] * np.abs(t)[None, None, :] ** 3 * wav)
    p = (mid_p[:, :, None, :] + (tt * w[..., None, None]) * across_v[:, :, None, :]
         + off[..., None] * nm2[:, :, None, :])
    ref = np.broadcast_to(nm2[:, :, None, :], p.shape)
    along = np.broadcast_to((s[None, :] * length[:, None])[..., None], p.shape[:3])
    across = t[None, None, :] * w[..., None]
    return _finish(p, ref, s, t, along, across)


def wrapper_leaves(centre: np.ndarray, rad: np.ndarray, radz: np.ndarray, phi: np.ndarray,
                   theta0: np.ndarray, theta1: np.ndarray, psi: np.ndarray, lift: np.ndarray,
                   flare: np.ndarray, ruffle: np.ndarray, ruffle_f: np.ndarray,
                   phase: np.ndarray, ns: int = 11, nt: int = 9) -> Mesh:
    """Head leaves on ellipsoids (``centre`` (L, 3), horizontal radius ``rad``, vertical
    ``radz``, metres): bands around the great circle through the pole at azimuth ``phi``,
    from polar angle ``theta0`` (below the equator) to ``theta1`` (negative: past the
    pole), half-width angle ``psi`` (radians). ``lift`` raises the margins and ``flare``
    the tip off the ball (fractions of the radius)."""
    s = np.linspace(0.0, 1.0, ns)
    t = np.linspace(-1.0, 1.0, nt)
    th = theta0[:, None] + (theta1 - theta0)[:, None] * s[None, :]  # (L, ns)
    env = _env(s, np.full(len(phi), 0.5), np.full(len(phi), 0.45), np.full(len(phi), 0.05))
    ps = t[None, None, :] * psi[:, None, None] * env[..., None]  # (L, ns, nt)
    er = np.stack((np.cos(phi), np.sin(phi), np.zeros_like(phi)), -1)[:, None, None, :]
    et = np.stack((-np.sin(phi), np.cos(phi), np.zeros_like(phi)), -1)[:, None, None, :]
    ez = np.array([0.0, 0.0, 1.0])
    sth, cth = np.sin(th)[..., None, None], np.cos(th)[..., None, None]
    u = np.cos(ps)[..., None] * (sth * er + cth * ez) + np.sin(ps)[..., None] * et
    side = np.sign(t)[None, None, :]
    wav = np.sin(2 * np.pi * (ruffle_f[:, None, None] * s[None, :, None]
                              + phase[:, None, None] + 0.29 * side))
    tipf = np.clip((s - 0.72) / 0.28, 0, 1)
    rho = (1.0 + lift[:, None, None] * t[None, None, :] ** 2 * env[..., None]
           + flare[:, None, None] * (tipf * tipf)[None, :, None]
           + ruffle[:, None, None] * np.abs(t)[None, None, :] ** 3 * wav)
    scale = np.stack((rad, rad, radz), -1)[:, None, None, :]
    p = centre[:, None, None, :] + rho[..., None] * u * scale
    ref = p - centre[:, None, None, :]
    arc = np.abs(theta1 - theta0) * 0.5 * (rad + radz)
    along = np.broadcast_to((s[None, :] * arc[:, None])[..., None], p.shape[:3])
    across = ps * rad[:, None, None]
    return _finish(p, ref, s, t, along, across)


def safe_t(leaves: Leaves, leaf_of_tri: np.ndarray) -> np.ndarray:
    """Per triangle, the |t| below which ``cut`` keeps every pixel (the outline's
    deepest possible indentation)."""
    d = leaves.data
    lim = 1.0 - d["lobe_d"] * (d["lobe_n"] > 0) - d["serr_d"] - d["ragged"]
    return np.clip(lim - 0.01, 0.0, 1.0)[leaf_of_tri]


def cut(leaves: Leaves, leaf_of_tri: np.ndarray) -> Callable[[np.ndarray, np.ndarray],
                                                              np.ndarray]:
    """The rasterizer's outline test: a function (triangle index (n,), st (n, 2)) -> keep
    (n,) for the margin detail of each leaf (lobes, teeth, ragged edge)."""
    d = leaves.data

    def keep(g: np.ndarray, st: np.ndarray) -> np.ndarray:
        lf = leaf_of_tri[g]
        s, t = st[:, 0], st[:, 1]
        side = (t > 0).astype(float)
        lim = np.ones_like(s)
        ln = d["lobe_n"][lf]
        has = ln > 0
        if np.any(has):
            c = 0.5 + 0.5 * np.cos(2 * np.pi * (ln * s + d["lobe_ph"][lf] + 0.5 * side))
            win = np.clip((s - 0.12) / 0.15, 0, 1) * np.clip((0.95 - s) / 0.1, 0, 1)
            lim -= d["lobe_d"][lf] * c ** 3 * win
        sn = d["serr_n"][lf]
        lim -= d["serr_d"][lf] * np.mod(sn * s + 0.37 * side + d["seed"][lf], 1.0)
        lim -= d["ragged"][lf] * noise1d(s * 9.0 + d["seed"][lf] * 7.0 + side * 50.0)
        return np.abs(t) <= lim

    return keep


def _u(rng: np.random.Generator, lo: float, hi: float, n: int | None = None) -> np.ndarray:
    return rng.uniform(lo, hi, n)


def _leaf_table(rng: np.random.Generator, n: int, col_tip: np.ndarray, col_base: np.ndarray,
                var: Variety | None, kind: str, scale: float) -> Leaves:
    """Appearance rows for ``n`` leaves: colour at the tip / base (n, 3); ``kind`` one of
    ``frame``, ``wrap``, ``young``, ``weed``; ``scale`` a typical leaf length, m."""
    crink = var.crinkle if var else 0.15
    gloss = var.gloss if var else 0.04
    shin = var.shin if var else 25.0
    bronze = var.bronze if var else 0.0
    d: dict[str, np.ndarray] = {}
    d["col_tip"] = col_tip
    d["col_base"] = col_base
    d["midrib_w"] = np.full(n, max(0.0012, 0.02 * scale)) * _u(rng, 0.7, 1.3, n)
    d["midrib_c"] = np.full(n, var.midrib if var else 0.3) * _u(rng, 0.7, 1.1, n)
    d["vein_sp"] = np.full(n, max(0.002, 0.09 * scale)) * _u(rng, 0.8, 1.25, n)
    d["vein_c"] = _u(rng, 0.25, 0.6, n) * {"frame": 1.0, "wrap": 1.4, "young": 0.8,
                                            "weed": 0.3}[kind]
    f = {"frame": 1.0, "wrap": 0.7, "young": 0.45, "weed": 0.25}[kind]
    d["crinkle"] = crink * f * _u(rng, 0.7, 1.3, n)
    d["crinkle_l"] = np.full(n, max(0.0015, 0.07 * scale)) * _u(rng, 0.8, 1.2, n)
    d["gloss"] = gloss * _u(rng, 0.6, 1.4, n)
    d["shin"] = shin * _u(rng, 0.7, 1.4, n)
    d["transl"] = (var.transl if var else 0.3) * _u(rng, 0.8, 1.2, n)
    d["lobe_n"] = np.full(n, var.lobe_n if (var and kind == "frame") else 0.0)
    d["lobe_d"] = np.full(n, var.lobe_d if var else 0.0) * _u(rng, 0.8, 1.15, n)
    if var and var.lobe_n and kind == "wrap":
        d["lobe_n"] = np.full(n, var.lobe_n * 0.8)
        d["lobe_d"] = d["lobe_d"] * 0.5
    d["lobe_ph"] = _u(rng, 0, 1, n)
    d["serr_n"] = np.full(n, 40.0) * _u(rng, 0.7, 1.3, n)
    d["serr_d"] = np.full(n, var.serr if var else 0.0) * _u(rng, 0.5, 1.5, n)
    d["ragged"] = _u(rng, 0.02, 0.08, n) * (1.6 if kind == "frame" else 1.0)
    d["seed"] = _u(rng, 0, 500, n)
    d["splash"] = _u(rng, 0.0, 1.0, n) * (1.0 if kind in ("frame", "young") else 0.0)
    edge = np.tile(np.array([0.085, 0.075, 0.03]), (n, 1))
    d["edge_col"] = edge
    d["edge_w"] = np.where(rng.random(n) < bronze, _u(rng, 0.12, 0.3, n), 0.0) * (
        kind == "frame")
    d["burn"] = np.where(rng.random(n) < 0.03, 1.0, 0.0) * (kind == "frame")
    return Leaves(d)


def _jitter_col(rng: np.random.Generator, c: np.ndarray, n: int, amount: float) -> np.ndarray:
    """``n`` colours around ``c`` (3,): brightness and hue jitter of relative size ``amount``."""
    b = np.exp(rng.normal(0, amount, (n, 1)))
    h = np.exp(rng.normal(0, amount * 0.6, (n, 3)))
    return np.asarray(c)[None, :] * b * h


def mature_plant(rng: np.random.Generator, var: Variety, x: float, y: float, plant_r: float,
                 tint: np.ndarray, pale: float = 0.0, detail: float = 1.0,
                 spread: bool = False) -> tuple[Mesh, Leaves, PlantInfo]:
    """A headed plant: frame leaves around a ball of wrapper leaves. ``plant_r``: radius the
    frame leaves reach, m; ``tint``: (3,) field colour factor; ``pale`` in [0, 1] opens the
    outer wrappers and blanches the top; ``detail`` < 1 for shadow-only plants; ``spread``:
    a mature canopy plant, more and flatter frame leaves filling the whole disc."""
    ball_r = plant_r * _u(rng, *var.ball_frac)
    radz = ball_r * _u(rng, *var.aspect)
    sink = _u(rng, 0.08, 0.22)
    lean = rng.normal(0, 0.06 * ball_r, 2)
    cx, cy = x + lean[0], y + lean[1]
    cz = radz * (1.0 - sink) + _u(rng, 0.015, 0.045) * (plant_r / 0.13)
    meshes: list[Mesh] = []
    tables: list[Leaves] = []
    # head: layers of wrappers, outer first
    nl = int(rng.integers(var.layers[0], var.layers[1] + 1))
    if detail < 1:
        nl = min(nl, 2)
    rows = []
    for k in range(nl):
        inner = k / max(1, nl - 1)  # 0 outer .. 1 innermost
        m = int(rng.integers(var.per_layer[0], var.per_layer[1] + 1))
        ph0 = rng.uniform(0, 2 * np.pi)
        for j in range(m):
            rows.append((inner, ph0 + 2 * np.pi * j / m + rng.normal(0, 0.25)))
    inner = np.array([r[0] for r in rows])
    nw = len(rows)
    phi = np.array([r[1] for r in rows])
    rho = 1.0 - 0.09 * inner * (nl - 1) / max(1, nl - 1) * _u(rng, 0.8, 1.2, nw)
    t1 = np.radians(_u(rng, *var.theta1, nw))
    t1 = np.where(inner > 0.5, t1 - np.radians(25) * inner, t1 + np.radians(15) * (1 - inner))
    t1 = t1 + np.radians(45) * pale * (1 - inner) ** 0.7
    t0 = np.radians(_u(rng, 112, 135, nw))
    psi = np.radians(_u(rng, *var.psi, nw))
    centre = np.column_stack((np.full(nw, cx), np.full(nw, cy), np.full(nw, cz)))
    centre[:, :2] += rng.normal(0, 0.04 * ball_r, (nw, 2))
    rad = ball_r * rho
    rz = radz * (1.0 - 0.5 * (1 - rho))
    wr = wrapper_leaves(centre, rad, rz, phi, t0, t1, psi, _u(rng, 0.03, 0.10, nw),
                        np.full(nw, var.flare) * _u(rng, 0.5, 1.5, nw) * (1 + 2 * pale),
                        np.full(nw, var.ruffle * 0.25), np.full(nw, var.ruffle_f * 0.7),
                        _u(rng, 0, 1, nw), ns=9 if detail >= 1 else 6,
                        nt=7 if detail >= 1 else 5)
    meshes.append(wr)
    blanched = np.array([0.42, 0.47, 0.24]) * _u(rng, 0.85, 1.1)
    heart = np.asarray(var.heart) * (1 - 0.75 * pale) + blanched * 0.75 * pale
    mix = (inner ** 0.8)[:, None]
    mix = np.clip(mix + 0.45 * pale, 0, 1)
    col = (1 - mix) * np.asarray(var.wrap) + mix * heart
    col = col * _jitter_col(rng, np.ones(3), nw, 0.07)
    col = col * tint
    tables.append(_leaf_table(rng, nw, col, col * np.array([1.25, 1.18, 1.3]), var, "wrap",
                              ball_r * 1.5))
    # frame leaves
    nf = int(rng.integers(var.n_frame[0], var.n_frame[1] + 1))
    if spread:
        nf = int(nf * 1.35)
    if detail < 1:
        nf = max(5, nf // 2)
    phi = rng.uniform(0, 2 * np.pi) + GOLDEN * np.arange(nf) + rng.normal(0, 0.2, nf)
    order = np.arange(nf) / max(1, nf - 1)  # 0 oldest (outer, flat) .. 1 youngest
    a0 = np.radians(var.frame_a0[0] + (var.frame_a0[1] - var.frame_a0[0]) * order
                    + rng.normal(0, 5, nf) - (12.0 if spread else 0.0))
    curl = np.radians(_u(rng, *var.frame_curl, nf)) * (1.0 - 0.5 * order)
    boff = ball_r * _u(rng, 0.25, 0.7, nf)
    base = np.column_stack((x + boff * np.cos(phi), y + boff * np.sin(phi),
                            _u(rng, 0.004, 0.02, nf)))
    reach = plant_r * (_u(rng, 0.95, 1.12, nf) if spread else _u(rng, 0.82, 1.0, nf))
    reach = np.where(order > 0.75, reach * _u(rng, 0.75, 0.95, nf), reach)
    # midrib reach of a unit-length leaf along its azimuth
    ss = np.linspace(0, 1, 24)
    ang = a0[:, None] + curl[:, None] * ss[None, :] ** 1.5
    unit = np.max(np.cumsum(np.cos(ang), 1) / 24, 1).clip(0.15)
    length = np.clip((reach - boff) / unit, 0.03, 2.2 * plant_r)
    width = length * var.frame_w * _u(rng, 0.85, 1.15, nf) * (1.2 if spread else 1.0)
    fr = rosette_leaves(base, phi, length, width, a0, curl, width * var.cup * _u(rng, 0.6, 1.4,
                                                                                 nf),
                        rng.normal(0, 0.15, nf), width * var.ruffle * _u(rng, 0.6, 1.4, nf),
                        np.full(nf, var.ruffle_f) * _u(rng, 0.8, 1.2, nf),
                        np.full(nf, var.frame_wa), np.full(nf, var.frame_q),
                        np.full(nf, 0.12), _u(rng, 0, 1, nf),
                        ns=11 if detail >= 1 else 7, nt=5)
    meshes.append(fr)
    fcol = (np.asarray(var.frame) * (1 - 0.35 * order[:, None]) + np.asarray(var.wrap)
            * 0.35 * order[:, None])
    fcol = fcol * _jitter_col(rng, np.ones(3), nf, 0.09) * tint
    tables.append(_leaf_table(rng, nf, fcol, fcol * np.array([1.6, 1.45, 1.6]) + 0.02, var,
                              "frame", float(np.mean(length))))
    mesh = Mesh.concat(meshes, [0, nw])
    leaves = Leaves.concat(tables)
    # the top of the head: highest wrapper vertex near the head axis
    pw = wr.p
    near = np.hypot(pw[:, 0] - cx, pw[:, 1] - cy) < 0.5 * ball_r
    top = float(pw[near, 2].max()) if np.any(near) else cz + radz
    info = PlantInfo(x, y, cx, cy, top, float(ball_r), float(plant_r), var.name, False)
    return mesh, leaves, info


def young_plant(rng: np.random.Generator, var: Variety, x: float, y: float, plant_r: float,
                tint: np.ndarray) -> tuple[Mesh, Leaves, PlantInfo]:
    """A rosette without a head: 4-10 leaves by size (``plant_r``, m, 0.03-0.075), the
    oldest flat and outside, the youngest small and upright in the heart."""
    stage = np.clip((plant_r - 0.03) / 0.045, 0, 1)
    n = round(4 + 6 * float(stage) + int(rng.integers(-1, 2)))
    n = max(4, n)
    phi = rng.uniform(0, 2 * np.pi) + GOLDEN * np.arange(n) + rng.normal(0, 0.25, n)
    phi[1] = phi[0] + np.pi + rng.normal(0, 0.2)  # the first pair opposite
    order = np.arange(n) / max(1, n - 1)
    a0 = np.radians(25 + 50 * order ** 1.5 + rng.normal(0, 6, n))
    curl = np.radians(_u(rng, -65, -30, n)) * (1 - 0.6 * order)
    reach = plant_r * (1.0 - 0.6 * order ** 2) * _u(rng, 0.85, 1.0, n)
    reach[:2] = np.minimum(reach[:2], plant_r * _u(rng, 0.35, 0.6, 2))  # cotyledons
    reach[int(np.argmax(reach))] = plant_r
    ss = np.linspace(0, 1, 24)
    ang = a0[:, None] + curl[:, None] * ss[None, :] ** 1.5
    unit = np.max(np.cumsum(np.cos(ang), 1) / 24, 1).clip(0.15)
    length = np.clip(reach / unit, 0.008, 0.12)
    wf = 0.36 if var.name in ("iceberg", "butterhead", "batavia") else 0.3
    width = length * wf * _u(rng, 0.8, 1.15, n)
    width[:2] = length[:2] * 0.32
    base = np.column_stack((x + rng.normal(0, 0.001, n), y + rng.normal(0, 0.001, n),
                            np.full(n, 0.002)))
    m = rosette_leaves(base, phi, length, width, a0, curl, width * _u(rng, 0.1, 0.4, n),
                       rng.normal(0, 0.15, n), width * var.ruffle * 0.6 * _u(rng, 0.5, 1.5, n),
                       np.full(n, var.ruffle_f * 0.6), _u(rng, 0.62, 0.75, n),
                       _u(rng, 0.3, 0.45, n), np.full(n, 0.3), _u(rng, 0, 1, n), ns=9, nt=5)
    col = np.asarray(var.frame) * 0.6 + np.asarray(var.wrap) * 0.4
    col = col * (1 + 0.25 * order[:, None]) * _jitter_col(rng, np.ones(3), n, 0.08) * tint
    tab = _leaf_table(rng, n, col, col * np.array([1.45, 1.35, 1.4]) + 0.015, var, "young",
                      float(np.mean(length)))
    if var.lobe_n:
        tab.data["lobe_n"] = np.where(order > 0.2, var.lobe_n * 0.8, 0.0)
        tab.data["lobe_d"] = tab.data["lobe_d"] * 0.6
    near = np.hypot(m.p[:, 0] - x, m.p[:, 1] - y) < 0.3 * plant_r
    top = float(m.p[near, 2].max()) if np.any(near) else 0.01
    return m, tab, PlantInfo(x, y, x, y, top, 0.0, float(plant_r), var.name, True)


def weed(rng: np.random.Generator, x: float, y: float, kind: str) -> tuple[Mesh, Leaves]:
    """A weed at (x, y): ``grass`` (a tuft of narrow blades), ``broadleaf`` (a small rosette of
    ovate leaves, fat-hen or chickweed like) or ``seedling`` (two cotyledons)."""
    if kind == "grass":
        n = int(rng.integers(3, 9))
        length = _u(rng, 0.03, 0.13, n)
        width = _u(rng, 0.0012, 0.003, n)
        a0 = np.radians(_u(rng, 45, 85, n))
        curl = np.radians(_u(rng, -110, -30, n))
        wa, q, pet = np.full(n, 0.2), np.full(n, 0.25), np.full(n, 0.02)
        col = np.array([0.06, 0.15, 0.035]) * _jitter_col(rng, np.ones(3), n, 0.15)
        col[:, 0] *= _u(rng, 0.8, 1.8, n)
        cup = width * 0.3
        ns, nt = 7, 3
    elif kind == "broadleaf":
        n = int(rng.integers(4, 11))
        length = _u(rng, 0.008, 0.035, n)
        width = length * _u(rng, 0.3, 0.5, n)
        a0 = np.radians(_u(rng, 5, 40, n))
        curl = np.radians(_u(rng, -40, 0, n))
        wa, q, pet = np.full(n, 0.55), np.full(n, 0.6), np.full(n, 0.25)
        base_col = [np.array([0.05, 0.10, 0.045]), np.array([0.055, 0.14, 0.03]),
                    np.array([0.07, 0.11, 0.06])][int(rng.integers(0, 3))]
        col = base_col * _jitter_col(rng, np.ones(3), n, 0.1)
        cup = width * 0.2
        ns, nt = 6, 5
    else:
        n = 2
        length = np.full(n, _u(rng, 0.006, 0.015))
        width = length * 0.4
        a0 = np.radians(_u(rng, 10, 35, n))
        curl = np.zeros(n)
        wa, q, pet = np.full(n, 0.6), np.full(n, 0.5), np.full(n, 0.15)
        col = np.array([0.07, 0.16, 0.04]) * _jitter_col(rng, np.ones(3), n, 0.1)
        cup = width * 0.2
        ns, nt = 5, 3
    phi = rng.uniform(0, 2 * np.pi, n)
    if kind == "seedling":
        phi[1] = phi[0] + np.pi
    base = np.column_stack((x + rng.normal(0, 0.004 if kind == "grass" else 0.001, n),
                            y + rng.normal(0, 0.004 if kind == "grass" else 0.001, n),
                            np.full(n, 0.001)))
    m = rosette_leaves(base, phi, length, width, a0, curl, cup, rng.normal(0, 0.3, n),
                       np.zeros(n), np.ones(n), wa, q, pet, _u(rng, 0, 1, n), ns=ns, nt=nt)
    tab = _leaf_table(rng, n, col, col * 1.3, None, "weed", float(np.mean(length)))
    return m, tab
