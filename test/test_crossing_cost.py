"""The crossing cost (mpc.cost = crossing): rows on a hand-computed case, the quadratic form
against direct evaluation, the short first input, the solvers on it, and the paper row."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lettuce_harvester.control.config import load_controller_config
from lettuce_harvester.control.cost import QuadraticCost
from lettuce_harvester.control.crossing import crossing_rows
from lettuce_harvester.control.geometry import Pose, VehicleGeometry
from lettuce_harvester.control.mpc import MpcParams, MpcPlanner
from lettuce_harvester.control.reference import build_reference
from lettuce_harvester.control.solvers import EnumerationSolver, NeighbourhoodSolver, SphereDecoder
from lettuce_harvester.control.timestate import TimeStateModel, mu2_turn
from lettuce_harvester.sim.config import SimConfig
from lettuce_harvester.sim.runner import simulate
from lettuce_harvester.sim.scenarios import scenario

M = mu2_turn(1.35)
MODEL = TimeStateModel.discretise(0.06, 1.0)
DZ, DH = 0.06, 0.93


def _cost(n: int, first_input_m: float | None = None) -> QuadraticCost:
    return QuadraticCost(MODEL, n, (15.0, 10.0), (1.0, 0.1), M, first_input_m)


def test_one_head_rows_by_hand() -> None:
    """N = 4, heading 0, head 0.15 m ahead of the tip: crossing at s = 2.5 (k = 2, a = 0.5).
    With heading 0 the tip's x is z1 - D_h z2 and, on the uniform grid, a unit mu held over
    step j moves z2[k] by dz3 and z1[k] by -dz3^2 (k - j - 1/2) for every k > j."""
    c = _cost(4)
    z0 = np.array([0.31, 0.0])
    rows = crossing_rows(c.phi, c.gamma, z0, 0.0, np.array([[0.30, 0.15]]), DZ, DH)
    assert rows.steps == pytest.approx([2.5])
    assert rows.weights == pytest.approx([1.0])

    def tip_row(k: int) -> list[float]:
        return [-DZ * DZ * (k - j - 0.5) - DH * DZ if j < k else 0.0 for j in range(4)]

    expected = 0.5 * np.array(tip_row(2)) + 0.5 * np.array(tip_row(3))
    assert rows.rows[0] == pytest.approx(expected, abs=1e-15)
    assert rows.offsets == pytest.approx([0.01])  # straight on: the tip stays 1 cm right
    # j = 0: -(1.5 + 2.5) / 2 dz3^2 - D_h dz3 = -0.0072 - 0.0558
    assert rows.rows[0, 0] == pytest.approx(-0.0630)


def test_interpolation_between_steps_and_the_window_of_crossings() -> None:
    """s runs continuously with the head's y; a head at a step boundary has a = 0 (or 1 at
    s = N); heads behind the tip or beyond the horizon give no row; the nearest weighs 1."""
    c = _cost(4)
    z0 = np.array([0.3, 0.0])
    heads = np.array([[0.3, -0.01], [0.3, 0.06], [0.3, 0.2], [0.3, 0.24], [0.3, 0.25]])
    rows = crossing_rows(c.phi, c.gamma, z0, 0.0, heads, DZ, DH, far_weight=0.25)
    assert rows.steps == pytest.approx([1.0, 0.2 / DZ, 4.0])
    assert rows.weights == pytest.approx([1.0, 0.25, 0.25])
    tip1 = c.gamma[0] - DH * c.gamma[1]  # the tip's row at step 1, and at N = 4 below
    tip4 = c.gamma[6] - DH * c.gamma[7]
    assert rows.rows[0] == pytest.approx(tip1, abs=1e-15)
    assert rows.rows[2] == pytest.approx(tip4, abs=1e-15)
    a = 0.2 / DZ - 3
    tip3 = c.gamma[4] - DH * c.gamma[5]
    assert rows.rows[1] == pytest.approx((1 - a) * tip3 + a * tip4, abs=1e-15)
    # a head crossed within the first step: only a of the first input's effect reaches it
    near = crossing_rows(c.phi, c.gamma, z0, 0.0, np.array([[0.3, 0.015]]), DZ, DH)
    assert near.steps == pytest.approx([0.25])
    assert near.rows[0] == pytest.approx(0.25 * tip1, abs=1e-15)


def test_offsets_are_the_exact_straight_on_error_with_a_heading() -> None:
    """Linearised about the heading now, the error with mu = 0 (straight on) is exact:
    tip x = x - D_h sin(theta) - (y_j - y_h) tan(theta) at the head's y."""
    c = _cost(13)
    th = 0.2
    z0 = np.array([0.3, math.tan(th)])
    tip = (0.3 - DH * math.sin(th), 0.0)
    heads = np.array([[0.25, 0.1], [0.2, 0.37]])
    rows = crossing_rows(c.phi, c.gamma, z0, tip[1], heads, DZ, DH)
    exact = tip[0] - heads[:, 1] * math.tan(th) - heads[:, 0]
    assert rows.offsets == pytest.approx(exact, abs=1e-12)


