"""Time-state control form (eqs. 12-22): input levels, ZOH model, agreement with kinematics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lettuce_harvester.control.commands import TrackCommand
from lettuce_harvester.control.geometry import Pose
from lettuce_harvester.control.kinematics import advance
from lettuce_harvester.control.timestate import TimeStateModel, mu2_turn, to_timestate


def test_mu2_levels_eq_32() -> None:
    """mu2* = u2l / u1l = 2 / D_t = 1.481 for D_t = 1.35 m."""
    assert mu2_turn(1.35) == pytest.approx(1.481, abs=5e-4)


def test_paper_discretisation() -> None:
    """Delta tau = 1 s and mu1 = 0.06 m/s give dz3 = 0.06 m and A, b of eq. (22)."""
    m = TimeStateModel.discretise(0.06, 1.0)
    assert m.dz3_m == pytest.approx(0.06)
    assert np.allclose(m.a, [[1, -0.06], [0, 1]])
    assert np.allclose(m.b, [-0.0018, 0.06])


def test_zoh_is_exact_for_the_continuous_double_integrator() -> None:
    """Eq. (18) integrated finely in z3 with a held input equals one step of eq. (22)."""
    m = TimeStateModel.discretise(0.06, 1.0)
    z1, z2, mu = 0.3, 0.05, -1.481
    h = m.dz3_m / 10000
    for _ in range(10000):
        z1 += -z2 * h - 0.5 * mu * h * h
        z2 += mu * h
    assert np.allclose(m.a @ [0.3, 0.05] + m.b * mu, [z1, z2], atol=1e-9)


def test_model_predicts_the_true_vehicle_for_small_angles() -> None:
    """Driving LEFT through dz3 = 6 cm: the linear model (cos theta ~ 1) stays within 1 mm of
    the exact kinematics, and z2 within the approximation's error."""
    m = TimeStateModel.discretise(0.06, 1.0)
    pose = Pose(0.3, -1.35, 0.0)
    # time for the centre to advance 6 cm in y while turning left (v = v_on/2)
    t, cur = 0.0, pose
    while cur.y - pose.y < m.dz3_m:
        t += 0.001
        cur = advance(pose, TrackCommand.LEFT, t, 1.35, 0.06)
    z = m.predict(np.array([pose.x, 0.0]), np.array([mu2_turn(1.35)]))
    assert abs(z[1, 0] - cur.x) < 1e-3
    assert abs(z[1, 1] - math.tan(cur.theta)) < 0.01
    assert to_timestate(cur)[2] == cur.y
