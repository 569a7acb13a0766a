"""Meshes of leaf triangles and a z-buffered triangle rasterizer written in numpy.

A ``Mesh`` holds vertices (world positions, normals, midrib tangents, leaf coordinates)
and triangles, each triangle tagged with the leaf it belongs to. ``rasterize`` scan-converts
every triangle at once: it expands each triangle's pixel bounding box into candidate pixels,
keeps those inside (edge functions), drops candidates cut away by the leaf outline (lobes,
teeth, ragged margins: ``cut`` decides from the interpolated leaf coordinates) and keeps the
nearest per pixel with a packed (depth, triangle) minimum. Used for the camera image, the
sun's shadow map and the overhead height map (orthographic passes).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

_TRI_BITS = 23
_MASK = (1 << _TRI_BITS) - 1
_DEPTH_Q = 1.0e5  # depth quantum: 10 micrometres
_CHUNK = 2_500_000  # candidate pixels per batch


@dataclass
class Mesh:
    """Triangles of leaves. Lengths in metres; ``st`` is (s along the midrib, 0 base .. 1 tip;
    t across, -1 .. 1 margin to margin); ``lm`` is the same in metres (along, across)."""

    p: np.ndarray  # (V, 3) world position, m
    n: np.ndarray  # (V, 3) unit normal of the upper (adaxial) face
    tg: np.ndarray  # (V, 3) unit tangent along the midrib (towards the tip)
    st: np.ndarray  # (V, 2) leaf parameters
    lm: np.ndarray  # (V, 2) leaf metric coordinates, m
    tri: np.ndarray  # (F, 3) vertex indices
    leaf: np.ndarray  # (F,) leaf index

    @staticmethod
    def concat(meshes: list[Mesh], leaf_offsets: list[int]) -> Mesh:
        """One mesh from several; ``leaf_offsets[i]`` is added to mesh i's leaf indices."""
        vo = np.cumsum([0] + [len(m.p) for m in meshes[:-1]])
        return Mesh(
            p=np.concatenate([m.p for m in meshes]),
            n=np.concatenate([m.n for m in meshes]),
            tg=np.concatenate([m.tg for m in meshes]),
            st=np.concatenate([m.st for m in meshes]),
            lm=np.concatenate([m.lm for m in meshes]),
            tri=np.concatenate([m.tri + o for m, o in zip(meshes, vo, strict=True)]),
            leaf=np.concatenate([m.leaf + o for m, o in zip(meshes, leaf_offsets,
                                                             strict=True)]))


def grid_triangles(n_leaves: int, ns: int, nt: int) -> tuple[np.ndarray, np.ndarray]:
    """Triangles (F, 3) and their leaf index (F,) for ``n_leaves`` vertex grids of
    ``ns`` x ``nt`` (row-major, s slow), stored one after another."""
    i, j = np.meshgrid(np.arange(ns - 1), np.arange(nt - 1), indexing="ij")
    a = (i * nt + j).ravel()
    quads = np.stack((np.stack((a, a + nt, a + 1), 1), np.stack((a + 1, a + nt, a + nt + 1), 1)),
                     1).reshape(-1, 3)
    off = np.arange(n_leaves) * ns * nt
    tri = (quads[None] + off[:, None, None]).reshape(-1, 3)
    leaf = np.repeat(np.arange(n_leaves), len(quads))
    return tri.astype(np.int64), leaf.astype(np.int64)


@dataclass
class Raster:
    """Result of ``rasterize``: per covered pixel its flat index, triangle and weights."""

    width: int
    height: int
    pix: np.ndarray  # (n,) flat pixel index (row * width + col) of covered pixels
    tri: np.ndarray  # (n,) winning triangle
    w: np.ndarray  # (n, 3) interpolation weights of the triangle's vertices
    depth: np.ndarray  # (n,) depth of the winner (camera z or orthographic depth), m

    def image(self, values: np.ndarray, fill: float = np.nan) -> np.ndarray:
        """Scatter per-covered-pixel ``values`` (n,) into a (height, width) image."""
        out = np.full(self.width * self.height, fill, np.float64)
        out[self.pix] = values
        return out.reshape(self.height, self.width)


