"""Where the row goes next: two predictions of the row's lateral position x at a distance y along
it, from the heads accepted so far (field frame, metres). Pure functions, no state.

* ``fit_row`` / the **line**: x = a + s y by ridge-regularised least squares over the last few
  heads, the slope pulled towards the y axis. Best on straight rows with jittered heads: it
  averages the jitter out.
* ``quadratic_prediction`` / the **bend**: x = a + b u + c u^2 around the last head
  (u = y - y_last), weighted towards the recent heads (``exp(u / memory_m)``), with Gaussian
  priors on the slope b and the half-curvature c = kappa / 2. Follows S-bends and tight curves,
  which a line through the last heads cannot, at the price of amplifying jitter.

The gate (``row_gate``) takes the prediction nearer to a candidate; ``spacing_phase`` says how
far a candidate is from the plant spacing's grid (weeds sit between heads, real heads, even
after a gap or a lateral step of a replanted stretch, sit on it).
"""

from __future__ import annotations

import numpy as np

from ..stats import median


def fit_row(points: np.ndarray, slope_prior_m2: float = 0.0) -> tuple[float, float] | None:
    """Row line x = a + s * y through (n, 2) points by ridge-regularised least squares:
    min sum (x - a - s y)^2 + slope_prior_m2 * s^2. None for fewer than 2 points or no spread
    along y (and no prior)."""
    if len(points) < 2:
        return None
    y, x = points[:, 1], points[:, 0]
    ym = y.mean()
    var = float(((y - ym) ** 2).sum()) + slope_prior_m2
    if var < 1e-6:
        return None
    s = float(((y - ym) * (x - x.mean())).sum() / var)
    return float(x.mean() - s * ym), s


def quadratic_prediction(points: np.ndarray, y_m: float, memory_m: float,
                         slope_sigma: float, half_curvature_sigma_per_m: float,
                         jitter_m: float) -> float | None:
    """x at ``y_m`` of the recency-weighted local quadratic through (n, 2) points sorted by y
    (MAP estimate with priors b ~ N(0, slope_sigma^2), c ~ N(0, half_curvature_sigma^2));
    None for fewer than 3 points."""
    if len(points) < 3:
        return None
    y_ref = float(points[-1, 1])
    u = points[:, 1] - y_ref  # <= 0
    w = np.exp(np.minimum(u, 0.0) / memory_m) / (jitter_m * jitter_m)
    design = np.column_stack((np.ones_like(u), u, u * u))
    normal = (design.T * w) @ design
    normal[1, 1] += 1.0 / (slope_sigma * slope_sigma)
    normal[2, 2] += 1.0 / (half_curvature_sigma_per_m * half_curvature_sigma_per_m)
    try:
        a, b, c = np.linalg.solve(normal, (design.T * w) @ points[:, 0])
    except np.linalg.LinAlgError:
        return None
    uq = y_m - y_ref
    return float(a + b * uq + c * uq * uq)


def plant_spacing(ys: np.ndarray, min_spacing_m: float) -> float | None:
    """The row's plant spacing: the median gap between consecutive accepted heads (gaps of a
    missing plant count as two); None for fewer than 2 heads."""
    ys = np.sort(np.asarray(ys, dtype=float))
    if len(ys) < 2:
        return None
    gaps = np.diff(ys)
    gaps = gaps[gaps >= min_spacing_m]
    if not len(gaps):
        return None
    base = float(np.min(gaps))
    units = np.maximum(1.0, np.round(gaps / base))
    return median(gaps / units)


def spacing_phase(y_m: float, y_last_m: float, spacing_m: float) -> float:
    """How far ``y_m`` lies from the spacing grid after the last head, as a fraction of the
    spacing: 0 on a plant position (one, two ... spacings on), 0.5 halfway between two."""
    k = (y_m - y_last_m) / spacing_m
    if k < 0.5:
        return 1.0  # closer than half a spacing to the last head: not the next plant
    return float(abs(k - round(k)))
