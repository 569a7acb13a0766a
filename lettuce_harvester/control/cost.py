"""The MPC cost (paper eqs. 29-31) as a quadratic form in the integer steering sequence.

With z12[k] = A^k z12[0] + H_k mu (eq. 31's H_k), the cost (30)

    J = 1/2 e_N' S_f e_N + 1/2 sum_{k=1}^{N-1} e_k' Q e_k,   e_k = z12[k] - z12_ref[k]

is J(mu) = 1/2 mu' P mu + mu' (F z12[0] - G r) + const with P = Gamma' W Gamma, G = Gamma' W,
F = G Phi. A and b are constant, so P (and any factorisation of it) is built once per
parameter set and per step only the linear term changes. The solvers work on the steering index
u in {-1, 0, 1}^N, mu = m u with m = 2 / D_t, so they see H = m^2 P and g = m (F z0 - G r).

The optional switching penalty lambda * sum_k |mu[k] - mu[k-1]| (mu[-1] = the input applied
now) becomes lambda * m * sum_k |u[k] - u[k-1]|.

The crossing cost (``mpc.cost: crossing``, ``crossing_problem``) judges the plan where the
harvest is judged, at each visible head's crossing (``crossing.py``):

    J_c = beta J + 1/2 w_c sum_j e_j^2,   e_j = c_j' mu + e0_j,

i.e. the rows sqrt(w_c) c_j appended to the least-squares form of eq. (30) whose rows are
scaled by sqrt(beta): H = m^2 (beta P + w_c C'C), g = m (beta (F z0 - G r) + w_c C' e0). beta J,
the reference error of eqs. (23)-(30) at a small weight, is the regulariser that keeps the
path on the row between heads and holds it with no head in view; H is no longer constant (the
crossings move through the horizon as the vehicle advances), so the solvers refactor it when
a problem brings a new one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .crossing import CrossingRows
from .timestate import TimeStateModel


@dataclass(frozen=True)
class DiscreteProblem:
    """min_u 1/2 u' H u + g' u + w * (|u0 - u_prev| + sum |u[k] - u[k-1]|), u in {-1,0,1}^N."""

    hessian: np.ndarray  # (N, N) H, symmetric positive definite
    linear: np.ndarray  # (N,) g
    switch_weight: float  # w = lambda * m >= 0
    u_prev: int  # steering index applied now (-1, 0, 1)

    @property
    def n(self) -> int:
        return len(self.linear)

    def objective(self, u: np.ndarray) -> float:
        """Objective value of one sequence u (N,)."""
        u = np.asarray(u, dtype=float)
        val = 0.5 * u @ self.hessian @ u + self.linear @ u
        if self.switch_weight:
            val += self.switch_weight * (abs(u[0] - self.u_prev) + np.abs(np.diff(u)).sum())
        return float(val)

    def objectives(self, us: np.ndarray) -> np.ndarray:
        """Objective values of many sequences (M, N) at once."""
        us = np.asarray(us, dtype=float)
        val = 0.5 * ((us @ self.hessian) * us).sum(axis=1) + us @ self.linear
        if self.switch_weight:
            sw = np.abs(us[:, 0] - self.u_prev) + np.abs(np.diff(us, axis=1)).sum(axis=1)
            val = val + self.switch_weight * sw
        return val


class QuadraticCost:
    """Eqs. (30)-(31) for one parameter set: the constant Hessian and the per-step linear term.

    ``first_input_m``: hold the first input over this much travel instead of a whole dz3
    (``TimeStateModel.input_segments``; the crossing cost's prediction); None = eq. (21)."""

    def __init__(self, model: TimeStateModel, horizon_steps: int, q_diag: tuple[float, float],
                 sf_diag: tuple[float, float], mu_turn: float,
                 first_input_m: float | None = None) -> None:
        n = horizon_steps
        self.n = n
        self.mu_turn = mu_turn
        dz = model.dz3_m
        # Phi: A^k for k = 1..N stacked (2N, 2); Gamma: H_k stacked (2N, N) (eq. 31), column j
        # the response at z3 = k dz3 to input j held over its segment [s, e): 0 before it,
        # b(z - s) within, A(z - e) b(e - s) after (the ZOH of eq. 18 composes exactly).
        self.phi = np.vstack([model.ab(k * dz)[0] for k in range(1, n + 1)])
        gamma = np.zeros((2 * n, n))
        for j, (s, e) in enumerate(model.input_segments(n, first_input_m)):
            for k in range(1, n + 1):
                z = k * dz
                if z <= s + 1e-12:
                    continue
                if z < e - 1e-12:
                    gamma[2 * (k - 1):2 * k, j] = model.ab(z - s)[1]
                else:
                    a_k, _ = model.ab(z - e)
                    gamma[2 * (k - 1):2 * k, j] = a_k @ model.ab(e - s)[1]
        self.gamma = gamma
        w = np.tile(np.asarray(q_diag, dtype=float), n)
        w[-2:] = sf_diag  # terminal weight S_f on k = N, Q on k = 1..N-1 (eq. 30)
        self.w = w
        self.g_mat = gamma.T * w  # G = Gamma' W  (N, 2N)
        self.f_mat = self.g_mat @ self.phi  # F = G Phi (N, 2)
        p = gamma.T @ (w[:, None] * gamma)
        self.p = 0.5 * (p + p.T)
        self.hessian_u = mu_turn * mu_turn * self.p  # H for the integer u
        self._scaled: tuple[float, np.ndarray] | None = None  # (beta, beta H) of the crossing cost

    def linear_term(self, z12_0: np.ndarray, z12_ref: np.ndarray) -> np.ndarray:
        """g = m (F z12[0] - G r) for the steering index; z12_ref is (N+1, 2), row 0 unused."""
        r = np.asarray(z12_ref, dtype=float)[1:].reshape(-1)
        return self.mu_turn * (self.f_mat @ np.asarray(z12_0, dtype=float) - self.g_mat @ r)

    def problem(self, z12_0: np.ndarray, z12_ref: np.ndarray, switch_penalty: float,
                u_prev: int) -> DiscreteProblem:
        """The discrete problem for this step; ``switch_penalty`` is lambda per unit |d mu|."""
        return DiscreteProblem(self.hessian_u, self.linear_term(z12_0, z12_ref),
                               switch_penalty * self.mu_turn, int(u_prev))

    def crossing_problem(self, z12_0: np.ndarray, z12_ref: np.ndarray, crossings: CrossingRows,
                         crossing_weight: float, reference_scale: float, switch_penalty: float,
                         u_prev: int) -> DiscreteProblem:
        """The crossing cost's discrete problem: ``reference_scale`` (beta) times eq. (30) plus
        1/2 sum_j ``crossing_weight`` (w_c, 1/m^2) x crossings.weights[j] x e_j^2, and the
        switching penalty as in ``problem``. With no crossing (no head within the horizon) it
        is beta times eq. (30), whose Hessian is constant (built once per beta)."""
        m, beta = self.mu_turn, reference_scale
        if not len(crossings):
            if beta == 1.0:
                return self.problem(z12_0, z12_ref, switch_penalty, u_prev)
            if self._scaled is None or self._scaled[0] != beta:
                self._scaled = (beta, beta * self.hessian_u)
            return DiscreteProblem(self._scaled[1], beta * self.linear_term(z12_0, z12_ref),
                                   switch_penalty * m, int(u_prev))
        c = crossings.rows
        wc = (crossing_weight * crossings.weights)[:, None] * c  # rows of W_c C
        h = (m * m) * (beta * self.p + c.T @ wc)  # m^2 (beta P + C' W_c C)
        h = 0.5 * (h + h.T)
        g = beta * self.linear_term(z12_0, z12_ref) + m * (wc.T @ crossings.offsets)
        return DiscreteProblem(h, g, switch_penalty * m, int(u_prev))

    def full_cost(self, z12_0: np.ndarray, z12_ref: np.ndarray, mu: np.ndarray) -> float:
        """J of eq. (30) evaluated directly by simulating eq. (22) (for verification)."""
        z = self.phi @ np.asarray(z12_0, dtype=float) + self.gamma @ np.asarray(mu, dtype=float)
        e = z - np.asarray(z12_ref, dtype=float)[1:].reshape(-1)
        return float(0.5 * e @ (self.w * e))