def _planes(tuv: np.ndarray, tz: np.ndarray, perspective: bool
            ) -> tuple[np.ndarray, np.ndarray]:
    """Per triangle, the edge functions w_i = A_i u + B_i v + C_i (barycentrics, (F, 3, 3):
    [tri, i, (A, B, C)]) and the interpolation plane of 1/depth (perspective) or depth
    (orthographic) ((F, 3))."""
    ax, ay = tuv[:, 0, 0], tuv[:, 0, 1]
    bx, by = tuv[:, 1, 0], tuv[:, 1, 1]
    cx, cy = tuv[:, 2, 0], tuv[:, 2, 1]
    area = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
    inv = 1.0 / np.where(area == 0, 1.0, area)
    e = np.empty((len(tuv), 3, 3))
    e[:, 0] = np.stack((-(cy - by), cx - bx, (cy - by) * bx - (cx - bx) * by), 1) * inv[:, None]
    e[:, 1] = np.stack((-(ay - cy), ax - cx, (ay - cy) * cx - (ax - cx) * cy), 1) * inv[:, None]
    e[:, 2] = -e[:, 0] - e[:, 1]
    e[:, 2, 2] += 1.0
    zz = 1.0 / tz if perspective else tz
    return e, np.einsum("fi,fik->fk", zz, e)


