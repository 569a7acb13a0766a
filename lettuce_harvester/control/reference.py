"""Reference trajectory through the heads in view (paper eqs. 23-28).

The harvest unit tip's reference is the polyline from the tip's current position through each
accepted head ahead of it, ending at z3 = y_h + N dz3 with the x of the last head (eq. 24-25).
Its z2 is minus the polyline's slope (dz1/dz3 = -z2 by eq. 18, so a segment x = s*y + c is
followed with tan(theta) = -s), and the first sample of every interval keeps the previous
interval's z2 so the reference angle does not jump at a head. Eqs. (26)-(28) move it from the
tip to the vehicle centre.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Reference:
    """Reference samples k = 0..N (field frame, metres; z2 dimensionless)."""

    tip: np.ndarray  # (N+1, 2): (z1h, z3h) = (x_h, y_h) of the tip
    z2: np.ndarray  # (N+1,): tan(theta) reference (eq. 27: the same for tip and centre)
    centre: np.ndarray  # (N+1, 2): (z1, z3) of the vehicle centre (eqs. 26, 28)

    @property
    def z12(self) -> np.ndarray:
        """(N+1, 2) reference for the model state (z1, z2) of the vehicle centre."""
        return np.column_stack((self.centre[:, 0], self.z2))


def build_reference(tip_xy: tuple[float, float], z2_now: float, heads_xy: np.ndarray,
                    horizon_steps: int, dz3_m: float, harvest_offset_m: float,
                    fallback_slope: float = 0.0, max_z2: float = math.inf,
                    continuation_slope: float = 0.0) -> Reference:
    """The reference of eqs. (23)-(28).

    ``tip_xy``: the tip's (x_h, y_h) now (eq. 23's initial point). ``z2_now``: tan(theta) now,
    used as the "previous interval" of the first interval. ``heads_xy``: (n, 2) accepted heads
    ahead of the tip, field frame. With no head in view the reference continues from the tip
    with slope ``fallback_slope`` (dx/dy, e.g. the predicted row's), else straight along y.
    Beyond the last head in view it continues with ``continuation_slope`` (dx/dy, the row's
    predicted direction there); the paper's eq. 24-25 (the last head's x, straight along y)
    is ``continuation_slope = 0``, the same on a straight row, and on a curve it would steer
    the horizon's end back towards the y axis.
    ``max_z2`` bounds |z2| (tan of the reference heading): read literally, the first-angle
    rule gives the first sample past a head the slope of the tip-to-head interval, which is
    steep when the tip is millimetres from an off-centre head (and unbounded for heads at the
    same y).
    """
    x_h, y_h = tip_xy
    n = horizon_steps
    y_end = y_h + dz3_m * n
    # Plain Python: N ~ 13 samples and a few knots are cheaper without numpy's per-call cost.
    heads = sorted((float(y), float(x)) for x, y in np.asarray(heads_xy, dtype=float).reshape(
        -1, 2) if y_h + 1e-9 < y < y_end)
    if heads:
        # Knots: tip, heads, final point with the last head's x (eqs. 24-25).
        ky = [y_h] + [y for y, _ in heads] + [y_end]
        kx = [x_h] + [x for _, x in heads] + [
            heads[-1][1] + continuation_slope * (y_end - heads[-1][0])]
    else:
        ky = [y_h, y_end]
        kx = [x_h, x_h + fallback_slope * (y_end - y_h)]
    m = len(ky) - 1
    slopes = [(kx[j + 1] - kx[j]) / max(ky[j + 1] - ky[j], 1e-9) for j in range(m)]  # dx/dy
    tip = np.empty((n + 1, 2))
    z2 = np.empty(n + 1)
    seg, prev_seg = 0, -1
    for k in range(n + 1):
        z = y_h + dz3_m * k  # eq. 23
        while seg + 1 < m and ky[seg + 1] < z:  # sample k lies in (ky[seg], ky[seg + 1]]
            seg += 1
        tip[k, 0] = kx[seg] + slopes[seg] * (z - ky[seg])  # eq. 25
        tip[k, 1] = z
        if k == 0:
            z2[k] = z2_now
        elif seg != prev_seg:
            # First sample of an interval keeps the previous interval's angle; for the first
            # interval the "previous" is the vehicle's own heading now.
            z2[k] = -slopes[seg - 1] if seg > 0 else z2_now
        else:
            z2[k] = -slopes[seg]
        prev_seg = seg
    if max_z2 < math.inf:
        np.clip(z2, -max_z2, max_z2, out=z2)
    cos_a = 1.0 / np.sqrt(1.0 + z2 * z2)  # cos(arctan z2); sin = z2 * cos
    centre = np.empty((n + 1, 2))
    centre[:, 0] = tip[:, 0] + harvest_offset_m * z2 * cos_a  # eq. 26
    centre[:, 1] = tip[:, 1] - harvest_offset_m * cos_a  # eq. 28
    return Reference(tip=tip, z2=z2, centre=centre)
