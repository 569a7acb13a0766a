"""The paper's approach (Sec. 3.4, after Maruyama et al. 2013), kept as a baseline.

Relax u to the box [-1, 1]^N, minimise the convex quadratic there by projected gradient, round
to the nearest input levels, then improve by local search in the neighbourhood of single-input
changes using the gradient of J (the change of one input by delta changes the objective by
delta * grad_i + delta^2 H_ii / 2, plus the switching-penalty change). Not guaranteed optimal.
"""

from __future__ import annotations

import time

import numpy as np

from ..cost import DiscreteProblem
from .base import SolveResult, deadline_of, local_search


class NeighbourhoodSolver:
    """Relaxation + rounding + single-flip local search."""

    def __init__(self, hessian: np.ndarray, relax_iterations: int = 40,
                 max_moves: int = 64, **_: object) -> None:
        self.relax_iterations = relax_iterations
        self.max_moves = max_moves
        self._set_hessian(np.asarray(hessian, dtype=float))

    def _set_hessian(self, h: np.ndarray) -> None:
        """H and the projected-gradient step 1 / lambda_max(H) for it."""
        self._h = h
        self._step = 1.0 / float(np.linalg.eigvalsh(h)[-1])

    def relaxed(self, problem: DiscreteProblem, start: np.ndarray | None = None) -> np.ndarray:
        """Box-constrained continuous minimiser of 1/2 u'Hu + g'u (projected gradient)."""
        if problem.hessian is not self._h:  # a cost whose Hessian varies per step
            self._set_hessian(problem.hessian)
        h, g = self._h, problem.linear
        x = np.zeros(len(g)) if start is None else np.clip(np.asarray(start, float), -1, 1)
        for _ in range(self.relax_iterations):
            x = np.clip(x - self._step * (h @ x + g), -1.0, 1.0)
        return x

    def solve(self, problem: DiscreteProblem, warm_start: np.ndarray | None = None,
              time_budget_s: float | None = None) -> SolveResult:
        deadline = deadline_of(time_budget_s)
        u0 = np.rint(self.relaxed(problem, warm_start))  # a fixed, small number of iterations
        u, val, evaluated = local_search(problem, u0, self.max_moves, deadline)
        late = time.perf_counter() > deadline
        return SolveResult(u.astype(np.int8), val, evaluated + 1, optimal=False,
                           budget_exceeded=late, timed_out=late)
