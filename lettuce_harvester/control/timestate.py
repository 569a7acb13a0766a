"""Time-state control form of the kinematics (paper eqs. 12-22).

With z3 = y as the independent variable, the lateral dynamics become a double integrator in
z3 whose single input mu2* takes three values (eq. 20). Discretised with a zero-order hold
over dz3 = mu1 * dtau (eq. 21), they are the linear model (22) the MPC predicts with.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .geometry import Pose


def mu2_turn(track_gauge_m: float) -> float:
    """|mu2*| for a turn (eqs. 19-20, 32): u2l / u1l = (v_on / D_t) / (v_on / 2) = 2 / D_t, 1/m.

    Independent of v_on; 1.481 1/m for D_t = 1.35 m. A left turn is +mu2*, a right turn -mu2*.
    """
    return 2.0 / track_gauge_m


def to_timestate(pose: Pose) -> tuple[float, float, float]:
    """(z1, z2, z3) = (x, tan(theta), y) (eqs. 12-14); needs |theta| < pi/2."""
    return pose.x, math.tan(pose.theta), pose.y


@dataclass(frozen=True)
class TimeStateModel:
    """z12[k+1] = A z12[k] + b mu2*[k] (eq. 22) with z12 = (z1, z2) = (x, tan theta)."""

    dz3_m: float  # eq. 21: dz3 = mu1 * dtau, metres of travel along y per MPC step
    a: np.ndarray  # (2, 2)
    b: np.ndarray  # (2,)

    @classmethod
    def discretise(cls, mu1_mps: float, dtau_s: float) -> TimeStateModel:
        """Exact ZOH discretisation of eq. (18) over dz3 = mu1 * dtau (eqs. 21-22)."""
        dz3 = mu1_mps * dtau_s
        return cls(dz3, *cls.ab(dz3))

    @staticmethod
    def ab(dz3_m: float) -> tuple[np.ndarray, np.ndarray]:
        """A and b of eq. (22) for a step of ``dz3_m`` metres (the exact ZOH of eq. 18)."""
        return np.array([[1.0, -dz3_m], [0.0, 1.0]]), np.array([-0.5 * dz3_m * dz3_m, dz3_m])

    def input_segments(self, horizon_steps: int, first_input_m: float | None = None
                       ) -> list[tuple[float, float]]:
        """Along-row interval [start, end) (m from now) over which each input is held.

        Uniform (the paper's eq. 21): input k over [k dz3, (k+1) dz3). With ``first_input_m``
        (0 < d0 < dz3; the travel in one control period): input 0 over [0, d0), input 1 over
        [d0, 2 dz3), input k >= 2 as before. The grid of predicted states, z3 = y + k dz3, is
        the same; only the first input is held as briefly as the receding horizon really holds
        it before solving again."""
        dz, n = self.dz3_m, horizon_steps
        segs = [(k * dz, (k + 1) * dz) for k in range(n)]
        if first_input_m is not None and n >= 2 and 0.0 < first_input_m < dz:
            segs[0] = (0.0, first_input_m)
            segs[1] = (first_input_m, 2 * dz)
        return segs

    def predict(self, z12_0: np.ndarray, mu2: np.ndarray) -> np.ndarray:
        """States z12[0..N] (N+1, 2) from z12[0] under the input sequence mu2 (N,), 1/m."""
        out = np.empty((len(mu2) + 1, 2))
        out[0] = z12_0
        for k, m in enumerate(mu2):
            out[k + 1] = self.a @ out[k] + self.b * m
        return out
