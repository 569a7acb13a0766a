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

The search is an iterative depth-first loop over buffers preallocated per solver (flat lists
of floats and ints, indexed 3 * level + child): no recursion, no closure, no per-node tuple or
list. A solve leaves no reference cycle behind, so it never feeds the cyclic garbage collector
(whose collections, triggered by such garbage, used to add pauses of milliseconds to control
steps); ``test_solvers.py`` checks that every solver leaves zero cyclic garbage.
"""

from __future__ import annotations

import time

import numpy as np

from ..cost import DiscreteProblem
from .base import SolveResult, best_of, deadline_of, local_search, warm_candidates
from .box_qp import BoxQP


class SphereDecoder:
    """Exact minimiser over {-1, 0, 1}^N; stops at ``max_nodes`` or the time budget with the
    best sequence found so far (then ``optimal`` is False). One instance serves one thread at
    a time (its search buffers are reused by every solve). The factor of H is computed once;
    a problem with another Hessian object (the crossing cost's varies per step) is factored
    again when it comes (one 13 x 13 Cholesky, some microseconds)."""

    def __init__(self, hessian: np.ndarray, max_nodes: int = 200_000, **_: object) -> None:
        h = np.asarray(hessian, dtype=float)
        n = len(h)
        self.n = n
        self.max_nodes = max_nodes
        self._relax = BoxQP(h)  # remembers the last active set: the usual warm start
        self._set_hessian(h)
        # Search buffers, overwritten by every solve. Child j of level l is at 3 l + j.
        self._x = [0.0] * n  # the centre
        self._lin = [0.0] * (3 * n)  # linear term of input l at value j - 1
        self._tail = [0.0] * (n + 1)  # tail[l] = sum_{i >= l} min_j lin[3 i + j]
        self._u = [0.0] * n  # the current partial sequence
        self._d = [0.0] * n  # u - x for decided inputs
        self._best_u = [0.0] * n  # the incumbent
        self._cost = [0.0] * (3 * n)  # cost so far of input l at value j - 1
        self._order = [0] * (3 * n)  # the children of level l, cheapest first
        self._next = [0] * n  # next child (rank in _order) to try per level

    def _set_hessian(self, h: np.ndarray) -> None:
        """Factor H = T'T (reverse Cholesky) for the search and hand H to the relaxation."""
        n = len(h)
        if n != self.n:
            raise ValueError(f"this solver was built for N = {self.n}, got N = {n}")
        r_upper = np.linalg.cholesky(h[::-1, ::-1]).T  # J H J = R'R, R upper
        t = r_upper[::-1, ::-1].tolist()  # T = J R J, lower: H = T'T
        self._t_rows = [t[i][:i] for i in range(n)]
        self._t_diag = [t[i][i] for i in range(n)]
        self._h = h
        self._relax.set_hessian(h)

    def solve(self, problem: DiscreteProblem, warm_start: np.ndarray | None = None,
              time_budget_s: float | None = None) -> SolveResult:
        deadline = deadline_of(time_budget_s)
        if problem.hessian is not self._h:  # a cost whose Hessian varies per step
            self._set_hessian(problem.hessian)
        n, h, g = self.n, self._h, problem.linear
        # Consecutive problems differ little, so the last active set is usually right already.
        # Any x in the box keeps the search exact.
        x_arr = self._relax.solve(g, warm_start)
        grad_arr = h @ x_arr + g
        f_x = float(0.5 * x_arr @ h @ x_arr + g @ x_arr)
        u0, f0 = best_of(problem, warm_candidates(problem, warm_start, x_arr))
        if warm_start is None:  # cold start: polish the incumbent (a tighter initial radius)
            u0, f0, _ = local_search(problem, u0, deadline=deadline)
        x, lin, tail = self._x, self._lin, self._tail
        x[:] = x_arr.tolist()
        grad = grad_arr.tolist()
        acc = 0.0
        for i in range(n - 1, -1, -1):
            gi, xi, k = grad[i], x[i], 3 * i
            lo = gi * (-1.0 - xi)
            mid = gi * (0.0 - xi)
            hi = gi * (1.0 - xi)
            lin[k] = lo
            lin[k + 1] = mid
            lin[k + 2] = hi
            acc += min(lo, mid, hi)  # the cheapest value bounds an undecided input
            tail[i] = acc
        w = float(problem.switch_weight)
        t_rows, t_diag = self._t_rows, self._t_diag
        max_nodes = self.max_nodes
        u, d, best_u = self._u, self._d, self._best_u
        cost, order, nxt = self._cost, self._order, self._next
        best_u[:] = u0.tolist()

        # Work in f - f(x); accept only strict improvements beyond rounding noise.
        best = f0 - f_x - 1e-9 * (1.0 + abs(f0))
        improved = stopped = timed_out = False
        nodes = 0
        last = n - 1
        level, partial, prev = 0, 0.0, float(problem.u_prev)
        while True:
            # Expand ``level``: the cost so far of each value given u[0..level-1].
            row = t_rows[level]
            e = 0.0
            for m in range(level):
                e += row[m] * d[m]
            tl, xl, k = t_diag[level], x[level], 3 * level
            r = tl * (-1.0 - xl) + e
            c0 = partial + lin[k] + 0.5 * r * r + w * abs(-1.0 - prev)
            r = tl * (0.0 - xl) + e
            c1 = partial + lin[k + 1] + 0.5 * r * r + w * abs(0.0 - prev)
            r = tl * (1.0 - xl) + e
            c2 = partial + lin[k + 2] + 0.5 * r * r + w * abs(1.0 - prev)
            cost[k] = c0
            cost[k + 1] = c1
            cost[k + 2] = c2
            # Cheapest first, a stable sort: equal costs keep the lower value first.
            if c0 <= c1:
                if c1 <= c2:
                    a, b, c = 0, 1, 2
                elif c0 <= c2:
                    a, b, c = 0, 2, 1
                else:
                    a, b, c = 2, 0, 1
            elif c0 <= c2:
                a, b, c = 1, 0, 2
            elif c1 <= c2:
                a, b, c = 1, 2, 0
            else:
                a, b, c = 2, 1, 0
            order[k] = a
            order[k + 1] = b
            order[k + 2] = c
            nxt[level] = 0
            # The next child that can still beat the incumbent, backing up when a level is
            # exhausted or pruned (its children are sorted, so the rest cannot do better).
            while level >= 0:
                k = 3 * level
                j = nxt[level]
                if j == 3:
                    level -= 1
                    continue
                o = order[k + j]
                c = cost[k + o]
                if c + tail[level + 1] >= best:
                    level -= 1
                    continue
                nxt[level] = j + 1
                nodes += 1
                v = o - 1.0
                u[level] = v
                if level == last:
                    best = c
                    best_u[:] = u
                    improved = True
                    continue
                if nodes >= max_nodes or (nodes & 255 == 0 and time.perf_counter() > deadline):
                    stopped = True
                    timed_out = nodes < max_nodes
                    level = -1
                    break
                d[level] = v - x[level]
                partial, prev = c, v
                level += 1
                break
            if level < 0:
                break

        # The search tracks the objective exactly (relative to f(x)); no re-evaluation needed.
        objective = f_x + best if improved else f0
        return SolveResult(np.array(best_u, dtype=np.int8), objective, nodes,
                           optimal=not stopped, budget_exceeded=stopped, timed_out=timed_out)
