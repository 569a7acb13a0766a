"""Exhaustive enumeration of all 3^N sequences: the ground truth for verification."""

from __future__ import annotations

import itertools

import numpy as np

from ..cost import DiscreteProblem
from .base import SolveResult


class EnumerationSolver:
    """Evaluates every sequence in chunks of 3^10 (N <= 16: 43 M sequences at most)."""

    MAX_N = 16

    def __init__(self, hessian: np.ndarray, **_: object) -> None:
        n = len(hessian)
        if n > self.MAX_N:
            raise ValueError(f"enumeration supports N <= {self.MAX_N}, got N = {n}")
        self.n = n
        self._tail_len = min(n, 10)
        self._tail = np.array(list(itertools.product((-1.0, 0.0, 1.0), repeat=self._tail_len)))

    def solve(self, problem: DiscreteProblem, warm_start: np.ndarray | None = None,
              time_budget_s: float | None = None) -> SolveResult:
        n, m = self.n, self._tail_len
        best_val, best_u = np.inf, None
        for head in itertools.product((-1.0, 0.0, 1.0), repeat=n - m):
            us = np.hstack((np.tile(head, (len(self._tail), 1)), self._tail)) if head \
                else self._tail
            vals = problem.objectives(us)
            i = int(np.argmin(vals))
            if vals[i] < best_val:
                best_val, best_u = float(vals[i]), us[i].copy()
        assert best_u is not None
        return SolveResult(best_u.astype(np.int8), best_val, 3 ** n, optimal=True)
