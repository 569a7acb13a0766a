"""The MPC cost (paper eqs. 29-31) as a quadratic form in the integer steering sequence.

With z12[k] = A^k z12[0] + H_k mu (eq. 31's H_k), the cost (30)

    J = 1/2 e_N' S_f e_N + 1/2 sum_{k=1}^{N-1} e_k' Q e_k,   e_k = z12[k] - z12_ref[k]

is J(mu) = 1/2 mu' P mu + mu' (F z12[0] - G r) + const with P = Gamma' W Gamma, G = Gamma' W,
F = G Phi. A and b are constant, so P (and any factorisation of it) is built once per
parameter set and per step only the linear term changes. The solvers work on the steering index
u in {-1, 0, 1}^N, mu = m u with m = 2 / D_t, so they see H = m^2 P and g = m (F z0 - G r).

The optional switching penalty lambda * sum_k |mu[k] - mu[k-1]| (mu[-1] = the input applied
now) becomes lambda * m * sum_k |u[k] - u[k-1]|.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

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
    """Eqs. (30)-(31) for one parameter set: the constant Hessian and the per-step linear term."""

    def __init__(self, model: TimeStateModel, horizon_steps: int, q_diag: tuple[float, float],
                 sf_diag: tuple[float, float], mu_turn: float) -> None:
        n = horizon_steps
        self.n = n
        self.mu_turn = mu_turn
        a, b = model.a, model.b
        # Phi: A^k for k = 1..N stacked (2N, 2); Gamma: H_k stacked (2N, N) (eq. 31).
        powers = [np.eye(2)]
        for _ in range(n):
            powers.append(a @ powers[-1])
        self.phi = np.vstack(powers[1:])
        gamma = np.zeros((2 * n, n))
        for k in range(1, n + 1):
            for j in range(k):
                gamma[2 * (k - 1):2 * k, j] = powers[k - 1 - j] @ b
        self.gamma = gamma
        w = np.tile(np.asarray(q_diag, dtype=float), n)
        w[-2:] = sf_diag  # terminal weight S_f on k = N, Q on k = 1..N-1 (eq. 30)
        self.w = w
        self.g_mat = gamma.T * w  # G = Gamma' W  (N, 2N)
        self.f_mat = self.g_mat @ self.phi  # F = G Phi (N, 2)
        p = gamma.T @ (w[:, None] * gamma)
        self.p = 0.5 * (p + p.T)
        self.hessian_u = mu_turn * mu_turn * self.p  # H for the integer u

    def linear_term(self, z12_0: np.ndarray, z12_ref: np.ndarray) -> np.ndarray:
        """g = m (F z12[0] - G r) for the steering index; z12_ref is (N+1, 2), row 0 unused."""
        r = np.asarray(z12_ref, dtype=float)[1:].reshape(-1)
        return self.mu_turn * (self.f_mat @ np.asarray(z12_0, dtype=float) - self.g_mat @ r)

    def problem(self, z12_0: np.ndarray, z12_ref: np.ndarray, switch_penalty: float,
                u_prev: int) -> DiscreteProblem:
        """The discrete problem for this step; ``switch_penalty`` is lambda per unit |d mu|."""
        return DiscreteProblem(self.hessian_u, self.linear_term(z12_0, z12_ref),
                               switch_penalty * self.mu_turn, int(u_prev))

    def full_cost(self, z12_0: np.ndarray, z12_ref: np.ndarray, mu: np.ndarray) -> float:
        """J of eq. (30) evaluated directly by simulating eq. (22) (for verification)."""
        z = self.phi @ np.asarray(z12_0, dtype=float) + self.gamma @ np.asarray(mu, dtype=float)
        e = z - np.asarray(z12_ref, dtype=float)[1:].reshape(-1)
        return float(0.5 * e @ (self.w * e))
