"""Cost (eqs. 29-31): the quadratic form equals eq. (30) evaluated by simulating eq. (22)."""

from __future__ import annotations

import numpy as np

from lettuce_harvester.control.cost import QuadraticCost
from lettuce_harvester.control.timestate import TimeStateModel, mu2_turn

M = mu2_turn(1.35)


def _cost() -> QuadraticCost:
    return QuadraticCost(TimeStateModel.discretise(0.06, 1.0), 13, (15.0, 10.0), (1.0, 0.1), M)


def test_quadratic_form_matches_direct_evaluation() -> None:
    """J(u) - J(0) from the Hessian and linear term equals eq. (30) simulated, for random
    sequences, states and references (seeded)."""
    rng = np.random.default_rng(7)
    c = _cost()
    for _ in range(50):
        z0 = rng.normal([0.3, 0.0], [0.05, 0.1])
        ref = np.column_stack((rng.normal(0.3, 0.05, 14), rng.normal(0.0, 0.1, 14)))
        u = rng.integers(-1, 2, 13)
        prob = c.problem(z0, ref, 0.0, 0)
        direct = c.full_cost(z0, ref, u * M) - c.full_cost(z0, ref, np.zeros(13))
        assert np.isclose(prob.objective(u), direct, rtol=1e-9, atol=1e-12)


def test_hessian_is_constant_symmetric_positive_definite() -> None:
    c = _cost()
    assert np.allclose(c.hessian_u, c.hessian_u.T)
    assert np.linalg.eigvalsh(c.hessian_u).min() > 0
    p1 = c.problem(np.array([0.3, 0.0]), np.zeros((14, 2)), 0.0, 0)
    p2 = c.problem(np.array([0.1, 0.2]), np.ones((14, 2)), 0.0, 0)
    assert p1.hessian is p2.hessian  # built once per parameter set


def test_switching_penalty_counts_the_change_from_the_applied_input() -> None:
    """lambda * sum |mu[k] - mu[k-1]| with mu[-1] = the input applied now."""
    c = _cost()
    z0, ref = np.array([0.3, 0.0]), np.zeros((14, 2))
    base = c.problem(z0, ref, 0.0, 1)
    pen = c.problem(z0, ref, 0.5, 1)
    u = np.array([0, 0, 1, 1, -1, 0, 0, 0, 0, 0, 0, 0, 0])
    changes = 1 + 1 + 2 + 1  # 1->0, 0->1, 1->-1, -1->0
    assert np.isclose(pen.objective(u) - base.objective(u), 0.5 * M * changes)
    us = np.array([u, np.zeros(13)])
    assert np.allclose(pen.objectives(us), [pen.objective(u), pen.objective(np.zeros(13))])
