"""Solver instances shared by test_solvers.py and benchmarks/bench_solver.py: seeded random
problems and the problems real closed-loop runs pose."""

from __future__ import annotations

import numpy as np

from lettuce_harvester.control.config import ControllerConfig, make_controller
from lettuce_harvester.control.cost import DiscreteProblem, QuadraticCost
from lettuce_harvester.control.reference import build_reference
from lettuce_harvester.control.solvers import Solver, SolveResult
from lettuce_harvester.control.timestate import TimeStateModel, mu2_turn
from lettuce_harvester.sim.closed_loop import run_closed_loop
from lettuce_harvester.sim.scenarios import scenario

M = mu2_turn(1.35)
MODEL = TimeStateModel.discretise(0.06, 1.0)


def random_problems(n: int, lam: float, seed: int, horizon: int = 13) -> list[DiscreteProblem]:
    rng = np.random.default_rng(seed)
    cost = QuadraticCost(MODEL, horizon, (15.0, 10.0), (1.0, 0.1), M)
    out = []
    for _ in range(n):
        k = int(rng.integers(0, 3))
        heads = np.column_stack((0.3 + rng.normal(0, 0.04, k),
                                 -0.42 + np.sort(rng.uniform(0.02, 0.42, k))))
        th = float(rng.normal(0, 0.1))
        tip = (0.3 + float(rng.normal(0, 0.03)), -0.42)
        ref = build_reference(tip, np.tan(th), heads, horizon, MODEL.dz3_m, 0.93)
        z0 = np.array([tip[0] + 0.93 * np.sin(th), np.tan(th)])
        out.append(cost.problem(z0, ref.z12, lam, int(rng.integers(-1, 2))))
    return out


class RecordingSolver:
    """Wraps a solver and keeps every problem it is asked to solve."""

    def __init__(self, inner: Solver) -> None:
        self.inner, self.problems = inner, []

    def solve(self, problem: DiscreteProblem, warm_start: np.ndarray | None = None,
              time_budget_s: float | None = None) -> SolveResult:
        self.problems.append((problem, warm_start))
        return self.inner.solve(problem, warm_start, time_budget_s)


def closed_loop_problems(lam: float, rows: tuple[str, ...] = ("paper",), every: int = 15,
                         cost: str | None = None
                         ) -> list[tuple[DiscreteProblem, np.ndarray | None]]:
    """Every ``every``-th problem (with its warm start) that closed-loop runs of ``rows`` pose
    to the default controller with switching penalty ``lam`` (and ``mpc.cost`` = ``cost``
    if given; the crossing cost's problems each bring their own Hessian)."""
    out = []
    over: dict[str, object] = {"mpc.switch_penalty": lam}
    if cost is not None:
        over["mpc.cost"] = cost
    for row in rows:
        ctl = make_controller(ControllerConfig().replace(over))
        rec = RecordingSolver(ctl._planner.solver)
        ctl._planner.solver = rec
        run_closed_loop(scenario(row), ctl)
        out += rec.problems[::every]
    return out