def test_short_first_input_matches_the_held_segments() -> None:
    """first_input_m = d0: u[0] over [0, d0), u[1] over [d0, 2 dz3), then one per step; the
    grid of predicted states is unchanged (Phi), Gamma is the ZOH of eq. (18) per segment."""
    d0 = 0.0024
    c, u = _cost(5, d0), np.array([1.0, -1.0, 0.0, 1.0, 1.0]) * M
    z = np.array([0.3, 0.05])
    states = []
    for length, mu in ((d0, u[0]), (DZ - d0, u[1]), (DZ, u[1]), (DZ, u[2]), (DZ, u[3]),
                       (DZ, u[4])):
        a, b = MODEL.ab(length)
        z = a @ z + b * mu
        states.append(z)
    grid = np.array([states[1], states[2], states[3], states[4], states[5]]).reshape(-1)
    assert c.phi @ np.array([0.3, 0.05]) + c.gamma @ u == pytest.approx(grid, abs=1e-15)
    assert c.phi == pytest.approx(_cost(5).phi)


def _direct_crossing_cost(c: QuadraticCost, z0: np.ndarray, ref: np.ndarray, heads: np.ndarray,
                          tip_y: float, mu: np.ndarray, w: float, beta: float) -> float:
    """beta x eq. (30) + 1/2 w e^2 for the nearest head, simulated from Phi, Gamma."""
    rows = crossing_rows(c.phi, c.gamma, z0, tip_y, heads, DZ, DH)
    e = rows.rows @ mu + rows.offsets
    return beta * c.full_cost(z0, ref, mu) + 0.5 * w * float((rows.weights * e * e).sum())


@pytest.mark.parametrize("first", [None, 0.0024])
def test_crossing_problem_matches_direct_evaluation(first: float | None) -> None:
    """J_c(u) - J_c(0) from the problem's H and g equals the cost evaluated directly."""
    rng = np.random.default_rng(3)
    c = _cost(13, first)
    for _ in range(40):
        th = float(rng.normal(0, 0.05))
        tip = (0.3 + float(rng.normal(0, 0.02)), 0.0)
        heads = np.column_stack((0.3 + rng.normal(0, 0.03, 2), np.sort(rng.uniform(0.01, 0.42,
                                                                                   2))))
        z0 = np.array([tip[0] + DH * math.sin(th), math.tan(th)])
        ref = build_reference(tip, z0[1], heads, 13, DZ, DH).z12
        rows = crossing_rows(c.phi, c.gamma, z0, tip[1], heads, DZ, DH)
        prob = c.crossing_problem(z0, ref, rows, 1e4, 0.7, 0.0, 0)
        u = rng.integers(-1, 2, 13)
        direct = (_direct_crossing_cost(c, z0, ref, heads, tip[1], u * M, 1e4, 0.7)
                  - _direct_crossing_cost(c, z0, ref, heads, tip[1], np.zeros(13), 1e4, 0.7))
        assert prob.objective(u) == pytest.approx(direct, rel=1e-8, abs=1e-10)
        assert np.linalg.eigvalsh(prob.hessian).min() > 0


