"""Exhaustive enumeration of all 3^N sequences: the ground truth for verification.

Sequences are split into a head (the first N - m inputs, looped over) and a tail (the last
m <= 10 inputs, all 3^m at once). The tail's quadratic part and its internal switching count
depend only on H, so they are computed once per solver; per head only a (3^m, m) matrix-vector
product remains. Every sequence is still evaluated exactly.

The time budget is checked once per head, i.e. every 3^m (59,049 for N >= 10) sequences, about
a millisecond: a solve over its budget returns the best sequence so far (at least one head's
block, and never worse than the warm-start candidates), flagged ``budget_exceeded``.
"""

from __future__ import annotations

import itertools
import time

import numpy as np

from ..cost import DiscreteProblem
from .base import SolveResult, best_of, deadline_of, warm_candidates


class EnumerationSolver:
    """Evaluates every sequence (N <= 16: 43 M sequences at most), within the time budget."""

    MAX_N = 16

    def __init__(self, hessian: np.ndarray, **_: object) -> None:
        h = np.asarray(hessian, dtype=float)
        n = len(h)
        if n > self.MAX_N:
            raise ValueError(f"enumeration supports N <= {self.MAX_N}, got N = {n}")
        self.n = n
        m = min(n, 10)
        self._m = m
        tail = np.array(list(itertools.product((-1.0, 0.0, 1.0), repeat=m)))
        self._tail = tail
        self._tail_cols = [np.ascontiguousarray(tail[:, j]) for j in range(m)]
        self._tail_switches = np.abs(np.diff(tail, axis=1)).sum(axis=1)
        self._heads = [np.array(hd) for hd in itertools.product((-1.0, 0.0, 1.0), repeat=n - m)]
        self._set_hessian(h)

    def _set_hessian(self, h: np.ndarray) -> None:
        """The tails' quadratic parts for H (about 10 ms at m = 10: done again only when a
        problem brings another Hessian, as the crossing cost's does every step)."""
        n, m, tail = self.n, self._m, self._tail
        if len(h) != n:
            raise ValueError(f"this solver was built for N = {n}, got N = {len(h)}")
        self._h = h
        h_tt = h[n - m:, n - m:]
        self._tail_quad = 0.5 * np.einsum("ij,jk,ik->i", tail, h_tt, tail)

    def solve(self, problem: DiscreteProblem, warm_start: np.ndarray | None = None,
              time_budget_s: float | None = None) -> SolveResult:
        if problem.hessian is not self._h:
            self._set_hessian(problem.hessian)
        n, m, h, g, w = self.n, self._m, self._h, problem.linear, problem.switch_weight
        k = n - m
        tail = self._tail
        deadline = deadline_of(time_budget_s)
        # The incumbent: what an early stop returns if no block beats it.
        best_u, best_val = best_of(problem, warm_candidates(problem, warm_start))
        stopped = False
        evaluated = 0
        for hi, hd in enumerate(self._heads):
            if hi and time.perf_counter() > deadline:
                stopped = True
                break
            evaluated += len(tail)
            # 1/2 u'Hu + g'u with u = [hd, t]
            lin_t = g[k:] + (h[k:, :k] @ hd if k else 0.0)
            vals = self._tail_quad.copy()
            for col, c in zip(self._tail_cols, lin_t, strict=True):
                if c:
                    vals += c * col  # column-wise: faster than a BLAS gemv for this shape
            vals = vals + (0.5 * hd @ h[:k, :k] @ hd + g[:k] @ hd if k else 0.0)
            if w:
                first = hd[0] if k else self._tail_cols[0]
                sw = np.abs(first - problem.u_prev) + self._tail_switches
                if k:
                    sw = sw + np.abs(np.diff(hd)).sum() + np.abs(self._tail_cols[0] - hd[-1])
                vals = vals + w * sw
            i = int(np.argmin(vals))
            if vals[i] < best_val:
                best_val = float(vals[i])
                best_u = np.concatenate((hd, tail[i]))
        return SolveResult(best_u.astype(np.int8), problem.objective(best_u), evaluated,
                           optimal=not stopped, budget_exceeded=stopped, timed_out=stopped)
