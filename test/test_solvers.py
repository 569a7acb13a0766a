"""Solvers: the sphere decoder is exact (equals enumeration) with and without the switching
penalty on >= 200 random and closed-loop instances; the paper's method is a heuristic."""

from __future__ import annotations

import gc
import time

import numpy as np
import pytest
from solver_instances import closed_loop_problems, random_problems

from lettuce_harvester.control.cost import DiscreteProblem
from lettuce_harvester.control.solvers import (
    EnumerationSolver,
    NeighbourhoodSolver,
    SphereDecoder,
    make_solver,
)


@pytest.mark.parametrize("lam", [0.0, 0.2, 1.0])
def test_sphere_decoder_equals_enumeration_random(lam: float) -> None:
    """Same optimal objective as exhaustive enumeration on 80 random instances per lambda."""
    probs = random_problems(80, lam, seed=int(lam * 10) + 1)
    sd, en = SphereDecoder(probs[0].hessian), EnumerationSolver(probs[0].hessian)
    for p in probs:
        a, b = sd.solve(p), en.solve(p)
        assert a.optimal
        assert a.objective == pytest.approx(b.objective, abs=1e-9)


@pytest.mark.parametrize("lam", [0.0, 0.2])
@pytest.mark.parametrize("cost", ["reference", "crossing"])
def test_sphere_decoder_equals_enumeration_closed_loop(lam: float, cost: str) -> None:
    """Same objective as enumeration on the problems a closed-loop paper run poses, warm
    starts included; with the crossing cost each problem brings its own Hessian."""
    probs = closed_loop_problems(lam, cost=cost)
    assert len(probs) >= 90
    sd, en = SphereDecoder(probs[0][0].hessian), EnumerationSolver(probs[0][0].hessian)
    for p, warm in probs:
        assert sd.solve(p, warm).objective == pytest.approx(en.solve(p).objective, abs=1e-9)


def test_paper_method_is_never_better_than_exact_and_sometimes_worse() -> None:
    probs = random_problems(60, 0.2, seed=11)
    sd, nb = SphereDecoder(probs[0].hessian), NeighbourhoodSolver(probs[0].hessian)
    gaps = np.array([nb.solve(p).objective - sd.solve(p).objective for p in probs])
    assert (gaps >= -1e-9).all()
    assert (gaps > 1e-6).any()  # the heuristic is not exact: there is a real gap to close


def test_budget_exceeded_returns_the_incumbent_flagged() -> None:
    """A node budget too small to finish: a valid sequence, not proven optimal, flagged."""
    p = random_problems(1, 0.0, seed=3)[0]
    r = SphereDecoder(p.hessian, max_nodes=2).solve(p)
    assert r.budget_exceeded and not r.optimal
    assert set(np.unique(r.u)) <= {-1, 0, 1} and len(r.u) == 13
    assert r.objective == pytest.approx(p.objective(r.u))


def _valid(r, p: DiscreteProblem) -> bool:  # noqa: ANN001
    return (len(r.u) == p.n and set(np.unique(r.u)) <= {-1, 0, 1}
            and r.objective == pytest.approx(p.objective(r.u)))


def test_enumeration_honours_its_time_budget() -> None:
    """N = 16 (43 M sequences, about 0.6 s): a 1 ms budget returns within a few ms (bound
    generous for a loaded machine) with a valid sequence, flagged; a large one finds the exact
    optimum."""
    p = random_problems(1, 0.2, seed=3, horizon=16)[0]
    en = EnumerationSolver(p.hessian)
    t0 = time.perf_counter()
    r = en.solve(p, np.zeros(16), 0.001)
    assert time.perf_counter() - t0 < 0.2
    assert r.budget_exceeded and not r.optimal and _valid(r, p)
    assert r.objective <= p.objective(np.zeros(16)) + 1e-12  # never worse than the warm start
    full = en.solve(p, None, 60.0)
    assert full.optimal and not full.budget_exceeded and full.nodes == 3 ** 16
    assert full.objective == pytest.approx(SphereDecoder(p.hessian).solve(p).objective, abs=1e-9)


def test_sphere_decoder_and_paper_method_honour_the_time_budget() -> None:
    """A hard instance (N = 30, ill-conditioned: thousands of nodes) under a 1 ms budget
    returns quickly, flagged; the paper's local search stops at its deadline too."""
    rng = np.random.default_rng(0)
    a = rng.normal(size=(30, 30))
    h = a.T @ a / 30 + 0.01 * np.eye(30)
    p = DiscreteProblem(h, 0.3 * rng.normal(size=30), 0.0, 0)
    sd = SphereDecoder(h, max_nodes=10**8)
    t0 = time.perf_counter()
    r = sd.solve(p, None, 0.001)
    assert time.perf_counter() - t0 < 0.2
    assert r.budget_exceeded and not r.optimal and _valid(r, p)
    assert sd.solve(p).optimal
    nb = NeighbourhoodSolver(h)
    r = nb.solve(p, None, 1e-9)
    assert r.budget_exceeded and _valid(r, p)
    assert not nb.solve(p).budget_exceeded


def test_other_horizons_and_factory() -> None:
    """Exactness does not depend on N; unknown names are refused."""
    for p in random_problems(10, 0.3, seed=5, horizon=8):
        assert SphereDecoder(p.hessian).solve(p).objective == pytest.approx(
            EnumerationSolver(p.hessian).solve(p).objective, abs=1e-9)
    with pytest.raises(ValueError, match="unknown solver"):
        make_solver("cplex", np.eye(3))


def _cyclic_garbage(solve, items) -> int:  # noqa: ANN001
    """Objects the solves leave in reference cycles (what only the cyclic GC can free)."""
    solve(*items[0])  # warm up: lazily built caches are not garbage
    gc.collect()
    flags = gc.get_debug()
    gc.set_debug(gc.DEBUG_SAVEALL)  # keep what a collection finds, to count it
    try:
        gc.garbage.clear()
        for p, warm in items:
            solve(p, warm)
        gc.collect()
        return len(gc.garbage)
    finally:
        gc.set_debug(flags)
        gc.garbage.clear()


@pytest.mark.parametrize("name", ["sphere", "neighbourhood", "enumeration"])
def test_solvers_leave_no_cyclic_garbage(name: str) -> None:
    """A solve frees everything it allocates by reference counting: no cycles, so it never
    triggers the cyclic collector's pauses in the control loop (it used to leave 41 objects
    per sphere-decoder solve). Cold, warm and budget-limited solves alike."""
    probs = random_problems(6 if name == "enumeration" else 40, 0.2, seed=21)
    solver = make_solver(name, probs[0].hessian)
    items = [(p, None) for p in probs[::2]] + [(p, np.zeros(13)) for p in probs[1::2]]
    assert _cyclic_garbage(lambda p, w: solver.solve(p, w, 0.02), items) == 0
    assert _cyclic_garbage(lambda p, w: solver.solve(p, w, 1e-6), items) == 0