def _crossing_problems(n: int, count: int, lam: float, seed: int) -> list:
    rng = np.random.default_rng(seed)
    c = _cost(n, 0.0024)
    out = []
    for _ in range(count):
        th = float(rng.normal(0, 0.05))
        tip = (0.3 + float(rng.normal(0, 0.02)), 0.0)
        k = int(rng.integers(1, 3))
        heads = np.column_stack((0.3 + rng.normal(0, 0.03, k),
                                 np.sort(rng.uniform(0.005, n * DZ, k))))
        z0 = np.array([tip[0] + DH * math.sin(th), math.tan(th)])
        ref = build_reference(tip, z0[1], heads, n, DZ, DH).z12
        rows = crossing_rows(c.phi, c.gamma, z0, tip[1], heads, DZ, DH, far_weight=0.1)
        out.append(c.crossing_problem(z0, ref, rows, float(rng.choice([3e3, 1e4, 1e5])), 1.0,
                                      lam, int(rng.integers(-1, 2))))
    return out


@pytest.mark.parametrize("lam", [0.0, 0.2])
def test_solvers_agree_on_the_crossing_cost(lam: float) -> None:
    """N = 8: one sphere decoder and one enumeration solver, each fed a sequence of problems
    with a different Hessian each (refactored per problem), find the same optimum; the paper's
    heuristic is never better."""
    probs = _crossing_problems(8, 60, lam, seed=int(10 * lam))
    sd, en, nb = (SphereDecoder(probs[0].hessian), EnumerationSolver(probs[0].hessian),
                  NeighbourhoodSolver(probs[0].hessian))
    for i, p in enumerate(probs):
        warm = None if i % 2 else np.zeros(8)
        a, b, h = sd.solve(p, warm), en.solve(p), nb.solve(p)
        assert a.optimal and b.optimal
        assert a.objective == pytest.approx(b.objective, abs=1e-9)
        assert a.objective == pytest.approx(p.objective(a.u), abs=1e-9)
        assert h.objective >= b.objective - 1e-9


def test_with_no_head_to_harvest_the_plan_uses_the_constant_hessian() -> None:
    """A waypoint on the predicted row (no head in view) is no plant: no crossing term."""
    params = MpcParams(cost="crossing")
    planner = MpcPlanner(params, VehicleGeometry())
    seen = []
    inner = planner.solver

    class Spy:
        def solve(self, p, warm=None, budget=None):  # noqa: ANN001, ANN202
            seen.append(p)
            return inner.solve(p, warm, budget)

    planner.solver = Spy()
    pose, way = Pose(0.3, -1.35, 0.0), np.array([[0.32, -0.1]])
    planner.plan(pose, way, 0, heads_are_plants=False)
    planner.plan(pose, way, 0)
    assert seen[0].hessian is planner.cost.hessian_u
    assert seen[1].hessian is not planner.cost.hessian_u


def test_paper_row_crossing_cost_meets_the_stretch_target() -> None:
    """Issue 10's stretch target: every |d_lc| <= 3 mm with <= 25 command changes on the
    paper row (measured: 1.9 mm, 18 changes; the reference cost: 3.1 mm, 34)."""
    cfg = load_controller_config(overrides=["mpc.cost=crossing"])
    m = simulate(scenario("paper"), cfg, SimConfig()).metrics
    assert m["heads_reached"] == 10 and m["complete"] and m["end_reason"] == "row_done"
    assert m["max_abs_d_lc"] <= 0.003
    assert m["command_changes"] <= 25
