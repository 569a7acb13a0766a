"""Parametric surfaces sampled into surfels: leaf sheets, head caps, stems/straws, lumps.

Every function returns ``(pos (n, 3), nrm (n, 3), s (n,), t (n,))``: vehicle-frame positions
(metres), unit normals turned to face up (two-sided surfaces seen from above), and the
surface parameters (``s`` along the length from base 0 to tip 1, ``t`` across from -1 to 1)
that colour functions read. Sample spacing ``spacing`` is in metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .noise import smoothstep

Sampled = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


def _normals(p: np.ndarray) -> np.ndarray:
    """Unit normals of a sampled grid surface ``p`` (ns, nt, 3), turned to face +z."""
    ds = np.gradient(p, axis=0)
    dt = np.gradient(p, axis=1)
    n = np.cross(ds, dt)
    n /= np.linalg.norm(n, axis=-1, keepdims=True) + 1e-12
    n *= np.where(n[..., 2:3] < 0.0, -1.0, 1.0)
    return n


@dataclass
class LeafShape:
    """Shape of a leaf blade (metres, radians, unitless factors).

    ``elev`` is the blade's rise at its base (rad), ``droop`` how much the rise angle falls by
    the tip (rad); ``cup`` > 0 turns the margins up (per metre of half-width); ``ruffle`` is
    the margin's wave amplitude as a share of the half-width with ``ruffle_freq`` waves along
    the blade; ``lobes`` / ``lobe_depth`` cut lobes into the outline; ``serration`` adds fine
    teeth; ``a``, ``b`` set the outline profile s^a (1-s)^b; ``roll`` tilts the blade about
    its midrib (rad); ``curl`` bends the midrib sideways (rad over the length); ``petiole``
    is the stalk's share of the length; ``crinkle`` m is the height of the blade's blisters,
    about ``crinkle_cell`` m apart.
    """

    length: float
    half_width: float
    elev: float = 0.4
    droop: float = 0.5
    cup: float = 0.0
    ruffle: float = 0.0
    ruffle_freq: float = 6.0
    lobes: int = 0
    lobe_depth: float = 0.0
    serration: float = 0.0
    a: float = 0.8
    b: float = 0.6
    roll: float = 0.0
    curl: float = 0.0
    petiole: float = 0.0
    crinkle: float = 0.0
    crinkle_cell: float = 0.012


def sheet(base: np.ndarray, azimuth: float, shape: LeafShape, spacing: float,
          rng: np.random.Generator, floor_z: float = 0.0) -> Sampled:
    """A leaf blade from ``base`` (3,) m heading at ``azimuth`` (rad from +x), sampled every
    ``spacing`` m; no point sinks below ``floor_z`` + 1 mm."""
    L, hw = shape.length, shape.half_width
    ns = max(4, int(np.ceil(L * 1.15 / spacing)))
    nt = max(3, int(np.ceil(2.2 * hw / spacing)) | 1)
    s = np.linspace(0.0, 1.0, ns, dtype=np.float32)
    t = np.linspace(-1.0, 1.0, nt, dtype=np.float32)
    # outline
    sp = np.clip((s - shape.petiole) / max(1e-3, 1.0 - shape.petiole), 0.0, 1.0)
    prof = sp ** shape.a * (1.0 - sp) ** shape.b + 1e-3
    prof /= prof.max()
    if shape.lobes:
        prof *= 1.0 - shape.lobe_depth * np.abs(np.sin(np.pi * shape.lobes * sp)) ** 0.6 * (
            sp > 0.05)
    if shape.serration:
        prof *= 1.0 - shape.serration * (np.sin(s * L / 0.004 * np.pi) > 0.3)
    w = hw * np.maximum(prof, 0.04)
    w[s < shape.petiole] = min(0.002, hw * 0.2)
    # midrib curve
    ang = shape.elev - shape.droop * s
    d = np.diff(s, prepend=0.0) * L
    r = np.cumsum(np.cos(ang) * d)
    zm = np.cumsum(np.sin(ang) * d)
    side = np.cumsum(np.sin(shape.curl * s) * d)
    S, T = np.meshgrid(s, t, indexing="ij")
    lat = T * w[:, None]
    zx = shape.cup * lat ** 2
    if shape.ruffle:
        ph = rng.uniform(0, 2 * np.pi)
        env = smoothstep(0.5, 1.0, np.abs(T)) ** 1.5
        zx = zx + shape.ruffle * hw * env * np.sin(
            2 * np.pi * shape.ruffle_freq * 1.6 * S + ph + 1.3 * T)
    if shape.crinkle:
        # blisters: a random grid of bumps about crinkle_cell apart, stretched over the blade
        ga = max(2, int(L / shape.crinkle_cell) + 2)
        gb = max(2, int(2 * hw / shape.crinkle_cell) + 2)
        g = rng.standard_normal((ga, gb)).astype(np.float32)
        bl = cv2.resize(g, (nt, ns), interpolation=cv2.INTER_CUBIC)
        zx = zx + 0.6 * shape.crinkle * bl * smoothstep(0.0, 0.25, S)
    cr, sr = np.cos(shape.roll), np.sin(shape.roll)
    lat2 = lat * cr - zx * sr
    zx2 = lat * sr + zx * cr
    ca, sa = np.cos(azimuth), np.sin(azimuth)
    along = r[:, None] + 0.0 * T
    across = lat2 + side[:, None]
    p = np.empty(S.shape + (3,), np.float32)
    p[..., 0] = base[0] + along * ca - across * sa
    p[..., 1] = base[1] + along * sa + across * ca
    p[..., 2] = np.maximum(base[2] + zm[:, None] + zx2, floor_z + 0.001)
    n = _normals(p)
    return p.reshape(-1, 3), n.reshape(-1, 3), S.reshape(-1), T.reshape(-1)


def cap(centre: np.ndarray, rx: float, ry: float, rz: float, theta_max: float,
        spacing: float, azimuth: float = 0.0, bump: np.ndarray | None = None) -> Sampled:
    """Upper part of an ellipsoid (semi-axes rx, ry, rz m, rotated by ``azimuth`` rad about z)
    down to polar angle ``theta_max`` (rad from the top); ``bump`` (ntheta, nphi) scales the
    radius. ``s`` is the polar angle / theta_max, ``t`` the azimuth / pi - 1."""
    rm = max(rx, ry)
    nth = max(4, int(np.ceil(rm * theta_max * 1.1 / spacing)))
    nph = max(8, int(np.ceil(2 * np.pi * rm / spacing)))
    th = np.linspace(0.0, theta_max, nth, dtype=np.float32)
    ph = np.linspace(0.0, 2 * np.pi, nph, endpoint=False, dtype=np.float32)
    TH, PH = np.meshgrid(th, ph, indexing="ij")
    if bump is not None and bump.shape != TH.shape:
        bump = cv2.resize(bump.astype(np.float32), (nph, nth), interpolation=cv2.INTER_CUBIC)
    k = 1.0 if bump is None else bump
    x = rx * np.sin(TH) * np.cos(PH) * k
    y = ry * np.sin(TH) * np.sin(PH) * k
    z = rz * np.cos(TH) * k
    ca, sa = np.cos(azimuth), np.sin(azimuth)
    p = np.stack((centre[0] + x * ca - y * sa, centre[1] + x * sa + y * ca, centre[2] + z), -1)
    p = p.astype(np.float32)
    # analytic ellipsoid normal (bump shading comes from AO and colour)
    nx, ny, nz = x / rx ** 2, y / ry ** 2, z / rz ** 2
    n = np.stack((nx * ca - ny * sa, nx * sa + ny * ca, nz), -1)
    # close the pole: gradient normals where the bump matters
    if bump is not None:
        g = _normals(p)
        n = 0.5 * n / (np.linalg.norm(n, axis=-1, keepdims=True) + 1e-12) + 0.5 * g
        n[0] = (0.0, 0.0, 1.0)
    n /= np.linalg.norm(n, axis=-1, keepdims=True) + 1e-12
    return (p.reshape(-1, 3), n.reshape(-1, 3).astype(np.float32),
            (TH / theta_max).reshape(-1), (PH / np.pi - 1.0).reshape(-1))


def strip(p0: np.ndarray, p1: np.ndarray, half_width: float, spacing: float,
          sag: float = 0.0, bend: float = 0.0, floor_z: float = -1.0) -> Sampled:
    """A thin round stem / straw from ``p0`` to ``p1`` (3,) m, ``half_width`` m, seen as a
    strip whose normals roll across it like a cylinder's; ``sag`` m drops its middle,
    ``bend`` m bows it sideways."""
    d = p1 - p0
    L = float(np.linalg.norm(d))
    ns = max(3, int(np.ceil(L / spacing)))
    nt = max(2, int(np.ceil(2 * half_width / spacing)) + 1)
    s = np.linspace(0.0, 1.0, ns, dtype=np.float32)
    t = np.linspace(-1.0, 1.0, nt, dtype=np.float32)
    S, T = np.meshgrid(s, t, indexing="ij")
    u = d / max(L, 1e-9)
    side = np.cross(u, (0.0, 0.0, 1.0))
    if np.linalg.norm(side) < 1e-6:
        side = np.array([1.0, 0.0, 0.0])
    side /= np.linalg.norm(side)
    up = np.cross(side, u)
    arc = 4.0 * S * (1.0 - S)
    p = (p0 + S[..., None] * d + (T * half_width + bend * arc)[..., None] * side
         + (-sag * arc + np.sqrt(np.clip(1 - T * T, 0, 1)) * half_width)[..., None] * up)
    p[..., 2] = np.maximum(p[..., 2], floor_z)
    n = up[None, None, :] * np.sqrt(np.clip(1 - T * T, 0, 1))[..., None] + \
        side[None, None, :] * T[..., None]
    n = n * np.where(n[..., 2:3] < 0, -1.0, 1.0)
    return (p.reshape(-1, 3).astype(np.float32), n.reshape(-1, 3).astype(np.float32),
            S.reshape(-1), T.reshape(-1))


def periodic_noise(rng: np.random.Generator, shape: tuple[int, int], cells: tuple[int, int]
                   ) -> np.ndarray:
    """Smooth noise (rows, cols) with std ~0.6, periodic along the columns (azimuth)."""
    g = rng.standard_normal((cells[0], cells[1] + 1)).astype(np.float32)
    g[:, -1] = g[:, 0]
    out = cv2.resize(g, (shape[1] + 1, shape[0]), interpolation=cv2.INTER_CUBIC)
    return out[:, :-1]


def lump(centre: np.ndarray, rx: float, ry: float, rz: float, azimuth: float,
         spacing: float, rng: np.random.Generator, rough: float = 0.15) -> Sampled:
    """A stone or clod: the part of a rough ellipsoid above its centre plane (semi-axes m)."""
    bump = 1.0 + rough * periodic_noise(rng, (40, 80), (5, 9)) + \
        0.3 * rough * periodic_noise(rng, (40, 80), (12, 24))
    return cap(centre, rx, ry, rz, 1.45, spacing, azimuth, bump=np.clip(bump, 0.6, 1.5))
