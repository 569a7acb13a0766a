"""Tracked-vehicle kinematics with on-off crawlers (paper eqs. 1-9) and exact arc integration."""

from __future__ import annotations

import math

from .commands import TrackCommand
from .geometry import Pose


def track_speeds(command: TrackCommand, v_on_mps: float,
                 slip: tuple[float, float] = (1.0, 1.0)) -> tuple[float, float]:
    """(v_l, v_r) in m/s for a command; ``slip`` scales each track's speed (1.0 = no slip)."""
    left_on, right_on = command.tracks_on
    return (v_on_mps * slip[0] if left_on else 0.0, v_on_mps * slip[1] if right_on else 0.0)


def body_rates(v_left: float, v_right: float, track_gauge_m: float) -> tuple[float, float]:
    """Centre speed v (eq. 1, m/s) and yaw rate omega (eq. 2, rad/s)."""
    return 0.5 * (v_left + v_right), (v_right - v_left) / track_gauge_m


def turning_radius(v_left: float, v_right: float, track_gauge_m: float) -> float:
    """Turning radius of the centre (eq. 3), m; infinite when v_l == v_r.

    For the on-off inputs (0, v_on) / (v_on, 0) this is D_t / 2: the vehicle pivots about the
    stopped track. (The paper's text says rho = D_t; eq. 3 gives D_t / 2, which we follow.)
    """
    if v_left == v_right:
        return math.inf
    return track_gauge_m * (v_left + v_right) / (2.0 * (v_right - v_left))


def integrate(pose: Pose, v: float, omega: float, duration_s: float) -> Pose:
    """Exact solution of eqs. (4)-(6) for constant v and omega over ``duration_s`` seconds."""
    x, y, th = pose
    if abs(omega) < 1e-12:
        return Pose(x - v * math.sin(th) * duration_s, y + v * math.cos(th) * duration_s, th)
    th1 = th + omega * duration_s
    r = v / omega
    return Pose(x + r * (math.cos(th1) - math.cos(th)), y + r * (math.sin(th1) - math.sin(th)),
                th1)


def advance(pose: Pose, command: TrackCommand, duration_s: float, track_gauge_m: float,
            v_on_mps: float, slip: tuple[float, float] = (1.0, 1.0)) -> Pose:
    """Drive ``command`` for ``duration_s`` seconds from ``pose`` (exact on-off arc)."""
    v, omega = body_rates(*track_speeds(command, v_on_mps, slip), track_gauge_m)
    return integrate(pose, v, omega, duration_s)
