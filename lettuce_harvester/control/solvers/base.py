"""What every solver returns, and the warm-start candidates they share."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from ..cost import DiscreteProblem


@dataclass(frozen=True)
class SolveResult:
    """The chosen sequence and how it was found."""

    u: np.ndarray  # (N,) int8 steering indices in {-1, 0, 1}
    objective: float  # value of the problem's objective at u
    nodes: int  # search nodes (sphere decoder), neighbours evaluated, or sequences enumerated
    optimal: bool  # True when u is proven optimal
    budget_exceeded: bool = False  # the search stopped at its node or time budget
    timed_out: bool = False  # ... at the time budget (a clock: runs may differ by machine load)


def deadline_of(time_budget_s: float | None) -> float:
    """The ``time.perf_counter()`` value at which a solve started now runs out of budget."""
    return time.perf_counter() + time_budget_s if time_budget_s else math.inf


class Solver(Protocol):
    def solve(self, problem: DiscreteProblem, warm_start: np.ndarray | None = None,
              time_budget_s: float | None = None) -> SolveResult:
        """Minimise ``problem``; ``warm_start`` is a (N,) guess such as the last solution.
        Past ``time_budget_s`` (None: no limit) return the best sequence found so far with
        ``budget_exceeded`` set; a solve should leave no reference cycles behind."""


def warm_candidates(problem: DiscreteProblem, warm_start: np.ndarray | None,
                    centre: np.ndarray | None = None) -> np.ndarray:
    """Cheap candidate sequences: the previous solution and its shift, the rounded continuous
    optimum, hold-current-input and straight. (M, N) float array."""
    n = problem.n
    cands = [np.zeros(n), np.full(n, float(problem.u_prev))]
    if warm_start is not None:
        w = np.asarray(warm_start, dtype=float)
        cands.append(w)
        cands.append(np.concatenate((w[1:], w[-1:])))
    if centre is not None:
        cands.append(np.clip(np.rint(centre), -1.0, 1.0))
    return np.array(cands)


def best_of(problem: DiscreteProblem, cands: np.ndarray) -> tuple[np.ndarray, float]:
    """The best candidate and its objective."""
    vals = problem.objectives(cands)
    i = int(np.argmin(vals))
    return cands[i].copy(), float(vals[i])


def local_search(problem: DiscreteProblem, u: np.ndarray, max_moves: int = 64,
                 deadline: float = math.inf) -> tuple[np.ndarray, float, int]:
    """Best-improvement descent over single-input changes (any new level, switching penalty
    included); returns (u, objective, moves evaluated). The paper's "neighbourhood" step.
    Stops early (with the best sequence so far) once ``time.perf_counter()`` passes
    ``deadline``, checked after each move."""
    h, w = problem.hessian, problem.switch_weight
    u = np.asarray(u, dtype=float).copy()
    diag = np.diag(h)
    grad = h @ u + problem.linear
    evaluated = 0
    for _ in range(max_moves):
        best_gain, best_i, best_d = -1e-12, -1, 0.0
        left = np.concatenate(([float(problem.u_prev)], u[:-1]))
        for delta in (-2.0, -1.0, 1.0, 2.0):
            new = u + delta
            gains = delta * grad + 0.5 * delta * delta * diag
            if w:
                sw = np.abs(new - left) - np.abs(u - left)
                sw[:-1] += np.abs(u[1:] - new[:-1]) - np.abs(u[1:] - u[:-1])
                gains = gains + w * sw
            gains[np.abs(new) > 1.0] = np.inf
            evaluated += len(u)
            i = int(np.argmin(gains))
            if gains[i] < best_gain:
                best_gain, best_i, best_d = float(gains[i]), i, delta
        if best_i < 0:
            break
        u[best_i] += best_d
        grad += best_d * h[:, best_i]
        if time.perf_counter() > deadline:
            break
    return u, problem.objective(u), evaluated
