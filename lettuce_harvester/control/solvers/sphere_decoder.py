"""Exact solver: sphere decoding (branch and bound) on the integer least-squares form.

As in finite-control-set MPC for power electronics (Geyer & Quevedo; Karamanakos et al.), the
objective f(u) = 1/2 u'Hu + g'u is written around a centre x as the exact identity

    f(u) = f(x) + grad(x)'(u - x) + 1/2 ||T (u - x)||^2,    H = T'T, T lower triangular,

with x the box-relaxed optimum (``BoxQP``) rather than the unconstrained one, which for this
problem lies far outside [-1, 1]^N and would make the sphere loose. T is a "reverse" Cholesky
factor so that u[0], the input that matters most, is decided first; row l of T involves only
u[0..l]. Every term is bounded below once u[0..l] is fixed: the decided rows and linear terms
exactly, the undecided rows by 0 and each undecided linear term by its minimum over {-1, 0, 1}.
The switching penalty w |u[l] - u[l-1]| (u[-1] = the input applied now) involves only decided
inputs and is added level by level. So the bound is valid for any x, and the search is exact
with or without the penalty. Children are visited best-first (Schnorr-Euchner) from an
incumbent given by the warm-start candidates (the previous solution, its shift, the rounded
relaxation), which keeps the tree small; a cold start (no warm start) also polishes it by local
search, which on warm-started closed-loop problems costs more than the nodes it saves.
"""

from __future__ import annotations

import math
import time

import numpy as np

from ..cost import DiscreteProblem
from .base import SolveResult, best_of, local_search, warm_candidates
from .box_qp import BoxQP

_VALUES = (-1.0, 0.0, 1.0)


class SphereDecoder:
    """Exact minimiser over {-1, 0, 1}^N; stops at ``max_nodes`` or the time budget with the
    best sequence found so far (then ``optimal`` is False)."""

    def __init__(self, hessian: np.ndarray, max_nodes: int = 200_000, **_: object) -> None:
        h = np.asarray(hessian, dtype=float)
        n = len(h)
        self.n = n
        self.max_nodes = max_nodes
        r_upper = np.linalg.cholesky(h[::-1, ::-1]).T  # J H J = R'R, R upper
        t = r_upper[::-1, ::-1]  # T = J R J, lower: H = T'T
        self._t_rows = [[float(v) for v in t[i, :i]] for i in range(n)]
        self._t_diag = [float(t[i, i]) for i in range(n)]
        self._h = h
        self._relax = BoxQP(h)  # remembers the last active set: the usual warm start

    def solve(self, problem: DiscreteProblem, warm_start: np.ndarray | None = None,
              time_budget_s: float | None = None) -> SolveResult:
        n, h, g = self.n, self._h, problem.linear
        # Consecutive problems differ little, so the last active set is usually right already.
        # Any x in the box keeps the search exact.
        x_arr = self._relax.solve(g, warm_start)
        grad_arr = h @ x_arr + g
        f_x = float(0.5 * x_arr @ h @ x_arr + g @ x_arr)
        u0, f0 = best_of(problem, warm_candidates(problem, warm_start, x_arr))
        if warm_start is None:  # cold start: polish the incumbent (a tighter initial radius)
            u0, f0, _ = local_search(problem, u0)
        # Linear terms per input and value; the cheapest value bounds an undecided input.
        lin = [[float(grad_arr[i] * (v - x_arr[i])) for v in _VALUES] for i in range(n)]
        tail = [0.0] * (n + 1)  # tail[l] = sum_{i >= l} min_v lin[i][v]
        for i in range(n - 1, -1, -1):
            tail[i] = tail[i + 1] + min(lin[i])
        x = [float(v) for v in x_arr]
        w = float(problem.switch_weight)
        t_rows, t_diag = self._t_rows, self._t_diag
        deadline = (time.perf_counter() + time_budget_s) if time_budget_s else math.inf
        max_nodes = self.max_nodes

        # Work in f - f(x); accept only strict improvements beyond rounding noise.
        best = [f0 - f_x - 1e-9 * (1.0 + abs(f0))]
        u_init = list(u0)
        best_u = [u_init]
        u = [0.0] * n
        d = [0.0] * n  # u - x for decided inputs
        nodes = [0]
        stopped = [False]

        def search(level: int, partial: float, prev: float) -> None:
            row = t_rows[level]
            e = 0.0
            for m in range(level):
                e += row[m] * d[m]
            tl, xl, ll, rest = t_diag[level], x[level], lin[level], tail[level + 1]
            kids = []
            for j in range(3):
                v = _VALUES[j]
                r = tl * (v - xl) + e
                kids.append((partial + ll[j] + 0.5 * r * r + w * abs(v - prev), v))
            kids.sort()
            for cost, v in kids:
                if cost + rest >= best[0]:
                    return
                nodes[0] += 1
                u[level] = v
                if level == n - 1:
                    best[0] = cost
                    best_u[0] = u.copy()
                    continue
                if nodes[0] >= max_nodes or (nodes[0] & 255 == 0
                                             and time.perf_counter() > deadline):
                    stopped[0] = True
                    return
                d[level] = v - xl
                search(level + 1, cost, v)
                if stopped[0]:
                    return

        search(0, 0.0, float(problem.u_prev))
        improved = best_u[0] is not u_init
        # The search tracks the objective exactly (relative to f(x)); no re-evaluation needed.
        objective = f_x + best[0] if improved else f0
        return SolveResult(np.asarray(best_u[0], dtype=np.int8), objective, nodes[0],
                           optimal=not stopped[0], budget_exceeded=stopped[0])
