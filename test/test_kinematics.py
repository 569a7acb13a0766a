"""Vehicle kinematics (eqs. 1-11): rates, radius, exact arcs, tip, frame transforms."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lettuce_harvester.control.commands import TrackCommand, track_toggles
from lettuce_harvester.control.geometry import (
    CameraWindow,
    Pose,
    VehicleGeometry,
    field_to_vehicle,
    tip_position,
    vehicle_to_field,
)
from lettuce_harvester.control.kinematics import (
    advance,
    body_rates,
    integrate,
    track_speeds,
    turning_radius,
)

D_T, V_ON = 1.35, 0.06


def test_body_rates_match_table_1() -> None:
    """Table 1: left (0, v_on) -> v = v_on/2, omega = v_on/D_t; straight -> v_on, 0."""
    assert body_rates(*track_speeds(TrackCommand.LEFT, V_ON), D_T) == pytest.approx(
        (V_ON / 2, V_ON / D_T))
    assert body_rates(*track_speeds(TrackCommand.STRAIGHT, V_ON), D_T) == (V_ON, 0.0)
    assert body_rates(*track_speeds(TrackCommand.RIGHT, V_ON), D_T) == pytest.approx(
        (V_ON / 2, -V_ON / D_T))
    assert body_rates(*track_speeds(TrackCommand.STOP, V_ON), D_T) == (0.0, 0.0)


def test_turning_radius_is_half_the_gauge() -> None:
    """Eq. (3) with one track stopped gives D_t / 2 (the paper's text says D_t)."""
    assert turning_radius(0.0, V_ON, D_T) == pytest.approx(D_T / 2)
    assert math.isinf(turning_radius(V_ON, V_ON, D_T))


def _euler(pose: Pose, v: float, w: float, t: float, n: int = 20000) -> Pose:
    x, y, th = pose
    h = t / n
    for _ in range(n):
        x -= v * math.sin(th) * h  # eq. 4
        y += v * math.cos(th) * h  # eq. 5
        th += w * h  # eq. 6
    return Pose(x, y, th)


@pytest.mark.parametrize("v, w", [(0.03, 0.044), (0.03, -0.044), (0.06, 0.0), (0.05, 0.3)])
def test_exact_arc_equals_fine_numerical_integration(v: float, w: float) -> None:
    start = Pose(0.3, -1.35, 0.2)
    exact = integrate(start, v, w, 7.0)
    num = _euler(start, v, w, 7.0)
    assert np.allclose(exact, num, atol=1e-5)


def test_left_turn_increases_theta_and_moves_left() -> None:
    """Positive theta is counter-clockwise; x is positive to the right, so a left turn lowers x."""
    p = advance(Pose(0.0, 0.0, 0.0), TrackCommand.LEFT, 5.0, D_T, V_ON)
    assert p.theta > 0 and p.x < 0 and p.y > 0


def test_slip_scales_track_speeds() -> None:
    assert track_speeds(TrackCommand.STRAIGHT, V_ON, (0.9, 0.8)) == pytest.approx(
        (0.054, 0.048))


def test_tip_position_eqs_10_11() -> None:
    x_h, y_h = tip_position(Pose(0.3, -1.35, 0.1), 0.93)
    assert x_h == pytest.approx(0.3 - 0.93 * math.sin(0.1))
    assert y_h == pytest.approx(-1.35 + 0.93 * math.cos(0.1))


def test_frame_transforms_are_inverse_and_oriented() -> None:
    """The vehicle's forward axis is (-sin, cos) in the field frame (eqs. 4-5)."""
    pose = Pose(1.0, 2.0, 0.3)
    pts = np.array([[0.1, 0.9], [-0.2, 1.3]])
    back = field_to_vehicle(vehicle_to_field(pts, pose), pose)
    assert np.allclose(back, pts)
    ahead = vehicle_to_field(np.array([[0.0, 1.0]]), pose)[0]
    assert np.allclose(ahead, [1.0 - math.sin(0.3), 2.0 + math.cos(0.3)])
    assert tip_position(pose, 0.93) == pytest.approx(
        tuple(vehicle_to_field(np.array([[0.0, 0.93]]), pose)[0]))


def test_camera_window_is_ahead_of_the_tip() -> None:
    g, w = VehicleGeometry(), CameraWindow()
    pts = np.array([[0.0, 0.95], [0.0, 0.90], [0.16, 1.0], [-0.14, 1.34], [0.0, 1.36]])
    assert w.contains(pts, g).tolist() == [True, False, False, True, False]


def test_command_wire_values_and_toggles() -> None:
    """The Int8 wire values are fixed; LEFT <-> RIGHT switches both relays."""
    assert [int(c) for c in TrackCommand] == [0, 1, 2, 3]
    assert track_toggles(TrackCommand.LEFT, TrackCommand.RIGHT) == 2
    assert track_toggles(TrackCommand.LEFT, TrackCommand.STRAIGHT) == 1
    assert TrackCommand.from_steer(1) is TrackCommand.LEFT
    assert TrackCommand.from_tracks(True, False) is TrackCommand.RIGHT
