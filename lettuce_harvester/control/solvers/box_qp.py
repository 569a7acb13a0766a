"""The continuous relaxation: min 1/2 x'Hx + g'x over the box [-1, 1]^N.

Solved by the primal-dual active-set method (Hintermueller, Ito & Kunisch 2002). H is fixed
per parameter set (``set_hessian`` replaces it, for a cost whose H varies per step) and
consecutive MPC problems usually share their active set, so each active set's reduced inverse
is cached and the previous set is tried first: a typical call is one
matrix-vector product and a KKT check. The result need not be exactly optimal: the sphere
decoder's bounds stay valid for any x in the box and only get tighter the closer x is to the
box optimum.
"""

from __future__ import annotations

import numpy as np


class BoxQP:
    """Box-constrained QP solver for one fixed positive definite H."""

    def __init__(self, h: np.ndarray, max_iterations: int = 20, cache_size: int = 1024) -> None:
        self.max_iterations = max_iterations
        self.cache_size = cache_size
        self._cache: dict[bytes, tuple[np.ndarray, np.ndarray, np.ndarray | None,
                                       np.ndarray]] = {}
        self._last: np.ndarray | None = None  # state per input: -1 lower, 0 free, 1 upper
        self.set_hessian(h)

    def set_hessian(self, h: np.ndarray) -> None:
        """Use another H from now on: the cached reduced inverses belong to the old one and
        are dropped; the last active set is kept as the next guess."""
        self.h = np.asarray(h, dtype=float)
        self.c = float(np.mean(np.diag(self.h)))
        self._cache.clear()

    def _solve_on(self, state: np.ndarray, g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """x with the bounded inputs fixed and the free ones optimal; and the free mask."""
        key = state.tobytes()
        entry = self._cache.get(key)
        if entry is None:
            free = state == 0
            fixed = state.astype(float)
            inv = None
            coupling = np.zeros(int(free.sum()))
            if free.any():
                inv = np.linalg.inv(self.h[np.ix_(free, free)])
                coupling = self.h[np.ix_(free, ~free)] @ fixed[~free]
            if len(self._cache) >= self.cache_size:
                self._cache.clear()
            entry = self._cache[key] = (free, fixed, inv, coupling)
        free, fixed, inv, coupling = entry
        x = fixed.copy()
        if inv is not None:
            x[free] = -(inv @ (g[free] + coupling))
        return x, free

    def solve(self, g: np.ndarray, x0: np.ndarray | None = None) -> np.ndarray:
        """An (approximate) minimiser of 1/2 x'Hx + g'x with -1 <= x <= 1."""
        h, n = self.h, len(g)
        if self._last is not None and len(self._last) == n:
            state = self._last
        else:
            x = np.zeros(n) if x0 is None else np.clip(np.asarray(x0, dtype=float), -1, 1)
            mu = -(h @ x + g)
            state = self._pdas_state(x, mu)
        best_x, best_f = np.zeros(n), 0.0
        seen: set[bytes] = set()
        for _ in range(self.max_iterations):
            seen.add(state.tobytes())
            x, free = self._solve_on(state, g)
            mu = -(h @ x + g)
            mu[free] = 0.0
            if (np.abs(x) <= 1.0).all() and (mu[state > 0] >= 0.0).all() and (
                    mu[state < 0] <= 0.0).all():
                self._last = state
                return x  # the KKT conditions hold: the box optimum
            xc = np.clip(x, -1.0, 1.0)
            f = 0.5 * xc @ h @ xc + g @ xc
            if f < best_f:
                best_x, best_f = xc, f
            state = self._pdas_state(x, mu)
            if state.tobytes() in seen:
                break  # cycling: keep the best point seen
        self._last = None
        return best_x

    def _pdas_state(self, x: np.ndarray, mu: np.ndarray) -> np.ndarray:
        """The PDAS active-set prediction from a primal-dual pair."""
        upper = mu + self.c * (x - 1.0) > 0.0
        lower = mu + self.c * (x + 1.0) < 0.0
        return np.where(upper, 1, np.where(lower, -1, 0)).astype(np.int8)