def rasterize(uv: np.ndarray, depth: np.ndarray, tri: np.ndarray, width: int, height: int,
              perspective: bool,
              cut: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
              st: np.ndarray | None = None, safe: np.ndarray | None = None) -> Raster:
    """Nearest triangle per pixel.

    ``uv`` (V, 2): vertex pixel coordinates (pixel centres at integers); ``depth`` (V,):
    distance along the view axis, m (positive; smaller is nearer); ``tri`` (F, 3);
    ``perspective``: interpolate with 1/depth (camera) or linearly (orthographic).
    ``cut(tri_index (n,), st (n, 2)) -> keep (n,) bool`` removes candidate pixels outside
    a leaf's outline, given the interpolated leaf parameters ``st`` (V, 2); it is only
    asked about pixels with |t| above the triangle's ``safe`` (F,) bound (default 0).

    Each triangle is scan-converted row by row: the span of a row is where all three edge
    functions are non-negative, so only pixels inside are ever expanded.
    """
    tuv = uv[tri]  # (F, 3, 2)
    tz = depth[tri]
    ok = np.all(np.isfinite(tuv), axis=(1, 2)) & np.all(tz > 1e-3, axis=1)
    umin, umax = tuv[..., 0].min(1), tuv[..., 0].max(1)
    vmin, vmax = tuv[..., 1].min(1), tuv[..., 1].max(1)
    y0 = np.clip(np.ceil(vmin), 0, height - 1)
    y1 = np.clip(np.floor(vmax), -1, height - 1)
    ok &= (y1 >= y0) & (umax >= -0.5) & (umin <= width - 0.5) & (vmax >= -0.5)
    ok &= vmin <= height - 0.5
    live = np.flatnonzero(ok)
    edges, zp = _planes(tuv[live], tz[live], perspective)
    good = np.all(np.isfinite(edges), axis=(1, 2)) & (np.abs(edges).max(axis=(1, 2)) < 1e12)
    live, edges, zp = live[good], edges[good], zp[good]
    if cut is not None and st is not None:
        sv = st[tri[live]]  # (F, 3, 2)
        zz = 1.0 / tz[live] if perspective else np.ones_like(tz[live])
        stp = np.einsum("fi,fic,fik->fck", zz, sv, edges)  # (F, 2, 3)
    safe_t = safe[live] if safe is not None else None
    zbuf = np.full(width * height, np.iinfo(np.int64).max, np.int64)
    nrow = (y1[live] - y0[live] + 1).astype(np.int64)
    # rows of every triangle
    ti = np.repeat(np.arange(len(live)), nrow)
    ry = y0[live][ti] + (np.arange(len(ti)) - np.repeat(np.cumsum(nrow) - nrow, nrow))
    lo = np.maximum(0.0, umin[live][ti])
    hi = np.minimum(float(width - 1), umax[live][ti])
    for i in range(3):
        a = edges[ti, i, 0]
        k = edges[ti, i, 1] * ry + edges[ti, i, 2] + 1e-9
        with np.errstate(divide="ignore", invalid="ignore"):
            b = -k / a
        lo = np.where(a > 0, np.maximum(lo, b), lo)
        hi = np.where(a < 0, np.minimum(hi, b), hi)
        hi = np.where((a == 0) & (k < 0), -1.0, hi)
    xl = np.ceil(lo)
    cnt = np.maximum(0, np.floor(hi) - xl + 1).astype(np.int64)
    rows = np.flatnonzero(cnt > 0)
    ti, ry, xl, cnt = ti[rows], ry[rows], xl[rows].astype(np.int64), cnt[rows]
    # per row: depth plane along the row, triangle id, leaf parameter planes, pixel base
    qa = zp[ti, 0]
    qb = zp[ti, 1] * ry + zp[ti, 2]
    g_row = live[ti]
    base = ry.astype(np.int64) * width
    if cut is not None and st is not None:
        sa, sb = stp[ti, 0, 0], stp[ti, 0, 1] * ry + stp[ti, 0, 2]
        ta, tb = stp[ti, 1, 0], stp[ti, 1, 1] * ry + stp[ti, 1, 2]
        safe = safe_t[ti] if safe_t is not None else np.zeros(len(ti))
    csum = np.cumsum(cnt)
    bounds = np.searchsorted(csum, np.arange(_CHUNK, int(csum[-1]) + _CHUNK, _CHUNK)) \
        if len(csum) else np.array([], np.int64)
    start = 0
    for stop in np.unique(np.append(bounds, len(ti))):
        sl = slice(start, stop)
        start = stop
        c = cnt[sl]
        if len(c) == 0:
            continue
        rid = np.repeat(np.arange(len(c)), c)
        px = xl[sl][rid] + (np.arange(len(rid)) - np.repeat(np.cumsum(c) - c, c))
        q = qa[sl][rid] * px + qb[sl][rid]
        d = 1.0 / q if perspective else q
        pix = base[sl][rid] + px
        g = g_row[sl][rid]
        if cut is not None and st is not None:
            t_ = ta[sl][rid] * px + tb[sl][rid]
            if perspective:
                t_ *= d
            test = np.flatnonzero(np.abs(t_) > safe[sl][rid])
            if len(test):
                s_ = sa[sl][rid[test]] * px[test] + sb[sl][rid[test]]
                if perspective:
                    s_ *= d[test]
                drop = test[~cut(g[test], np.column_stack((s_, t_[test])))]
                if len(drop):
                    keep = np.ones(len(g), bool)
                    keep[drop] = False
                    g, pix, d = g[keep], pix[keep], d[keep]
        key = (np.clip(d * _DEPTH_Q, 0, 2 ** 39).astype(np.int64) << _TRI_BITS) | g
        np.minimum.at(zbuf, pix, key)
    pix = np.flatnonzero(zbuf != np.iinfo(np.int64).max)
    key = zbuf[pix]
    win = key & _MASK
    py, px = np.divmod(pix, width)
    lut = np.zeros(len(tri), np.int64)
    lut[live] = np.arange(len(live))
    e = np.take(edges.reshape(-1, 9), lut[win], axis=0)
    w = e[:, 0::3] * px[:, None] + e[:, 1::3] * py[:, None] + e[:, 2::3]
    if perspective:
        w = w / tz[win]
        w /= w.sum(1, keepdims=True)
    return Raster(width, height, pix, win, w, (key >> _TRI_BITS) / _DEPTH_Q)


def interpolate(attr: np.ndarray, tri: np.ndarray, r: Raster) -> np.ndarray:
    """Vertex attribute ``attr`` (V, k) interpolated at the covered pixels of ``r`` (n, k),
    in ``attr``'s dtype."""
    t = tri[r.tri]
    w = r.w.astype(attr.dtype)
    out = attr[t[:, 0]] * w[:, 0:1]
    out += attr[t[:, 1]] * w[:, 1:2]
    out += attr[t[:, 2]] * w[:, 2:3]
    return out
