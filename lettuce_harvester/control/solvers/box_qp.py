"""The continuous relaxation: min 1/2 x'Hx + g'x over the box [-1, 1]^N.

Solved by the primal-dual active-set method (Hintermueller, Ito & Kunisch 2002), which for
these small dense problems converges in a handful of linear solves. The result need not be
exactly optimal: the sphere decoder's bounds stay valid for any x in the box and only get
tighter the closer x is to the box optimum.
"""

from __future__ import annotations

import numpy as np


def box_qp(h: np.ndarray, g: np.ndarray, x0: np.ndarray | None = None,
           max_iterations: int = 20) -> np.ndarray:
    """An (approximate) minimiser of 1/2 x'Hx + g'x with -1 <= x <= 1 (H positive definite)."""
    n = len(g)
    x = np.zeros(n) if x0 is None else np.clip(np.asarray(x0, dtype=float), -1.0, 1.0)
    mu = -(h @ x + g)  # KKT multiplier: >= 0 at the upper bound, <= 0 at the lower, 0 if free
    c = float(np.mean(np.diag(h)))
    prev = None
    best_x, best_f = x, 0.5 * x @ h @ x + g @ x
    for _ in range(max_iterations):
        upper = mu + c * (x - 1.0) > 0.0
        lower = mu + c * (x + 1.0) < 0.0
        sets = (upper.tobytes(), lower.tobytes())
        if sets == prev:
            break
        prev = sets
        free = ~(upper | lower)
        x = np.where(upper, 1.0, np.where(lower, -1.0, 0.0))
        if free.any():
            act = ~free
            rhs = -(g[free] + h[np.ix_(free, act)] @ x[act])
            x[free] = np.linalg.solve(h[np.ix_(free, free)], rhs)
        mu = -(h @ x + g)
        mu[free] = 0.0
        if (np.abs(x) <= 1.0).all() and (mu[upper] >= 0.0).all() and (mu[lower] <= 0.0).all():
            return x  # KKT conditions hold: the box optimum
        xc = np.clip(x, -1.0, 1.0)
        f = 0.5 * xc @ h @ xc + g @ xc
        if f < best_f:
            best_x, best_f = xc, f
    return best_x
