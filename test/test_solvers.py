"""Solvers: the sphere decoder is exact (equals enumeration) with and without the switching
penalty on >= 200 random and closed-loop instances; the paper's method is a heuristic."""

from __future__ import annotations

import numpy as np
import pytest

from lettuce_harvester.control.config import ControllerConfig, make_controller
from lettuce_harvester.control.cost import DiscreteProblem, QuadraticCost
from lettuce_harvester.control.reference import build_reference
from lettuce_harvester.control.solvers import (
    EnumerationSolver,
    NeighbourhoodSolver,
    SolveResult,
    SphereDecoder,
    make_solver,
)
from lettuce_harvester.control.timestate import TimeStateModel, mu2_turn
from lettuce_harvester.sim.closed_loop import run_closed_loop
from lettuce_harvester.sim.scenarios import scenario

M = mu2_turn(1.35)
MODEL = TimeStateModel.discretise(0.06, 1.0)


def _random_problems(n: int, lam: float, seed: int, horizon: int = 13) -> list[DiscreteProblem]:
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


class _Recorder:
    """Wraps a solver and keeps every problem it is asked to solve."""

    def __init__(self, inner: SphereDecoder) -> None:
        self.inner, self.problems = inner, []

    def solve(self, problem: DiscreteProblem, warm_start: np.ndarray | None = None,
              time_budget_s: float | None = None) -> SolveResult:
        self.problems.append((problem, warm_start))
        return self.inner.solve(problem, warm_start, time_budget_s)


def _closed_loop_problems(lam: float) -> list[tuple[DiscreteProblem, np.ndarray | None]]:
    cfg = ControllerConfig().replace({"mpc.switch_penalty": lam})
    ctl = make_controller(cfg)
    rec = _Recorder(ctl._planner.solver)
    ctl._planner.solver = rec
    run_closed_loop(scenario("paper"), ctl)
    return rec.problems[::15]  # ~100 instances spread over the row


@pytest.mark.parametrize("lam", [0.0, 0.2, 1.0])
def test_sphere_decoder_equals_enumeration_random(lam: float) -> None:
    """Same optimal objective as exhaustive enumeration on 80 random instances per lambda."""
    probs = _random_problems(80, lam, seed=int(lam * 10) + 1)
    sd, en = SphereDecoder(probs[0].hessian), EnumerationSolver(probs[0].hessian)
    for p in probs:
        a, b = sd.solve(p), en.solve(p)
        assert a.optimal
        assert a.objective == pytest.approx(b.objective, abs=1e-9)


@pytest.mark.parametrize("lam", [0.0, 0.2])
def test_sphere_decoder_equals_enumeration_closed_loop(lam: float) -> None:
    """Same objective as enumeration on the problems a closed-loop paper run poses, warm
    starts included."""
    probs = _closed_loop_problems(lam)
    assert len(probs) >= 90
    sd, en = SphereDecoder(probs[0][0].hessian), EnumerationSolver(probs[0][0].hessian)
    for p, warm in probs:
        assert sd.solve(p, warm).objective == pytest.approx(en.solve(p).objective, abs=1e-9)


def test_paper_method_is_never_better_than_exact_and_sometimes_worse() -> None:
    probs = _random_problems(60, 0.2, seed=11)
    sd, nb = SphereDecoder(probs[0].hessian), NeighbourhoodSolver(probs[0].hessian)
    gaps = np.array([nb.solve(p).objective - sd.solve(p).objective for p in probs])
    assert (gaps >= -1e-9).all()
    assert (gaps > 1e-6).any()  # the heuristic is not exact: there is a real gap to close


def test_budget_exceeded_returns_the_incumbent_flagged() -> None:
    """A node budget too small to finish: a valid sequence, not proven optimal, flagged."""
    p = _random_problems(1, 0.0, seed=3)[0]
    r = SphereDecoder(p.hessian, max_nodes=2).solve(p)
    assert r.budget_exceeded and not r.optimal
    assert set(np.unique(r.u)) <= {-1, 0, 1} and len(r.u) == 13
    assert r.objective == pytest.approx(p.objective(r.u))


def test_other_horizons_and_factory() -> None:
    """Exactness does not depend on N; unknown names are refused."""
    for p in _random_problems(10, 0.3, seed=5, horizon=8):
        assert SphereDecoder(p.hessian).solve(p).objective == pytest.approx(
            EnumerationSolver(p.hessian).solve(p).objective, abs=1e-9)
    with pytest.raises(ValueError, match="unknown solver"):
        make_solver("cplex", np.eye(3))
