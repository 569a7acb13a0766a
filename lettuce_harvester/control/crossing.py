"""Predicted lateral error of the harvest unit tip at each visible head's crossing.

The harvest is judged where the tip passes a head (d_lc, interpretation 12 of the README), not
along the whole reference of eqs. (23)-(28). In the time-state form (eqs. 12-22) the
independent variable is the along-row distance: prediction step k is z3 = y + k dz3 for the
vehicle centre, and the tip's along-row coordinate is taken to advance by the same dz3 per step
from its position now, y_h[k] = y_h + k dz3 (eq. 23; the change of D_h cos(theta) over the
horizon, well under a millimetre at the few degrees of heading the rows ask for, is
neglected). A head at y_j is therefore crossed at the known fractional step

    s_j = (y_j - y_h) / dz3,   k_j = floor(s_j),   a_j = s_j - k_j,

and the tip's lateral position there is interpolated between steps k_j and k_j + 1, as
``sim.metrics.d_lc`` interpolates between control steps. The tip's x (eq. 10),
x_h = z1 - D_h sin(arctan z2), is linearised in z2 about the heading now (exact there):

    x_h[k] ~ z1[k] - D_h (sin0 + cos0^3 (z2[k] - z2_now)),

so with z12[k] = A^k z12[0] + H_k mu (eq. 31's H_k) the crossing error

    e_j(mu) = (1 - a_j) x_h[k_j] + a_j x_h[k_j + 1] - x_j = c_j' mu + e0_j

is affine in the input sequence: one extra row c_j of the least-squares form per head, which
keeps the cost a quadratic in mu (``QuadraticCost.crossing_problem``) and every solver
unchanged. Heads with s_j outside (0, N] (behind the tip, or beyond the horizon) get no row.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class CrossingRows:
    """e = rows @ mu + offsets: the predicted tip-minus-head lateral error at each crossing (m),
    mu in 1/m (eq. 20's mu2*); ``steps`` are the fractional crossing steps s_j."""

    rows: np.ndarray  # (M, N), m^2 (metres of error per 1/m of mu2*)
    offsets: np.ndarray  # (M,), m: the error with mu = 0 (driving straight on)
    steps: np.ndarray  # (M,), s_j in (0, N]
    weights: np.ndarray  # (M,) relative weight of each crossing (1 for the nearest head)

    def __len__(self) -> int:
        return len(self.offsets)


def crossing_rows(phi: np.ndarray, gamma: np.ndarray, z12_0: np.ndarray, tip_y_m: float,
                  heads_xy: np.ndarray, dz3_m: float, harvest_offset_m: float,
                  far_weight: float = 1.0) -> CrossingRows:
    """The crossing rows for the heads ``heads_xy`` (n, 2; field frame, m).

    ``phi`` (2N, 2) and ``gamma`` (2N, N) are the stacked A^k and H_k (k = 1..N) of eq. (31)
    (``QuadraticCost.phi`` / ``.gamma``); ``z12_0`` = (z1, z2) of the vehicle centre now (m, -);
    ``tip_y_m`` the tip's along-row coordinate now (eq. 11); ``dz3_m`` the along-row step
    (eq. 21); ``harvest_offset_m`` D_h; ``far_weight`` the relative weight of every crossing
    but the nearest (weight 1).

    Why the nearest head weighs most: on the 1 s prediction grid the plan can place the tip
    only on a coarse lattice at a far head's crossing (a one-step turn pair shifts it by about
    5 mm), while the receding horizon will re-plan that crossing 25 times per step with the
    fine first input before it comes. Weighted alike (far_weight = 1), the plan sacrifices the
    next head for a lattice point at the one after (paper row: 10-12 mm for w_c = 3e4 .. 1e6);
    even far_weight = 0.05 puts 5-8 of the 309 built-in rows' heads over 10 mm (0 gives 2, the
    two heads with a weed 2 cm beside them).
    """
    n = gamma.shape[1]
    z0 = np.asarray(z12_0, dtype=float)
    heads = np.asarray(heads_xy, dtype=float).reshape(-1, 2)
    s = (heads[:, 1] - tip_y_m) / dz3_m
    keep = (s > 1e-9) & (s <= n + 1e-9)
    heads, s = heads[keep], np.minimum(s[keep], float(n))
    k = np.minimum(np.floor(s).astype(int), n - 1)  # s = N interpolates (N-1, N) with a = 1
    a = s - k
    # x_h[k] = lin . z12[k] + bias (eq. 10 linearised about z2_now)
    z2b = float(z0[1])
    cos0 = 1.0 / math.sqrt(1.0 + z2b * z2b)
    sin0 = z2b * cos0
    lin = np.array([1.0, -harvest_offset_m * cos0 ** 3])
    bias = -harvest_offset_m * (sin0 - cos0 ** 3 * z2b)
    # Tip x per step k = 1..N as an affine map of mu; step 0 is the state now (no input).
    tip_rows = np.zeros((n + 1, n))  # (N+1, N)
    tip_rows[1:] = lin[0] * gamma[0::2] + lin[1] * gamma[1::2]
    free = phi @ z0  # (2N,): z12[k] with mu = 0
    tip_free = np.empty(n + 1)  # (N+1,)
    tip_free[0] = lin @ z0
    tip_free[1:] = lin[0] * free[0::2] + lin[1] * free[1::2]
    tip_free += bias
    rows = (1.0 - a)[:, None] * tip_rows[k] + a[:, None] * tip_rows[k + 1]
    offsets = (1.0 - a) * tip_free[k] + a * tip_free[k + 1] - heads[:, 0]
    weights = np.full(len(s), far_weight)
    if len(s):
        weights[np.argmin(s)] = 1.0
    return CrossingRows(rows, offsets, s, weights)
