"""Reference trajectory through the heads in view (paper eqs. 23-28).

The harvest unit tip's reference is the polyline from the tip's current position through each
accepted head ahead of it, ending at z3 = y_h + N dz3 with the x of the last head (eq. 24-25).
Its z2 is minus the polyline's slope (dz1/dz3 = -z2 by eq. 18, so a segment x = s*y + c is
followed with tan(theta) = -s), and the first sample of every interval keeps the previous
interval's z2 so the reference angle does not jump at a head. Eqs. (26)-(28) move it from the
tip to the vehicle centre.
"""

from __future__ import annotations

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
                    fallback_slope: float = 0.0) -> Reference:
    """The reference of eqs. (23)-(28).

    ``tip_xy``: the tip's (x_h, y_h) now (eq. 23's initial point). ``z2_now``: tan(theta) now,
    used as the "previous interval" of the first interval. ``heads_xy``: (n, 2) accepted heads
    ahead of the tip, field frame. With no head in view the reference continues from the tip
    with slope ``fallback_slope`` (dx/dy, e.g. the fitted row's), else straight along y.
    """
    x_h, y_h = tip_xy
    n = horizon_steps
    z3h = y_h + dz3_m * np.arange(n + 1)  # eq. 23
    y_end = z3h[-1]
    heads = np.asarray(heads_xy, dtype=float).reshape(-1, 2)
    heads = heads[(heads[:, 1] > y_h + 1e-9) & (heads[:, 1] < y_end)]
    heads = heads[np.argsort(heads[:, 1], kind="stable")]
    if len(heads):
        # Knots: tip, heads, final point with the last head's x (eqs. 24-25).
        kx = np.concatenate(([x_h], heads[:, 0], [heads[-1, 0]]))
        ky = np.concatenate(([y_h], heads[:, 1], [y_end]))
    else:
        kx = np.array([x_h, x_h + fallback_slope * (y_end - y_h)])
        ky = np.array([y_h, y_end])
    slopes = np.diff(kx) / np.maximum(np.diff(ky), 1e-9)  # dx/dy per interval
    z1h = np.interp(z3h, ky, kx)  # eq. 25
    # interval index of each sample: sample k lies in (ky[j], ky[j+1]]
    seg = np.clip(np.searchsorted(ky, z3h, side="left") - 1, 0, len(slopes) - 1)
    z2 = -slopes[seg]
    # First sample of each interval keeps the previous interval's angle; for the first
    # interval the "previous" is the vehicle's own heading now.
    first = np.concatenate(([True], seg[1:] != seg[:-1]))
    prev = np.where(seg > 0, -slopes[np.maximum(seg - 1, 0)], z2_now)
    z2 = np.where(first, prev, z2)
    z2[0] = z2_now
    ang = np.arctan(z2)
    tip = np.empty((n + 1, 2))
    tip[:, 0], tip[:, 1] = z1h, z3h
    centre = np.empty((n + 1, 2))
    centre[:, 0] = z1h + harvest_offset_m * np.sin(ang)  # eq. 26
    centre[:, 1] = z3h - harvest_offset_m * np.cos(ang)  # eq. 28
    return Reference(tip=tip, z2=z2, centre=centre)

