"""The MPC planner: reference (23-28) -> discrete problem (29-31, and with ``mpc.cost:
crossing`` the heads' crossings, ``crossing.py``) -> solver -> input sequence."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from ..params import ParamError, param
from .cost import QuadraticCost
from .crossing import crossing_rows
from .geometry import Pose, VehicleGeometry, tip_position
from .reference import Reference, build_reference
from .solvers import SOLVERS, SolveResult, make_solver
from .timestate import TimeStateModel, mu2_turn


@dataclass(frozen=True)
class MpcParams:
    """Controller settings. Defaults: the paper's (Sec. 4.1) plus the tuned switching penalty
    and the crossing cost (``cost``: 'reference' is the paper's eq. 30 alone)."""

    policy: str = param("mpc", "control law: the MPC, or the paper's on-off laws 1 and 2",
                        choices=("mpc", "onoff", "onoff-deadband"))
    control_period_s: float = param(0.04, "Delta t: control (and detection) period, s",
                                    0.001, 1.0)
    horizon_s: float = param(13.0, "T: prediction horizon, s", 0.1, 100.0)
    horizon_steps: int = param(13, "N_tau: partitions of the horizon (N inputs)", 1, 30)
    q: list[float] = param([15.0, 10.0], "Q = diag(q1, q2): stage weight on (z1, z2) (eq. 34)",
                           0.0, 1e6, length=2)
    s_f: list[float] = param([1.0, 0.1], "S_f = diag(sf1, sf2): terminal weight (eq. 33)",
                             0.0, 1e6, length=2)
    cost: str = param("crossing", "what the MPC minimises: 'reference' = eq. (30), the error "
                      "to the reference of eqs. (23)-(28) at every prediction step; 'crossing' "
                      "= the predicted lateral error of the harvest unit tip where it crosses "
                      "the visible heads (d_lc), plus crossing_reference_scale x eq. (30)",
                      choices=("reference", "crossing"))
    crossing_weight: float = param(5.0e3, "w_c: weight of 1/2 e^2 for the nearest visible head, "
                                   "e = predicted tip-minus-head lateral error at its crossing "
                                   "(mpc.cost = crossing), 1/m^2", 0.0, 1e9)
    crossing_far_weight: float = param(0.0, "weight of the crossings of the heads beyond the "
                                       "nearest, relative to crossing_weight (0: the nearest "
                                       "only; 1: every visible head alike)", 0.0, 1.0)
    crossing_reference_scale: float = param(1.0, "beta: weight of eq. (30) inside the crossing "
                                            "cost, the regulariser that holds the path to the "
                                            "row between heads (mpc.cost = crossing)",
                                            0.001, 10.0)
    first_input: str = param("auto", "how long the prediction holds the first input: 'step' = "
                             "Delta tau (eq. 21), 'period' = one control period Delta t (as "
                             "the receding horizon does), 'auto' = 'period' with mpc.cost = "
                             "crossing, 'step' with reference", choices=("auto", "step", "period"))
    switch_penalty: float = param(0.2, "lambda: cost per unit |mu2[k] - mu2[k-1]|, including "
                                  "the change from the input applied now; 0 = the paper's cost",
                                  0.0, 1e6)
    solver: str = param("sphere", "discrete solver: exact sphere decoder, the paper's "
                        "relaxation + neighbourhood search, or exhaustive enumeration",
                        choices=tuple(SOLVERS))
    time_budget_s: float = param(0.02, "solver time budget; on overrun the best sequence found "
                                 "so far is used and a deadline miss is counted, s", 0.0005, 1.0)
    max_nodes: int = param(2000, "sphere decoder node budget per solve: a deterministic bound on "
                           "its time (1-2 us a node; the warm-started best when reached)",
                           100, 100000000)
    actuator_delay_s: float = param(0.0, "command-to-track latency predicted over with the "
                                    "commands already sent, s", 0.0, 2.0)
    max_blind_distance_m: float = param(1.5, "travel with no head in view before STOP (end of "
                                        "row), m", 0.05, 100.0)
    max_lost_distance_m: float = param(0.10, "travel with row-like heads in view that the row "
                                       "gate refuses (and none accepted) before STOP "
                                       "(row_lost), m", 0.0, 10.0)
    max_reference_slope: float = param(1.732, "bound on |z2| = |tan| of the reference heading "
                                       "(1.732: 60 deg; the time-state form needs < 90 deg)",
                                       0.01, 100.0)

    def check(self) -> None:
        if self.horizon_s / self.horizon_steps <= 0.0:
            raise ParamError("horizon_s / horizon_steps must be > 0")
        if self.q[0] + self.s_f[0] <= 0.0:
            raise ParamError("mpc.q[0] and mpc.s_f[0] cannot both be 0 (nothing would pull the "
                             "harvest unit to the heads)")
        # The Hessian (eq. 31) is positive definite only if the last input is weighted (through
        # S_f) and, beyond N = 2, the stage weight Q is not zero.
        if self.s_f[0] + self.s_f[1] <= 0.0:
            raise ParamError("mpc.s_f = [0, 0] leaves the last input unweighted (singular "
                             "Hessian); expected s_f[0] + s_f[1] > 0")
        if self.horizon_steps > 2 and self.q[0] + self.q[1] <= 0.0:
            raise ParamError("mpc.q = [0, 0] with mpc.horizon_steps > 2 gives a singular "
                             "Hessian; expected q[0] + q[1] > 0")
        if self.solver == "enumeration" and self.horizon_steps > 16:
            raise ParamError(f"mpc.solver = 'enumeration' needs mpc.horizon_steps in [1, 16], "
                             f"got {self.horizon_steps}")

    @property
    def dtau_s(self) -> float:
        """Delta tau = T / N_tau, the MPC sampling period (s)."""
        return self.horizon_s / self.horizon_steps


def first_input_m(params: MpcParams, v_on_mps: float) -> float | None:
    """Travel (m) over which the prediction holds the first input, None = a whole Delta tau.

    The receding horizon applies u[0] for one control period and then solves again, while
    eq. (21) predicts it held for Delta tau = 1 s (6 cm, 0.09 rad of turn). The crossing cost
    needs the short hold: with u[0] held for 1 s, "turn 40 ms longer, then straight" (one
    change, as many as stopping now) cannot be expressed, and the plan stops turning up to
    one control period early (about 2 mm of aim at the next head). The reference cost keeps
    the paper's eq. (21) unless asked."""
    mode = params.first_input
    if mode == "auto":
        mode = "period" if params.cost == "crossing" else "step"
    if mode == "step" or params.control_period_s >= params.dtau_s:
        return None
    return v_on_mps * params.control_period_s


@dataclass(frozen=True)
class Plan:
    """One MPC solve: the chosen steering sequence and what it was based on."""

    u: np.ndarray  # (N,) steering indices; u[0] is applied
    reference: Reference
    predicted: np.ndarray  # (N+1, 2): predicted (x, y) of the vehicle centre
    result: SolveResult
    solve_time_ms: float


class MpcPlanner:
    """Holds everything that is constant per parameter set (model, Hessian, solver factor)."""

    def __init__(self, params: MpcParams, vehicle: VehicleGeometry) -> None:
        self.params = params
        self.vehicle = vehicle
        self.mu_turn = mu2_turn(vehicle.track_gauge_m)
        # mu1 = v_on (Sec. 3.2: cos(theta) ~ 1, mu1 = v = const)
        self.model = TimeStateModel.discretise(vehicle.v_on_mps, params.dtau_s)
        self.cost = QuadraticCost(self.model, params.horizon_steps, tuple(params.q),
                                  tuple(params.s_f), self.mu_turn,
                                  first_input_m(params, vehicle.v_on_mps))
        self.solver = make_solver(params.solver, self.cost.hessian_u, max_nodes=params.max_nodes)
        self._warm: np.ndarray | None = None

    def plan(self, pose: Pose, heads_xy: np.ndarray, u_prev: int,
             fallback_slope: float = 0.0, continuation_slope: float = 0.0,
             heads_are_plants: bool = True) -> Plan:
        """Solve for the vehicle at ``pose`` with accepted heads ``heads_xy`` (field frame);
        the slopes (dx/dy) continue the reference with no head / beyond the last one.
        ``heads_are_plants`` False: ``heads_xy`` is a waypoint on the predicted row, not a
        head to harvest (no crossing term for it)."""
        p, d_h = self.params, self.vehicle.harvest_offset_m
        z2_now = math.tan(pose.theta)
        tip = tip_position(pose, d_h)
        ref = build_reference(tip, z2_now, heads_xy, p.horizon_steps,
                              self.model.dz3_m, d_h, fallback_slope, p.max_reference_slope,
                              continuation_slope)
        z0 = np.array([pose.x, z2_now])
        if p.cost == "crossing" and heads_are_plants:
            cross = crossing_rows(self.cost.phi, self.cost.gamma, z0, tip[1], heads_xy,
                                  self.model.dz3_m, d_h, p.crossing_far_weight)  # 29-31
            problem = self.cost.crossing_problem(z0, ref.z12, cross, p.crossing_weight,
                                                 p.crossing_reference_scale, p.switch_penalty,
                                                 u_prev)
        else:
            problem = self.cost.problem(z0, ref.z12, p.switch_penalty, u_prev)
        t0 = time.perf_counter()
        result = self.solver.solve(problem, self._warm, p.time_budget_s)
        solve_ms = 1000.0 * (time.perf_counter() - t0)
        self._warm = result.u.astype(float)
        # eq. (22) over the horizon, from the stacked A^k and H_k of the cost (eq. 31)
        z1 = np.concatenate(([z0[0]], (self.cost.phi @ z0 + self.cost.gamma @ (
            result.u * self.mu_turn))[0::2]))
        predicted = np.column_stack((z1, pose.y + self.model.dz3_m * np.arange(len(z1))))
        return Plan(result.u, ref, predicted, result, solve_ms)

    def reset(self) -> None:
        self._warm = None
